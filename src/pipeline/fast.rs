//! As-fast-as-possible replay (`pace = "fast"`): one thread merges the
//! capture's packets and the recordings' frames by their recorded times
//! and runs the LiDAR stream, the synchronizer, the views and the fusion
//! on that recording clock (mapped onto now, as a real-time replay would
//! stamp it). Nothing waits for the wall clock and nothing is dropped
//! between the stages: each is called in turn, so a slow stage slows the
//! replay instead. The decisions depend only on the recording, so two runs
//! decide alike.
//!
//! A frame is seen at its stamp (as the real-time camera replay delivers
//! it), a packet at its capture time. The stage latencies measured against
//! the recording clock (scan end → decided, sector swept → decided) mean
//! what they mean in real time; those ending at a send compare wall time
//! with a recording clock that runs ahead, and say nothing here. Subscribers still get the
//! transport's safe overflow: one that reads slower than the replay runs
//! sees only the newest frames.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use camera::{FrameRing, Recording};
use crossbeam_channel::Receiver;
use velodyne::stream::LidarStream;
use velodyne::udp::monotonic_ns;

use super::accounting::{LidarCounters, LidarSlot};
use super::channels::{bounded, Overflow};
use super::clocked::ClockedStage;
use super::fuse_stage::{FuseJob, FuseSetup, FuseStage};
use super::ros_output::{RawInputs, RosOutput};
use super::runner::{open_transport, Running};
use super::sources::{self, FrameMsg, ReplayClock};
use super::stats::{Counter, PipelineStats};
use super::sync_stage::SyncStage;
use super::view_stage::{register_sectors, SectorMsg, ViewParts, ViewStage};
use super::{CameraSource, EventSender, LidarSource, PipelineConfig, PipelineError};
use crate::sync::FrameStamp;

/// Scans whose jobs may wait between two events; far more than one event
/// can finish (the queue is drained after every event).
const JOB_QUEUE: usize = 64;

/// One camera's recording and where its frames go.
struct CameraReplay {
    recording: Recording,
    ring: Arc<FrameRing>,
    next: usize,
}

impl CameraReplay {
    /// When the next frame is seen, on the recording clock: its stamp, as
    /// the real-time camera replay delivers it.
    fn next_due(&self) -> Option<u64> {
        Some(self.recording.frames.get(self.next)?.meta.time_ns)
    }
}

/// What the replay thread owns.
struct FastReplay {
    /// Read from the file as the replay goes, one packet ahead so that it
    /// can be merged with the frames by time.
    packets: sources::CapturePackets,
    cameras: Vec<CameraReplay>,
    clock: ReplayClock,
    stream: LidarStream,
    /// Camera of each registered sector; empty without views.
    sector_cameras: Vec<usize>,
    stats: Arc<PipelineStats>,
    stop: Arc<AtomicBool>,
    last_packet_ns: Arc<AtomicU64>,
    counters: LidarSlot,
    /// The raw-input recorder, if the inputs are recorded.
    raw: Option<RawInputs>,
}

/// The stages after the synchronizer: the views (which fuse the scans
/// too) or the fuse stage alone.
enum Downstream<'p> {
    Views(Box<ViewStage<'p>>),
    Fuse(Box<FuseStage<'p>>),
}

impl Downstream<'_> {
    fn on_sector(&mut self, msg: SectorMsg, now: u64) {
        if let Downstream::Views(v) = self {
            v.on_input(msg, now);
        }
    }

    fn on_frame(&mut self, msg: FrameMsg) {
        if let Downstream::Views(v) = self {
            ClockedStage::on_frame(v.as_mut(), msg);
        }
    }

    fn poll(&mut self, now: u64) {
        if let Downstream::Views(v) = self {
            ClockedStage::poll(v.as_mut(), now);
        }
    }

    fn on_job(&mut self, job: FuseJob) {
        match self {
            Downstream::Views(v) => v.on_job(job),
            Downstream::Fuse(f) => f.handle(job),
        }
    }
}

