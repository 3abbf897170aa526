//! `hydraview demo`: the whole system on the fixture recording, with no
//! arguments and no config. The pcap is replayed over loopback UDP and the
//! camera recordings through the camera replay source, in real time; the
//! fused frames go out on iceoryx2 under a prefix unique to this run; a
//! `hydraview view` in a second process receives them and draws the
//! panoramas. Everything lands in `demo-out/`:
//!
//! - `snapshots/panorama_*.png`, `cam*_*.png`: what the subscriber saw,
//!   points drawn red near, green far;
//! - `sync.csv`: per scan and camera the target time, the chosen frame's
//!   time (pipeline clock and recording clock), gap, threshold and status;
//! - `sync_gaps.png`: the gaps per camera over scans (paper Figs. 13–14);
//! - `latency.csv` + `latency.txt`: per-stage latencies of the daemon and
//!   the subscriber's end-to-end latency;
//! - `view.log`: the subscriber's one line per frame;
//! - `hydraview.mcap`: the fused output in the ROS 2 MCAP profile (clouds,
//!   chosen JPEGs, camera_info, `/tf_static`, sync decisions), for
//!   Foxglove, Lichtblick, `ros2 bag` or `rosbags` (`--no-mcap` skips it).

use std::io::{BufRead, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use hydraview::pipeline::{
    self, CameraSource, LidarSource, McapConfig, PipelineConfig, PipelineEvent, PublishedFrame,
    ReplayRate,
};
use hydraview::rig::Rig;
use hydraview::sync::SyncStatus;

use hydraview::plot::sync_gaps::render_png;
use hydraview::run_report;

/// Arguments of `hydraview demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording to replay (default: the repository's `fixtures/demo`).
    #[arg(long)]
    pub fixture: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Service prefix (default `hydraview-demo-<pid>`, unique per run).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Do not start the subscriber process.
    #[arg(long)]
    pub no_subscriber: bool,
    /// Subscriber writes snapshots of every N-th frame.
    #[arg(long, default_value_t = 1)]
    pub snapshot_every: u64,
    /// Do not record `<out>/hydraview.mcap`.
    #[arg(long)]
    pub no_mcap: bool,
    /// Also serve the fused output live over the Foxglove WebSocket
    /// protocol on this address (e.g. `127.0.0.1:8765`; open
    /// `ws://127.0.0.1:8765` in Foxglove or Lichtblick).
    #[arg(long)]
    pub foxglove: Option<std::net::SocketAddr>,
    /// Also publish the fused output on ROS 2 over DDS (`ros2 topic echo
    /// /hydraview/points`, RViz), on every interface with multicast
    /// discovery unless `--ros2-loopback`.
    #[arg(long)]
    pub ros2: bool,
    /// The DDS domain of `--ros2` (`ROS_DOMAIN_ID`).
    #[arg(long, default_value_t = 0, requires = "ros2")]
    pub ros2_domain: u16,
    /// Keep `--ros2` on this host: interface `lo`, multicast off, the
    /// unicast peer 127.0.0.1 (give a subscriber the same settings).
    #[arg(long, requires = "ros2")]
    pub ros2_loopback: bool,
}

/// The rig's constant LiDAR delay: the simulator notes it in
/// `truth/sim.toml` (packet duration + link latency); a real rig measures it.
pub(crate) fn lidar_delay_ns(fixture: &Path) -> u64 {
    let Ok(text) = std::fs::read_to_string(fixture.join("truth/sim.toml")) else {
        return 0;
    };
    let Ok(v) = text.parse::<toml::Table>() else {
        return 0;
    };
    let get = |k: &str| v.get(k).and_then(|x| x.as_integer()).unwrap_or(0).max(0) as u64;
    get("packet_interval_ns") + get("latency_ns")
}

