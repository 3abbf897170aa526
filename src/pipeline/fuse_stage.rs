//! The fusion stage: for every synchronized scan, loan one fused sample,
//! let worker threads decode each chosen frame straight into its camera's
//! RGB layer of the sample and fuse the scan's points into its depth,
//! intensity, ring and time layers, then send. No full frame is ever
//! copied: the compressed JPEG goes from the ring to a small scratch buffer
//! and is decoded into shared memory.
//!
//! Workers are scoped threads over the disjoint per-camera views of the
//! sample (cameras dealt round-robin to at most `workers` threads; this
//! thread takes the first share), so the sample never has to be `Send`.

use std::sync::Arc;
use std::time::Instant;

use camera::FrameRing;
use crossbeam_channel::Receiver;
use velodyne::scan::Scan;
use velodyne::udp::monotonic_ns;
use velodyne::Point;

use super::ratelimit::{held_note, RateLimit, LOG_INTERVAL_NS};
use super::stats::{Counter, PipelineStats, Stage};
use super::{EventSender, PipelineEvent, PublishedFrame};
use crate::fusion::{
    fuse_camera_with, CameraLayersMut, CloudOut, ColoredPoint, DepthClear, FuseOptions,
};
use crate::projection::CameraModel;
use crate::roi::Roi;
use crate::sync::{SyncDecision, SyncStatus};
use crate::transport::{FusedPublisher, PointsPublisher, TransportError};

/// One scan with its decisions.
pub(super) struct FuseJob {
    pub scan: Scan,
    pub decisions: Vec<SyncDecision>,
    /// When the synchronizer had decided every camera (monotonic ns).
    pub decided_ns: u64,
}

/// Per-camera fixed inputs.
pub(super) struct CameraCtx {
    pub model: CameraModel,
    pub roi: Roi,
    pub ring: Arc<FrameRing>,
}

/// Per-camera buffers reused across scans.
#[derive(Default)]
struct CameraScratch {
    jpeg: Vec<u8>,
    cloud: Vec<ColoredPoint>,
}

/// Owns the publishers; runs on its own thread.
pub(super) struct FuseStage {
    pub publisher: FusedPublisher,
    pub points: Option<PointsPublisher>,
    pub cameras: Vec<CameraCtx>,
    pub workers: usize,
    pub stats: Arc<PipelineStats>,
    pub events: Option<EventSender>,
    scratch: Vec<CameraScratch>,
    cloud: Vec<ColoredPoint>,
}

/// What one camera's work ended with.
enum CameraOutcome {
    Fused,
    /// No frame was chosen; layers zeroed.
    NoFrame,
    /// The chosen frame could not be decoded; layers zeroed.
    DecodeFailed(String),
}

impl FuseStage {
    pub fn new(
        publisher: FusedPublisher,
        points: Option<PointsPublisher>,
        cameras: Vec<CameraCtx>,
        workers: usize,
        stats: Arc<PipelineStats>,
        events: Option<EventSender>,
    ) -> FuseStage {
        let scratch = cameras.iter().map(|_| CameraScratch::default()).collect();
        FuseStage {
            publisher,
            points,
            cameras,
            workers: workers.max(1),
            stats,
            events,
            scratch,
            cloud: Vec::new(),
        }
    }

    /// Processes jobs until the channel closes.
    pub fn run(mut self, jobs: Receiver<FuseJob>) {
        for job in jobs {
            if let Err(e) = self.process(&job) {
                self.stats.bump(Counter::publish_errors);
                static LIMIT: RateLimit = RateLimit::new(LOG_INTERVAL_NS);
                if let Some(held) = LIMIT.allow(monotonic_ns()) {
                    tracing::warn!("scan {}: {e}{}", job.scan.seq, held_note(held));
                }
            }
        }
    }

    fn process(&mut self, job: &FuseJob) -> Result<(), TransportError> {
        let scan = &job.scan;
        let mut sample = self.publisher.loan()?;
        sample.set_scan(scan.seq, scan.start_ns, scan.end_ns);
        for d in &job.decisions {
            sample.set_decision(d)?;
        }
        let outcomes = {
            let views = sample.cameras_mut()?;
            let mut work: Vec<Work<'_, '_>> = Vec::with_capacity(views.len());
            for ((view, ctx), scratch) in views
                .into_iter()
                .zip(&self.cameras)
                .zip(self.scratch.iter_mut())
            {
                let camera = work.len();
                work.push(Work {
                    camera,
                    view,
                    ctx,
                    scratch,
                    decision: job.decisions.iter().find(|d| d.camera == camera).copied(),
                });
            }
            run_work(work, self.workers, &scan.points, &self.stats)
        };
        for (camera, outcome) in outcomes.iter().enumerate() {
            if let CameraOutcome::DecodeFailed(reason) = outcome {
                self.stats.bump(Counter::decode_errors);
                static LIMIT: RateLimit = RateLimit::new(LOG_INTERVAL_NS);
                if let Some(held) = LIMIT.allow(monotonic_ns()) {
                    tracing::warn!(
                        "scan {} camera {camera}: {reason}{}",
                        scan.seq,
                        held_note(held)
                    );
                }
                // The header must not claim an image the layers do not hold.
                if let Some(d) = job.decisions.iter().find(|d| d.camera == camera) {
                    let missing = SyncDecision {
                        status: SyncStatus::Missing,
                        frame: None,
                        gap_ns: 0,
                        ..*d
                    };
                    sample.set_decision(&missing)?;
                }
            }
        }
        let decisions: Vec<SyncDecision> = (0..self.cameras.len())
            .filter_map(|c| {
                let d = job.decisions.iter().find(|d| d.camera == c).copied()?;
                Some(match outcomes.get(c) {
                    Some(CameraOutcome::DecodeFailed(_)) => SyncDecision {
                        status: SyncStatus::Missing,
                        frame: None,
                        gap_ns: 0,
                        ..d
                    },
                    _ => d,
                })
            })
            .collect();
        let subscribers = sample.send()?;
        let published_ns = monotonic_ns();
        self.stats.bump(Counter::published);
        self.stats.record(
            Stage::ScanToPublish,
            published_ns.saturating_sub(scan.end_ns),
        );
        let cloud_points = self.publish_cloud(scan)?;
        if let Some(tx) = &self.events {
            let ev = PipelineEvent::Published(PublishedFrame {
                scan_seq: scan.seq,
                scan_start_ns: scan.start_ns,
                scan_end_ns: scan.end_ns,
                decided_ns: job.decided_ns,
                decisions,
                published_ns,
                subscribers,
                cloud_points,
            });
            if tx.try_send(ev).is_err() {
                self.stats.bump(Counter::events_dropped);
            }
        }
        Ok(())
    }

