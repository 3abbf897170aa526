//! The per-camera streaming views: as soon as the sweep has left a
//! camera's ROI (a sector-swept event from the LiDAR thread, with that
//! sector's points) and the camera's frame for it is there, the
//! [`StreamingSync`] decides and this stage decodes the chosen JPEG
//! straight into a loaned `<prefix>/view/<i>` sample, fuses the sector's
//! points into it and sends. The front camera's view can leave most of a
//! revolution before the whole scan's fused frame.
//!
//! Runs on its own thread beside the whole-scan sync stage, fed by its own
//! drop-oldest channels, so a slow view never holds up the LiDAR path. The
//! whole-scan fuse stage runs on this thread too, so that each chosen frame
//! is decoded once: into the fused sample held for the revolution, and
//! copied from there into the view (a memcpy instead of a second decode).

use std::collections::VecDeque;
use std::sync::Arc;
use std::thread::JoinHandle;

use camera::FrameRing;
use velodyne::stream::LidarStream;

use velodyne::udp::monotonic_ns;
use velodyne::Point;

use super::channels::{bounded, DropSender, Overflow};
use super::clocked::ClockedStage;
use super::fuse_stage::{zero_layers, CameraCtx, FuseJob, FuseParts, FuseStage, TrackedSamples};
use super::sources::{FrameMsg, SectorTap};
use super::stats::{Counter, PipelineStats, Stage};
use super::{PipelineConfig, PipelineError};
use crate::fusion::{fuse_camera_with, FuseOptions, FusedLayout};
use crate::roi::Roi;
use crate::sync::{SectorDecision, StreamingSync, SyncConfig, SyncStatus};
use crate::toi::{measured_crossing_ns, DEFAULT_HALF_WINDOW_DEG};
use crate::transport::{TransportError, ViewPublisher};

/// One camera's sector swept, with its points.
pub(super) struct SectorMsg {
    pub camera: usize,
    /// The assembler's revolution count: the views' `scan_seq`.
    pub revolution: i64,
    /// Time of the sweep's last point in the sector.
    pub end_ns: u64,
    pub points: Vec<Point>,
}

/// A swept sector waiting for its camera's decision.
struct Swept {
    revolution: u64,
    end_ns: u64,
    points: Vec<Point>,
}

/// Owns the view publishers and the whole-scan fuse stage; runs on its
/// own thread.
pub(super) struct ViewStage<'p> {
    sync: StreamingSync,
    publishers: Vec<ViewPublisher>,
    cameras: Vec<CameraCtx>,
    pending: Vec<VecDeque<Swept>>,
    max_pending: usize,
    delay_ns: u64,
    stats: Arc<PipelineStats>,
    jpeg: Vec<u8>,
    /// Per camera, the depth layers of its view publisher's samples.
    tracked: Vec<TrackedSamples>,
    fuse: Option<FuseStage<'p>>,
}

