//! nav_msgs/Odometry (decode, and encode for tests and tools).

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::geometry_msgs::{PoseWithCovariance, TwistWithCovariance};
use crate::message::{ros_message, CdrDecode, CdrEncode};
use crate::schema;
use crate::std_msgs::Header;

/// nav_msgs/msg/Odometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Header (frame of the pose).
    pub header: Header,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// Pose in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// Velocity in `child_frame_id`.
    pub twist: TwistWithCovariance,
}

ros_message!(Odometry, "nav_msgs", "Odometry", schema::ODOMETRY);

impl CdrDecode for Odometry {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            child_frame_id: r.string()?,
            pose: PoseWithCovariance::read_cdr(r)?,
            twist: TwistWithCovariance::read_cdr(r)?,
        })
    }
}

impl CdrEncode for Odometry {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.string(&self.child_frame_id);
        self.pose.write_cdr(w);
        self.twist.write_cdr(w);
    }
}
