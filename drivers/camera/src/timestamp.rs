//! Buffer timestamps → exposure midpoint on CLOCK_MONOTONIC nanoseconds.
//!
//! V4L2 packs two small enums into `v4l2_buffer.flags`: the timestamp clock
//! (`TIMESTAMP_MASK`: unknown = 0, monotonic, copy) and the instant it marks
//! (`TSTAMP_SRC_MASK`: end of frame = 0, start of exposure). Because the zero values are
//! real cases, a bitflags `contains(TSTAMP_SRC_EOF)` is always true; the fields must be
//! compared after masking, which is all this module does with them.
//!
//! Pure: the caller passes the host's CLOCK_MONOTONIC time at dequeue (`arrival_ns`);
//! nothing here reads a clock.

/// Raw `v4l2_buffer.flags` bits this driver reads (values from `linux/videodev2.h`).
pub mod flags {
    /// The buffer was filled but the data is corrupt (`V4L2_BUF_FLAG_ERROR`).
    pub const ERROR: u32 = 0x0000_0040;
    /// Mask of the timestamp clock field.
    pub const TIMESTAMP_MASK: u32 = 0x0000_e000;
    /// Clock unknown (old drivers: often CLOCK_REALTIME).
    pub const TIMESTAMP_UNKNOWN: u32 = 0x0000_0000;
    /// CLOCK_MONOTONIC.
    pub const TIMESTAMP_MONOTONIC: u32 = 0x0000_2000;
    /// Copied from an output buffer (mem2mem), not a capture time.
    pub const TIMESTAMP_COPY: u32 = 0x0000_4000;
    /// Mask of the timestamp source field.
    pub const TSTAMP_SRC_MASK: u32 = 0x0007_0000;
    /// Stamp taken at end of frame (last byte received).
    pub const TSTAMP_SRC_EOF: u32 = 0x0000_0000;
    /// Stamp taken at start of exposure.
    pub const TSTAMP_SRC_SOE: u32 = 0x0001_0000;
}

/// Which clock the driver stamped the buffer with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverClock {
    /// CLOCK_MONOTONIC: used as is.
    Monotonic,
    /// Unknown clock: mapped onto CLOCK_MONOTONIC through the arrival times.
    Unknown,
    /// Copied from elsewhere: mapped like unknown.
    Copy,
    /// A value of the field this driver does not know: mapped like unknown.
    Reserved(u32),
}

impl DriverClock {
    /// Decode the clock field of `flags`.
    pub fn from_flags(flags: u32) -> Self {
        match flags & flags::TIMESTAMP_MASK {
            flags::TIMESTAMP_MONOTONIC => DriverClock::Monotonic,
            flags::TIMESTAMP_UNKNOWN => DriverClock::Unknown,
            flags::TIMESTAMP_COPY => DriverClock::Copy,
            other => DriverClock::Reserved(other),
        }
    }
}

/// Which instant of the frame the stamp marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampSource {
    /// End of frame: the last byte arrived (after exposure and readout).
    EndOfFrame,
    /// Start of exposure.
    StartOfExposure,
    /// A value this driver does not know: treated as end of frame, the V4L2 default.
    Reserved(u32),
}

impl StampSource {
    /// Decode the source field of `flags`.
    pub fn from_flags(flags: u32) -> Self {
        match flags & flags::TSTAMP_SRC_MASK {
            flags::TSTAMP_SRC_EOF => StampSource::EndOfFrame,
            flags::TSTAMP_SRC_SOE => StampSource::StartOfExposure,
            other => StampSource::Reserved(other),
        }
    }
}

/// Per-camera timing: how the driver's stamp relates to the exposure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StampConfig {
    /// Driver stamp minus the instant the stamp source names: minus the true exposure start
    /// for start-of-exposure stamps, minus the end of exposure for end-of-frame stamps
    /// (there it covers readout and USB transfer). May be negative.
    pub latency_ns: i64,
    /// Exposure time (known because exposure is set manually).
    pub exposure_ns: u64,
}