/// Sets up an as-fast-as-possible replay and starts its thread.
pub(super) fn start(
    config: PipelineConfig,
    stop: Arc<AtomicBool>,
    events: Option<EventSender>,
) -> Result<Running, PipelineError> {
    let (LidarSource::Pcap { path, .. }, CameraSource::Recording { dir, .. }) =
        (&config.lidar, &config.cameras)
    else {
        return Err(PipelineError::Config {
            field: "rate",
            reason: "as-fast-as-possible needs both a pcap and camera recordings".to_owned(),
        });
    };
    if config.record.is_some() {
        return Err(PipelineError::Config {
            field: "record",
            reason: "recording the inputs of an as-fast-as-possible replay would only copy \
                     them; replay in real time to record"
                .to_owned(),
        });
    }
    let rig = &config.rig;
    let cams = rig.cameras.len();
    let stats = Arc::new(PipelineStats::new(cams));
    let started_ns = monotonic_ns();
    let (layout, publishers) = open_transport(&config)?;
    let mut shared_memory_bytes = publishers.shared_memory_bytes();

    let capture = sources::Capture::open(path)?;
    let clock = ReplayClock {
        origin_ns: capture.span.first_ns,
        start_ns: started_ns,
    };
    // The same checks and rings as a real-time replay of these recordings.
    let inputs = sources::camera_inputs(
        rig,
        &config.cameras,
        Some(clock),
        started_ns,
        config.ring_frames,
    )?;
    let mut cameras = Vec::with_capacity(cams);
    for (cam, input) in rig.cameras.iter().zip(&inputs) {
        let rdir = dir.join(&cam.name);
        let recording = Recording::open(&rdir).map_err(|e| PipelineError::Camera {
            camera: cam.name.clone(),
            reason: format!("recording {}: {e}", rdir.display()),
        })?;
        cameras.push(CameraReplay {
            recording,
            ring: input.ring.clone(),
            next: 0,
        });
    }
    let rings: Vec<_> = inputs.iter().map(|i| i.ring.clone()).collect();
    let views = if config.stream_views {
        let parts = ViewParts::new(&config, &layout, &rings)?;
        shared_memory_bytes += parts.shared_memory_bytes;
        Some(parts)
    } else {
        None
    };
    let mut stream = LidarStream::new(sources::stream_config(rig, config.reorder_packets)?)
        .map_err(|e| PipelineError::Config {
            field: "rig.lidar",
            reason: e.to_string(),
        })?;
    let sector_cameras = match &views {
        Some(v) => register_sectors(&v.rois, &mut stream)?,
        None => Vec::new(),
    };
    let (job_tx, job_rx) = bounded(
        JOB_QUEUE,
        Overflow::DropOldest,
        stats.clone(),
        Counter::jobs_dropped,
    );
    let sync = SyncStage::for_pipeline(&config, job_tx, stats.clone())?;
    // Position packets are not replayed fast: stamps from the host clock.
    let export_clock = Arc::new(super::gps_time::ExportClock::new(
        config.ros.time_source,
        super::ros_output::measure_utc(),
        None,
    ));
    let ros = RosOutput::for_pipeline(&config, &stats, &export_clock);
    let raw = ros.as_ref().and_then(RosOutput::raw_inputs);
    let setup = FuseSetup::for_pipeline(&config, &rings, stats.clone(), events.clone(), ros);
    let last_packet_ns = Arc::new(AtomicU64::new(0));
    let counters = LidarSlot::default();
    let replay = FastReplay {
        packets: capture.packets()?,
        cameras,
        clock,
        stream,
        sector_cameras,
        stats: stats.clone(),
        stop,
        last_packet_ns: last_packet_ns.clone(),
        counters: counters.clone(),
        raw,
    };
    let (sync_config, delay_ns) = (config.sync, config.lidar_delay_ns);
    let (done_tx, done) = tokio::sync::oneshot::channel();
    let view_stats = stats.clone();
    let thread = sources::spawn("hv-replay-fast", move || {
        let fuse = FuseStage::new(&publishers, setup);
        let down = match views {
            Some(parts) => Downstream::Views(Box::new(parts.into_stage(
                &sync_config,
                delay_ns,
                view_stats,
                Some(fuse),
            ))),
            None => Downstream::Fuse(Box::new(fuse)),
        };
        replay.run(sync, down, job_rx);
        let _ = done_tx.send(());
    })?;
    let (camera_stop, _) = tokio::sync::watch::channel(false);
    Ok(Running {
        threads: vec![("hv-replay-fast", thread)],
        camera_tasks: Vec::new(),
        camera_stop,
        done,
        stats,
        events,
        heartbeat: config.heartbeat,
        last_packet_ns,
        shared_memory_bytes,
        started_ns,
        replay_clock: Some(clock),
        lidar_counters: counters,
        // No camera task runs: every camera's health stays unknown.
        camera_health: (0..cams).map(|_| Default::default()).collect(),
        export_clock,
    })
}

