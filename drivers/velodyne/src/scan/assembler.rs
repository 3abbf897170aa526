//! The scan assembler state machine.
//!
//! Each point is placed on the unwrapped sweep axis `u` (see
//! [`super::azimuth`]): its phase past the cut plus the multiple of 360°
//! that puts it nearest to where the sweep is predicted to be. The
//! prediction is the previous point, or for a packet's first point the head
//! packet's position advanced by the device-time gap at the measured
//! rotation rate, which keeps long gaps and reordered packets on the right
//! revolution. `floor(u / 360)` is the point's revolution and so its scan.
//!
//! At most two scans are open: the current one and, while the sweep is
//! within the reorder window past the cut, the next one. Points are routed
//! individually, so a packet across the cut is split exactly at it.

use std::collections::VecDeque;

use super::azimuth::{norm360, SectorError, SectorSpan};
use super::continuity::{packet_interval_ns, Arrival, Continuity};
use super::history::History;
use super::sector::{SectorId, SectorSwept, SectorTable};
use super::{AssemblerStats, Scan, ScanConfig, ScanConfigError};
use crate::packet::PacketInfo;
use crate::point::Point;

/// Degrees per µs at `rpm`.
fn rate_of_rpm(rpm: f64) -> f64 {
    rpm * 360.0 / 60e6
}

/// Measured rates outside what a Velodyne can spin at are noise.
const MIN_RATE: f64 = 60.0 * 360.0 / 60e6;
const MAX_RATE: f64 = 1500.0 * 360.0 / 60e6;
/// Weight of a new rate sample.
const RATE_GAIN: f64 = 0.05;
/// Spare vectors kept for scans.
const POOL_MAX: usize = 4;

/// Where the newest packet put the sweep.
#[derive(Debug, Clone, Copy)]
struct Head {
    toh_us: u32,
    first_u: f64,
    last_u: f64,
}

#[derive(Debug)]
struct OpenScan {
    revolution: i64,
    points: Vec<Point>,
    packets: u32,
    opened_at_cut: bool,
    lost: u32,
    duplicates: u32,
    reordered: u32,
    late: u32,
}

/// Which open scan a run of points goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Current,
    Next,
    Late,
}

/// Cuts a stream of decoded packets into scans and reports sector sweeps.
///
/// Feed every packet with [`push`](Self::push), then drain
/// [`poll_scan`](Self::poll_scan) and
/// [`poll_sector_swept`](Self::poll_sector_swept). Points must be stamped
/// on the host clock and be in firing order within a packet. Hand emitted
/// scans back with [`recycle`](Self::recycle) to keep the steady state free
/// of allocation.
#[derive(Debug)]
pub struct ScanAssembler {
    config: ScanConfig,
    cut_encoder_deg: f64,
    continuity: Continuity,
    rate_deg_per_us: f64,
    head: Option<Head>,
    /// Sweep position of the first point of the current stretch (since
    /// start, flush or reset); sweeps are complete only after it.
    stretch_start_u: f64,
    current: Option<OpenScan>,
    next: Option<OpenScan>,
    /// The revolution of the last scan closed at the cut in this stretch.
    closed_revolution: Option<i64>,
    seq: u64,
    ready: VecDeque<Scan>,
    events: VecDeque<SectorSwept>,
    pool: Vec<Vec<Point>>,
    last_scan_len: usize,
    history: History,
    sectors: SectorTable,
    stats: AssemblerStats,
    /// Sweep positions of the packet being pushed.
    us: Vec<f64>,
    margin_deg: f64,
}

