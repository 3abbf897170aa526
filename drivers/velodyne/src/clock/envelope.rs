//! Lower envelope of (arrival − device time) over a sliding window, and the
//! line fitted under it.
//!
//! Latency only ever adds to arrival time, so the packets that crossed the
//! network fastest lie lowest; the line under all of them, touching the
//! lowest, is the offset plus drift with no latency in it. Among the lines
//! below every sample we take the one highest at the samples' mean time
//! (the linear program of Moon, Skelly and Towsley for clock-skew removal):
//! it is the edge of the lower convex hull that spans the mean time.
//!
//! Samples are decimated into fixed device-time buckets keeping each
//! bucket's minimum: the minima are the only samples that can touch the
//! hull, and they bound the hull's cost at a few hundred points.

use std::collections::VecDeque;

/// A line `d(t) = d_ref + slope · (t − t_ref)` in device ns → (arrival − device) ns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Line {
    /// Device time of the reference point, ns.
    pub t_ref: i64,
    /// Offset at `t_ref`, ns (exact: taken from a sample).
    pub d_ref: i64,
    /// d(offset)/d(device time): minus the device clock's rate error.
    pub slope: f64,
}

impl Line {
    /// Offset at device time `t`, ns, without rounding.
    pub fn offset_at(&self, t: i64) -> f64 {
        self.d_ref as f64 + self.slope * (t.saturating_sub(self.t_ref)) as f64
    }
}

/// One bucket of the window: its lowest sample and how many fell in it.
#[derive(Clone, Copy, Debug)]
struct Bucket {
    index: i64,
    t: i64,
    d: i64,
    count: u32,
}

/// The line under the window and what the window says about its quality.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fit {
    pub line: Line,
    /// Whether the slope was fitted (else it is zero: window too short).
    pub slope_fitted: bool,
    /// Mean device time of the bucket minima: where the line is best.
    pub t_mean: i64,
    /// Device time from the oldest to the newest bucket minimum.
    pub span_ns: i64,
    /// Packets in the window.
    pub packets: u64,
    /// Buckets in the window.
    pub buckets: usize,
    /// Median height of bucket minima above the line, ns: how far above
    /// the envelope a bucket's best packet typically lies.
    pub median_residual_ns: f64,
}

/// Sliding window of bucket minima.
#[derive(Clone, Debug)]
pub(crate) struct Envelope {
    bucket_ns: i64,
    window_buckets: i64,
    buckets: VecDeque<Bucket>,
}

impl Envelope {
    pub fn new(bucket_ns: i64, window_ns: i64) -> Self {
        let bucket_ns = bucket_ns.max(1);
        Self {
            bucket_ns,
            window_buckets: (window_ns / bucket_ns).max(2),
            buckets: VecDeque::new(),
        }
    }

    pub fn clear(&mut self) {
        self.buckets.clear();
    }

    /// Adds a sample; returns whether the window's minima changed (a refit is due).
    pub fn insert(&mut self, t: i64, d: i64) -> bool {
        let index = t.div_euclid(self.bucket_ns);
        let newest = match self.buckets.back() {
            Some(back) => back.index,
            None => {
                self.buckets.push_back(Bucket {
                    index,
                    t,
                    d,
                    count: 1,
                });
                return true;
            }
        };
        if index > newest {
            self.buckets.push_back(Bucket {
                index,
                t,
                d,
                count: 1,
            });
            let oldest_kept = index - self.window_buckets + 1;
            while self.buckets.front().is_some_and(|b| b.index < oldest_kept) {
                self.buckets.pop_front();
            }
            return true;
        }
        if index <= newest - self.window_buckets {
            // Older than the window: a late, reordered packet we can no longer use.
            return false;
        }
        // A reordered packet: find its bucket (usually the last or the one before).
        let position = self.buckets.iter().rposition(|b| b.index <= index);
        match position {
            Some(i) if self.buckets[i].index == index => {
                let bucket = &mut self.buckets[i];
                bucket.count = bucket.count.saturating_add(1);
                if d < bucket.d {
                    bucket.d = d;
                    bucket.t = t;
                    return true;
                }
                false
            }
            Some(i) => {
                self.buckets.insert(
                    i + 1,
                    Bucket {
                        index,
                        t,
                        d,
                        count: 1,
                    },
                );
                true
            }
            None => {
                self.buckets.push_front(Bucket {
                    index,
                    t,
                    d,
                    count: 1,
                });
                true
            }
        }
    }

    /// Fits the line under the window, its slope within ±`max_slope`;
    /// `None` when empty.
    pub fn fit(&self, min_slope_span_ns: i64, max_slope: f64) -> Option<Fit> {
        let first = self.buckets.front()?;
        let last = self.buckets.back()?;
        let span_ns = last.t - first.t;
        let n = self.buckets.len();
        let t_mean = first.t
            + (self
                .buckets
                .iter()
                .map(|b| i128::from(b.t - first.t))
                .sum::<i128>()
                / n as i128) as i64;
        let packets = self.buckets.iter().map(|b| u64::from(b.count)).sum();

        let (line, slope_fitted) = if span_ns < min_slope_span_ns {
            let lowest = self.buckets.iter().min_by_key(|b| b.d)?;
            (
                Line {
                    t_ref: lowest.t,
                    d_ref: lowest.d,
                    slope: 0.0,
                },
                false,
            )
        } else {
            let line = self.hull_line_at(t_mean)?;
            if line.slope.abs() <= max_slope {
                (line, true)
            } else {
                (
                    self.line_under_with_slope(line.slope.clamp(-max_slope, max_slope))?,
                    true,
                )
            }
        };

        let mut residuals: Vec<f64> = self
            .buckets
            .iter()
            .map(|b| (b.d as f64 - line.offset_at(b.t)).max(0.0))
            .collect();
        residuals.sort_by(f64::total_cmp);
        let median_residual_ns = residuals[residuals.len() / 2];

        Some(Fit {
            line,
            slope_fitted,
            t_mean,
            span_ns,
            packets,
            buckets: n,
            median_residual_ns,
        })
    }

