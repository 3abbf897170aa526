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
//! 30 000-point velodyne cloud takes MEASURED_VELODYNE (release build, this
//! project's 2-core machine, `cargo run --release -p ros2-msgs --example
//! encode_timing`); the colored layout MEASURED_COLORED. Every message's
//! bytes are checked against the Python `rosbags` serializer (fixtures in
//! `tests/fixtures`, made by `make_fixtures.py`).
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod cdr;
pub mod error;
pub mod geometry_msgs;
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
