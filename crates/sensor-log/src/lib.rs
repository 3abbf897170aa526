//! What an operator should read about a sensor that comes and goes.
//!
//! A retry loop (a camera reopened with backoff, a LiDAR socket that keeps
//! failing) sees the same fault many times a second. Logging each one
//! buried the line that mattered: six unplugged cameras logged "device
//! gone" 42 times in 8 s. [`SensorLog`] is fed every observation with the
//! time and answers with the one [`Line`] to log, or nothing:
//!
//! - each change of [`Condition`] once (gone, back, degraded, recovered),
//!   with the number of retries (failed observations) since the last line;
//! - while the sensor stays gone or degraded, one reminder per
//!   [`REMINDER_INTERVAL`], never one per retry.
//!
//! Sans-IO: no clock, no logger; the caller passes `now` (any monotonic
//! time, as a [`Duration`] since its own epoch) and writes the line.
#![warn(missing_docs)]

use std::fmt;
use std::time::Duration;

/// How often a sensor that stays down is mentioned again: often enough
/// that the last minute of a log shows it, rarely enough that a night of
/// an unplugged camera is 60 lines an hour, not thousands.
pub const REMINDER_INTERVAL: Duration = Duration::from_secs(60);

/// What one observation of the sensor says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Condition {
    /// It delivers.
    Up,
    /// It is there but misbehaves (receive errors, rejected frames).
    Degraded,
    /// It is not there (unplugged, open fails, nothing arrives).
    Gone,
}

/// What a line says happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    /// First observation, and the sensor delivers.
    Up,
    /// It went (or started) missing.
    Gone,
    /// It went from gone or degraded back to delivering.
    Back,
    /// It started misbehaving.
    Degraded,
    /// It stays gone or degraded: the periodic reminder.
    Still,
}

/// One line to log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Line {
    /// What happened.
    pub change: Change,
    /// The condition the sensor is in now.
    pub now: Condition,
    /// Failed observations (retries) since the previous line.
    pub retries: u64,
    /// How long the sensor had been in its previous condition (for
    /// `Back`) or has been in the current one (for `Still`); zero else.
    pub lasted: Duration,
    /// The latest fault, for lines about a sensor that is not up.
    pub reason: Option<String>,
}

impl Line {
    /// Whether this line is a warning (the sensor is not up) rather than
    /// information.
    pub fn is_warning(&self) -> bool {
        self.now != Condition::Up
    }
}

impl fmt::Display for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.lasted.as_secs_f64();
        match (self.change, self.now) {
            (Change::Up, _) => write!(f, "up")?,
            (Change::Gone, _) => write!(f, "gone")?,
            (Change::Degraded, _) => write!(f, "degraded")?,
            (Change::Back, _) => write!(f, "back after {s:.1}s")?,
            (Change::Still, Condition::Gone) => write!(f, "still gone after {s:.0}s")?,
            (Change::Still, _) => write!(f, "still degraded after {s:.0}s")?,
        }
        if self.retries > 0 {
            let plural = if self.retries == 1 { "y" } else { "ies" };
            write!(f, " ({} retr{plural} since the last line)", self.retries)?;
        }
        if let Some(r) = &self.reason {
            write!(f, ": {r}")?;
        }
        Ok(())
    }
}

/// One sensor's log decisions.
#[derive(Clone, Debug)]
pub struct SensorLog {
    reminder: Duration,
    /// Condition and when it began; `None` before the first observation.
    state: Option<(Condition, Duration)>,
    /// When the last line was said.
    last_line: Duration,
    /// Failed observations since the last line.
    retries: u64,
}

impl Default for SensorLog {
    fn default() -> Self {
        Self::new(REMINDER_INTERVAL)
    }
}

impl SensorLog {
    /// Reminding every `reminder` while the sensor stays down.
    pub fn new(reminder: Duration) -> SensorLog {
        SensorLog {
            reminder,
            state: None,
            last_line: Duration::ZERO,
            retries: 0,
        }
    }

    /// The sensor's condition as last observed.
    pub fn condition(&self) -> Option<Condition> {
        self.state.map(|(c, _)| c)
    }

