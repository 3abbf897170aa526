//! Where every LiDAR packet and scan went: the receiver's, the stream's
//! and the scan assembler's own counters, copied out of the LiDAR thread so
//! the pipeline's owner can check that no fault went uncounted.
//!
//! The LiDAR thread owns the receiver and the stream (no locks on the hot
//! path); after each batch it copies their counters into a shared
//! [`LidarCounters`] slot, which the summary and the soak test read.

use std::sync::{Arc, Mutex};

use velodyne::stream::{LidarStream, ProductMismatch};

use super::ratelimit::{RateLimit, LOG_INTERVAL_NS};
use super::stats::Counters;

/// The LiDAR path's fault counters, from socket to scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LidarCounters {
    /// Datagrams accepted (from the sensor, when a source filter is set).
    pub received: u64,
    /// Datagrams dropped because they came from another address than the
    /// configured sensor.
    pub foreign: u64,
    /// Datagrams the kernel dropped (socket buffer full).
    pub kernel_drops: u64,
    /// Datagrams longer than the receive buffer (cut).
    pub truncated: u64,
    /// Packets the stream was given.
    pub stream_packets: u64,
    /// Packets decoded into points.
    pub decoded: u64,
    /// Packets that failed to decode (any reason).
    pub malformed: u64,
    /// Of those, the wrong length.
    pub wrong_length: u64,
    /// Of those, an unknown or unexpected product id.
    pub unknown_product: u64,
    /// Packets decoded as the rig's pinned model (`lidar.model`) whose
    /// product id names another known model: the wrong sensor or the wrong
    /// rig file. Not drops: they are among [`decoded`](Self::decoded).
    pub product_mismatch: u64,
    /// Packets whose device time the clock mapper rejected.
    pub bad_timestamp: u64,
    /// Packets missing from the device-time sequence.
    pub lost_packets: u64,
    /// Packets seen twice.
    pub duplicates: u64,
    /// Packets that arrived out of order but in time to be used.
    pub reordered: u64,
    /// Packets too late for their scan.
    pub late: u64,
    /// Scan restarts because the device time jumped (reboot, rollover
    /// glitch, time going backwards).
    pub assembler_resets: u64,
    /// Clock mapper resets (device clock stepped).
    pub clock_resets: u64,
    /// Scans the assembler emitted.
    pub scans: u64,
    /// Of those, incomplete.
    pub incomplete_scans: u64,
}

/// Sums counters of several runs (the soak's totals), field by field: the
/// destructuring makes a new counter a compile error here, not a silent 0.
impl std::ops::AddAssign<&LidarCounters> for LidarCounters {
    fn add_assign(&mut self, o: &LidarCounters) {
        let LidarCounters {
            received,
            foreign,
            kernel_drops,
            truncated,
            stream_packets,
            decoded,
            malformed,
            wrong_length,
            unknown_product,
            product_mismatch,
            bad_timestamp,
            lost_packets,
            duplicates,
            reordered,
            late,
            assembler_resets,
            clock_resets,
            scans,
            incomplete_scans,
        } = *o;
        self.received += received;
        self.foreign += foreign;
        self.kernel_drops += kernel_drops;
        self.truncated += truncated;
        self.stream_packets += stream_packets;
        self.decoded += decoded;
        self.malformed += malformed;
        self.wrong_length += wrong_length;
        self.unknown_product += unknown_product;
        self.product_mismatch += product_mismatch;
        self.bad_timestamp += bad_timestamp;
        self.lost_packets += lost_packets;
        self.duplicates += duplicates;
        self.reordered += reordered;
        self.late += late;
        self.assembler_resets += assembler_resets;
        self.clock_resets += clock_resets;
        self.scans += scans;
        self.incomplete_scans += incomplete_scans;
    }
}

impl LidarCounters {
    /// The counters of `stream` alone (packets fed to it without a
    /// socket: the receiver's counters stay 0).
    pub fn of_stream(stream: &mut LidarStream) -> LidarCounters {
        let s = *stream.stats();
        let clock_resets = u64::from(stream.clock().resets());
        let a = *stream.assembler().stats();
        LidarCounters {
            received: 0,
            foreign: 0,
            kernel_drops: 0,
            truncated: 0,
            stream_packets: s.packets,
            decoded: s.decoded,
            malformed: s.malformed,
            wrong_length: s.wrong_length,
            unknown_product: s.unknown_product,
            product_mismatch: s.product_mismatch,
            bad_timestamp: s.bad_timestamp,
            lost_packets: a.lost_packets,
            duplicates: a.duplicates,
            reordered: a.reordered,
            late: a.late,
            assembler_resets: a.resets,
            clock_resets,
            scans: a.scans,
            incomplete_scans: a.incomplete_scans,
        }
    }
}

/// Warns, at most once per [`LOG_INTERVAL_NS`], while packets keep
/// contradicting the rig's pinned LiDAR model: they decode without error,
/// so no other message would show that the geometry is likely wrong.
#[derive(Debug, Default)]
pub(super) struct ProductWatch {
    /// The stream's mismatch count when last checked.
    seen: u64,
}

