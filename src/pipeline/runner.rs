//! The real-time shell's set-up: the transport, the LiDAR receiver (and a
//! replay's sender), the camera tasks, the output thread and the core task
//! on its `hv-core` thread; an as-fast-as-possible replay is handed to
//! `fast.rs`. What runs is then a [`Running`].

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::Arc;
use std::time::Duration;

use camera::CameraTask;
use velodyne::udp::monotonic_ns;

use super::channels::{bounded, DropSender, Overflow};
use super::core::PipelineCore;
use super::ego_input::{EgoInputs, InputSource};
use super::fuse_stage::{open_transport, FuseSetup, FuseStage};
use super::messages::FrameMsg;
use super::motion_status::{MotionInputKind, MotionSlot};
use super::odometry_worker::OdometryWorker;
use super::outputs::Outputs;
use super::realtime::CoreTask;
use super::record::{RecordItem, Recorder};
use super::ros_output::RosOutput;
use super::running::Running;
use super::sources::{self, CameraInput, CameraOpener, ReplayClock};
use super::stats::{Counter, PipelineStats};
use super::view_output::ViewOutput;
use super::{EventSender, LidarSource, PipelineConfig, PipelineError, ReplayRate};
use crate::sync::FrameStamp;

/// Time between setting up and the first replayed packet: room for the
/// camera tasks and the subscribers to be ready.
const REPLAY_LEAD: Duration = Duration::from_millis(300);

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
    let odometry_feed = ros.as_ref().and_then(RosOutput::odometry_feed);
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
    let (ego, odometry) = ego_motion_inputs(&config, &stats, odometry_feed, &mut threads)?;
    let position_to = super::position_source::spawn_position_thread(
        &config,
        &export_clock,
        stop.clone(),
        &mut threads,
    )?;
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
        ego,
        odometry,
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

/// The ego-motion input `[motion] input` asks for, and the LiDAR odometry
/// worker when compensation wants an estimate (`input` falls back to it,
/// `estimated` uses it).
fn ego_motion_inputs(
    config: &PipelineConfig,
    stats: &Arc<PipelineStats>,
    odometry_feed: Option<ros2_dds::OdometryFeed>,
    threads: &mut Vec<(&'static str, std::thread::JoinHandle<()>)>,
) -> Result<(EgoInputs, Option<OdometryWorker>), PipelineError> {
    let estimating = config.compensation != super::Compensation::Off;
    let slot = MotionSlot::new(config.motion_input, config.motion_stale_after, estimating);
    stats.set_motion(slot.clone());
    let source = match config.motion_input {
        MotionInputKind::None => None,
        MotionInputKind::Iceoryx2 => {
            let sub = hydraview_wire::EgoMotionSubscriber::builder()
                .prefix(&config.prefix)
                .node(hydraview_wire::NodeOptions::named("hydraview-ego-motion"))
                .subscriber()?;
            tracing::info!("ego motion input: {}", sub.service_name());
            Some(InputSource::Iceoryx2(sub))
        }
        MotionInputKind::Ros2 => match odometry_feed {
            Some(feed) => Some(InputSource::Ros2(feed)),
            None => {
                // The config check requires [ros2] with an odometry topic;
                // here the participant did not start (said in its log).
                tracing::warn!("ego motion input ros2: no ROS 2 odometry subscription; the input stays missing");
                None
            }
        },
    };
    let (odometry, estimates) = if estimating {
        let (w, rx) = OdometryWorker::spawn(slot.clone(), threads)?;
        (Some(w), Some(rx))
    } else {
        (None, None)
    };
    Ok((EgoInputs::new(source, estimates, slot), odometry))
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
