//! Accepting connections and serving one client: a reader that handles the
//! client's JSON ops and a writer that drains the client's outbox.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{
    header::SEC_WEBSOCKET_PROTOCOL, HeaderValue, StatusCode,
};
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tokio_tungstenite::tungstenite::Message;
use tracing::{debug, info, warn};

use crate::protocol::{self, StatusLevel, SUBPROTOCOL};
use crate::server::{Client, Next, Shared};

/// A client that does not finish its handshake in this time is dropped.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Largest message accepted from a client: clients only send small JSON.
const MAX_CLIENT_MESSAGE: usize = 1 << 20;

pub(crate) async fn accept_loop(shared: Arc<Shared>, listener: TcpListener) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                tokio::spawn(serve(Arc::clone(&shared), stream, peer));
            }
            Err(e) => {
                // E.g. out of file descriptors: wait rather than spin.
                warn!(error = %e, "accept failed");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

fn offers_subprotocol(request: &Request) -> bool {
    request
        .headers()
        .get_all(SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL)
}

fn refuse(status: StatusCode, why: String) -> ErrorResponse {
    let mut response = ErrorResponse::new(Some(why));
    *response.status_mut() = status;
    response
}

async fn serve(shared: Arc<Shared>, stream: TcpStream, peer: SocketAddr) {
    let _ = stream.set_nodelay(true);
    let full = shared.clients_connected.load(Ordering::Relaxed) >= shared.max_clients;
    let max_clients = shared.max_clients;
    let callback = move |request: &Request, mut response: Response| {
        if !offers_subprotocol(request) {
            return Err(refuse(
                StatusCode::BAD_REQUEST,
                format!("this server speaks only the {SUBPROTOCOL} WebSocket subprotocol\n"),
            ));
        }
        if full {
            return Err(refuse(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("too many clients (at most {max_clients})\n"),
            ));
        }
        response.headers_mut().insert(
            SEC_WEBSOCKET_PROTOCOL,
            HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(response)
    };
    let config = WebSocketConfig::default()
        .read_buffer_size(16 * 1024)
        .write_buffer_size(0)
        .max_message_size(Some(MAX_CLIENT_MESSAGE))
        .max_frame_size(Some(MAX_CLIENT_MESSAGE));
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(stream, callback, Some(config));
    let ws = match tokio::time::timeout(HANDSHAKE_TIMEOUT, handshake).await {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            info!(%peer, error = %e, "WebSocket handshake refused or failed");
            return;
        }
        Err(_) => {
            info!(%peer, "WebSocket handshake timed out");
            return;
        }
    };
    let client = shared.register_client();
    info!(%peer, client = client.id, "Foxglove client connected");
    let (sink, mut incoming) = ws.split();

    let reader = async {
        while let Some(message) = incoming.next().await {
            match message {
                Ok(Message::Text(text)) => shared.handle_text(&client, text.as_str()),
                Ok(Message::Binary(_)) => shared.status(
                    &client,
                    StatusLevel::Warning,
                    "binary client messages are not supported (no clientPublish/services)",
                ),
                Ok(Message::Close(_)) => break,
                Ok(_) => {}
                Err(e) => {
                    debug!(client = client.id, error = %e, "read failed");
                    break;
                }
            }
        }
    };
    tokio::select! {
        _ = reader => {}
        _ = write_loop(&shared, &client, sink) => {}
    }
    shared.unregister_client(&client);
    info!(%peer, client = client.id, "Foxglove client disconnected");
}

async fn write_loop<S>(shared: &Shared, client: &Client, mut sink: S)
where
    S: futures_util::Sink<Message> + Unpin,
{
    loop {
        let (message, len, is_data) = match client.next() {
            Next::Idle => {
                client.notify.notified().await;
                continue;
            }
            Next::Closed => {
                let close = Message::Close(Some(CloseFrame {
                    code: CloseCode::Policy,
                    reason: "client does not read its socket".into(),
                }));
                let _ = tokio::time::timeout(Duration::from_secs(1), sink.send(close)).await;
                return;
            }
            Next::Control(json) => {
                let len = json.len();
                (Message::text(json), len, false)
            }
            Next::Data {
                subscription_id,
                log_time_ns,
                payload,
            } => {
                let frame = protocol::message_data(subscription_id, log_time_ns, &payload);
                drop(payload);
                let len = frame.len();
                (Message::binary(frame), len, true)
            }
        };
        if sink.send(message).await.is_err() {
            return;
        }
        if is_data {
            shared.messages_sent.fetch_add(1, Ordering::Relaxed);
        }
        shared.bytes_sent.fetch_add(len as u64, Ordering::Relaxed);
    }
}
