//! HydraView's output in the vocabulary of ROS 2, for every sink that
//! speaks it (the MCAP recorder now; the Foxglove and DDS outputs reuse
//! it): the topic names, the conversion of scans, colored clouds, rig
//! cameras and sync decisions into ROS 2 messages, and the mapping of the
//! pipeline's CLOCK_MONOTONIC onto the UTC stamps ROS 2 tools expect.
//!
//! Pure: it reads no clock (the shell measures the monotonic→UTC offset
//! and hands it in) and owns no file or socket. The CDR encoding itself is
//! the `ros2-msgs` crate's.
//!
//! Frames: clouds are in `lidar` (x forward, y left, z up); each camera's
//! images and `camera_info` are in the camera's optical frame, named after
//! the camera (x right, y down, z forward); `/tf_static` holds one
//! `lidar → <camera>` transform per rig camera.

#![warn(missing_docs)]

mod convert;
mod sync_msg;
mod topics;
mod utc;

pub use convert::{camera_info, colored_points, tf_static, velodyne_points, LIDAR_FRAME};
pub use sync_msg::sync_status;
pub use topics::{CameraTopics, Topics, DEFAULT_NAMESPACE};
pub use utc::UtcMapping;
