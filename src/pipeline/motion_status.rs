//! What the daemon knows of its ego-motion input and estimate, shared by
//! the core task (which feeds it), the `hv-odometry` worker and the
//! heartbeat (which reads it for the STATUS line): the input's kind, its
//! freshness on CLOCK_MONOTONIC, and the counts. Apart from the inputs
//! themselves (`ego_input`), so the statistics can hold it without
//! depending on the core.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Where the ego-motion input comes from (`[motion] input`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MotionInputKind {
    /// No input: only the LiDAR-only estimate (when compensation wants one).
    #[default]
    None,
    /// `<prefix>/ego_motion` over iceoryx2 ([`hydraview_wire::EgoMotion`]).
    Iceoryx2,
    /// The `[ros2] odometry_topic` subscription (`nav_msgs/msg/Odometry`).
    Ros2,
}

impl MotionInputKind {
    /// The config file's word for it.
    pub fn name(self) -> &'static str {
        match self {
            MotionInputKind::None => "none",
            MotionInputKind::Iceoryx2 => "iceoryx2",
            MotionInputKind::Ros2 => "ros2",
        }
    }
}

impl std::str::FromStr for MotionInputKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(MotionInputKind::None),
            "iceoryx2" => Ok(MotionInputKind::Iceoryx2),
            "ros2" => Ok(MotionInputKind::Ros2),
            other => Err(format!(
                "{other:?}: expected \"iceoryx2\", \"ros2\" or \"none\""
            )),
        }
    }
}

/// The input's staleness limit when none is configured: three revolutions
/// of a 10 Hz LiDAR, the core's own track limit.
pub const DEFAULT_STALE_AFTER: Duration =
    Duration::from_nanos(ego_motion::MotionTrack::DEFAULT_STALE_AFTER_NS);

/// How recent the input is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputState {
    /// No sample yet.
    Missing,
    /// The newest sample is this old (ns), within the limit.
    Fresh(u64),
    /// The newest sample is this old (ns), past the limit.
    Stale(u64),
}

/// What the STATUS line says of ego motion.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MotionStatus {
    /// The input's kind (`None`: no input configured).
    pub input: MotionInputKind,
    /// Its state, when there is an input.
    pub state: InputState,
    /// Samples the input gave that were refused (bad magic or version,
    /// not finite), so far.
    pub input_rejected: u64,
    /// Whether the LiDAR-only estimator runs.
    pub estimating: bool,
    /// Scans the estimator gave a sample for, so far.
    pub estimates: u64,
    /// Scans it could not register (its errors), so far.
    pub estimate_failures: u64,
    /// Scans not given to it because it was still busy, so far.
    pub estimate_dropped: u64,
    /// Scans it registered with a direction the scene did not pin down
    /// (the speed along it kept from before), so far.
    pub estimate_degenerate: u64,
}

impl std::fmt::Display for MotionStatus {
    /// `motion input iceoryx2 fresh 12 ms, estimate 420 scans (3 failed)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("motion")?;
        if self.input != MotionInputKind::None {
            write!(f, " input {} ", self.input.name())?;
            match self.state {
                InputState::Missing => f.write_str("missing")?,
                InputState::Fresh(age) => write!(f, "fresh {} ms", age / 1_000_000)?,
                InputState::Stale(age) => write!(f, "stale {:.1} s", age as f64 / 1e9)?,
            }
            if self.input_rejected > 0 {
                write!(f, " ({} rejected)", self.input_rejected)?;
            }
            if self.estimating {
                f.write_str(",")?;
            }
        }
        if self.estimating {
            write!(f, " estimate {} scans", self.estimates)?;
            if self.estimate_failures + self.estimate_dropped > 0 {
                write!(
                    f,
                    " ({} failed, {} skipped)",
                    self.estimate_failures, self.estimate_dropped
                )?;
            }
            if self.estimate_degenerate > 0 {
                write!(f, ", {} degenerate", self.estimate_degenerate)?;
            }
        }
        Ok(())
    }
}

