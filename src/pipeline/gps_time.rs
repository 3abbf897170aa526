//! GPS time from the LiDAR's position packets (UDP 8308): the sensor's
//! PPS lock, the last NMEA time it echoed, and the offset of its GPS clock
//! from this host's, and — with `time_source = "gps"` — the
//! CLOCK_MONOTONIC → UTC mapping of exported stamps taken from it.
//!
//! [`GpsTracker`] is the sans-IO core: fed position packets with their
//! monotonic arrival, asked for its [`GpsState`] at `now`; a tracker that
//! heard nothing within its staleness deadline says so rather than
//! repeating an old lock. [`ExportClock`] is what the ROS outputs stamp
//! with: the host mapping until, with `time_source = "gps"`, the tracker
//! reports a locked PPS with an RMC date; from then on the GPS mapping.
//!
//! GPS time of a packet: the top of the hour from the RMC sentence's date
//! and time plus the packet's own µs-past-the-hour stamp (which a
//! PPS-locked sensor counts on GPS time). Mapped to monotonic through the
//! packet's kernel arrival time: the arrival is later than the stamp by
//! the link and stack delay, never earlier, so the largest
//! `gps − arrival` of the recent packets is the least delayed estimate.
//!
//! The mapping is fixed once chosen (like the host's, measured once at the
//! start): a recording's metadata then holds the one offset every stamp
//! after it was made with, and the monotonic time of every message stays
//! recoverable exactly.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use velodyne::position::{Nmea, PositionError, PositionPacket, PpsStatus};

use crate::export::UtcMapping;

/// Where exported UTC stamps come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TimeSource {
    /// CLOCK_REALTIME of this host (NTP/PTP disciplined, or not).
    #[default]
    Host,
    /// The LiDAR's GPS time while its PPS is locked; the host clock until
    /// it is.
    Gps,
}

impl TimeSource {
    /// The config file's word for it.
    pub fn name(self) -> &'static str {
        match self {
            TimeSource::Host => "host",
            TimeSource::Gps => "gps",
        }
    }
}

impl std::str::FromStr for TimeSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "host" => Ok(TimeSource::Host),
            "gps" => Ok(TimeSource::Gps),
            other => Err(format!(
                "`{other}` is not a time source; use \"host\" or \"gps\""
            )),
        }
    }
}

/// Default UDP port of the position packets.
pub const DEFAULT_POSITION_PORT: u16 = velodyne::position::POSITION_PORT;

/// How long a GPS state holds without a new position packet. A VLP-16
/// sends several a second; three seconds without one is a lost link or a
/// sensor set not to send them, not jitter.
pub const DEFAULT_STALE_AFTER: Duration = Duration::from_secs(3);

/// Recent `gps − arrival` samples the offset is the largest of: a few
/// seconds of packets, so a slow drift of the host clock still shows.
const OFFSET_WINDOW: usize = 32;

/// What the position packets say, at some `now`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpsState {
    /// The last packet's PPS status; `None` when no valid position packet
    /// arrived within the staleness deadline.
    pub pps: Option<PpsStatus>,
    /// UTC of the last RMC sentence (its date and time), ns since the Unix
    /// epoch, within the deadline.
    pub nmea_utc_ns: Option<i64>,
    /// GPS time − CLOCK_MONOTONIC, ns: while the PPS is locked and the
    /// sentence carries a date.
    pub gps_minus_monotonic_ns: Option<i64>,
    /// GPS time − this host's CLOCK_REALTIME, ns (same conditions).
    pub gps_minus_host_ns: Option<i64>,
    /// Valid position packets so far.
    pub packets: u64,
    /// Rejected position packets so far (wrong size, bad stamp, bad NMEA).
    pub bad_packets: u64,
}

impl GpsState {
    /// Locked PPS with a usable GPS time.
    pub fn locked(&self) -> bool {
        self.pps == Some(PpsStatus::Locked) && self.gps_minus_monotonic_ns.is_some()
    }

