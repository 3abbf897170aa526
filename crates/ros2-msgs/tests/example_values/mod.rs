//! The fixed example values of `fixtures/make_fixtures.py`, encoded with
#![allow(dead_code)] // each test crate uses a different part
//! ros2-msgs.

use std::borrow::Cow;

use ros2_msgs::geometry_msgs::{
    Point, Pose, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistWithCovariance, Vector3,
};
use ros2_msgs::nav_msgs::Odometry;
use ros2_msgs::point_cloud::{
    encode_colored_cloud, encode_velodyne_cloud, ColoredPoint, VelodynePoint,
};
use ros2_msgs::sensor_msgs::{
    encode_depth_32fc1, CameraInfo, CompressedImage, Image, PointCloud2, RegionOfInterest,
};
use ros2_msgs::std_msgs::{Header, Time};
use ros2_msgs::tf2_msgs::TFMessage;
use ros2_msgs::velodyne_msgs::{VelodynePacket, VelodyneScan, VELODYNE_PACKET_SIZE};
use ros2_msgs::{CdrEncode, RosMessage};

/// One encoded example.
pub struct Example {
    /// Fixture file stem.
    pub name: &'static str,
    /// ROS 2 type name.
    pub type_name: &'static str,
    /// The ros2msg schema.
    pub schema: String,
    /// The CDR message.
    pub cdr: Vec<u8>,
}

pub fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 123_456_789,
        },
        frame_id: frame.to_owned(),
    }
}

pub fn velodyne_points() -> Vec<VelodynePoint> {
    let p = |x, y, z, intensity, ring, time| VelodynePoint {
        x,
        y,
        z,
        intensity,
        ring,
        time,
    };
    vec![
        p(1.0, 2.0, 3.0, 10.0, 0, 0.0),
        p(-1.5, 0.25, 0.5, 200.0, 15, 0.05),
        p(100.0, -100.0, 0.001, 0.0, 7, 0.0999),
    ]
}

pub fn colored_points() -> Vec<ColoredPoint> {
    let p = |x, y, z, intensity, r, g, b, camera| ColoredPoint {
        x,
        y,
        z,
        intensity,
        r,
        g,
        b,
        camera,
    };
    vec![
        p(0.5, -0.5, 1.25, 33.0, 255, 128, 1, 0),
        p(12.0, 3.0, -0.75, 90.0, 10, 20, 30, 5),
    ]
}

pub const DEPTH: [f32; 6] = [0.5, 1.0, 1.5, 2.0, 2.5, 30.0];

pub fn packet_bytes(k: usize) -> [u8; VELODYNE_PACKET_SIZE] {
    let mut data = [0u8; VELODYNE_PACKET_SIZE];
    for (i, b) in data.iter_mut().enumerate() {
        *b = ((i * 7 + k) % 256) as u8;
    }
    data
}

pub fn odometry() -> Odometry {
    let mut pose_cov = [0.0; 36];
    let mut twist_cov = [0.0; 36];
    for i in 0..36 {
        pose_cov[i] = i as f64 * 0.5;
        twist_cov[i] = 0.0 - i as f64 * 0.25; // +0.0 at i = 0, as in Python
    }
    Odometry {
        header: header("odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.6,
                    w: 0.8,
                },
            },
            covariance: pose_cov,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: 0.5,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.1,
                },
            },
            covariance: twist_cov,
        },
    }
}

fn example<T: RosMessage>(name: &'static str, cdr: Vec<u8>) -> Example {
    Example {
        name,
        type_name: T::TYPE_NAME,
        schema: T::schema(),
        cdr,
    }
}

pub fn all() -> Vec<Example> {
    let mut velodyne_cloud = Vec::new();
    encode_velodyne_cloud(&header("velodyne"), &velodyne_points(), &mut velodyne_cloud);
    let mut colored_cloud = Vec::new();
    encode_colored_cloud(&header("base_link"), &colored_points(), &mut colored_cloud);
    let jpeg = [0xFF, 0xD8, 0xFF, 0xE0, 1, 2, 3, 4, 5, 0xFF, 0xD9];
    let compressed = CompressedImage {
        header: header("camera_0"),
        format: Cow::Borrowed("jpeg"),
        data: &jpeg,
    }
    .to_cdr();
    let mut depth = Vec::new();
    encode_depth_32fc1(&header("camera_1"), 3, 2, &DEPTH, &mut depth);
    let camera_info = CameraInfo {
        header: header("camera_2"),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![-0.1, 0.01, 0.001, -0.002, 0.0],
        k: [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            500.0, 0.0, 320.0, 0.0, 0.0, 501.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest {
            x_offset: 10,
            y_offset: 20,
            height: 100,
            width: 200,
            do_rectify: true,
        },
    }
    .to_cdr();
    let tf = TFMessage {
        transforms: vec![
            TransformStamped {
                header: header("base_link"),
                child_frame_id: "velodyne".into(),
                transform: Transform {
                    translation: Vector3 {
                        x: 0.1,
                        y: 0.0,
                        z: 1.2,
                    },
                    rotation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.3826834,
                        w: 0.9238795,
                    },
                },
            },
            TransformStamped {
                header: header("base_link"),
                child_frame_id: "camera_0".into(),
                transform: Transform {
                    translation: Vector3 {
                        x: -0.05,
                        y: 0.2,
                        z: 1.1,
                    },
                    rotation: Quaternion {
                        x: 0.5,
                        y: -0.5,
                        z: 0.5,
                        w: -0.5,
                    },
                },
            },
        ],
    }
    .to_cdr();
    let (p0, p1) = (packet_bytes(0), packet_bytes(1));
    let packets = [
        VelodynePacket {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 100,
            },
            data: &p0,
        },
        VelodynePacket {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 101,
            },
            data: &p1,
        },
    ];
    let scan = VelodyneScan {
        header: header("velodyne"),
        packets: &packets,
    }
    .to_cdr();
    vec![
        example::<PointCloud2>("velodyne_cloud", velodyne_cloud),
        example::<PointCloud2>("colored_cloud", colored_cloud),
        example::<CompressedImage>("compressed_image", compressed),
        example::<Image>("depth_image", depth),
        example::<CameraInfo>("camera_info", camera_info),
        example::<TFMessage>("tf", tf),
        example::<VelodyneScan>("velodyne_scan", scan),
        example::<Odometry>("odometry", odometry().to_cdr()),
    ]
}
