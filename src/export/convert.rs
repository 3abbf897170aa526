//! HydraView's data as ROS 2 messages.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use ros2_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use ros2_msgs::point_cloud::{ColoredPoint as RosColoredPoint, VelodynePoint};
use ros2_msgs::sensor_msgs::{CameraInfo, RegionOfInterest};
use ros2_msgs::std_msgs::Header;
use ros2_msgs::tf2_msgs::TFMessage;
use velodyne::Point;

use crate::fusion::ColoredPoint;
use crate::rig::{Camera, Rig};

/// The frame id of the LiDAR and of every cloud.
pub const LIDAR_FRAME: &str = "lidar";

/// A scan's points in the ROS velodyne layout (`time` in seconds from the
/// scan's first firing), appended to `out` (cleared first).
pub fn velodyne_points(points: &[Point], scan_start_ns: u64, out: &mut Vec<VelodynePoint>) {
    out.clear();
    out.extend(points.iter().map(|p| VelodynePoint {
        x: p.x,
        y: p.y,
        z: p.z,
        intensity: f32::from(p.intensity),
        ring: u16::from(p.ring),
        time: (p.time_ns.saturating_sub(scan_start_ns) as f64 * 1e-9) as f32,
    }));
}

/// A fused frame's colored points for `points_colored`, appended to `out`
/// (one camera's cloud after another's).
pub fn colored_points(points: &[ColoredPoint], out: &mut Vec<RosColoredPoint>) {
    out.extend(points.iter().map(|p| RosColoredPoint {
        x: p.x,
        y: p.y,
        z: p.z,
        intensity: f32::from(p.intensity),
        r: p.r,
        g: p.g,
        b: p.b,
        camera: p.camera,
    }));
}

/// A rig camera's `camera_info`: K and the five Brown-Conrady terms as
/// `plumb_bob` (OpenCV order k1 k2 p1 p2 k3, as ROS uses), R identity and
/// P = [K′ | 0]: K′ the pinhole matrix of the rectified image
/// ([`crate::rectify::optimal_new_k`]) for a camera with `rectify = true`
/// (what HydraView publishes and what `image_proc` would make of the raw
/// images recorded), else K (images not rectified).
pub fn camera_info(camera: &Camera, stamp_ns: u64) -> CameraInfo {
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    let [pfx, pfy, pcx, pcy] = if camera.rectify {
        crate::rectify::optimal_new_k(camera)
    } else {
        [fx, fy, cx, cy]
    };
    CameraInfo {
        header: Header::new(stamp_ns, camera.name.clone()),
        height: camera.height,
        width: camera.width,
        distortion_model: "plumb_bob".to_owned(),
        d: camera.distortion.to_vec(),
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [pfx, 0.0, pcx, 0.0, 0.0, pfy, pcy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

/// The rig's `lidar → <camera>` transforms for `/tf_static`. The rig holds
/// `X_cam = R·X_lidar + T`; a TF transform from parent to child gives the
/// child's pose in the parent, i.e. `X_lidar = Rᵀ·X_cam − Rᵀ·T`.
pub fn tf_static(rig: &Rig, stamp_ns: u64) -> TFMessage {
    let transforms = rig
        .cameras
        .iter()
        .map(|c| {
            let r = Matrix3::from_fn(|i, j| c.rotation[i][j]);
            let t = nalgebra::Vector3::from(c.translation);
            let rt = r.transpose();
            let origin = -(rt * t);
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rt));
            TransformStamped {
                header: Header::new(stamp_ns, LIDAR_FRAME),
                child_frame_id: c.name.clone(),
                transform: Transform {
                    translation: Vector3 {
                        x: origin.x,
                        y: origin.y,
                        z: origin.z,
                    },
                    rotation: Quaternion {
                        x: q.i,
                        y: q.j,
                        z: q.k,
                        w: q.w,
                    },
                },
            }
        })
        .collect();
    TFMessage { transforms }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Rig {
        Rig::from_toml_str(include_str!("../../config/rig.toml")).expect("shipped rig")
    }

    #[test]
    fn tf_maps_the_camera_origin_into_the_lidar_frame() {
        let rig = rig();
        let tf = tf_static(&rig, 5);
        assert_eq!(tf.transforms.len(), rig.cameras.len());
        for (c, t) in rig.cameras.iter().zip(&tf.transforms) {
            // The camera's origin, moved by the transform, is where the rig
            // says the camera sits in the LiDAR frame.
            let want = crate::rig::extrinsic::camera_to_lidar(c, [0.0, 0.0, 0.0]);
            let got = [
                t.transform.translation.x,
                t.transform.translation.y,
                t.transform.translation.z,
            ];
            for k in 0..3 {
                assert!(
                    (want[k] - got[k]).abs() < 1e-9,
                    "{}: {want:?} vs {got:?}",
                    c.name
                );
            }
            // And its optical axis (z) points where R says.
            let q = &t.transform.rotation;
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
            let z = q * nalgebra::Vector3::z();
            let want =
                Matrix3::from_fn(|i, j| c.rotation[i][j]).transpose() * nalgebra::Vector3::z();
            assert!((z - want).norm() < 1e-9, "{}", c.name);
            assert_eq!(t.child_frame_id, c.name);
        }
    }

    #[test]
    fn camera_info_carries_k_and_plumb_bob() {
        let rig = rig();
        let c = &rig.cameras[1];
        let info = camera_info(c, 0);
        assert_eq!(info.k[0], c.fx);
        assert_eq!(info.k[2], c.cx);
        assert_eq!(info.k[5], c.cy);
        assert_eq!(info.p[5], c.fy);
        assert_eq!(info.d, c.distortion.to_vec());
        assert_eq!((info.width, info.height), (c.width, c.height));
        assert_eq!(info.p[0], c.fx);
        // Rectified: P is the pinhole K′ of the published image, K and D
        // still the lens (of the raw images recorded).
        let mut r = c.clone();
        r.rectify = true;
        let info = camera_info(&r, 0);
        let k = crate::rectify::optimal_new_k(&r);
        assert_ne!(k[0], c.fx);
        assert_eq!([info.p[0], info.p[5], info.p[2], info.p[6]], k);
        assert_eq!(info.k[0], c.fx);
        assert_eq!(info.d, c.distortion.to_vec());
    }

    #[test]
    fn point_time_is_seconds_from_the_scan_start() {
        let p = Point {
            time_ns: 1_050_000_000,
            ring: 3,
            intensity: 9,
            ..Point::default()
        };
        let mut out = Vec::new();
        velodyne_points(&[p], 1_000_000_000, &mut out);
        assert!((out[0].time - 0.05).abs() < 1e-7);
        assert_eq!((out[0].ring, out[0].intensity), (3, 9.0));
    }
}
