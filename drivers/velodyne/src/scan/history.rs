//! Rolling history of the last revolution and a half of points, each with
//! its position on the unwrapped sweep axis, so that a sector's sweep can be
//! cut out whatever the scan cut, without keeping whole scans around.

use std::collections::VecDeque;

use crate::point::Point;

/// A point and where the sweep was when it was fired.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    pub point: Point,
    /// Unwrapped sweep position, degrees (see [`super::azimuth`]).
    pub u: f64,
}

/// Points ordered by `time_ns`; `u` follows time except for the few degrees
/// of per-laser rotational correction.
#[derive(Debug, Default)]
pub(crate) struct History {
    entries: VecDeque<Entry>,
}

/// How far outside an interval `u` may stray from time order: above any
/// laser's rotational correction.
const STRAY_DEG: f64 = 30.0;

impl History {
    /// The oldest position held.
    pub fn front_u(&self) -> Option<f64> {
        self.entries.front().map(|e| e.u)
    }

    /// Add a run of points (time-ordered) with their positions, keeping the
    /// whole history ordered by time. A run older than the newest entry (a
    /// reordered packet) is inserted where it belongs.
    pub fn insert_run(&mut self, points: &[Point], us: &[f64]) {
        let Some(first) = points.first() else {
            return;
        };
        let newest = self.entries.back().map_or(0, |e| e.point.time_ns);
        let at = if first.time_ns >= newest {
            self.entries.len()
        } else {
            self.entries
                .partition_point(|e| e.point.time_ns <= first.time_ns)
        };
        let run = points.iter().zip(us).map(|(p, &u)| Entry { point: *p, u });
        if at == self.entries.len() {
            self.entries.extend(run);
        } else {
            for (i, e) in run.enumerate() {
                self.entries.insert(at + i, e);
            }
        }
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
}