    fn publish_cloud(&mut self, scan: &Scan) -> Result<usize, TransportError> {
        let Some(points) = &self.points else {
            return Ok(0);
        };
        self.cloud.clear();
        for s in &self.scratch {
            self.cloud.extend_from_slice(&s.cloud);
        }
        // A sample has a fixed maximum; a denser cloud is cut, not refused.
        let n = self.cloud.len().min(points.max_points());
        points.send_copy(scan.seq, scan.start_ns, scan.end_ns, &self.cloud[..n])?;
        Ok(n)
    }
}

struct Work<'v, 'c> {
    camera: usize,
    view: CameraLayersMut<'v>,
    ctx: &'c CameraCtx,
    scratch: &'c mut CameraScratch,
    decision: Option<SyncDecision>,
}

/// Runs the cameras' work on up to `workers` threads; outcomes by camera.
fn run_work(
    work: Vec<Work<'_, '_>>,
    workers: usize,
    points: &[Point],
    stats: &PipelineStats,
) -> Vec<CameraOutcome> {
    let n = work.len();
    let mut groups: Vec<Vec<Work<'_, '_>>> =
        (0..workers.min(n).max(1)).map(|_| Vec::new()).collect();
    let g = groups.len();
    for (i, w) in work.into_iter().enumerate() {
        groups[i % g].push(w);
    }
    let mut results: Vec<(usize, CameraOutcome)> = Vec::with_capacity(n);
    std::thread::scope(|s| {
        let mut groups = groups.into_iter();
        let mine = groups.next().unwrap_or_default();
        let handles: Vec<_> = groups
            .map(|group| {
                s.spawn(move || {
                    group
                        .into_iter()
                        .map(|w| camera_work(w, points, stats))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        results.extend(mine.into_iter().map(|w| camera_work(w, points, stats)));
        for h in handles {
            match h.join() {
                Ok(r) => results.extend(r),
                // A panicking worker is a bug; the cameras it held are
                // reported as failed rather than taking the daemon down.
                Err(_) => tracing::error!("fusion worker panicked"),
            }
        }
    });
    let mut out: Vec<CameraOutcome> = (0..n)
        .map(|_| CameraOutcome::DecodeFailed("worker panicked".to_owned()))
        .collect();
    for (c, o) in results {
        if let Some(slot) = out.get_mut(c) {
            *slot = o;
        }
    }
    out
}

pub(super) fn zero_layers(v: &mut CameraLayersMut<'_>) {
    if let Some(b) = v.rgb.as_deref_mut() {
        b.fill(0);
    }
    if let Some(b) = v.depth.as_deref_mut() {
        b.fill(0.0);
    }
    if let Some(b) = v.intensity.as_deref_mut() {
        b.fill(0);
    }
    if let Some(b) = v.ring.as_deref_mut() {
        b.fill(0);
    }
    if let Some(b) = v.time_offset_us.as_deref_mut() {
        b.fill(0);
    }
}

fn camera_work(w: Work<'_, '_>, points: &[Point], stats: &PipelineStats) -> (usize, CameraOutcome) {
    let Work {
        camera,
        mut view,
        ctx,
        scratch,
        decision,
    } = w;
    scratch.cloud.clear();
    let Some(frame) = decision.and_then(|d| d.frame) else {
        zero_layers(&mut view);
        return (camera, CameraOutcome::NoFrame);
    };
    let t0 = Instant::now();
    let decoded = match view.rgb.as_deref_mut() {
        Some(rgb) => ctx
            .ring
            .decode_into(frame.seq, &mut scratch.jpeg, rgb)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        None => Ok(()),
    };
    stats.record(Stage::Decode, t0.elapsed().as_nanos() as u64);
    if let Err(reason) = decoded {
        zero_layers(&mut view);
        return (camera, CameraOutcome::DecodeFailed(reason));
    }
    let t1 = Instant::now();
    let cloud = view.rgb.is_some().then_some(CloudOut {
        camera: camera as u8,
        points: &mut scratch.cloud,
    });
    let fused = fuse_camera_with(
        &ctx.model,
        &ctx.roi,
        points,
        frame.time_ns,
        &mut view,
        FuseOptions {
            clear: DepthClear::Fill,
            cloud,
        },
    );
    stats.record(Stage::Fuse, t1.elapsed().as_nanos() as u64);
    match fused {
        Ok(_) => (camera, CameraOutcome::Fused),
        Err(e) => {
            zero_layers(&mut view);
            (camera, CameraOutcome::DecodeFailed(format!("fusion: {e}")))
        }
    }
}