/// How a frame's time was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeBasis {
    /// From a CLOCK_MONOTONIC driver stamp.
    Monotonic,
    /// A non-monotonic driver stamp mapped onto CLOCK_MONOTONIC through the lower envelope
    /// of (arrival − stamp).
    Mapped,
    /// The driver stamp was unusable (zero, or a "monotonic" stamp later than its own
    /// arrival): the arrival time stands in for the end of frame.
    Arrival,
}

/// A frame's time on CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameTime {
    /// Exposure midpoint, CLOCK_MONOTONIC nanoseconds.
    pub mono_ns: u64,
    /// How it was obtained.
    pub basis: TimeBasis,
    /// The instant the driver stamp marked.
    pub source: StampSource,
}

/// A timestamp that cannot be turned into a monotonic time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TimestampError {
    /// `tv_usec` outside 0..1_000_000 or a negative `tv_sec`.
    #[error("invalid driver timestamp {sec} s {usec} µs")]
    Invalid {
        /// `tv_sec`.
        sec: i64,
        /// `tv_usec`.
        usec: i64,
    },
    /// The midpoint would fall before the clock's zero (latency/exposure larger than uptime).
    #[error("exposure midpoint before CLOCK_MONOTONIC zero (stamp {stamp_ns} ns)")]
    BeforeZero {
        /// The stamp, ns.
        stamp_ns: i128,
    },
}

/// A driver `struct timeval` in nanoseconds.
pub fn timeval_ns(sec: i64, usec: i64) -> Result<i128, TimestampError> {
    if sec < 0 || !(0..1_000_000).contains(&usec) {
        return Err(TimestampError::Invalid { sec, usec });
    }
    Ok(i128::from(sec) * 1_000_000_000 + i128::from(usec) * 1_000)
}

/// Frames over which the lower envelope of (arrival − stamp) is taken for non-monotonic
/// clocks: two seconds at 30 fps rides out scheduling delays without lagging a clock step.
const ENVELOPE_WINDOW: usize = 64;

/// Slack allowed for a monotonic stamp later than its arrival (clock read skew).
const FUTURE_SLACK_NS: i128 = 1_000_000;

/// Turns driver stamps into exposure midpoints; keeps the offset estimate for
/// non-monotonic clocks. One per camera, reset on reopen.
#[derive(Debug, Clone)]
pub struct TimestampMapper {
    cfg: StampConfig,
    offsets: [i128; ENVELOPE_WINDOW],
    filled: usize,
    next: usize,
}

impl TimestampMapper {
    /// A mapper for one camera.
    pub fn new(cfg: StampConfig) -> Self {
        Self {
            cfg,
            offsets: [0; ENVELOPE_WINDOW],
            filled: 0,
            next: 0,
        }
    }

    /// The camera's timing.
    pub fn config(&self) -> StampConfig {
        self.cfg
    }

    /// Forget the offset estimate (the device was reopened; its clock may have restarted).
    pub fn reset(&mut self) {
        self.filled = 0;
        self.next = 0;
    }

    /// Map one buffer's stamp (`sec`, `usec`, `flags`) dequeued at `arrival_ns`
    /// (CLOCK_MONOTONIC) to its exposure midpoint, with the configured exposure.
    pub fn map(
        &mut self,
        sec: i64,
        usec: i64,
        flags_bits: u32,
        arrival_ns: u64,
    ) -> Result<FrameTime, TimestampError> {
        self.map_with_exposure(sec, usec, flags_bits, arrival_ns, None)
    }

