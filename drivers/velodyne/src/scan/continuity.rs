//! Packet continuity from device timestamps: loss, duplicates, reordering,
//! the hourly rollover and sensor reboots.
//!
//! Device time is microseconds past the top of the hour and wraps from
//! 3 599 999 999 to 0, so every difference is taken modulo one hour and
//! read as the shortest signed distance. Each packet is compared with the
//! newest one seen (the head):
//!
//! * same timestamp and first azimuth as a recently seen packet: duplicate;
//! * newer: in order, and `round(gap / interval) − 1` packets were lost;
//! * older: reordered. Its slot was counted lost when the head jumped over
//!   it, so that count is taken back;
//! * more than the reset threshold away in either direction: the device
//!   clock jumped (reboot, clock step, long outage); a new stretch starts.
//! * a run of packets all far behind the head and in order among
//!   themselves: the device clock stepped back by less than the reset
//!   threshold (a PPS re-lock, say); a new stretch starts there too, rather
//!   than every packet until device time catches up being a straggler.

use crate::packet::PacketInfo;

/// Microseconds in the hour the device clock counts.
pub const HOUR_US: i64 = 3_600_000_000;

/// How many recent packets are remembered to recognise duplicates that do
/// not arrive right after their original.
const RECENT: usize = 64;

/// A packet this far behind the head is not reordering a sensor link
/// produces (that is a packet or two)...
const STEP_BACK_MIN_US: i64 = 30_000;

/// ...and this many of them in a row, each newer than the one before, mean
/// the device clock stepped back: ~10 ms of packets of a VLP-16, the same
/// confirmation the clock mapper asks for.
const STEP_BACK_CONFIRM: u32 = 8;

/// Signed distance `later − earlier` between two device timestamps, in µs,
/// across the hourly rollover: the shortest way round, `(−½ h, ½ h]`.
pub fn device_time_diff_us(later: u32, earlier: u32) -> i64 {
    let d = (i64::from(later) - i64::from(earlier)).rem_euclid(HOUR_US);
    if d > HOUR_US / 2 {
        d - HOUR_US
    } else {
        d
    }
}

/// Device-time interval between two packets of this model and mode, ns.
pub fn packet_interval_ns(info: &PacketInfo) -> u64 {
    u64::from(info.model.timing().packet_interval_ns(info.return_mode))
}

/// How a packet relates to the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The first packet of a stream (or after a flush).
    First,
    /// Newer than every packet so far.
    InOrder {
        /// Device time since the previous head, µs.
        dt_us: i64,
        /// Packets missing between the previous head and this one.
        lost: u64,
    },
    /// Same timestamp and first azimuth as a recent packet; dropped.
    Duplicate,
    /// Older than the head.
    Reordered {
        /// Device time since the head, µs (negative).
        dt_us: i64,
        /// Whether its slot had been counted lost (it is newer than the
        /// first packet of the stretch) and the count must be taken back.
        filled_gap: bool,
    },
    /// Device time jumped by more than the reset threshold, or stepped
    /// back by less (a confirmed run of packets far behind the head).
    Reset {
        /// The jump, µs.
        dt_us: i64,
    },
}

/// Classifies packets by device time. Pure: no clock, no I/O.
#[derive(Debug, Clone)]
pub struct Continuity {
    head_us: Option<u32>,
    stretch_start_us: u32,
    recent: [(u32, u16); RECENT],
    recent_len: usize,
    recent_next: usize,
    reset_threshold_us: i64,
    /// Consecutive packets far behind the head, in order (see
    /// [`STEP_BACK_CONFIRM`]), and the newest of them.
    behind: u32,
    behind_last_us: u32,
}

impl Continuity {
    /// A classifier that declares a reset when device time jumps by more
    /// than `reset_threshold_us`.
    pub fn new(reset_threshold_us: u32) -> Self {
        Continuity {
            head_us: None,
            stretch_start_us: 0,
            recent: [(0, 0); RECENT],
            recent_len: 0,
            recent_next: 0,
            reset_threshold_us: i64::from(reset_threshold_us),
            behind: 0,
            behind_last_us: 0,
        }
    }

