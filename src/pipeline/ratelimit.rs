//! Rate limiting of fault warnings: a fault that repeats every frame (a
//! camera sending corrupt JPEGs, a sensor flooding garbage) is logged once
//! per interval with the number of repeats held back, so the log shows the
//! fault without drowning everything else. The counters still count every
//! occurrence; this only limits the text.
//!
//! Lock-free (two atomics) so a `static` limiter can sit at each log site
//! of the pipeline's threads; the caller passes the time in.

use std::sync::atomic::{AtomicU64, Ordering};

/// The pipeline's interval between two warnings of one kind.
pub const LOG_INTERVAL_NS: u64 = 1_000_000_000;

/// One log site's limiter: at most one message per `interval_ns`.
#[derive(Debug)]
pub struct RateLimit {
    interval_ns: u64,
    /// Time of the last message let through, +1 (0: none yet).
    last: AtomicU64,
    /// Messages held back since.
    held: AtomicU64,
}

impl RateLimit {
    /// A limiter letting one message through per `interval_ns`.
    pub const fn new(interval_ns: u64) -> RateLimit {
        RateLimit {
            interval_ns,
            last: AtomicU64::new(0),
            held: AtomicU64::new(0),
        }
    }

    /// Whether to log now (`now_ns`, monotonic). `Some(n)`: log, and say
    /// `n` similar messages were held back since the last one; `None`:
    /// hold this one back.
    pub fn allow(&self, now_ns: u64) -> Option<u64> {
        let last = self.last.load(Ordering::Relaxed);
        let due = last == 0 || now_ns.saturating_sub(last - 1) >= self.interval_ns;
        if due
            && self
                .last
                .compare_exchange(last, now_ns + 1, Ordering::Relaxed, Ordering::Relaxed)
                .is_ok()
        {
            return Some(self.held.swap(0, Ordering::Relaxed));
        }
        self.held.fetch_add(1, Ordering::Relaxed);
        None
    }
}

/// " (N more held back)" when N > 0, for appending to a message.
pub fn held_note(held: u64) -> String {
    if held == 0 {
        String::new()
    } else {
        format!(" ({held} more like it held back)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_per_interval_and_the_rest_counted() {
        let r = RateLimit::new(1_000);
        assert_eq!(r.allow(5), Some(0));
        assert_eq!(r.allow(6), None);
        assert_eq!(r.allow(1_004), None);
        assert_eq!(r.allow(1_005), Some(2));
        assert_eq!(r.allow(5_000), Some(0));
        assert_eq!(held_note(2), " (2 more like it held back)");
        assert_eq!(held_note(0), "");
    }

    #[test]
    fn time_zero_is_a_valid_first_time() {
        let r = RateLimit::new(10);
        assert_eq!(r.allow(0), Some(0));
        assert_eq!(r.allow(9), None);
        assert_eq!(r.allow(10), Some(1));
    }
}
