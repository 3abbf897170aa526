//! What the heartbeat says of the outputs beside the fused frames: the
//! MCAP recording's queued and dropped messages and where exported stamps
//! come from (with the GPS state), for the STATUS line.

use super::gps_time::TimeStatus;
use super::motion_status::MotionStatus;
use super::stats::Counters;

/// The outputs' part of a heartbeat.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OutputStatus {
    /// Messages queued for the MCAP recording so far.
    pub mcap_messages: u64,
    /// Messages the recording could not take so far.
    pub mcap_dropped: u64,
    /// Time source and GPS state.
    pub time: TimeStatus,
    /// The ego-motion input's freshness and the estimate's counts, when
    /// either is configured.
    pub motion: Option<MotionStatus>,
}

impl OutputStatus {
    /// From the counters and the export clock's status.
    pub fn new(counters: &Counters, time: TimeStatus) -> OutputStatus {
        OutputStatus {
            mcap_messages: counters.mcap_messages,
            mcap_dropped: counters.mcap_dropped,
            time,
            motion: None,
        }
    }

    /// With the ego-motion part.
    pub fn with_motion(mut self, motion: Option<MotionStatus>) -> OutputStatus {
        self.motion = motion;
        self
    }
}

impl std::fmt::Display for OutputStatus {
    /// `recording 1234 msgs, 5 dropped; time gps (…); motion input …`,
    /// each part only when there is something to say; empty otherwise.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let recording = self.mcap_messages + self.mcap_dropped > 0;
        if recording {
            write!(
                f,
                "recording {} msgs, {} dropped",
                self.mcap_messages, self.mcap_dropped
            )?;
        }
        if self.time.worth_showing() {
            if recording {
                f.write_str("; ")?;
            }
            write!(f, "{}", self.time)?;
        }
        if let Some(m) = &self.motion {
            if recording || self.time.worth_showing() {
                f.write_str("; ")?;
            }
            write!(f, "{m}")?;
        }
        Ok(())
    }
}