/// The next input in recorded-time order.
enum Next {
    Packet,
    Frame(usize),
}

impl FastReplay {
    /// Reads the next data packet; its capture time, or `None` at the end
    /// of the capture.
    fn read_packet(&mut self) -> Option<u64> {
        match self.packets.next_packet()? {
            Ok(ts) => Some(ts),
            Err(e) => {
                // The file changed since it was checked at start.
                tracing::warn!("fast replay: the LiDAR capture ends early: {e}");
                None
            }
        }
    }

    fn run(mut self, mut sync: SyncStage, mut down: Downstream<'_>, jobs: Receiver<FuseJob>) {
        let mut ahead = self.read_packet();
        let mut seqs = vec![0u64; self.cameras.len()];
        let mut bytes = Vec::new();
        let mut product_watch = super::accounting::ProductWatch::default();
        while !self.stop.load(Ordering::Relaxed) {
            let mut next: Option<(u64, Next)> = ahead.map(|t| (t, Next::Packet));
            for (c, cam) in self.cameras.iter().enumerate() {
                if let Some(t) = cam.next_due() {
                    if next.as_ref().is_none_or(|(best, _)| t < *best) {
                        next = Some((t, Next::Frame(c)));
                    }
                }
            }
            let Some((t_rec, which)) = next else {
                break;
            };
            let now = self.clock.map(t_rec);
            // Everything due before this input is decided without it.
            sync.poll(now);
            down.poll(now);
            for job in jobs.try_iter() {
                down.on_job(job);
            }
            match which {
                Next::Packet => {
                    self.stats.bump(Counter::packets);
                    self.last_packet_ns.store(monotonic_ns(), Ordering::Relaxed);
                    if let Some(raw) = self.raw.as_mut() {
                        raw.packet(now, self.packets.payload());
                    }
                    if self.stream.push(self.packets.payload(), now).is_err() {
                        self.stats.bump(Counter::bad_packets);
                    }
                    product_watch.check(&self.stream, now);
                    self.forward(&mut sync, &mut down, now);
                    ahead = self.read_packet();
                }
                Next::Frame(c) => {
                    let cam = &mut self.cameras[c];
                    let index = cam.next;
                    cam.next += 1;
                    let Ok(frame) = cam.recording.read_frame(index, &mut bytes) else {
                        self.stats.bump(Counter::frames_rejected);
                        continue;
                    };
                    // Ring sequence numbers as a camera task gives them:
                    // consecutive from 0.
                    let seq = seqs[c];
                    seqs[c] += 1;
                    let meta = camera::FrameMeta { seq, ..frame.meta };
                    let time_ns = self.clock.map(meta.time_ns);
                    if let Some(raw) = &self.raw {
                        raw.frame(c, time_ns, time_ns, &bytes);
                    }
                    cam.ring.push(meta, &bytes);
                    self.stats.camera_frame(c);
                    let msg = FrameMsg {
                        camera: c,
                        stamp: FrameStamp { seq, time_ns },
                    };
                    down.on_frame(msg);
                    sync.on_frame(msg);
                }
            }
        }
        self.stream.flush();
        self.forward(&mut sync, &mut down, u64::MAX);
        sync.poll(u64::MAX);
        down.poll(u64::MAX);
        for job in jobs.try_iter() {
            down.on_job(job);
        }
        super::accounting::store(&self.counters, LidarCounters::of_stream(&mut self.stream));
    }

    /// Hands the stream's swept sectors and finished scans on.
    fn forward(&mut self, sync: &mut SyncStage, down: &mut Downstream<'_>, now: u64) {
        if !self.sector_cameras.is_empty() {
            sources::drain_sectors(&mut self.stream, &self.sector_cameras, |msg| {
                down.on_sector(msg, now);
                true
            });
        }
        let mut scans = false;
        while let Some(scan) = self.stream.poll_scan() {
            self.stats.bump(Counter::scans);
            // At the end (`now` = MAX) a flushed scan is taken at its end.
            let at = if now == u64::MAX { scan.end_ns } else { now };
            sync.on_scan(scan, at);
            scans = true;
        }
        // Once a scan, as the real-time LiDAR thread does once a batch.
        if scans {
            super::accounting::store(&self.counters, LidarCounters::of_stream(&mut self.stream));
        }
    }
}
