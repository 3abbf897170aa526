//! `hydraview run`: the vehicle daemon. Loads the daemon config, runs the
//! pipeline until SIGTERM/SIGINT, and keeps systemd informed over
//! `NOTIFY_SOCKET` (READY, STATUS, WATCHDOG, STOPPING) as decided by
//! [`hydraview::supervisor::Supervisor`] from the pipeline's events.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use hydraview::config::{
    CameraInput, DaemonConfig, LidarInput, Pace, RigSource, SyncThreshold, Workers,
    DEFAULT_CONFIG_PATH,
};
use hydraview::notify::{watchdog_interval_from_env, Notifier, NotifyState};
use hydraview::pipeline::{
    self, CameraSource, LidarSource, PipelineConfig, PipelineEvent, ReplayRate, Summary,
};
use hydraview::sync::{SyncConfig, ThresholdMode};
use hydraview::transport::Qos;

use hydraview::supervisor::{Action, Supervisor, SupervisorConfig};

/// Arguments of `hydraview run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Daemon configuration file (see config/hydraview.toml).
    #[arg(long, default_value = DEFAULT_CONFIG_PATH)]
    pub config: PathBuf,
    /// Only load and check the configuration, print what would run, exit.
    #[arg(long)]
    pub check: bool,
    /// Only load the configuration and print, as `key=value` lines for
    /// systemd/install.sh, what the host must allow: `sensor=` (the LiDAR's
    /// address, empty when any is accepted) and `recv_buffer_bytes=` (empty
    /// when the LiDAR input is not a UDP socket).
    #[arg(long, conflicts_with = "check")]
    pub host_settings: bool,
}

/// Longest pause between pipeline heartbeats. Each heartbeat may carry a
/// watchdog ping, so it is also kept well under the watchdog period.
const MAX_HEARTBEAT: Duration = Duration::from_secs(1);

/// How often the supervisor looks at the clock without an event (ready
/// timeout, summaries).
const TICK: Duration = Duration::from_millis(100);

/// Runs the daemon until a signal or, for a replayed source, the end of
/// the recording.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = DaemonConfig::load(&args.config)?;
    if args.host_settings {
        let (sensor, recv) = match &config.lidar {
            LidarInput::Udp {
                sensor,
                recv_buffer_bytes,
                ..
            } => (
                sensor.map(|a| a.to_string()).unwrap_or_default(),
                recv_buffer_bytes.to_string(),
            ),
            _ => (String::new(), String::new()),
        };
        println!("sensor={sensor}\nrecv_buffer_bytes={recv}");
        return Ok(());
    }
    if args.check {
        // iceoryx2's file is checked too: a typo there would otherwise
        // only show when the daemon starts.
        if let Some(path) = &config.transport.iceoryx2_config {
            hydraview::transport::read_iceoryx2_config(path)?;
        }
        println!("{}", describe(&config));
        return Ok(());
    }
    // Before any node: every publisher of this process uses this config.
    // A file in use is logged by the transport; the defaults are said here
    // so that the daemon's log always states its iceoryx2 config.
    let iceoryx2 =
        hydraview::transport::use_iceoryx2_config(config.transport.iceoryx2_config.as_deref())?;
    if iceoryx2 == hydraview::transport::Iceoryx2ConfigSource::Defaults {
        tracing::info!("iceoryx2 config: {iceoryx2}");
    }
    let notifier = Notifier::from_env()?.map(Arc::new);
    let watchdog = watchdog_interval_from_env()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .thread_name("hv-run")
        .build()
        .context("cannot start the tokio runtime")?;
    runtime.block_on(daemon(config, notifier, watchdog))
}

