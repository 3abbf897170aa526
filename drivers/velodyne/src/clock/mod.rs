//! Mapping the sensor's clock onto the host's `CLOCK_MONOTONIC`.
//!
//! Every data packet carries the device time of its first firing in µs past
//! the top of the hour; the host knows when the packet arrived. Arrival is
//! device time plus an unknown offset, plus drift (the device crystal is off
//! by tens of ppm, more without PPS), plus latency that is always positive
//! and sometimes large. [`ClockMapper`] unwraps the hourly rollover, fits a
//! line (offset and drift) under the lower envelope of
//! `arrival − device time` over a sliding window, so that mapped times carry
//! neither the latency's bias nor its jitter, and restarts itself when the
//! device clock steps (reboot, PPS lock).
//!
//! Host stalls (a descheduled sender or receiver, interrupt coalescing)
//! deliver packets late and then in a burst faster than real time; to the
//! mapper that looks like the device clock stepping back, until the burst
//! has caught up. So lateness alone never resets it: a step back is
//! confirmed either by device time regressing past the newest packet for a
//! run of packets (fast, for steps back beyond the reordering allowance) or
//! by every packet staying late for longer than any tolerated stall
//! (`stall_ns`) without falling back as a burst does. Early packets, which
//! latency cannot explain, remain the fast signal of a step forward. See
//! `step.rs`.
//!
//! It is a pure state machine: the caller passes arrival times in; it never
//! reads a clock.
//!
//! Monotonicity: within an epoch, a device time later than every one
//! observed before maps to a host time no earlier than any mapped before.
//! A refit that would lower the mapping is slewed in at `max_slew_ppm`
//! (at `settling_slew_ppm` before the estimate has settled) instead of
//! stepped; both are below 10⁶ ppm, so the mapping keeps advancing. One
//! exception, before the estimate has settled: a correction larger than
//! `settling_early_ns` is stepped. It means the first packets came late
//! (a host stall at start, or right after a reset) and were mapped as far
//! off as they were late; the mapping is [`ClockState::Settling`] (or
//! `Reset`) meanwhile, with that uncertainty.
//!
//! Across a reset (a new [`Mapping::epoch`]) there is no such guarantee:
//! the old estimate was wrong for the packets that revealed the step, and
//! the new one may map later packets earlier than those.

mod envelope;
mod step;

use std::f64::consts::LN_2;

use thiserror::Error;

use crate::point::MonoNs;
use envelope::{Envelope, Fit};
use step::{Held, StepDetector, Thresholds, Verdict};

/// µs in one hour: the device timestamp runs from 0 to this minus one.
pub const HOUR_US: u32 = 3_600_000_000;
/// ns in one hour.
pub const HOUR_NS: i64 = 3_600_000_000_000;

