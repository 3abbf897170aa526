//! Scan assembly and sector sweeps on synthetic VLP-16-like streams: every
//! fault is injected by the test, so every counter has an exact expectation.

use std::collections::{BTreeMap, HashMap};

use proptest::prelude::*;
use velodyne::scan::{Arrival, Scan, ScanAssembler, ScanConfig, SectorId, SectorSwept};
use velodyne::{Model, PacketInfo, Point, ReturnMode};

const HOUR_US: u64 = 3_600_000_000;
const MONO0: u64 = 5_000_000_000_000;

/// Firing geometry of a synthetic sensor; azimuths in millidegrees so that
/// the ground truth is integer arithmetic.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    model: Model,
    mode: ReturnMode,
    firings: u64,
    lasers: u64,
    returns: u64,
    firing_ns: u64,
    laser_ns: u64,
    step_mdeg: u64,
}

/// 24 firing sequences of 16 lasers per packet, 0.2° and 55.296 µs apart.
const VLP16: Geometry = Geometry {
    model: Model::Vlp16,
    mode: ReturnMode::Strongest,
    firings: 24,
    lasers: 16,
    returns: 1,
    firing_ns: 55_296,
    laser_ns: 2_304,
    step_mdeg: 200,
};

/// HDL-32E in dual mode: 6 firings of 32 lasers, two returns each.
const HDL32_DUAL: Geometry = Geometry {
    model: Model::Hdl32e,
    mode: ReturnMode::Dual,
    firings: 6,
    lasers: 32,
    returns: 2,
    firing_ns: 46_080,
    laser_ns: 1_152,
    step_mdeg: 166,
};

impl Geometry {
    fn interval_ns(&self) -> u64 {
        self.firings * self.firing_ns
    }
    fn packets_per_rev(&self) -> u64 {
        360_000 / (self.firings * self.step_mdeg)
    }
}

/// A stream of packets from one spinning sensor.
#[derive(Clone, Copy, Debug)]
struct Stream {
    geo: Geometry,
    toh0_us: u64,
    az0_mdeg: u64,
    /// From packet `.0` on, device time restarts at `.1` µs (a reboot).
    reboot: Option<(u64, u64)>,
}

/// The packet's points carry a unique key: (time_ns, return_type).
type Key = (u64, u8);

fn key(p: &Point) -> Key {
    (p.time_ns, p.return_type)
}

impl Stream {
    fn new(geo: Geometry) -> Self {
        Stream {
            geo,
            toh0_us: 1_000_000_000,
            az0_mdeg: 37_400,
            reboot: None,
        }
    }

    /// Unwrapped encoder azimuth of global firing `n`, millidegrees. The
    /// offset keeps VLP-16 firings off whole degrees, where the cuts are.
    fn azimuth_mdeg(&self, n: u64) -> u64 {
        self.az0_mdeg + n * self.geo.step_mdeg + 100
    }

    fn toh_us(&self, k: u64) -> u32 {
        let (start_k, start_us) = match self.reboot {
            Some((rk, rus)) if k >= rk => (rk, rus),
            _ => (0, self.toh0_us),
        };
        ((start_us + (k - start_k) * self.geo.interval_ns() / 1000) % HOUR_US) as u32
    }

