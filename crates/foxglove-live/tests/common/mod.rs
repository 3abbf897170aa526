//! A small Foxglove WebSocket client for the tests, on tokio-tungstenite.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

pub const TIMEOUT: Duration = Duration::from_secs(10);

/// Connects offering `subprotocol` (none when `None`).
pub async fn connect_with(
    addr: SocketAddr,
    subprotocol: Option<&str>,
) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    let mut request = format!("ws://{addr}").into_client_request()?;
    if let Some(p) = subprotocol {
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", HeaderValue::from_str(p).unwrap());
    }
    let (ws, response) = tokio_tungstenite::connect_async(request).await?;
    if subprotocol.is_some() {
        assert_eq!(
            response.headers().get("Sec-WebSocket-Protocol").unwrap(),
            "foxglove.websocket.v1"
        );
    }
    Ok(ws)
}

/// Connects as a Foxglove client.
pub async fn connect(addr: SocketAddr) -> Ws {
    connect_with(addr, Some("foxglove.websocket.v1"))
        .await
        .expect("connect")
}

/// A message from the server, decoded.
#[derive(Debug)]
pub enum Msg {
    Json(Value),
    Data {
        subscription_id: u32,
        log_time_ns: u64,
        payload: Vec<u8>,
    },
}

pub fn decode(message: Message) -> Option<Msg> {
    match message {
        Message::Text(t) => Some(Msg::Json(serde_json::from_str(t.as_str()).expect("JSON"))),
        Message::Binary(b) => {
            assert!(b.len() >= 13, "short binary message");
            assert_eq!(b[0], 0x01, "messageData opcode");
            Some(Msg::Data {
                subscription_id: u32::from_le_bytes(b[1..5].try_into().unwrap()),
                log_time_ns: u64::from_le_bytes(b[5..13].try_into().unwrap()),
                payload: b[13..].to_vec(),
            })
        }
        _ => None,
    }
}

/// The next decoded message, within `TIMEOUT`.
pub async fn next(ws: &mut Ws) -> Msg {
    next_within(ws, TIMEOUT).await.expect("message in time")
}

/// The next decoded message, or `None` when nothing came within `wait`.
pub async fn next_within(ws: &mut Ws, wait: Duration) -> Option<Msg> {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let message = tokio::time::timeout_at(deadline, ws.next()).await.ok()?;
        let message = message.expect("stream open").expect("read");
        if let Some(m) = decode(message) {
            return Some(m);
        }
    }
}

/// Reads until a JSON message with this `op`, skipping others.
pub async fn next_op(ws: &mut Ws, op: &str) -> Value {
    loop {
        if let Msg::Json(v) = next(ws).await {
            if v["op"] == op {
                return v;
            }
        }
    }
}

pub async fn send_json(ws: &mut Ws, v: Value) {
    ws.send(Message::text(v.to_string())).await.expect("send");
}

pub async fn subscribe(ws: &mut Ws, subscription_id: u32, channel_id: u64) {
    send_json(
        ws,
        serde_json::json!({"op": "subscribe", "subscriptions": [{"id": subscription_id, "channelId": channel_id}]}),
    )
    .await;
}

/// The process's resident set size in bytes (VmRSS of /proc/self/status).
pub fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let line = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .expect("VmRSS line");
    let kb: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("VmRSS value");
    kb * 1024
}
