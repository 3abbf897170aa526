//! LiDAR→camera extrinsics from simulated noisy correspondences: board
//! corners in both frames (Kabsch + ICP) and corners with their pixels
//! (PnP). The issue asks for 0.2° and 1 cm.

use hydraview::calib::extrinsic::{icp, kabsch, IcpOptions};
use hydraview::calib::lens::Lens;
use hydraview::calib::pnp::solve_pnp;
use hydraview::calib::Pose;
use hydraview::rig::rotation_from_rpy_deg;
use nalgebra::Vector3;

/// LiDAR (x forward, z up) → camera (z forward, y down) axes.
const AXES: [[f64; 3]; 3] = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]];

/// A forward camera: the axis change turned by a small mounting error.
fn mounted(turn_deg: [f64; 3], t: [f64; 3]) -> Pose {
    let axes = Pose::from_rig(&AXES, t);
    let turn = Pose::from_rig(&rotation_from_rpy_deg(turn_deg), [0.0; 3]);
    Pose {
        rotation: turn.rotation * axes.rotation,
        translation: axes.translation,
    }
}

/// The true extrinsic.
fn truth() -> Pose {
    mounted([1.2, -0.8, 1.5], [0.04, -0.12, -0.06])
}

/// Deterministic Gaussian noise.
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f64 {
        let mut u = || {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// Four outer corners of a 0.9 × 0.7 m diamond board at each of twelve
/// places in front of the LiDAR (x forward).
fn lidar_corners() -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for (k, (x, y, z)) in [
        (2.5, 0.0, 0.0),
        (3.0, 1.0, 0.3),
        (3.5, -1.2, -0.2),
        (4.5, 0.5, 0.5),
        (2.2, -0.6, 0.4),
        (5.0, -1.5, 0.0),
        (3.2, 1.6, -0.3),
        (4.0, 0.0, -0.5),
        (2.8, 0.4, -0.4),
        (3.8, -0.4, 0.6),
        (2.4, 0.9, 0.0),
        (4.2, 1.2, 0.2),
    ]
    .into_iter()
    .enumerate()
    {
        let yaw = (k as f64 * 13.0 - 40.0).to_radians();
        let across = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
        let up = Vector3::z();
        let (s, c) = 45f64.to_radians().sin_cos();
        let ax = across * c + up * s;
        let ay = -across * s + up * c;
        let centre = Vector3::new(x, y, z);
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p: Vector3<f64> = centre + ax * (sx * 0.45) + ay * (sy * 0.35);
            out.push([p.x, p.y, p.z]);
        }
    }
    out
}

fn check(what: &str, got: &Pose, want: &Pose) {
    let rot = got.rotation_error_deg(want);
    let trans = (got.translation - want.translation).norm();
    eprintln!(
        "{what}: rotation off {rot:.4}°, translation off {:.2} mm",
        trans * 1e3
    );
    assert!(rot < 0.2, "{what}: rotation {rot}° off");
    assert!(trans < 0.01, "{what}: translation {trans} m off");
}

#[test]
fn kabsch_and_icp_from_noisy_corners() {
    let t = truth();
    let lidar = lidar_corners();
    let mut noise = Noise(3);
    // 5 mm per axis on the camera-side corners and on the LiDAR-side ones
    // (a plane/edge fit does about that on a 0.9 m board).
    let mut jitter = |p: Vector3<f64>| {
        [
            p.x + 0.005 * noise.next(),
            p.y + 0.005 * noise.next(),
            p.z + 0.005 * noise.next(),
        ]
    };
    let cam: Vec<[f64; 3]> = lidar
        .iter()
        .map(|p| jitter(t.apply(&Vector3::from(*p))))
        .collect();
    let lidar_noisy: Vec<[f64; 3]> = lidar.iter().map(|p| jitter(Vector3::from(*p))).collect();
    let k = kabsch(&lidar_noisy, &cam).unwrap();
    check("Kabsch", &k, &t);
    // ICP from a hand-measured guess (3° and 8 cm off), pairs unknown.
    let guess = mounted([0.0, 0.0, 0.0], [0.0, -0.05, -0.04]);
    let mut shuffled = cam.clone();
    shuffled.rotate_left(5);
    shuffled.swap(0, 17);
    let r = icp(&lidar_noisy, &shuffled, &guess, &IcpOptions::default()).unwrap();
    assert_eq!(r.matched, lidar.len());
    check("ICP", &r.pose, &t);
    assert!(r.rms_m < 0.02, "{r:?}");
}

#[test]
fn pnp_from_noisy_pixels() {
    let t = truth();
    let lens = Lens {
        fx: 520.0,
        fy: 518.0,
        cx: 318.0,
        cy: 242.0,
        distortion: [-0.28, 0.09, 0.0008, -0.0005, -0.01],
    };
    let mut noise = Noise(11);
    let mut object = Vec::new();
    let mut pixels = Vec::new();
    for p in lidar_corners() {
        let Some(q) = lens.project(&t.apply(&Vector3::from(p))) else {
            continue;
        };
        if q[0] < 0.0 || q[1] < 0.0 || q[0] > 639.0 || q[1] > 479.0 {
            continue;
        }
        object.push(p);
        pixels.push([q[0] + 0.5 * noise.next(), q[1] + 0.5 * noise.next()]);
    }
    assert!(object.len() >= 16, "only {} corners in view", object.len());
    let r = solve_pnp(&object, &pixels, &lens, 640, 480, None).unwrap();
    check("PnP", &r.pose, &t);
    assert!(r.rms_px < 1.0, "{r:?}");
    // One board's four corners alone (coplanar start) still land close.
    let r4 = solve_pnp(&object[..4], &pixels[..4], &lens, 640, 480, None).unwrap();
    assert!(r4.pose.rotation_error_deg(&t) < 2.0, "{r4:?}");
}