    /// The GPS mapping of monotonic time onto UTC, while locked.
    pub fn mapping(&self) -> Option<UtcMapping> {
        self.locked()
            .then_some(self.gps_minus_monotonic_ns)
            .flatten()
            .map(UtcMapping::new)
    }

    /// One word for the PPS state (`silent` when nothing arrived lately).
    pub fn pps_name(&self) -> &'static str {
        match self.pps {
            None => "silent",
            Some(PpsStatus::Absent) => "absent",
            Some(PpsStatus::Synchronizing) => "synchronizing",
            Some(PpsStatus::Locked) => "locked",
            Some(PpsStatus::Error) => "error",
        }
    }
}

impl std::fmt::Display for GpsState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PPS {}", self.pps_name())?;
        if let Some(t) = self.nmea_utc_ns {
            write!(f, ", NMEA {}", utc_text(t))?;
        }
        if let Some(d) = self.gps_minus_host_ns {
            write!(f, ", gps-host {:+.3} ms", d as f64 / 1e6)?;
        }
        Ok(())
    }
}

/// `YYYY-MM-DDTHH:MM:SS.sssZ` of UTC ns since the epoch.
pub fn utc_text(ns: i64) -> String {
    let secs = ns.div_euclid(1_000_000_000);
    let ms = ns.rem_euclid(1_000_000_000) / 1_000_000;
    let (days, tod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        tod / 3600,
        tod % 3600 / 60,
        tod % 60
    )
}

/// The sans-IO tracker of the position packets.
#[derive(Debug)]
pub struct GpsTracker {
    stale_after_ns: u64,
    host: UtcMapping,
    last_arrival_ns: Option<u64>,
    pps: PpsStatus,
    nmea_utc_ns: Option<i64>,
    /// Recent (arrival, gps − arrival) of locked packets with a date.
    offsets: VecDeque<(u64, i64)>,
    packets: u64,
    bad_packets: u64,
}

impl GpsTracker {
    /// A tracker whose state goes stale `stale_after` after the last
    /// packet; `host` maps monotonic time onto this host's realtime clock
    /// (for the GPS − host offset).
    pub fn new(stale_after: Duration, host: UtcMapping) -> GpsTracker {
        GpsTracker {
            stale_after_ns: u64::try_from(stale_after.as_nanos()).unwrap_or(u64::MAX),
            host,
            last_arrival_ns: None,
            pps: PpsStatus::Absent,
            nmea_utc_ns: None,
            offsets: VecDeque::with_capacity(OFFSET_WINDOW),
            packets: 0,
            bad_packets: 0,
        }
    }

    /// A position packet's payload that arrived at `arrival_ns`
    /// (CLOCK_MONOTONIC). A rejected one is counted and changes nothing
    /// else.
    pub fn on_packet(&mut self, payload: &[u8], arrival_ns: u64) -> Result<(), PositionError> {
        let packet = match PositionPacket::parse(payload) {
            Ok(p) => p,
            Err(e) => {
                self.bad_packets += 1;
                return Err(e);
            }
        };
        self.packets += 1;
        self.last_arrival_ns = Some(arrival_ns);
        if packet.pps != PpsStatus::Locked {
            // A free-running or steering device clock is no GPS time.
            self.offsets.clear();
        }
        self.pps = packet.pps;
        if let Some(Nmea::Rmc(rmc)) = &packet.nmea {
            if let (Some(date), Some(time)) = (rmc.date, rmc.time) {
                let secs = date.days_since_unix_epoch() * 86_400
                    + i64::from(time.hour) * 3600
                    + i64::from(time.minute) * 60
                    + i64::from(time.second);
                self.nmea_utc_ns = Some(secs * 1_000_000_000 + i64::from(time.nanos));
            }
        }
        if packet.pps == PpsStatus::Locked {
            if let Some(utc) = packet.utc_unix_ns() {
                if self.offsets.len() == OFFSET_WINDOW {
                    self.offsets.pop_front();
                }
                let arrival = i64::try_from(arrival_ns).unwrap_or(i64::MAX);
                self.offsets.push_back((arrival_ns, utc - arrival));
            }
        }
        Ok(())
    }

