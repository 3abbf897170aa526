//! Shared helpers of the iceoryx2 tests: a small layout, a frame pattern
//! whose checksums the test knows, second processes, and `view` output
//! parsing.

#![allow(dead_code)]

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hydraview::fusion::{FusedLayout, LayerKind};
use hydraview::subscribe::layer_checksum;
use hydraview::sync::{FrameStamp, SyncDecision, SyncStatus};
use hydraview::transport::{monotonic_now_ns, FusedPublisher, FusedSample};

/// The environment variable that turns this test binary into a peer.
pub const PEER_ENV: &str = "HYDRAVIEW_TEST_PEER";

/// A prefix no other test (or earlier run) uses.
pub fn prefix(name: &str) -> String {
    format!("hvtest-{}-{name}", std::process::id())
}

/// Two cameras of different sizes, three layers: small enough to fill
/// in microseconds, irregular enough to catch offset mistakes.
pub fn layout() -> FusedLayout {
    FusedLayout::new(
        &[(64, 48), (30, 20)],
        &[LayerKind::Rgb, LayerKind::Depth, LayerKind::Intensity],
    )
    .expect("test layout")
}

/// What a subscriber must see for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Expected {
    pub scan: u64,
    pub cams: String,
    pub sums: String,
}

/// Fills every layer with a pattern of `n`, sets scan and decisions, and
/// returns what `view --checksum` must print for it.
pub fn fill(sample: &mut FusedSample<'_>, n: u64) -> Expected {
    let now = monotonic_now_ns();
    sample.set_scan(n + 1000, now - 100_000_000, now);
    let mut cams = Vec::new();
    let mut sums = Vec::new();
    let ncams = sample.header().cameras().len();
    for c in 0..ncams {
        let status = match (n + c as u64) % 3 {
            0 => SyncStatus::Fresh,
            1 => SyncStatus::Late,
            _ => SyncStatus::Missing,
        };
        let gap_ns = (n as i64 * 1_000_000 + c as i64 * 250_000) * if c % 2 == 0 { 1 } else { -1 };
        let frame = (status != SyncStatus::Missing).then_some(FrameStamp {
            seq: n * 10 + c as u64,
            time_ns: now,
        });
        sample
            .set_decision(&SyncDecision {
                camera: c,
                status,
                frame,
                target_ns: now - 50_000_000,
                gap_ns: if frame.is_some() { gap_ns } else { 0 },
                threshold_ns: 20_000_000,
            })
            .expect("decision");
        cams.push(match status {
            SyncStatus::Fresh => format!("F:{:+.2}", gap_ns as f64 / 1e6),
            SyncStatus::Late => format!("L:{:+.2}", gap_ns as f64 / 1e6),
            SyncStatus::Missing => "M".to_owned(),
        });
    }
    let mut views = sample.cameras_mut().expect("views");
    for (c, v) in views.iter_mut().enumerate() {
        let rgb = v.rgb.as_deref_mut().expect("rgb");
        for (i, b) in rgb.iter_mut().enumerate() {
            *b = (n as usize * 3 + c * 17 + i * 7) as u8;
        }
        let depth = v.depth.as_deref_mut().expect("depth");
        for (i, d) in depth.iter_mut().enumerate() {
            *d = if i % 5 == 0 {
                0.0
            } else {
                1.0 + (i as f32) * 0.01 + n as f32
            };
        }
        let inten = v.intensity.as_deref_mut().expect("intensity");
        for (i, b) in inten.iter_mut().enumerate() {
            *b = (i as u64 * 13 + n) as u8;
        }
        sums.push(format!("{c}:rgb={:016x}", layer_checksum(rgb)));
        sums.push(format!(
            "{c}:depth={:016x}",
            layer_checksum(bytemuck::cast_slice(depth))
        ));
        sums.push(format!("{c}:intensity={:016x}", layer_checksum(inten)));
    }
    Expected {
        scan: n + 1000,
        cams: cams.join(","),
        sums: sums.join(","),
    }
}

/// Publishes frame `n`, returning what a subscriber must see under the
/// sequence number the publisher gave it.
pub fn publish(publisher: &FusedPublisher, n: u64) -> (u64, Expected) {
    let mut s = publisher.loan().expect("loan");
    let e = fill(&mut s, n);
    // The sequence is assigned at send; the publisher counts from 0 and
    // every test sends through one publisher, so it equals n.
    s.send().expect("send");
    (n, e)
}

