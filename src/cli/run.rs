//! `hydraview run`: the vehicle daemon. Loads the daemon config, runs the
//! pipeline until SIGTERM/SIGINT, and keeps systemd informed over
//! `NOTIFY_SOCKET` (READY, STATUS, WATCHDOG, STOPPING) as decided by
//! [`super::run_supervisor::Supervisor`] from the pipeline's events.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use hydraview::config::{
    CameraInput, DaemonConfig, LidarInput, Pace, RigSource, SyncThreshold, Workers,
    DEFAULT_CONFIG_PATH, DEFAULT_RECV_BUFFER_BYTES,
};
use hydraview::notify::{watchdog_interval_from_env, Notifier, NotifyState};
use hydraview::pipeline::{
    self, CameraSource, LidarSource, PipelineConfig, PipelineEvent, ReplayRate, Summary,
};
use hydraview::sync::{SyncConfig, ThresholdMode};

use super::run_supervisor::{Action, Supervisor, SupervisorConfig};

/// Arguments of `hydraview run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Daemon configuration file (see config/hydraview.toml).
    #[arg(long, default_value = DEFAULT_CONFIG_PATH)]
    pub config: PathBuf,
    /// Only load and check the configuration, print what would run, exit.
    #[arg(long)]
    pub check: bool,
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
    if args.check {
        println!("{}", describe(&config));
        return Ok(());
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
    };
    let cameras = match &c.cameras {
        CameraInput::V4l2 => "v4l2".to_string(),
        CameraInput::Recording { dir, pace } => format!("recording {} ({pace:?})", dir.display()),
    };
    let names: Vec<&str> = c.rig.cameras.iter().map(|c| c.name.as_str()).collect();
    format!(
        "config {}: rig {rig} ({} {} rpm; cameras {}); lidar {lidar}; cameras {cameras}; \
         services {}/…; max {} subscribers",
        c.path.display(),
        c.rig.lidar.model,
        c.rig.lidar.rpm,
        names.join(", "),
        c.transport.prefix,
        c.transport.max_subscribers,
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
    let lidar = match &c.lidar {
        LidarInput::Udp { bind, sensor, .. } => LidarSource::Udp {
            bind: *bind,
            sensor: *sensor,
        },
        LidarInput::Pcap { path, pace } => LidarSource::Pcap {
            path: path.clone(),
            rate: rate(*pace),
        },
    };
    let cameras = match &c.cameras {
        CameraInput::V4l2 => CameraSource::V4l2,
        CameraInput::Recording { dir, pace } => CameraSource::Recording {
            dir: dir.clone(),
            rate: rate(*pace),
        },
    };
    let mut p = PipelineConfig::new(c.rig.clone(), lidar, cameras);
    p.prefix = c.transport.prefix.clone();
    p.record = c.record_dir.clone();
    p.sync = SyncConfig {
        threshold: match c.sync {
            SyncThreshold::Auto => ThresholdMode::Auto,
            SyncThreshold::Fixed(d) => ThresholdMode::FixedNs(d.as_nanos() as u64),
        },
        ..SyncConfig::default()
    };
    p.workers = match c.workers {
        Workers::Auto => 0,
        Workers::Count(n) => n.get(),
    };
    p.lidar_delay_ns = c.lidar_delay.as_nanos() as u64;
    // Four heartbeats per watchdog period: one lost or late heartbeat
    // (a busy machine) does not get the daemon killed.
    p.heartbeat = watchdog.map_or(MAX_HEARTBEAT, |w| (w / 4).clamp(TICK, MAX_HEARTBEAT));
    p
}

/// Settings the pipeline does not take yet; said once at start so that an
/// operator does not believe they apply.
fn warn_unapplied(c: &DaemonConfig) {
    if let LidarInput::Udp {
        recv_buffer_bytes, ..
    } = &c.lidar
    {
        if *recv_buffer_bytes != DEFAULT_RECV_BUFFER_BYTES {
            tracing::warn!(
                "lidar_input.recv_buffer_bytes = {recv_buffer_bytes}: not passed to the pipeline yet"
            );
        }
    }
    if c.transport.max_subscribers != 4 {
        tracing::warn!(
            "transport.max_subscribers = {}: not passed to the pipeline yet (it uses its default)",
            c.transport.max_subscribers
        );
    }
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
    warn_unapplied(&config);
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
    for (stage, lat) in &s.stages {
        tracing::info!(target: "hydraview::summary", "stage {}: {lat}", stage.name());
    }
}
