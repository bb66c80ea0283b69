//! `[foxglove]`: the Foxglove live bridge's server (the process of role
//! `foxglove`; its `[processes.NAME] enabled` switches it on).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad};
use crate::topics::{PERIODIC, TOPICS, index};

/// The Foxglove bridge: where it listens, what it sends, and how much a
/// slow viewer may hold before the bridge drops (and counts) its messages.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveSection {
    /// IP address to listen on: `127.0.0.1` (this PC only, the default),
    /// `0.0.0.0` (every interface), `::1`, ...
    #[serde(default = "default_address")]
    pub address: String,
    /// TCP port (0: any free port, named in the bridge's status).
    #[serde(default = "default_port")]
    pub port: u16,
    /// The topics advertised (default: every topic of the cell).
    #[serde(default = "default_topics")]
    pub topics: Vec<String>,
    /// Per periodic topic, the rate it is sent at (Hz): a divisor of
    /// `cell.rate_hz`, every Nth cycle (by its state's `seq`). A topic not
    /// named goes at the full rate.
    #[serde(default)]
    pub rate_hz: BTreeMap<String, u32>,
    /// Messages queued per viewer (16..=65536); a viewer that falls this
    /// far behind loses its oldest messages, counted.
    #[serde(default = "default_client_queue")]
    pub client_queue: u32,
    /// The socket's send buffer per viewer (KiB, 4..=16384): what the
    /// kernel holds for a viewer that reads nothing before its queue
    /// starts to drop, and so how stale the view of a slow viewer gets.
    #[serde(default = "default_send_buffer")]
    pub send_buffer_kib: u32,
    /// A viewer whose socket takes nothing for this long (s, 1..=3600) is
    /// disconnected (a vanished viewer whose connection never closed).
    #[serde(default = "default_client_timeout")]
    pub client_timeout_s: u32,
    /// Viewers served at once (1..=64); one more is turned away.
    #[serde(default = "default_max_clients")]
    pub max_clients: u32,
}

impl Default for FoxgloveSection {
    fn default() -> Self {
        Self {
            address: default_address(),
            port: default_port(),
            topics: default_topics(),
            rate_hz: BTreeMap::new(),
            client_queue: default_client_queue(),
            send_buffer_kib: default_send_buffer(),
            client_timeout_s: default_client_timeout(),
            max_clients: default_max_clients(),
        }
    }
}

impl FoxgloveSection {
    /// Per topic (in [`TOPICS`] order): sent at every Nth cycle, `None`
    /// when not advertised.
    pub fn every(&self, cell_rate_hz: u32) -> [Option<u64>; TOPICS.len()] {
        std::array::from_fn(|i| {
            self.topics.iter().any(|t| t == TOPICS[i]).then(|| {
                self.rate_hz
                    .get(TOPICS[i])
                    .map_or(1, |&r| u64::from(cell_rate_hz / r.max(1)).max(1))
            })
        })
    }
}

fn default_address() -> String {
    "127.0.0.1".into()
}
fn default_port() -> u16 {
    8765
}
fn default_topics() -> Vec<String> {
    TOPICS.iter().map(|t| t.to_string()).collect()
}
fn default_client_queue() -> u32 {
    1000
}
fn default_send_buffer() -> u32 {
    64
}
fn default_client_timeout() -> u32 {
    10
}
fn default_max_clients() -> u32 {
    8
}

