//! The receiver and the replay sender on real loopback UDP sockets.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use velodyne::pcap::{read_udp_file, OwnedDatagram};
use velodyne::replay::{
    replay_capture, CaptureSpan, Loops, PacketKind, Rate, ReplayOptions, ReplayStats, ReplayTargets,
};
use velodyne::udp::{monotonic_ns, OwnedReceived, Receiver, UdpError};

const VLP16: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/vlp16_strongest.pcap"
);
const HDL32E: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/hdl32e_strongest.pcap"
);

fn capture(path: &str) -> Vec<OwnedDatagram> {
    read_udp_file(path).unwrap_or_else(|e| {
        panic!("reference capture missing or unreadable ({e}); see /work/shared/data/README.md")
    })
}

const LOCALHOST: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

fn receiver_on(port: u16) -> Result<Receiver, UdpError> {
    Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, port))
        .recv_buffer(32 << 20)
        .read_timeout(Some(Duration::from_millis(100)))
        .build()
}

fn receiver() -> Receiver {
    receiver_on(0).unwrap()
}

fn sender(ip: [u8; 4]) -> UdpSocket {
    UdpSocket::bind((Ipv4Addr::from(ip), 0)).unwrap()
}

/// Receives until `want` datagrams arrived or `patience` passed.
fn collect(rx: &mut Receiver, want: usize, patience: Duration) -> Vec<OwnedReceived> {
    let deadline = Instant::now() + patience;
    let mut got = vec![];
    while got.len() < want && Instant::now() < deadline {
        let batch = rx.recv_batch().unwrap();
        got.extend(batch.iter().map(|r| r.to_owned()));
    }
    got
}

#[test]
fn arrivals_are_monotonic_kernel_stamps_in_order() {
    let mut rx = receiver();
    let tx = sender([127, 0, 0, 1]);
    let before = monotonic_ns();
    for i in 0..50u32 {
        tx.send_to(&i.to_be_bytes(), rx.local_addr()).unwrap();
    }
    let got = collect(&mut rx, 50, Duration::from_secs(5));
    let now = monotonic_ns();
    assert_eq!(got.len(), 50);
    for (i, r) in got.iter().enumerate() {
        assert_eq!(r.payload, (i as u32).to_be_bytes(), "datagram {i} in order");
        assert!(r.kernel_timestamp, "loopback gives kernel timestamps");
        assert_eq!(r.src, tx.local_addr().unwrap());
        // Converted from CLOCK_REALTIME, so allow the offset's error.
        assert!(
            r.arrival_ns + 1_000_000 >= before,
            "{} before {before}",
            r.arrival_ns
        );
        assert!(
            r.arrival_ns <= now + 1_000_000,
            "{} after {now}",
            r.arrival_ns
        );
        assert!(now - r.arrival_ns < 1_000_000_000);
    }
    assert!(got.windows(2).all(|w| w[0].arrival_ns <= w[1].arrival_ns));
    assert!(got[49].arrival_ns > got[0].arrival_ns);
    let s = rx.stats();
    assert_eq!(
        (s.received, s.kernel_timestamps, s.fallback_timestamps),
        (50, 50, 0)
    );
}

#[test]
fn ipv6_loopback() {
    let any6: SocketAddr = "[::1]:0".parse().unwrap();
    let mut rx = Receiver::builder()
        .bind(any6)
        .read_timeout(Some(Duration::from_millis(100)))
        .build()
        .unwrap();
    let tx = UdpSocket::bind(any6).unwrap();
    tx.send_to(b"six", rx.local_addr()).unwrap();
    let got = collect(&mut rx, 1, Duration::from_secs(5));
    assert_eq!(got[0].payload, b"six");
    assert_eq!(got[0].src, tx.local_addr().unwrap());
    assert!(got[0].kernel_timestamp);
}

#[test]
fn one_call_returns_a_batch() {
    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .batch(8)
        .read_timeout(Some(Duration::from_millis(500)))
        .build()
        .unwrap();
    let tx = sender([127, 0, 0, 1]);
    for i in 0..20u8 {
        tx.send_to(&[i; 100], rx.local_addr()).unwrap();
    }
    let first = rx.recv_batch().unwrap();
    assert_eq!(first.len(), 8, "all queued, so a full batch of 8");
    assert_eq!(first.get(7).unwrap().payload, &[7; 100][..]);
    assert!(first.get(8).is_none());
    let rest = collect(&mut rx, 12, Duration::from_secs(5));
    assert_eq!(rest.len(), 12);
    assert_eq!(rest[11].payload, vec![19; 100]);
    assert_eq!(rx.stats().batches, 3);
}

