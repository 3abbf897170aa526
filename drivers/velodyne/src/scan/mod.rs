//! Scan assembly: decoded packets in, 360° scans cut at a chosen azimuth
//! and per-sector sweep events out.
//!
//! [`ScanAssembler`] is a sans-IO state machine: it is fed each packet's
//! [`PacketInfo`](crate::PacketInfo) and decoded points (already stamped on
//! the host clock) and queues finished [`Scan`]s and [`SectorSwept`] events
//! to be polled. It never reads a clock.
//!
//! Conventions (see [`azimuth`]): the cut and the sectors are given in
//! LiDAR-frame azimuth `atan2(y, x)` (counter-clockwise, 0 forward) and are
//! evaluated per point on its encoder azimuth negated, so the sweep runs
//! through decreasing frame azimuth. A scan starts with the first point
//! swept past the cut and ends with the last point before the next pass.

pub mod assembler;
pub mod azimuth;
pub mod continuity;
mod history;
pub mod sector;

pub use assembler::ScanAssembler;
pub use azimuth::{SectorError, SectorSpan};
pub use continuity::{device_time_diff_us, Arrival};
pub use sector::{SectorId, SectorSwept};

use crate::point::{MonoNs, Point};

/// How the assembler cuts and checks the stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanConfig {
    /// LiDAR-frame azimuth (degrees, `atan2(y, x)`) where a scan ends and
    /// the next begins. 180 = straight behind, the rig file's default.
    pub cut_azimuth_deg: f32,
    /// Rotation rate, if known. Without it the rate is measured from the
    /// packets (starting from 600 rpm); it predicts the sweep position
    /// across gaps in the stream.
    pub rpm: Option<f32>,
    /// Scans with fewer points are dropped (counted in
    /// [`AssemblerStats::small_scans`]) instead of emitted.
    pub min_points: usize,
    /// Packets of reordering tolerated: a scan or sector is closed only
    /// once the sweep is this many packet intervals past its end, so a
    /// packet overtaken by that many neighbours is still merged in place.
    /// 0 closes on the first point past the edge; at most
    /// [`MAX_REORDER_WINDOW`], [`DEFAULT_REORDER_WINDOW`] by default.
    pub reorder_window: u32,
    /// A jump of device time (µs) beyond which the sensor is taken to have
    /// rebooted or its clock to have stepped: the open scans are closed as
    /// incomplete and a new stretch begins.
    pub reset_threshold_us: u32,
    /// Gaps in azimuth larger than this (degrees) count as holes when
    /// computing [`Scan::azimuth_coverage_deg`]. Must be above the
    /// azimuth step between firings (0.2° at 600 rpm).
    pub hole_deg: f32,
    /// Sweep kept in the point history for sector queries, degrees.
    /// At least 360 plus the widest sector's lag behind the sweep.
    pub history_deg: f32,
}

/// Default [`ScanConfig::reorder_window`]: two packets of reordering, what a
/// switch between the sensor and the computer may cause; each holds every
/// scan and sector back by one packet interval (1.33 ms for a VLP-16).
pub const DEFAULT_REORDER_WINDOW: u32 = 2;

/// Largest [`ScanConfig::reorder_window`]: beyond it scans lag by a large
/// part of a revolution and a sector's sweep could leave the point history
/// before it is reported.
pub const MAX_REORDER_WINDOW: u32 = 16;

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            cut_azimuth_deg: 180.0,
            rpm: None,
            min_points: 1,
            reorder_window: DEFAULT_REORDER_WINDOW,
            reset_threshold_us: 2_000_000,
            hole_deg: 1.0,
            history_deg: 540.0,
        }
    }
}

/// A [`ScanConfig`] that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ScanConfigError {
    /// `cut_azimuth_deg` is NaN or infinite.
    #[error("scan config: cut_azimuth_deg = {0} is not a finite angle")]
    Cut(f32),
    /// `rpm` outside the range a Velodyne spins at.
    #[error("scan config: rpm = {0} is outside 60..=1500")]
    Rpm(f32),
    /// `hole_deg` not a positive angle below 360.
    #[error("scan config: hole_deg = {0} must be in (0, 360)")]
    Hole(f32),
    /// `reorder_window` so long that scans would lag by a large part of a
    /// revolution and sector sweeps would leave the history unreported.
    #[error(
        "scan config: reorder_window = {0} packets is above the limit of {MAX_REORDER_WINDOW}"
    )]
    ReorderWindow(u32),
    /// `history_deg` cannot hold a revolution.
    #[error("scan config: history_deg = {0} must be in [360, 3600]")]
    History(f32),
}

