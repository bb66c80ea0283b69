//! The Foxglove live bridge: serves the cell's topics to Foxglove (the app,
//! or any client of the `foxglove.websocket.v1` protocol) while the cell
//! runs, with the same topics, schema names, JSON Schemas and messages as
//! the logger's MCAP recordings ([`topic_json`]), so a layout made on a
//! recording works live.
//!
//! Best effort, off the 250 Hz path, like the logger: the process drains
//! its iceoryx2 subscribers on a timer and hands each sample (a `Copy`
//! struct) to the server thread through a bounded queue, never waiting; a
//! full queue drops and counts (`busy`). The server thread (a tokio
//! current-thread runtime) encodes each sample once and puts it into every
//! subscribed viewer's own bounded queue; a viewer that falls behind loses
//! its oldest messages, counted per viewer (`drop`), and one whose socket
//! takes nothing for `client_timeout_s` is disconnected. No viewer can slow
//! the drain, and so none can slow the cell.
//!
//! Why the bridge serves the connections itself rather than through the
//! SDK's `WebSocketServer`: that server also queues per client and drops
//! the oldest message of a full queue, but it does not count what it drops
//! (it logs a line at most every 30 s), and the bridge must say how many
//! messages each slow viewer lost. So the protocol's messages are the
//! SDK's own types ([`protocol`], from `foxglove::ws_protocol`), and the
//! connections, queues and counters are the bridge's ([`hub`],
//! [`server`]).
//!
//! The bridge is read-only: it advertises no parameters and no services.
//! The only commands a viewer could send would be `ctl` commands, and the
//! network gets no command path unless one is configured with access
//! control (the zenoh bridge's job, issue 13 item 2).

pub mod hub;
pub mod program;
pub mod protocol;
pub mod server;