/// One paragraph of what the config asks for.
fn describe(c: &DaemonConfig) -> String {
    let rig = match &c.rig_source {
        RigSource::File(p) => p.display().to_string(),
        RigSource::Inline => "inline".to_string(),
    };
    let lidar = match &c.lidar {
        LidarInput::Udp { bind, sensor, .. } => format!(
            "udp {bind}{}",
            sensor.map_or(String::new(), |s| format!(" from {s}"))
        ),
        LidarInput::Pcap { path, pace } => format!("pcap {} ({pace:?})", path.display()),
        LidarInput::Mcap { path, pace } => format!("mcap {} ({pace:?})", path.display()),
    };
    let cameras = match &c.cameras {
        CameraInput::V4l2 => "v4l2".to_string(),
        CameraInput::Recording { dir, pace } => format!("recording {} ({pace:?})", dir.display()),
        CameraInput::Mcap { path, pace } => format!("mcap {} ({pace:?})", path.display()),
    };
    let names: Vec<&str> = c.rig.cameras.iter().map(|c| c.name.as_str()).collect();
    format!(
        "config {}: rig {rig} ({} {} rpm; cameras {}); lidar {lidar}; cameras {cameras}; \
         services {}/…; max {} subscribers ({} per view); iceoryx2 config {}",
        c.path.display(),
        c.rig.lidar.model,
        c.rig.lidar.rpm,
        names.join(", "),
        c.transport.prefix,
        c.transport.max_subscribers,
        c.transport.max_view_subscribers,
        c.transport
            .iceoryx2_config
            .as_ref()
            .map_or("searched".to_string(), |p| p.display().to_string()),
    )
}

fn rate(p: Pace) -> ReplayRate {
    match p {
        Pace::RealTime => ReplayRate::RealTime,
        Pace::AsFastAsPossible => ReplayRate::AsFastAsPossible,
    }
}

/// The pipeline's settings from the daemon's.
pub fn pipeline_config(c: &DaemonConfig, watchdog: Option<Duration>) -> PipelineConfig {
    let (lidar, recv_buffer_bytes) = match &c.lidar {
        LidarInput::Udp {
            bind,
            sensor,
            recv_buffer_bytes,
        } => (
            LidarSource::Udp {
                bind: *bind,
                sensor: *sensor,
            },
            Some(*recv_buffer_bytes),
        ),
        LidarInput::Pcap { path, pace } => (
            LidarSource::Pcap {
                path: path.clone(),
                rate: rate(*pace),
            },
            None,
        ),
        // Replayed from what `import_replay` writes.
        LidarInput::Mcap { pace, .. } => (
            LidarSource::Pcap {
                path: replay_dir().join("lidar.pcap"),
                rate: rate(*pace),
            },
            None,
        ),
    };
    let cameras = match &c.cameras {
        CameraInput::V4l2 => CameraSource::V4l2,
        CameraInput::Recording { dir, pace } => CameraSource::Recording {
            dir: dir.clone(),
            rate: rate(*pace),
        },
        CameraInput::Mcap { pace, .. } => CameraSource::Recording {
            dir: replay_dir().join("cameras"),
            rate: rate(*pace),
        },
    };
    let mut p = PipelineConfig::new(c.rig.clone(), lidar, cameras);
    p.prefix = c.transport.prefix.clone();
    // A replay's loopback socket keeps the pipeline's default buffer: the
    // config rejects `recv_buffer_bytes` with `source = "pcap"`.
    if let Some(bytes) = recv_buffer_bytes {
        p.recv_buffer_bytes = bytes;
    }
    // One `max_subscribers` for fused and points, as the config file says
    // ("per service"); the views have their own, smaller budget.
    p.fused_qos = Qos::FRAMES.with_max_subscribers(c.transport.max_subscribers);
    p.points_qos = Qos::POINTS.with_max_subscribers(c.transport.max_subscribers);
    p.view_qos = Qos::VIEWS.with_max_subscribers(c.transport.max_view_subscribers);
    p.record = c.record_dir.clone();
    p.ros = c.ros.clone();
    p.position_port = c.position_port;
    p.sync = SyncConfig {
        threshold: match c.sync {
            SyncThreshold::Auto => ThresholdMode::Auto,
            SyncThreshold::Fixed(d) => ThresholdMode::FixedNs(d.as_nanos() as u64),
        },
        max_wait_after_sweep: c.view_max_wait,
        ..SyncConfig::default()
    };
    p.workers = match c.workers {
        Workers::Auto => 0,
        Workers::Count(n) => n.get(),
    };
    p.lidar_delay_ns = c.lidar_delay.as_nanos() as u64;
    p.reorder_packets = c.reorder_packets;
    p.compensation = c.compensation;
    p.motion_input = c.motion_input;
    p.motion_stale_after = c.motion_stale_after;
    // Four heartbeats per watchdog period: one lost or late heartbeat
    // (a busy machine) does not get the daemon killed.
    p.heartbeat = watchdog.map_or(MAX_HEARTBEAT, |w| (w / 4).clamp(TICK, MAX_HEARTBEAT));
    p
}

