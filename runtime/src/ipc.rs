//! Ports with safe QoS on top of iceoryx2.
//!
//! Every publisher discards rather than blocks and every topic overwrites
//! the oldest sample of a full subscriber buffer, so a stalled or killed
//! subscriber can never hold up a publisher. A topic that wakes its
//! subscribers has a paired event service of the same name; the publisher
//! notifies after each send.

use core::cell::Cell;
use core::fmt::Debug;
use std::rc::Rc;

use iceoryx2::identifiers::UniqueListenerId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::header::payload_header::PayloadHeader;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};
use shared_types::services::{self, COMMAND_MAX_CLIENTS, COMMAND_SERVICE};
use shared_types::{CommandRequest, CommandResponse, Topic};

use crate::trust::{InputCounters, OutputCounters, Peers, Source};

type CommandFactory = request_response::PortFactory<Svc, CommandRequest, (), CommandResponse, ()>;

/// The iceoryx2 service flavour of the cell: inter-process.
pub type Svc = ipc::Service;

/// Errors of the transport layer, with the service they concern.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A node could not be created.
    #[error("cannot create iceoryx2 node '{node}': {reason}")]
    Node {
        /// Node name.
        node: String,
        /// Underlying error.
        reason: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open service '{service}': {reason}")]
    Service {
        /// Full service name.
        service: String,
        /// Underlying error.
        reason: String,
    },
    /// A port could not be created.
    #[error("cannot create a {port} on '{service}': {reason}")]
    Port {
        /// Port kind.
        port: &'static str,
        /// Full service name.
        service: String,
        /// Underlying error.
        reason: String,
    },
    /// The command service does not exist: no cell of this instance runs.
    #[error("no cell with instance name '{0}' is running")]
    NoCell(String),
    /// The cell directory cannot be trusted (see [`crate::cell_dir`]).
    #[error(transparent)]
    RunDir(#[from] crate::cell_dir::CellDirError),
    /// A request could not be sent or answered.
    #[error("command '{line}': {reason}")]
    Command {
        /// The command line.
        line: String,
        /// What went wrong.
        reason: String,
    },
}

/// The iceoryx2 configuration of an instance in this process's cell
/// directory ([`crate::cell_dir::path`], not checked here: a node checks it
/// when it is created, see [`CellNode::new`]).
pub fn instance_config(instance: &str) -> Config {
    instance_config_in(instance, &crate::cell_dir::path())
}

/// The iceoryx2 configuration of an instance whose cell directory is
/// `dir`: every file iceoryx2 keeps outside `/dev/shm` lives below `dir`,
/// and all its files carry the instance prefix, so instances never see
/// each other's resources.
pub fn instance_config_in(instance: &str, dir: &std::path::Path) -> Config {
    let mut config = Config::default();
    let prefix = services::file_prefix(instance);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).expect("a validated instance name is a valid file name");
    config.global.set_root_path(&root_path(dir));
    config
}

/// `dir` as iceoryx2's root path (with the trailing `/` its default has).
pub fn root_path(dir: &std::path::Path) -> Path {
    let mut bytes = dir.as_os_str().as_encoded_bytes().to_vec();
    if !bytes.ends_with(b"/") {
        bytes.push(b'/');
    }
    Path::new(&bytes).expect("the cell directory is a valid iceoryx2 path")
}

/// Quiets iceoryx2's own console logger to errors unless `IOX2_LOG_LEVEL`
/// says otherwise (the cell reports through `tracing`).
pub fn quiet_iceoryx_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// A node of one cell instance: the factory of every port of a process.
pub struct CellNode {
    node: Node<Svc>,
    instance: String,
    dir: std::path::PathBuf,
}

impl Debug for CellNode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "CellNode({}/{})", self.instance, self.node.name())
    }
}

impl CellNode {
    /// Creates the node `name` in `instance`, in the cell directory (created
    /// or checked first: a directory of another user, or one others may
    /// write to, is refused with [`IpcError::RunDir`]). Signal handling
    /// stays with the caller (see [`crate::signals`]), never inside iceoryx2.
    pub fn new(instance: &str, name: &str) -> Result<Self, IpcError> {
        Self::new_in(instance, name, &crate::cell_dir::path())
    }