    /// [`map`](Self::map) with this frame's own exposure time when known (auto exposure,
    /// read back from the device), else the configured one.
    pub fn map_with_exposure(
        &mut self,
        sec: i64,
        usec: i64,
        flags_bits: u32,
        arrival_ns: u64,
        exposure_ns: Option<u64>,
    ) -> Result<FrameTime, TimestampError> {
        let source = StampSource::from_flags(flags_bits);
        let arrival = i128::from(arrival_ns);
        let stamp = timeval_ns(sec, usec)?;
        let (event, basis) = if stamp == 0 {
            // Some drivers leave the stamp empty; arrival is then the end of frame.
            (arrival, TimeBasis::Arrival)
        } else {
            match DriverClock::from_flags(flags_bits) {
                DriverClock::Monotonic if stamp <= arrival + FUTURE_SLACK_NS => {
                    (stamp, TimeBasis::Monotonic)
                }
                // A "monotonic" stamp from the future is a broken driver clock.
                DriverClock::Monotonic => (arrival, TimeBasis::Arrival),
                DriverClock::Unknown | DriverClock::Copy | DriverClock::Reserved(_) => {
                    (stamp + self.envelope(arrival - stamp), TimeBasis::Mapped)
                }
            }
        };
        let (event, source) = if basis == TimeBasis::Arrival {
            (event, StampSource::EndOfFrame)
        } else {
            (event, source)
        };
        let half = i128::from(exposure_ns.unwrap_or(self.cfg.exposure_ns)) / 2;
        let start_or_end = event - i128::from(self.cfg.latency_ns);
        let mid = match source {
            StampSource::StartOfExposure => start_or_end + half,
            StampSource::EndOfFrame | StampSource::Reserved(_) => start_or_end - half,
        };
        let mono_ns =
            u64::try_from(mid).map_err(|_| TimestampError::BeforeZero { stamp_ns: stamp })?;
        Ok(FrameTime {
            mono_ns,
            basis,
            source,
        })
    }

    /// Push one (arrival − stamp) sample and return the window's minimum: the sample with
    /// the least scheduling delay is the best estimate of the clock offset.
    fn envelope(&mut self, offset: i128) -> i128 {
        self.offsets[self.next] = offset;
        self.next = (self.next + 1) % ENVELOPE_WINDOW;
        self.filled = (self.filled + 1).min(ENVELOPE_WINDOW);
        self.offsets[..self.filled]
            .iter()
            .copied()
            .min()
            .unwrap_or(offset)
    }
}

#[cfg(test)]
mod tests {
    use super::flags::*;
    use super::*;

    const EXPOSURE: u64 = 10_000_000; // 10 ms
    const LATENCY: i64 = 2_000_000; // 2 ms

    fn mapper() -> TimestampMapper {
        TimestampMapper::new(StampConfig {
            latency_ns: LATENCY,
            exposure_ns: EXPOSURE,
        })
    }

    #[test]
    fn flag_fields_are_compared_after_masking() {
        // Zero-valued cases: a bitflags `contains` would call every buffer EOF/unknown.
        assert_eq!(DriverClock::from_flags(0), DriverClock::Unknown);
        assert_eq!(
            DriverClock::from_flags(TIMESTAMP_MONOTONIC),
            DriverClock::Monotonic
        );
        assert_eq!(DriverClock::from_flags(TIMESTAMP_COPY), DriverClock::Copy);
        assert_eq!(
            DriverClock::from_flags(0x6000),
            DriverClock::Reserved(0x6000)
        );
        assert_eq!(StampSource::from_flags(0), StampSource::EndOfFrame);
        assert_eq!(
            StampSource::from_flags(TSTAMP_SRC_SOE | TIMESTAMP_MONOTONIC | ERROR),
            StampSource::StartOfExposure
        );
        assert_eq!(
            StampSource::from_flags(0x20000),
            StampSource::Reserved(0x20000)
        );
    }

    /// Every combination of clock field × source field (including reserved values).
    #[test]
    fn all_flag_combinations() {
        let stamp_s = 100i64;
        let stamp_us = 250_000i64;
        let stamp_ns: u64 = 100_250_000_000;
        let arrival = stamp_ns + 40_000_000; // 40 ms after the stamp
        let clocks = [
            TIMESTAMP_UNKNOWN,
            TIMESTAMP_MONOTONIC,
            TIMESTAMP_COPY,
            0x6000,
        ];
        let sources = [TSTAMP_SRC_EOF, TSTAMP_SRC_SOE, 0x20000];
        for &clock in &clocks {
            for &src in &sources {
                for extra in [0, ERROR] {
                    let f = clock | src | extra;
                    let mut m = mapper();
                    let t = m.map(stamp_s, stamp_us, f, arrival).unwrap();
                    let event = if clock == TIMESTAMP_MONOTONIC {
                        assert_eq!(t.basis, TimeBasis::Monotonic, "flags {f:#x}");
                        stamp_ns
                    } else {
                        // First sample of a non-monotonic clock: offset = arrival − stamp.
                        assert_eq!(t.basis, TimeBasis::Mapped, "flags {f:#x}");
                        arrival
                    };
                    let expect = if src == TSTAMP_SRC_SOE {
                        assert_eq!(t.source, StampSource::StartOfExposure);
                        event - LATENCY as u64 + EXPOSURE / 2
                    } else {
                        event - LATENCY as u64 - EXPOSURE / 2
                    };
                    assert_eq!(t.mono_ns, expect, "flags {f:#x}");
                }
            }
        }
    }

