//! Per-stage latency histograms and counters of a running pipeline.
//!
//! Every stage thread records into the shared [`PipelineStats`]; the
//! heartbeat and the final [`Summary`](super::Summary) read snapshots.
//! [`Histogram`] is the `hdrhistogram` crate's (the HdrHistogram port the
//! Rust ecosystem uses) at two significant digits: quantiles within 1 %,
//! fixed memory decided at creation, no allocation per sample. Around it
//! this module keeps the exact sum, minimum and maximum, which HDR only
//! gives to its bucket's precision, so a summary's `max` is the value seen.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Largest value a histogram resolves, ns (one hour); larger values are
/// counted in its top bucket (their exact maximum is still kept).
const HIGHEST_NS: u64 = 3_600_000_000_000;

/// Significant decimal digits of every bucket: ≤ 1 % relative error.
const SIGNIFICANT_DIGITS: u8 = 2;

/// A histogram of nanosecond values.
#[derive(Clone, Debug)]
pub struct Histogram {
    hdr: hdrhistogram::Histogram<u64>,
    sum: u128,
    min: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        // The bounds are constants inside HDR's limits (1 ≤ low, high ≥
        // 2·low, 0..=5 digits), so creation cannot fail at run time; the
        // unit test `default_bounds_are_valid` checks them.
        let hdr = hdrhistogram::Histogram::new_with_bounds(1, HIGHEST_NS, SIGNIFICANT_DIGITS)
            .expect("constant bounds within HDR's limits (test default_bounds_are_valid)");
        Histogram {
            hdr,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }
}

impl Histogram {
    /// Records one value.
    pub fn record(&mut self, v: u64) {
        self.hdr.saturating_record(v);
        self.sum += u128::from(v);
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.hdr.len()
    }

    /// Largest value recorded (0 when empty).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Smallest value recorded (0 when empty).
    pub fn min(&self) -> u64 {
        if self.count() == 0 {
            0
        } else {
            self.min
        }
    }

    /// Mean (0 when empty).
    pub fn mean(&self) -> f64 {
        match self.count() {
            0 => 0.0,
            n => self.sum as f64 / n as f64,
        }
    }

    /// The value below which a fraction `q` (0..=1) of the values lie, to
    /// the histogram's precision and clamped to the observed range. 0 when
    /// empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count() == 0 {
            return 0;
        }
        let v = self.hdr.value_at_quantile(q.clamp(0.0, 1.0));
        self.hdr.median_equivalent(v).clamp(self.min, self.max)
    }

    /// Adds another histogram's values.
    pub fn merge(&mut self, other: &Histogram) {
        // Same bounds on both sides (every histogram is made by `default`),
        // so adding never needs to resize and cannot fail; saturate anyway.
        for v in other.hdr.iter_recorded() {
            self.hdr
                .saturating_record_n(v.value_iterated_to(), v.count_at_value());
        }
        self.sum += other.sum;
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// p50, p99 and max in one value.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count(),
            p50_ns: self.quantile(0.5),
            p99_ns: self.quantile(0.99),
            max_ns: self.max,
        }
    }
}

/// The few numbers of a histogram an operator reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LatencySummary {
    /// Values.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Largest, ns.
    pub max_ns: u64,
}

impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "n={} p50={:.3}ms p99={:.3}ms max={:.3}ms",
            self.count,
            self.p50_ns as f64 / 1e6,
            self.p99_ns as f64 / 1e6,
            self.max_ns as f64 / 1e6
        )
    }
}