    /// The highest line of the given slope under every bucket minimum:
    /// through the one lowest relative to that slope.
    fn line_under_with_slope(&self, slope: f64) -> Option<Line> {
        let first = self.buckets.front()?;
        let lowest = self.buckets.iter().min_by(|a, b| {
            let ra = a.d as f64 - slope * (a.t - first.t) as f64;
            let rb = b.d as f64 - slope * (b.t - first.t) as f64;
            ra.total_cmp(&rb)
        })?;
        Some(Line {
            t_ref: lowest.t,
            d_ref: lowest.d,
            slope,
        })
    }

    /// The lower-hull edge spanning `t_eval`, as a line.
    fn hull_line_at(&self, t_eval: i64) -> Option<Line> {
        // Monotone chain, lower half only; points are sorted by t already.
        let mut hull: Vec<(i64, i64)> = Vec::with_capacity(self.buckets.len());
        for b in &self.buckets {
            let p = (b.t, b.d);
            while hull.len() >= 2 {
                let (o, a) = (hull[hull.len() - 2], hull[hull.len() - 1]);
                // Keep `a` only if o → a → p turns left (counter-clockwise).
                let cross = i128::from(a.0 - o.0) * i128::from(p.1 - o.1)
                    - i128::from(a.1 - o.1) * i128::from(p.0 - o.0);
                if cross <= 0 {
                    hull.pop();
                } else {
                    break;
                }
            }
            hull.push(p);
        }
        let (&first, &last) = (hull.first()?, hull.last()?);
        if hull.len() == 1 || first.0 == last.0 {
            return Some(Line {
                t_ref: first.0,
                d_ref: first.1.min(last.1),
                slope: 0.0,
            });
        }
        let edge = hull
            .windows(2)
            .find(|w| w[1].0 >= t_eval)
            .unwrap_or(&hull[hull.len() - 2..]);
        let (a, b) = (edge[0], edge[1]);
        Some(Line {
            t_ref: a.0,
            d_ref: a.1,
            slope: (b.1 - a.1) as f64 / (b.0 - a.0) as f64,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_line_passes_under_every_sample() {
        let mut env = Envelope::new(10, 1_000_000);
        // Offset 500 ns with slope 1e-3 plus a bumpy positive latency.
        for i in 0..500i64 {
            let t = i * 10;
            let latency = (i * 7919) % 97;
            env.insert(t, 500 + t / 1000 + latency);
        }
        let fit = env.fit(100, 1.0).expect("non-empty window");
        assert!(fit.slope_fitted);
        for i in 0..500i64 {
            let t = i * 10;
            let latency = (i * 7919) % 97;
            let d = 500 + t / 1000 + latency;
            assert!(
                fit.line.offset_at(t) <= d as f64 + 1e-6,
                "line above sample {i}"
            );
        }
        assert!(
            (fit.line.slope - 1e-3).abs() < 2e-4,
            "slope {}",
            fit.line.slope
        );
    }

    #[test]
    fn steep_hull_is_clamped_and_stays_under_every_sample() {
        // A burst catching up after a stall: offset falling 0.9 ns per ns
        // for 300 µs of device time, then flat at 1000.
        let mut env = Envelope::new(10, 1_000_000);
        let sample = |t: i64| 1000 + (270_000 - 9 * t / 10).max(0);
        for t in (0..600_000).step_by(10) {
            env.insert(t, sample(t));
        }
        let steep = env.fit(100, 1.0).expect("non-empty window");
        assert!(
            steep.line.slope < -0.5,
            "unclamped slope {}",
            steep.line.slope
        );
        let fit = env.fit(100, 1e-3).expect("non-empty window");
        assert_eq!(fit.line.slope, -1e-3);
        for t in (0..600_000).step_by(10) {
            assert!(
                fit.line.offset_at(t) <= sample(t) as f64 + 1e-6,
                "line above sample at {t}"
            );
        }
        // As high as it can be: it touches the flat part where it begins.
        assert!((fit.line.offset_at(300_000) - 1000.0).abs() < 1e-6);
    }

    #[test]
    fn window_evicts_old_buckets() {
        let mut env = Envelope::new(10, 100);
        for t in 0..1000 {
            env.insert(t, 0);
        }
        let fit = env.fit(1, 1.0).expect("non-empty window");
        assert_eq!(fit.buckets, 10);
        assert!(fit.t_mean >= 900, "mean {} of the kept buckets", fit.t_mean);
    }

    #[test]
    fn reordered_sample_updates_its_bucket() {
        let mut env = Envelope::new(10, 1000);
        env.insert(0, 100);
        env.insert(25, 100);
        assert!(env.insert(5, 10), "older bucket minimum lowered");
        assert!(env.insert(15, 50), "missing bucket inserted in order");
        let fit = env.fit(1_000_000, 1.0).expect("non-empty window");
        assert_eq!(fit.line.d_ref, 10);
        assert_eq!(fit.buckets, 3);
    }
}
