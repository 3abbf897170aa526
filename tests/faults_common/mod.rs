//! Shared by the fault-injection tests: the demo fixture, a pipeline run
//! on a mutated capture, and the checks every fault test makes (no scan
//! silently lost, every camera still synchronized).

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use hydraview::faults::{self, TimedPacket};
use hydraview::pipeline::{
    self, CameraSource, LidarSource, PipelineConfig, PipelineEvent, ReplayRate, ScanLedger, Summary,
};
use hydraview::rig::Rig;
use hydraview::sync::SyncStatus;

/// The demo fixture directory; panics with a clear message when missing.
pub fn fixture() -> PathBuf {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"));
    assert!(
        dir.join("rig.toml").exists() && dir.join("lidar.pcap").exists(),
        "fixture {} missing (rig.toml, lidar.pcap, cameras/)",
        dir.display()
    );
    dir
}

/// The fixture's rig.
pub fn rig() -> Rig {
    let path = fixture().join("rig.toml");
    Rig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The fixture's data packets.
pub fn clean_packets() -> Vec<TimedPacket> {
    let path = fixture().join("lidar.pcap");
    faults::read_data_packets(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A prefix no other test or process uses.
pub fn prefix(name: &str) -> String {
    format!("hv-fault-{name}-{}", std::process::id())
}

/// What a run produced: its summary and, per camera, the decisions of
/// every published frame.
pub struct Outcome {
    pub summary: Summary,
    /// Per camera: (fresh, late, missing) over the published frames.
    pub decisions: Vec<(u64, u64, u64)>,
    /// Scan start times of the published frames.
    pub published_starts: Vec<u64>,
}

/// Runs the pipeline until its replay ends, collecting events.
pub fn run(config: PipelineConfig) -> Outcome {
    let cams = config.rig.cameras.len();
    let (tx, rx) = crossbeam_channel::unbounded();
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), Some(tx))
        .unwrap_or_else(|e| panic!("pipeline failed: {e}"));
    let mut decisions = vec![(0, 0, 0); cams];
    let mut published_starts = Vec::new();
    for ev in rx.try_iter() {
        if let PipelineEvent::Published(p) = ev {
            published_starts.push(p.scan_start_ns);
            for d in &p.decisions {
                let e = &mut decisions[d.camera];
                match d.status {
                    SyncStatus::Fresh => e.0 += 1,
                    SyncStatus::Late => e.1 += 1,
                    SyncStatus::Missing => e.2 += 1,
                }
            }
        }
    }
    Outcome {
        summary,
        decisions,
        published_starts,
    }
}

/// Writes `packets` to a pcap in a fresh temp dir and runs the fixture's
/// cameras with it.
pub fn run_pcap(name: &str, rig: Rig, packets: &[TimedPacket]) -> Outcome {
    let dir = std::env::temp_dir().join(prefix(name));
    std::fs::create_dir_all(&dir).unwrap();
    let pcap = dir.join("lidar.pcap");
    faults::write_pcap(&pcap, packets).unwrap();
    let mut config = PipelineConfig::new(
        rig,
        LidarSource::Pcap {
            path: pcap,
            rate: ReplayRate::RealTime,
        },
        CameraSource::Recording {
            dir: fixture().join("cameras"),
            rate: ReplayRate::RealTime,
        },
    );
    config.prefix = prefix(name);
    let out = run(config);
    let _ = std::fs::remove_dir_all(&dir);
    out
}

/// Every scan handed on is published, flagged or counted as dropped.
pub fn assert_every_scan_accounted(s: &Summary) {
    let ledger = ScanLedger::of(&s.counters);
    assert!(ledger.assembled > 0, "no scan at all: {:?}", s.counters);
    assert_eq!(
        ledger.unaccounted(),
        0,
        "scans silently lost: {ledger:?} from {:?}",
        s.counters
    );
    assert_eq!(
        s.lidar.scans, s.counters.scans,
        "the assembler's scans and the pipeline's differ"
    );
}

/// Every camera kept being synchronized: some Fresh decisions, and Fresh
/// or Late in at least `min_share` of the published frames. (On an idle
/// machine the fixture gives ~98 % Fresh; the bound leaves room for a
/// loaded CI machine, where the camera tasks are late to the sync stage.)
pub fn assert_cameras_fresh(o: &Outcome, min_share: f64) {
    let published = o.summary.counters.published;
    assert!(published > 0, "nothing published: {:?}", o.summary.counters);
    for (c, (fresh, late, missing)) in o.decisions.iter().enumerate() {
        assert!(
            *fresh > 0 && (fresh + late) as f64 >= min_share * published as f64,
            "camera {c}: fresh {fresh}, late {late}, missing {missing} of {published} published \
             (LiDAR clock resets {}: a false one, from a loaded machine delaying packets, \
             shifts the scans off the frames)",
            o.summary.lidar.clock_resets
        );
    }
}

/// Serializes the pipeline runs of one test binary: each is real time and
/// many threads; run together on a small machine they would measure the
/// machine, not the fault.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A UDP port free on loopback a moment ago.
pub fn free_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// Runs the pipeline on a live UDP source at `bind` (filtering by `sensor`)
/// with the fixture's cameras, while `send` (given the pipeline's start
/// time, roughly) sends whatever it likes; stops 2 s after `send`
/// returns.
pub fn run_udp(
    name: &str,
    bind: std::net::SocketAddr,
    sensor: Option<std::net::IpAddr>,
    send: impl FnOnce() + Send + 'static,
) -> Outcome {
    let mut config = PipelineConfig::new(
        rig(),
        LidarSource::Udp { bind, sensor },
        CameraSource::Recording {
            dir: fixture().join("cameras"),
            rate: ReplayRate::RealTime,
        },
    );
    config.prefix = prefix(name);
    let stop = Arc::new(AtomicBool::new(false));
    let stopper = stop.clone();
    let sender = std::thread::spawn(move || {
        // The cameras start 300 ms after the pipeline (its replay lead).
        std::thread::sleep(std::time::Duration::from_millis(300));
        send();
        // Room for a loaded receive thread to drain the socket.
        std::thread::sleep(std::time::Duration::from_millis(2000));
        stopper.store(true, std::sync::atomic::Ordering::Relaxed);
    });
    let cams = config.rig.cameras.len();
    let (tx, rx) = crossbeam_channel::unbounded();
    let summary = pipeline::run_blocking(config, stop, Some(tx))
        .unwrap_or_else(|e| panic!("pipeline failed: {e}"));
    sender.join().unwrap();
    let mut decisions = vec![(0, 0, 0); cams];
    let mut published_starts = Vec::new();
    for ev in rx.try_iter() {
        if let PipelineEvent::Published(p) = ev {
            published_starts.push(p.scan_start_ns);
            for d in &p.decisions {
                let e = &mut decisions[d.camera];
                match d.status {
                    SyncStatus::Fresh => e.0 += 1,
                    SyncStatus::Late => e.1 += 1,
                    SyncStatus::Missing => e.2 += 1,
                }
            }
        }
    }
    Outcome {
        summary,
        decisions,
        published_starts,
    }
}

/// Sends `packets` from `socket` to `to`, paced by their capture times;
/// `between` is called after each and may send more.
pub fn send_paced(
    socket: &std::net::UdpSocket,
    to: std::net::SocketAddr,
    packets: &[TimedPacket],
    mut between: impl FnMut(usize),
) {
    let Some(first) = packets.first() else { return };
    let start = std::time::Instant::now();
    for (i, p) in packets.iter().enumerate() {
        let due = std::time::Duration::from_nanos(p.ts_ns.saturating_sub(first.ts_ns));
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        socket.send_to(&p.payload, to).unwrap();
        between(i);
    }
}

/// Per camera, synchronized (Fresh or Late) in at least `min_share` of
/// the published frames: for live sources whose start is only roughly
/// aligned with the cameras'.
pub fn assert_cameras_synchronized(o: &Outcome, min_share: f64) {
    let published = o.summary.counters.published;
    assert!(published > 0, "nothing published: {:?}", o.summary.counters);
    for (c, (fresh, late, missing)) in o.decisions.iter().enumerate() {
        assert!(
            (fresh + late) as f64 >= min_share * published as f64,
            "camera {c}: fresh {fresh}, late {late}, missing {missing} of {published} published"
        );
    }
}

/// Everything the pipeline logs from now on in this test binary (a global
/// subscriber, installed once; filter the lines by what a test caused).
pub fn captured_log() -> String {
    let buf = log_buffer();
    let bytes = buf.lock().unwrap_or_else(|p| p.into_inner());
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Installs the capturing subscriber (idempotent).
pub fn capture_log() {
    let _ = log_buffer();
}

fn log_buffer() -> Arc<std::sync::Mutex<Vec<u8>>> {
    static BUF: std::sync::OnceLock<Arc<std::sync::Mutex<Vec<u8>>>> = std::sync::OnceLock::new();
    BUF.get_or_init(|| {
        let buf = Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = buf.clone();
        let _ = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_max_level(tracing::Level::WARN)
            .with_writer(move || LogSink(sink.clone()))
            .try_init();
        buf
    })
    .clone()
}

struct LogSink(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for LogSink {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