/// The rules of `[foxglove]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let f = &cfg.foxglove;
    if f.address.parse::<std::net::IpAddr>().is_err() {
        return bad(
            "foxglove.address",
            format!(
                "'{}' is not an IP address (e.g. 127.0.0.1, 0.0.0.0, ::1)",
                f.address
            ),
        );
    }
    if f.topics.is_empty() {
        return bad("foxglove.topics", "names no topic");
    }
    for (i, t) in f.topics.iter().enumerate() {
        if index(t).is_none() {
            return bad(
                format!("foxglove.topics[{i}]"),
                format!("unknown topic '{t}'; the cell's are {}", TOPICS.join(", ")),
            );
        }
        if f.topics[..i].contains(t) {
            return bad(format!("foxglove.topics[{i}]"), format!("'{t}' twice"));
        }
    }
    let cell_rate = cfg.cell.rate_hz;
    for (t, &r) in &f.rate_hz {
        let key = format!("foxglove.rate_hz.\"{t}\"");
        let Some(i) = index(t) else {
            return bad(
                key,
                format!("unknown topic '{t}'; the cell's are {}", TOPICS.join(", ")),
            );
        };
        if !PERIODIC[i] {
            return bad(
                key,
                format!("'{t}' is an event topic: it is always sent whole"),
            );
        }
        if !f.topics.contains(t) {
            return bad(key, format!("'{t}' is not in foxglove.topics"));
        }
        if r == 0 || r > cell_rate || !cell_rate.is_multiple_of(r) {
            return bad(
                key,
                format!(
                    "{r} Hz must divide cell.rate_hz ({cell_rate} Hz): the bridge sends every Nth cycle"
                ),
            );
        }
    }
    for (key, v, lo, hi) in [
        ("foxglove.client_queue", f.client_queue, 16, 65_536),
        ("foxglove.send_buffer_kib", f.send_buffer_kib, 4, 16_384),
        ("foxglove.client_timeout_s", f.client_timeout_s, 1, 3600),
        ("foxglove.max_clients", f.max_clients, 1, 64),
    ] {
        if !(lo..=hi).contains(&v) {
            return bad(key, format!("{v} is out of range {lo}..={hi}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::testing::{BASE, accepted, assert_rules, with};
    use crate::topics::TOPICS;

    #[test]
    fn the_defaults_serve_every_topic_at_full_rate_on_loopback() {
        let f = accepted(BASE).foxglove;
        assert_eq!((f.address.as_str(), f.port), ("127.0.0.1", 8765));
        assert_eq!(f.topics, TOPICS);
        assert_eq!(f.every(250), [Some(1); 6]);
        let f = accepted(&with(
            "[foxglove]\nport = 0\ntopics = [\"/joint_state\", \"/snap_detection\"]\nrate_hz = { \"/joint_state\" = 50 }",
        ))
        .foxglove;
        assert_eq!(f.port, 0);
        assert_eq!(f.every(250), [Some(5), None, None, Some(1), None, None]);
    }

    #[test]
    fn bad_values_name_their_key() {
        assert_rules(&[
            (
                with("[foxglove]\naddress = \"localhost\""),
                "foxglove.address",
                "'localhost' is not an IP address",
            ),
            (
                with("[foxglove]\ntopics = []"),
                "foxglove.topics",
                "names no topic",
            ),
            (
                with("[foxglove]\ntopics = [\"/joint_state\", \"/jointstate\"]"),
                "foxglove.topics[1]",
                "unknown topic '/jointstate'; the cell's are /joint_state, ",
            ),
            (
                with("[foxglove]\ntopics = [\"/joint_state\", \"/joint_state\"]"),
                "foxglove.topics[1]",
                "twice",
            ),
            (
                with("[foxglove]\nrate_hz = { \"/joint_state\" = 60 }"),
                "foxglove.rate_hz.\"/joint_state\"",
                "60 Hz must divide cell.rate_hz (250 Hz)",
            ),
            (
                with("[foxglove]\nrate_hz = { \"/joint_state\" = 0 }"),
                "foxglove.rate_hz.\"/joint_state\"",
                "must divide",
            ),
            (
                with("[foxglove]\nrate_hz = { \"/press_result\" = 1 }"),
                "foxglove.rate_hz.\"/press_result\"",
                "an event topic",
            ),
            (
                with("[foxglove]\nrate_hz = { \"/x\" = 1 }"),
                "foxglove.rate_hz.\"/x\"",
                "unknown topic '/x'",
            ),
            (
                with(
                    "[foxglove]\ntopics = [\"/joint_state\"]\nrate_hz = { \"/joint_command\" = 50 }",
                ),
                "foxglove.rate_hz.\"/joint_command\"",
                "not in foxglove.topics",
            ),
            (
                with("[foxglove]\nclient_queue = 8"),
                "foxglove.client_queue",
                "8 is out of range 16..=65536",
            ),
            (
                with("[foxglove]\nsend_buffer_kib = 0"),
                "foxglove.send_buffer_kib",
                "out of range",
            ),
            (
                with("[foxglove]\nclient_timeout_s = 0"),
                "foxglove.client_timeout_s",
                "out of range",
            ),
            (
                with("[foxglove]\nmax_clients = 100"),
                "foxglove.max_clients",
                "out of range",
            ),
            (with("[foxglove]\nport = 70000"), "foxglove.port", ""),
            (
                with("[foxglove]\nprot = 1"),
                "foxglove.prot",
                "unknown field",
            ),
        ]);
    }
}