    /// The state at `now_ns` (CLOCK_MONOTONIC).
    pub fn state(&self, now_ns: u64) -> GpsState {
        let fresh = self
            .last_arrival_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.stale_after_ns);
        let counts = GpsState {
            packets: self.packets,
            bad_packets: self.bad_packets,
            ..GpsState::default()
        };
        if !fresh {
            return counts;
        }
        let gps_minus_monotonic_ns = self.offsets.iter().map(|&(_, o)| o).max();
        GpsState {
            pps: Some(self.pps),
            nmea_utc_ns: self.nmea_utc_ns,
            gps_minus_monotonic_ns,
            gps_minus_host_ns: gps_minus_monotonic_ns
                .map(|o| o - self.host.realtime_minus_monotonic_ns),
            ..counts
        }
    }
}

/// The mapping the ROS outputs stamp with, shared by the threads that
/// encode (fuse stage, raw-input recorder) and read by the heartbeat.
#[derive(Debug)]
pub struct ExportClock {
    wanted: TimeSource,
    host: UtcMapping,
    offset_ns: AtomicI64,
    from_gps: AtomicBool,
    tracker: Option<Mutex<GpsTracker>>,
}

/// What [`ExportClock::poll`] decided.
#[derive(Clone, Debug, PartialEq)]
pub enum ClockChange {
    /// Nothing new.
    None,
    /// From now on stamps come from the GPS, with this mapping.
    ToGps(UtcMapping),
}

impl ExportClock {
    /// Stamps from `host`; with `tracker`, position packets are tracked
    /// and, if `wanted` is [`TimeSource::Gps`], used once locked.
    pub fn new(wanted: TimeSource, host: UtcMapping, tracker: Option<GpsTracker>) -> ExportClock {
        ExportClock {
            wanted,
            host,
            offset_ns: AtomicI64::new(host.realtime_minus_monotonic_ns),
            from_gps: AtomicBool::new(false),
            tracker: tracker.map(Mutex::new),
        }
    }

    /// Host stamps, no position packets.
    pub fn host(host: UtcMapping) -> ExportClock {
        ExportClock::new(TimeSource::Host, host, None)
    }

    /// The mapping in use now.
    pub fn mapping(&self) -> UtcMapping {
        UtcMapping::new(self.offset_ns.load(Ordering::Acquire))
    }

    /// The host mapping measured at the start.
    pub fn host_mapping(&self) -> UtcMapping {
        self.host
    }

    /// The source asked for.
    pub fn wanted(&self) -> TimeSource {
        self.wanted
    }

    /// The source stamps come from now.
    pub fn in_use(&self) -> TimeSource {
        if self.from_gps.load(Ordering::Acquire) {
            TimeSource::Gps
        } else {
            TimeSource::Host
        }
    }

    /// Whether position packets are tracked.
    pub fn tracks_gps(&self) -> bool {
        self.tracker.is_some()
    }

    /// Feeds a position packet to the tracker (if any).
    pub fn on_position_packet(&self, payload: &[u8], arrival_ns: u64) -> Result<(), PositionError> {
        match &self.tracker {
            Some(t) => lock(t).on_packet(payload, arrival_ns),
            None => Ok(()),
        }
    }

    /// The tracker's state at `now_ns`, if position packets are tracked.
    pub fn gps_state(&self, now_ns: u64) -> Option<GpsState> {
        self.tracker.as_ref().map(|t| lock(t).state(now_ns))
    }

    /// Whether stamps should switch to GPS now: with `time_source = "gps"`,
    /// not switched yet, and `state` locked. The caller records the new
    /// mapping (metadata) first, then calls [`commit`](Self::commit), so no
    /// message is stamped with a mapping the recording does not hold.
    pub fn poll(&self, state: Option<&GpsState>) -> ClockChange {
        if self.wanted != TimeSource::Gps || self.from_gps.load(Ordering::Acquire) {
            return ClockChange::None;
        }
        match state.and_then(GpsState::mapping) {
            Some(m) => ClockChange::ToGps(m),
            None => ClockChange::None,
        }
    }