    fn packet(&self, k: u64) -> (PacketInfo, Vec<Point>) {
        let g = self.geo;
        let mut points = Vec::with_capacity((g.firings * g.lasers * g.returns) as usize);
        for f in 0..g.firings {
            let n = k * g.firings + f;
            let a = self.azimuth_mdeg(n);
            let frame = -(a as f64 / 1000.0).to_radians();
            for l in 0..g.lasers {
                let elev = (-15.0 + l as f64).to_radians();
                for r in 0..g.returns {
                    let range = 5.0 + l as f64 * 0.25 + r as f64 * 0.5;
                    points.push(Point {
                        x: (range * elev.cos() * frame.cos()) as f32,
                        y: (range * elev.cos() * frame.sin()) as f32,
                        z: (range * elev.sin()) as f32,
                        distance: range as f32,
                        azimuth_deg: ((a % 360_000) as f64 / 1000.0) as f32,
                        intensity: 7,
                        ring: l as u8,
                        return_type: 1 + r as u8,
                        laser: l as u8,
                        time_ns: MONO0 + n * g.firing_ns + l * g.laser_ns,
                    });
                }
            }
        }
        let first = self.azimuth_mdeg(k * g.firings);
        let last = self.azimuth_mdeg(k * g.firings + g.firings - 1);
        let info = PacketInfo {
            toh_us: self.toh_us(k),
            model: g.model,
            return_mode: g.mode,
            first_azimuth_cdeg: ((first % 360_000) / 10) as u16,
            last_azimuth_cdeg: ((last % 360_000) / 10) as u16,
            product_id: g.model.product_id(),
        };
        (info, points)
    }

    /// Which revolution (cut to cut) a point truly belongs to.
    fn true_revolution(&self, p: &Point, cut_deg: f64) -> i64 {
        let n = (p.time_ns - MONO0) / self.geo.firing_ns;
        let cut_encoder_mdeg = ((-cut_deg).rem_euclid(360.0) * 1000.0).round() as i64;
        (self.azimuth_mdeg(n) as i64 - cut_encoder_mdeg).div_euclid(360_000)
    }
}

/// Tiny deterministic generator, so that fault patterns are reproducible.
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.next() % 1_000_000) as f64 / 1e6 < p
    }
}

struct Run {
    scans: Vec<Scan>,
    events: Vec<SectorSwept>,
    arrivals: Vec<Arrival>,
}

fn drain(a: &mut ScanAssembler, run: &mut Run) {
    while let Some(s) = a.poll_scan() {
        run.scans.push(s);
    }
    while let Some(e) = a.poll_sector_swept() {
        run.events.push(e);
    }
}

fn feed(a: &mut ScanAssembler, packets: &[(PacketInfo, Vec<Point>)]) -> Run {
    let mut run = Run {
        scans: Vec::new(),
        events: Vec::new(),
        arrivals: Vec::new(),
    };
    for (info, points) in packets {
        run.arrivals.push(a.push(info, points));
        drain(a, &mut run);
    }
    a.flush();
    drain(a, &mut run);
    run
}

fn assembler(cut: f32) -> ScanAssembler {
    ScanAssembler::new(ScanConfig {
        cut_azimuth_deg: cut,
        ..ScanConfig::default()
    })
    .expect("valid config")
}

/// Sweep distance from the cut, from the point's geometry alone:
/// `(cut − atan2(y, x)) mod 360`, the last hundredth of a degree folded
/// back to 0 for points sitting on the cut.
fn from_cut_deg(p: &Point, cut: f64) -> f64 {
    let d = (cut - f64::from(p.frame_azimuth_deg())).rem_euclid(360.0);
    if d > 359.99 {
        d - 360.0
    } else {
        d
    }
}

/// Every delivered point is in exactly one scan, each scan holds one true
/// revolution in time order, and the cut is where it should be.
fn check_partition(stream: &Stream, cut: f32, delivered: &[Point], scans: &[Scan]) {
    check_partition_with(stream, cut, delivered, scans, false)
}