/// Tuning of the [`ClockMapper`]. The defaults suit a Velodyne on a local
/// Ethernet link (about 750 packets/s, latency of a millisecond or so).
#[derive(Clone, Debug, PartialEq)]
pub struct ClockConfig {
    /// Device time covered by the envelope window, ns. Longer averages the
    /// latency out better; shorter follows drift changes faster.
    pub window_ns: u64,
    /// Decimation bucket, ns: each keeps its lowest packet.
    pub bucket_ns: u64,
    /// Window span after which the estimate counts as settled, ns.
    pub settle_ns: u64,
    /// Window span below which drift is not fitted (slope zero), ns.
    pub min_slope_span_ns: u64,
    /// A packet arriving this much earlier than predicted is held back
    /// from the estimator until no step is confirmed, ns (raised to 4× the
    /// uncertainty).
    pub hold_ns: u64,
    /// A packet arriving this much earlier than predicted cannot be
    /// latency: it counts towards a jump, ns (raised to 8× the uncertainty).
    pub early_step_ns: u64,
    /// Until the estimate is settled (after start and after a reset), the
    /// early threshold is at least this, ns: the short window may hold only
    /// packets a host stall delayed, so a packet that beats it by less is
    /// more likely the first on-time one than a step, and is fed.
    pub settling_early_ns: u64,
    /// A packet whose device time is more than this behind the newest one
    /// fed is a regression rather than reordering, ns.
    pub reorder_ns: u64,
    /// A packet arriving this much later than predicted is late: every
    /// packet late for `stall_ns` means the device clock stepped back, ns
    /// (raised to 8× the uncertainty).
    pub shift_ns: u64,
    /// Longest host stall tolerated, ns of device time: lateness that ends
    /// (a packet comes back near the envelope) within this, or that is
    /// still falling as a burst catching up falls, is latency.
    pub stall_ns: u64,
    /// Device time within which `confirm_packets` early packets confirm a
    /// jump, and for which slightly early packets are held, ns.
    pub confirm_ns: u64,
    /// Early packets within `confirm_ns`, or consecutive regressed late
    /// packets, that confirm a jump.
    pub confirm_packets: u32,
    /// Fastest rate at which a downward correction is slewed in, ppm.
    pub max_slew_ppm: f64,
    /// The same while the estimate is not settled, ppm (below 10⁶, so the
    /// mapping still advances). Faster: the first window is short and its
    /// first packets may have come late. Corrections larger than
    /// `settling_early_ns` are stepped then (see the module docs).
    pub settling_slew_ppm: f64,
    /// Largest drift the fit may find, ppm: a line steeper than this (a
    /// window holding a burst that caught up after a stall slopes at
    /// nearly −10⁶ ppm) is clamped to this slope.
    pub max_drift_ppm: f64,
    /// Mean latency assumed until the window can measure it, ns.
    pub latency_prior_ns: u64,
    /// Drift assumed while the window is too short to fit it, ppm.
    pub drift_prior_ppm: f64,
    /// Drift change assumed when extrapolating past the newest packet, ppm.
    pub holdover_ppm: f64,
    /// Resolution of the device timestamp, ns.
    pub resolution_ns: u64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            window_ns: 4_000_000_000,
            bucket_ns: 20_000_000,
            settle_ns: 2_000_000_000,
            min_slope_span_ns: 500_000_000,
            hold_ns: 30_000,
            early_step_ns: 300_000,
            settling_early_ns: 20_000_000,
            reorder_ns: 30_000_000,
            shift_ns: 300_000,
            stall_ns: 1_000_000_000,
            confirm_ns: 500_000_000,
            confirm_packets: 8,
            max_slew_ppm: 10_000.0,
            settling_slew_ppm: 500_000.0,
            max_drift_ppm: 1_000.0,
            latency_prior_ns: 1_000_000,
            drift_prior_ppm: 100.0,
            holdover_ppm: 5.0,
            resolution_ns: 1_000,
        }
    }
}

/// How far the mapper trusts its estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ClockState {
    /// First estimate, window not yet `settle_ns` long.
    Settling,
    /// Window long enough: offset and drift fitted.
    Locked,
    /// Re-settling after a reset, window not yet `settle_ns` long.
    Reset,
}

/// What revealed a clock step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ResetReason {
    /// Several packets far earlier than predicted (reboot, step forward),
    /// or a run of packets whose device time went back past the newest
    /// one (reboot, step back).
    Jump,
    /// All packets later than predicted for `stall_ns` (device clock
    /// stepped back by less than the reordering allowance shows).
    Shift,
}

/// A reset of the estimator, reported on the packet that confirmed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResetEvent {
    /// What revealed it.
    pub reason: ResetReason,
    /// Median prediction error of the packets after the step, ns: positive
    /// when packets arrived later than predicted (device clock went back).
    pub step_ns: i64,
    /// Unwrapped device time of the confirming packet, ns (new epoch).
    pub device_ns: i64,
    /// The epoch that starts here.
    pub epoch: u32,
}

/// The mapper's answer for one packet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mapping {
    /// The packet's device time unwrapped across hours, ns, on this
    /// epoch's device timeline: add a firing's offset and pass it to
    /// [`ClockMapper::map_ns`] to map the firing.
    pub device_ns: i64,
    /// The packet stamp on the host clock.
    pub mono_ns: MonoNs,
    /// Uncertainty of `mono_ns`, ns (see [`ClockMapper::uncertainty_ns`]).
    pub uncertainty_ns: u64,
    /// The mapper's state after this packet.
    pub state: ClockState,
    /// Count of resets so far; device times are comparable within one epoch.
    pub epoch: u32,
    /// Set on the packet that confirmed a reset.
    pub reset: Option<ResetEvent>,
}

/// Bad input to the mapper.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum ClockError {
    /// Timestamp not below one hour.
    #[error("device timestamp {toh_us} µs past the hour is not below one hour ({HOUR_US} µs)")]
    TimestampOutOfRange {
        /// The timestamp given.
        toh_us: u32,
    },
}