/// Runs the demo.
pub fn run(args: Args) -> anyhow::Result<()> {
    let fixture = hydraview::demo_fixture::locate(args.fixture.as_deref())?;
    let rig_path = fixture.join("rig.toml");
    let rig = Rig::load(&rig_path).with_context(|| format!("loading {}", rig_path.display()))?;
    let pcap = fixture.join("lidar.pcap");
    let prefix = args
        .prefix
        .unwrap_or_else(|| format!("hydraview-demo-{}", std::process::id()));
    let out = args.out;
    let snapshots = out.join("snapshots");
    std::fs::create_dir_all(&snapshots)
        .with_context(|| format!("creating {}", snapshots.display()))?;
    let expected_scans = expected_scans(&pcap, rig.lidar.rpm)?;

    let mut config = PipelineConfig::new(
        rig.clone(),
        LidarSource::Pcap {
            path: pcap,
            rate: ReplayRate::RealTime,
        },
        CameraSource::Recording {
            dir: fixture.join("cameras"),
            rate: ReplayRate::RealTime,
        },
    );
    config.prefix = prefix.clone();
    config.lidar_delay_ns = lidar_delay_ns(&fixture);
    config.heartbeat = Duration::from_millis(250);
    let mcap_path = out.join("hydraview.mcap");
    let config_mcap = !args.no_mcap;
    config.ros.foxglove = args.foxglove;
    if args.ros2 {
        let mut dds = ros2_dds::DdsConfig {
            domain_id: args.ros2_domain,
            ..ros2_dds::DdsConfig::default()
        };
        if args.ros2_loopback {
            dds.interface = Some("lo".into());
            dds.multicast = false;
            dds.peers = vec![std::net::Ipv4Addr::LOCALHOST.into()];
        }
        config.ros.ros2 = Some(hydraview::pipeline::Ros2Config {
            dds,
            odometry_topic: None,
        });
    }
    if config_mcap {
        // A previous demo's file is replaced, not kept beside (the
        // recorder never overwrites on its own).
        match std::fs::remove_file(&mcap_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("removing {}", mcap_path.display()))
            }
            _ => {}
        }
        config.ros.mcap = Some(McapConfig::new(mcap_path.to_string_lossy().into_owned()));
    }

    let mut viewer = if args.no_subscriber {
        None
    } else {
        Some(spawn_viewer(
            &prefix,
            &out,
            &snapshots,
            args.snapshot_every,
        )?)
    };

    let (tx, rx) = crossbeam_channel::bounded(1024);
    let stop = Arc::new(AtomicBool::new(false));
    let pipeline = std::thread::Builder::new()
        .name("hv-demo-pipeline".to_owned())
        .spawn(move || pipeline::run_blocking(config, stop, Some(tx)))
        .context("starting the pipeline thread")?;

    let mut frames: Vec<PublishedFrame> = Vec::new();
    let started = Instant::now();
    for ev in rx.iter() {
        if let PipelineEvent::Published(f) = ev {
            frames.push(f);
            progress(frames.len(), expected_scans, &frames, started);
        }
    }
    eprintln!();
    let summary = match pipeline.join() {
        Ok(r) => r.context("pipeline")?,
        Err(_) => anyhow::bail!("the pipeline thread panicked"),
    };
    let clock = summary.replay_clock.map(|c| (c.origin_ns, c.start_ns));
    let last_scan = frames.last().map(|f| f.scan_seq);
    let view_lines = match viewer.as_mut() {
        Some(v) => finish_viewer(v, &out.join("view.log"), last_scan)?,
        None => Vec::new(),
    };

    let write = |name: &str, bytes: &[u8]| {
        let path = out.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))
    };
    write(
        "sync.csv",
        run_report::sync_csv(&rig, &frames, clock).as_bytes(),
    )?;
    write(
        "sync_gaps.png",
        &render_png(&run_report::gap_series(&rig, &frames))?,
    )?;
    let subscriber = run_report::subscriber_latency(&view_lines);
    let report = run_report::latency_text(&summary, &subscriber);
    write("latency.txt", report.as_bytes())?;
    write(
        "latency.csv",
        run_report::latency_csv(&summary, &subscriber).as_bytes(),
    )?;
    eprint!("{report}");
    eprintln!(
        "demo: {} fused frames published, {} received by the subscriber; output in {}",
        frames.len(),
        view_lines.len(),
        out.display()
    );
    if config_mcap {
        eprintln!(
            "demo: {} messages recorded in {} ({} dropped)",
            summary.counters.mcap_messages,
            mcap_path.display(),
            summary.counters.mcap_dropped
        );
    }
    if args.ros2 {
        eprintln!(
            "demo: {} messages published on ROS 2 (DDS domain {}), {} dropped",
            summary.counters.ros2_messages, args.ros2_domain, summary.counters.ros2_dropped
        );
    }
    if frames.is_empty() {
        anyhow::bail!("no fused frame was published");
    }
    if !args.no_subscriber && view_lines.is_empty() {
        anyhow::bail!(
            "the subscriber received no frame (see {})",
            out.join("view.log").display()
        );
    }
    Ok(())
}