    /// As [`CellNode::new`], in the cell directory `dir` instead of this
    /// process's own (tests, tools that look at another cell directory);
    /// `dir` is checked the same way.
    pub fn new_in(instance: &str, name: &str, dir: &std::path::Path) -> Result<Self, IpcError> {
        crate::cell_dir::ensure_at(dir, crate::cell_dir::euid())?;
        let err = |reason: String| IpcError::Node {
            node: name.into(),
            reason,
        };
        let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&instance_config_in(instance, dir))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(Self {
            node,
            instance: instance.into(),
            dir: dir.to_path_buf(),
        })
    }

    /// The instance this node belongs to.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    fn service_name(&self, name: &str) -> Result<(String, ServiceName), IpcError> {
        let full = services::service_name(&self.instance, name);
        let sn = ServiceName::new(&full).map_err(|e| IpcError::Service {
            service: full.clone(),
            reason: format!("{e:?}"),
        })?;
        Ok((full, sn))
    }

    fn pubsub<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<(String, publish_subscribe::PortFactory<Svc, T, ()>), IpcError> {
        let (full, sn) = self.service_name(topic.name)?;
        let q = topic.qos;
        let service = self
            .node
            .service_builder(&sn)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .history_size(q.history)
            .subscriber_max_buffer_size(q.max_buffer)
            .subscriber_max_borrowed_samples(q.subscriber_borrowed)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: full.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok((full, service))
    }

    fn event(&self, name: &str) -> Result<(String, event::PortFactory<Svc>), IpcError> {
        let (full, sn) = self.service_name(name)?;
        let event = self
            .node
            .service_builder(&sn)
            .event()
            .max_notifiers(8)
            .max_listeners(16)
            .max_nodes(24)
            .event_id_max_value(16)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: format!("{full} (event)"),
                reason: format!("{e:?}"),
            })?;
        Ok((full, event))
    }

    /// A publisher of `topic` that never blocks.
    pub fn publisher<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Pub<T>, IpcError> {
        let (full, service) = self.pubsub(topic)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(topic.qos.publisher_loans)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| IpcError::Port {
                port: "publisher",
                service: full.clone(),
                reason: format!("{e:?}"),
            })?;
        let notifier = if topic.qos.notify {
            let (_, event) = self.event(topic.name)?;
            Some(
                event
                    .notifier_builder()
                    .create()
                    .map_err(|e| IpcError::Port {
                        port: "notifier",
                        service: full.clone(),
                        reason: format!("{e:?}"),
                    })?,
            )
        } else {
            None
        };
        Ok(Pub {
            publisher,
            notifier,
            counts: Rc::new(OutputCounters::new(topic.name)),
            first: Cell::new([None; MAX_FIRST]),
            rest_pending: Cell::new(false),
        })
    }

    /// A subscriber of `topic` (with its listener when the topic notifies)
    /// with the topic's default buffer.
    pub fn subscriber<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Sub<T>, IpcError> {
        self.subscriber_with_buffer(topic, topic.qos.subscriber_buffer)
    }

    /// A subscriber of `topic` that buffers up to `buffer` samples (at most
    /// the topic's `max_buffer`), for consumers that want every sample.
    pub fn subscriber_with_buffer<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        self.subscriber_inner(topic, buffer, true)
    }

    /// A subscriber of `topic` that buffers up to `buffer` samples (at most
    /// the topic's `max_buffer`) and has no listener, even where the topic
    /// notifies: for a client that reads at its own pace (the console), so
    /// that the publisher has no one more to wake in its cycle. What the
    /// buffer cannot hold is overwritten, oldest first, never waited for.
    pub fn subscriber_polled<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        self.subscriber_inner(topic, buffer, false)
    }

    fn subscriber_inner<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: Topic<T>,
        buffer: usize,
        listen: bool,
    ) -> Result<Sub<T>, IpcError> {
        let (full, service) = self.pubsub(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, topic.qos.max_buffer))
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: full.clone(),
                reason: format!("{e:?}"),
            })?;
        let listener = if topic.qos.notify && listen {
            let (_, event) = self.event(topic.name)?;
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| IpcError::Port {
                        port: "listener",
                        service: full.clone(),
                        reason: format!("{e:?}"),
                    })?,
            )
        } else {
            None
        };
        Ok(Sub {
            subscriber,
            listener,
            received: Cell::new(0),
            counts: Rc::new(InputCounters::new(topic.name)),
            rule: Rule::Any,
            gaps: None,
        })
    }

    fn command_factory(&self, create: bool) -> Result<CommandFactory, IpcError> {
        let (full, sn) = self.service_name(COMMAND_SERVICE)?;
        let builder = self
            .node
            .service_builder(&sn)
            .request_response::<CommandRequest, CommandResponse>()
            .enable_safe_overflow_for_requests(true)
            .enable_safe_overflow_for_responses(true)
            .max_active_requests_per_client(2)
            .max_response_buffer_size(2)
            .max_servers(1)
            .max_clients(COMMAND_MAX_CLIENTS)
            .max_nodes(COMMAND_MAX_CLIENTS + 4);
        let service_err = |reason: String| IpcError::Service {
            service: full.clone(),
            reason,
        };
        if create {
            builder
                .open_or_create()
                .map_err(|e| service_err(format!("{e:?}")))
        } else {
            builder.open().map_err(|e| match e {
                RequestResponseOpenError::DoesNotExist => IpcError::NoCell(self.instance.clone()),
                e => service_err(format!("{e:?}")),
            })
        }
    }

    /// The server side of the command channel (the launcher).
    pub fn command_server(&self) -> Result<CommandServer, IpcError> {
        let factory = self.command_factory(true)?;
        let server = factory
            .server_builder()
            .create()
            .map_err(|e| IpcError::Port {
                port: "server",
                service: COMMAND_SERVICE.into(),
                reason: format!("{e:?}"),
            })?;
        Ok(CommandServer { server })
    }

    /// The client side of the command channel (`snapcell ctl`, the console).
    /// Fails with [`IpcError::NoCell`] when no cell of this instance runs.
    pub fn command_client(&self) -> Result<CommandClient, IpcError> {
        let factory = self.command_factory(false)?;
        let client = factory
            .client_builder()
            .create()
            .map_err(|e| IpcError::Port {
                port: "client",
                service: COMMAND_SERVICE.into(),
                reason: format!("{e:?}"),
            })?;
        Ok(CommandClient {
            client,
            dir: self.dir.clone(),
            instance: self.instance.clone(),
        })
    }
}