impl ViewStage<'_> {
    /// A sector was swept.
    fn on_sector(&mut self, msg: SectorMsg) {
        let Some(ctx) = self.cameras.get(msg.camera) else {
            return;
        };
        let revolution = msg.revolution.max(0) as u64;
        // As the whole-scan stage: the measured crossing of the ROI centre,
        // else the middle of the sector's sweep.
        let target =
            measured_crossing_ns(&msg.points, ctx.roi.center_deg(), DEFAULT_HALF_WINDOW_DEG)
                .unwrap_or(msg.end_ns)
                .saturating_sub(self.delay_ns);
        if let Err(e) = self
            .sync
            .sector_swept(msg.camera, revolution, target, msg.end_ns)
        {
            tracing::warn!("views: {e}");
            return;
        }
        let q = &mut self.pending[msg.camera];
        if q.len() >= self.max_pending {
            q.pop_front();
        }
        q.push_back(Swept {
            revolution,
            end_ns: msg.end_ns,
            points: msg.points,
        });
    }

    fn on_frame(&mut self, msg: FrameMsg) {
        if self.sync.push_frame(msg.camera, msg.stamp).is_err() {
            self.stats.bump(Counter::frames_rejected);
        }
    }

    /// Publishes every view decided by `now`.
    fn poll(&mut self, now: u64) {
        while let Some(d) = self.sync.poll(now) {
            let cam = d.decision.camera;
            let Some(q) = self.pending.get_mut(cam) else {
                continue;
            };
            while q.front().is_some_and(|s| s.revolution != d.scan_seq) {
                q.pop_front();
            }
            let Some(swept) = q.pop_front() else {
                continue;
            };
            self.stats
                .record(Stage::ViewWait, now.saturating_sub(swept.end_ns));
            match self.publish(&d, &swept) {
                Ok(_) => self.stats.bump(Counter::views_published),
                Err(e) => {
                    self.stats.bump(Counter::publish_errors);
                    tracing::warn!("view {cam} revolution {}: {e}", swept.revolution);
                }
            }
        }
    }

    fn publish(&mut self, d: &SectorDecision, swept: &Swept) -> Result<SyncStatus, TransportError> {
        let decided_ns = monotonic_ns();
        let cam = d.decision.camera;
        let (Some(publisher), Some(ctx)) = (self.publishers.get(cam), self.cameras.get(cam)) else {
            return Ok(SyncStatus::Missing);
        };
        let mut sample = publisher.loan()?;
        sample.set_swept(swept.revolution, swept.end_ns);
        let address = sample.payload_mut().as_ptr() as usize;
        let Some(depth) = self
            .tracked
            .get_mut(cam)
            .and_then(|t| t.of(address, 1).first_mut())
        else {
            return Ok(SyncStatus::Missing);
        };
        let mut decision = d.decision;
        let failed = {
            let mut view = sample.layers_mut()?;
            match decision.frame {
                None => {
                    zero_layers(&mut view);
                    depth.zeroed();
                    None
                }
                Some(frame) => {
                    let shared = self
                        .fuse
                        .as_mut()
                        .and_then(|f| f.predecode(cam, swept.revolution as i64, frame.seq));
                    let decoded = match (view.rgb.as_deref_mut(), shared) {
                        (Some(rgb), Some(Ok(src))) if src.len() == rgb.len() => {
                            rgb.copy_from_slice(src);
                            Ok(())
                        }
                        (Some(_), Some(Err(reason))) => Err(reason),
                        (Some(rgb), _) => ctx.decode(frame.seq, &mut self.jpeg, rgb, &self.stats),
                        (None, _) => Ok(()),
                    };
                    let fused = decoded.and_then(|()| {
                        let clear = depth.clear_for(view.depth.as_deref_mut());
                        fuse_camera_with(
                            &ctx.model,
                            &ctx.roi,
                            &swept.points,
                            frame.time_ns,
                            &mut view,
                            FuseOptions { clear, cloud: None },
                        )
                        .map(|_| ())
                        .map_err(|e| format!("fusion: {e}"))
                    });
                    match fused {
                        Ok(()) => None,
                        Err(reason) => {
                            zero_layers(&mut view);
                            depth.zeroed();
                            Some(reason)
                        }
                    }
                }
            }
        };
        if let Some(reason) = failed {
            self.stats.bump(Counter::decode_errors);
            tracing::warn!("view {cam} revolution {}: {reason}", swept.revolution);
            // The header must not claim an image the layers do not hold.
            decision.status = SyncStatus::Missing;
            decision.frame = None;
            decision.gap_ns = 0;
        }
        sample.set_decision(&decision)?;
        sample.send()?;
        self.stats.record(
            Stage::ViewPublish,
            monotonic_ns().saturating_sub(decided_ns),
        );
        Ok(decision.status)
    }
}

impl ClockedStage for ViewStage<'_> {
    type Input = SectorMsg;
    type Job = FuseJob;

    fn on_input(&mut self, sector: SectorMsg, _now: u64) {
        self.on_sector(sector);
    }

    fn on_job(&mut self, job: FuseJob) {
        if let Some(fuse) = self.fuse.as_mut() {
            fuse.handle(job);
        }
    }

    fn on_frame(&mut self, frame: FrameMsg) {
        ViewStage::on_frame(self, frame);
    }

    fn poll(&mut self, now: u64) {
        ViewStage::poll(self, now);
    }

    fn next_deadline(&mut self) -> Option<u64> {
        self.sync.next_deadline()
    }
}

/// The view stage started, waiting for its inputs.
pub(super) struct Views {
    /// Where the camera forwarders send frame stamps.
    pub frames: DropSender<FrameMsg>,
    sectors: DropSender<SectorMsg>,
    rois: Vec<Roi>,
    /// Shared memory of the view publishers, bytes.
    pub shared_memory_bytes: u64,
}

impl Views {
    /// Registers every camera's ROI as a sector of `stream`'s assembler and
    /// returns the tap the LiDAR thread feeds.
    pub fn tap(&self, stream: &mut LidarStream) -> Result<SectorTap, PipelineError> {
        Ok(SectorTap {
            cameras: register_sectors(&self.rois, stream)?,
            tx: self.sectors.clone(),
        })
    }
}

/// Registers each ROI as a sector of `stream`'s assembler; the camera of
/// each sector, by `SectorId::index`.
pub(super) fn register_sectors(
    rois: &[Roi],
    stream: &mut LidarStream,
) -> Result<Vec<usize>, PipelineError> {
    let assembler = stream.assembler();
    let mut cameras = Vec::with_capacity(rois.len());
    for (camera, roi) in rois.iter().enumerate() {
        let id = assembler
            .register_sector(roi.min_deg as f32, roi.max_deg as f32)
            .map_err(|e| PipelineError::Config {
                field: "rig.camera",
                reason: format!("camera {camera} ROI as a LiDAR sector: {e}"),
            })?;
        // Ids are handed out in registration order.
        if id.index() != cameras.len() {
            return Err(PipelineError::Config {
                field: "rig.camera",
                reason: format!("sector id {} for camera {camera}", id.index()),
            });
        }
        cameras.push(camera);
    }
    Ok(cameras)
}