#[test]
fn foreign_senders_are_dropped_and_counted() {
    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .source_filter(Some(LOCALHOST))
        // One per call, so the last call meets six strangers before "end".
        .batch(1)
        .read_timeout(Some(Duration::from_millis(100)))
        .build()
        .unwrap();
    let sensor = sender([127, 0, 0, 1]);
    // 127.0.0.0/8 is all loopback on Linux.
    let stranger = sender([127, 0, 0, 2]);
    for i in 0..10u8 {
        sensor.send_to(&[i], rx.local_addr()).unwrap();
        stranger.send_to(&[100 + i], rx.local_addr()).unwrap();
    }
    // A batch of strangers only is not handed out as an empty batch:
    // empty means nothing is queued.
    for i in 0..5u8 {
        stranger.send_to(&[200 + i], rx.local_addr()).unwrap();
    }
    sensor.send_to(b"end", rx.local_addr()).unwrap();
    let mut got = collect(&mut rx, 10, Duration::from_secs(5));
    let last = rx.recv_batch().unwrap();
    assert_eq!(last.len(), 1, "six strangers are skipped within one call");
    got.push(last.get(0).unwrap().to_owned());
    let payloads: Vec<Vec<u8>> = got.iter().map(|r| r.payload.clone()).collect();
    let mut want: Vec<Vec<u8>> = (0..10u8).map(|i| vec![i]).collect();
    want.push(b"end".to_vec());
    assert_eq!(payloads, want);
    assert_eq!(rx.stats().foreign, 15);
    assert_eq!(rx.stats().received, 11);
}

#[test]
fn nonblocking_and_timeout_return_empty_batches() {
    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .nonblocking(true)
        .build()
        .unwrap();
    let t = Instant::now();
    assert!(rx.recv_batch().unwrap().is_empty());
    assert!(t.elapsed() < Duration::from_millis(50));
    sender([127, 0, 0, 1])
        .send_to(b"x", rx.local_addr())
        .unwrap();
    assert_eq!(rx.recv_batch().unwrap().get(0).unwrap().payload, b"x");

    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .read_timeout(Some(Duration::from_millis(60)))
        .build()
        .unwrap();
    let t = Instant::now();
    assert!(rx.recv_batch().unwrap().is_empty());
    let waited = t.elapsed();
    assert!(
        waited >= Duration::from_millis(50),
        "returned after {waited:?}"
    );
}

#[test]
fn oversize_datagrams_are_counted_as_truncated() {
    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .max_datagram(100)
        .read_timeout(Some(Duration::from_millis(100)))
        .build()
        .unwrap();
    let tx = sender([127, 0, 0, 1]);
    tx.send_to(&[1; 101], rx.local_addr()).unwrap();
    tx.send_to(&[2; 100], rx.local_addr()).unwrap();
    let got = collect(&mut rx, 1, Duration::from_secs(5));
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].payload, vec![2; 100]);
    assert_eq!(rx.stats().truncated, 1);
}

#[test]
fn kernel_drops_are_reported() {
    // The smallest buffer the kernel allows holds a couple of packets.
    let mut rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .recv_buffer(1)
        .nonblocking(true)
        .build()
        .unwrap();
    let tx = sender([127, 0, 0, 1]);
    let drain = |rx: &mut Receiver| {
        let mut n = 0;
        loop {
            let b = rx.recv_batch().unwrap();
            if b.is_empty() {
                return n;
            }
            n += b.len() as u64;
        }
    };
    for _ in 0..300 {
        tx.send_to(&[0; 1206], rx.local_addr()).unwrap();
    }
    let mut received = drain(&mut rx);
    // The drop count rides on the next datagram queued after the drops.
    tx.send_to(&[0; 1206], rx.local_addr()).unwrap();
    received += drain(&mut rx);
    let s = rx.stats();
    assert!(s.kernel_drops > 0, "{s:?}");
    assert_eq!(received + s.kernel_drops, 301, "{s:?}");
}

