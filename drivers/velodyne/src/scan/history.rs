//! Rolling history of the last revolution and a half of points, each with
//! its position on the unwrapped sweep axis, so that a sector's sweep can be
//! cut out whatever the scan cut, without keeping whole scans around.
//!
//! Entries are ordered by stretch (a run of device time between resets,
//! see [`super::continuity`]), then by firing time. Ordering by time alone
//! breaks when device time steps back (a sensor reboot, a looped or
//! concatenated recording): every point of the new stretch would be
//! inserted one by one in front of the old one (quadratic), and the old
//! stretch, being newer in time but older on the sweep axis, would never
//! reach the front to be evicted (unbounded). Since the sweep axis keeps
//! increasing across stretches, this order keeps `u` monotonic up to the
//! per-laser stray, so eviction from the front bounds the history whatever
//! the timestamps do.

use std::collections::VecDeque;

use crate::point::Point;

/// A point and where the sweep was when it was fired.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    pub point: Point,
    /// The stretch the point was fired in.
    stretch: u64,
    /// Unwrapped sweep position, degrees (see [`super::azimuth`]).
    pub u: f64,
}

/// Points ordered by stretch, then `time_ns`; `u` follows that order except
/// for the few degrees of per-laser rotational correction.
#[derive(Debug, Default)]
pub(crate) struct History {
    entries: VecDeque<Entry>,
    /// The current stretch.
    stretch: u64,
    /// Scratch for the entries a late run goes in front of.
    moved: Vec<Entry>,
}

/// How far outside an interval `u` may stray from time order: above any
/// laser's rotational correction.
const STRAY_DEG: f64 = 30.0;

impl History {
    /// The oldest position held.
    pub fn front_u(&self) -> Option<f64> {
        self.entries.front().map(|e| e.u)
    }

    /// Points held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Start a new stretch: what comes next goes after everything held,
    /// whatever its time.
    pub fn start_stretch(&mut self) {
        self.stretch += 1;
    }

    /// Add a run of points (time-ordered) with their positions, keeping the
    /// current stretch ordered by time. A run older than the newest entry (a
    /// reordered packet) goes where it belongs in one move of the entries
    /// after it (a few packets' worth: the reorder window), never
    /// point by point.
    pub fn insert_run(&mut self, points: &[Point], us: &[f64]) {
        let Some(first) = points.first() else {
            return;
        };
        let key = (self.stretch, first.time_ns);
        let newest = self.entries.back().map(|e| (e.stretch, e.point.time_ns));
        let at = match newest {
            Some(newest) if key < newest => self
                .entries
                .partition_point(|e| (e.stretch, e.point.time_ns) <= key),
            _ => self.entries.len(),
        };
        let stretch = self.stretch;
        // The entries after `at` step aside and come back after the run:
        // the cost is the run plus what is newer than it.
        self.moved.clear();
        self.moved.extend(self.entries.drain(at..));
        self.entries
            .extend(points.iter().zip(us).map(|(p, &u)| Entry {
                point: *p,
                stretch,
                u,
            }));
        self.entries.extend(self.moved.drain(..));
    }

    /// Drop everything swept before `u_min`.
    pub fn evict_before(&mut self, u_min: f64) {
        while self.entries.front().is_some_and(|e| e.u < u_min) {
            self.entries.pop_front();
        }
    }

    /// Call `f` on each entry with `u` in `[u_lo, u_hi)`, in time order,
    /// looking only at the recent end of the history.
    pub fn for_each_in(&self, u_lo: f64, u_hi: f64, mut f: impl FnMut(&Point)) {
        // Walk back from the newest entry to the first one clearly before
        // the interval, then forward through the candidates.
        let mut start = self.entries.len();
        while start > 0 && self.entries[start - 1].u >= u_lo - STRAY_DEG {
            start -= 1;
        }
        for e in self.entries.range(start..) {
            if e.u >= u_lo && e.u < u_hi {
                f(&e.point);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(t: u64) -> Point {
        Point {
            time_ns: t,
            ..Point::default()
        }
    }

    #[test]
    fn late_run_is_inserted_in_time_order() {
        let mut h = History::default();
        h.insert_run(&[pt(1), pt(2)], &[1.0, 2.0]);
        h.insert_run(&[pt(5), pt(6)], &[5.0, 6.0]);
        h.insert_run(&[pt(3), pt(4)], &[3.0, 4.0]);
        let mut seen = Vec::new();
        h.for_each_in(0.0, 100.0, |p| seen.push(p.time_ns));
        assert_eq!(seen, [1, 2, 3, 4, 5, 6]);
        h.evict_before(3.0);
        assert_eq!(h.front_u(), Some(3.0));
        let mut seen = Vec::new();
        h.for_each_in(4.0, 6.0, |p| seen.push(p.time_ns));
        assert_eq!(seen, [4, 5]);
    }

    #[test]
    fn a_stretch_after_a_step_back_goes_after_the_old_one_and_evicts_it() {
        let mut h = History::default();
        h.insert_run(&[pt(100), pt(101)], &[1.0, 2.0]);
        // Device time went back; the sweep axis went on.
        h.start_stretch();
        h.insert_run(&[pt(10), pt(11)], &[400.0, 401.0]);
        // A late packet of the new stretch lands inside it, not before the
        // old stretch.
        h.insert_run(&[pt(5)], &[399.0]);
        let mut seen = Vec::new();
        h.for_each_in(0.0, 1000.0, |p| seen.push(p.time_ns));
        assert_eq!(seen, [100, 101, 5, 10, 11]);
        h.evict_before(390.0);
        assert_eq!(h.len(), 3);
        assert_eq!(h.front_u(), Some(399.0));
    }
}
