//! The daemon's pipeline: a sans-IO core (`core.rs`: the LiDAR stream,
//! the synchronizers, their accounting; fed data and times, asked for
//! output and its next deadline) and the shells that drive it. Only the
//! shells own threads, channels, sockets, clocks and the iceoryx2
//! publishers.
//!
//! ```text
//!  real time (runner.rs, realtime.rs):
//!   LiDAR UDP ─recvmmsg─▶ ┐  [hv-core: tokio task]        ┌─views─▶ ┐ [hv-outputs thread]
//!   (or a pcap sent over  │   PipelineCore:                │ drop-   │  views: decode into the
//!    loopback UDP)        ├─▶ stream → sectors, scans  ────┤ oldest  ├─▶ fused sample held for
//!   cameras ─V4L2/rec.─▶  │   one decider (deadlines)      │         │  the revolution, fuse,
//!   [tokio] CameraTask    ┘   handle_timeout/poll_output   └─scans─▶ ┘  send; scans: fuse, send
//!     → FrameRing ─stamps─▶                                             (+ points, ROS outputs)
//!
//!  as fast as possible (fast.rs): one thread merges packets and frames by
//!  recorded time, feeds the same PipelineCore and runs the same outputs in turn.
//! ```
//!
//! With the streaming views on (the default), each camera's view leaves
//! as soon as the sweep has left its sector and its frame is there; its
//! frame is decoded into the fused sample held for that revolution and
//! copied into the `view/<i>` sample; at scan end only the frame of the
//! camera whose sector the cut splits (its view comes after the scan) is
//! still to decode, and its view then copies it from the fused frame.
//!
//! Call [`run`] with a [`PipelineConfig`], a shutdown future and optionally
//! a channel for [`PipelineEvent`]s (READY/WATCHDOG/STATUS for systemd, the
//! demo's progress and CSV). It returns a [`Summary`] when the shutdown
//! future resolves or a replay has been played to its end.
//!
//! Clock: everything is CLOCK_MONOTONIC ns. A replay maps its recording's
//! clock onto now with one fixed offset shared by the LiDAR and the
//! cameras: recording time `t` is played at `start + (t − origin)`, where
//! `origin` is the first LiDAR packet's capture time.

#![warn(missing_docs)]

mod accounting;
mod cameras;
mod channels;
mod core;
mod ego_input;
pub mod eval;

mod fast;
mod fuse_stage;
pub mod gps_time;
mod mcap_import;
mod messages;
mod motion;
mod motion_status;
mod odometry_worker;
mod output_status;
mod outputs;
mod position_source;
pub mod ratelimit;
mod realtime;
mod record;
mod ros_dds;
mod ros_output;
mod runner;
mod running;
mod sources;
pub mod stats;
mod view_output;

use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub use accounting::{LidarCounters, ScanLedger};
pub use channels::Overflow;
pub use gps_time::{GpsState, TimeSource, TimeStatus};
pub use mcap_import::{import_mcap, McapImport, McapImportError};
pub use motion::Compensation;
pub use motion_status::{InputState, MotionInputKind, MotionStatus, DEFAULT_STALE_AFTER};
pub use output_status::OutputStatus;
pub use record::RecordError;
pub use ros_dds::Ros2Config;
pub use ros_output::{McapConfig, RosOutputConfig};
pub use sources::ReplayClock;
pub use stats::{Counter, Counters, Histogram, LatencySummary, PipelineStats, Stage};

use crate::rig::Rig;
use crate::sync::{SyncConfig, SyncDecision};

/// Where LiDAR packets come from.
#[derive(Clone, Debug, PartialEq)]
pub enum LidarSource {
    /// A live sensor: receive data packets on `bind` (e.g. `0.0.0.0:2368`).
    Udp {
        /// Local address to receive on.
        bind: SocketAddr,
        /// Accept packets only from this address (others are counted in
        /// [`LidarCounters::foreign`] and dropped); None accepts any.
        sensor: Option<IpAddr>,
    },
    /// A capture replayed over loopback UDP into the pipeline's own
    /// receiver, so the real receive path (recvmmsg, kernel timestamps,
    /// clock mapping) runs.
    Pcap {
        /// The pcap/pcapng file.
        path: PathBuf,
        /// Pacing.
        rate: ReplayRate,
    },
}