    /// Stamps from now on with `mapping`, from the GPS.
    pub fn commit(&self, mapping: UtcMapping) {
        self.offset_ns
            .store(mapping.realtime_minus_monotonic_ns, Ordering::Release);
        self.from_gps.store(true, Ordering::Release);
    }

    /// Where stamps come from and what the GPS says, at `now_ns`.
    pub fn status(&self, now_ns: u64) -> TimeStatus {
        TimeStatus {
            wanted: self.wanted,
            in_use: self.in_use(),
            gps: self.gps_state(now_ns),
        }
    }
}

/// Where exported stamps come from, and the GPS state, for the STATUS
/// line and the heartbeat.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TimeStatus {
    /// `time_source` of the config.
    pub wanted: TimeSource,
    /// The source stamps come from now.
    pub in_use: TimeSource,
    /// The position packets' state; `None` when the port is off.
    pub gps: Option<GpsState>,
}

impl TimeStatus {
    /// Whether there is anything to say beyond the default (host stamps,
    /// no position port).
    pub fn worth_showing(&self) -> bool {
        self.gps.is_some() || self.wanted != TimeSource::Host
    }
}

impl std::fmt::Display for TimeStatus {
    /// `time gps (GPS PPS locked, …)` or `time host (gps wanted, not
    /// locked: PPS absent, …)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "time {}", self.in_use.name())?;
        match (&self.gps, self.wanted, self.in_use) {
            (None, TimeSource::Gps, _) => write!(f, " (gps wanted, position port off)"),
            (None, _, _) => Ok(()),
            (Some(g), TimeSource::Gps, TimeSource::Host) => {
                write!(f, " (gps wanted, not locked: {g})")
            }
            (Some(g), _, _) => write!(f, " (GPS {g})"),
        }
    }
}

/// The time records of a recording's metadata and the switch to GPS time,
/// kept by the fuse stage (which owns the fused topics' encoding): a
/// `hydraview.gps` record on every change of the PPS state, and on the
/// switch a new `hydraview` record with the GPS mapping, queued before any
/// message is stamped with it. Never blocks: a full queue is tried again
/// on the next fused frame.
#[derive(Debug)]
pub(super) struct RecordedTime {
    base: BTreeMap<String, String>,
    /// The PPS state last recorded (`Some(None)`: silent), if any.
    written: Option<Option<&'static str>>,
    fallback_said: bool,
    lost_said: bool,
}

impl RecordedTime {
    /// `base`: the `hydraview` record the recording started with.
    pub fn new(base: BTreeMap<String, String>) -> RecordedTime {
        RecordedTime {
            base,
            written: None,
            fallback_said: false,
            lost_said: false,
        }
    }