/// The most listeners [`Pub::notify_first`] wakes first (the path's next
/// process, and its successor during a restart's overlap).
pub const MAX_FIRST: usize = 4;

/// A non-blocking publisher, optionally paired with a notifier.
pub struct Pub<T: ZeroCopySend + Debug + Copy + 'static> {
    publisher: Publisher<Svc, T, ()>,
    notifier: Option<Notifier<Svc>>,
    counts: Rc<OutputCounters>,
    /// The listeners [`Pub::notify_first`] woke, which
    /// [`Pub::notify_rest`] skips.
    first: Cell<[Option<UniqueListenerId>; MAX_FIRST]>,
    /// [`Pub::notify_first`] left listeners to [`Pub::notify_rest`].
    rest_pending: Cell<bool>,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Pub<T> {
    /// Sends `value` and wakes the listeners. Never blocks; a failure is
    /// counted (see [`Pub::failed`]) and reported as `false`.
    pub fn send(&self, value: &T) -> bool {
        self.send_reaching(value).is_some()
    }

    /// As [`Pub::send`], returning how many subscribers the sample reached
    /// (`None` when it could not be sent): a command that reached nobody
    /// was not taken.
    pub fn send_reaching(&self, value: &T) -> Option<usize> {
        let reached = crate::path_memory::ipc(|| match self.publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(*value).send().ok(),
            Err(_) => None,
        });
        if reached.is_some() {
            self.counts.on_sent();
            if let Some(n) = &self.notifier {
                // A full event buffer means the listener is already woken.
                let _ = crate::path_memory::ipc(|| n.notify());
            }
        } else {
            self.counts.on_failed();
        }
        reached
    }

    /// Publishes `value` without waking anyone (see [`Pub::notify_first`]
    /// and [`Pub::notify_rest`]); how many subscribers it reached, `None`
    /// when it could not be sent (counted as failed). Never blocks.
    pub fn publish(&self, value: &T) -> Option<usize> {
        let reached = crate::path_memory::ipc(|| match self.publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(*value).send().ok(),
            Err(_) => None,
        });
        if reached.is_some() {
            self.counts.on_sent();
        } else {
            self.counts.on_failed();
        }
        reached
    }

    /// Wakes every listener (after [`Pub::publish`]).
    pub fn notify(&self) -> usize {
        match &self.notifier {
            Some(n) => crate::path_memory::ipc(|| n.notify()).unwrap_or(0),
            None => 0,
        }
    }

    /// Wakes, now, only the listeners of processes `first` admits (by the
    /// pid of the listener's node): the path's next process. The other
    /// listeners are left to [`Pub::notify_rest`], which the caller calls
    /// once the path's hop is over. On one CPU, everything a publisher does
    /// after its notification until it waits is part of the hop, and the
    /// notification of an off-path process on another, idle CPU (the
    /// classifier's) costs an inter-processor interrupt. When no listener
    /// is admitted (the next process is down), every listener is woken now.
    /// Returns how many listeners were woken.
    pub fn notify_first(&self, first: impl Fn(u32) -> bool) -> usize {
        let Some(n) = &self.notifier else {
            return 0;
        };
        let mut ids = [None; MAX_FIRST];
        let mut woken = 0;
        crate::path_memory::ipc(|| {
            n.for_each_listener(|m, d| {
                if woken < MAX_FIRST && first(origin_pid(d.node_id)) {
                    ids[woken] = Some(d.listener_id);
                    woken += 1;
                    // A full event buffer means the listener is already woken.
                    let _ = m.notify();
                }
                CallbackProgression::Continue
            });
        });
        if woken == 0 {
            self.first.set([None; MAX_FIRST]);
            self.rest_pending.set(false);
            return crate::path_memory::ipc(|| n.notify()).unwrap_or(0);
        }
        self.first.set(ids);
        self.rest_pending.set(true);
        woken
    }

    /// Wakes the listeners [`Pub::notify_first`] left (nothing when none
    /// are left). Returns how many were woken.
    pub fn notify_rest(&self) -> usize {
        let Some(n) = &self.notifier else {
            return 0;
        };
        if !self.rest_pending.replace(false) {
            return 0;
        }
        let first = self.first.get();
        let mut woken = 0;
        crate::path_memory::ipc(|| {
            n.for_each_listener(|m, d| {
                if !first.contains(&Some(d.listener_id)) {
                    woken += 1;
                    let _ = m.notify();
                }
                CallbackProgression::Continue
            });
        });
        woken
    }

    /// Connects to subscribers and listeners that appeared (and drops the
    /// ones that left) since the last call or send. A send does this itself,
    /// but setting up a connection costs hundreds of microseconds; a cycle
    /// calls this where it has slack, so its sends stay fast.
    pub fn update_connections(&self) {
        crate::path_memory::ipc(|| {
            let _ = self.publisher.update_connections();
            if let Some(n) = &self.notifier {
                let _ = n.update_connections();
            }
        });
    }

    /// Samples sent.
    pub fn sent(&self) -> u64 {
        self.counts.sent()
    }

    /// Sends that failed (reported in heartbeats when the publisher was
    /// made by `ProcessContext::publisher` or registered with
    /// `ProcessContext::report_output`).
    pub fn failed(&self) -> u64 {
        self.counts.failed()
    }

    /// What this publisher sent and failed to send.
    pub fn counters(&self) -> &Rc<OutputCounters> {
        &self.counts
    }
}