/// The pipeline's stages, each with a latency histogram.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Scan end (last point's time) → scan handed to the synchronizer.
    ScanToSync,
    /// Scan end → every camera decided.
    ScanToDecided,
    /// One JPEG/YUYV decode into the sample.
    Decode,
    /// One camera's fusion (project, z-buffer, cloud).
    Fuse,
    /// Scan end → fused sample sent.
    ScanToPublish,
    /// A camera's sector swept → its view decided (waiting for the frame).
    ViewWait,
    /// A view decided → its sample sent (decode, fusion, send).
    ViewPublish,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; 7] = [
        Stage::ScanToSync,
        Stage::ScanToDecided,
        Stage::Decode,
        Stage::Fuse,
        Stage::ScanToPublish,
        Stage::ViewWait,
        Stage::ViewPublish,
    ];

    /// Short name for logs and CSV.
    pub fn name(self) -> &'static str {
        match self {
            Stage::ScanToSync => "scan_to_sync",
            Stage::ScanToDecided => "scan_to_decided",
            Stage::Decode => "decode",
            Stage::Fuse => "fuse",
            Stage::ScanToPublish => "scan_to_publish",
            Stage::ViewWait => "view_wait",
            Stage::ViewPublish => "view_publish",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Counters of a running pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Datagrams received from the LiDAR source.
    pub packets: u64,
    /// Datagrams the LiDAR stream rejected (malformed, bad timestamp).
    pub bad_packets: u64,
    /// Scans assembled (complete or not).
    pub scans: u64,
    /// Scans not synchronized because they were incomplete (first scan,
    /// resets, end of stream).
    pub incomplete_scans: u64,
    /// Scans dropped because the synchronizer's queue was full.
    pub scans_dropped: u64,
    /// Complete scans the synchronizer never decided (superseded by a
    /// newer scan, or rejected by it).
    pub scans_unsynced: u64,
    /// Camera frames seen by the synchronizer.
    pub frames: u64,
    /// Frame stamps dropped because the synchronizer's queue was full.
    pub frames_dropped: u64,
    /// Frames the synchronizer rejected (out of order).
    pub frames_rejected: u64,
    /// Synchronized scans dropped because the fusion queue was full.
    pub jobs_dropped: u64,
    /// Fused frames published.
    pub published: u64,
    /// Chosen frames that could not be decoded (overwritten or corrupt).
    pub decode_errors: u64,
    /// Fusion or publishing failures.
    pub publish_errors: u64,
    /// Camera decisions that were `Fresh`.
    pub fresh: u64,
    /// Camera decisions that were `Late`.
    pub late: u64,
    /// Camera decisions that were `Missing`.
    pub missing: u64,
    /// Events not delivered because the event channel was full.
    pub events_dropped: u64,
    /// Per-camera streaming views sent (all cameras).
    pub views_published: u64,
    /// Sector-swept events dropped because the view stage's queue was full.
    pub sectors_dropped: u64,
    /// Fused-frame cameras whose chosen frame was already decoded for its
    /// streaming view (no second decode at scan end).
    pub decodes_shared: u64,
    /// Streaming views whose image was copied from the fused frame's decode
    /// (a sector ending after the scan's cut) instead of decoded again.
    pub view_decodes_shared: u64,
    /// Messages queued for the MCAP recording.
    pub mcap_messages: u64,
    /// Messages the MCAP recording could not take (queue full, recording
    /// stopped on an error, image gone from its ring).
    pub mcap_dropped: u64,
    /// Messages handed to the ROS 2 (DDS) publisher.
    pub ros2_messages: u64,
    /// Messages the ROS 2 publisher dropped: replaced in their topic's
    /// slot by a newer one before they were written.
    pub ros2_dropped: u64,
    /// Ego-motion samples the core refused (not finite, older than their
    /// source's newest).
    pub motion_rejected: u64,
    /// Views and fused frames sent with motion compensation.
    pub jobs_compensated: u64,
    /// Views and fused frames sent uncompensated although compensation is
    /// on: no motion source covered their times.
    pub jobs_uncompensated: u64,
}

macro_rules! atomic_counters {
    ($($f:ident),* $(,)?) => {
        #[derive(Debug, Default)]
        struct AtomicCounters { $($f: AtomicU64,)* }
        impl AtomicCounters {
            fn snapshot(&self) -> Counters {
                Counters { $($f: self.$f.load(Ordering::Relaxed),)* }
            }
        }
        /// Which counter to bump.
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        #[allow(non_camel_case_types, missing_docs)]
        pub enum Counter { $($f,)* }
        impl PipelineStats {
            fn counter(&self, c: Counter) -> &AtomicU64 {
                match c { $(Counter::$f => &self.counters.$f,)* }
            }
        }
    };
}

atomic_counters!(
    packets,
    bad_packets,
    scans,
    incomplete_scans,
    scans_dropped,
    scans_unsynced,
    frames,
    frames_dropped,
    frames_rejected,
    jobs_dropped,
    published,
    decode_errors,
    publish_errors,
    fresh,
    late,
    missing,
    events_dropped,
    views_published,
    sectors_dropped,
    decodes_shared,
    view_decodes_shared,
    mcap_messages,
    mcap_dropped,
    ros2_messages,
    ros2_dropped,
    motion_rejected,
    jobs_compensated,
    jobs_uncompensated,
);