impl ScanAssembler {
    /// An assembler with `config`.
    pub fn new(config: ScanConfig) -> Result<Self, ScanConfigError> {
        config.validate()?;
        Ok(ScanAssembler {
            cut_encoder_deg: super::azimuth::frame_to_encoder_deg(f64::from(
                config.cut_azimuth_deg,
            )),
            continuity: Continuity::new(config.reset_threshold_us),
            rate_deg_per_us: rate_of_rpm(config.rpm.map_or(600.0, f64::from)),
            config,
            head: None,
            stretch_start_u: 0.0,
            current: None,
            next: None,
            closed_revolution: None,
            seq: 0,
            ready: VecDeque::new(),
            events: VecDeque::new(),
            pool: Vec::new(),
            last_scan_len: 0,
            history: History::default(),
            sectors: SectorTable::default(),
            stats: AssemblerStats::default(),
            us: Vec::new(),
            margin_deg: 0.0,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ScanConfig {
        &self.config
    }

    /// Cumulative counters.
    pub fn stats(&self) -> &AssemblerStats {
        &self.stats
    }

    /// Points held in the rolling history for sector queries: bounded by
    /// `history_deg` of sweep, whatever device time does.
    pub fn history_len(&self) -> usize {
        self.history.len()
    }

    /// Rotation rate in use (configured or measured), rpm.
    pub fn rpm(&self) -> f64 {
        self.rate_deg_per_us * 60e6 / 360.0
    }

    /// Watch the frame-azimuth sector `[min_deg, max_deg]` (counter-clockwise
    /// from `min` to `max`, may wrap across ±180°): from now on a
    /// [`SectorSwept`] is queued each time the sweep leaves it.
    pub fn register_sector(&mut self, min_deg: f32, max_deg: f32) -> Result<SectorId, SectorError> {
        let span = SectorSpan::new(min_deg, max_deg)?;
        Ok(self.sectors.register(span, self.cut_encoder_deg))
    }

    /// Take the next finished scan.
    pub fn poll_scan(&mut self) -> Option<Scan> {
        self.ready.pop_front()
    }

    /// Take the next sector-swept event, in the order the sweep left the
    /// sectors.
    pub fn poll_sector_swept(&mut self) -> Option<SectorSwept> {
        self.events.pop_front()
    }

    /// Give a scan's point buffer back for reuse.
    pub fn recycle(&mut self, scan: Scan) {
        if self.pool.len() < POOL_MAX {
            let mut v = scan.points;
            v.clear();
            self.pool.push(v);
        }
    }

    /// Feed one packet: its header and its decoded points. Returns how the
    /// packet related to the stream; finished scans and sector sweeps are
    /// queued for polling.
    pub fn push(&mut self, info: &PacketInfo, points: &[Point]) -> Arrival {
        self.stats.packets += 1;
        let arrival = self.continuity.classify(info);
        let interval_us = packet_interval_ns(info) as f64 / 1000.0;
        self.margin_deg =
            f64::from(self.config.reorder_window) * interval_us * self.rate_deg_per_us;

        // Where the packet's first point is expected on the sweep axis;
        // `None` starts a new stretch on a fresh revolution.
        let predicted = match (arrival, self.head) {
            (Arrival::Duplicate, _) => {
                self.stats.duplicates += 1;
                if let Some(s) = self.current.as_mut() {
                    s.duplicates += 1;
                }
                return arrival;
            }
            (Arrival::Reset { dt_us }, _) => {
                self.stats.resets += 1;
                if dt_us < 0 {
                    self.stats.steps_back += 1;
                }
                self.end_stretch();
                None
            }
            (Arrival::First, _) | (_, None) => {
                self.end_stretch();
                None
            }
            (Arrival::InOrder { dt_us, lost }, Some(h)) => {
                self.stats.lost_packets += lost;
                Some(h.first_u + dt_us as f64 * self.rate_deg_per_us)
            }
            (Arrival::Reordered { dt_us, filled_gap }, Some(h)) => {
                if filled_gap {
                    self.stats.lost_packets = self.stats.lost_packets.saturating_sub(1);
                }
                Some(h.first_u + dt_us as f64 * self.rate_deg_per_us)
            }
        };

        let (first_u, last_u) = self.unwrap_points(points, predicted);
        if predicted.is_none() {
            self.history.start_stretch();
            if let Some(u) = first_u {
                self.stretch_start_u = u;
            }
        }
        let late_points = self.route(arrival, points);

        let advances = !matches!(arrival, Arrival::Reordered { .. });
        if advances {
            self.advance_head(info, arrival, predicted, first_u, last_u);
        }
        if late_points > 0 {
            self.stats.late += 1;
            self.stats.late_points += late_points;
            if let Some(s) = self.current.as_mut() {
                s.late += 1;
            }
        } else if matches!(arrival, Arrival::Reordered { .. }) {
            self.stats.reordered += 1;
        }
        if advances {
            self.close_passed();
        }
        self.poll_sectors(self.margin_deg);
        if let Some(h) = self.head {
            self.history
                .evict_before(h.last_u - f64::from(self.config.history_deg));
        }
        arrival
    }

    /// End of stream (or pause): queue the open scans, flagged incomplete
    /// unless the sweep had already passed their end, and any sector sweep
    /// already over. The next packet starts a new stretch.
    pub fn flush(&mut self) {
        self.end_stretch();
        self.continuity.restart();
    }

    /// The points of the most recent complete sweep of the frame-azimuth
    /// sector `[min_deg, max_deg]`, in time order, whatever the cut. The
    /// sector need not be registered. `out` is cleared first; the sweep's
    /// revolution is returned.
    pub fn sector_points_into(
        &self,
        min_deg: f32,
        max_deg: f32,
        out: &mut Vec<Point>,
    ) -> Result<i64, SectorError> {
        out.clear();
        let span = SectorSpan::new(min_deg, max_deg)?;
        let not_swept = SectorError::NotSwept { min_deg, max_deg };
        let head = self.head.ok_or(not_swept)?;
        let enter = span.enter_phase_deg(self.cut_encoder_deg);
        let width = span.width_deg();
        let revolution = ((head.last_u - self.margin_deg - width - enter) / 360.0).floor() as i64;
        let lo = revolution as f64 * 360.0 + enter;
        let known_from = self
            .history
            .front_u()
            .map_or(f64::INFINITY, |f| f.max(self.stretch_start_u));
        if lo < known_from {
            return Err(not_swept);
        }
        self.history.for_each_in(lo, lo + width, |p| out.push(*p));
        Ok(revolution)
    }

    /// [`sector_points_into`](Self::sector_points_into) into a new vector.
    pub fn sector_points(&self, min_deg: f32, max_deg: f32) -> Result<Vec<Point>, SectorError> {
        let mut out = Vec::new();
        self.sector_points_into(min_deg, max_deg, &mut out)?;
        Ok(out)
    }

    /// The points of the sweep an event reported, in time order, copied
    /// into `out` (cleared first). Fails once they have left the history
    /// (about `history_deg − 360` degrees of sweep after the event).
    pub fn swept_points_into(
        &self,
        event: &SectorSwept,
        out: &mut Vec<Point>,
    ) -> Result<usize, SectorError> {
        out.clear();
        let (lo, hi) = self.sectors.interval(event.sector, event.revolution)?;
        if self.history.front_u().is_none_or(|f| f > lo) {
            return Err(SectorError::Evicted {
                revolution: event.revolution,
            });
        }
        self.history.for_each_in(lo, hi, |p| out.push(*p));
        Ok(out.len())
    }

    /// Fill `self.us` with each point's sweep position (NaN for points
    /// without a usable azimuth); return the first and last valid one.
    fn unwrap_points(
        &mut self,
        points: &[Point],
        predicted: Option<f64>,
    ) -> (Option<f64>, Option<f64>) {
        self.us.clear();
        let base = self
            .head
            .map_or(0.0, |h| ((h.last_u / 360.0).floor() + 1.0) * 360.0);
        // Points move a fraction of a degree apart, so each is unwrapped
        // against the previous one by keeping the revolution base and
        // turning it when the phase jumps by more than half a turn.
        let mut base_prev: Option<(f64, f64)> = None;
        let (mut first, mut last) = (None, None);
        for p in points {
            let az = f64::from(p.azimuth_deg);
            if !az.is_finite() {
                self.stats.invalid_points += 1;
                self.us.push(f64::NAN);
                continue;
            }
            let phase = norm360(az - self.cut_encoder_deg);
            let turn = match (base_prev, predicted) {
                (Some((turn, prev)), _) => {
                    if phase - prev < -180.0 {
                        turn + 360.0
                    } else if phase - prev > 180.0 {
                        turn - 360.0
                    } else {
                        turn
                    }
                }
                (None, Some(r)) => 360.0 * ((r - phase) / 360.0).round(),
                (None, None) => base,
            };
            base_prev = Some((turn, phase));
            let u = turn + phase;
            first.get_or_insert(u);
            last = Some(u);
            self.us.push(u);
        }
        (first, last)
    }

    /// Put each point into its scan and the history. Returns the number of
    /// points dropped as late.
    fn route(&mut self, arrival: Arrival, points: &[Point]) -> u64 {
        let us = std::mem::take(&mut self.us);
        let mut late = 0u64;
        // The open scan that took the packet's first point: it carries the
        // packet's continuity findings.
        let mut landed: Option<i64> = None;
        let mut touched = [false; 2];
        let mut i = 0;
        while i < points.len() {
            if !us[i].is_finite() {
                i += 1;
                continue;
            }
            let revolution = (us[i] / 360.0).floor() as i64;
            let mut j = i + 1;
            while j < points.len()
                && us[j].is_finite()
                && (us[j] / 360.0).floor() as i64 == revolution
            {
                j += 1;
            }
            let slot = self.slot_for(revolution, &mut touched);
            let scan = match slot {
                Slot::Late => None,
                Slot::Current => self.current.as_mut(),
                Slot::Next => self.next.as_mut(),
            };
            match scan {
                None => late += (j - i) as u64,
                Some(scan) => {
                    insert_sorted(&mut scan.points, &points[i..j]);
                    self.history.insert_run(&points[i..j], &us[i..j]);
                    self.stats.points += (j - i) as u64;
                    let k = usize::from(slot == Slot::Next);
                    if !touched[k] {
                        touched[k] = true;
                        scan.packets += 1;
                    }
                    landed.get_or_insert(scan.revolution);
                }
            }
            i = j;
        }
        self.us = us;
        let target = landed.or(self.current.as_ref().map(|c| c.revolution));
        if let Some(scan) = [self.current.as_mut(), self.next.as_mut()]
            .into_iter()
            .flatten()
            .find(|s| Some(s.revolution) == target)
        {
            match arrival {
                Arrival::InOrder { lost, .. } => {
                    let lost = u32::try_from(lost).unwrap_or(u32::MAX);
                    scan.lost = scan.lost.saturating_add(lost);
                }
                Arrival::Reordered { filled_gap, .. } => {
                    if filled_gap {
                        scan.lost = scan.lost.saturating_sub(1);
                    }
                    if late == 0 {
                        scan.reordered += 1;
                    }
                }
                Arrival::First | Arrival::Duplicate | Arrival::Reset { .. } => {}
            }
        }
        late
    }

    /// The open scan for `revolution`, opening or closing scans as needed.
    fn slot_for(&mut self, revolution: i64, touched: &mut [bool; 2]) -> Slot {
        let Some(current) = self.current.as_ref() else {
            self.current = Some(self.open(revolution));
            return Slot::Current;
        };
        let k = current.revolution;
        if revolution == k {
            Slot::Current
        } else if revolution < k {
            Slot::Late
        } else if revolution == k + 1 {
            if self.next.is_none() {
                self.next = Some(self.open(revolution));
            }
            Slot::Next
        } else {
            // The sweep jumped over a whole revolution (a long hole): both
            // open scans are over.
            if let Some(c) = self.current.take() {
                self.close(c, true);
            }
            if let Some(n) = self.next.take() {
                self.close(n, true);
            }
            self.current = Some(self.open(revolution));
            *touched = [false; 2];
            Slot::Current
        }
    }

    fn open(&mut self, revolution: i64) -> OpenScan {
        let opened_at_cut = self.closed_revolution == Some(revolution - 1)
            || self
                .current
                .as_ref()
                .is_some_and(|c| c.revolution == revolution - 1);
        let points = self
            .pool
            .pop()
            .unwrap_or_else(|| Vec::with_capacity(self.last_scan_len + self.last_scan_len / 8));
        OpenScan {
            revolution,
            points,
            packets: 0,
            opened_at_cut,
            lost: 0,
            duplicates: 0,
            reordered: 0,
            late: 0,
        }
    }

    fn advance_head(
        &mut self,
        info: &PacketInfo,
        arrival: Arrival,
        predicted: Option<f64>,
        first_u: Option<f64>,
        last_u: Option<f64>,
    ) {
        match (first_u, last_u) {
            (Some(first_u), Some(last_u)) => {
                if let (Arrival::InOrder { dt_us, lost: 0 }, Some(h)) = (arrival, self.head) {
                    if dt_us > 0 && self.config.rpm.is_none() {
                        let sample = (first_u - h.first_u) / dt_us as f64;
                        if (MIN_RATE..=MAX_RATE).contains(&sample) {
                            self.rate_deg_per_us += RATE_GAIN * (sample - self.rate_deg_per_us);
                        }
                    }
                }
                self.head = Some(Head {
                    toh_us: info.toh_us,
                    first_u,
                    last_u,
                });
            }
            _ => {
                // No usable point: the sweep still moved as predicted.
                if let (Some(u), Some(h)) = (predicted, self.head.as_mut()) {
                    h.toh_us = info.toh_us;
                    h.first_u = u;
                    h.last_u = u;
                }
            }
        }
    }

    /// Close every open scan the head is a reorder window past.
    fn close_passed(&mut self) {
        let Some(head) = self.head else {
            return;
        };
        while let Some(c) = self.current.as_ref() {
            let end = (c.revolution + 1) as f64 * 360.0;
            if head.last_u < end + self.margin_deg {
                break;
            }
            if let Some(c) = self.current.take() {
                self.close(c, true);
            }
            self.current = self.next.take();
        }
    }

    fn poll_sectors(&mut self, margin: f64) {
        let Some(head) = self.head else {
            return;
        };
        let known_from = self
            .history
            .front_u()
            .map_or(self.stretch_start_u, |f| f.max(self.stretch_start_u));
        let before = self.events.len();
        self.sectors.poll_due(
            head.last_u,
            margin,
            known_from,
            &self.history,
            &mut self.events,
        );
        self.stats.sector_sweeps += (self.events.len() - before) as u64;
    }

    /// Close the stretch: report what is over and queue the open scans.
    fn end_stretch(&mut self) {
        self.poll_sectors(0.0);
        self.sectors.restart();
        let head_u = self.head.map_or(f64::NEG_INFINITY, |h| h.last_u);
        for scan in [self.current.take(), self.next.take()]
            .into_iter()
            .flatten()
        {
            let passed = head_u >= (scan.revolution + 1) as f64 * 360.0;
            self.close(scan, passed);
        }
        self.closed_revolution = None;
    }

    fn close(&mut self, scan: OpenScan, at_cut: bool) {
        if at_cut {
            self.closed_revolution = Some(scan.revolution);
        }
        let (Some(first), Some(last)) = (scan.points.first(), scan.points.last()) else {
            if self.pool.len() < POOL_MAX {
                self.pool.push(scan.points);
            }
            return;
        };
        if scan.points.len() < self.config.min_points {
            self.stats.small_scans += 1;
            let mut v = scan.points;
            v.clear();
            if self.pool.len() < POOL_MAX {
                self.pool.push(v);
            }
            return;
        }
        let complete = scan.opened_at_cut && at_cut;
        let out = Scan {
            seq: self.seq,
            revolution: scan.revolution,
            start_ns: first.time_ns,
            end_ns: last.time_ns,
            packets: scan.packets,
            complete,
            lost_packets: scan.lost,
            duplicates: scan.duplicates,
            reordered: scan.reordered,
            late: scan.late,
            azimuth_coverage_deg: coverage_deg(
                &scan.points,
                self.cut_encoder_deg,
                f64::from(self.config.hole_deg),
            ),
            points: scan.points,
        };
        self.seq += 1;
        self.stats.scans += 1;
        if !complete {
            self.stats.incomplete_scans += 1;
        }
        self.last_scan_len = out.points.len();
        self.ready.push_back(out);
    }
}

/// Append a time-ordered run, keeping `v` ordered by time: a run older than
/// the newest point (a reordered packet) is moved to where it belongs.
fn insert_sorted(v: &mut Vec<Point>, run: &[Point]) {
    let Some(first) = run.first() else {
        return;
    };
    if v.last().is_none_or(|l| l.time_ns <= first.time_ns) {
        v.extend_from_slice(run);
    } else {
        let at = v.partition_point(|p| p.time_ns <= first.time_ns);
        v.extend_from_slice(run);
        v[at..].rotate_right(run.len());
    }
}

/// 360° minus the azimuth gaps wider than `hole_deg`, scanning the points
/// in time order from the cut round to the cut.
fn coverage_deg(points: &[Point], cut_encoder_deg: f64, hole_deg: f64) -> f32 {
    let mut holes = 0.0;
    let mut reached = 0.0;
    for p in points {
        let phase = norm360(f64::from(p.azimuth_deg) - cut_encoder_deg);
        if phase > reached {
            if phase - reached > hole_deg {
                holes += phase - reached;
            }
            reached = phase;
        }
    }
    if 360.0 - reached > hole_deg {
        holes += 360.0 - reached;
    }
    (360.0 - holes) as f32
}