/// A running child with its stdout lines arriving on a channel.
pub struct Peer {
    pub child: Child,
    pub lines: mpsc::Receiver<String>,
}

impl Peer {
    pub fn spawn(mut cmd: Command) -> Peer {
        cmd.stdout(Stdio::piped()).stderr(Stdio::inherit());
        let mut child = cmd.spawn().expect("spawning the second process");
        let out = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Peer { child, lines }
    }

    /// Waits for a line starting with `prefix`.
    pub fn expect_line(&self, prefix: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l.starts_with(prefix) => return l,
                Ok(_) => continue,
                Err(_) => panic!("no line starting with {prefix:?} within {timeout:?}"),
            }
        }
    }

    /// SIGKILL (what `Child::kill` sends on Unix), then reap.
    pub fn kill9(&mut self) {
        use std::os::unix::process::ExitStatusExt;
        self.child.kill().expect("kill -9");
        let status = self.child.wait().expect("reap");
        assert_eq!(status.signal(), Some(9), "peer did not die of SIGKILL");
    }
}

/// `hydraview view` as the second process.
pub fn spawn_view(prefix: &str, count: u64) -> Peer {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hydraview"));
    cmd.args([
        "view",
        "--prefix",
        prefix,
        "--count",
        &count.to_string(),
        "--checksum",
        "--wait",
        "30",
        "--timeout",
        "30",
    ]);
    Peer::spawn(cmd)
}

/// This test binary re-run as a peer: `role` is `publish` or `stall`.
pub fn spawn_peer(role: &str, prefix: &str) -> Peer {
    let exe = std::env::current_exe().expect("test binary path");
    let mut cmd = Command::new(exe);
    cmd.args([
        "--exact",
        "peer_entry",
        "--ignored",
        "--nocapture",
        "--test-threads=1",
    ])
    .env(PEER_ENV, format!("{role}:{prefix}"));
    Peer::spawn(cmd)
}

/// Parses a `view --checksum` line into (sequence, what it saw).
pub fn parse_view_line(line: &str) -> (u64, Expected) {
    let field = |key: &str| -> String {
        line.split(' ')
            .find_map(|f| f.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {line:?}"))
            .to_owned()
    };
    let seq = field("seq=").parse().expect("seq");
    (
        seq,
        Expected {
            scan: field("scan=").parse().expect("scan"),
            cams: field("cams="),
            sums: field("sums="),
        },
    )
}

/// Publishes every `period` until `peer` exits (bounded by `limit`),
/// returning what was sent by sequence.
pub fn publish_until_exit(
    publisher: &FusedPublisher,
    peer: &mut Peer,
    first: u64,
    period: Duration,
    limit: Duration,
) -> HashMap<u64, Expected> {
    let deadline = Instant::now() + limit;
    let mut sent = HashMap::new();
    let mut n = first;
    loop {
        if let Some(status) = peer.child.try_wait().expect("try_wait") {
            assert!(status.success(), "subscriber process failed: {status}");
            return sent;
        }
        assert!(
            Instant::now() < deadline,
            "subscriber did not finish within {limit:?}"
        );
        let (seq, e) = publish(publisher, n);
        sent.insert(seq, e);
        n += 1;
        std::thread::sleep(period);
    }
}

/// The peer roles, run in the child process.
pub fn run_peer(spec: &str) {
    let (role, prefix) = spec.split_once(':').expect("role:prefix");
    match role {
        "publish" => {
            let p = FusedPublisher::builder()
                .prefix(prefix)
                .cameras(&layout())
                .node_name("hvtest-peer-publisher")
                .create()
                .expect("peer publisher");
            println!("\nHV_PEER_READY");
            let mut n = 0;
            // Runs until killed; bounded so a lost peer cannot live forever.
            let end = Instant::now() + Duration::from_secs(120);
            while Instant::now() < end {
                publish(&p, n);
                n += 1;
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        "stall" => {
            let sub = hydraview::subscribe::FusedSubscriber::builder()
                .prefix(prefix)
                .node_name("hvtest-peer-stall")
                .open_timeout(Duration::from_secs(30))
                .create()
                .expect("peer subscriber");
            println!("\nHV_PEER_READY");
            // Never reads: the slowest subscriber there is.
            std::thread::sleep(Duration::from_secs(120));
            drop(sub);
        }
        other => panic!("unknown peer role {other}"),
    }
}