/// The view stage's publishers and inputs, before it runs.
pub(super) struct ViewParts {
    pub publishers: Vec<ViewPublisher>,
    pub cameras: Vec<CameraCtx>,
    pub sync: StreamingSync,
    pub rois: Vec<Roi>,
    /// Shared memory of the view publishers, bytes.
    pub shared_memory_bytes: u64,
}

impl ViewParts {
    /// Creates the view publishers and the streaming synchronizer.
    pub fn new(
        config: &PipelineConfig,
        layout: &FusedLayout,
        rings: &[Arc<FrameRing>],
    ) -> Result<ViewParts, PipelineError> {
        let node = format!("hydraview-{}", std::process::id());
        let mut publishers = Vec::with_capacity(rings.len());
        for camera in 0..rings.len() {
            let model = config
                .rig
                .cameras
                .get(camera)
                .map(crate::rectify::published_model)
                .unwrap_or_default();
            publishers.push(
                ViewPublisher::builder()
                    .prefix(&config.prefix)
                    .camera(layout, camera)
                    .camera_model(model)
                    .qos(config.view_qos)
                    .node_name(&format!("{node}-view{camera}"))
                    .create()?,
            );
        }
        let shared_memory_bytes = publishers
            .iter()
            .map(ViewPublisher::shared_memory_bytes)
            .sum();
        let cameras = CameraCtx::for_rig(&config.rig, rings);
        let rois: Vec<Roi> = cameras.iter().map(|c| c.roi).collect();
        let sync =
            StreamingSync::new(cameras.len(), config.sync).map_err(|e| PipelineError::Config {
                field: "sync",
                reason: e.to_string(),
            })?;
        Ok(ViewParts {
            publishers,
            cameras,
            sync,
            rois,
            shared_memory_bytes,
        })
    }

    /// The stage, fusing the whole scans too when given the fuse stage.
    pub fn into_stage<'p>(
        self,
        sync: &SyncConfig,
        delay_ns: u64,
        stats: Arc<PipelineStats>,
        fuse: Option<FuseStage<'p>>,
    ) -> ViewStage<'p> {
        let n = self.cameras.len();
        ViewStage {
            sync: self.sync,
            publishers: self.publishers,
            cameras: self.cameras,
            pending: (0..n).map(|_| VecDeque::new()).collect(),
            max_pending: sync.max_pending + 1,
            delay_ns,
            stats,
            jpeg: Vec::new(),
            tracked: (0..n).map(|_| TrackedSamples::default()).collect(),
            fuse: fuse.map(FuseStage::beside_views),
        }
    }
}

/// Creates the view publishers and starts the thread that publishes the
/// views and fuses the whole scans, if `config.stream_views`; else starts
/// the fuse stage alone.
pub(super) fn start(
    config: &PipelineConfig,
    layout: &FusedLayout,
    rings: &[Arc<FrameRing>],
    fuse: FuseParts,
    threads: &mut Vec<(&'static str, JoinHandle<()>)>,
) -> Result<Option<Views>, PipelineError> {
    if !config.stream_views {
        fuse.spawn_alone(threads)?;
        return Ok(None);
    }
    let stats = &fuse.setup.stats;
    let mut parts = ViewParts::new(config, layout, rings)?;
    let rois = std::mem::take(&mut parts.rois);
    let shared_memory_bytes = parts.shared_memory_bytes;
    // A revolution of sectors and of frames fits; beyond, the oldest go.
    let n = rings.len();
    let (sector_tx, sector_rx) = bounded(
        4 * n,
        Overflow::DropOldest,
        stats.clone(),
        Counter::sectors_dropped,
    );
    let (frame_tx, frame_rx) = bounded(
        64 * n,
        Overflow::DropOldest,
        stats.clone(),
        Counter::frames_dropped,
    );
    let (sync_config, delay_ns, view_stats) = (config.sync, config.lidar_delay_ns, stats.clone());
    threads.push((
        "hv-views",
        super::sources::spawn("hv-views", move || {
            let FuseParts {
                publishers: fuse_publishers,
                setup,
                jobs,
                done,
            } = fuse;
            let fusing = FuseStage::new(&fuse_publishers, setup);
            let stage = parts.into_stage(&sync_config, delay_ns, view_stats, Some(fusing));
            super::clocked::run(stage, sector_rx, frame_rx, Some(jobs));
            let _ = done.send(());
        })?,
    ));
    Ok(Some(Views {
        frames: frame_tx,
        sectors: sector_tx,
        rois,
        shared_memory_bytes,
    }))
}