/// A downward correction being slewed in: `c0` ns at `t_start`, shrinking
/// at `rate` ns per device ns.
#[derive(Clone, Copy, Debug)]
struct Slew {
    t_start: i64,
    c0: f64,
    rate: f64,
}

impl Slew {
    fn at(&self, t: i64) -> f64 {
        let elapsed = t.saturating_sub(self.t_start).max(0) as f64;
        (self.c0 - self.rate * elapsed).max(0.0)
    }
}

/// Device clock → host `CLOCK_MONOTONIC` estimator (see the module docs).
#[derive(Clone, Debug)]
pub struct ClockMapper {
    config: ClockConfig,
    envelope: Envelope,
    detector: StepDetector,
    fit: Option<Fit>,
    slew: Option<Slew>,
    newest_t: Option<i64>,
    epoch: u32,
}

impl ClockMapper {
    /// A mapper with no estimate yet.
    pub fn new(config: ClockConfig) -> Self {
        let envelope = Envelope::new(ns_i64(config.bucket_ns), ns_i64(config.window_ns));
        Self {
            config,
            envelope,
            detector: StepDetector::default(),
            fit: None,
            slew: None,
            newest_t: None,
            epoch: 0,
        }
    }

    /// Takes one data packet: its device stamp (µs past the hour) and its
    /// host arrival time. Returns the stamp mapped with the updated estimate.
    pub fn observe(
        &mut self,
        device_toh_us: u32,
        arrival_ns: MonoNs,
    ) -> Result<Mapping, ClockError> {
        if device_toh_us >= HOUR_US {
            return Err(ClockError::TimestampOutOfRange {
                toh_us: device_toh_us,
            });
        }
        let arrival = i64::try_from(arrival_ns).unwrap_or(i64::MAX);
        let t = self.unwrap_observed(i64::from(device_toh_us) * 1000, arrival);
        let d = arrival.saturating_sub(t);
        let mut reset = None;
        match self.fit {
            None => self.feed(t, d),
            Some(fit) => {
                let e = d as f64 - fit.line.offset_at(t);
                let thresholds = self.thresholds(t);
                let reorder = ns_i64(self.config.reorder_ns);
                let regressed = self
                    .newest_t
                    .is_some_and(|newest| t < newest.saturating_sub(reorder));
                match self
                    .detector
                    .check(Held { t, d, e }, regressed, &thresholds)
                {
                    Verdict::Feed => self.feed(t, d),
                    Verdict::Withhold => {}
                    verdict @ (Verdict::Jump | Verdict::Shift) => {
                        reset = Some(self.reset(verdict, t, &thresholds));
                    }
                }
                if reset.is_none() {
                    for held in self.detector.release(t, thresholds.confirm_ns) {
                        self.feed(held.t, held.d);
                    }
                }
            }
        }
        Ok(Mapping {
            device_ns: t,
            mono_ns: self.map_ns(t).unwrap_or(arrival_ns),
            uncertainty_ns: self.uncertainty_ns(t),
            state: self.state(),
            epoch: self.epoch,
            reset,
        })
    }

    /// Maps an unwrapped device time of the current epoch (ns, as in
    /// [`Mapping::device_ns`], fractions of a µs allowed) to the host clock.
    /// `None` before the first packet.
    pub fn map_ns(&self, device_ns: i64) -> Option<MonoNs> {
        let fit = self.fit?;
        let line = fit.line;
        let fraction = line.slope * device_ns.saturating_sub(line.t_ref) as f64
            + self.slew.map_or(0.0, |s| s.at(device_ns));
        let host = device_ns
            .saturating_add(line.d_ref)
            .saturating_add(fraction.round() as i64);
        Some(u64::try_from(host).unwrap_or(0))
    }

    /// Maps a device time in ns past the top of the hour (a packet stamp
    /// plus a firing offset; values past one hour are allowed and wrap)
    /// taken as the instance nearest the newest packet. `None` before the
    /// first packet.
    pub fn map_toh_ns(&self, toh_ns: u64) -> Option<MonoNs> {
        let reference = self.newest_t?;
        let toh = (toh_ns % HOUR_NS as u64) as i64;
        self.map_ns(nearest_instance(toh, reference))
    }