/// Shared statistics: atomics for counters, a mutex per histogram (each is
/// touched a few times per scan, so contention is nil).
#[derive(Debug)]
pub struct PipelineStats {
    counters: AtomicCounters,
    histograms: Vec<Mutex<Histogram>>,
    per_camera_frames: Vec<AtomicU64>,
    /// The real-time shell's ego-motion state, for the heartbeat (set once
    /// at start when an input or the estimator is configured).
    motion: std::sync::OnceLock<Arc<super::motion_status::MotionSlot>>,
}

impl PipelineStats {
    /// Statistics for `cameras` cameras.
    pub fn new(cameras: usize) -> PipelineStats {
        PipelineStats {
            counters: AtomicCounters::default(),
            histograms: Stage::ALL
                .iter()
                .map(|_| Mutex::new(Histogram::default()))
                .collect(),
            per_camera_frames: (0..cameras).map(|_| AtomicU64::new(0)).collect(),
            motion: std::sync::OnceLock::new(),
        }
    }

    /// Where the heartbeat reads the ego-motion state from.
    pub(super) fn set_motion(&self, slot: Arc<super::motion_status::MotionSlot>) {
        let _ = self.motion.set(slot);
    }

    /// The ego-motion part of the STATUS line at `now_ns`, if configured.
    pub fn motion_status(&self, now_ns: u64) -> Option<super::motion_status::MotionStatus> {
        self.motion.get().and_then(|m| m.status(now_ns))
    }

    /// Adds `n` to a counter.
    pub fn add(&self, c: Counter, n: u64) {
        self.counter(c).fetch_add(n, Ordering::Relaxed);
    }

    /// Adds 1 to a counter.
    pub fn bump(&self, c: Counter) {
        self.add(c, 1);
    }

    /// Counts a frame of `camera`.
    pub fn camera_frame(&self, camera: usize) {
        if let Some(a) = self.per_camera_frames.get(camera) {
            a.fetch_add(1, Ordering::Relaxed);
        }
        self.bump(Counter::frames);
    }

    /// Frames seen per camera.
    pub fn camera_frames(&self) -> Vec<u64> {
        self.per_camera_frames
            .iter()
            .map(|a| a.load(Ordering::Relaxed))
            .collect()
    }

    /// Records a latency of `stage`.
    pub fn record(&self, stage: Stage, ns: u64) {
        // A poisoned histogram only means a panicking recorder; its data is
        // still plain numbers.
        let mut h = match self.histograms[stage.index()].lock() {
            Ok(h) => h,
            Err(p) => p.into_inner(),
        };
        h.record(ns);
    }

    /// A copy of one stage's histogram.
    pub fn histogram(&self, stage: Stage) -> Histogram {
        match self.histograms[stage.index()].lock() {
            Ok(h) => h.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// The counters now.
    pub fn counters(&self) -> Counters {
        self.counters.snapshot()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_bounds_are_valid() {
        assert!(
            hdrhistogram::Histogram::<u64>::new_with_bounds(1, HIGHEST_NS, SIGNIFICANT_DIGITS)
                .is_ok()
        );
        let mut h = Histogram::default();
        h.record(0);
        h.record(u64::MAX);
        assert_eq!((h.count(), h.min(), h.max()), (2, 0, u64::MAX));
    }

    #[test]
    fn quantiles_within_one_percent() {
        let mut h = Histogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1_000);
        }
        let p50 = h.quantile(0.5) as f64;
        let p99 = h.quantile(0.99) as f64;
        assert!((p50 / 5_000_000.0 - 1.0).abs() < 0.01, "p50 {p50}");
        assert!((p99 / 9_900_000.0 - 1.0).abs() < 0.01, "p99 {p99}");
        assert_eq!(h.max(), 10_000_000);
        assert_eq!(h.min(), 1_000);
        assert_eq!(Histogram::default().quantile(0.5), 0);
    }

    #[test]
    fn counters_and_merge() {
        let s = PipelineStats::new(2);
        s.bump(Counter::scans);
        s.add(Counter::packets, 5);
        s.camera_frame(1);
        let c = s.counters();
        assert_eq!((c.scans, c.packets, c.frames), (1, 5, 1));
        assert_eq!(s.camera_frames(), vec![0, 1]);
        let mut a = Histogram::default();
        a.record(10);
        let mut b = Histogram::default();
        b.record(1000);
        a.merge(&b);
        assert_eq!((a.count(), a.min(), a.max()), (2, 10, 1000));
    }
}
