//! Projection and undistortion against OpenCV (`cv2.projectPoints`,
//! `cv2.undistortPoints`) on the six cameras of
//! `../shared/data/projection/opencv_reference.json`.

use hydraview::projection::CameraModel;
use hydraview::rig::{extrinsic, Camera, PixelFormat};
use serde_json::Value;

const REFERENCE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/projection/opencv_reference.json"
);

/// Pixel agreement demanded with OpenCV's projection.
const PROJECT_TOL_PX: f64 = 0.01;
/// Pixel agreement demanded of the undistort round trip inside the image.
const ROUND_TRIP_TOL_PX: f64 = 0.05;

struct RefPoint {
    lidar: [f64; 3],
    camera: [f64; 3],
    in_front: bool,
    uv: Option<[f64; 2]>,
    uv_roundtrip: Option<[f64; 2]>,
}

struct RefCamera {
    cam: Camera,
    points: Vec<RefPoint>,
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("reference: {what} is not a number: {v}"))
}

fn vec3(v: &Value, what: &str) -> [f64; 3] {
    let a = v
        .as_array()
        .unwrap_or_else(|| panic!("reference: {what} is not an array"));
    assert_eq!(a.len(), 3, "reference: {what} has {} entries", a.len());
    [num(&a[0], what), num(&a[1], what), num(&a[2], what)]
}

fn vec2(v: &Value, what: &str) -> Option<[f64; 2]> {
    let a = v.as_array()?;
    assert_eq!(a.len(), 2, "reference: {what} has {} entries", a.len());
    Some([num(&a[0], what), num(&a[1], what)])
}

fn load() -> Vec<RefCamera> {
    let text = std::fs::read_to_string(REFERENCE).unwrap_or_else(|e| {
        panic!("cannot read the OpenCV reference {REFERENCE}: {e} (the shared data folder must sit beside the repository)")
    });
    let doc: Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{REFERENCE}: not JSON: {e}"));
    let cams = doc["cameras"]
        .as_array()
        .unwrap_or_else(|| panic!("{REFERENCE}: no `cameras` array"));
    cams.iter()
        .map(|c| {
            let name = c["name"].as_str().unwrap_or("?").to_string();
            let k = &c["K"];
            let d: Vec<f64> = c["dist_k1_k2_p1_p2_k3"]
                .as_array()
                .unwrap_or_else(|| panic!("{name}: no distortion"))
                .iter()
                .map(|v| num(v, "distortion"))
                .collect();
            let r = &c["R_lidar_to_camera"];
            let cam = Camera {
                name: name.clone(),
                device: format!("/dev/{name}"),
                width: num(&c["width"], "width") as u32,
                height: num(&c["height"], "height") as u32,
                format: PixelFormat::Mjpg,
                fps: 30.0,
                fx: num(&k[0][0], "fx"),
                fy: num(&k[1][1], "fy"),
                cx: num(&k[0][2], "cx"),
                cy: num(&k[1][2], "cy"),
                distortion: [d[0], d[1], d[2], d[3], d[4]],
                rotation: [vec3(&r[0], "R"), vec3(&r[1], "R"), vec3(&r[2], "R")],
                translation: vec3(&c["T_lidar_to_camera"], "T"),
                latency_ms: 0.0,
                exposure_ms: 10.0,
                exposure_auto: false,
                gain: None,
                rectify: false,
            };
            let points = c["points"]
                .as_array()
                .unwrap_or_else(|| panic!("{name}: no points"))
                .iter()
                .map(|p| RefPoint {
                    lidar: vec3(&p["lidar_xyz"], "lidar_xyz"),
                    camera: vec3(&p["camera_xyz"], "camera_xyz"),
                    in_front: p["in_front"]
                        .as_bool()
                        .unwrap_or_else(|| panic!("{name}: in_front not a bool")),
                    uv: vec2(&p["uv_distorted"], "uv_distorted"),
                    uv_roundtrip: vec2(&p["uv_undistorted_roundtrip"], "uv_undistorted_roundtrip"),
                })
                .collect();
            RefCamera { cam, points }
        })
        .collect()
}

#[test]
fn reference_has_six_cameras_with_points() {
    let cams = load();
    assert_eq!(cams.len(), 6);
    for c in &cams {
        assert_eq!(c.points.len(), 400, "{}", c.cam.name);
    }
}

#[test]
fn extrinsic_matches_opencv_camera_coordinates() {
    for c in load() {
        for p in &c.points {
            let got = extrinsic::lidar_to_camera(&c.cam, p.lidar);
            for k in 0..3 {
                assert!(
                    (got[k] - p.camera[k]).abs() < 1e-9,
                    "{}: {got:?} vs {:?}",
                    c.cam.name,
                    p.camera
                );
            }
            assert_eq!(
                p.in_front,
                p.camera[2] > 0.0,
                "{}: in_front flag",
                c.cam.name
            );
        }
    }
}