async fn daemon(
    config: DaemonConfig,
    notifier: Option<Arc<Notifier>>,
    watchdog: Option<Duration>,
) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    // Installed before the pipeline starts: a SIGTERM during start-up must
    // end in a clean stop, not the default action.
    let mut term = signal(SignalKind::terminate()).context("cannot handle SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("cannot handle SIGINT")?;

    tracing::info!("hydraview run: {}", describe(&config));
    if let Some(w) = watchdog {
        tracing::info!("systemd watchdog: {:.1}s", w.as_secs_f64());
    }
    let _replay = import_replay(&config)?;
    let pipeline_config = pipeline_config(&config, watchdog);

    let start = Instant::now();
    let (events_tx, events_rx) = crossbeam_channel::bounded::<PipelineEvent>(256);
    let supervisor = Supervisor::new(SupervisorConfig {
        cameras: config.rig.cameras.iter().map(|c| c.name.clone()).collect(),
        ready_timeout: config.watchdog.ready_timeout,
        stall_timeout: config.watchdog.stall_timeout,
        watchdog: watchdog.is_some() && notifier.is_some(),
        summary_period: config.summary_period,
    });
    let done = Arc::new(AtomicBool::new(false));
    let supervisor_thread = {
        let notifier = notifier.clone();
        let done = done.clone();
        std::thread::Builder::new()
            .name("hv-supervisor".into())
            .spawn(move || supervise(supervisor, events_rx, notifier.as_deref(), start, &done))
            .context("cannot start the supervisor thread")?
    };

    let stop_notifier = notifier.clone();
    let shutdown = async move {
        let name = tokio::select! {
            _ = term.recv() => "SIGTERM",
            _ = int.recv() => "SIGINT",
        };
        tracing::info!("{name}: stopping");
        send(
            stop_notifier.as_deref(),
            &[
                NotifyState::Stopping,
                NotifyState::Status(format!("{name}: stopping")),
            ],
        );
    };
    let result = pipeline::run(pipeline_config, shutdown, Some(events_tx)).await;
    done.store(true, Ordering::Relaxed);
    if supervisor_thread.join().is_err() {
        tracing::error!("the supervisor thread panicked");
    }
    match result {
        Ok(summary) => {
            log_final(&summary);
            send(
                notifier.as_deref(),
                &[NotifyState::Stopping, NotifyState::Status("stopped".into())],
            );
            Ok(())
        }
        Err(e) => {
            send(
                notifier.as_deref(),
                &[NotifyState::Status(format!("failed: {e}"))],
            );
            Err(e).context("pipeline")
        }
    }
}