    /// Records what changed, switches `clock` to GPS when it should, and
    /// returns the mapping to stamp with now (`now_ns`: monotonic).
    pub fn update(
        &mut self,
        clock: &ExportClock,
        recording: Option<&mcap_record::Recording>,
        now_ns: u64,
    ) -> UtcMapping {
        if !clock.tracks_gps() && clock.wanted() == TimeSource::Host {
            return clock.mapping();
        }
        let state = clock.gps_state(now_ns);
        let pps = state.as_ref().map(GpsState::pps_name);
        if clock.tracks_gps() && self.written != Some(pps) {
            let queued = recording.is_none_or(|r| {
                r.try_add_metadata("hydraview.gps", gps_metadata(state.as_ref(), now_ns))
            });
            if queued {
                self.written = Some(pps);
            }
        }
        match clock.poll(state.as_ref()) {
            ClockChange::ToGps(m) => {
                let mut meta = self.base.clone();
                meta.insert(
                    "realtime_minus_monotonic_ns".to_owned(),
                    m.realtime_minus_monotonic_ns.to_string(),
                );
                meta.insert("time_source".to_owned(), TimeSource::Gps.name().to_owned());
                meta.insert("gps_since_monotonic_ns".to_owned(), now_ns.to_string());
                // A recording that stopped on an error takes nothing: the
                // live server switches all the same.
                let queued = recording.is_none_or(|r| {
                    r.try_add_metadata("hydraview", meta) || r.stats().last_error.is_some()
                });
                if queued {
                    clock.commit(m);
                    tracing::info!(
                        "exported stamps from the LiDAR's GPS time from now on ({})",
                        clock.status(now_ns)
                    );
                }
            }
            ClockChange::None => {
                let status = clock.status(now_ns);
                if clock.wanted() == TimeSource::Gps
                    && clock.in_use() == TimeSource::Host
                    && !self.fallback_said
                {
                    tracing::warn!(
                        "time_source = \"gps\", but the LiDAR's PPS is not locked ({status}): \
                         exported stamps from the host clock until it locks"
                    );
                    self.fallback_said = true;
                }
                let lost = status.gps.as_ref().is_none_or(|g| !g.locked());
                if clock.in_use() == TimeSource::Gps && lost && !self.lost_said {
                    tracing::warn!(
                        "the LiDAR's PPS lock is lost ({status}): stamps keep the GPS mapping \
                         measured at lock"
                    );
                    self.lost_said = true;
                }
            }
        }
        clock.mapping()
    }
}

/// The `hydraview.gps` metadata record of `state` at `now_ns`.
fn gps_metadata(state: Option<&GpsState>, now_ns: u64) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("monotonic_ns".to_owned(), now_ns.to_string());
    m.insert(
        "pps".to_owned(),
        state.map_or("silent", GpsState::pps_name).to_owned(),
    );
    if let Some(g) = state {
        if let Some(t) = g.nmea_utc_ns {
            m.insert("nmea_utc".to_owned(), utc_text(t));
            m.insert("nmea_utc_ns".to_owned(), t.to_string());
        }
        if let Some(o) = g.gps_minus_host_ns {
            m.insert("gps_minus_host_ns".to_owned(), o.to_string());
        }
        if let Some(o) = g.gps_minus_monotonic_ns {
            m.insert("gps_minus_monotonic_ns".to_owned(), o.to_string());
        }
        m.insert("packets".to_owned(), g.packets.to_string());
        m.insert("bad_packets".to_owned(), g.bad_packets.to_string());
    }
    m
}

/// The export clock of a pipeline: the host mapping measured now, and a
/// GPS tracker when the position port is open.
pub(super) fn for_pipeline(config: &super::PipelineConfig) -> Arc<ExportClock> {
    let host = measure_utc();
    let tracker = config
        .position_port
        .map(|_| GpsTracker::new(DEFAULT_STALE_AFTER, host));
    Arc::new(ExportClock::new(config.ros.time_source, host, tracker))
}

fn lock(t: &Mutex<GpsTracker>) -> std::sync::MutexGuard<'_, GpsTracker> {
    // The tracker holds no invariant a panicking holder could break.
    t.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// `CLOCK_REALTIME − CLOCK_MONOTONIC` now: both clocks read back to back,
/// the pair with the shortest monotonic gap of a few tries.
pub(super) fn measure_utc() -> crate::export::UtcMapping {
    let mut best: Option<(u64, i64)> = None;
    for _ in 0..5 {
        let m0 = velodyne::udp::monotonic_ns();
        let real = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let m1 = velodyne::udp::monotonic_ns();
        let gap = m1.saturating_sub(m0);
        let offset = real - (m0 / 2 + m1 / 2) as i64;
        if best.is_none_or(|(g, _)| gap < g) {
            best = Some((gap, offset));
        }
    }
    crate::export::UtcMapping::new(best.map_or(0, |(_, o)| o))
}

#[cfg(test)]
mod tests {
    use super::*;
    use velodyne::position::{encode, nmea, Thermal};

