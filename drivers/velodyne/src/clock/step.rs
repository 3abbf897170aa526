//! Telling a clock step from latency, including host stalls.
//!
//! Prediction error `e = arrival − predicted arrival` is latency above the
//! envelope when the device clock behaves. Latency is never negative, but
//! it can be large and it comes in bursts: a host that stalls (a
//! descheduled sender or receiver, NIC interrupt coalescing) delivers the
//! packets of the stall late and then all at once, faster than real time,
//! until it has caught up. Such a burst looks like a step back of the
//! device clock for as long as it lasts; what sets it apart is that it
//! ends. The patterns that cannot be latency:
//!
//! * **Early jump**: `e` far below zero. A packet cannot arrive before it
//!   was sent, so a handful of such packets within a short time is a
//!   reboot or a step forward (PPS lock); one alone is a corrupt or freak
//!   packet and is ignored. This is the fast signal.
//! * **Regression**: device time going back past the newest packet fed by
//!   more than any reordering, for several packets in a row, each of them
//!   late. A stall delays packets but keeps their order, and a straggler or
//!   a duplicate is a single packet; a run of them is the device clock
//!   stepping back (or rebooting to an earlier time). Also fast, but only
//!   for steps back longer than the reordering allowance plus the run.
//! * **Shift**: `e` above a small threshold for *every* packet over more
//!   device time than any plausible stall, and not still falling the way
//!   a catching-up burst falls. After a stall some packet comes back near
//!   the envelope; after the device clock stepped back, none does. This
//!   is the slow signal, for steps back too small to show as a regression.
//!
//! A packet that is merely very late is not evidence of anything on its
//! own: however late, a stall can explain it.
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
    /// A jump (early packets or a regression) is confirmed: reset with the held packets.
    Jump,
    /// A shift is confirmed: reset with the held packets.
    Shift,
}

/// Thresholds for one packet, already scaled by the current uncertainty.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Thresholds {
    pub hold_ns: f64,
    pub early_ns: f64,
    pub shift_ns: f64,
    /// Window within which early packets confirm a jump, and after which
    /// held packets are released.
    pub confirm_ns: i64,
    pub confirm_packets: usize,
    /// Device time over which every packet must be late to confirm a shift.
    pub stall_ns: i64,
}

/// Most packets held in one run; beyond this the oldest are dropped
/// (a device whose time stopped would otherwise grow the run forever).
const MAX_HELD: usize = 8192;

#[derive(Clone, Debug, Default)]
pub(crate) struct StepDetector {
    /// Device times of recent early-impossible packets, within the confirm time.
    jumps: VecDeque<i64>,
    /// Every packet since the first early packet still in `jumps`.
    jump_run: Vec<Held>,
    /// Consecutive late packets whose device time went back past the newest.
    regress_run: Vec<Held>,
    /// Consecutive packets with `e` above the shift threshold.
    shift_run: Vec<Held>,
    /// Slightly early packets waiting to be released into the estimator.
    pending: VecDeque<Held>,
    /// Which run confirmed the last jump (for the seed).
    confirmed_by_regression: bool,
}

impl StepDetector {
    pub fn clear(&mut self) {
        self.jumps.clear();
        self.jump_run.clear();
        self.regress_run.clear();
        self.shift_run.clear();
        self.pending.clear();
        self.confirmed_by_regression = false;
    }

    /// Classifies one packet. `regressed`: its device time is more than
    /// the reordering allowance behind the newest packet fed.
    pub fn check(&mut self, held: Held, regressed: bool, th: &Thresholds) -> Verdict {
        let early = held.e < -th.early_ns;
        let late = held.e > th.shift_ns;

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
        if early {
            self.jumps.push_back(held.t);
        }
        if !self.jumps.is_empty() {
            push_bounded(&mut self.jump_run, held);
        }
        if self.jumps.len() >= th.confirm_packets {
            self.confirmed_by_regression = false;
            return Verdict::Jump;
        }

        // A regression run: consecutive late packets behind the newest (the
        // device counting on from its new, earlier reading). Not required
        // to be in order: latency reorders neighbours after a step as before.
        if late && regressed {
            push_bounded(&mut self.regress_run, held);
        } else {
            self.regress_run.clear();
        }
        if self.regress_run.len() >= th.confirm_packets {
            self.confirmed_by_regression = true;
            return Verdict::Jump;
        }

        if late {
            push_bounded(&mut self.shift_run, held);
            let start = self.shift_run.first().map_or(held.t, |h| h.t);
            if held.t.saturating_sub(start) >= th.stall_ns && !self.still_falling(th) {
                return Verdict::Shift;
            }
        } else {
            self.shift_run.clear();
        }

        if early {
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

    /// Whether the late run still falls the way a burst catching up after
    /// a stall falls: the least error of its last quarter (by device time)
    /// below that of the quarter before by more than the shift threshold.
    /// After a real step back both sit at the step, give or take drift
    /// and the latency floor; the first half may hold packets from before
    /// the stall or step, so it says nothing.
    fn still_falling(&self, th: &Thresholds) -> bool {
        let run = &self.shift_run;
        let (Some(first), Some(last)) = (run.first(), run.last()) else {
            return false;
        };
        let span = last.t - first.t;
        let (half, three_quarters) = (first.t + span / 2, first.t + span / 4 * 3);
        let least = |from: i64, to: i64| {
            run.iter()
                .filter(|h| (from..to).contains(&h.t))
                .map(|h| h.e)
                .fold(f64::INFINITY, f64::min)
        };
        let third = least(half, three_quarters);
        let fourth = least(three_quarters, last.t.saturating_add(1));
        third.is_finite() && fourth.is_finite() && fourth < third - th.shift_ns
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
            _ if self.confirmed_by_regression => std::mem::take(&mut self.regress_run),
            _ => {
                // Early ones only: a straggler sent before the step looks
                // ordinary and stays out.
                let run = std::mem::take(&mut self.jump_run);
                run.into_iter().filter(|h| h.e < -th.early_ns).collect()
            }
        };
        self.clear();
        seed
    }

    /// How far the clock may be off given the suspicion in progress, ns:
    /// the smallest error of a long late run, of a regression run, or of
    /// the recent early packets.
    pub fn suspicion_ns(&self, th: &Thresholds) -> f64 {
        let least_abs = |run: &[Held], keep: &dyn Fn(&Held) -> bool| {
            run.iter()
                .filter(|h| keep(h))
                .map(|h| h.e.abs())
                .fold(f64::INFINITY, f64::min)
        };
        let mut bound: f64 = 0.0;
        if let (Some(first), Some(last)) = (self.shift_run.first(), self.shift_run.last()) {
            if last.t.saturating_sub(first.t) >= th.confirm_ns / 4 {
                bound = bound.max(least_abs(&self.shift_run, &|_| true));
            }
        }
        if self.regress_run.len() >= 2 {
            bound = bound.max(least_abs(&self.regress_run, &|_| true));
        }
        if self.jumps.len() >= 2 {
            let least = least_abs(&self.jump_run, &|h| h.e < -th.early_ns);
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
