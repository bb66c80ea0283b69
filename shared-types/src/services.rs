//! Service names and quality of service, in one place.
//!
//! iceoryx2's defaults are not what the cell needs (2 publishers, 8
//! subscribers, back-pressure that blocks a publisher behind a stalled
//! subscriber). Every value is set explicitly here and every process opens
//! its services through these definitions.

use core::marker::PhantomData;

use crate::samples::*;

/// How a topic is consumed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceKind {
    /// Subscribers want the newest sample only (the 250 Hz path).
    Latest,
    /// Subscribers want every sample, but a slow subscriber loses the oldest
    /// rather than blocking the publisher (logger, supervisor).
    Stream,
}

/// Quality of service of a publish-subscribe topic and its paired event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// How the topic is consumed.
    pub kind: ServiceKind,
    /// Samples a late-joining subscriber receives.
    pub history: usize,
    /// Samples buffered per subscriber by default; the oldest is overwritten when full.
    pub subscriber_buffer: usize,
    /// The largest buffer a subscriber may ask for (a logger that wants
    /// every sample of a 250 Hz topic asks for more than the default).
    pub max_buffer: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_borrowed: usize,
    /// Samples a publisher may loan at once.
    pub publisher_loans: usize,
    /// Publishers allowed (a restarted process briefly overlaps its dead self).
    pub max_publishers: usize,
    /// Subscribers allowed.
    pub max_subscribers: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
    /// Whether a paired event service wakes subscribers after each send.
    pub notify: bool,
}

impl Qos {
    /// For samples where only the newest matters.
    pub const fn latest() -> Self {
        Self {
            kind: ServiceKind::Latest,
            history: 1,
            subscriber_buffer: 2,
            max_buffer: 256,
            subscriber_borrowed: 2,
            publisher_loans: 2,
            max_publishers: 4,
            max_subscribers: 16,
            max_nodes: 24,
            notify: true,
        }
    }

    /// For samples every one of which a subscriber wants (within its buffer).
    pub const fn stream(buffer: usize) -> Self {
        Self {
            kind: ServiceKind::Stream,
            history: 0,
            subscriber_buffer: buffer,
            max_buffer: buffer,
            subscriber_borrowed: 2,
            publisher_loans: 2,
            max_publishers: 4,
            max_subscribers: 16,
            max_nodes: 24,
            notify: false,
        }
    }

    /// Same QoS with a different publisher count.
    pub const fn with_publishers(mut self, n: usize) -> Self {
        self.max_publishers = n;
        self
    }

    /// Same QoS with or without a paired event.
    pub const fn with_notify(mut self, notify: bool) -> Self {
        self.notify = notify;
        self
    }

    /// Same QoS with a history for late joiners.
    pub const fn with_history(mut self, history: usize) -> Self {
        self.history = history;
        self
    }
}

/// A typed topic: its name inside an instance and its QoS.
#[derive(Debug)]
pub struct Topic<T> {
    /// Name below `snapcell/<instance>/`.
    pub name: &'static str,
    /// Quality of service.
    pub qos: Qos,
    _payload: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    /// Defines a topic.
    pub const fn new(name: &'static str, qos: Qos) -> Self {
        Self {
            name,
            qos,
            _payload: PhantomData,
        }
    }

    /// The full iceoryx2 service name of this topic in `instance`.
    pub fn service_name(&self, instance: &str) -> String {
        service_name(instance, self.name)
    }
}

/// The full service name of `name` in `instance`.
pub fn service_name(instance: &str, name: &str) -> String {
    format!("snapcell/{instance}/{name}")
}

/// The measured state, 250 Hz; wakes dmp (and anyone who listens).
pub const JOINT_STATE: Topic<JointState> = Topic::new("joint_state", Qos::latest());
/// The motion reference; wakes the controller.
pub const MOTION_REFERENCE: Topic<MotionReference> = Topic::new("motion_reference", Qos::latest());
/// The acceleration command; wakes robot-io.
pub const JOINT_COMMAND: Topic<JointCommand> = Topic::new("joint_command", Qos::latest());
/// Snap-fit decisions (off the path).
pub const SNAP_DETECTION: Topic<SnapDetection> =
    Topic::new("snap_detection", Qos::latest().with_publishers(8));
/// The simulated part's ground truth (robot-io's sim arm; rare events).
pub const SNAP_TRUTH: Topic<SnapTruth> =
    Topic::new("snap_truth", Qos::stream(64).with_notify(false));
/// How each press step ended (dmp; rare events).
pub const PRESS_RESULT: Topic<PressResult> =
    Topic::new("press_result", Qos::stream(64).with_notify(false));
/// The task sequence's current step (dmp, at a change; history 1 for
/// late joiners).
pub const TASK_STEP: Topic<TaskStep> = Topic::new("task_step", Qos::latest().with_notify(false));
/// robot-io's cycle statistics, a few times a second (history 1 for late joiners).
pub const CYCLE_STATS: Topic<CycleStats> =
    Topic::new("cycle_stats", Qos::latest().with_notify(false));
/// robot-io's state→command latency histogram (with the statistics).
pub const LATENCY_HISTOGRAM: Topic<LatencyHistogram> =
    Topic::new("latency_histogram", Qos::latest().with_notify(false));
/// robot-io's deadline misses, one sample each, as they happen (rare; the
/// buffer holds a burst of a safe stop's worth).
pub const PATH_MISS: Topic<PathMiss> = Topic::new("path_miss", Qos::stream(64));
/// Heartbeats of every process to the launcher.
pub const HEARTBEAT: Topic<Heartbeat> = Topic::new(
    "heartbeat",
    Qos::stream(64).with_publishers(2 * crate::MAX_PROCESSES),
);
/// robot-io's lead-through state, at every change and with its heartbeat
/// (history 1 for late joiners).
pub const DEMO_STATUS: Topic<DemoStatus> =
    Topic::new("demo_status", Qos::latest().with_notify(false));
/// The logger's recordings, at every change and with its heartbeat
/// (history 1 for late joiners).
pub const RECORDING_STATUS: Topic<RecordingStatus> =
    Topic::new("recording_status", Qos::latest().with_notify(false));
/// The cell status, published by the launcher.
pub const CELL_STATUS: Topic<CellStatus> =
    Topic::new("cell_status", Qos::latest().with_notify(false));

/// Run-time commands from the launcher to the processes (every one matters).
pub const CELL_COMMAND: Topic<CellCommand> = Topic::new("cell_command", Qos::stream(16));

/// The request-response service of `snapcell ctl`.
pub const COMMAND_SERVICE: &str = "command";
/// Clients of the command service at once.
pub const COMMAND_MAX_CLIENTS: usize = 16;

/// Checks an instance name: 1 to 32 characters of `a-z`, `0-9`, `-`, `_`
/// (the config's rule, one definition for both).
pub use cell_config::validate_instance;

/// The prefix of every file iceoryx2 creates for `instance` (in `/dev/shm`
/// and below its root path), so that one instance's leftovers can be found
/// and removed without touching another's.
pub fn file_prefix(instance: &str) -> String {
    format!("snapcell_{instance}_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_names() {
        assert!(validate_instance("cell-1_a").is_ok());
        assert!(validate_instance("").is_err());
        assert!(validate_instance("Cell").unwrap_err().contains("'C'"));
        assert!(validate_instance(&"a".repeat(33)).is_err());
        assert_eq!(JOINT_STATE.service_name("x"), "snapcell/x/joint_state");
    }
}
