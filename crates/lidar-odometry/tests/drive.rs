//! The estimator on simulated drives (tests/room: a hall with pillars, a
//! VLP-16 moving with a constant twist): the estimated twist against the
//! truth, a standing rig, and bad scans that leave the state usable.

mod room;

use lidar_odometry::{Odometry, OdometryError};
use room::{Drive, Room};

/// Registers `scans` revolutions and returns the errors of every sample
/// after the first `settle`: (|v − v_true| m/s, |ω − ω_true| rad/s).
fn drive(speed: f64, yaw_rate: f64, seed: u64, scans: u64, settle: usize) -> Vec<(f64, f64)> {
    let room = Room::hall(120.0, 20.0);
    let mut d = Drive::new(-40.0, 0.0, speed, yaw_rate, seed);
    let mut odo = Odometry::builder().build();
    let mut errors = Vec::new();
    for k in 0..scans {
        let scan = d.scan(&room, k);
        match odo.register(&scan) {
            Ok(s) => {
                assert_eq!(s.stamp_ns, scan.last().unwrap().time_ns);
                let ev = (s.twist.linear_mps - d.twist.linear_mps).norm();
                let ew = (s.twist.angular_radps - d.twist.angular_radps).norm();
                eprintln!(
                    "scan {k}: v {:.3?} ω {:.4?} err {ev:.3} m/s {ew:.4} rad/s {:?}",
                    s.twist.linear_mps.as_slice(),
                    s.twist.angular_radps.as_slice(),
                    odo.stats()
                );
                errors.push((ev, ew));
            }
            Err(OdometryError::NoMotionYet { .. }) if k == 0 => {}
            Err(e) => panic!("scan {k}: {e}"),
        }
    }
    errors.split_off(settle.min(errors.len()))
}

fn worst(errors: &[(f64, f64)]) -> (f64, f64) {
    errors.iter().fold((0.0, 0.0), |(a, b), (v, w)| {
        (f64::max(a, *v), f64::max(b, *w))
    })
}

/// Tolerance of every sample from the second scan on (the first only
/// starts the map): |v − v_true| ≤ 0.3 m/s, |ω − ω_true| ≤ 0.025 rad/s.
/// Measured (seeds below): ≤ 0.21 m/s and ≤ 0.017 rad/s.
const TOL_MPS: f64 = 0.3;
const TOL_RADPS: f64 = 0.025;

#[test]
fn straight_drive_speed_within_tolerance() {
    for (speed, seed) in [(5.0, 1), (20.0, 2)] {
        let errors = drive(speed, 0.0, seed, 16, 0);
        let (v, w) = worst(&errors);
        eprintln!("straight {speed} m/s: worst {v:.3} m/s, {w:.4} rad/s");
        assert_eq!(
            errors.len(),
            15,
            "every scan after the first gives a sample"
        );
        assert!(v < TOL_MPS, "speed error {v} m/s at {speed} m/s");
        assert!(w < TOL_RADPS, "rotation-rate error {w} rad/s");
    }
}

#[test]
fn curve_speed_and_yaw_rate_within_tolerance() {
    for (speed, seed) in [(10.0, 3), (10.0, 4), (20.0, 5)] {
        let errors = drive(speed, 0.3, seed, 16, 0);
        let (v, w) = worst(&errors);
        eprintln!("curve {speed} m/s 0.3 rad/s seed {seed}: worst {v:.3} m/s, {w:.4} rad/s");
        assert_eq!(errors.len(), 15);
        assert!(v < TOL_MPS, "speed error {v} m/s");
        assert!(w < TOL_RADPS, "yaw-rate error {w} rad/s");
    }
}

#[test]
fn standing_rig_gives_zero_velocity() {
    let errors = drive(0.0, 0.0, 6, 8, 0);
    let (v, w) = worst(&errors);
    eprintln!("standing: worst {v:.4} m/s, {w:.5} rad/s");
    assert!(v < 0.05 && w < 0.003, "standing: {v} m/s {w} rad/s");
}

#[test]
fn bad_scans_are_errors_and_the_state_stays_usable() {
    let room = Room::hall(120.0, 20.0);
    let mut d = Drive::new(-40.0, 0.0, 10.0, 0.0, 7);
    let mut odo = Odometry::builder().build();
    let scans: Vec<_> = (0..6).map(|k| d.scan(&room, k)).collect();
    assert_eq!(
        odo.register(&[]),
        Err(OdometryError::EmptyScan),
        "empty before the first"
    );
    assert!(matches!(
        odo.register(&scans[0]),
        Err(OdometryError::NoMotionYet { .. })
    ));
    odo.register(&scans[1]).unwrap();
    odo.register(&scans[2]).unwrap();
    let before = (odo.pose(), odo.twist(), odo.stats());

    assert_eq!(odo.register(&[]), Err(OdometryError::EmptyScan));
    // Every point in one voxel.
    let mut clump = scans[3].clone();
    for (i, p) in clump.iter_mut().enumerate() {
        (p.x, p.y, p.z) = (5.0 + (i % 7) as f32 * 0.01, 0.2, 0.1);
    }
    assert!(matches!(
        odo.register(&clump),
        Err(OdometryError::TooFewPoints { voxels: 1, .. })
    ));
    let mut nan = scans[3].clone();
    nan[100].y = f32::NAN;
    assert!(matches!(
        odo.register(&nan),
        Err(OdometryError::NotFinite { index: 100, .. })
    ));
    let mut long = scans[3].clone();
    long[0].time_ns -= 2_000_000_000;
    assert!(matches!(
        odo.register(&long),
        Err(OdometryError::Span { .. })
    ));
    // An old scan again.
    assert!(matches!(
        odo.register(&scans[1]),
        Err(OdometryError::OutOfOrder { .. })
    ));
    assert_eq!(
        (odo.pose(), odo.twist(), odo.stats()),
        before,
        "state untouched"
    );

    // And the drive goes on as if nothing had come.
    for scan in &scans[3..] {
        let s = odo.register(scan).unwrap();
        assert!((s.twist.linear_mps.x - 10.0).abs() < 0.3, "{:?}", s.twist);
    }
}