    /// A VLP-16 position packet at `toh_us` with an RMC of `hhmmss` on
    /// 2026-12-22.
    fn packet(toh_us: u32, pps: PpsStatus, hhmmss: &str) -> [u8; 512] {
        let s = nmea::sentence(&format!(
            "GPRMC,{hhmmss}.00,A,4807.038,N,01131.000,E,0.0,,221226,,,A"
        ));
        encode(toh_us, pps, Thermal::default(), Some(&s)).expect("fits")
    }

    const TOP_10H_NS: i64 = 1_797_933_600 * 1_000_000_000;

    #[test]
    fn locked_packets_give_the_largest_offset_and_go_stale() {
        let host = UtcMapping::new(TOP_10H_NS);
        let mut t = GpsTracker::new(Duration::from_secs(3), host);
        assert_eq!(t.state(0).pps, None);
        // 10:29:30.25 GPS, arriving at monotonic 1 s + 300 µs, then 1.1 s + 100 µs.
        let toh = 1_770_250_000;
        t.on_packet(&packet(toh, PpsStatus::Locked, "102930"), 1_000_300_000)
            .unwrap();
        t.on_packet(
            &packet(toh + 100_000, PpsStatus::Locked, "102930"),
            1_100_100_000,
        )
        .unwrap();
        let s = t.state(1_200_000_000);
        assert!(s.locked());
        let gps = TOP_10H_NS + i64::from(toh) * 1000;
        assert_eq!(s.gps_minus_monotonic_ns, Some(gps - 1_000_100_000));
        assert_eq!(
            s.gps_minus_host_ns,
            Some(gps - 1_000_100_000 - TOP_10H_NS),
            "GPS − host: the host mapping subtracted"
        );
        assert_eq!(s.nmea_utc_ns, Some(TOP_10H_NS + 1_770_000_000_000));
        assert!(
            s.to_string().contains("NMEA 2026-12-22T10:29:30.000Z"),
            "{s}"
        );
        // Stale after 3 s without packets.
        let late = t.state(1_100_100_000 + 3_000_000_001);
        assert_eq!((late.pps, late.mapping()), (None, None));
        assert_eq!(late.packets, 2);
        // Losing the lock forgets the offsets.
        t.on_packet(
            &packet(toh, PpsStatus::Synchronizing, "102930"),
            5_000_000_000,
        )
        .unwrap();
        let s = t.state(5_000_000_000);
        assert_eq!(s.pps, Some(PpsStatus::Synchronizing));
        assert!(!s.locked() && s.gps_minus_monotonic_ns.is_none());
        assert!(t.on_packet(&[0u8; 100], 5_000_000_000).is_err());
        assert_eq!(t.state(5_000_000_000).bad_packets, 1);
    }

    #[test]
    fn export_clock_switches_once_and_only_when_wanted() {
        let host = UtcMapping::new(7);
        let mut tracker = GpsTracker::new(Duration::from_secs(3), host);
        tracker
            .on_packet(&packet(1_000_000, PpsStatus::Locked, "100001"), 10)
            .unwrap();
        let locked = tracker.state(10);
        let c = ExportClock::new(TimeSource::Host, host, None);
        assert_eq!(c.poll(Some(&locked)), ClockChange::None);
        let c = ExportClock::new(TimeSource::Gps, host, None);
        assert_eq!(c.poll(None), ClockChange::None);
        assert!(c.status(0).to_string().contains("position port off"));
        let m = locked.mapping().unwrap();
        assert_eq!(c.poll(Some(&locked)), ClockChange::ToGps(m));
        assert_eq!((c.mapping(), c.in_use()), (host, TimeSource::Host));
        c.commit(m);
        assert_eq!((c.mapping(), c.in_use()), (m, TimeSource::Gps));
        assert_eq!(c.poll(Some(&locked)), ClockChange::None);
        assert_eq!(m.utc_ns(10) as i64, TOP_10H_NS + 1_000_000_000);
    }

    #[test]
    fn utc_text_is_iso() {
        assert_eq!(utc_text(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            utc_text(951_782_400_123_000_000),
            "2000-02-29T00:00:00.123Z"
        );
    }
}