    #[test]
    fn negative_latency_and_zero_exposure() {
        let mut m = TimestampMapper::new(StampConfig {
            latency_ns: -500,
            exposure_ns: 0,
        });
        let t = m
            .map(1, 0, TIMESTAMP_MONOTONIC | TSTAMP_SRC_SOE, 2_000_000_000)
            .unwrap();
        assert_eq!(t.mono_ns, 1_000_000_500);
    }

    #[test]
    fn non_monotonic_clock_follows_lower_envelope() {
        // A realtime-like clock 1.7e9 s ahead of monotonic; arrival delay jitters 1..9 ms.
        let mut m = TimestampMapper::new(StampConfig::default());
        let skew: u64 = 1_700_000_000_000_000_000;
        let delays = [5_000_000u64, 1_000_000, 9_000_000, 3_000_000, 7_000_000];
        let mut last = None;
        for (i, d) in delays.iter().enumerate() {
            let true_eof = 50_000_000_000 + i as u64 * 33_333_333;
            let stamp = true_eof + skew;
            let arrival = true_eof + d;
            let t = m
                .map(
                    (stamp / 1_000_000_000) as i64,
                    ((stamp % 1_000_000_000) / 1000) as i64,
                    TIMESTAMP_UNKNOWN,
                    arrival,
                )
                .unwrap();
            assert_eq!(t.basis, TimeBasis::Mapped);
            // Never earlier than the truth; at most the smallest delay seen so far above it.
            let min_delay = delays[..=i].iter().min().copied().unwrap_or(0);
            let err = t.mono_ns as i64 - true_eof as i64;
            assert!(
                (0..=(min_delay as i64 + 1000)).contains(&err),
                "frame {i}: err {err}"
            );
            last = Some(err);
        }
        assert!(last.unwrap_or(i64::MAX) <= 1_001_000);
        m.reset();
        let t = m.map(1, 0, TIMESTAMP_UNKNOWN, 5_000_000_000).unwrap();
        assert_eq!(t.mono_ns, 5_000_000_000, "reset forgets the old offset");
    }

    #[test]
    fn unusable_stamps_fall_back_to_arrival_not_passed_through() {
        let mut m = mapper();
        // Zero stamp.
        let t = m
            .map(0, 0, TIMESTAMP_MONOTONIC | TSTAMP_SRC_SOE, 3_000_000_000)
            .unwrap();
        assert_eq!(t.basis, TimeBasis::Arrival);
        assert_eq!(t.mono_ns, 3_000_000_000 - LATENCY as u64 - EXPOSURE / 2);
        // "Monotonic" stamp 5 s in the future of its own arrival.
        let t = m.map(8, 0, TIMESTAMP_MONOTONIC, 3_000_000_000).unwrap();
        assert_eq!(t.basis, TimeBasis::Arrival);
        // Within the slack it is trusted.
        let t = m.map(3, 500, TIMESTAMP_MONOTONIC, 3_000_000_000).unwrap();
        assert_eq!(t.basis, TimeBasis::Monotonic);
    }

    #[test]
    fn invalid_and_early_stamps_are_errors() {
        let mut m = mapper();
        assert!(matches!(
            m.map(1, 1_000_000, TIMESTAMP_MONOTONIC, 5_000_000_000),
            Err(TimestampError::Invalid { .. })
        ));
        assert!(matches!(
            m.map(-1, 0, TIMESTAMP_MONOTONIC, 5_000_000_000),
            Err(TimestampError::Invalid { .. })
        ));
        // 1 ms after boot with 2 ms latency: before zero.
        assert!(matches!(
            m.map(0, 1000, TIMESTAMP_MONOTONIC, 5_000_000),
            Err(TimestampError::BeforeZero { .. })
        ));
    }
}