/// Whom a subscriber takes samples from.
enum Rule {
    /// Anyone.
    Any,
    /// One process.
    Pid(u32),
    /// The process the launcher started for a source.
    Peers(Rc<Peers>, Source),
}

/// A subscriber, optionally paired with the listener that wakes it. It
/// takes samples only from the publishers its rule admits (see
/// [`crate::trust`]) and counts the rest.
pub struct Sub<T: ZeroCopySend + Debug + Copy + 'static> {
    subscriber: Subscriber<Svc, T, ()>,
    listener: Option<Listener<Svc>>,
    received: Cell<u64>,
    counts: Rc<InputCounters>,
    rule: Rule,
    gaps: Option<Gaps<T>>,
}

/// Counting of lost samples by a sequence number in the payload.
struct Gaps<T> {
    seq_of: fn(&T) -> u64,
    last: Cell<Option<u64>>,
}

/// The newest sequence number after one more sample numbered `seq`, and how
/// many were lost before it: numbers at or below the newest so far (a
/// second publisher of the same numbers during a hot swap, a restarted
/// publisher counting again) neither open nor close a gap.
fn gap(newest: Option<u64>, seq: u64) -> (u64, u64) {
    match newest {
        Some(last) if seq <= last => (last, 0),
        Some(last) => (seq, seq - last - 1),
        None => (seq, 0),
    }
}