#[test]
fn setup_errors_name_the_address_and_step() {
    let rx = receiver();
    let taken = rx.local_addr();
    let e = Receiver::builder().bind(taken).build().unwrap_err();
    assert!(matches!(e, UdpError::Setup { step: "bind", .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains(&taken.to_string()) && msg.contains("bind"),
        "{msg}"
    );
    let e = Receiver::builder()
        .bind(taken)
        .batch(0)
        .build()
        .unwrap_err();
    assert!(matches!(e, UdpError::Config { .. }));
    assert!(e.to_string().contains("batch 0"));
    assert!(matches!(
        Receiver::builder().build(),
        Err(UdpError::Config { addr: None, .. })
    ));
}

#[test]
fn receive_buffer_is_granted_and_reported() {
    let requested = 8 << 20;
    let rx = Receiver::builder()
        .bind(SocketAddr::new(LOCALHOST, 0))
        .build()
        .unwrap();
    let rmem_max: usize = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .expect("Linux exposes net.core.rmem_max")
        .trim()
        .parse()
        .unwrap();
    // Linux grants twice the request; without CAP_NET_ADMIN, at most
    // twice rmem_max.
    let floor = 2 * requested.min(rmem_max);
    assert!(rx.recv_buffer() >= floor, "{} < {floor}", rx.recv_buffer());
    println!("requested {requested}, granted {}", rx.recv_buffer());
}

/// A data receiver on some port P and a position receiver on P + 5940.
fn receiver_pair() -> (Receiver, Receiver) {
    for _ in 0..50 {
        let data = receiver();
        let Some(pos_port) = data.local_addr().port().checked_add(5940) else {
            continue;
        };
        if let Ok(position) = receiver_on(pos_port) {
            return (data, position);
        }
    }
    panic!("no free port pair P, P + 5940 on loopback");
}

/// Replays `datagrams` into fresh receivers and checks every sent payload
/// arrived intact and in order.
fn replay_and_check(
    datagrams: &[OwnedDatagram],
    rate: Rate,
    loops: u64,
    with_position: bool,
) -> ReplayStats {
    let (mut data_rx, mut pos_rx) = receiver_pair();
    let targets = if with_position {
        ReplayTargets::with_position(data_rx.local_addr()).unwrap()
    } else {
        ReplayTargets::data_only(data_rx.local_addr())
    };
    assert_eq!(targets.position.is_some(), with_position);
    let of_kind = |k: PacketKind| -> Vec<Vec<u8>> {
        let one: Vec<Vec<u8>> = datagrams
            .iter()
            .filter(|d| PacketKind::of(&d.as_datagram()) == k)
            .map(|d| d.payload.clone())
            .collect();
        (0..loops).flat_map(|_| one.clone()).collect()
    };
    let want_data = of_kind(PacketKind::Data);
    let want_pos = if with_position {
        of_kind(PacketKind::Position)
    } else {
        vec![]
    };
    let options = ReplayOptions {
        rate,
        loops: Loops::Count(loops),
        targets,
        bind: Some(SocketAddr::new(LOCALHOST, 0)),
    };
    let patience = Duration::from_secs(20);
    let (stats, got_data, got_pos) = std::thread::scope(|s| {
        let n_data = want_data.len();
        let n_pos = want_pos.len();
        let d = s.spawn(move || collect(&mut data_rx, n_data, patience));
        let p = s.spawn(move || collect(&mut pos_rx, n_pos, patience));
        let stop = AtomicBool::new(false);
        let stats = replay_capture(datagrams, &options, &stop).unwrap();
        (stats, d.join().unwrap(), p.join().unwrap())
    });
    assert_eq!(stats.data_sent as usize, want_data.len());
    assert_eq!(stats.position_sent as usize, want_pos.len());
    assert_eq!(stats.loops_completed, loops);
    assert_eq!(got_data.len(), want_data.len(), "data packets lost");
    assert_eq!(got_pos.len(), want_pos.len(), "position packets lost");
    for (i, (g, w)) in got_data.iter().zip(&want_data).enumerate() {
        assert_eq!(&g.payload, w, "data packet {i} differs");
    }
    for (i, (g, w)) in got_pos.iter().zip(&want_pos).enumerate() {
        assert_eq!(&g.payload, w, "position packet {i} differs");
    }
    assert!(got_data
        .windows(2)
        .all(|w| w[0].arrival_ns <= w[1].arrival_ns));
    stats
}

#[test]
fn replay_vlp16_unpaced() {
    let d = capture(VLP16);
    let stats = replay_and_check(&d, Rate::Unpaced, 1, false);
    assert_eq!(stats.data_sent, 84);
}

#[test]
fn replay_hdl32e_unpaced_with_position_packets() {
    let d = capture(HDL32E);
    let stats = replay_and_check(&d, Rate::Unpaced, 1, true);
    assert_eq!(
        (stats.data_sent, stats.position_sent, stats.skipped),
        (876, 100, 0)
    );
    println!(
        "976 datagrams unpaced over loopback in {} us",
        stats.elapsed_ns / 1000
    );
    // Without a position target they are skipped, not sent to the data port.
    let stats = replay_and_check(&d, Rate::Unpaced, 1, false);
    assert_eq!(
        (stats.data_sent, stats.position_sent, stats.skipped),
        (876, 0, 100)
    );
}

#[test]
fn replay_hdl32e_at_ten_times_real_time() {
    let d = capture(HDL32E);
    let span = CaptureSpan::of(d.iter().map(|d| d.ts_ns)).unwrap();
    let stats = replay_and_check(&d, Rate::Scaled(10.0), 1, true);
    // The last datagram is not sent before it is due.
    let min = (span.last_ns - span.first_ns) / 10;
    assert!(stats.elapsed_ns >= min, "{} < {min}", stats.elapsed_ns);
    println!(
        "span {} ms at 10x: elapsed {} ms, worst lateness {} us",
        (span.last_ns - span.first_ns) / 1_000_000,
        stats.elapsed_ns / 1_000_000,
        stats.max_late_ns / 1000
    );
}

#[test]
fn replay_vlp16_looped_paced() {
    let d = capture(VLP16);
    let span = CaptureSpan::of(d.iter().map(|d| d.ts_ns)).unwrap();
    let stats = replay_and_check(&d, Rate::Scaled(5.0), 3, false);
    // Third pass ends two loop periods plus one span after the start.
    let min = (2 * span.loop_period_ns() + (span.last_ns - span.first_ns)) / 5;
    assert!(stats.elapsed_ns >= min, "{} < {min}", stats.elapsed_ns);
}