/// As [`check_partition`]; `split_ok` lets a reset split one revolution
/// into two scans.
fn check_partition_with(
    stream: &Stream,
    cut: f32,
    delivered: &[Point],
    scans: &[Scan],
    split_ok: bool,
) {
    let mut seen: HashMap<Key, usize> = HashMap::new();
    let mut last_rev = None;
    for (i, s) in scans.iter().enumerate() {
        assert!(!s.points.is_empty());
        assert_eq!(s.seq, i as u64);
        assert_eq!(s.start_ns, s.points[0].time_ns);
        assert_eq!(s.end_ns, s.points[s.points.len() - 1].time_ns);
        let rev = stream.true_revolution(&s.points[0], f64::from(cut));
        if let Some(prev) = last_rev {
            assert!(
                rev > prev || (split_ok && rev == prev),
                "scan {i} repeats revolution {rev}"
            );
        }
        last_rev = Some(rev);
        let mut prev_d = -1.0;
        for w in s.points.windows(2) {
            assert!(w[0].time_ns <= w[1].time_ns, "scan {i} not in time order");
        }
        for p in &s.points {
            assert_eq!(
                stream.true_revolution(p, f64::from(cut)),
                rev,
                "scan {i}: point at {} deg from another revolution",
                p.azimuth_deg
            );
            let d = from_cut_deg(p, f64::from(cut));
            assert!(
                d >= prev_d - 1e-3,
                "scan {i} wraps inside: {prev_d} then {d}"
            );
            prev_d = d;
            *seen.entry(key(p)).or_default() += 1;
        }
    }
    for p in delivered {
        assert_eq!(seen.remove(&key(p)), Some(1), "point {:?} not once", key(p));
    }
    assert!(seen.is_empty(), "{} points never delivered", seen.len());
}

fn unique_points(packets: &[(PacketInfo, Vec<Point>)]) -> Vec<Point> {
    let mut m: BTreeMap<Key, Point> = BTreeMap::new();
    for (_, pts) in packets {
        for p in pts {
            m.insert(key(p), *p);
        }
    }
    m.into_values().collect()
}

#[test]
fn cuts_split_the_sweep_exactly_at_the_cut() {
    for cut in [180.0f32, 0.0, 90.0, -135.0, -180.0] {
        let stream = Stream::new(VLP16);
        let packets: Vec<_> = (0..420).map(|k| stream.packet(k)).collect();
        let mut a = assembler(cut);
        let run = feed(&mut a, &packets);
        check_partition(&stream, cut, &unique_points(&packets), &run.scans);
        let n = run.scans.len();
        assert!(n >= 6, "cut {cut}: {n} scans from 5.6 revolutions");
        assert!(!run.scans[0].complete, "the first scan starts mid-sweep");
        assert!(!run.scans[n - 1].complete, "the flushed scan is partial");
        for s in &run.scans[1..n - 1] {
            assert!(s.complete, "cut {cut}: scan {} incomplete", s.seq);
            assert_eq!(
                s.points.len(),
                1800 * 16,
                "cut {cut}: one revolution of firings"
            );
            assert!(s.azimuth_coverage_deg > 359.5, "{}", s.azimuth_coverage_deg);
            let ms = (s.end_ns - s.start_ns) as f64 / 1e6;
            assert!((99.0..100.0).contains(&ms), "cut {cut}: scan of {ms} ms");
            assert!(s.packets == 75 || s.packets == 76, "{} packets", s.packets);
            let first = from_cut_deg(&s.points[0], f64::from(cut));
            let last = from_cut_deg(&s.points[s.points.len() - 1], f64::from(cut));
            assert!(first < 0.25 && last > 359.75, "cut {cut}: {first}..{last}");
            assert_eq!(
                (s.lost_packets, s.duplicates, s.reordered, s.late),
                (0, 0, 0, 0)
            );
        }
        assert!(run.scans[0].azimuth_coverage_deg < 360.0 - 5.0);
        let st = a.stats();
        assert_eq!(st.packets, 420);
        assert_eq!(st.points, 420 * 24 * 16);
        assert_eq!(
            (
                st.lost_packets,
                st.duplicates,
                st.reordered,
                st.late,
                st.resets
            ),
            (0, 0, 0, 0, 0)
        );
        assert_eq!(st.scans, n as u64);
        assert_eq!(st.incomplete_scans, 2);
        assert!(
            run.arrivals[1..]
                .iter()
                .all(|x| matches!(x, Arrival::InOrder { lost: 0, .. })),
            "cut {cut}"
        );
        let measured = a.rpm();
        // 4.8° per 1327.104 µs is 602.8 rpm.
        assert!((measured - 602.8).abs() < 1.0, "measured {measured} rpm");
    }
}

