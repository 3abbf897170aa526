//! The synchronizer thread: scans from the LiDAR thread and frame stamps
//! from the cameras go in, one fuse job per scan (every camera decided by
//! Algorithm 1) comes out. The [`Synchronizer`] is pure; this stage only
//! reads the clock, waits on its channels until the next deadline, and
//! computes each scan's target times.

use std::collections::VecDeque;
use std::sync::Arc;

use velodyne::scan::Scan;

use super::channels::DropSender;
use super::clocked::ClockedStage;
use super::fuse_stage::FuseJob;
use super::ratelimit::{held_note, RateLimit, LOG_INTERVAL_NS};
use super::sources::{FrameMsg, ScanMsg};
use super::stats::{Counter, PipelineStats, Stage};
use crate::rig::Rig;
use crate::roi::{Roi, DEFAULT_DEPTH_M};
use crate::sync::{SyncConfig, SyncError, SyncStatus, Synchronizer};
use crate::toi::{measured_crossing_ns, nominal_toi_ns, DEFAULT_HALF_WINDOW_DEG};

/// Algorithm 1 around the pure synchronizer.
pub(super) struct SyncStage {
    sync: Synchronizer,
    rois: Vec<Roi>,
    tois: Vec<u64>,
    delay_ns: u64,
    /// Scans waiting for their decisions, oldest first.
    pending: VecDeque<Scan>,
    jobs: DropSender<FuseJob>,
    stats: Arc<PipelineStats>,
}

impl SyncStage {
    pub fn new(
        rig: &Rig,
        config: SyncConfig,
        delay_ns: u64,
        jobs: DropSender<FuseJob>,
        stats: Arc<PipelineStats>,
    ) -> Result<SyncStage, SyncError> {
        let rois: Vec<Roi> = rig
            .cameras
            .iter()
            .map(|c| Roi::of_camera(c, DEFAULT_DEPTH_M))
            .collect();
        let tois = rois.iter().map(|r| nominal_toi_ns(&rig.lidar, r)).collect();
        Ok(SyncStage {
            sync: Synchronizer::new(rig.cameras.len(), config)?,
            rois,
            tois,
            delay_ns,
            pending: VecDeque::new(),
            jobs,
            stats,
        })
    }

    /// The stage for `config`, sending its jobs to `jobs`.
    pub fn for_pipeline(
        config: &super::PipelineConfig,
        jobs: DropSender<FuseJob>,
        stats: Arc<PipelineStats>,
    ) -> Result<SyncStage, super::PipelineError> {
        SyncStage::new(&config.rig, config.sync, config.lidar_delay_ns, jobs, stats).map_err(|e| {
            super::PipelineError::Config {
                field: "sync",
                reason: e.to_string(),
            }
        })
    }

    /// The per-camera target times of `scan`: the measured crossing of the
    /// ROI centre when the scan has points there, else scan start + TOI;
    /// minus the rig's constant LiDAR delay.
    pub fn targets(&self, scan: &Scan) -> Vec<u64> {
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

    /// A new scan at `now`.
    pub fn on_scan(&mut self, scan: Scan, now: u64) {
        self.stats
            .record(Stage::ScanToSync, now.saturating_sub(scan.end_ns));
        if !scan.complete {
            self.stats.bump(Counter::incomplete_scans);
            return;
        }
        let targets = self.targets(&scan);
        if let Err(e) = self.sync.begin_scan(scan.seq, &targets) {
            self.stats.bump(Counter::scans_unsynced);
            static LIMIT: RateLimit = RateLimit::new(LOG_INTERVAL_NS);
            if let Some(held) = LIMIT.allow(now) {
                tracing::warn!("sync: {e}{}", held_note(held));
            }
            return;
        }
        self.pending.push_back(scan);
    }

    /// A new frame.
    pub fn on_frame(&mut self, msg: FrameMsg) {
        if self.sync.push_frame(msg.camera, msg.stamp).is_err() {
            self.stats.bump(Counter::frames_rejected);
        }
    }

    /// Emits every scan decided by `now`.
    pub fn poll(&mut self, now: u64) {
        while let Some(result) = self.sync.poll(now) {
            // Decisions come in scan order; older pending scans without a
            // result were replaced by `begin_scan` and are dropped here.
            while self
                .pending
                .front()
                .is_some_and(|s| s.seq != result.scan_seq)
            {
                self.pending.pop_front();
                self.stats.bump(Counter::scans_unsynced);
            }
            let Some(scan) = self.pending.pop_front() else {
                continue;
            };
            self.stats
                .record(Stage::ScanToDecided, now.saturating_sub(scan.end_ns));
            for d in &result.decisions {
                self.stats.bump(match d.status {
                    SyncStatus::Fresh => Counter::fresh,
                    SyncStatus::Late => Counter::late,
                    SyncStatus::Missing => Counter::missing,
                });
            }
            let _ = self.jobs.send(FuseJob {
                scan,
                decisions: result.decisions,
                decided_ns: now,
            });
        }
    }

    /// When to poll next without new input.
    pub fn next_deadline(&mut self) -> Option<u64> {
        self.sync.next_deadline()
    }
}

impl ClockedStage for SyncStage {
    type Input = ScanMsg;
    type Job = std::convert::Infallible;

    fn on_input(&mut self, scan: ScanMsg, now: u64) {
        self.on_scan(scan, now);
    }

    fn on_job(&mut self, job: Self::Job) {
        match job {}
    }

    fn on_frame(&mut self, frame: FrameMsg) {
        SyncStage::on_frame(self, frame);
    }

    fn poll(&mut self, now: u64) {
        SyncStage::poll(self, now);
    }

    fn next_deadline(&mut self) -> Option<u64> {
        SyncStage::next_deadline(self)
    }
}