    /// Maps a device stamp in µs past the top of the hour, taken as the
    /// instance nearest the newest packet.
    pub fn map_toh_us(&self, toh_us: u32) -> Option<MonoNs> {
        self.map_toh_ns(u64::from(toh_us) * 1000)
    }

    /// Uncertainty of the mapping at `device_ns`, ns: timestamp resolution,
    /// the envelope's own error (mean latency over the packets in the
    /// window, levered by the distance from the window's centre for the
    /// drift estimate), the drift prior while drift is unfitted, holdover
    /// past the newest packet, a correction still being slewed in, and the
    /// size of a step under suspicion. `u64::MAX` before the first packet.
    pub fn uncertainty_ns(&self, device_ns: i64) -> u64 {
        let thresholds = self.thresholds(device_ns);
        let suspicion = self.detector.suspicion_ns(&thresholds);
        let slewing = self.slew.map_or(0.0, |s| s.at(device_ns));
        let total = self.base_uncertainty(device_ns) + slewing + suspicion;
        if total.is_finite() {
            total.ceil() as u64
        } else {
            u64::MAX
        }
    }

    /// The mapper's state.
    pub fn state(&self) -> ClockState {
        let settled = self.fit.is_some_and(|fit| {
            fit.slope_fitted
                && fit.span_ns.saturating_add(ns_i64(self.config.bucket_ns))
                    >= ns_i64(self.config.settle_ns)
        });
        match (settled, self.epoch) {
            (true, _) => ClockState::Locked,
            (false, 0) => ClockState::Settling,
            (false, _) => ClockState::Reset,
        }
    }

    /// Resets so far (the current epoch number).
    pub fn resets(&self) -> u32 {
        self.epoch
    }

    /// Fitted drift of the device clock against the host, ppm (positive:
    /// the device clock runs fast). `None` while drift is not fitted.
    pub fn device_drift_ppm(&self) -> Option<f64> {
        self.fit
            .filter(|fit| fit.slope_fitted)
            .map(|fit| -fit.line.slope * 1e6)
    }

    /// The configuration in use.
    pub fn config(&self) -> &ClockConfig {
        &self.config
    }

    /// Unwraps a stamp to the hour instance nearest the device time the
    /// arrival predicts (or the newest packet before there is an estimate),
    /// which keeps packets reordered across the rollover on the right side.
    fn unwrap_observed(&self, toh_ns: i64, arrival: i64) -> i64 {
        let reference = match (self.fit, self.newest_t) {
            (Some(fit), Some(newest)) => arrival.saturating_sub(fit.line.offset_at(newest) as i64),
            (_, Some(newest)) => newest,
            _ => return toh_ns,
        };
        nearest_instance(toh_ns, reference)
    }

    fn feed(&mut self, t: i64, d: i64) {
        let changed = self.envelope.insert(t, d);
        self.newest_t = Some(self.newest_t.map_or(t, |n| n.max(t)));
        if changed || self.fit.is_none() {
            self.refit();
        }
    }

    fn refit(&mut self) {
        let Some(new_fit) = self.envelope.fit(
            ns_i64(self.config.min_slope_span_ns),
            self.config.max_drift_ppm * 1e-6,
        ) else {
            return;
        };
        let settled = self.state() == ClockState::Locked;
        let slew_ppm = if settled {
            self.config.max_slew_ppm
        } else {
            self.config.settling_slew_ppm
        };
        if let (Some(old_fit), Some(join)) = (self.fit, self.newest_t) {
            let old = old_fit.line.offset_at(join) + self.slew.map_or(0.0, |s| s.at(join));
            let drop = old - new_fit.line.offset_at(join);
            // Not settled and far off: the window began with packets a
            // host stall delayed. Slewing that out at any rate that keeps
            // the mapping advancing would leave every stamp off by about
            // as much for as long; step it (see the module docs).
            let step = !settled && drop > self.config.settling_early_ns as f64;
            self.slew = (drop > 0.0 && !step).then_some(Slew {
                t_start: join,
                c0: drop,
                rate: slew_ppm * 1e-6,
            });
        }
        self.fit = Some(new_fit);
    }

