//! Starting and stopping the pipeline's threads and tasks, and the
//! heartbeat. Shutdown is drop-based: the LiDAR thread ends on stop (or at
//! the end of a replay) and drops the scan sender; the sync thread then
//! drains and drops the job sender; the fuse thread (the view thread when
//! the views stream) ends last and signals `done`.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use camera::CameraTask;
use velodyne::udp::monotonic_ns;

use super::channels::{bounded, DropSender, Overflow};
use super::core::PipelineCore;
use super::fuse_stage::{FusePublishers, FuseSetup, FuseStage};
use super::messages::FrameMsg;
use super::outputs::Outputs;
use super::realtime::CoreTask;
use super::record::{RecordItem, Recorder};
use super::ros_output::RosOutput;
use super::sources::{self, CameraInput, CameraOpener, ReplayClock};
use super::stats::{Counter, PipelineStats, Stage};
use super::view_output::ViewOutput;
use super::{
    EventSender, LidarSource, PipelineConfig, PipelineError, PipelineEvent, Rates, ReplayRate,
    Summary,
};
use crate::fusion::{FusedLayout, LayerKind};
use crate::sync::FrameStamp;
use crate::transport::{FusedPublisher, PointsPublisher};

/// Time between setting up and the first replayed packet: room for the
/// camera tasks and the subscribers to be ready.
const REPLAY_LEAD: Duration = Duration::from_millis(300);

