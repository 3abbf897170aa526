//! iceoryx2 shared memory between real processes: the test process
//! publishes and `hydraview view` (or this binary re-run as a peer)
//! subscribes, or the other way round.

mod transport_common;

use std::time::{Duration, Instant};

use hydraview::subscribe::FusedSubscriber;
use hydraview::transport::{FusedPublisher, Qos};
use transport_common::*;

/// Not a test: the entry point of the peer processes the tests spawn
/// (`HYDRAVIEW_TEST_PEER=role:prefix`). Ignored, so a normal run skips it.
#[test]
#[ignore = "peer process entry, run by the other tests"]
fn peer_entry() {
    let spec = std::env::var(PEER_ENV).expect("run only as a peer, with HYDRAVIEW_TEST_PEER set");
    run_peer(&spec);
}

fn check_lines(peer: &Peer, sent: &std::collections::HashMap<u64, Expected>, count: usize) {
    let lines: Vec<String> = peer.lines.try_iter().collect();
    let frames: Vec<&String> = lines.iter().filter(|l| l.starts_with("seq=")).collect();
    assert_eq!(frames.len(), count, "view printed {lines:?}");
    let mut last = None;
    for line in frames {
        let (seq, seen) = parse_view_line(line);
        let want = sent
            .get(&seq)
            .unwrap_or_else(|| panic!("view saw sequence {seq}, never sent"));
        assert_eq!(&seen, want, "frame {seq} differs from what was written");
        assert!(last.is_none_or(|l| seq > l), "sequence went backwards");
        last = Some(seq);
    }
}

#[test]
fn fused_frames_reach_view_in_another_process_intact() {
    let prefix = prefix("intact");
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
        .create()
        .expect("publisher");
    assert_eq!(publisher.service_name(), format!("{prefix}/fused"));
    let mut view = spawn_view(&prefix, 5);
    let sent = publish_until_exit(
        &publisher,
        &mut view,
        0,
        Duration::from_millis(30),
        Duration::from_secs(60),
    );
    check_lines(&view, &sent, 5);
}

#[test]
fn a_stalled_subscriber_never_blocks_the_publisher() {
    let prefix = prefix("stall");
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
        .create()
        .expect("publisher");
    let mut stalled = spawn_peer("stall", &prefix);
    stalled.expect_line("HV_PEER_READY", Duration::from_secs(60));
    // Far more frames than the stalled subscriber's buffer and the
    // service's samples: without safe overflow the loan or send would
    // fail or wait here.
    let mut worst = Duration::ZERO;
    let frames = 3 * Qos::FRAMES.samples() as u64 + 20;
    for n in 0..frames {
        let t = Instant::now();
        let mut s = publisher.loan().expect("loan while a subscriber stalls");
        fill(&mut s, n);
        let reached = s.send().expect("send while a subscriber stalls");
        assert_eq!(
            reached, 1,
            "frame {n} not delivered to the stalled subscriber"
        );
        worst = worst.max(t.elapsed());
    }
    assert!(worst < Duration::from_millis(200), "a send took {worst:?}");
    // A fresh subscriber next to the stalled one gets current frames.
    let mut view = spawn_view(&prefix, 3);
    let sent = publish_until_exit(
        &publisher,
        &mut view,
        frames,
        Duration::from_millis(20),
        Duration::from_secs(60),
    );
    check_lines(&view, &sent, 3);
    stalled.kill9();
}

#[test]
fn a_subscriber_killed_with_sigkill_leaves_nothing_that_stops_the_next() {
    let prefix = prefix("killsub");
    // One subscriber slot: the next subscriber can only connect if the
    // killed one's port was removed.
    let qos = Qos {
        max_subscribers: 1,
        ..Qos::FRAMES
    };
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
        .qos(qos)
        .create()
        .expect("publisher");
    let mut stalled = spawn_peer("stall", &prefix);
    stalled.expect_line("HV_PEER_READY", Duration::from_secs(60));
    for n in 0..3 {
        publish(&publisher, n);
    }
    let second = FusedSubscriber::builder()
        .prefix(&prefix)
        .node_name("hvtest-killsub-second")
        .handle_signals(false)
        .create();
    assert!(second.is_err(), "the only subscriber slot should be taken");
    stalled.kill9();
    let mut view = spawn_view(&prefix, 2);
    let sent = publish_until_exit(
        &publisher,
        &mut view,
        3,
        Duration::from_millis(20),
        Duration::from_secs(60),
    );
    check_lines(&view, &sent, 2);
}

#[test]
fn a_killed_publishers_stale_resources_are_cleaned_on_start() {
    let prefix = prefix("killpub");
    let mut peer = spawn_peer("publish", &prefix);
    peer.expect_line("HV_PEER_READY", Duration::from_secs(60));
    let sub = FusedSubscriber::builder()
        .prefix(&prefix)
        .node_name("hvtest-killpub-sub")
        .handle_signals(false)
        .open_timeout(Duration::from_secs(30))
        .create()
        .expect("subscriber");
    let first = sub
        .wait(Duration::from_secs(30))
        .expect("receive")
        .expect("a frame from the peer publisher");
    assert_eq!(first.cameras().len(), 2);
    drop(first);
    peer.kill9();
    // The dead publisher still holds the service's only publisher slot
    // until its node is cleaned up: creating a new one proves the cleanup.
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
        .node_name("hvtest-killpub-new")
        .create()
        .expect("a new publisher after the old one was SIGKILLed");
    // Drain what the dead publisher left queued, then the new one's
    // frames (its sequence restarts at 0) arrive at the old subscriber.
    while sub.try_receive().expect("drain").is_some() {}
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut n = 0;
    loop {
        assert!(Instant::now() < deadline, "no frame from the new publisher");
        let (_, want) = publish(&publisher, n);
        n += 1;
        if let Some(f) = sub.wait(Duration::from_millis(50)).expect("receive") {
            assert!(f.header().sequence < n, "frame from the dead publisher");
            assert_eq!(f.header().scan_seq, f.header().sequence + 1000);
            if f.header().sequence == n - 1 {
                assert_eq!(want.scan, f.header().scan_seq);
            }
            break;
        }
    }
}