/// The supervisor loop: events and ticks in, notifications and logs out,
/// until the pipeline drops its event sender or `done` is set.
fn supervise(
    mut supervisor: Supervisor,
    events: crossbeam_channel::Receiver<PipelineEvent>,
    notifier: Option<&Notifier>,
    start: Instant,
    done: &AtomicBool,
) {
    use crossbeam_channel::RecvTimeoutError;
    loop {
        let actions = match events.recv_timeout(TICK) {
            Ok(event) => supervisor.on_event(&event, start.elapsed()),
            Err(RecvTimeoutError::Timeout) if done.load(Ordering::Relaxed) => break,
            Err(RecvTimeoutError::Timeout) => Vec::new(),
            Err(RecvTimeoutError::Disconnected) => break,
        };
        perform(actions, notifier);
        perform(supervisor.on_tick(start.elapsed()), notifier);
    }
    if !supervisor.is_ready() {
        tracing::warn!(
            "stopped before every sensor streamed; missing: {}",
            supervisor.missing_sensors().join(", ")
        );
    }
}

fn perform(actions: Vec<Action>, notifier: Option<&Notifier>) {
    for a in actions {
        match a {
            Action::Notify(states) => {
                if states.contains(&NotifyState::Ready) {
                    tracing::info!("ready");
                }
                send(notifier, &states);
            }
            Action::Warn(text) => tracing::warn!("{text}"),
            Action::Summary(s) => tracing::info!(target: "hydraview::summary", "{s}"),
        }
    }
}

/// Sends to systemd if it listens; a failure is logged, never fatal (the
/// daemon's job is the sensors, and systemd notices a silent watchdog).
fn send(notifier: Option<&Notifier>, states: &[NotifyState]) {
    if let Some(n) = notifier {
        if let Err(e) = n.notify(states) {
            tracing::warn!("{e}");
        }
    }
}

/// Where a replayed MCAP recording's raw inputs are written for the
/// replay: the service's state directory under systemd (`STATE_DIRECTORY`,
/// the one place its sandbox lets it write), else the temp directory; one
/// per process.
fn replay_dir() -> PathBuf {
    let base = std::env::var_os("STATE_DIRECTORY")
        .and_then(|v| {
            v.to_string_lossy()
                .split(':')
                .next()
                .filter(|s| !s.is_empty())
                .map(PathBuf::from)
        })
        .unwrap_or_else(std::env::temp_dir);
    base.join(format!("hydraview-replay-{}", std::process::id()))
}

/// Removes the imported replay when the daemon ends.
struct ReplayDir(PathBuf);

impl Drop for ReplayDir {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.0) {
            tracing::warn!("removing {}: {e}", self.0.display());
        }
    }
}

/// For `source = "mcap"`: the recording's raw inputs written out where
/// [`pipeline_config`] replays them from.
fn import_replay(config: &DaemonConfig) -> anyhow::Result<Option<ReplayDir>> {
    let LidarInput::Mcap { path, .. } = &config.lidar else {
        return Ok(None);
    };
    let dir = ReplayDir(replay_dir());
    let started = Instant::now();
    let imported = hydraview::pipeline::import_mcap(path, &config.rig, &dir.0)
        .with_context(|| format!("replaying {}", path.display()))?;
    tracing::info!(
        "{}: {} packets and {} frames ready to replay ({:.1} s)",
        path.display(),
        imported.packets,
        imported.frames.iter().sum::<u64>(),
        started.elapsed().as_secs_f64()
    );
    Ok(Some(dir))
}