/// A started pipeline.
pub(super) struct Running {
    pub(super) threads: Vec<(&'static str, JoinHandle<()>)>,
    pub(super) camera_tasks: Vec<tokio::task::JoinHandle<()>>,
    pub(super) camera_stop: tokio::sync::watch::Sender<bool>,
    pub(super) done: tokio::sync::oneshot::Receiver<()>,
    pub(super) stats: Arc<PipelineStats>,
    pub(super) events: Option<EventSender>,
    pub(super) heartbeat: Duration,
    pub(super) last_packet_ns: Arc<AtomicU64>,
    pub(super) shared_memory_bytes: u64,
    pub(super) started_ns: u64,
    pub(super) replay_clock: Option<ReplayClock>,
    pub(super) lidar_counters: super::accounting::LidarSlot,
    pub(super) camera_health: Vec<super::accounting::HealthSlot>,
    /// Time source of the exported stamps, and the GPS state.
    pub(super) export_clock: Arc<super::gps_time::ExportClock>,
}

/// Sets everything up and starts it.
pub(super) async fn start(
    config: PipelineConfig,
    stop: Arc<AtomicBool>,
    events: Option<EventSender>,
) -> Result<Running, PipelineError> {
    sources::check_rates(&config.lidar, &config.cameras)?;
    let rig = &config.rig;
    if rig.cameras.is_empty() {
        return Err(PipelineError::config("rig.camera", "the rig has no camera"));
    }
    if config.replay_rate() == Some(ReplayRate::AsFastAsPossible) {
        return super::fast::start(config, stop, events);
    }
    let cams = rig.cameras.len();
    let stats = Arc::new(PipelineStats::new(cams));
    let started_ns = monotonic_ns();

    // Transport first: a second daemon on the same prefix fails here,
    // before any sensor is touched.
    let (layout, publishers) = open_transport(&config)?;
    let shared_memory_bytes = publishers.shared_memory_bytes();

    // LiDAR: the receiver, and for a replay the capture and its clock.
    let (bind, sensor, capture) = match &config.lidar {
        LidarSource::Udp { bind, sensor } => (*bind, *sensor, None),
        LidarSource::Pcap { path, .. } => (
            SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0)),
            None,
            Some(sources::Capture::open(path)?),
        ),
    };
    let receiver =
        sources::bind_receiver(bind, sensor, config.recv_buffer_bytes, capture.is_none())?;
    // The lead is counted from here, after the transport and the capture
    // are set up: on a loaded machine those took longer than the lead.
    let replay_start = monotonic_ns() + REPLAY_LEAD.as_nanos() as u64;
    let clock = capture.as_ref().map(|c| ReplayClock {
        origin_ns: c.span.first_ns,
        start_ns: replay_start,
    });
    let inputs = sources::camera_inputs(
        rig,
        &config.cameras,
        clock,
        replay_start,
        config.ring_frames,
    )?;

    let mut threads = Vec::new();
    let export_clock = super::gps_time::for_pipeline(&config);
    let ros = RosOutput::for_pipeline(&config, &stats, &export_clock);
    let raw = ros.as_ref().and_then(RosOutput::raw_inputs);
    let dir_recorder = match &config.record {
        Some(dir) => Some(Recorder::create(dir, rig)?),
        None => None,
    };
    let record_tx = match (dir_recorder, raw) {
        (None, None) => None,
        (recorder, raw) => {
            let (tx, rx) = bounded::<RecordItem>(
                4096,
                Overflow::DropOldest,
                stats.clone(),
                Counter::events_dropped,
            );
            threads.push((
                "hv-record",
                sources::spawn("hv-record", move || super::record::run(recorder, raw, rx))?,
            ));
            Some(tx)
        }
    };

    // The core's outputs: the views (a revolution of them fits) and the
    // scans; beyond, the oldest go.
    let (job_tx, job_rx) = bounded(
        config.queue,
        Overflow::DropOldest,
        stats.clone(),
        Counter::jobs_dropped,
    );
    let (view_tx, view_rx) = bounded(
        4 * cams,
        Overflow::DropOldest,
        stats.clone(),
        Counter::sectors_dropped,
    );
    // Frames are small and many: room for a revolution of six cameras.
    let (frame_tx, frame_rx) = tokio::sync::mpsc::channel::<FrameMsg>(64 * cams);

    // The output thread: views and fusion, owning the publishers.
    let rings: Vec<_> = inputs.iter().map(|i| i.ring.clone()).collect();
    let views = if config.stream_views {
        Some(ViewOutput::new(&config, &layout, &rings, stats.clone())?)
    } else {
        None
    };
    let shared_memory_bytes =
        shared_memory_bytes + views.as_ref().map_or(0, |v| v.shared_memory_bytes);
    let setup = FuseSetup::for_pipeline(&config, &rings, stats.clone(), events.clone(), ros);
    let (done_tx, done) = tokio::sync::oneshot::channel();
    threads.push((
        "hv-outputs",
        sources::spawn("hv-outputs", move || {
            let outputs = Outputs::new(views, FuseStage::new(&publishers, setup));
            outputs.run(view_rx, job_rx);
            let _ = done_tx.send(());
        })?,
    ));

    // Cameras.
    let (camera_stop, camera_stop_rx) = tokio::sync::watch::channel(false);
    let mut camera_tasks = Vec::new();
    let mut camera_health = Vec::new();
    for (c, input) in inputs.into_iter().enumerate() {
        let (tasks, health) = spawn_camera(
            c,
            input,
            frame_tx.clone(),
            record_tx.clone(),
            stats.clone(),
            camera_stop_rx.clone(),
        );
        camera_tasks.extend(tasks);
        camera_health.push(health);
    }
    drop(frame_tx);

    // The core task (and the replay sender) last, so nothing is missed.
    let last_packet_ns = Arc::new(AtomicU64::new(0));
    let lidar_counters = super::accounting::LidarSlot::default();
    let core = PipelineCore::new(&config, stats.clone())?;
    let position_to =
        super::gps_time::spawn_position_thread(&config, &export_clock, stop.clone(), &mut threads)?;
    let replay_done = match capture {
        Some(capture) => {
            let done = Arc::new(AtomicBool::new(false));
            let local = receiver.local_addr();
            threads.push((
                "hv-pcap-replay",
                sources::spawn_pcap_sender(
                    capture,
                    local,
                    position_to,
                    replay_start,
                    stop.clone(),
                    done.clone(),
                )?,
            ));
            Some(done)
        }
        None => None,
    };
    let task = CoreTask {
        receiver,
        core,
        frames: frame_rx,
        views: config.stream_views.then_some(view_tx),
        jobs: job_tx,
        stop,
        replay_done,
        last_packet_ns: last_packet_ns.clone(),
        record: record_tx,
        counters: lidar_counters.clone(),
    };
    // The core gets a thread and a reactor of its own, so that the camera
    // tasks on the shared runtime never wait for it, nor it for them.
    threads.push((
        "hv-core",
        sources::spawn(
            "hv-core",
            move || match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt.block_on(task.run()),
                Err(e) => tracing::error!("pipeline core: no tokio runtime: {e}"),
            },
        )?,
    ));

    Ok(Running {
        threads,
        camera_tasks,
        camera_stop,
        done,
        stats,
        events,
        heartbeat: config.heartbeat,
        last_packet_ns,
        shared_memory_bytes,
        started_ns,
        replay_clock: clock,
        lidar_counters,
        camera_health,
        export_clock,
    })
}

