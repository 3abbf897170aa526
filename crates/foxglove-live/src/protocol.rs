//! The subset of the Foxglove WebSocket protocol v1 (`foxglove.websocket.v1`)
//! this server speaks: JSON text messages and the binary `messageData`.

use serde::{Deserialize, Serialize};

/// The WebSocket subprotocol clients must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Opcode of the binary `messageData` message.
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// Length of the `messageData` header: opcode, u32 subscription id, u64 log time.
pub const MESSAGE_DATA_HEADER_LEN: usize = 1 + 4 + 8;

/// Status levels of the `status` message.
#[derive(Debug, Clone, Copy)]
#[repr(u8)]
pub(crate) enum StatusLevel {
    #[allow(dead_code)]
    Info = 0,
    Warning = 1,
    Error = 2,
}

#[derive(Serialize)]
#[serde(rename_all = "camelCase")]
pub(crate) struct ServerInfo<'a> {
    pub op: &'static str,
    pub name: &'a str,
    pub capabilities: [&'static str; 0],
    pub supported_encodings: [&'static str; 0],
    pub metadata: &'a std::collections::BTreeMap<String, String>,
    pub session_id: &'a str,
}

#[derive(Serialize)]
#[serde(rename_all = "camelCase")]
pub(crate) struct AdvertisedChannel<'a> {
    pub id: u64,
    pub topic: &'a str,
    pub encoding: &'a str,
    pub schema_name: &'a str,
    pub schema: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schema_encoding: Option<&'a str>,
}

#[derive(Serialize)]
pub(crate) struct Advertise<'a> {
    pub op: &'static str,
    pub channels: Vec<AdvertisedChannel<'a>>,
}

#[derive(Serialize)]
#[serde(rename_all = "camelCase")]
pub(crate) struct Unadvertise {
    pub op: &'static str,
    pub channel_ids: Vec<u64>,
}

#[derive(Serialize)]
pub(crate) struct Status<'a> {
    pub op: &'static str,
    pub level: u8,
    pub message: &'a str,
}

/// A text message from a client, only the ops this server handles.
#[derive(Deserialize, Debug)]
#[serde(tag = "op", rename_all = "camelCase")]
pub(crate) enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

#[derive(Deserialize, Debug)]
#[serde(rename_all = "camelCase")]
pub(crate) struct Subscription {
    pub id: u32,
    pub channel_id: u64,
}

/// Just the `op` of a client message, to tell unknown ops from malformed ones.
#[derive(Deserialize)]
pub(crate) struct OpOnly<'a> {
    #[serde(borrow)]
    pub op: std::borrow::Cow<'a, str>,
}

pub(crate) fn status_json(level: StatusLevel, message: &str) -> String {
    serde_json::to_string(&Status {
        op: "status",
        level: level as u8,
        message,
    })
    .expect("status serializes")
}

/// Builds a `messageData` frame: opcode, subscription id, log time, payload.
pub(crate) fn message_data(subscription_id: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(MESSAGE_DATA_HEADER_LEN + payload.len());
    frame.push(OP_MESSAGE_DATA);
    frame.extend_from_slice(&subscription_id.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_layout() {
        let f = message_data(0x0403_0201, 0x0c0b_0a09_0807_0605, b"xy");
        assert_eq!(f, [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, b'x', b'y']);
    }

    #[test]
    fn client_ops_parse() {
        let s: ClientOp =
            serde_json::from_str(r#"{"op":"subscribe","subscriptions":[{"id":3,"channelId":7}]}"#)
                .unwrap();
        assert!(
            matches!(s, ClientOp::Subscribe { ref subscriptions } if subscriptions[0].id == 3 && subscriptions[0].channel_id == 7)
        );
        let u: ClientOp =
            serde_json::from_str(r#"{"op":"unsubscribe","subscriptionIds":[1,2]}"#).unwrap();
        assert!(
            matches!(u, ClientOp::Unsubscribe { ref subscription_ids } if subscription_ids == &[1, 2])
        );
    }
}
