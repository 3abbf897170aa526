//! The host clocks the receiver needs: CLOCK_MONOTONIC now, and the offset
//! that turns a kernel CLOCK_REALTIME receive stamp into monotonic time.
//!
//! This is I/O code (it reads clocks); the conversion itself is pure and
//! tested on given samples.

use crate::point::MonoNs;

/// Clock reads per offset estimate; the tightest bracket wins.
const OFFSET_SAMPLES: usize = 5;

/// Nanoseconds of CLOCK_MONOTONIC now.
pub fn monotonic_ns() -> MonoNs {
    let ns = read_clock(libc::CLOCK_MONOTONIC);
    // The monotonic clock starts at boot and is never negative.
    ns.max(0) as MonoNs
}

/// Nanoseconds of CLOCK_REALTIME now (since the Unix epoch; negative before
/// 1970, which a misconfigured RTC can give).
pub fn realtime_ns() -> i64 {
    read_clock(libc::CLOCK_REALTIME)
}

fn read_clock(clock: libc::clockid_t) -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the
    // call; clock_gettime writes nothing else.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    // CLOCK_MONOTONIC and CLOCK_REALTIME always exist on Linux, and the
    // only other failure is a bad pointer, which `&mut ts` is not.
    debug_assert_eq!(rc, 0, "clock_gettime({clock}) failed");
    timespec_ns(&ts)
}

/// A timespec as nanoseconds, saturating.
// time_t and c_long are 32 bits on some targets, so the casts are not
// always no-ops.
#[allow(clippy::unnecessary_cast)]
pub(crate) fn timespec_ns(ts: &libc::timespec) -> i64 {
    (ts.tv_sec as i64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as i64)
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC, as measured at one moment.
///
/// The offset moves when NTP steps or slews the wall clock, so the receiver
/// re-samples it periodically; a kernel stamp converted with a stale offset
/// is off by however far the wall clock moved since.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RealtimeOffset {
    /// Realtime minus monotonic, ns.
    pub offset_ns: i64,
    /// Half the width of the tightest monotonic bracket around the realtime
    /// read: the offset is right to within this.
    pub uncertainty_ns: u64,
    /// Monotonic time of the measurement.
    pub sampled_at: MonoNs,
}

impl RealtimeOffset {
    /// Measures the offset now: the minimum-width bracket of a few
    /// (monotonic, realtime, monotonic) reads, so a preemption between the
    /// reads cannot skew it.
    pub fn sample() -> Self {
        let mut samples = [(0u64, 0i64, 0u64); OFFSET_SAMPLES];
        for s in &mut samples {
            let before = monotonic_ns();
            let real = realtime_ns();
            let after = monotonic_ns();
            *s = (before, real, after);
        }
        // `samples` is not empty, so an estimate always exists.
        Self::from_samples(&samples).unwrap_or(RealtimeOffset {
            offset_ns: 0,
            uncertainty_ns: u64::MAX,
            sampled_at: 0,
        })
    }

    /// The estimate from `(monotonic before, realtime, monotonic after)`
    /// reads: the tightest bracket, realtime against its midpoint. `None`
    /// when no sample has `before <= after`.
    pub fn from_samples(samples: &[(MonoNs, i64, MonoNs)]) -> Option<Self> {
        let &(before, real, after) = samples
            .iter()
            .filter(|(b, _, a)| b <= a)
            .min_by_key(|(b, _, a)| a - b)?;
        let width = after - before;
        let mid = before + width / 2;
        Some(RealtimeOffset {
            offset_ns: (i128::from(real) - i128::from(mid)).clamp(i64::MIN.into(), i64::MAX.into())
                as i64,
            uncertainty_ns: width.div_ceil(2),
            sampled_at: mid,
        })
    }

    /// The monotonic time of a CLOCK_REALTIME instant; `None` if it falls
    /// before boot (a wall clock stepped back past it).
    pub fn to_monotonic(&self, realtime_ns: i64) -> Option<MonoNs> {
        let mono = i128::from(realtime_ns) - i128::from(self.offset_ns);
        u64::try_from(mono).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tightest_bracket_wins() {
        let samples = [
            (1_000, 5_000_900, 1_800), // preempted: 800 ns wide
            (2_000, 5_002_050, 2_100), // 100 ns wide, midpoint 2_050
            (3_000, 5_003_000, 2_000), // impossible (after < before): ignored
        ];
        let o = RealtimeOffset::from_samples(&samples).unwrap();
        assert_eq!(o.offset_ns, 5_000_000);
        assert_eq!(o.uncertainty_ns, 50);
        assert_eq!(o.sampled_at, 2_050);
        assert_eq!(o.to_monotonic(5_000_123), Some(123));
        assert_eq!(o.to_monotonic(4_999_999), None);
        assert_eq!(RealtimeOffset::from_samples(&[]), None);
    }

    #[test]
    fn live_offset_is_consistent_with_both_clocks() {
        let o = RealtimeOffset::sample();
        let real = realtime_ns();
        let mono = o.to_monotonic(real).expect("now is after boot");
        let now = monotonic_ns();
        // The conversion of "now" lands within a millisecond of now.
        assert!(mono.abs_diff(now) < 1_000_000, "{mono} vs {now}");
        assert!(o.uncertainty_ns < 1_000_000);
    }
}