impl ProductWatch {
    /// Checks `stream` for mismatches since the last call (`now_ns`:
    /// monotonic, for the rate limit). A counter compare when there are
    /// none, so it may run per packet.
    pub fn check(&mut self, stream: &LidarStream, now_ns: u64) {
        let total = stream.stats().product_mismatch;
        if total == self.seen {
            return;
        }
        self.seen = total;
        let Some(m) = stream.last_product_mismatch() else {
            return;
        };
        static LIMIT: RateLimit = RateLimit::new(LOG_INTERVAL_NS);
        // The running total says how many; the held-back count would only
        // count checks.
        if LIMIT.allow(now_ns).is_some() {
            tracing::warn!("{} (packets so far: {total})", mismatch_message(&m));
        }
    }
}

/// What an operator is told about `m`.
fn mismatch_message(m: &ProductMismatch) -> String {
    format!(
        "LiDAR packets report product 0x{:02X} ({}) but the rig pins lidar.model = {}: check the \
         rig file; decoding as {}",
        m.product_id, m.reported, m.configured, m.configured
    )
}

/// Where a camera task leaves its health counters for the summary (set
/// once the task is built, inside its tokio task).
pub(super) type HealthSlot = Arc<std::sync::OnceLock<Arc<camera::CameraHealth>>>;

/// The slot the LiDAR thread writes and the summary reads.
pub(super) type LidarSlot = Arc<Mutex<LidarCounters>>;

/// Stores `c` in `slot`; a poisoned slot only held plain numbers.
pub(super) fn store(slot: &LidarSlot, c: LidarCounters) {
    match slot.lock() {
        Ok(mut g) => *g = c,
        Err(p) => *p.into_inner() = c,
    }
}

/// Reads `slot`.
pub(super) fn load(slot: &LidarSlot) -> LidarCounters {
    match slot.lock() {
        Ok(g) => *g,
        Err(p) => *p.into_inner(),
    }
}

/// How the scans the LiDAR thread handed on ended, from the pipeline's
/// counters: each one is published, flagged (incomplete, or not decided
/// by the synchronizer) or dropped by a full queue or a failed publish.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScanLedger {
    /// Scans handed on by the LiDAR thread.
    pub assembled: u64,
    /// Published.
    pub published: u64,
    /// Incomplete, or superseded in the synchronizer before a decision.
    pub flagged: u64,
    /// Dropped by a full queue, or whose publish failed.
    pub dropped: u64,
}

impl ScanLedger {
    /// The ledger of a finished run's counters.
    pub fn of(c: &Counters) -> ScanLedger {
        ScanLedger {
            assembled: c.scans,
            published: c.published,
            flagged: c.incomplete_scans + c.scans_unsynced,
            dropped: c.scans_dropped + c.jobs_dropped + c.publish_errors,
        }
    }

    /// Scans not accounted for (0 when none was silently lost; negative
    /// would mean one was counted twice).
    pub fn unaccounted(&self) -> i128 {
        i128::from(self.assembled)
            - i128::from(self.published)
            - i128::from(self.flagged)
            - i128::from(self.dropped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lidar_counters_add_every_field() {
        let mut one = LidarCounters {
            received: 1,
            late: 2,
            incomplete_scans: 3,
            truncated: 4,
            ..LidarCounters::default()
        };
        let copy = one;
        one += &copy;
        assert_eq!(
            one,
            LidarCounters {
                received: 2,
                late: 4,
                incomplete_scans: 6,
                truncated: 8,
                ..LidarCounters::default()
            }
        );
    }

    #[test]
    fn ledger_balances_only_when_every_scan_is_counted() {
        let c = Counters {
            scans: 10,
            published: 6,
            incomplete_scans: 1,
            scans_unsynced: 1,
            scans_dropped: 1,
            jobs_dropped: 1,
            ..Counters::default()
        };
        assert_eq!(ScanLedger::of(&c).unaccounted(), 0);
        let lost = Counters { published: 5, ..c };
        assert_eq!(ScanLedger::of(&lost).unaccounted(), 1);
    }

    #[test]
    fn mismatch_message_names_both_models() {
        let m = ProductMismatch {
            product_id: 0x28,
            reported: velodyne::Model::Vlp32c,
            configured: velodyne::Model::Vlp16,
        };
        assert_eq!(
            mismatch_message(&m),
            "LiDAR packets report product 0x28 (VLP-32C) but the rig pins lidar.model = VLP-16: \
             check the rig file; decoding as VLP-16"
        );
    }

    #[test]
    fn slot_round_trips() {
        let slot: LidarSlot = Arc::default();
        let c = LidarCounters {
            foreign: 3,
            ..LidarCounters::default()
        };
        store(&slot, c);
        assert_eq!(load(&slot), c);
    }
}