/// How fast a replay runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplayRate {
    /// At the recorded speed, on a clock shifted to now.
    RealTime,
    /// As fast as the pipeline can go: packets and frames are merged by
    /// their recorded times on one thread, which runs the LiDAR stream,
    /// the synchronizer, the views and the fusion in turn on the
    /// recording's clock (mapped onto now); nothing is dropped between the
    /// stages and the decisions depend only on the recording. Both sources
    /// must be replayed; recording the inputs is refused.
    AsFastAsPossible,
}

/// Where camera frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    /// Each rig camera's `device` through V4L2.
    V4l2,
    /// Recordings in the camera recording format, one directory per rig
    /// camera under `dir` (`dir/<camera name>/`).
    Recording {
        /// Parent directory of the per-camera recordings.
        dir: PathBuf,
        /// Pacing; must equal the LiDAR pcap's when both are replayed.
        rate: ReplayRate,
    },
}

/// Everything the pipeline needs.
#[derive(Clone, Debug)]
pub struct PipelineConfig {
    /// LiDAR and cameras (clockwise), with calibration.
    pub rig: Rig,
    /// LiDAR source.
    pub lidar: LidarSource,
    /// Camera source.
    pub cameras: CameraSource,
    /// iceoryx2 service prefix (`<prefix>/fused`, `<prefix>/points`).
    pub prefix: String,
    /// Record the raw inputs (pcap + camera recordings) into this directory
    /// while running: `lidar.pcap` and `cameras/<name>/`.
    pub record: Option<PathBuf>,
    /// The fused output (clouds, chosen images, camera info, TF, sync
    /// decisions) in ROS 2 messages: recorded as MCAP, served live to
    /// Foxglove.
    pub ros: RosOutputConfig,
    /// Synchronizer tuning.
    pub sync: SyncConfig,
    /// Decode/fuse worker threads; 0 = one per available core, at most one
    /// per camera.
    pub workers: usize,
    /// Constant delay between a LiDAR point's mapped time and when it was
    /// measured (packet duration + link latency, measured once per rig);
    /// subtracted from every target time.
    pub lidar_delay_ns: u64,
    /// Packets of reordering the LiDAR scan and sector assembly waits for
    /// before closing a scan or sector; each adds one packet interval
    /// (1.33 ms for a VLP-16) to every latency. At most 16.
    pub reorder_packets: u32,
    /// Frames kept per camera ring.
    pub ring_frames: usize,
    /// Publish the colored point cloud on `<prefix>/points` too.
    pub publish_points: bool,
    /// How often a [`PipelineEvent::Heartbeat`] is sent.
    pub heartbeat: Duration,
    /// Capacity of the scan and job channels (drop-oldest beyond).
    pub queue: usize,
    /// Also publish each camera's view on `<prefix>/view/<i>` as soon as
    /// the sweep has left its sector and its frame is there (streaming
    /// synchronization), beside the whole-scan fused frame.
    pub stream_views: bool,
    /// UDP port of the LiDAR's position packets (PPS, NMEA), received on
    /// the data socket's address; `None`: not opened. A pcap replay sends
    /// its position packets to a loopback socket of its own instead.
    pub position_port: Option<u16>,
    /// `SO_RCVBUF` asked for the LiDAR socket (live or replay), bytes.
    pub recv_buffer_bytes: usize,
    /// Limits (and so shared memory) of `<prefix>/fused`.
    pub fused_qos: crate::transport::Qos,
    /// Limits of `<prefix>/points`.
    pub points_qos: crate::transport::Qos,
    /// Limits of each `<prefix>/view/<i>`.
    pub view_qos: crate::transport::Qos,
    /// Motion compensation (`[motion] compensation`): off by default.
    pub compensation: Compensation,
    /// A simulated recording's `truth/motion.csv` whose twists the fast
    /// replay feeds the core as ego-motion input at their stamps (on the
    /// recording's clock, mapped like the packets): compensation with the
    /// true motion. Only the as-fast-as-possible replay reads it.
    pub motion_replay: Option<PathBuf>,
    /// The ego-motion input (`[motion] input`): none by default.
    pub motion_input: MotionInputKind,
    /// After how long without a sample the input is stale (`[motion]
    /// stale_after_ms`).
    pub motion_stale_after: Duration,
}