#[test]
fn project_unchecked_matches_opencv_within_a_hundredth_of_a_pixel() {
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for c in load() {
        let m = CameraModel::new(&c.cam);
        for p in c.points.iter().filter(|p| p.in_front) {
            let want =
                p.uv.unwrap_or_else(|| panic!("{}: in-front point without uv", c.cam.name));
            let (u, v, z) = m
                .project_unchecked(p.lidar)
                .expect("in front of the camera");
            let err = (u - want[0]).hypot(v - want[1]);
            assert!(
                err < PROJECT_TOL_PX,
                "{}: ({u}, {v}) vs OpenCV {want:?}: {err} px",
                c.cam.name
            );
            assert!((z - p.camera[2]).abs() < 1e-9);
            worst = worst.max(err);
            n += 1;
        }
    }
    assert!(n > 2000, "only {n} in-front points checked");
    eprintln!("project_unchecked: worst {worst:.2e} px over {n} points");
}

#[test]
fn project_f32_matches_opencv_inside_the_image_and_rejects_outside() {
    let (mut inside, mut outside) = (0, 0);
    let mut worst: f64 = 0.0;
    for c in load() {
        let m = CameraModel::new(&c.cam);
        for p in c.points.iter().filter(|p| p.in_front) {
            let want = p.uv.expect("in-front point has uv");
            // Points within a hundredth of a pixel of the edge may go either way.
            let margin =
                |a: f64, hi: f64| (a + 0.5).abs() < 0.011 || (a - (hi - 0.5)).abs() < 0.011;
            if margin(want[0], f64::from(m.width())) || margin(want[1], f64::from(m.height())) {
                continue;
            }
            let got = m.project([p.lidar[0] as f32, p.lidar[1] as f32, p.lidar[2] as f32]);
            if m.contains(want[0], want[1]) {
                let q = got.unwrap_or_else(|| {
                    panic!(
                        "{}: OpenCV puts {want:?} inside, project said None",
                        c.cam.name
                    )
                });
                let err = (f64::from(q.u) - want[0]).hypot(f64::from(q.v) - want[1]);
                assert!(
                    err < PROJECT_TOL_PX,
                    "{}: f32 ({}, {}) vs {want:?}: {err} px",
                    c.cam.name,
                    q.u,
                    q.v
                );
                assert!((f64::from(q.depth) - p.camera[2]).abs() < 1e-4 * p.camera[2]);
                let (pu, pv) = q.pixel();
                assert!(pu < m.width() && pv < m.height());
                worst = worst.max(err);
                inside += 1;
            } else {
                assert!(
                    got.is_none(),
                    "{}: OpenCV puts {want:?} outside, project gave {got:?}",
                    c.cam.name
                );
                outside += 1;
            }
        }
    }
    assert!(
        inside > 1000 && outside > 300,
        "inside {inside}, outside {outside}"
    );
    eprintln!(
        "project (f32): worst {worst:.2e} px over {inside} in-image points; {outside} rejected"
    );
}

#[test]
fn undistort_round_trip_inside_the_image() {
    let mut worst: f64 = 0.0;
    let mut opencv_worst: f64 = 0.0;
    for c in load() {
        let m = CameraModel::new(&c.cam);
        for p in c.points.iter().filter(|p| p.in_front) {
            let uv = p.uv.expect("in-front point has uv");
            if !m.contains(uv[0], uv[1]) {
                continue;
            }
            // The ideal pinhole pixel, from the camera-frame point.
            let ideal = [
                c.cam.fx * p.camera[0] / p.camera[2] + c.cam.cx,
                c.cam.fy * p.camera[1] / p.camera[2] + c.cam.cy,
            ];
            let (u, v) = m.undistort_pixel(uv[0], uv[1]);
            let err = (u - ideal[0]).hypot(v - ideal[1]);
            assert!(
                err < ROUND_TRIP_TOL_PX,
                "{}: undistort {uv:?} -> ({u}, {v}), ideal {ideal:?}",
                c.cam.name
            );
            worst = worst.max(err);
            if let Some(cv) = p.uv_roundtrip {
                opencv_worst = opencv_worst.max((cv[0] - ideal[0]).hypot(cv[1] - ideal[1]));
            }
        }
    }
    eprintln!("undistort round trip: ours worst {worst:.2e} px, cv2.undistortPoints worst {opencv_worst:.2e} px");
}

#[test]
fn points_behind_the_camera_are_rejected() {
    for c in load() {
        let m = CameraModel::new(&c.cam);
        let centre = c.cam.centre_in_lidar();
        let mut n = 0;
        for p in c.points.iter().filter(|p| p.in_front) {
            // Mirror the point through the optical centre: X_cam → −X_cam.
            let behind = [
                2.0 * centre[0] - p.lidar[0],
                2.0 * centre[1] - p.lidar[1],
                2.0 * centre[2] - p.lidar[2],
            ];
            let z = extrinsic::lidar_to_camera(&c.cam, behind)[2];
            assert!(z < 0.0);
            assert_eq!(m.project_unchecked(behind), None, "{}", c.cam.name);
            assert_eq!(
                m.project([behind[0] as f32, behind[1] as f32, behind[2] as f32]),
                None
            );
            n += 1;
        }
        assert!(n > 0);
        // A millimetre behind the optical centre, on the axis (R's third row
        // is the optical axis in the LiDAR frame).
        let axis = c.cam.rotation[2];
        let just_behind = [
            centre[0] - 1e-3 * axis[0],
            centre[1] - 1e-3 * axis[1],
            centre[2] - 1e-3 * axis[2],
        ];
        assert_eq!(m.project_unchecked(just_behind), None, "{}", c.cam.name);
    }
}