fn log_final(s: &Summary) {
    let c = &s.counters;
    tracing::info!(
        target: "hydraview::summary",
        "run ended after {:.1}s: {} packets ({} bad), {} scans ({} dropped), {} frames ({} dropped), \
         {} published, fresh/late/missing {}/{}/{}, shared memory {:.1} MB",
        s.elapsed_ns as f64 / 1e9,
        c.packets,
        c.bad_packets,
        c.scans,
        c.scans_dropped,
        c.frames,
        c.frames_dropped,
        c.published,
        c.fresh,
        c.late,
        c.missing,
        s.shared_memory_bytes as f64 / 1e6
    );
    if c.mcap_messages + c.mcap_dropped > 0 {
        tracing::info!(
            target: "hydraview::summary",
            "MCAP recording: {} messages queued, {} dropped",
            c.mcap_messages,
            c.mcap_dropped
        );
    }
    if c.ros2_messages + c.ros2_dropped > 0 {
        tracing::info!(
            target: "hydraview::summary",
            "ROS 2 output: {} messages published, {} dropped (replaced by newer ones)",
            c.ros2_messages,
            c.ros2_dropped
        );
    }
    for (stage, lat) in &s.stages {
        tracing::info!(target: "hydraview::summary", "stage {}: {lat}", stage.name());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// A daemon config in the repository's `config/`, next to the shipped
    /// rig.
    fn daemon_config(text: &str) -> DaemonConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/test-run.toml");
        DaemonConfig::from_toml_str(&format!("rig = \"rig.toml\"\n{text}"), &path)
            .expect("config parses")
    }

    #[test]
    fn transport_and_socket_settings_reach_the_pipeline() {
        let c = daemon_config(
            "[lidar_input]\nrecv_buffer_bytes = 1048576\n\
             [transport]\nprefix = \"car7\"\nmax_subscribers = 2\nmax_view_subscribers = 3\n",
        );
        let p = pipeline_config(&c, None);
        assert_eq!(p.recv_buffer_bytes, 1 << 20);
        assert_eq!(p.prefix, "car7");
        assert_eq!(p.fused_qos.max_subscribers, 2);
        assert_eq!(p.points_qos.max_subscribers, 2);
        assert_eq!(p.view_qos.max_subscribers, 3);
        // The rest of each service's QoS is its preset's.
        assert_eq!(p.fused_qos, Qos::FRAMES.with_max_subscribers(2));
        assert_eq!(p.points_qos, Qos::POINTS.with_max_subscribers(2));
        assert_eq!(p.view_qos, Qos::VIEWS.with_max_subscribers(3));
        assert_eq!(p.fused_qos.samples(), 2 * 2 + 1);
    }

    #[test]
    fn defaults_are_the_pipelines_own() {
        let c = daemon_config("");
        let p = pipeline_config(&c, None);
        let d = PipelineConfig::new(p.rig.clone(), p.lidar.clone(), p.cameras.clone());
        assert_eq!(p.recv_buffer_bytes, d.recv_buffer_bytes);
        assert_eq!(p.reorder_packets, d.reorder_packets);
        assert_eq!(p.fused_qos, d.fused_qos);
        assert_eq!(p.view_qos, d.view_qos);
        // `points` follows the daemon's per-service `max_subscribers` (4),
        // not the library's roomier preset.
        assert_eq!(
            p.points_qos,
            Qos::POINTS.with_max_subscribers(c.transport.max_subscribers)
        );
    }

    #[test]
    fn other_daemon_settings_reach_the_pipeline() {
        let c = daemon_config(
            "[sync]\nthreshold = \"fixed\"\nthreshold_ms = 12.5\nlidar_delay_ms = 1.5\n\
             view_max_wait_ms = 0.5\n\
             [pipeline]\nworkers = 3\nreorder_packets = 0\n[record]\ndir = \"/tmp/hv-rec\"\n",
        );
        let p = pipeline_config(&c, Some(Duration::from_secs(2)));
        assert_eq!(p.sync.threshold, ThresholdMode::FixedNs(12_500_000));
        assert_eq!(p.lidar_delay_ns, 1_500_000);
        assert_eq!(
            p.sync.max_wait_after_sweep,
            Some(Duration::from_micros(500))
        );
        assert_eq!(p.workers, 3);
        assert_eq!(p.reorder_packets, 0);
        assert_eq!(p.record, Some(PathBuf::from("/tmp/hv-rec")));
        // A quarter of the watchdog period.
        assert_eq!(p.heartbeat, Duration::from_millis(500));
    }
}