#[test]
fn a_long_gap_starts_a_new_map() {
    let room = Room::hall(120.0, 20.0);
    let mut d = Drive::new(-40.0, 0.0, 5.0, 0.0, 8);
    let mut odo = Odometry::builder().build();
    let _ = odo.register(&d.scan(&room, 0));
    odo.register(&d.scan(&room, 1)).unwrap();
    // 2 s later (the worker dropped scans, or the sensor stopped).
    assert!(matches!(
        odo.register(&d.scan(&room, 21)),
        Err(OdometryError::NoMotionYet { .. })
    ));
    odo.register(&d.scan(&room, 22)).unwrap();
}

/// A corridor 600 m × 20 m (its ends beyond the sensor's 100 m): walls,
/// floor and ceiling only, or with a car-sized box every `every_m` along
/// each side (None: bare).
fn corridor(every_m: Option<f64>) -> Room {
    let mut room = Room::hall(600.0, 20.0);
    room.pillars.clear();
    if let Some(step) = every_m {
        let mut x = -300.0;
        let mut k = 0;
        while x < 300.0 {
            for side in [-1.0, 1.0] {
                let y = side * (7.5 + 0.5 * f64::from(k % 3));
                let x = x + side * 2.0;
                room.pillars.push(room::Aabb {
                    min: [x - 2.2, y - 0.9, 0.0],
                    max: [x + 2.2, y + 0.9, 1.5],
                });
            }
            x += step;
            k += 1;
        }
    }
    room
}

/// Registers `scans` revolutions of `d` through `room` with `odo`, the
/// twist set to `seed` after the first; per sample (|v − v_true| m/s,
/// stats).
fn run(
    odo: &mut Odometry,
    room: &Room,
    d: &mut Drive,
    scans: u64,
    seed: Option<ego_motion::Twist>,
) -> Vec<(f64, lidar_odometry::RegistrationStats)> {
    let mut out = Vec::new();
    for k in 0..scans {
        let scan = d.scan(room, k);
        match odo.register(&scan) {
            Ok(s) => {
                let ev = (s.twist.linear_mps - d.twist.linear_mps).norm();
                eprintln!(
                    "scan {k}: v {:.3?} err {ev:.3} m/s {:?}",
                    s.twist.linear_mps.as_slice(),
                    odo.stats()
                );
                out.push((ev, odo.stats()));
            }
            Err(OdometryError::NoMotionYet { .. }) if k == 0 => {
                if let Some(t) = seed {
                    odo.set_twist(t);
                }
            }
            Err(e) => panic!("scan {k}: {e}"),
        }
    }
    out
}

#[test]
fn sparse_corridor_at_20_mps_from_a_standing_start() {
    // 2 m between two scans, a parked car every 9 m, turning: the start
    // is searched for (this simulator's scans the estimator before the
    // search also got right; the street of `hydraview sim`, where it did
    // not, is tests/motion_compensation.rs in the root crate).
    let room = corridor(Some(9.0));
    for seed in [21, 22] {
        let mut d = Drive::new(-100.0, -4.0, 20.0, 0.3, seed);
        let errors = run(&mut Odometry::builder().build(), &room, &mut d, 12, None);
        let worst = errors.iter().map(|e| e.0).fold(0.0, f64::max);
        eprintln!("sparse corridor seed {seed}: worst {worst:.3} m/s");
        assert_eq!(errors.len(), 11);
        // Looser than the hall's: one car end every few metres is all
        // that pins the speed here (measured ≤ 0.65 m/s).
        assert!(worst < 1.0, "speed error {worst} m/s");
        assert!(
            errors.iter().all(|e| e.1.degenerate == 0),
            "observed, not held"
        );
    }
}

#[test]
fn bare_corridor_is_degenerate_and_keeps_the_prediction() {
    let room = corridor(None);
    let mut d = Drive::new(-100.0, -4.0, 15.0, 0.0, 23);
    let truth = d.twist;
    let mut odo = Odometry::builder().build();
    let samples = run(&mut odo, &room, &mut d, 10, Some(truth));
    assert_eq!(samples.len(), 9);
    for (err, stats) in &samples {
        assert!(stats.degenerate >= 1, "{stats:?}");
        assert!(stats.weakest_share < 0.02, "{stats:?}");
        assert!(stats.weakest_direction[0].abs() > 0.95, "{stats:?}");
        assert!(*err < TOL_MPS, "speed error {err} m/s");
    }

    let mut d = Drive::new(-100.0, -4.0, 15.0, 0.0, 23);
    let mut free = Odometry::builder().degenerate_share(0.0).build();
    let old = run(&mut free, &room, &mut d, 10, Some(truth));
    let old_worst = old.iter().map(|e| e.0).fold(0.0, f64::max);
    eprintln!("bare corridor, every direction updated: worst {old_worst:.3} m/s");
    assert!(old_worst > 5.0, "the held update is what keeps it");
}
