//! CLOCK_MONOTONIC → UTC for exported stamps (ROS 2 stamps are UTC).

/// A fixed offset from CLOCK_MONOTONIC to CLOCK_REALTIME, as the shell
/// measured it (reading both clocks back to back); the offset is written
/// into a recording's metadata, so every stamp's monotonic time can be
/// recovered exactly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UtcMapping {
    /// `CLOCK_REALTIME − CLOCK_MONOTONIC`, ns.
    pub realtime_minus_monotonic_ns: i64,
}

impl UtcMapping {
    /// The mapping with `offset` = realtime − monotonic, ns.
    pub fn new(realtime_minus_monotonic_ns: i64) -> Self {
        UtcMapping {
            realtime_minus_monotonic_ns,
        }
    }

    /// UTC ns since the Unix epoch of monotonic time `mono_ns` (0 if that
    /// falls before the epoch).
    pub fn utc_ns(&self, mono_ns: u64) -> u64 {
        let t = i128::from(mono_ns) + i128::from(self.realtime_minus_monotonic_ns);
        u64::try_from(t.max(0)).unwrap_or(u64::MAX)
    }
}

impl UtcMapping {
    /// The CLOCK_MONOTONIC ns of UTC stamp `utc_ns`: the inverse of
    /// [`utc_ns`](Self::utc_ns), exact for every stamp it made.
    pub fn mono_ns(&self, utc_ns: u64) -> u64 {
        let t = i128::from(utc_ns) - i128::from(self.realtime_minus_monotonic_ns);
        u64::try_from(t.max(0)).unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_and_clamps() {
        let m = UtcMapping::new(1_000);
        assert_eq!(m.utc_ns(5), 1_005);
        assert_eq!(UtcMapping::new(-10).utc_ns(5), 0);
        let m = UtcMapping::new(1_766_000_000_123_456_789);
        assert_eq!(m.mono_ns(m.utc_ns(81_234_567_890_123)), 81_234_567_890_123);
    }
}