/// Scans the capture spans: its duration over a revolution.
fn expected_scans(pcap: &Path, rpm: f64) -> anyhow::Result<usize> {
    let span = velodyne::replay::CaptureSpan::of_file(pcap)
        .with_context(|| format!("reading {}", pcap.display()))?
        .with_context(|| format!("{}: no timed packets", pcap.display()))?;
    let rev = 60e9 / rpm.max(1.0);
    Ok(((span.duration_ns() as f64 / rev).floor() as usize).max(1))
}

fn progress(done: usize, total: usize, frames: &[PublishedFrame], started: Instant) {
    let width = 30;
    let filled = (done * width / total.max(1)).min(width);
    let (mut fresh, mut late, mut missing) = (0, 0, 0);
    for d in frames.iter().flat_map(|f| &f.decisions) {
        match d.status {
            SyncStatus::Fresh => fresh += 1,
            SyncStatus::Late => late += 1,
            SyncStatus::Missing => missing += 1,
        }
    }
    eprint!(
        "\r[{}{}] {done}/{total} scans  {:.1} s  fresh {fresh} late {late} missing {missing} ",
        "#".repeat(filled),
        ".".repeat(width - filled),
        started.elapsed().as_secs_f64()
    );
}

/// `hydraview view` on `prefix` from this same binary, waiting up to 20 s
/// for the daemon's services and 30 s between frames.
pub(super) fn view_command(prefix: &str) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the hydraview binary")?;
    let mut cmd = Command::new(exe);
    cmd.args([
        "view",
        "--prefix",
        prefix,
        "--wait",
        "20",
        "--timeout",
        "30",
    ]);
    Ok(cmd)
}

fn spawn_viewer(prefix: &str, out: &Path, snapshots: &Path, every: u64) -> anyhow::Result<Child> {
    let log = std::fs::File::create(out.join("view.stderr"))
        .with_context(|| format!("creating {}", out.join("view.stderr").display()))?;
    view_command(prefix)?
        .arg("--checksum")
        .arg("--snapshot")
        .arg(snapshots)
        .args(["--snapshot-every", &every.max(1).to_string()])
        .stdout(Stdio::piped())
        .stderr(log)
        .spawn()
        .context("starting `hydraview view`")
}

/// The child's stdout as a channel of lines, read by a thread of its own
/// from now on, so a full pipe never blocks the child.
pub(super) fn stdout_lines(
    child: &mut Child,
    what: &'static str,
) -> anyhow::Result<crossbeam_channel::Receiver<String>> {
    let stdout = child.stdout.take().context(what)?;
    let (tx, rx) = crossbeam_channel::unbounded();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    Ok(rx)
}

/// Reads the viewer's lines until it has shown `last_scan` (or 5 s pass),
/// then stops it; writes them to `log`.
fn finish_viewer(
    child: &mut Child,
    log: &Path,
    last_scan: Option<u64>,
) -> anyhow::Result<Vec<String>> {
    let rx = stdout_lines(child, "viewer stdout")?;
    let mut lines = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    let last = last_scan.map(|s| format!(" scan={s} "));
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let done = last.as_ref().is_some_and(|l| line.contains(l.as_str()));
                lines.push(line);
                if done {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    // The viewer would wait for more frames; it has all there are.
    let _ = child.kill();
    let _ = child.wait();
    lines.extend(rx.try_iter());
    let mut f =
        std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    for l in &lines {
        writeln!(f, "{l}")?;
    }
    Ok(lines)
}
