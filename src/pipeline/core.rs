//! The pipeline's sans-IO core, in the style of quinn-proto's
//! `Connection`: one state machine fed LiDAR datagrams
//! ([`on_packet`](PipelineCore::on_packet)), frame stamps
//! ([`on_frame`](PipelineCore::on_frame)) and the time
//! ([`handle_timeout`](PipelineCore::handle_timeout)), that answers with
//! what to do ([`poll_output`](PipelineCore::poll_output): a view to
//! publish, a scan to fuse) and when to call it again
//! ([`poll_timeout`](PipelineCore::poll_timeout)).
//!
//! It owns the LiDAR stream (decode, clock mapping, scan and sector
//! assembly), both synchronizers and their accounting; it reads no clock
//! and owns no thread, channel, socket or publisher. The real-time shell
//! (`realtime.rs`: a tokio task on the LiDAR socket, frames from the camera
//! tasks, the monotonic clock) and the as-fast-as-possible replay
//! (`fast.rs`: recorded time, one thread) drive the same core, so their
//! decisions are the same by construction; its tests drive it on
//! simulated time.
//!
//! Inputs never decide by themselves: a shell calls `handle_timeout(now)`
//! when it wants the decisions due by `now` (the fast replay before every
//! input, so that what was due is decided without it; the real-time shell
//! after every wake-up). Within one call the views come out before the
//! fused frames, so the frame a view decoded is reused by its scan.

use std::collections::VecDeque;
use std::sync::Arc;

use velodyne::scan::Scan;
use velodyne::stream::LidarStream;
use velodyne::Point;

use super::accounting::{LidarCounters, ProductWatch};
use super::messages::{CoreOutput, FuseJob, ViewJob};
use super::ratelimit::{held_note, RateLimit, LOG_INTERVAL_NS};
use super::stats::{Counter, PipelineStats, Stage};
use super::{PipelineConfig, PipelineError};
use crate::roi::{Roi, DEFAULT_DEPTH_M};
use crate::sync::{FrameStamp, StreamingSync, SyncConfig, SyncError, SyncStatus, Synchronizer};
use crate::toi::{measured_crossing_ns, nominal_toi_ns, DEFAULT_HALF_WINDOW_DEG};

/// The sans-IO pipeline core. See the [module docs](self).
pub(super) struct PipelineCore {
    stream: LidarStream,
    product_watch: ProductWatch,
    decider: ScanDecider,
    /// The streaming views, when on.
    views: Option<ViewDecider>,
    outputs: VecDeque<CoreOutput>,
    /// Fuse jobs decided in the current `handle_timeout`, queued after its
    /// views.
    decided: Vec<FuseJob>,
    /// Scans the stream has finished so far.
    scans: u64,
    stats: Arc<PipelineStats>,
}

impl PipelineCore {
    /// The core for `config`, counting into `stats`.
    pub fn new(
        config: &PipelineConfig,
        stats: Arc<PipelineStats>,
    ) -> Result<PipelineCore, PipelineError> {
        let rig = &config.rig;
        let rois: Vec<Roi> = rig
            .cameras
            .iter()
            .map(|c| Roi::of_camera(c, DEFAULT_DEPTH_M))
            .collect();
        let mut stream =
            LidarStream::new(super::sources::stream_config(rig, config.reorder_packets)?).map_err(
                |e| PipelineError::Config {
                    field: "rig.lidar",
                    reason: e.to_string(),
                },
            )?;
        let sync_error = |e: SyncError| PipelineError::Config {
            field: "sync",
            reason: e.to_string(),
        };
        let views = if config.stream_views {
            let sector_cameras = register_sectors(&rois, &mut stream)?;
            Some(ViewDecider {
                sync: StreamingSync::new(rois.len(), config.sync).map_err(sync_error)?,
                pending: (0..rois.len()).map(|_| VecDeque::new()).collect(),
                max_pending: config.sync.max_pending + 1,
                sector_cameras,
                rois: rois.clone(),
                delay_ns: config.lidar_delay_ns,
            })
        } else {
            None
        };
        let decider =
            ScanDecider::new(rig, rois, config.sync, config.lidar_delay_ns).map_err(sync_error)?;
        Ok(PipelineCore {
            stream,
            product_watch: ProductWatch::default(),
            decider,
            views,
            outputs: VecDeque::new(),
            decided: Vec::new(),
            scans: 0,
            stats,
        })
    }