impl ScanConfig {
    /// Check the values.
    pub fn validate(&self) -> Result<(), ScanConfigError> {
        if !self.cut_azimuth_deg.is_finite() {
            return Err(ScanConfigError::Cut(self.cut_azimuth_deg));
        }
        if let Some(rpm) = self.rpm {
            if !(60.0..=1500.0).contains(&rpm) {
                return Err(ScanConfigError::Rpm(rpm));
            }
        }
        if self.reorder_window > MAX_REORDER_WINDOW {
            return Err(ScanConfigError::ReorderWindow(self.reorder_window));
        }
        if !(self.hole_deg > 0.0 && self.hole_deg < 360.0) {
            return Err(ScanConfigError::Hole(self.hole_deg));
        }
        if !(360.0..=3600.0).contains(&self.history_deg) {
            return Err(ScanConfigError::History(self.history_deg));
        }
        Ok(())
    }
}

/// One revolution of points, from cut to cut.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Emission order, from 0, one per emitted scan.
    pub seq: u64,
    /// Revolution on the assembler's sweep axis (the same count as
    /// [`SectorSwept::revolution`]); gaps show revolutions with no scan.
    pub revolution: i64,
    /// Points ordered by `time_ns`.
    pub points: Vec<Point>,
    /// Time of the first point.
    pub start_ns: MonoNs,
    /// Time of the last point.
    pub end_ns: MonoNs,
    /// Packets that gave at least one point (a packet across the cut counts
    /// in both scans).
    pub packets: u32,
    /// The scan ran from the cut to the next pass of the cut without a
    /// reset or flush in between: a full revolution, though lost packets
    /// may leave holes (see `lost_packets`, `azimuth_coverage_deg`). False
    /// for the first scan, the one a flush ends and those a reset cuts.
    pub complete: bool,
    /// Packets found missing while this scan was open. A lost packet that
    /// turns up later (reordered) is taken back from the scan it lands in.
    pub lost_packets: u32,
    /// Duplicate packets dropped while this scan was open.
    pub duplicates: u32,
    /// Out-of-order packets merged into this scan.
    pub reordered: u32,
    /// Packets that arrived while this scan was open but belonged (at
    /// least partly) to a scan already emitted; those points were dropped.
    pub late: u32,
    /// Degrees of the revolution with points: 360 minus every azimuth gap
    /// wider than [`ScanConfig::hole_deg`], edges included.
    pub azimuth_coverage_deg: f32,
}

/// Cumulative counters of an assembler.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssemblerStats {
    /// Packets pushed.
    pub packets: u64,
    /// Points accepted into scans.
    pub points: u64,
    /// Packets missing from the device-time sequence (net of reordered
    /// packets that filled their gap).
    pub lost_packets: u64,
    /// Duplicate packets dropped.
    pub duplicates: u64,
    /// Out-of-order packets merged into an open scan.
    pub reordered: u64,
    /// Out-of-order packets whose scan had been emitted; their points were
    /// dropped (disjoint from `reordered`).
    pub late: u64,
    /// Points dropped as late.
    pub late_points: u64,
    /// New stretches of device time: jumps beyond the reset threshold, and
    /// confirmed steps back below it.
    pub resets: u64,
    /// Of those, the ones where device time went back (a sensor reboot, a
    /// looped or concatenated recording).
    pub steps_back: u64,
    /// Points dropped for a non-finite azimuth.
    pub invalid_points: u64,
    /// Scans emitted.
    pub scans: u64,
    /// Of which not complete.
    pub incomplete_scans: u64,
    /// Scans dropped for having fewer than `min_points`.
    pub small_scans: u64,
    /// Sector-swept events emitted.
    pub sector_sweeps: u64,
}