impl PipelineConfig {
    /// A configuration with the defaults for everything but the sources.
    pub fn new(rig: Rig, lidar: LidarSource, cameras: CameraSource) -> PipelineConfig {
        PipelineConfig {
            rig,
            lidar,
            cameras,
            prefix: crate::transport::DEFAULT_PREFIX.to_owned(),
            record: None,
            ros: RosOutputConfig::default(),
            sync: SyncConfig::default(),
            workers: 0,
            lidar_delay_ns: 0,
            reorder_packets: velodyne::scan::ScanConfig::default().reorder_window,
            ring_frames: 16,
            publish_points: true,
            heartbeat: Duration::from_secs(1),
            queue: 2,
            stream_views: true,
            position_port: Some(gps_time::DEFAULT_POSITION_PORT),
            recv_buffer_bytes: velodyne::udp::DEFAULT_RECV_BUFFER,
            fused_qos: crate::transport::Qos::FRAMES,
            points_qos: crate::transport::Qos::POINTS,
            view_qos: crate::transport::Qos::VIEWS,
            compensation: Compensation::Off,
            motion_replay: None,
            motion_input: MotionInputKind::None,
            motion_stale_after: DEFAULT_STALE_AFTER,
        }
    }

    /// A replay of the recording directory `dir` in the layout `hydraview
    /// grab`, the recorder and the simulator write (`lidar.pcap` and
    /// `cameras/<name>/`), both sources at `rate`; the rest as [`new`].
    ///
    /// [`new`]: PipelineConfig::new
    pub fn replay(rig: Rig, dir: &Path, rate: ReplayRate) -> PipelineConfig {
        PipelineConfig::new(
            rig,
            LidarSource::Pcap {
                path: dir.join("lidar.pcap"),
                rate,
            },
            CameraSource::Recording {
                dir: dir.join("cameras"),
                rate,
            },
        )
    }

    /// The replay pacing in use, if any source is replayed.
    pub fn replay_rate(&self) -> Option<ReplayRate> {
        match (&self.lidar, &self.cameras) {
            (LidarSource::Pcap { rate, .. }, _) => Some(*rate),
            (_, CameraSource::Recording { rate, .. }) => Some(*rate),
            _ => None,
        }
    }

    fn worker_count(&self) -> usize {
        let cams = self.rig.cameras.len().max(1);
        let n = if self.workers == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            self.workers
        };
        n.clamp(1, cams)
    }
}

/// What the pipeline tells its owner while it runs. Sent with `try_send`:
/// a full event channel drops events (counted in
/// [`Counters::events_dropped`]), it never slows the pipeline.
#[derive(Clone, Debug)]
pub enum PipelineEvent {
    /// Which sensors are delivering; sent at start and on every change.
    SensorsStreaming {
        /// LiDAR packets arrived within the last heartbeat.
        lidar: bool,
        /// Per camera (clockwise): frames arrived within the last heartbeat.
        cameras: Vec<bool>,
    },
    /// Periodic status.
    Heartbeat {
        /// Scans synchronized so far.
        scans: u64,
        /// Rates over the last heartbeat.
        rates: Rates,
        /// End-to-end latency (scan end → publish) so far.
        latency: LatencySummary,
        /// The recording's counts and the time source.
        outputs: OutputStatus,
    },
    /// A fused frame was sent.
    Published(PublishedFrame),
}

/// Rates over the last heartbeat interval.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rates {
    /// LiDAR packets per second.
    pub packets_hz: f64,
    /// Fused frames per second.
    pub published_hz: f64,
    /// Frames per second per camera.
    pub cameras_hz: Vec<f64>,
}

/// One published fused frame, as the pipeline saw it.
#[derive(Clone, Debug)]
pub struct PublishedFrame {
    /// The LiDAR scan.
    pub scan_seq: u64,
    /// First point's time.
    pub scan_start_ns: u64,
    /// Last point's time.
    pub scan_end_ns: u64,
    /// When the synchronizer had decided every camera: from here on the
    /// latency is the daemon's own (decode, fusion, send); before it, the
    /// scan waited for the cameras' frames to arrive.
    pub decided_ns: u64,
    /// Per camera (clockwise), the synchronizer's decision.
    pub decisions: Vec<SyncDecision>,
    /// Monotonic time just after the send.
    pub published_ns: u64,
    /// Subscribers that got it.
    pub subscribers: usize,
    /// Points in the colored cloud.
    pub cloud_points: usize,
}

