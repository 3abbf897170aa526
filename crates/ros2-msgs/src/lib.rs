//! ROS 2 messages for HydraView recordings: CDR encoding (XCDR1
//! little-endian with the `00 01 00 00` encapsulation header, as DDS and
//! rosbag2/MCAP use) and the `ros2msg` schema texts (the concatenated form
//! rosbag2 writes into MCAP schema records) of the few message types
//! HydraView publishes or reads: point clouds, images, camera info, tf,
//! raw Velodyne scans, and odometry (decode).
//!
//! The CDR writer is hand-written rather than a serde-based CDR crate:
//! the message set is tiny and fixed, and the hot messages are point
//! clouds whose points are written straight from plain structs into the
//! message buffer ([`point_cloud`]) — no intermediate `data: Vec<u8>`, no
//! serde data model round trip, one allocation sized up front. Encoding a
//! 30 000-point velodyne cloud (720 kB of CDR) takes a median 44 µs (p95
//! 62 µs), the colored layout 53 µs (p95 70 µs), fresh buffer included
//! (release build on this project's 2-core machine, `cargo run --release
//! -p ros2-msgs --example encode_timing`): about memory bandwidth, so no
//! point in anything cleverer. Every message's bytes are checked against
//! the Python `rosbags` serializer (`tests/fixtures/*.cdr`, made by
//! `tests/fixtures/make_fixtures.py`), and rosbags parses each schema text
//! and decodes our CDR with it (`tests/rosbags_live.rs`, with
//! `HYDRAVIEW_PYTHON`).
//!
//! ```
//! use ros2_msgs::point_cloud::{encode_velodyne_cloud, VelodynePoint};
//! use ros2_msgs::sensor_msgs::PointCloud2;
//! use ros2_msgs::std_msgs::Header;
//! use ros2_msgs::RosMessage;
//!
//! let points = [VelodynePoint { x: 1.0, y: 2.0, z: 0.5, intensity: 7.0, ring: 3, time: 0.0 }];
//! let mut cdr = Vec::new();
//! encode_velodyne_cloud(&Header::new(1_700_000_000_000_000_000, "velodyne"), &points, &mut cdr);
//! assert_eq!(&cdr[..4], &[0, 1, 0, 0]);
//! assert_eq!(PointCloud2::TYPE_NAME, "sensor_msgs/msg/PointCloud2");
//! assert_eq!(PointCloud2::DDS_TYPE_NAME, "sensor_msgs::msg::dds_::PointCloud2_");
//! assert!(PointCloud2::schema().contains("MSG: std_msgs/Header"));
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod cdr;
pub mod error;
pub mod geometry_msgs;
pub mod hydraview_msgs;
pub mod message;
pub mod nav_msgs;
pub mod point_cloud;
pub mod schema;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;
pub mod velodyne_msgs;

pub use cdr::{CdrReader, CdrWriter};
pub use error::DecodeError;
pub use message::{CdrDecode, CdrEncode, RosMessage};