    /// The sensor was seen `cond` at `now` (`reason`: why, when not up);
    /// returns the line to log, if any.
    pub fn observe(&mut self, cond: Condition, reason: &str, now: Duration) -> Option<Line> {
        let reason = (cond != Condition::Up).then(|| reason.to_string());
        let previous = self.state;
        let change = match previous {
            None => match cond {
                Condition::Up => Change::Up,
                Condition::Gone => Change::Gone,
                Condition::Degraded => Change::Degraded,
            },
            Some((was, _)) if was == cond => {
                if cond == Condition::Up {
                    return None;
                }
                self.retries += 1;
                if now.saturating_sub(self.last_line) < self.reminder {
                    return None;
                }
                Change::Still
            }
            Some((_, _)) => match cond {
                Condition::Up => Change::Back,
                Condition::Gone => Change::Gone,
                Condition::Degraded => Change::Degraded,
            },
        };
        let lasted = match (change, previous) {
            (Change::Back | Change::Still, Some((_, since))) => now.saturating_sub(since),
            _ => Duration::ZERO,
        };
        if change != Change::Still {
            self.state = Some((cond, now));
        }
        let line = Line {
            change,
            now: cond,
            retries: std::mem::take(&mut self.retries),
            lasted,
            reason,
        };
        self.last_line = now;
        Some(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }

    /// The camera task's retry times with its default backoff (100 ms
    /// doubling to 5 s), as seen by a camera unplugged for `secs`.
    fn backoff_retries(secs: f64) -> Vec<f64> {
        let (mut t, mut d, mut out) = (0.0, 0.1, Vec::new());
        while t <= secs {
            out.push(t);
            t += d;
            d = f64::min(d * 2.0, 5.0);
        }
        out
    }

    #[test]
    fn a_camera_gone_for_ten_seconds_is_one_line_not_one_per_retry() {
        let mut log = SensorLog::default();
        let times = backoff_retries(10.0);
        assert!(times.len() >= 7, "{times:?}");
        let lines: Vec<Line> = times
            .iter()
            .filter_map(|&t| log.observe(Condition::Gone, "device gone", s(t)))
            .collect();
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert_eq!(lines[0].change, Change::Gone);
        assert_eq!(lines[0].to_string(), "gone: device gone");
    }

    #[test]
    fn one_reminder_per_minute_with_the_retries_since_the_last_line() {
        let mut log = SensorLog::default();
        let mut lines = Vec::new();
        // A retry every 5 s (the backoff's cap) for 10 minutes.
        for i in 0..=120 {
            let t = s(f64::from(i) * 5.0);
            if let Some(l) = log.observe(Condition::Gone, "ENOENT", t) {
                lines.push((t, l));
            }
        }
        assert_eq!(lines.len(), 11, "gone + 10 reminders: {lines:?}");
        for (i, (t, l)) in lines.iter().enumerate().skip(1) {
            assert_eq!(*t, s(60.0 * i as f64));
            assert_eq!(l.change, Change::Still);
            assert_eq!(l.retries, 12, "60 s / 5 s since the last line");
            assert_eq!(l.lasted, *t);
            assert!(l.is_warning());
        }
        assert_eq!(
            lines[1].1.to_string(),
            "still gone after 60s (12 retries since the last line): ENOENT"
        );
    }

    #[test]
    fn back_says_how_long_it_was_gone_and_how_many_retries_it_took() {
        let mut log = SensorLog::default();
        assert_eq!(
            log.observe(Condition::Up, "", s(0.0)).map(|l| l.change),
            Some(Change::Up)
        );
        assert_eq!(log.observe(Condition::Up, "", s(0.5)), None);
        let gone = log.observe(Condition::Gone, "ENODEV", s(1.0)).unwrap();
        assert_eq!((gone.change, gone.retries), (Change::Gone, 0));
        assert!(gone.is_warning());
        for t in [1.1, 1.3, 1.7] {
            assert_eq!(log.observe(Condition::Gone, "ENOENT", s(t)), None);
        }
        let back = log.observe(Condition::Up, "", s(2.5)).unwrap();
        assert_eq!(back.change, Change::Back);
        assert_eq!(back.retries, 3);
        assert_eq!(back.lasted, s(1.5));
        assert!(!back.is_warning());
        assert_eq!(back.reason, None);
        assert_eq!(
            back.to_string(),
            "back after 1.5s (3 retries since the last line)"
        );
        // A second unplug is a new change, logged at once.
        let again = log.observe(Condition::Gone, "ENODEV", s(2.6)).unwrap();
        assert_eq!((again.change, again.retries), (Change::Gone, 0));
    }

    #[test]
    fn degraded_and_recovered_are_changes_too() {
        let mut log = SensorLog::new(s(10.0));
        assert!(log.observe(Condition::Up, "", s(0.0)).is_some());
        let d = log
            .observe(Condition::Degraded, "recv: EIO", s(1.0))
            .unwrap();
        assert_eq!(d.to_string(), "degraded: recv: EIO");
        assert_eq!(log.observe(Condition::Degraded, "recv: EIO", s(2.0)), None);
        let still = log
            .observe(Condition::Degraded, "recv: EIO", s(11.0))
            .unwrap();
        assert_eq!(
            still.to_string(),
            "still degraded after 10s (2 retries since the last line): recv: EIO"
        );
        // Degraded to gone is a change, not a reminder.
        let g = log.observe(Condition::Gone, "ENODEV", s(12.0)).unwrap();
        assert_eq!((g.change, g.retries), (Change::Gone, 0));
        let r = log.observe(Condition::Up, "", s(13.0)).unwrap();
        assert_eq!((r.change, r.lasted), (Change::Back, s(1.0)));
        assert_eq!(log.condition(), Some(Condition::Up));
    }

    #[test]
    fn a_sensor_gone_from_the_start_is_reminded_from_its_first_line() {
        let mut log = SensorLog::new(s(60.0));
        // Daemons start with monotonic clocks far from zero.
        let t0 = 86_400.0;
        assert!(log.observe(Condition::Gone, "x", s(t0)).is_some());
        assert_eq!(log.observe(Condition::Gone, "x", s(t0 + 59.9)), None);
        assert!(log.observe(Condition::Gone, "x", s(t0 + 60.0)).is_some());
    }
}