/// What a finished run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Final counters.
    pub counters: Counters,
    /// The LiDAR receiver's, stream's and assembler's fault counters.
    pub lidar: LidarCounters,
    /// Per camera (clockwise), its capture task's health at the end:
    /// frames, rejected frames (error flag, corrupt), reconnects. None for
    /// a camera whose task never started.
    pub camera_health: Vec<Option<camera::capture::HealthSnapshot>>,
    /// Per stage, its latency.
    pub stages: Vec<(Stage, LatencySummary)>,
    /// Frames per camera.
    pub camera_frames: Vec<u64>,
    /// Shared memory of the publishers, bytes.
    pub shared_memory_bytes: u64,
    /// Wall time of the run, ns.
    pub elapsed_ns: u64,
    /// For a replay, how its recording clock was mapped onto now.
    pub replay_clock: Option<ReplayClock>,
}

/// The error a [`PipelineError`] was caused by, kept for its chain.
pub type ErrorSource = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why the pipeline could not start or had to stop. Each variant says
/// what failed in words and keeps the error that caused it as its
/// [`source`](std::error::Error::source), so `{:#}` (anyhow) prints the
/// whole chain.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The configuration is inconsistent.
    #[error("pipeline config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
        /// The library's own error, when one said so.
        #[source]
        source: Option<ErrorSource>,
    },
    /// A LiDAR source could not be opened.
    #[error("LiDAR source {source_desc}: {reason}")]
    Lidar {
        /// Which source.
        source_desc: String,
        /// What failed.
        reason: String,
        /// The underlying error (socket, pcap), if any.
        #[source]
        source: Option<ErrorSource>,
    },
    /// A camera recording could not be opened.
    #[error("camera {camera}: {reason}")]
    Camera {
        /// The camera's name.
        camera: String,
        /// What failed.
        reason: String,
        /// The underlying error (the recording's), if any.
        #[source]
        source: Option<ErrorSource>,
    },
    /// A publisher could not be created.
    #[error("transport")]
    Transport(#[from] crate::transport::TransportError),
    /// Recording the inputs failed at start.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A pipeline thread could not be started or died.
    #[error("pipeline thread {thread}: {reason}")]
    Thread {
        /// The thread's name.
        thread: &'static str,
        /// What happened.
        reason: String,
        /// The underlying error, if any.
        #[source]
        source: Option<ErrorSource>,
    },
}

impl PipelineError {
    /// A configuration inconsistency found here, with no other error.
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> PipelineError {
        PipelineError::Config {
            field,
            reason: reason.into(),
            source: None,
        }
    }

    /// A configuration a library refused with `source`.
    pub(crate) fn config_caused(
        field: &'static str,
        reason: impl Into<String>,
        source: impl Into<ErrorSource>,
    ) -> PipelineError {
        PipelineError::Config {
            field,
            reason: reason.into(),
            source: Some(source.into()),
        }
    }
}

/// Sender of [`PipelineEvent`]s.
pub type EventSender = crossbeam_channel::Sender<PipelineEvent>;

/// Runs the pipeline until `shutdown` resolves or, for a replay, the
/// recording has been played. Must be awaited inside a tokio runtime (the
/// camera tasks are spawned on it); the heavy stages run on their own
/// threads.
pub async fn run(
    config: PipelineConfig,
    shutdown: impl Future<Output = ()>,
    events: Option<EventSender>,
) -> Result<Summary, PipelineError> {
    let stop = Arc::new(AtomicBool::new(false));
    let running = runner::start(config, stop.clone(), events).await?;
    running.wait(shutdown, stop).await
}

/// [`run`] on a fresh tokio runtime, for callers without one; stops when
/// `stop` is set or a replay ends.
pub fn run_blocking(
    config: PipelineConfig,
    stop: Arc<AtomicBool>,
    events: Option<EventSender>,
) -> Result<Summary, PipelineError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .thread_name("hv-tokio")
        .build()
        .map_err(|e| PipelineError::Thread {
            thread: "tokio runtime",
            reason: "cannot be built".to_owned(),
            source: Some(e.into()),
        })?;
    rt.block_on(async move {
        let watch = stop.clone();
        let shutdown = async move {
            while !watch.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        run(config, shutdown, events).await
    })
}

/// `error: cause: cause…`, the whole source chain on one log line.
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        next = cause.source();
    }
    s
}