/// Drop, swap and duplicate packets; return the delivered sequence and the
/// counts injected.
fn inject_faults(
    packets: Vec<(PacketInfo, Vec<Point>)>,
    seed: u64,
    loss: f64,
    swap: f64,
    dup: f64,
) -> (Vec<(PacketInfo, Vec<Point>)>, u64, u64, u64) {
    let mut rng = XorShift(seed);
    let n = packets.len();
    let mut lost = 0;
    let mut kept = Vec::new();
    for (i, p) in packets.into_iter().enumerate() {
        // The first and last packets are kept: a loss before the first or
        // after the last is invisible by design.
        if i != 0 && i != n - 1 && rng.chance(loss) {
            lost += 1;
        } else {
            kept.push((i, p));
        }
    }
    // Swap neighbours: packets adjacent in the original stream.
    let mut swaps = 0;
    let mut i = 1;
    while i + 1 < kept.len() {
        if kept[i].0 + 1 == kept[i + 1].0 && rng.chance(swap) {
            kept.swap(i, i + 1);
            swaps += 1;
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut out = Vec::new();
    let mut dups = 0;
    for (_, p) in kept {
        let copy = rng.chance(dup).then(|| p.clone());
        out.push(p);
        if let Some(c) = copy {
            out.push(c);
            dups += 1;
        }
    }
    (out, lost, swaps, dups)
}

#[test]
fn loss_duplicates_and_reordering_are_counted_exactly() {
    for (seed, cut) in [
        (0x9E37_79B9_7F4A_7C15u64, 180.0f32),
        (12345, -135.0),
        (777, 0.0),
    ] {
        let stream = Stream::new(VLP16);
        let packets: Vec<_> = (0..800).map(|k| stream.packet(k)).collect();
        let (delivered, lost, swaps, dups) = inject_faults(packets, seed, 0.2, 0.05, 0.03);
        assert!(
            lost > 100 && swaps > 10 && dups > 10,
            "{lost} {swaps} {dups}"
        );
        let mut a = assembler(cut);
        let run = feed(&mut a, &delivered);
        let st = *a.stats();
        assert_eq!(st.lost_packets, lost, "seed {seed}");
        assert_eq!(st.duplicates, dups, "seed {seed}");
        assert_eq!(st.reordered, swaps, "seed {seed}");
        assert_eq!((st.late, st.late_points, st.resets), (0, 0, 0));
        check_partition(&stream, cut, &unique_points(&delivered), &run.scans);
        let sum = |f: fn(&Scan) -> u32| run.scans.iter().map(|s| u64::from(f(s))).sum::<u64>();
        assert_eq!(sum(|s| s.duplicates), dups);
        assert_eq!(sum(|s| s.reordered), swaps);
        assert!(sum(|s| s.lost_packets) >= lost);
        let n = run.scans.len();
        assert!(n >= 10);
        for s in &run.scans[1..n - 1] {
            assert!(s.complete);
            assert!(s.lost_packets > 0, "20 % loss leaves every scan short");
            assert!(s.azimuth_coverage_deg < 359.0 && s.azimuth_coverage_deg > 200.0);
            let ms = (s.end_ns - s.start_ns) as f64 / 1e6;
            assert!((90.0..100.0).contains(&ms), "scan of {ms} ms");
        }
        let dup_arrivals = run
            .arrivals
            .iter()
            .filter(|x| matches!(x, Arrival::Duplicate))
            .count();
        assert_eq!(dup_arrivals as u64, dups);
    }
}

#[test]
fn hour_rollover_is_not_a_loss() {
    let mut stream = Stream::new(VLP16);
    stream.toh0_us = HOUR_US - 150_000;
    let packets: Vec<_> = (0..300).map(|k| stream.packet(k)).collect();
    assert!(
        packets[200].0.toh_us < 1_000_000,
        "the stream crosses the hour"
    );
    let (delivered, lost, swaps, dups) = inject_faults(packets, 99, 0.2, 0.05, 0.03);
    let mut a = assembler(180.0);
    let run = feed(&mut a, &delivered);
    let st = a.stats();
    assert_eq!(
        (st.lost_packets, st.reordered, st.duplicates),
        (lost, swaps, dups)
    );
    assert_eq!((st.resets, st.late), (0, 0));
    check_partition(&stream, 180.0, &unique_points(&delivered), &run.scans);
    assert!(run.scans[1..run.scans.len() - 1].iter().all(|s| s.complete));
}

#[test]
fn reboot_starts_a_new_scan_and_assembly_continues() {
    let mut stream = Stream::new(VLP16);
    // Device time falls back to 7 ms after packet 230 (mid-revolution).
    stream.reboot = Some((230, 7_000));
    let packets: Vec<_> = (0..600).map(|k| stream.packet(k)).collect();
    let mut a = assembler(180.0);
    let rear = a.register_sector(150.0, -150.0).expect("sector");
    let run = feed(&mut a, &packets);
    let st = a.stats();
    assert_eq!(st.resets, 1);
    assert_eq!(
        (st.lost_packets, st.duplicates, st.reordered, st.late),
        (0, 0, 0, 0)
    );
    assert!(matches!(run.arrivals[230], Arrival::Reset { .. }));
    check_partition_with(&stream, 180.0, &unique_points(&packets), &run.scans, true);
    let reboot_ns = packets[230].1[0].time_ns;
    let cut_by_reset = run
        .scans
        .iter()
        .position(|s| s.start_ns == reboot_ns)
        .expect("a scan starts with the first packet after the reboot");
    assert!(!run.scans[cut_by_reset - 1].complete);
    assert!(!run.scans[cut_by_reset].complete);
    let n = run.scans.len();
    assert!(n - cut_by_reset >= 4, "assembly continues after the reboot");
    for s in run.scans[1..cut_by_reset - 1]
        .iter()
        .chain(&run.scans[cut_by_reset + 1..n - 1])
    {
        assert!(s.complete, "scan {}", s.seq);
        assert_eq!(s.points.len(), 1800 * 16);
    }
    // The rear sweep across the reboot is not reported; the others are.
    let after: Vec<_> = run
        .events
        .iter()
        .filter(|e| e.start_ns > reboot_ns)
        .collect();
    assert!(after.len() >= 3);
    assert!(run.events.iter().all(|e| e.sector == rear));
    assert!(run
        .events
        .iter()
        .all(|e| !(e.start_ns < reboot_ns && e.end_ns >= reboot_ns)));
}

#[test]
fn a_packet_later_than_its_scan_is_dropped_and_counted() {
    let stream = Stream::new(VLP16);
    let mut packets: Vec<_> = (0..300).map(|k| stream.packet(k)).collect();
    // The packet just before the cut at 180° in the second revolution:
    // encoder 180° is firing n with 37.5 + 0.2 n ≡ 180 (mod 360).
    let cut_firing = ((180_000 + 360_000 - 37_500) / 200) as usize;
    let k = cut_firing / 24 - 1;
    let delayed = packets.remove(k);
    // Deliver it five packets later: the scan it belongs to closed two
    // packets after the cut.
    packets.insert(k + 5, delayed.clone());
    let mut a = assembler(180.0);
    let run = feed(&mut a, &packets);
    let st = a.stats();
    assert_eq!((st.late, st.late_points), (1, 24 * 16));
    assert_eq!((st.reordered, st.lost_packets, st.duplicates), (0, 0, 0));
    let dropped: std::collections::HashSet<Key> = delayed.1.iter().map(key).collect();
    let mut expected = unique_points(&packets);
    expected.retain(|p| !dropped.contains(&key(p)));
    check_partition(&stream, 180.0, &expected, &run.scans);
    assert_eq!(run.scans.iter().map(|s| s.late).sum::<u32>(), 1);
}

#[test]
fn dual_return_hdl32e_counts_loss_at_its_own_interval() {
    let stream = Stream::new(HDL32_DUAL);
    let packets: Vec<_> = (0..(stream.geo.packets_per_rev() * 4))
        .map(|k| stream.packet(k))
        .collect();
    let (delivered, lost, swaps, dups) = inject_faults(packets, 4242, 0.2, 0.05, 0.03);
    let mut a = assembler(90.0);
    let run = feed(&mut a, &delivered);
    let st = a.stats();
    assert_eq!(
        (st.lost_packets, st.reordered, st.duplicates),
        (lost, swaps, dups)
    );
    assert_eq!((st.late, st.resets), (0, 0));
    check_partition(&stream, 90.0, &unique_points(&delivered), &run.scans);
    assert!(run.scans.len() >= 4);
}

/// Sectors clockwise from the front as the sweep meets them, with the cut
/// at the rear: left leaves first, then front, then right, then the rear
/// sector that straddles the cut.
#[test]
fn sector_sweeps_fire_once_per_revolution_in_sweep_order() {
    let stream = Stream::new(VLP16);
    let packets: Vec<_> = (0..600).map(|k| stream.packet(k)).collect();
    let all = unique_points(&packets);
    let mut a = assembler(180.0);
    let sectors = [
        (30.0f32, 90.0f32),
        (-30.0, 30.0),
        (-100.0, -40.0),
        (150.0, -150.0),
    ];
    let ids: Vec<SectorId> = sectors
        .iter()
        .map(|&(lo, hi)| a.register_sector(lo, hi).expect("sector"))
        .collect();
    let mut run = Run {
        scans: Vec::new(),
        events: Vec::new(),
        arrivals: Vec::new(),
    };
    let mut buf = Vec::new();
    let mut straddling = 0;
    for (info, pts) in &packets {
        a.push(info, pts);
        while let Some(s) = a.poll_scan() {
            run.scans.push(s);
        }
        while let Some(e) = a.poll_sector_swept() {
            let n = a
                .swept_points_into(&e, &mut buf)
                .expect("points still held");
            assert_eq!(n as u32, e.points);
            let (lo, hi) = sectors[e.sector.index()];
            check_sector_points(&buf, &all, lo, hi);
            assert_eq!((buf[0].time_ns, buf[n - 1].time_ns), (e.start_ns, e.end_ns));
            // 60° at 0.2° per firing of 16 lasers.
            assert_eq!(e.points, 300 * 16, "{e:?}");
            let revs: std::collections::BTreeSet<i64> = buf
                .iter()
                .map(|p| stream.true_revolution(p, 180.0))
                .collect();
            if revs.len() == 2 {
                straddling += 1;
                assert_eq!(e.sector, ids[3]);
            }
            run.events.push(e);
        }
    }
    assert!(straddling >= 4, "the rear sector spans two scans");
    // Sweep order: event ends increase, sectors cycle 0, 1, 2, 3, and each
    // sector's revolution grows by one per event.
    for w in run.events.windows(2) {
        assert!(w[0].end_ns < w[1].end_ns);
        assert_eq!(w[1].sector.index(), (w[0].sector.index() + 1) % 4, "{w:?}");
    }
    for id in &ids {
        let revs: Vec<i64> = run
            .events
            .iter()
            .filter(|e| e.sector == *id)
            .map(|e| e.revolution)
            .collect();
        assert!(revs.len() >= 6, "{id:?}: {revs:?}");
        assert!(
            revs.windows(2).all(|w| w[1] == w[0] + 1),
            "{id:?}: {revs:?}"
        );
    }
    // Each event fires about 2.7 ms (two packets) after the sweep left.
    let pts = a.sector_points(150.0, -150.0).expect("rear swept");
    check_sector_points(&pts, &all, 150.0, -150.0);
    assert_eq!(pts.len(), 300 * 16);
    let last_rear = run
        .events
        .iter()
        .rev()
        .find(|e| e.sector == ids[3])
        .expect("rear");
    assert_eq!(pts[0].time_ns, last_rear.start_ns);
}

/// `pts` are in the sector and are every generated point between the first
/// and the last: contiguous in time.
fn check_sector_points(pts: &[Point], all: &[Point], lo: f32, hi: f32) {
    assert!(!pts.is_empty());
    let width = f64::from(hi - lo).rem_euclid(360.0);
    for p in pts {
        let off = (f64::from(p.frame_azimuth_deg()) - f64::from(lo)).rem_euclid(360.0);
        assert!(
            off <= width + 1e-3,
            "point at {} outside [{lo}, {hi}]",
            p.frame_azimuth_deg()
        );
    }
    let (t0, t1) = (pts[0].time_ns, pts[pts.len() - 1].time_ns);
    let between: Vec<Key> = all
        .iter()
        .filter(|p| p.time_ns >= t0 && p.time_ns <= t1)
        .map(key)
        .collect();
    let got: Vec<Key> = pts.iter().map(key).collect();
    assert_eq!(got, between, "sector points not contiguous in time");
}

#[test]
fn sector_straddling_an_arbitrary_cut_is_contiguous() {
    for cut in [0.0f32, 90.0, -135.0, 180.0] {
        let stream = Stream::new(VLP16);
        let packets: Vec<_> = (0..260).map(|k| stream.packet(k)).collect();
        let all = unique_points(&packets);
        let mut a = assembler(cut);
        for (info, pts) in &packets {
            a.push(info, pts);
        }
        // A 70° sector centred on the cut.
        let (lo, hi) = (cut - 35.0, cut + 35.0);
        let pts = a.sector_points(lo, hi).expect("swept");
        check_sector_points(&pts, &all, lo, hi);
        assert_eq!(pts.len(), 350 * 16, "cut {cut}");
        let revs: std::collections::BTreeSet<i64> = pts
            .iter()
            .map(|p| stream.true_revolution(p, f64::from(cut)))
            .collect();
        assert_eq!(revs.len(), 2, "cut {cut}: the sector spans the cut");
    }
}

#[test]
fn sectors_before_a_full_sweep_are_not_reported() {
    let stream = Stream::new(VLP16);
    let mut a = assembler(180.0);
    let (info, pts) = stream.packet(0);
    a.push(&info, &pts);
    assert!(a.sector_points(-30.0, 30.0).is_err());
    assert!(a.register_sector(10.0, 10.0).is_err());
    assert!(a.register_sector(f32::NAN, 10.0).is_err());
    assert!(ScanAssembler::new(ScanConfig {
        cut_azimuth_deg: f32::INFINITY,
        ..ScanConfig::default()
    })
    .is_err());
    for bad in [
        ScanConfig {
            reorder_window: 17,
            ..ScanConfig::default()
        },
        ScanConfig {
            rpm: Some(5000.0),
            ..ScanConfig::default()
        },
        ScanConfig {
            history_deg: 300.0,
            ..ScanConfig::default()
        },
        ScanConfig {
            hole_deg: 0.0,
            ..ScanConfig::default()
        },
    ] {
        assert!(ScanAssembler::new(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn recycled_buffers_are_reused() {
    let stream = Stream::new(VLP16);
    let mut a = assembler(180.0);
    let mut recycled = Vec::new();
    let mut reused = 0;
    for k in 0..600 {
        let (info, pts) = stream.packet(k);
        a.push(&info, &pts);
        while let Some(s) = a.poll_scan() {
            if recycled.contains(&s.points.as_ptr()) {
                reused += 1;
            }
            recycled.push(s.points.as_ptr());
            a.recycle(s);
        }
    }
    assert!(reused >= 4, "only {reused} scans reused a buffer");
}

fn arb_point() -> impl Strategy<Value = Point> {
    (
        prop_oneof![
            any::<f32>(),
            0.0f32..360.0,
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(359.99f32)
        ],
        any::<u64>(),
        -100.0f32..100.0,
        -100.0f32..100.0,
    )
        .prop_map(|(azimuth_deg, time_ns, x, y)| Point {
            x,
            y,
            azimuth_deg,
            time_ns,
            ..Point::default()
        })
}

fn arb_info() -> impl Strategy<Value = PacketInfo> {
    (
        prop_oneof![any::<u32>(), 3_599_990_000u32..3_600_000_000, 0u32..20_000],
        0usize..5,
        0usize..3,
        any::<u16>(),
        any::<u16>(),
    )
        .prop_map(|(toh_us, m, r, first, last)| PacketInfo {
            toh_us,
            model: Model::ALL[m],
            return_mode: [ReturnMode::Strongest, ReturnMode::Last, ReturnMode::Dual][r],
            first_azimuth_cdeg: first,
            last_azimuth_cdeg: last,
            product_id: Model::ALL[m].product_id(),
        })
}

proptest! {
    #[test]
    fn arbitrary_packets_never_panic(
        cut in prop_oneof![-180.0f32..=180.0, Just(0.0f32), Just(180.0f32)],
        window in 0u32..4,
        sector in (-400.0f32..400.0, -400.0f32..400.0),
        packets in prop::collection::vec(
            (arb_info(), prop::collection::vec(arb_point(), 0..40)), 0..40),
    ) {
        let mut a = ScanAssembler::new(ScanConfig {
            cut_azimuth_deg: cut,
            reorder_window: window,
            ..ScanConfig::default()
        }).expect("valid config");
        let id = a.register_sector(sector.0, sector.1).ok();
        let mut emitted = 0u64;
        let mut buf = Vec::new();
        for (info, pts) in &packets {
            a.push(info, pts);
            while let Some(s) = a.poll_scan() {
                emitted += s.points.len() as u64;
                prop_assert!(!s.points.is_empty());
            }
            while let Some(e) = a.poll_sector_swept() {
                prop_assert_eq!(Some(e.sector), id);
                let _ = a.swept_points_into(&e, &mut buf);
            }
            let _ = a.sector_points(sector.0, sector.1);
        }
        a.flush();
        while let Some(s) = a.poll_scan() {
            emitted += s.points.len() as u64;
        }
        let st = a.stats();
        prop_assert_eq!(emitted, st.points);
        prop_assert_eq!(st.packets, packets.len() as u64);
    }
}

/// Holes longer than half a turn, and one longer than a whole turn, are
/// bridged by predicting the sweep from device time: points still land in
/// their true revolution.
#[test]
fn long_holes_keep_points_in_their_revolution() {
    for rpm in [None, Some(602.8f32)] {
        let stream = Stream::new(VLP16);
        let packets: Vec<_> = (0..700)
            .filter(|k| !(150..200).contains(k) && !(300..420).contains(k))
            .map(|k| stream.packet(k))
            .collect();
        let mut a = ScanAssembler::new(ScanConfig {
            rpm,
            ..ScanConfig::default()
        })
        .expect("config");
        let run = feed(&mut a, &packets);
        let st = a.stats();
        assert_eq!(
            (st.lost_packets, st.late, st.resets),
            (170, 0, 0),
            "{rpm:?}"
        );
        check_partition(&stream, 180.0, &unique_points(&packets), &run.scans);
        let short: Vec<f32> = run
            .scans
            .iter()
            .filter(|s| s.azimuth_coverage_deg < 300.0)
            .map(|s| s.azimuth_coverage_deg)
            .collect();
        assert!(short.len() >= 4, "{short:?}");
        // 120 lost packets are 576°, over a whole cut-to-cut revolution,
        // which therefore has no scan.
        let revs: Vec<i64> = run.scans.iter().map(|s| s.revolution).collect();
        assert!(revs.windows(2).any(|w| w[1] == w[0] + 2), "{revs:?}");
    }
}