    /// A LiDAR datagram that arrived at `arrival_ns`. Bad packets are
    /// counted ([`Counter::bad_packets`]) and lose nothing else.
    pub fn on_packet(&mut self, payload: &[u8], arrival_ns: u64) {
        self.stats.bump(Counter::packets);
        if self.stream.push(payload, arrival_ns).is_err() {
            self.stats.bump(Counter::bad_packets);
        }
        self.product_watch.check(&self.stream, arrival_ns);
        self.forward(arrival_ns);
    }

    /// A frame of `camera`, stamped on the pipeline clock.
    pub fn on_frame(&mut self, camera: usize, stamp: FrameStamp) {
        if let Some(v) = self.views.as_mut() {
            if v.sync.push_frame(camera, stamp).is_err() {
                self.stats.bump(Counter::frames_rejected);
            }
        }
        if self.decider.sync.push_frame(camera, stamp).is_err() {
            self.stats.bump(Counter::frames_rejected);
        }
    }

    /// Makes every decision due by `now` (`u64::MAX`: decide everything
    /// waiting with what is there).
    pub fn handle_timeout(&mut self, now: u64) {
        self.decider.poll(now, &self.stats, &mut self.decided);
        if let Some(v) = self.views.as_mut() {
            v.poll(now, &self.stats, &mut self.outputs);
        }
        self.outputs
            .extend(self.decided.drain(..).map(CoreOutput::Fuse));
    }

    /// The next thing to do, oldest first.
    pub fn poll_output(&mut self) -> Option<CoreOutput> {
        self.outputs.pop_front()
    }

