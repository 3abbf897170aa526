//! Protocol behaviour over real sockets on 127.0.0.1 (port 0), with a
//! tokio-tungstenite client.

mod common;

use std::time::{Duration, Instant};

use common::*;
use foxglove_live::{Channel, Error, Server};
use serde_json::json;

fn start() -> Server {
    Server::builder()
        .bind("127.0.0.1:0".parse().unwrap())
        .name("hydraview-test")
        .start()
        .expect("start")
}

fn points_channel(topic: &str) -> Channel {
    Channel::ros2(
        topic,
        "sensor_msgs/msg/PointCloud2",
        "std_msgs/Header header\n",
    )
}

#[tokio::test]
async fn client_without_subprotocol_is_refused() {
    let server = start();
    let err = connect_with(server.local_addr(), None)
        .await
        .expect_err("must be refused");
    match err {
        tokio_tungstenite::tungstenite::Error::Http(response) => {
            assert_eq!(response.status(), 400)
        }
        other => panic!("expected an HTTP refusal, got {other:?}"),
    }
    let err = connect_with(server.local_addr(), Some("some.other.protocol"))
        .await
        .expect_err("must be refused");
    assert!(matches!(
        err,
        tokio_tungstenite::tungstenite::Error::Http(_)
    ));
    assert_eq!(server.stats().clients, 0);
}

#[tokio::test]
async fn server_info_advertise_and_late_channels() {
    let server = start();
    let a = server.add_channel(points_channel("/a"));
    let mut ws = connect(server.local_addr()).await;
    let info = next_op(&mut ws, "serverInfo").await;
    assert_eq!(info["name"], "hydraview-test");
    assert_eq!(info["capabilities"], json!([]));
    assert_eq!(info["supportedEncodings"], json!([]));
    assert!(info["metadata"].is_object());
    assert!(info["sessionId"].is_string());
    let adv = next_op(&mut ws, "advertise").await;
    assert_eq!(
        adv["channels"],
        json!([{"id": a.get(), "topic": "/a", "encoding": "cdr",
                "schemaName": "sensor_msgs/msg/PointCloud2",
                "schema": "std_msgs/Header header\n", "schemaEncoding": "ros2msg"}])
    );
    let b = server.add_channel(points_channel("/b"));
    let adv = next_op(&mut ws, "advertise").await;
    assert_eq!(adv["channels"][0]["id"], b.get());
    assert_eq!(adv["channels"][0]["topic"], "/b");
    assert!(server.remove_channel(b));
    let unadv = next_op(&mut ws, "unadvertise").await;
    assert_eq!(unadv["channelIds"], json!([b.get()]));
    assert!(!server.remove_channel(b));
    assert_eq!(server.stats().clients, 1);
}

