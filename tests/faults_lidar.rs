//! LiDAR faults through the real pipeline: the fixture capture, mutated
//! (`hydraview::faults`), replayed over loopback UDP into the pipeline's
//! receiver with the fixture's six camera recordings; or, for what a pcap
//! replay cannot carry (garbage of every size, a foreign sender), sent by
//! the test itself into a live UDP source. Each test checks the fault was
//! counted, no scan was silently lost and the cameras stayed synchronized.

mod faults_common;

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};

use faults_common::*;
use hydraview::faults::{apply, Fault, FaultRng};
use velodyne::packet::PRODUCT_ID_OFFSET;
use velodyne::Model;

#[test]
fn clean_capture_counts_no_fault() {
    let _g = serial();
    let o = run_pcap("clean", rig(), &clean_packets());
    let l = &o.summary.lidar;
    assert_eq!(
        (
            l.lost_packets,
            l.duplicates,
            l.reordered,
            l.late,
            l.malformed
        ),
        (0, 0, 0, 0, 0),
        "{l:?}"
    );
    assert_eq!((l.assembler_resets, l.clock_resets), (0, 0), "{l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn loss_of_20_percent_is_counted_and_the_cameras_stay_fresh() {
    let _g = serial();
    let mut packets = clean_packets();
    let sent_before = packets.len() as u64;
    let dropped = apply(&mut packets, Fault::Loss(0.2), &mut FaultRng::new(20));
    assert!(dropped > sent_before / 10, "the fault must drop packets");
    let o = run_pcap("loss", rig(), &packets);
    let l = &o.summary.lidar;
    assert_eq!(
        l.decoded,
        packets.len() as u64,
        "every surviving packet decoded"
    );
    // Losses at the very start or end of the capture have no neighbour
    // to reveal them; everything in between is counted.
    assert!(
        l.lost_packets + 2 >= dropped && l.lost_packets <= dropped,
        "lost {} counted, {dropped} dropped",
        l.lost_packets
    );
    // Losses leave gaps, not steps: the clock is not reset.
    assert_eq!(l.clock_resets, 0, "{l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn reordered_packets_are_counted_not_lost() {
    let _g = serial();
    let mut packets = clean_packets();
    let swaps = apply(&mut packets, Fault::Reorder(30), &mut FaultRng::new(3));
    assert_eq!(swaps, 30);
    let o = run_pcap("reorder", rig(), &packets);
    let l = &o.summary.lidar;
    assert_eq!(l.reordered + l.late, swaps, "{l:?}");
    assert_eq!(l.lost_packets, 0, "a swap is not a loss: {l:?}");
    assert_eq!(l.clock_resets, 0, "a swap is not a clock step: {l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn duplicates_are_counted_and_dropped() {
    let _g = serial();
    let mut packets = clean_packets();
    let dups = apply(&mut packets, Fault::Duplicate(40), &mut FaultRng::new(4));
    assert_eq!(dups, 40);
    let o = run_pcap("dup", rig(), &packets);
    let l = &o.summary.lidar;
    assert_eq!(l.duplicates, dups, "{l:?}");
    assert_eq!(l.lost_packets, 0, "{l:?}");
    assert_eq!(l.clock_resets, 0, "a duplicate is not a clock step: {l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn wrong_product_id_is_rejected_when_the_model_is_read_from_packets() {
    let _g = serial();
    let mut packets = clean_packets();
    let bad = apply(&mut packets, Fault::WrongProduct(25), &mut FaultRng::new(5));
    assert_eq!(bad, 25);
    let mut rig = rig();
    // A rig that pins the model decodes every packet as that model (an id
    // naming no model is not even counted then); "auto" reads it from each
    // packet.
    rig.lidar.model = hydraview::rig::LidarModel::Auto;
    let o = run_pcap("product", rig, &packets);
    let l = &o.summary.lidar;
    assert_eq!(l.unknown_product, bad, "{l:?}");
    assert_eq!(o.summary.counters.bad_packets, bad);
    assert_eq!(l.decoded, packets.len() as u64 - bad);
    assert_eq!(l.clock_resets, 0, "{l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn product_id_contradicting_the_pinned_model_is_counted_logged_and_decoded() {
    let _g = serial();
    capture_log();
    let mut packets = clean_packets();
    let n = packets.len() as u64;
    // The fixture is a VLP-16 and its rig pins "VLP-16": 25 packets spread
    // over the capture say they come from a VLP-32C.
    let step = packets.len() / 26;
    let picks: Vec<usize> = (1..=25).map(|k| k * step).collect();
    for &i in &picks {
        packets[i].payload[PRODUCT_ID_OFFSET] = Model::Vlp32c.product_id();
    }
    let rig = rig();
    assert_eq!(rig.lidar.model.to_string(), "VLP-16");
    let mark = captured_log().len();
    let o = run_pcap("mismatch", rig, &packets);
    let l = &o.summary.lidar;
    assert_eq!(l.product_mismatch, picks.len() as u64, "{l:?}");
    assert_eq!((l.malformed, l.unknown_product), (0, 0), "{l:?}");
    assert_eq!(l.decoded, n, "every packet decoded as the pinned model");
    assert_eq!(o.summary.counters.bad_packets, 0);
    assert_eq!(l.clock_resets, 0, "{l:?}");
    assert!(o.summary.counters.published > 0, "{:?}", o.summary.counters);
    // Logged, naming both models, at most once a second of the run.
    let log = captured_log()[mark..].to_owned();
    let warnings = log
        .lines()
        .filter(|l| {
            l.contains("WARN")
                && l.contains(
                    "LiDAR packets report product 0x28 (VLP-32C) but the rig pins \
                     lidar.model = VLP-16: check the rig file; decoding as VLP-16",
                )
        })
        .count() as u64;
    let bound = o.summary.elapsed_ns.div_ceil(1_000_000_000) + 1;
    assert!(
        (1..=bound.min(picks.len() as u64)).contains(&warnings),
        "{warnings} mismatch warnings (bound {bound}):\n{log}"
    );
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn device_time_stepping_back_restarts_the_scan_and_publishing_goes_on() {
    let _g = serial();
    let mut packets = clean_packets();
    let at = packets.len() / 2;
    let step_ts = packets[at].ts_ns;
    apply(
        &mut packets,
        Fault::TimeBackwards {
            at,
            // Past the assembler's 2 s reset threshold: a clock step.
            by_us: 3_000_000,
        },
        &mut FaultRng::new(6),
    );
    let o = run_pcap("backwards", rig(), &packets);
    let l = &o.summary.lidar;
    assert!(l.assembler_resets >= 1, "{l:?}");
    assert!(l.clock_resets >= 1, "{l:?}");
    let clock = o.summary.replay_clock.expect("a replay has a clock");
    let after = o
        .published_starts
        .iter()
        .filter(|&&t| t > clock.map(step_ts))
        .count();
    assert!(after >= 5, "only {after} scans published after the step");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

/// Device time stepping back by less than the reset threshold (2 s): the
/// assembler confirms the step from a run of packets far behind its head
/// and restarts there, so only that run (~10 ms) is lost as late, not
/// every packet until device time catches up (up to 2 s: long enough to
/// trip the watchdog).
#[test]
fn a_step_back_below_the_reset_threshold_restarts_the_scan_at_once() {
    let _g = serial();
    for by_us in [100_000u32, 1_900_000] {
        let mut packets = clean_packets();
        let at = packets.len() / 2;
        apply(
            &mut packets,
            Fault::TimeBackwards { at, by_us },
            &mut FaultRng::new(61),
        );
        let o = run_pcap(&format!("step-back-{by_us}"), rig(), &packets);
        let l = &o.summary.lidar;
        assert_eq!(l.assembler_resets, 1, "back {by_us} µs: {l:?}");
        // The confirming run (8 packets), give or take the reorder window.
        assert!(l.late + l.reordered <= 12, "back {by_us} µs: {l:?}");
        assert_every_scan_accounted(&o.summary);
        assert_all_cameras_synchronized(&o);
    }
}

#[test]
fn hour_rollover_is_seamless() {
    let _g = serial();
    let clean = run_pcap("rollover-ref", rig(), &clean_packets());
    let mut packets = clean_packets();
    apply(&mut packets, Fault::HourRollover, &mut FaultRng::new(7));
    let o = run_pcap("rollover", rig(), &packets);
    let l = &o.summary.lidar;
    assert_eq!(
        (l.assembler_resets, l.clock_resets, l.lost_packets, l.late),
        (0, 0, 0, 0),
        "{l:?}"
    );
    let (a, b) = (
        o.summary.counters.published,
        clean.summary.counters.published,
    );
    // Equal on an idle machine; a loaded one drops a few either way.
    assert!(
        a as f64 >= 0.75 * b as f64,
        "published {a} across the rollover, {b} without"
    );
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn sensor_reboot_is_a_reset_and_publishing_resumes() {
    let _g = serial();
    let mut packets = clean_packets();
    let at = packets.len() / 3;
    let back_ts = packets[at].ts_ns + 500_000_000;
    apply(
        &mut packets,
        Fault::Reboot {
            at,
            gap_ns: 500_000_000,
        },
        &mut FaultRng::new(8),
    );
    let o = run_pcap("reboot", rig(), &packets);
    let l = &o.summary.lidar;
    assert!(l.assembler_resets >= 1 && l.clock_resets >= 1, "{l:?}");
    let clock = o.summary.replay_clock.expect("a replay has a clock");
    let after = o
        .published_starts
        .iter()
        .filter(|&&t| t >= clock.map(back_ts))
        .count();
    assert!(after >= 5, "only {after} scans published after the reboot");
    assert_every_scan_accounted(&o.summary);
}

#[test]
fn garbage_of_every_size_is_counted_and_harmless() {
    let _g = serial();
    let packets = clean_packets();
    let port = free_port();
    let to = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
    let n = packets.len();
    let sent = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let sent_by_sender = sent.clone();
    let o = run_udp("garbage", to, None, move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut rng = FaultRng::new(9);
        let mut sizes = 0..=1500usize;
        send_paced(&socket, to, &packets, |_| {
            // One garbage datagram after each good one until every size
            // 0..=1500 has gone out (the fixture has more packets).
            if let Some(len) = sizes.next() {
                socket.send_to(&rng.bytes(len), to).unwrap();
                sent_by_sender.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        });
    });
    let garbage = sent.load(std::sync::atomic::Ordering::Relaxed);
    assert_eq!(garbage, 1501.min(n as u64));
    let l = &o.summary.lidar;
    assert_eq!(l.kernel_drops, 0, "{l:?}");
    assert_eq!(l.received, n as u64 + garbage, "{l:?}");
    assert_eq!(l.malformed, garbage, "{l:?}");
    assert_eq!(l.decoded, n as u64, "{l:?}");
    assert_eq!(o.summary.counters.bad_packets, garbage);
    assert_eq!(l.clock_resets, 0, "garbage never reaches the clock: {l:?}");
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}

#[test]
fn a_foreign_sender_is_dropped_by_the_sensor_address_filter() {
    let _g = serial();
    let packets = clean_packets();
    let n = packets.len() as u64;
    let port = free_port();
    let to = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
    // The "sensor" sends from 127.0.0.2 (all of 127/8 is loopback); the
    // intruder from 127.0.0.1 replays the very same packets, which would
    // otherwise pass as duplicates or corrupt the scans.
    let sensor = IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2));
    let o = run_udp("foreign", to, Some(sensor), move || {
        let good = UdpSocket::bind((sensor, 0)).unwrap();
        let intruder = UdpSocket::bind("127.0.0.1:0").unwrap();
        send_paced(&good, to, &packets, |i| {
            if i % 2 == 0 {
                let mut forged = packets[i].payload.clone();
                forged[0] ^= 0xFF;
                intruder.send_to(&forged, to).unwrap();
            }
        });
    });
    let foreign = n.div_ceil(2);
    let l = &o.summary.lidar;
    assert_eq!(l.foreign, foreign, "{l:?}");
    assert_eq!(l.received, n, "accepted datagrams: {l:?}");
    assert_eq!(
        o.summary.counters.packets, n,
        "only the sensor's reach the stream"
    );
    assert_eq!((l.decoded, l.duplicates, l.malformed), (n, 0, 0), "{l:?}");
    assert_eq!(
        l.clock_resets, 0,
        "forged packets never reach the clock: {l:?}"
    );
    assert_every_scan_accounted(&o.summary);
    assert_all_cameras_synchronized(&o);
}
