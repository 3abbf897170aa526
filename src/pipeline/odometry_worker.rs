//! The LiDAR-only ego-motion estimate on a thread of its own
//! (`hv-odometry`): the core task hands it a copy of each complete scan's
//! points through a one-slot drop-oldest channel (a scan that comes while
//! the previous one is still being registered replaces the one waiting,
//! counted; the core task never waits), and takes its samples back,
//! without waiting either, to give them to the core
//! ([`super::ego_input::EgoInputs`]). The estimate is never on the
//! current scan's latency path: that scan is compensated with the twist of
//! the scans before it (the constant-velocity model).
//!
//! A scan whose registration is degenerate along a direction (a bare
//! corridor: nothing across it pins the motion along it) still gives a
//! sample, with the constant-velocity prediction kept along that
//! direction (`lidar_odometry::RegistrationStats::degenerate`); the worker
//! says so in the log once per change (and the reminder a minute while it
//! lasts), since the estimate there is only as good as the speed it had.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use ego_motion::MotionSample;
use lidar_odometry::{Odometry, OdometryError};
use velodyne::Point;

use super::motion_status::MotionSlot;

/// Samples waiting for the core task: a few seconds of scans, far more
/// than it ever leaves there (it drains every ≤ 50 ms).
const SAMPLES: usize = 64;

/// The core task's handle on the worker.
pub(super) struct OdometryWorker {
    scans: Sender<Vec<Point>>,
    /// The other end, to drop the waiting scan when a newer one comes.
    waiting: Receiver<Vec<Point>>,
    slot: Arc<MotionSlot>,
}

impl OdometryWorker {
    /// Starts the thread; its samples come out of the returned receiver.
    pub fn spawn(
        slot: Arc<MotionSlot>,
        threads: &mut Vec<(&'static str, std::thread::JoinHandle<()>)>,
    ) -> Result<(OdometryWorker, Receiver<MotionSample>), super::PipelineError> {
        let (scan_tx, scan_rx) = crossbeam_channel::bounded::<Vec<Point>>(1);
        let (sample_tx, sample_rx) = crossbeam_channel::bounded(SAMPLES);
        let (rx, thread_slot) = (scan_rx.clone(), slot.clone());
        threads.push((
            "hv-odometry",
            super::sources::spawn("hv-odometry", move || run(&rx, &sample_tx, &thread_slot))?,
        ));
        Ok((
            OdometryWorker {
                scans: scan_tx,
                waiting: scan_rx,
                slot,
            },
            sample_rx,
        ))
    }

    /// Gives the worker a scan's points (copied); never waits.
    pub fn offer(&self, points: &[Point]) {
        let mut scan = points.to_vec();
        loop {
            match self.scans.try_send(scan) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    if self.waiting.try_recv().is_ok() {
                        self.slot.estimate_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    scan = back;
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
    }
}

fn run(scans: &Receiver<Vec<Point>>, samples: &Sender<MotionSample>, slot: &MotionSlot) {
    // A registration (2–5 ms a scan) starts when a scan completes, exactly
    // when that scan's fusion and publishing want the CPU.
    super::sources::run_in_background("hv-odometry");
    let mut odometry = Odometry::builder().build();
    // A scan that cannot be registered is said once, then a minute later
    // with the count, never once a scan.
    let mut log = sensor_log::SensorLog::default();
    let mut degeneracy = sensor_log::SensorLog::default();
    while let Ok(points) = scans.recv() {
        let now = std::time::Duration::from_nanos(points.last().map_or(0, |p| p.time_ns));
        match odometry.register(&points) {
            Ok(sample) => {
                slot.estimates.fetch_add(1, Ordering::Relaxed);
                if let Some(line) = log.observe(sensor_log::Condition::Up, "", now) {
                    if line.change == sensor_log::Change::Back {
                        tracing::info!("LiDAR odometry: {line}");
                    }
                }
                let stats = odometry.stats();
                if stats.degenerate > 0 {
                    slot.estimate_degenerate.fetch_add(1, Ordering::Relaxed);
                }
                report_degeneracy(&mut degeneracy, &stats, now);
                // Full only if the core task stopped draining: it is
                // going away.
                let _ = samples.try_send(sample);
            }
            Err(OdometryError::NoMotionYet { .. }) => {}
            Err(e) => {
                slot.estimate_failures.fetch_add(1, Ordering::Relaxed);
                let reason = e.to_string();
                if let Some(line) = log.observe(sensor_log::Condition::Degraded, &reason, now) {
                    tracing::warn!("LiDAR odometry: {line}");
                }
            }
        }
    }
}

/// Logs when the registration becomes degenerate along a direction (and
/// when it is not any more): the reason is the same words every time, so
/// that a scene that flickers between the two does not log every scan.
fn report_degeneracy(
    log: &mut sensor_log::SensorLog,
    stats: &lidar_odometry::RegistrationStats,
    now: std::time::Duration,
) {
    let condition = if stats.degenerate > 0 {
        sensor_log::Condition::Degraded
    } else {
        sensor_log::Condition::Up
    };
    let reason = "the scans do not pin down the motion along a direction (a featureless \
                  corridor?): the estimate keeps its previous speed along it";
    if let Some(line) = log.observe(condition, reason, now) {
        match line.change {
            sensor_log::Change::Up => {}
            sensor_log::Change::Back => tracing::info!("LiDAR odometry: {line}"),
            _ => {
                let [x, y, z] = stats.weakest_direction;
                tracing::warn!(
                    "LiDAR odometry: {line} (weakest direction ({x:.2}, {y:.2}, {z:.2}) in the \
                     LiDAR frame, {:.2} % of the information)",
                    stats.weakest_share * 100.0
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::process::{stat_name, stat_nice};
    use crate::pipeline::motion_status::MotionInputKind;
    use crate::pipeline::sources::BACKGROUND_NICE;
    use std::time::Duration;

    /// The nice value of this process's thread named `name`.
    fn nice_of(name: &str) -> Option<i32> {
        for entry in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
            let stat = std::fs::read_to_string(entry.path().join("stat")).ok()?;
            if stat_name(&stat) == Some(name) {
                return stat_nice(&stat);
            }
        }
        None
    }

    fn own_nice() -> Option<i32> {
        stat_nice(&std::fs::read_to_string("/proc/thread-self/stat").ok()?)
    }

    #[test]
    fn the_worker_runs_at_the_lowest_priority() {
        let before = own_nice();
        assert!(before.is_some());
        let slot = MotionSlot::new(MotionInputKind::None, Duration::from_millis(300), true);
        let mut threads = Vec::new();
        let (worker, _samples) = OdometryWorker::spawn(slot, &mut threads).unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        let mut nice = nice_of("hv-odometry");
        while nice != Some(BACKGROUND_NICE) && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            nice = nice_of("hv-odometry");
        }
        assert_eq!(nice, Some(BACKGROUND_NICE));
        // Only that thread: the one that started it keeps its own.
        assert_eq!(own_nice(), before);
        drop(worker);
        for (_, t) in threads {
            t.join().unwrap();
        }
    }
}