    /// Forget everything: the next packet is [`Arrival::First`].
    pub fn restart(&mut self) {
        self.head_us = None;
        self.recent_len = 0;
        self.recent_next = 0;
        self.behind = 0;
    }

    /// The newest device timestamp seen.
    pub fn head_us(&self) -> Option<u32> {
        self.head_us
    }

    /// Classify `info` and update the state.
    pub fn classify(&mut self, info: &PacketInfo) -> Arrival {
        let key = (info.toh_us, info.first_azimuth_cdeg);
        let Some(head) = self.head_us else {
            self.start_stretch(info.toh_us);
            self.remember(key);
            return Arrival::First;
        };
        if self.recent[..self.recent_len].contains(&key) {
            return Arrival::Duplicate;
        }
        let dt_us = device_time_diff_us(info.toh_us, head);
        if dt_us.abs() > self.reset_threshold_us {
            self.start_stretch(info.toh_us);
            self.remember(key);
            return Arrival::Reset { dt_us };
        }
        self.remember(key);
        if dt_us <= -STEP_BACK_MIN_US {
            let continues =
                self.behind > 0 && device_time_diff_us(info.toh_us, self.behind_last_us) > 0;
            self.behind = if continues { self.behind + 1 } else { 1 };
            self.behind_last_us = info.toh_us;
            if self.behind >= STEP_BACK_CONFIRM {
                self.start_stretch(info.toh_us);
                self.remember(key);
                return Arrival::Reset { dt_us };
            }
        } else if dt_us >= 0 {
            self.behind = 0;
        }
        if dt_us >= 0 {
            self.head_us = Some(info.toh_us);
            let interval_ns = packet_interval_ns(info).max(1) as i128;
            // Rounded number of intervals in the gap, integer arithmetic so
            // that µs-truncated timestamps of neighbours give exactly 1.
            let slots = (i128::from(dt_us) * 1000 + interval_ns / 2) / interval_ns;
            let lost = u64::try_from(slots - 1).unwrap_or(0);
            Arrival::InOrder { dt_us, lost }
        } else {
            let filled_gap = device_time_diff_us(info.toh_us, self.stretch_start_us) > 0;
            Arrival::Reordered { dt_us, filled_gap }
        }
    }

    fn start_stretch(&mut self, toh_us: u32) {
        self.head_us = Some(toh_us);
        self.stretch_start_us = toh_us;
        self.recent_len = 0;
        self.recent_next = 0;
        self.behind = 0;
    }