    fn reset(&mut self, verdict: Verdict, t: i64, thresholds: &Thresholds) -> ResetEvent {
        let seed = self.detector.take_seed(verdict, thresholds);
        let mut errors: Vec<f64> = seed.iter().map(|h| h.e).collect();
        errors.sort_by(f64::total_cmp);
        let step_ns = errors.get(errors.len() / 2).copied().unwrap_or(0.0) as i64;
        self.envelope.clear();
        self.fit = None;
        self.slew = None;
        self.newest_t = None;
        self.epoch = self.epoch.saturating_add(1);
        for held in &seed {
            self.envelope.insert(held.t, held.d);
            self.newest_t = Some(self.newest_t.map_or(held.t, |n| n.max(held.t)));
        }
        self.refit();
        let reason = match verdict {
            Verdict::Shift => ResetReason::Shift,
            _ => ResetReason::Jump,
        };
        tracing::warn!(
            ?reason,
            step_ns,
            epoch = self.epoch,
            "velodyne clock step: estimator reset"
        );
        ResetEvent {
            reason,
            step_ns,
            device_ns: t,
            epoch: self.epoch,
        }
    }

    fn thresholds(&self, t: i64) -> Thresholds {
        let c = &self.config;
        let base = self.base_uncertainty(t);
        let scaled = 8.0 * base;
        let mut early_ns = (c.early_step_ns as f64).max(scaled);
        let mut hold_ns = (c.hold_ns as f64).max(4.0 * base);
        if self.state() != ClockState::Locked {
            // Not settled: the window may be all delayed packets (see
            // `settling_early_ns`); the first on-time ones lower it at once.
            early_ns = early_ns.max(c.settling_early_ns as f64);
            hold_ns = hold_ns.max(c.settling_early_ns as f64);
        }
        Thresholds {
            hold_ns,
            early_ns,
            shift_ns: (c.shift_ns as f64).max(scaled),
            confirm_ns: ns_i64(c.confirm_ns),
            confirm_packets: c.confirm_packets.max(1) as usize,
            stall_ns: ns_i64(c.stall_ns),
        }
    }

    fn base_uncertainty(&self, t: i64) -> f64 {
        let Some(fit) = self.fit else {
            return f64::INFINITY;
        };
        let c = &self.config;
        let mean_latency = if fit.buckets >= 5 {
            fit.median_residual_ns * (fit.packets as f64 / fit.buckets as f64) / LN_2
        } else {
            c.latency_prior_ns as f64
        };
        // The lowest of n exponential latencies exceeds 5·mean/n with
        // probability e⁻⁵; either half of the window carries the line.
        let envelope = 10.0 * mean_latency / fit.packets.max(1) as f64;
        let lever_span = fit.span_ns.max(ns_i64(c.min_slope_span_ns)).max(1) as f64;
        let lever = 1.0 + 2.0 * (t.saturating_sub(fit.t_mean)).unsigned_abs() as f64 / lever_span;
        let drift = if fit.slope_fitted {
            0.0
        } else {
            c.drift_prior_ppm * 1e-6 * (t.saturating_sub(fit.line.t_ref)).unsigned_abs() as f64
        };
        let holdover = self.newest_t.map_or(0.0, |newest| {
            c.holdover_ppm * 1e-6 * t.saturating_sub(newest).max(0) as f64
        });
        c.resolution_ns as f64 + envelope * lever + drift + holdover
    }
}

/// The instance `toh + k·hour` nearest `reference`.
fn nearest_instance(toh_ns: i64, reference: i64) -> i64 {
    let k = (i128::from(reference) - i128::from(toh_ns) + i128::from(HOUR_NS / 2))
        .div_euclid(i128::from(HOUR_NS));
    let t = i128::from(toh_ns) + k * i128::from(HOUR_NS);
    t.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

fn ns_i64(ns: u64) -> i64 {
    i64::try_from(ns).unwrap_or(i64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_instance_picks_the_closest_hour() {
        let h = HOUR_NS;
        assert_eq!(nearest_instance(5, 0), 5);
        assert_eq!(nearest_instance(h - 5, 10), -5);
        assert_eq!(nearest_instance(5, h - 10), h + 5);
        assert_eq!(nearest_instance(h - 1_000, 7 * h + 3), 7 * h - 1_000);
    }

    #[test]
    fn out_of_range_timestamp_is_an_error() {
        let mut mapper = ClockMapper::new(ClockConfig::default());
        assert_eq!(
            mapper.observe(HOUR_US, 1_000),
            Err(ClockError::TimestampOutOfRange { toh_us: HOUR_US })
        );
        assert_eq!(mapper.map_ns(0), None);
    }
}