    /// When [`handle_timeout`](Self::handle_timeout) is due without new
    /// input: a time in the past (0) means now; `None` when nothing waits.
    pub fn poll_timeout(&mut self) -> Option<u64> {
        let scans = self.decider.sync.next_deadline();
        let views = self.views.as_mut().and_then(|v| v.sync.next_deadline());
        match (scans, views) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The input has ended: closes the open scan and decides everything
    /// still waiting with what is there.
    pub fn finish(&mut self) {
        self.stream.flush();
        self.forward(u64::MAX);
        self.handle_timeout(u64::MAX);
    }

    /// Scans the LiDAR stream has finished so far (complete or not).
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// The LiDAR stream's and assembler's counters (the receiver's, which
    /// the core does not see, stay 0).
    pub fn lidar_counters(&mut self) -> LidarCounters {
        LidarCounters::of_stream(&mut self.stream)
    }

    /// Hands the stream's swept sectors and finished scans to the
    /// deciders; `now` = `u64::MAX` at the end of the input, when a
    /// flushed scan is taken at its own end.
    fn forward(&mut self, now: u64) {
        if let Some(v) = self.views.as_mut() {
            let assembler = self.stream.assembler();
            while let Some(ev) = assembler.poll_sector_swept() {
                let Some(&camera) = v.sector_cameras.get(ev.sector.index()) else {
                    continue;
                };
                let mut points = Vec::with_capacity(ev.points as usize);
                // An evicted sector (history overrun) has no points to fuse.
                if assembler.swept_points_into(&ev, &mut points).is_err() {
                    continue;
                }
                v.on_sector(camera, ev.revolution, ev.end_ns, points);
            }
        }
        while let Some(scan) = self.stream.poll_scan() {
            self.stats.bump(Counter::scans);
            self.scans += 1;
            let at = if now == u64::MAX { scan.end_ns } else { now };
            self.decider.on_scan(scan, at, &self.stats);
        }
    }
}

/// The decision log: one debug line per decision (target
/// `hydraview::decisions`), the same for both shells, so that two runs or
/// two builds can be compared line by line.
fn log_decision(kind: &str, seq: u64, d: &crate::sync::SyncDecision) {
    tracing::debug!(
        target: "hydraview::decisions",
        "{kind} seq={seq} camera={} status={:?} frame={} target={} gap={} threshold={}",
        d.camera,
        d.status,
        d.frame
            .map_or_else(|| "-".to_owned(), |f| format!("{}@{}", f.seq, f.time_ns)),
        d.target_ns,
        d.gap_ns,
        d.threshold_ns
    );
}

/// Registers each ROI as a sector of `stream`'s assembler; the camera of
/// each sector, by `SectorId::index`.
fn register_sectors(rois: &[Roi], stream: &mut LidarStream) -> Result<Vec<usize>, PipelineError> {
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

/// Algorithm 1 for whole scans: every camera decided once the scan is
/// complete.
struct ScanDecider {
    sync: Synchronizer,
    rois: Vec<Roi>,
    tois: Vec<u64>,
    delay_ns: u64,
    /// Scans waiting for their decisions, oldest first.
    pending: VecDeque<Scan>,
}

impl ScanDecider {
    fn new(
        rig: &crate::rig::Rig,
        rois: Vec<Roi>,
        config: SyncConfig,
        delay_ns: u64,
    ) -> Result<ScanDecider, SyncError> {
        let tois = rois.iter().map(|r| nominal_toi_ns(&rig.lidar, r)).collect();
        Ok(ScanDecider {
            sync: Synchronizer::new(rois.len(), config)?,
            rois,
            tois,
            delay_ns,
            pending: VecDeque::new(),
        })
    }

    /// The per-camera target times of `scan`: the measured crossing of the
    /// ROI centre when the scan has points there, else scan start + TOI;
    /// minus the rig's constant LiDAR delay.
    fn targets(&self, scan: &Scan) -> Vec<u64> {
        self.rois
            .iter()
            .zip(&self.tois)
            .map(|(roi, toi)| {
                let t =
                    measured_crossing_ns(&scan.points, roi.center_deg(), DEFAULT_HALF_WINDOW_DEG)
                        .unwrap_or(scan.start_ns + toi);
                t.saturating_sub(self.delay_ns)
            })
            .collect()
    }

    fn on_scan(&mut self, scan: Scan, now: u64, stats: &PipelineStats) {
        stats.record(Stage::ScanToSync, now.saturating_sub(scan.end_ns));
        if !scan.complete {
            stats.bump(Counter::incomplete_scans);
            return;
        }
        let targets = self.targets(&scan);
        if let Err(e) = self.sync.begin_scan(scan.seq, &targets) {
            stats.bump(Counter::scans_unsynced);
            static LIMIT: RateLimit = RateLimit::new(LOG_INTERVAL_NS);
            if let Some(held) = LIMIT.allow(now) {
                tracing::warn!("sync: {e}{}", held_note(held));
            }
            return;
        }
        self.pending.push_back(scan);
    }

    /// Every scan decided by `now`, into `out`.
    fn poll(&mut self, now: u64, stats: &PipelineStats, out: &mut Vec<FuseJob>) {
        while let Some(result) = self.sync.poll(now) {
            // Decisions come in scan order; older pending scans without a
            // result were replaced by `begin_scan` and are dropped here.
            while self
                .pending
                .front()
                .is_some_and(|s| s.seq != result.scan_seq)
            {
                self.pending.pop_front();
                stats.bump(Counter::scans_unsynced);
            }
            let Some(scan) = self.pending.pop_front() else {
                continue;
            };
            stats.record(Stage::ScanToDecided, now.saturating_sub(scan.end_ns));
            for d in &result.decisions {
                log_decision("fused", scan.seq, d);
                stats.bump(match d.status {
                    SyncStatus::Fresh => Counter::fresh,
                    SyncStatus::Late => Counter::late,
                    SyncStatus::Missing => Counter::missing,
                });
            }
            out.push(FuseJob {
                scan,
                decisions: result.decisions,
                decided_ns: now,
            });
        }
    }
}

/// A swept sector waiting for its camera's decision.
struct Swept {
    revolution: u64,
    end_ns: u64,
    points: Vec<Point>,
}

/// The streaming views' synchronizer: each camera decided as soon as the
/// sweep has left its sector and its frame is there.
struct ViewDecider {
    sync: StreamingSync,
    pending: Vec<VecDeque<Swept>>,
    max_pending: usize,
    /// Camera of each registered sector, by `SectorId::index`.
    sector_cameras: Vec<usize>,
    rois: Vec<Roi>,
    delay_ns: u64,
}

impl ViewDecider {
    fn on_sector(&mut self, camera: usize, revolution: i64, end_ns: u64, points: Vec<Point>) {
        let Some(roi) = self.rois.get(camera) else {
            return;
        };
        let revolution = revolution.max(0) as u64;
        // As the whole-scan decider: the measured crossing of the ROI
        // centre, else the end of the sector's sweep.
        let target = measured_crossing_ns(&points, roi.center_deg(), DEFAULT_HALF_WINDOW_DEG)
            .unwrap_or(end_ns)
            .saturating_sub(self.delay_ns);
        if let Err(e) = self.sync.sector_swept(camera, revolution, target, end_ns) {
            tracing::warn!("views: {e}");
            return;
        }
        let q = &mut self.pending[camera];
        if q.len() >= self.max_pending {
            q.pop_front();
        }
        q.push_back(Swept {
            revolution,
            end_ns,
            points,
        });
    }

    /// Every view decided by `now`, into `out`.
    fn poll(&mut self, now: u64, stats: &PipelineStats, out: &mut VecDeque<CoreOutput>) {
        while let Some(d) = self.sync.poll(now) {
            let camera = d.decision.camera;
            let Some(q) = self.pending.get_mut(camera) else {
                continue;
            };
            while q.front().is_some_and(|s| s.revolution != d.scan_seq) {
                q.pop_front();
            }
            let Some(swept) = q.pop_front() else {
                continue;
            };
            stats.record(Stage::ViewWait, now.saturating_sub(swept.end_ns));
            log_decision("view", swept.revolution, &d.decision);
            out.push_back(CoreOutput::View(ViewJob {
                camera,
                revolution: swept.revolution,
                end_ns: swept.end_ns,
                points: swept.points,
                decision: d.decision,
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    //! The core on simulated time: the fixture's real packets at their
    //! capture times, frame stamps made up at 30 fps, and `now` chosen by
    //! the test. No thread, socket, clock or publisher.

    use std::path::Path;

    use super::*;
    use crate::pipeline::{CameraSource, LidarSource, ReplayRate};
    use crate::rig::Rig;

    const FRAME_NS: u64 = 33_333_333;

    fn fixture() -> &'static Path {
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"))
    }

    fn core(stream_views: bool) -> PipelineCore {
        let rig = Rig::load(&fixture().join("rig.toml")).expect("fixture rig");
        let mut config = PipelineConfig::new(
            rig,
            LidarSource::Pcap {
                path: fixture().join("lidar.pcap"),
                rate: ReplayRate::AsFastAsPossible,
            },
            CameraSource::Recording {
                dir: fixture().join("cameras"),
                rate: ReplayRate::AsFastAsPossible,
            },
        );
        config.stream_views = stream_views;
        let cams = config.rig.cameras.len();
        PipelineCore::new(&config, Arc::new(PipelineStats::new(cams))).expect("core")
    }

    /// The fixture's data packets with their capture times.
    fn packets() -> Vec<(u64, Vec<u8>)> {
        let mut stream =
            velodyne::pcap::open_stream(fixture().join("lidar.pcap")).expect("fixture pcap");
        let mut out = Vec::new();
        while let Some(d) = stream.next_datagram() {
            let d = d.expect("readable pcap");
            if let (Some(ts), velodyne::packet::DATA_PACKET_LEN) = (d.ts_ns, d.payload.len()) {
                out.push((ts, d.payload.to_vec()));
            }
        }
        out
    }

    /// What the core asked for, as comparable values: (kind, seq, camera,
    /// chosen frame seq, target).
    type Log = Vec<(&'static str, u64, usize, Option<u64>, u64)>;

    fn drain(core: &mut PipelineCore, log: &mut Log) {
        while let Some(out) = core.poll_output() {
            match out {
                CoreOutput::View(v) => log.push((
                    "view",
                    v.revolution,
                    v.camera,
                    v.decision.frame.map(|f| f.seq),
                    v.decision.target_ns,
                )),
                CoreOutput::Fuse(j) => {
                    assert_eq!(j.decisions.len(), 6, "every camera decided");
                    for d in &j.decisions {
                        log.push((
                            "fused",
                            j.scan.seq,
                            d.camera,
                            d.frame.map(|f| f.seq),
                            d.target_ns,
                        ));
                    }
                }
            }
        }
    }

    /// Packets and frames (every camera at 30 fps, `frame_lag_ns` after
    /// their stamp) merged by time, `handle_timeout` before each input as
    /// the fast replay does.
    fn replay(core: &mut PipelineCore, frame_lag_ns: u64) -> Log {
        let packets = packets();
        let first = packets.first().map(|p| p.0).expect("packets");
        let last = packets.last().map(|p| p.0).expect("packets");
        let mut frames: Vec<(u64, usize, FrameStamp)> = Vec::new();
        for camera in 0..6 {
            let mut t = first + camera as u64 * 1_000_000;
            let mut seq = 0;
            while t < last + FRAME_NS {
                frames.push((t + frame_lag_ns, camera, FrameStamp { seq, time_ns: t }));
                t += FRAME_NS;
                seq += 1;
            }
        }
        frames.sort_by_key(|f| f.0);
        let mut log = Log::new();
        let mut frames = frames.into_iter().peekable();
        for (ts, payload) in &packets {
            while let Some((due, camera, stamp)) = frames.next_if(|f| f.0 <= *ts) {
                core.handle_timeout(due);
                drain(core, &mut log);
                core.on_frame(camera, stamp);
            }
            core.handle_timeout(*ts);
            drain(core, &mut log);
            core.on_packet(payload, *ts);
        }
        for (due, camera, stamp) in frames {
            core.handle_timeout(due);
            drain(core, &mut log);
            core.on_frame(camera, stamp);
        }
        core.finish();
        drain(core, &mut log);
        log
    }

    #[test]
    fn the_same_inputs_give_the_same_decisions() {
        let a = replay(&mut core(true), 2_000_000);
        let b = replay(&mut core(true), 2_000_000);
        assert!(a.len() > 100, "decisions made: {}", a.len());
        assert_eq!(a, b);
    }

    #[test]
    fn every_complete_scan_is_fused_and_every_sector_viewed() {
        let mut c = core(true);
        let log = replay(&mut c, 2_000_000);
        let fused: std::collections::BTreeSet<u64> =
            log.iter().filter(|l| l.0 == "fused").map(|l| l.1).collect();
        let complete = c.lidar_counters().scans - c.lidar_counters().incomplete_scans;
        assert!(complete >= 25, "complete scans: {complete}");
        assert_eq!(
            fused.len() as u64,
            complete,
            "one fused frame per complete scan"
        );
        let views = log.iter().filter(|l| l.0 == "view").count() as u64;
        assert!(
            views >= 6 * (complete - 1),
            "{views} views for {complete} scans"
        );
        // Frames every 33 ms: every camera of every scan finds one.
        assert!(
            log.iter().all(|l| l.3.is_some()),
            "a decision without a frame"
        );
    }

    #[test]
    fn without_views_only_fused_frames_come_out() {
        let with = replay(&mut core(true), 2_000_000);
        let without = replay(&mut core(false), 2_000_000);
        assert!(without.iter().all(|l| l.0 == "fused"));
        let fused: Log = with.into_iter().filter(|l| l.0 == "fused").collect();
        assert_eq!(fused, without, "the views change no fused decision");
    }

    #[test]
    fn a_camera_waits_until_its_deadline_and_not_longer() {
        let mut c = core(false);
        let packets = packets();
        // Every camera's frames up to the end of the capture, except that
        // camera 2's stop half-way: a scan after that must wait for it
        // until the deadline the core names, and not one ns less.
        let first = packets[0].0;
        let last = packets[packets.len() - 1].0;
        let half = first + (last - first) / 2;
        let mut log = Log::new();
        let mut seqs = [0u64; 6];
        let mut next_frame = first;
        let mut checked = 0;
        for (ts, payload) in &packets {
            while next_frame <= *ts {
                for (camera, seq) in seqs.iter_mut().enumerate() {
                    if camera != 2 || next_frame < half {
                        let stamp = FrameStamp {
                            seq: *seq,
                            time_ns: next_frame,
                        };
                        c.on_frame(camera, stamp);
                        *seq += 1;
                    }
                }
                next_frame += FRAME_NS;
            }
            c.handle_timeout(*ts);
            drain(&mut c, &mut log);
            // A scan waiting past this packet: step the clock alone through
            // its deadlines until it comes out.
            if *ts > half + 200_000_000 && checked < 3 {
                if let Some(deadline) = c.poll_timeout().filter(|d| d > ts) {
                    let before = log.len();
                    c.handle_timeout(deadline - 1);
                    drain(&mut c, &mut log);
                    assert_eq!(log.len(), before, "decided 1 ns before its deadline");
                    c.handle_timeout(deadline);
                    drain(&mut c, &mut log);
                    let next = c.poll_timeout();
                    assert!(
                        log.len() > before || next.is_some_and(|n| n > deadline),
                        "nothing happened at the deadline {deadline}"
                    );
                    checked += 1;
                }
            }
            c.on_packet(payload, *ts);
        }
        assert!(checked > 0, "no scan waited for camera 2");
        c.finish();
        drain(&mut c, &mut log);
        let late = log
            .iter()
            .filter(|l| l.2 == 2 && l.4 > half + 200_000_000)
            .count();
        assert!(late > 0, "camera 2 decided after its frames stopped");
    }
}