    fn remember(&mut self, key: (u32, u16)) {
        self.recent[self.recent_next] = key;
        self.recent_next = (self.recent_next + 1) % RECENT;
        self.recent_len = (self.recent_len + 1).min(RECENT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, ReturnMode};

    fn info(toh_us: u32, az: u16) -> PacketInfo {
        PacketInfo {
            toh_us,
            model: Model::Vlp16,
            return_mode: ReturnMode::Strongest,
            first_azimuth_cdeg: az,
            last_azimuth_cdeg: az,
            product_id: Model::Vlp16.product_id(),
        }
    }

    #[test]
    fn rollover_is_a_small_step() {
        assert_eq!(device_time_diff_us(1_000, 3_599_999_000), 2_000);
        assert_eq!(device_time_diff_us(3_599_999_000, 1_000), -2_000);
        assert_eq!(
            device_time_diff_us(u32::MAX, 0),
            i64::from(u32::MAX) - HOUR_US
        );
    }

    #[test]
    fn classifies_each_case() {
        let mut c = Continuity::new(2_000_000);
        assert_eq!(c.classify(&info(3_599_998_000, 0)), Arrival::First);
        // Rollover: 3_599_998_000 + 1327 = 3_599_999_327; next is 654 past 0.
        assert_eq!(
            c.classify(&info(3_599_999_327, 480)),
            Arrival::InOrder {
                dt_us: 1327,
                lost: 0
            }
        );
        assert_eq!(
            c.classify(&info(654, 960)),
            Arrival::InOrder {
                dt_us: 1327,
                lost: 0
            }
        );
        assert_eq!(c.classify(&info(654, 960)), Arrival::Duplicate);
        // Three intervals later: two lost.
        assert_eq!(
            c.classify(&info(654 + 3 * 1327 + 1, 2400)),
            Arrival::InOrder {
                dt_us: 3982,
                lost: 2
            }
        );
        assert_eq!(
            c.classify(&info(654 + 1327, 1440)),
            Arrival::Reordered {
                dt_us: -2655,
                filled_gap: true
            }
        );
        assert_eq!(
            c.classify(&info(3_599_998_000, 0)),
            Arrival::Duplicate,
            "a copy seen several packets later is still a duplicate"
        );
        let mut d = Continuity::new(2_000_000);
        assert_eq!(d.classify(&info(10_000, 480)), Arrival::First);
        assert_eq!(
            d.classify(&info(8_673, 0)),
            Arrival::Reordered {
                dt_us: -1327,
                filled_gap: false
            },
            "older than the start of the stretch: never counted lost"
        );
        assert!(matches!(
            c.classify(&info(5_000 + 10_000_000, 0)),
            Arrival::Reset { .. }
        ));
    }

    /// Packets `k` of a VLP-16 stream: device time 1327 µs apart.
    fn nth(base: u32, k: u32) -> PacketInfo {
        info(base + k * 1327, (k % 75 * 480) as u16)
    }

    #[test]
    fn a_step_back_below_the_threshold_is_confirmed_by_a_run_and_restarts() {
        for back_us in [100_000u32, 1_900_000] {
            let mut c = Continuity::new(2_000_000);
            let base = 5_000_000;
            for k in 0..100 {
                c.classify(&nth(base, k));
            }
            let restart = base + 99 * 1327 - back_us;
            for k in 0..STEP_BACK_CONFIRM - 1 {
                assert!(
                    matches!(c.classify(&nth(restart, k)), Arrival::Reordered { .. }),
                    "back {back_us}: packet {k} of the step is a straggler until confirmed"
                );
            }
            assert!(
                matches!(
                    c.classify(&nth(restart, STEP_BACK_CONFIRM - 1)),
                    Arrival::Reset { dt_us } if dt_us < 0
                ),
                "back {back_us}"
            );
            assert_eq!(
                c.classify(&nth(restart, STEP_BACK_CONFIRM)),
                Arrival::InOrder {
                    dt_us: 1327,
                    lost: 0
                },
                "back {back_us}: the new stretch goes on"
            );
        }
    }

    #[test]
    fn old_packets_not_in_a_confirmed_run_stay_stragglers() {
        let mut c = Continuity::new(2_000_000);
        let base = 5_000_000;
        for k in 0..100 {
            c.classify(&nth(base, k));
        }
        // A burst of old packets (a link that held them), fewer than the
        // confirmation, then the stream goes on: no reset.
        for k in 40..40 + STEP_BACK_CONFIRM - 1 {
            assert!(matches!(
                c.classify(&info(base + k * 1327, 1)),
                Arrival::Reordered { .. }
            ));
        }
        assert!(matches!(
            c.classify(&nth(base, 100)),
            Arrival::InOrder { .. }
        ));
        assert!(matches!(
            c.classify(&info(base + 50 * 1327, 1)),
            Arrival::Reordered { .. }
        ));
        // Far-behind packets out of order among themselves are no step.
        for k in (10..30).rev() {
            assert!(matches!(
                c.classify(&info(base + k * 1327, 2)),
                Arrival::Reordered { .. }
            ));
        }
        assert_eq!(c.head_us(), Some(base + 100 * 1327));
    }
}