/// The camera's capture task and the forwarder of its stamps, and where
/// the task leaves its health counters.
fn spawn_camera(
    camera: usize,
    input: CameraInput,
    frames: tokio::sync::mpsc::Sender<FrameMsg>,
    record: Option<DropSender<RecordItem>>,
    stats: Arc<PipelineStats>,
    stop: tokio::sync::watch::Receiver<bool>,
) -> (
    Vec<tokio::task::JoinHandle<()>>,
    super::accounting::HealthSlot,
) {
    let health = super::accounting::HealthSlot::default();
    let slot = health.clone();
    let CameraInput {
        name,
        ring,
        settings,
        opener,
        shift_ns,
        start_at_ns,
    } = input;
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let task_stop = stop.clone();
    let task_ring = ring.clone();
    let task_name = name.clone();
    let capture = tokio::spawn(async move {
        if let Some(at) = start_at_ns {
            let wait = Duration::from_nanos(at.saturating_sub(monotonic_ns()));
            tokio::select! {
                _ = tokio::time::sleep(wait) => {}
                _ = stopped(task_stop.clone()) => return,
            }
        }
        let result = match opener {
            CameraOpener::V4l2(o) => {
                let task = CameraTask::new(o, settings, task_ring);
                let _ = health.set(task.health());
                task.run(stopped(task_stop)).await
            }
            CameraOpener::Replay(o) => {
                let task = CameraTask::new(o, settings, task_ring);
                let _ = health.set(task.health());
                task.run(stopped(task_stop)).await
            }
        };
        if let Err(e) = result {
            tracing::error!("camera {task_name}: {e}");
        }
    });
    let forward = tokio::spawn(async move {
        let mut rx = ring.subscribe();
        let mut stamps = Vec::new();
        let mut last: Option<u64> = None;
        let mut bytes = Vec::new();
        loop {
            tokio::select! {
                changed = rx.changed() => if changed.is_err() { break },
                _ = stopped(stop.clone()) => break,
            }
            ring.stamps_into(&mut stamps);
            for s in &stamps {
                if last.is_some_and(|l| s.seq <= l) {
                    continue;
                }
                last = Some(s.seq);
                stats.camera_frame(camera);
                if let Some(rec) = &record {
                    if let Some(meta) = ring.copy_frame(s.seq, &mut bytes) {
                        let _ = rec.send(RecordItem::Frame {
                            camera,
                            time_ns: sources::shift(meta.time_ns, shift_ns),
                            // Dequeued on this host, now: on the pipeline clock already.
                            arrival_ns: meta.arrival_ns,
                            meta,
                            bytes: std::mem::take(&mut bytes),
                        });
                    }
                }
                let msg = FrameMsg {
                    camera,
                    stamp: FrameStamp {
                        seq: s.seq,
                        time_ns: sources::shift(s.time_ns, shift_ns),
                    },
                };
                match frames.try_send(msg) {
                    Ok(()) => {}
                    // The core is behind by a revolution of frames: this one
                    // is dropped, and counted.
                    Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {
                        stats.bump(Counter::frames_dropped)
                    }
                    Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => return,
                }
            }
        }
        tracing::debug!("camera {name}: forwarder ends");
    });
    (vec![capture, forward], slot)
}