/// Shared between the core task, the estimator and the heartbeat.
#[derive(Debug)]
pub(super) struct MotionSlot {
    pub input: MotionInputKind,
    pub stale_after_ns: u64,
    pub estimating: bool,
    /// Stamp of the input's newest sample (0: none yet).
    pub newest_ns: AtomicU64,
    pub input_rejected: AtomicU64,
    pub estimates: AtomicU64,
    pub estimate_failures: AtomicU64,
    pub estimate_dropped: AtomicU64,
    pub estimate_degenerate: AtomicU64,
}

impl MotionSlot {
    pub fn new(input: MotionInputKind, stale_after: Duration, estimating: bool) -> Arc<Self> {
        Arc::new(MotionSlot {
            input,
            stale_after_ns: stale_after.as_nanos() as u64,
            estimating,
            newest_ns: AtomicU64::new(0),
            input_rejected: AtomicU64::new(0),
            estimates: AtomicU64::new(0),
            estimate_failures: AtomicU64::new(0),
            estimate_dropped: AtomicU64::new(0),
            estimate_degenerate: AtomicU64::new(0),
        })
    }

    /// The input's state at `now_ns`.
    pub fn state(&self, now_ns: u64) -> InputState {
        match self.newest_ns.load(Ordering::Relaxed) {
            0 => InputState::Missing,
            t => {
                let age = now_ns.saturating_sub(t);
                if age <= self.stale_after_ns {
                    InputState::Fresh(age)
                } else {
                    InputState::Stale(age)
                }
            }
        }
    }

    /// The STATUS part at `now_ns`; `None` when neither an input nor the
    /// estimator is configured.
    pub fn status(&self, now_ns: u64) -> Option<MotionStatus> {
        if self.input == MotionInputKind::None && !self.estimating {
            return None;
        }
        Some(MotionStatus {
            input: self.input,
            state: self.state(now_ns),
            input_rejected: self.input_rejected.load(Ordering::Relaxed),
            estimating: self.estimating,
            estimates: self.estimates.load(Ordering::Relaxed),
            estimate_failures: self.estimate_failures.load(Ordering::Relaxed),
            estimate_dropped: self.estimate_dropped.load(Ordering::Relaxed),
            estimate_degenerate: self.estimate_degenerate.load(Ordering::Relaxed),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_and_the_status_text() {
        let slot = MotionSlot::new(MotionInputKind::Iceoryx2, Duration::from_millis(300), true);
        assert_eq!(slot.state(5), InputState::Missing);
        slot.newest_ns.store(1_000_000_000, Ordering::Relaxed);
        assert_eq!(slot.state(1_012_000_000), InputState::Fresh(12_000_000));
        assert_eq!(slot.state(2_200_000_000), InputState::Stale(1_200_000_000));
        slot.estimates.store(42, Ordering::Relaxed);
        assert_eq!(
            slot.status(1_012_000_000).unwrap().to_string(),
            "motion input iceoryx2 fresh 12 ms, estimate 42 scans"
        );
        assert_eq!(
            slot.status(2_200_000_000).unwrap().to_string(),
            "motion input iceoryx2 stale 1.2 s, estimate 42 scans"
        );
        slot.estimate_degenerate.store(3, Ordering::Relaxed);
        assert_eq!(
            slot.status(2_200_000_000).unwrap().to_string(),
            "motion input iceoryx2 stale 1.2 s, estimate 42 scans, 3 degenerate"
        );
        let none = MotionSlot::new(MotionInputKind::None, DEFAULT_STALE_AFTER, false);
        assert!(none.status(0).is_none());
        assert_eq!("ros2".parse(), Ok(MotionInputKind::Ros2));
        assert!("dds".parse::<MotionInputKind>().is_err());
    }
}