/// Publishes on `channel` until `publish` reports `subscribers` subscriptions.
async fn wait_for_subscribers(
    server: &Server,
    channel: foxglove_live::ChannelId,
    subscribers: usize,
) {
    let deadline = Instant::now() + TIMEOUT;
    while server.publish(channel, 1, b"probe") != subscribers {
        assert!(Instant::now() < deadline, "subscription not seen");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[tokio::test]
async fn subscribe_receive_unsubscribe() {
    let server = start();
    let a = server.add_channel(points_channel("/a"));
    let b = server.add_channel(points_channel("/b"));
    let mut ws = connect(server.local_addr()).await;
    next_op(&mut ws, "advertise").await;
    assert!(!server.has_subscribers(a));
    assert_eq!(server.publish(a, 5, b"nobody listens"), 0);

    subscribe(&mut ws, 7, a.get()).await;
    wait_for_subscribers(&server, a, 1).await;
    assert!(server.has_subscribers(a));
    assert!(!server.has_subscribers(b));
    assert_eq!(server.publish(b, 6, b"not subscribed"), 0);
    assert_eq!(
        server.publish(a, 1_700_000_000_123_456_789, b"hello cdr"),
        1
    );
    loop {
        match next(&mut ws).await {
            Msg::Data {
                subscription_id,
                log_time_ns,
                payload,
            } => {
                assert_eq!(subscription_id, 7);
                if payload == b"probe" {
                    continue;
                }
                assert_eq!(log_time_ns, 1_700_000_000_123_456_789);
                assert_eq!(payload, b"hello cdr");
                break;
            }
            Msg::Json(v) => panic!("unexpected {v}"),
        }
    }

    send_json(
        &mut ws,
        json!({"op": "unsubscribe", "subscriptionIds": [7]}),
    )
    .await;
    let deadline = Instant::now() + TIMEOUT;
    while server.has_subscribers(a) {
        assert!(Instant::now() < deadline, "unsubscribe not seen");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert_eq!(server.publish(a, 2, b"after unsubscribe"), 0);
    // Drain what was in flight before the unsubscribe, then expect nothing.
    while let Some(m) = next_within(&mut ws, Duration::from_millis(300)).await {
        if let Msg::Data { payload, .. } = m {
            assert_ne!(payload, b"after unsubscribe");
        }
    }
    for i in 0..5 {
        server.publish(a, 100 + i, b"after unsubscribe");
    }
    assert!(next_within(&mut ws, Duration::from_millis(300))
        .await
        .is_none());

    // The id can be reused after unsubscribing.
    subscribe(&mut ws, 7, a.get()).await;
    wait_for_subscribers(&server, a, 1).await;
    let stats = server.stats();
    assert_eq!(stats.clients, 1);
    assert!(
        stats.messages_sent >= 1 && stats.bytes_sent > 0,
        "{stats:?}"
    );
}

#[tokio::test]
async fn malformed_json_and_errors_get_status_and_connection_stays_usable() {
    let server = start();
    let a = server.add_channel(points_channel("/a"));
    let mut ws = connect(server.local_addr()).await;
    next_op(&mut ws, "advertise").await;

    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::Message;
    ws.send(Message::text("{not json")).await.unwrap();
    let status = next_op(&mut ws, "status").await;
    assert_eq!(status["level"], 2);
    assert!(
        status["message"].as_str().unwrap().contains("JSON"),
        "{status}"
    );

    send_json(&mut ws, json!({"op": "subscribe", "subscriptions": "oops"})).await;
    let status = next_op(&mut ws, "status").await;
    assert_eq!(status["level"], 2);
    assert!(
        status["message"].as_str().unwrap().contains("subscribe"),
        "{status}"
    );

    subscribe(&mut ws, 1, 9999).await;
    let status = next_op(&mut ws, "status").await;
    assert_eq!(status["level"], 2);
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("unknown channel"),
        "{status}"
    );

    ws.send(Message::text("[1,2,3]")).await.unwrap();
    assert_eq!(next_op(&mut ws, "status").await["level"], 2);

    // Unknown ops are ignored without a reply.
    send_json(
        &mut ws,
        json!({"op": "getParameters", "parameterNames": []}),
    )
    .await;

    subscribe(&mut ws, 1, a.get()).await;
    subscribe(&mut ws, 2, a.get()).await; // second subscription to the same channel
    let status = next_op(&mut ws, "status").await;
    assert!(
        status["message"].as_str().unwrap().contains("already"),
        "{status}"
    );
    wait_for_subscribers(&server, a, 1).await;
    server.publish(a, 42, b"still works");
    loop {
        if let Msg::Data {
            subscription_id,
            log_time_ns,
            payload,
        } = next(&mut ws).await
        {
            assert_eq!(subscription_id, 1);
            if payload == b"still works" {
                assert_eq!(log_time_ns, 42);
                break;
            }
        }
    }
}

#[test]
fn bind_failure_names_the_address() {
    let first = start();
    let addr = first.local_addr();
    let err = Server::builder()
        .bind(addr)
        .start()
        .expect_err("port in use");
    match &err {
        Error::Bind { addr: a, source } => {
            assert_eq!(*a, addr);
            assert_eq!(source.kind(), std::io::ErrorKind::AddrInUse);
        }
        other => panic!("expected Bind, got {other:?}"),
    }
    assert!(err.to_string().contains(&addr.to_string()), "{err}");
}

#[tokio::test]
async fn shutdown_closes_connections() {
    let server = start();
    let addr = server.local_addr();
    let mut ws = connect(addr).await;
    next_op(&mut ws, "serverInfo").await;
    let t = Instant::now();
    server.shutdown();
    assert!(t.elapsed() < Duration::from_secs(3));
    use futures_util::StreamExt;
    let end = tokio::time::timeout(TIMEOUT, async {
        loop {
            match ws.next().await {
                None | Some(Err(_)) => break,
                Some(Ok(tokio_tungstenite::tungstenite::Message::Close(_))) => break,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(end.is_ok(), "connection not closed after shutdown");
    assert!(tokio::net::TcpStream::connect(addr).await.is_err());
}

/// Measures what `publish` costs when nobody subscribes (printed; the bound
/// asserted is loose, this is not a benchmark).
#[test]
fn no_subscriber_publish_cost() {
    let server = start();
    let a = server.add_channel(points_channel("/a"));
    let payload = vec![0u8; 1 << 20];
    let n = 1_000_000u32;
    let t = Instant::now();
    for i in 0..n {
        std::hint::black_box(server.publish(a, u64::from(i), std::hint::black_box(&payload)));
    }
    let per = t.elapsed() / n;
    println!("no-subscriber publish of a 1 MiB payload: {per:?} per call ({n} calls)");
    assert!(per < Duration::from_micros(20), "{per:?}");
}

#[tokio::test]
async fn clients_beyond_max_clients_are_refused() {
    let server = Server::builder()
        .bind("127.0.0.1:0".parse().unwrap())
        .max_clients(1)
        .start()
        .unwrap();
    let mut first = connect(server.local_addr()).await;
    next_op(&mut first, "serverInfo").await;
    let err = connect_with(server.local_addr(), Some("foxglove.websocket.v1"))
        .await
        .expect_err("second client must be refused");
    match err {
        tokio_tungstenite::tungstenite::Error::Http(response) => {
            assert_eq!(response.status(), 503)
        }
        other => panic!("expected an HTTP refusal, got {other:?}"),
    }
    drop(first);
    let deadline = Instant::now() + TIMEOUT;
    while server.stats().clients != 0 {
        assert!(Instant::now() < deadline, "disconnect not seen");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let mut again = connect(server.local_addr()).await;
    next_op(&mut again, "serverInfo").await;
}