impl Running {
    /// Heartbeats until `shutdown` resolves or the pipeline ends by itself,
    /// then stops everything and sums up.
    pub async fn wait(
        mut self,
        shutdown: impl std::future::Future<Output = ()>,
        stop: Arc<AtomicBool>,
    ) -> Result<Summary, PipelineError> {
        tokio::pin!(shutdown);
        let mut tick = tokio::time::interval(self.heartbeat);
        tick.tick().await;
        let mut last = (
            self.stats.counters(),
            self.stats.camera_frames(),
            monotonic_ns(),
        );
        let mut streaming: Option<(bool, Vec<bool>)> = None;
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                _ = &mut self.done => break,
                _ = tick.tick() => {
                    let now = monotonic_ns();
                    let counters = self.stats.counters();
                    let frames = self.stats.camera_frames();
                    let dt = (now - last.2).max(1) as f64 / 1e9;
                    let rates = Rates {
                        packets_hz: (counters.packets - last.0.packets) as f64 / dt,
                        published_hz: (counters.published - last.0.published) as f64 / dt,
                        cameras_hz: frames.iter().zip(&last.1).map(|(a, b)| (a - b) as f64 / dt).collect(),
                    };
                    let lidar = now.saturating_sub(self.last_packet_ns.load(Ordering::Relaxed))
                        < self.heartbeat.as_nanos() as u64 * 2
                        && counters.packets > 0;
                    let cameras: Vec<bool> = rates.cameras_hz.iter().map(|r| *r > 0.0).collect();
                    let state = (lidar, cameras.clone());
                    if streaming.as_ref() != Some(&state) {
                        self.emit(PipelineEvent::SensorsStreaming { lidar, cameras });
                        streaming = Some(state);
                    }
                    let latency = self.stats.histogram(Stage::ScanToPublish).summary();
                    tracing::debug!(
                        "heartbeat: {:.0} packets/s, {:.1} frames/s published, latency {latency}",
                        rates.packets_hz, rates.published_hz
                    );
                    let outputs = super::OutputStatus::new(&counters, self.export_clock.status(now));
                    self.emit(PipelineEvent::Heartbeat { scans: counters.published, rates, latency, outputs });
                    last = (counters, frames, now);
                }
            }
        }
        stop.store(true, Ordering::Relaxed);
        let _ = self.camera_stop.send(true);
        for t in self.camera_tasks.drain(..) {
            let _ = t.await;
        }

        let threads = std::mem::take(&mut self.threads);
        let joined = tokio::task::spawn_blocking(move || {
            threads
                .into_iter()
                .filter_map(|(name, h)| h.join().is_err().then_some(name))
                .collect::<Vec<_>>()
        })
        .await
        .map_err(|e| PipelineError::Thread {
            thread: "join",
            reason: "the joining task failed".to_owned(),
            source: Some(e.into()),
        })?;
        if let Some(name) = joined.first() {
            return Err(PipelineError::Thread {
                thread: name,
                reason: "panicked".to_owned(),
                source: None,
            });
        }
        Ok(Summary {
            counters: self.stats.counters(),
            lidar: super::accounting::load(&self.lidar_counters),
            camera_health: self
                .camera_health
                .iter()
                .map(|h| h.get().map(|h| h.snapshot()))
                .collect(),
            stages: Stage::ALL
                .iter()
                .map(|s| (*s, self.stats.histogram(*s).summary()))
                .collect(),
            camera_frames: self.stats.camera_frames(),
            shared_memory_bytes: self.shared_memory_bytes,
            elapsed_ns: monotonic_ns() - self.started_ns,
            replay_clock: self.replay_clock,
        })
    }

    fn emit(&self, ev: PipelineEvent) {
        if let Some(tx) = &self.events {
            if tx.try_send(ev).is_err() {
                self.stats.bump(Counter::events_dropped);
            }
        }
    }
}

/// The fused layout of `config`'s rig and its fused and points publishers.
pub(super) fn open_transport(
    config: &PipelineConfig,
) -> Result<(FusedLayout, FusePublishers), PipelineError> {
    let rig = &config.rig;
    let sizes: Vec<(u32, u32)> = rig.cameras.iter().map(|c| (c.width, c.height)).collect();
    let layout = FusedLayout::new(&sizes, &LayerKind::ALL)
        .map_err(|e| PipelineError::config_caused("rig.camera", "fused layout", e))?;
    let node = format!("hydraview-{}", std::process::id());
    let models: Vec<_> = rig
        .cameras
        .iter()
        .map(crate::rectify::published_model)
        .collect();
    let fused = FusedPublisher::builder()
        .prefix(&config.prefix)
        .cameras(&layout)
        .camera_models(&models)
        .qos(config.fused_qos)
        .node_name(&format!("{node}-fused"))
        .create()?;
    let points = if config.publish_points {
        Some(
            PointsPublisher::builder()
                .prefix(&config.prefix)
                .qos(config.points_qos)
                .node_name(&format!("{node}-points"))
                .create()?,
        )
    } else {
        None
    };
    Ok((layout, FusePublishers { fused, points }))
}
