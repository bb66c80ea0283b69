//! The viewers: each one's subscriptions, bounded queue and counters, and
//! the fan-out of one encoded message to every viewer subscribed to it.
//!
//! A viewer's queue holds at most `capacity` messages; a message for a full
//! queue pushes out the oldest one, which is counted as dropped for that
//! viewer (a live view wants the newest data). The fan-out never waits.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use tokio::sync::Notify;
use topic_json::N_TOPICS;

use crate::protocol::{message_data, topic_of};

/// What one viewer was sent and lost.
#[derive(Debug, Default)]
pub struct ClientCounters {
    /// Messages written to its socket.
    pub sent: AtomicU64,
    /// Messages dropped from its full queue.
    pub dropped: AtomicU64,
    /// False once it left (or was disconnected).
    pub open: AtomicBool,
}

/// A connected viewer.
#[derive(Debug)]
pub struct Client {
    /// Its address (the status names a viewer by its port).
    pub peer: SocketAddr,
    /// Its counters (kept in the status after it leaves).
    pub counters: Arc<ClientCounters>,
    /// Per topic, its subscription id (at most one per topic).
    subs: Mutex<[Option<u32>; N_TOPICS]>,
    queue: Mutex<VecDeque<Vec<u8>>>,
    capacity: usize,
    ready: Notify,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding one of these locks leaves consistent data
    // (plain values), so a poisoned lock is used as it is.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Client {
    /// A viewer at `peer` whose queue holds `capacity` messages.
    pub fn new(peer: SocketAddr, capacity: usize) -> Self {
        let counters = Arc::new(ClientCounters::default());
        counters.open.store(true, Ordering::Relaxed);
        Self {
            peer,
            counters,
            subs: Mutex::new([None; N_TOPICS]),
            queue: Mutex::new(VecDeque::with_capacity(capacity)),
            capacity: capacity.max(1),
            ready: Notify::new(),
        }
    }

    /// Subscribes `subscription` to `channel`; why not, if it cannot.
    pub fn subscribe(&self, subscription: u32, channel: u64) -> Result<(), String> {
        let Some(topic) = topic_of(channel) else {
            return Err(format!("no channel {channel}"));
        };
        let mut subs = lock(&self.subs);
        if subs.contains(&Some(subscription)) {
            return Err(format!("subscription {subscription} is taken"));
        }
        match subs[topic] {
            Some(other) => Err(format!(
                "channel {channel} is subscribed already (subscription {other})"
            )),
            None => {
                subs[topic] = Some(subscription);
                Ok(())
            }
        }
    }

    /// Ends `subscription`; false if it was none of this viewer's.
    pub fn unsubscribe(&self, subscription: u32) -> bool {
        let mut subs = lock(&self.subs);
        match subs.iter_mut().find(|s| **s == Some(subscription)) {
            Some(s) => {
                *s = None;
                true
            }
            None => false,
        }
    }

    /// Its subscription to `topic`, if any.
    pub fn subscription(&self, topic: usize) -> Option<u32> {
        lock(&self.subs)[topic]
    }

    /// Queues a binary message, pushing out (and counting) the oldest one
    /// of a full queue. Never waits.
    pub fn push(&self, message: Vec<u8>) {
        {
            let mut q = lock(&self.queue);
            if q.len() >= self.capacity {
                q.pop_front();
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
            q.push_back(message);
        }
        self.ready.notify_one();
    }

    /// The oldest queued message, if any.
    pub fn pop(&self) -> Option<Vec<u8>> {
        lock(&self.queue).pop_front()
    }

    /// The oldest queued message, waiting for one.
    pub async fn next(&self) -> Vec<u8> {
        loop {
            if let Some(m) = self.pop() {
                return m;
            }
            self.ready.notified().await;
        }
    }

    /// Messages queued now.
    pub fn queued(&self) -> usize {
        lock(&self.queue).len()
    }
}

/// How many viewers the status line lists one by one (the newest).
pub const LISTED: usize = 3;

/// Every viewer, and the totals the status reports.
#[derive(Debug, Default)]
pub struct Hub {
    clients: Mutex<Vec<Arc<Client>>>,
    /// The newest viewers' counters, open or gone (for the status line).
    recent: Mutex<VecDeque<(u16, Arc<ClientCounters>)>>,
    /// Sent and dropped by viewers that left.
    gone_sent: AtomicU64,
    gone_dropped: AtomicU64,
    /// Viewers served since the start.
    pub served: AtomicU64,
    /// Viewers turned away (too many, or no `foxglove.websocket.v1`).
    pub refused: AtomicU64,
    /// Viewers disconnected because their socket took nothing for
    /// `client_timeout_s`.
    pub timed_out: AtomicU64,
}

/// The totals of the status line.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Totals {
    /// Viewers connected now.
    pub clients: usize,
    /// Messages written to sockets.
    pub sent: u64,
    /// Messages dropped from full viewer queues.
    pub dropped: u64,
}

