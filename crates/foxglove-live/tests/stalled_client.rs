//! A client that subscribes and then never reads its socket, while 200
//! messages of 1 MiB are published: publish must not block, a reading
//! client must keep up, and memory must stay bounded. One test in its own
//! binary, so the process RSS is this test's alone.

mod common;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use foxglove_live::{Channel, ChannelId, Server};
use futures_util::StreamExt;

const MIB: usize = 1 << 20;
const MESSAGES: u64 = 200;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_client_does_not_block_publish_or_grow_memory() {
    let server = Arc::new(
        Server::builder()
            .bind("127.0.0.1:0".parse().unwrap())
            .queue_per_subscription(1)
            .start()
            .unwrap(),
    );
    let big = server.add_channel(Channel::ros2(
        "/big",
        "sensor_msgs/msg/PointCloud2",
        "uint8[] data\n",
    ));
    let addr = server.local_addr();

    // The stalled client: reads the greeting, subscribes, then never reads.
    let mut stalled = connect(addr).await;
    next_op(&mut stalled, "advertise").await;
    subscribe(&mut stalled, 1, big.get()).await;

    // The reading client records the newest log time it received.
    let mut reader = connect(addr).await;
    next_op(&mut reader, "advertise").await;
    subscribe(&mut reader, 2, big.get()).await;
    let newest = Arc::new(AtomicU64::new(0));
    let received = Arc::new(AtomicU64::new(0));
    let reader_task = {
        let (newest, received) = (Arc::clone(&newest), Arc::clone(&received));
        tokio::spawn(async move {
            while let Some(Ok(message)) = reader.next().await {
                if let Some(Msg::Data {
                    subscription_id,
                    log_time_ns,
                    payload,
                }) = decode(message)
                {
                    assert_eq!(subscription_id, 2);
                    if payload.len() == MIB {
                        assert_eq!(&payload[..8], &log_time_ns.to_le_bytes());
                        received.fetch_add(1, Ordering::Relaxed);
                        newest.fetch_max(log_time_ns, Ordering::Relaxed);
                    }
                }
            }
        })
    };

    let deadline = Instant::now() + TIMEOUT;
    while server.publish(big, 0, b"probe") != 2 {
        assert!(Instant::now() < deadline, "subscriptions not seen");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }

    // Publishing happens on a plain thread, as in the daemon. A warm-up
    // fills the stalled client's socket buffers before the baseline.
    let warm_thread = publish(Arc::clone(&server), big, 1, 20);
    let warm = tokio::task::spawn_blocking(move || warm_thread.join().unwrap());
    let _ = warm.await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let baseline = rss_bytes();
    let dropped_before = server.stats().messages_dropped;

    let sampling = Arc::new(AtomicBool::new(true));
    let sampler = {
        let sampling = Arc::clone(&sampling);
        std::thread::spawn(move || {
            let mut peak = 0;
            while sampling.load(Ordering::Relaxed) {
                peak = peak.max(rss_bytes());
                std::thread::sleep(Duration::from_millis(5));
            }
            peak
        })
    };
    let first = 1000;
    let last = first + MESSAGES - 1;
    let run = Instant::now();
    let publisher = publish(Arc::clone(&server), big, first, MESSAGES);
    let (publish_total, publish_worst) =
        tokio::task::spawn_blocking(move || publisher.join().unwrap())
            .await
            .unwrap();
    let run_time = run.elapsed();

    let deadline = Instant::now() + TIMEOUT;
    while newest.load(Ordering::Relaxed) < last {
        assert!(
            Instant::now() < deadline,
            "reading client stuck at log time {}",
            newest.load(Ordering::Relaxed)
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    sampling.store(false, Ordering::Relaxed);
    let peak = sampler.join().unwrap().max(rss_bytes());
    let stats = server.stats();
    let growth = peak.saturating_sub(baseline);
    println!(
        "stalled client, {MESSAGES} x 1 MiB in {run_time:?}: publish total {publish_total:?}, \
         worst {publish_worst:?}; reading client got {} of them; RSS baseline {} MiB, peak {} MiB \
         (+{:.1} MiB); {stats:?}",
        received.load(Ordering::Relaxed),
        baseline >> 20,
        peak >> 20,
        growth as f64 / MIB as f64,
    );
    assert!(publish_total < Duration::from_secs(2), "{publish_total:?}");
    assert!(
        stats.messages_dropped > dropped_before,
        "the stalled client's messages must be replaced: {stats:?}"
    );
    assert_eq!(stats.clients, 2, "both clients still connected");
    assert!(growth < 50 * MIB as u64, "RSS grew by {} MiB", growth >> 20);
    drop(stalled);
    reader_task.abort();
}

/// Publishes `count` 1 MiB messages (log times `first..`, each payload
/// starting with its log time) every 2 ms from a plain thread; returns the
/// total and the worst time spent in `publish`.
fn publish(
    server: Arc<Server>,
    channel: ChannelId,
    first: u64,
    count: u64,
) -> std::thread::JoinHandle<(Duration, Duration)> {
    std::thread::spawn(move || {
        let mut payload = vec![0x5au8; MIB];
        let (mut total, mut worst) = (Duration::ZERO, Duration::ZERO);
        for t in first..first + count {
            payload[..8].copy_from_slice(&t.to_le_bytes());
            let start = Instant::now();
            server.publish(channel, t, &payload);
            let took = start.elapsed();
            total += took;
            worst = worst.max(took);
            std::thread::sleep(Duration::from_millis(2));
        }
        (total, worst)
    })
}
