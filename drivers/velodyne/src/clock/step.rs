//! Telling a clock step from latency.
//!
//! Prediction error `e = arrival − predicted arrival` is latency above the
//! envelope when the device clock behaves. Two patterns cannot be latency:
//!
//! * **Jump**: `e` far below zero (a packet cannot arrive before it was
//!   sent) or beyond any plausible queueing delay. A handful of such packets
//!   within a short time is a reboot or PPS step; one alone is a corrupt or
//!   freak packet and is ignored.
//! * **Shift**: `e` above a small threshold for every packet over a
//!   stretch longer than any burst. Bursts end, and a packet that crossed
//!   quickly brings `e` back to zero; after the device clock stepped back,
//!   none does.
//!
//! Packets a little earlier than predicted (more than the hold threshold,
//! less than a jump) are held back for `confirm_ns`: they would drag the
//! line down if a small forward step is starting, and if none is confirmed
//! they are released into the estimator late, which still lets it follow a
//! change of drift.

use std::collections::VecDeque;

/// A packet kept while a step is suspected, to seed the estimator if it is confirmed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Held {
    pub t: i64,
    pub d: i64,
    pub e: f64,
}

/// What the detector concluded from one packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Verdict {
    /// Feed the packet to the estimator.
    Feed,
    /// Keep the packet out of the estimator for now.
    Withhold,
    /// A jump is confirmed: reset with the held packets.
    Jump,
    /// A shift is confirmed: reset with the held packets.
    Shift,
}

/// Thresholds for one packet, already scaled by the current uncertainty.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Thresholds {
    pub hold_ns: f64,
    pub early_ns: f64,
    pub late_ns: f64,
    pub shift_ns: f64,
    pub confirm_ns: i64,
    pub confirm_packets: usize,
}

/// Most packets held in one run; beyond this the oldest are dropped
/// (a device whose time stopped would otherwise grow the run forever).
const MAX_HELD: usize = 8192;

#[derive(Clone, Debug, Default)]
pub(crate) struct StepDetector {
    /// Device times of recent impossible packets, within the confirm time.
    jumps: VecDeque<i64>,
    /// Every packet since the first impossible packet still in `jumps`.
    jump_run: Vec<Held>,
    /// Consecutive packets with `e` above the shift threshold.
    shift_run: Vec<Held>,
    /// Slightly early packets waiting to be released into the estimator.
    pending: VecDeque<Held>,
}

impl StepDetector {
    pub fn clear(&mut self) {
        self.jumps.clear();
        self.jump_run.clear();
        self.shift_run.clear();
        self.pending.clear();
    }

    /// Classifies one packet.
    pub fn check(&mut self, held: Held, th: &Thresholds) -> Verdict {
        let impossible = held.e < -th.early_ns || held.e > th.late_ns;

        while self
            .jumps
            .front()
            .is_some_and(|&t| held.t.saturating_sub(t) > th.confirm_ns)
        {
            self.jumps.pop_front();
        }
        if self.jumps.is_empty() {
            self.jump_run.clear();
        }
        if impossible {
            self.jumps.push_back(held.t);
        }
        if !self.jumps.is_empty() {
            push_bounded(&mut self.jump_run, held);
        }
        if self.jumps.len() >= th.confirm_packets {
            return Verdict::Jump;
        }

        if held.e > th.shift_ns {
            push_bounded(&mut self.shift_run, held);
            let start = self.shift_run.first().map_or(held.t, |h| h.t);
            if held.t.saturating_sub(start) >= th.confirm_ns {
                return Verdict::Shift;
            }
        } else {
            self.shift_run.clear();
        }

        if impossible {
            Verdict::Withhold
        } else if held.e < -th.hold_ns {
            if self.pending.len() >= MAX_HELD {
                self.pending.pop_front();
            }
            self.pending.push_back(held);
            Verdict::Withhold
        } else {
            Verdict::Feed
        }
    }

    /// Held packets older than the confirm time at device time `now`: no
    /// step was confirmed while they waited, so they are ordinary samples.
    pub fn release(&mut self, now: i64, confirm_ns: i64) -> Vec<Held> {
        let mut released = Vec::new();
        while self
            .pending
            .front()
            .is_some_and(|h| now.saturating_sub(h.t) > confirm_ns)
        {
            released.extend(self.pending.pop_front());
        }
        released
    }

    /// The packets to seed the estimator with after `verdict`: only those
    /// that clearly lie on the far side of the step, so packets sent before
    /// it but received after (reordering) do not pollute the new epoch.
    pub fn take_seed(&mut self, verdict: Verdict, th: &Thresholds) -> Vec<Held> {
        let seed = match verdict {
            Verdict::Shift => {
                let run = std::mem::take(&mut self.shift_run);
                // The later half lies after the step; its least error is the step.
                let step = run[run.len() / 2..]
                    .iter()
                    .map(|h| h.e)
                    .fold(f64::INFINITY, f64::min);
                run.into_iter()
                    .filter(|h| h.e >= step - th.hold_ns)
                    .collect()
            }
            _ => {
                let run = std::mem::take(&mut self.jump_run);
                // Impossible on the same side as the confirming packet: a
                // straggler sent before the step looks ordinary and stays out.
                let late = run.last().is_some_and(|h| h.e > 0.0);
                run.into_iter()
                    .filter(|h| {
                        if late {
                            h.e > th.late_ns
                        } else {
                            h.e < -th.early_ns
                        }
                    })
                    .collect()
            }
        };
        self.clear();
        seed
    }

    /// How far the clock may be off given the suspicion in progress, ns:
    /// the smallest error of a long shift run, or of the recent impossible packets.
    pub fn suspicion_ns(&self, th: &Thresholds) -> f64 {
        let mut bound: f64 = 0.0;
        if let (Some(first), Some(last)) = (self.shift_run.first(), self.shift_run.last()) {
            if last.t.saturating_sub(first.t) >= th.confirm_ns / 4 {
                let least = self
                    .shift_run
                    .iter()
                    .map(|h| h.e)
                    .fold(f64::INFINITY, f64::min);
                bound = bound.max(least);
            }
        }
        if self.jumps.len() >= 2 {
            let least = self
                .jump_run
                .iter()
                .filter(|h| h.e < -th.early_ns || h.e > th.late_ns)
                .map(|h| h.e.abs())
                .fold(f64::INFINITY, f64::min);
            if least.is_finite() {
                bound = bound.max(least);
            }
        }
        bound
    }
}

fn push_bounded(run: &mut Vec<Held>, held: Held) {
    if run.len() >= MAX_HELD {
        run.drain(..MAX_HELD / 2);
    }
    run.push(held);
}
