//! The `foxglove.websocket.v1` messages the bridge sends and understands,
//! built with the Foxglove SDK's own protocol types.

use std::collections::HashMap;

use foxglove::ws_protocol::client::ClientMessage;
use foxglove::ws_protocol::schema::Schema;
use foxglove::ws_protocol::server::{Advertise, Channel, MessageData, ServerInfo, Status};
use foxglove::ws_protocol::{BinaryMessage, JsonMessage};
use topic_json::{MESSAGE_ENCODING, N_TOPICS, SCHEMA_ENCODING, TOPICS};

/// The WebSocket subprotocol a client must ask for.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The channel id of topic `i` (in [`TOPICS`] order): ids start at 1.
pub fn channel_id(topic: usize) -> u64 {
    topic as u64 + 1
}

/// The topic of a channel id, if it is one of the cell's.
pub fn topic_of(channel_id: u64) -> Option<usize> {
    (1..=N_TOPICS as u64)
        .contains(&channel_id)
        .then(|| channel_id as usize - 1)
}

/// `serverInfo`: the bridge's name, no capabilities (read-only), and the
/// cell's facts as metadata.
pub fn server_info(name: &str, session_id: &str, metadata: HashMap<String, String>) -> String {
    ServerInfo::new(name)
        .with_session_id(session_id)
        .with_metadata(metadata)
        .to_string()
}

/// `advertise` of the topics `advertised` (per topic, in [`TOPICS`]
/// order), each with its JSON Schema as the recordings have it.
pub fn advertise(advertised: &[bool; N_TOPICS]) -> String {
    let schemas = topic_json::schemas();
    let channels = schemas
        .into_iter()
        .enumerate()
        .filter(|(i, _)| advertised[*i])
        .map(|(i, (name, data))| {
            Channel::builder(channel_id(i), TOPICS[i], MESSAGE_ENCODING)
                .with_schema(Schema::new(name, SCHEMA_ENCODING, data))
                .build()
                .expect("a JSON Schema is UTF-8")
        });
    Advertise::new(channels).to_string()
}

/// The binary `messageData` of one message for one subscription.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    MessageData::new(subscription, log_time_ns, payload).to_bytes()
}

/// A `status` warning.
pub fn warning(message: &str) -> String {
    Status::warning(message).to_string()
}

/// A `status` error.
pub fn error(message: &str) -> String {
    Status::error(message).to_string()
}

/// What a client asked, as far as the bridge acts on it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `subscribe`: (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u64)>),
    /// `unsubscribe`: subscription ids.
    Unsubscribe(Vec<u32>),
    /// An operation the bridge does not offer (it advertised none): its name.
    Unsupported(&'static str),
    /// Not a message of the protocol: why.
    Invalid(String),
}

/// Parses a client's text message.
pub fn parse(text: &str) -> Request {
    match ClientMessage::parse_json(text) {
        Ok(ClientMessage::Subscribe(s)) => Request::Subscribe(
            s.subscriptions
                .iter()
                .map(|x| (x.id, x.channel_id))
                .collect(),
        ),
        Ok(ClientMessage::Unsubscribe(u)) => Request::Unsubscribe(u.subscription_ids),
        Ok(other) => Request::Unsupported(op_name(&other)),
        Err(e) => Request::Invalid(e.to_string()),
    }
}

fn op_name(m: &ClientMessage<'_>) -> &'static str {
    match m {
        ClientMessage::Subscribe(_) => "subscribe",
        ClientMessage::Unsubscribe(_) => "unsubscribe",
        ClientMessage::Advertise(_) => "advertise (client publishing)",
        ClientMessage::Unadvertise(_) => "unadvertise",
        ClientMessage::MessageData(_) => "client message data",
        ClientMessage::GetParameters(_) => "getParameters",
        ClientMessage::SetParameters(_) => "setParameters",
        ClientMessage::SubscribeParameterUpdates(_) => "subscribeParameterUpdates",
        ClientMessage::UnsubscribeParameterUpdates(_) => "unsubscribeParameterUpdates",
        ClientMessage::ServiceCallRequest(_) => "service call",
        ClientMessage::SubscribeConnectionGraph => "subscribeConnectionGraph",
        ClientMessage::UnsubscribeConnectionGraph => "unsubscribeConnectionGraph",
        ClientMessage::FetchAsset(_) => "fetchAsset",
        ClientMessage::PlaybackControlRequest(_) => "playback control",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    #[test]
    fn the_advertisement_carries_the_recordings_schemas() {
        let mut on = [true; N_TOPICS];
        on[1] = false;
        let v: Value = serde_json::from_str(&advertise(&on)).unwrap();
        assert_eq!(v["op"], "advertise");
        let channels = v["channels"].as_array().unwrap();
        assert_eq!(channels.len(), N_TOPICS - 1);
        let schemas = topic_json::schemas();
        for ch in channels {
            let id = ch["id"].as_u64().unwrap();
            let i = topic_of(id).unwrap();
            assert_ne!(i, 1, "not advertised");
            assert_eq!(ch["topic"], TOPICS[i]);
            assert_eq!(ch["encoding"], "json");
            assert_eq!(ch["schemaEncoding"], "jsonschema");
            assert_eq!(ch["schemaName"], schemas[i].0);
            assert_eq!(ch["schema"].as_str().unwrap().as_bytes(), schemas[i].1);
        }
        assert_eq!(topic_of(0), None);
        assert_eq!(topic_of(N_TOPICS as u64 + 1), None);
    }

    #[test]
    fn message_data_is_opcode_subscription_time_payload() {
        let b = message_data(7, 0x0102_0304_0506_0708, b"{}");
        assert_eq!(b[0], 1);
        assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
        assert_eq!(
            u64::from_le_bytes(b[5..13].try_into().unwrap()),
            0x0102_0304_0506_0708
        );
        assert_eq!(&b[13..], b"{}");
    }

    #[test]
    fn server_info_and_status_are_json_ops() {
        let v: Value =
            serde_json::from_str(&server_info("snapcell x", "s1", HashMap::new())).unwrap();
        assert_eq!(v["op"], "serverInfo");
        assert_eq!(v["name"], "snapcell x");
        assert_eq!(v["sessionId"], "s1");
        assert_eq!(v["capabilities"].as_array().unwrap().len(), 0);
        let v: Value = serde_json::from_str(&warning("no")).unwrap();
        assert_eq!(
            (v["op"].as_str(), v["level"].as_u64()),
            (Some("status"), Some(1))
        );
        let v: Value = serde_json::from_str(&error("no")).unwrap();
        assert_eq!(v["level"], 2);
    }

    #[test]
    fn client_requests_are_parsed() {
        assert_eq!(
            parse(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":1},{"id":5,"channelId":3}]}"#
            ),
            Request::Subscribe(vec![(0, 1), (5, 3)])
        );
        assert_eq!(
            parse(r#"{"op":"unsubscribe","subscriptionIds":[5]}"#),
            Request::Unsubscribe(vec![5])
        );
        assert_eq!(
            parse(r#"{"op":"getParameters","parameterNames":[]}"#),
            Request::Unsupported("getParameters")
        );
        assert!(matches!(parse("{"), Request::Invalid(_)));
        assert!(matches!(parse(r#"{"op":"fly"}"#), Request::Invalid(_)));
    }
}