/// The pid of the process whose node sent a sample (0 when it cannot be told).
fn origin_pid(node: iceoryx2::identifiers::UniqueNodeId) -> u32 {
    node.pid::<Svc>().map_or(0, |p| p.value() as u32)
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Sub<T> {
    /// Takes samples only from the process `pid` (the launcher, say).
    pub fn trust_only(mut self, pid: u32) -> Self {
        self.rule = Rule::Pid(pid);
        self
    }

    /// Takes samples only from the process the launcher started for `source`.
    pub fn trust(mut self, peers: Rc<Peers>, source: Source) -> Self {
        self.rule = match source {
            Source::Any => Rule::Any,
            _ => Rule::Peers(peers, source),
        };
        self
    }

    /// Counts samples lost before they could be taken: a jump of more than
    /// one in `seq_of` past the newest number accepted so far (a consumer
    /// that takes every sample of a publisher that numbers them one by one,
    /// or of answers to every state). Numbers at or below the newest (a
    /// hot swap's two publishers answering the same states, a restarted
    /// publisher counting again) open no gap.
    pub fn count_gaps(mut self, seq_of: fn(&T) -> u64) -> Self {
        self.gaps = Some(Gaps {
            seq_of,
            last: Cell::new(None),
        });
        self
    }

    /// What this subscriber took, refused and lost.
    pub fn counters(&self) -> &Rc<InputCounters> {
        &self.counts
    }

    fn admits(&self, pid: u32) -> bool {
        match &self.rule {
            Rule::Any => true,
            Rule::Pid(p) => *p == pid,
            Rule::Peers(peers, source) => peers.admits(*source, pid),
        }
    }

    /// The next sample the rule admits, with its publisher's pid; refused
    /// ones are counted and skipped. `None` when the buffer is empty (or a
    /// receive failed, which is logged).
    fn next(&self) -> Option<(u32, T)> {
        loop {
            let sample = match crate::path_memory::ipc(|| self.subscriber.receive()) {
                Ok(Some(s)) => s,
                Ok(None) => return None,
                Err(e) => {
                    self.counts.on_receive_error();
                    tracing::warn!("receive from '{}' failed: {e:?}", self.counts.topic());
                    return None;
                }
            };
            self.received.set(self.received.get() + 1);
            let pid = origin_pid(sample.header().node_id());
            if !self.admits(pid) {
                self.counts.on_foreign(pid);
                continue;
            }
            let value = *sample.payload();
            self.counts.on_accepted();
            if let Some(g) = &self.gaps {
                let (newest, lost) = gap(g.last.get(), (g.seq_of)(&value));
                g.last.set(Some(newest));
                if lost > 0 {
                    self.counts.on_dropped(lost);
                }
            }
            return Some((pid, value));
        }
    }

    /// Drains the buffer and returns the newest admitted sample, if any arrived.
    pub fn latest(&self) -> Option<T> {
        let mut last = None;
        while let Some((_, v)) = self.next() {
            last = Some(v);
        }
        last
    }

    /// Calls `f` for every buffered admitted sample, oldest first.
    pub fn for_each(&self, mut f: impl FnMut(&T)) -> usize {
        let mut n = 0;
        while let Some((_, v)) = self.next() {
            f(&v);
            n += 1;
        }
        n
    }

    /// Calls `f` with the publisher's pid and every buffered admitted
    /// sample, oldest first (for a consumer that checks the origin itself).
    pub fn for_each_from(&self, mut f: impl FnMut(u32, &T)) -> usize {
        let mut n = 0;
        while let Some((pid, v)) = self.next() {
            f(pid, &v);
            n += 1;
        }
        n
    }

    /// The listener, when the topic notifies.
    pub fn listener(&self) -> Option<&Listener<Svc>> {
        self.listener.as_ref()
    }

    /// Consumes pending wake-ups without blocking; returns how many there were.
    pub fn clear_wakeups(&self) -> u64 {
        match &self.listener {
            Some(l) => crate::path_memory::ipc(|| l.try_wait(|_| {})).unwrap_or(0),
            None => 0,
        }
    }

    /// Waits up to `timeout` for a wake-up; true if one came.
    ///
    /// iceoryx2's own `timed_wait` rests on the event socket's receive
    /// timeout, which the kernel counts in jiffies (4 ms at HZ=250): a wait
    /// of 1.5 ms for a command that never comes took 4–8 ms, and robot-io
    /// with a dead controller fell to ~80 cycles a second. This waits on the
    /// socket with `ppoll`, whose timeout is a high-resolution timer, then
    /// takes the wake-ups without blocking.
    pub fn wait_wakeup(&self, timeout: core::time::Duration) -> bool {
        let Some(l) = &self.listener else {
            return false;
        };
        // SAFETY: the descriptor of a listener this subscriber owns; it is
        // only polled, never closed or read here.
        let fd = unsafe { l.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let ready = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        ready > 0 && crate::path_memory::ipc(|| l.try_wait(|_| {})).is_ok_and(|n| n > 0)
    }

    /// The descriptor a poll waits on for this topic's wake-ups.
    pub fn wakeup_fd(&self) -> Option<i32> {
        // SAFETY: the descriptor of a listener this subscriber owns; the
        // caller only polls it.
        self.listener
            .as_ref()
            .map(|l| unsafe { l.file_descriptor().native_handle() })
    }

    /// Samples received (admitted or not).
    pub fn received(&self) -> u64 {
        self.received.get()
    }
}

/// Something that can wake the cycle loop: a subscriber with a listener.
pub trait Trigger {
    /// The listener to wait on.
    fn listener(&self) -> Option<&Listener<Svc>>;
    /// The descriptor a poll waits on for the topic's wake-ups.
    fn wakeup_fd(&self) -> Option<i32> {
        // SAFETY: the descriptor of a listener the trigger owns; only polled.
        self.listener()
            .map(|l| unsafe { l.file_descriptor().native_handle() })
    }
    /// Consumes pending wake-ups without blocking; returns how many there were.
    fn clear_wakeups(&self) -> u64;
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Trigger for Sub<T> {
    fn listener(&self) -> Option<&Listener<Svc>> {
        Sub::listener(self)
    }
    fn clear_wakeups(&self) -> u64 {
        Sub::clear_wakeups(self)
    }
}

/// The server side of the command channel.
pub struct CommandServer {
    server: iceoryx2::port::server::Server<Svc, CommandRequest, (), CommandResponse, ()>,
}

/// A request taken from the command channel, to be answered later (when the
/// files it names have been read off the supervision thread, say). Dropped
/// unanswered, the client gets no answer and times out.
pub struct PendingRequest {
    request: iceoryx2::active_request::ActiveRequest<Svc, CommandRequest, (), CommandResponse, ()>,
}

impl PendingRequest {
    /// The command line.
    pub fn line(&self) -> &str {
        self.request.payload().line.as_str()
    }

    /// Sends the answer; never blocks.
    pub fn answer(self, response: CommandResponse) {
        let _ = self.request.send_copy(response);
    }
}

impl CommandServer {
    /// The next request, if one is waiting; never blocks.
    pub fn take(&self) -> Option<PendingRequest> {
        match self.server.receive() {
            Ok(Some(request)) => Some(PendingRequest { request }),
            _ => None,
        }
    }

    /// Answers every pending request with `answer(line)`; never blocks.
    pub fn serve(&self, mut answer: impl FnMut(&str) -> CommandResponse) -> usize {
        let mut n = 0;
        while let Ok(Some(request)) = self.server.receive() {
            let line = request.payload().line;
            let response = answer(line.as_str());
            let _ = request.send_copy(response);
            n += 1;
        }
        n
    }
}

/// The client side of the command channel.
pub struct CommandClient {
    client: iceoryx2::port::client::Client<Svc, CommandRequest, (), CommandResponse, ()>,
    dir: std::path::PathBuf,
    instance: String,
}

impl CommandClient {
    /// Sends `line` and waits up to `timeout` for the answer.
    pub fn call(
        &self,
        line: &str,
        timeout: core::time::Duration,
    ) -> Result<CommandResponse, IpcError> {
        let err = |reason: String| IpcError::Command {
            line: line.into(),
            reason,
        };
        if line.len() > shared_types::FixedStr::<256>::capacity() {
            return Err(err("longer than 256 bytes".into()));
        }
        let request = CommandRequest {
            line: shared_types::FixedStr::new(line),
        };
        let pending = self
            .client
            .send_copy(request)
            .map_err(|e| err(format!("cannot send: {e:?}")))?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match pending.receive() {
                Ok(Some(response)) => {
                    // Only the launcher that holds the instance's lock
                    // answers for the cell (runtime::trust).
                    let from = origin_pid(response.header().node_id());
                    let holder =
                        crate::instance_lock::InstanceLock::holder(&self.dir, &self.instance);
                    if holder != Some(from) {
                        return Err(err(format!(
                            "the answer came from pid {from}, which is not the launcher of instance '{}' ({}): refused",
                            self.instance,
                            holder.map_or_else(
                                || "no launcher holds the instance's lock".to_string(),
                                |h| format!("the lock is held by pid {h}")
                            )
                        )));
                    }
                    return Ok(*response.payload());
                }
                Ok(None) => {}
                Err(e) => return Err(err(format!("cannot receive: {e:?}"))),
            }
            if std::time::Instant::now() >= deadline {
                return Err(err(format!(
                    "no answer within {} ms (is the launcher stalled?)",
                    timeout.as_millis()
                )));
            }
            std::thread::sleep(core::time::Duration::from_millis(2));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::gap;

    /// Feeds `seqs` through [`gap`]: the total lost.
    fn lost(seqs: &[u64]) -> u64 {
        let mut newest = None;
        let mut total = 0;
        for &s in seqs {
            let (n, l) = gap(newest, s);
            newest = Some(n);
            total += l;
        }
        total
    }

    #[test]
    fn a_polled_subscriber_has_no_listener_and_loses_the_oldest_when_full() {
        use shared_types::JointState;
        use shared_types::services::JOINT_STATE;
        let instance = format!("rt-polled-{}", std::process::id());
        let dir = std::env::temp_dir().join(&instance);
        std::fs::create_dir_all(&dir).unwrap();
        {
            let node = super::CellNode::new_in(&instance, "t", &dir).unwrap();
            let states = node.publisher(JOINT_STATE).unwrap();
            let polled = node
                .subscriber_polled(JOINT_STATE, 4)
                .unwrap()
                .count_gaps(|s| s.seq);
            let woken = node.subscriber_with_buffer(JOINT_STATE, 4).unwrap();
            assert!(polled.listener().is_none(), "no one to wake");
            assert!(woken.listener().is_some(), "the topic notifies");
            states.update_connections();
            let send = |seqs: core::ops::RangeInclusive<u64>| {
                for seq in seqs {
                    assert!(states.send(&JointState {
                        seq,
                        ..JointState::zeroed(7)
                    }));
                }
            };
            let mut got = Vec::new();
            send(1..=2);
            polled.for_each(|s| got.push(s.seq));
            // Eight more than the buffer holds: the newest four remain.
            send(3..=10);
            polled.for_each(|s| got.push(s.seq));
            assert_eq!(got, [1, 2, 7, 8, 9, 10], "in order, the oldest lost");
            assert_eq!(polled.counters().dropped(), 4, "3..=6 counted as lost");
        }
        let _ = crate::cleanup::remove_stale_in(&instance, &dir);
        let _ = std::fs::remove_dir_all(&dir);
        let prefix = shared_types::services::file_prefix(&instance);
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }

    #[test]
    fn a_jump_is_a_loss_and_numbers_already_seen_are_not() {
        assert_eq!(lost(&[1, 2, 3, 6, 7]), 2);
        // A restarted publisher counting again from 1: no loss, and no
        // false one when it passes the old newest.
        assert_eq!(lost(&[1, 2, 3, 6, 7, 1, 2, 3, 8]), 2);
        // Two publishers answering the same states (a hot swap's overlap),
        // interleaved: nothing lost.
        assert_eq!(lost(&[10, 11, 10, 12, 11, 13, 12, 13, 14]), 0);
        // The old one stops at 13, the new one goes on from 15: one lost.
        assert_eq!(lost(&[12, 12, 13, 13, 15, 16]), 1);
    }
}