impl Hub {
    /// Adds a viewer, or `None` when `max` are connected already.
    pub fn add(&self, peer: SocketAddr, capacity: usize, max: usize) -> Option<Arc<Client>> {
        let mut clients = lock(&self.clients);
        if clients.len() >= max {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        let c = Arc::new(Client::new(peer, capacity));
        clients.push(Arc::clone(&c));
        let mut recent = lock(&self.recent);
        recent.push_back((peer.port(), Arc::clone(&c.counters)));
        if recent.len() > LISTED {
            recent.pop_front();
        }
        self.served.fetch_add(1, Ordering::Relaxed);
        Some(c)
    }

    /// Removes a viewer that left; its counts stay in the totals.
    pub fn remove(&self, client: &Arc<Client>) {
        let mut clients = lock(&self.clients);
        if let Some(i) = clients.iter().position(|c| Arc::ptr_eq(c, client)) {
            clients.swap_remove(i);
            let c = &client.counters;
            c.open.store(false, Ordering::Relaxed);
            self.gone_sent
                .fetch_add(c.sent.load(Ordering::Relaxed), Ordering::Relaxed);
            self.gone_dropped
                .fetch_add(c.dropped.load(Ordering::Relaxed), Ordering::Relaxed);
        }
    }

    /// Whether any viewer is subscribed to `topic`.
    pub fn wanted(&self, topic: usize) -> bool {
        lock(&self.clients)
            .iter()
            .any(|c| c.subscription(topic).is_some())
    }

    /// Queues one encoded message of `topic` for every viewer subscribed
    /// to it; returns how many.
    pub fn publish(&self, topic: usize, log_time_ns: u64, payload: &[u8]) -> usize {
        let clients = lock(&self.clients);
        let mut n = 0;
        for c in clients.iter() {
            if let Some(sub) = c.subscription(topic) {
                c.push(message_data(sub, log_time_ns, payload));
                n += 1;
            }
        }
        n
    }

    /// Connected viewers, and the messages sent and dropped by all, gone
    /// ones included.
    pub fn totals(&self) -> Totals {
        let clients = lock(&self.clients);
        let (mut sent, mut dropped) = (
            self.gone_sent.load(Ordering::Relaxed),
            self.gone_dropped.load(Ordering::Relaxed),
        );
        for c in clients.iter() {
            sent += c.counters.sent.load(Ordering::Relaxed);
            dropped += c.counters.dropped.load(Ordering::Relaxed);
        }
        Totals {
            clients: clients.len(),
            sent,
            dropped,
        }
    }

    /// The newest viewers (at most [`LISTED`]): their port, sent, dropped,
    /// and whether still connected.
    pub fn recent(&self) -> Vec<(u16, u64, u64, bool)> {
        lock(&self.recent)
            .iter()
            .map(|(port, c)| {
                (
                    *port,
                    c.sent.load(Ordering::Relaxed),
                    c.dropped.load(Ordering::Relaxed),
                    c.open.load(Ordering::Relaxed),
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn a_full_queue_drops_its_oldest_message_and_counts_it() {
        let c = Client::new(peer(1), 3);
        for i in 0..5u8 {
            c.push(vec![i]);
        }
        assert_eq!(c.counters.dropped.load(Ordering::Relaxed), 2);
        assert_eq!(c.queued(), 3);
        assert_eq!(
            (c.pop(), c.pop(), c.pop(), c.pop()),
            (Some(vec![2]), Some(vec![3]), Some(vec![4]), None)
        );
    }

    #[test]
    fn subscriptions_are_one_per_topic_and_unique() {
        let c = Client::new(peer(1), 4);
        assert_eq!(c.subscribe(0, 1), Ok(()));
        assert!(
            c.subscribe(1, 1)
                .unwrap_err()
                .contains("subscribed already")
        );
        assert!(c.subscribe(0, 2).unwrap_err().contains("taken"));
        assert!(c.subscribe(2, 99).unwrap_err().contains("no channel 99"));
        assert_eq!(c.subscription(0), Some(0));
        assert!(c.unsubscribe(0));
        assert!(!c.unsubscribe(0));
        assert_eq!(c.subscription(0), None);
    }

    #[test]
    fn a_message_goes_to_the_subscribed_viewers_only_and_counts_survive_a_leave() {
        let hub = Hub::default();
        let a = hub.add(peer(1000), 2, 2).unwrap();
        let b = hub.add(peer(1001), 2, 2).unwrap();
        assert!(hub.add(peer(1002), 2, 2).is_none(), "two at most");
        assert_eq!(hub.refused.load(Ordering::Relaxed), 1);
        a.subscribe(9, 1).unwrap();
        assert!(hub.wanted(0));
        assert!(!hub.wanted(1));
        for _ in 0..3 {
            assert_eq!(hub.publish(0, 42, b"{}"), 1);
        }
        assert_eq!(hub.publish(1, 42, b"{}"), 0);
        assert_eq!(b.queued(), 0);
        let m = a.pop().unwrap();
        assert_eq!(m, message_data(9, 42, b"{}"));
        a.counters.sent.fetch_add(1, Ordering::Relaxed);
        assert_eq!(
            hub.totals(),
            Totals {
                clients: 2,
                sent: 1,
                dropped: 1
            }
        );
        hub.remove(&a);
        assert_eq!(
            hub.totals(),
            Totals {
                clients: 1,
                sent: 1,
                dropped: 1
            }
        );
        assert_eq!(hub.recent(), vec![(1000, 1, 1, false), (1001, 0, 0, true)]);
        // A third viewer now fits.
        assert!(hub.add(peer(1003), 2, 2).is_some());
        assert_eq!(hub.served.load(Ordering::Relaxed), 3);
    }
}
