//! geometry_msgs: Vector3, Point, Quaternion, Transform, TransformStamped,
//! Pose, PoseWithCovariance, Twist, TwistWithCovariance.

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::message::{ros_message, CdrDecode, CdrEncode};
use crate::schema;
use crate::std_msgs::Header;

macro_rules! xyz {
    ($ty:ident, $name:literal, $def:path, $doc:literal) => {
        #[doc = $doc]
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        pub struct $ty {
            /// x
            pub x: f64,
            /// y
            pub y: f64,
            /// z
            pub z: f64,
        }

        ros_message!($ty, "geometry_msgs", $name, $def);

        impl CdrEncode for $ty {
            fn write_cdr(&self, w: &mut CdrWriter<'_>) {
                w.f64(self.x);
                w.f64(self.y);
                w.f64(self.z);
            }
        }

        impl CdrDecode for $ty {
            fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
                Ok(Self {
                    x: r.f64()?,
                    y: r.f64()?,
                    z: r.f64()?,
                })
            }
        }
    };
}

xyz!(
    Vector3,
    "Vector3",
    schema::VECTOR3,
    "geometry_msgs/msg/Vector3."
);
xyz!(Point, "Point", schema::POINT, "geometry_msgs/msg/Point.");

/// geometry_msgs/msg/Quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
    /// w
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation (the .msg default: w = 1).
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

ros_message!(
    Quaternion,
    "geometry_msgs",
    "Quaternion",
    schema::QUATERNION
);

impl CdrEncode for Quaternion {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
        w.f64(self.w);
    }
}

impl CdrDecode for Quaternion {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            x: r.f64()?,
            y: r.f64()?,
            z: r.f64()?,
            w: r.f64()?,
        })
    }
}

/// geometry_msgs/msg/Transform.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Transform {
    /// Translation, metres.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

ros_message!(Transform, "geometry_msgs", "Transform", schema::TRANSFORM);

impl CdrEncode for Transform {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.translation.write_cdr(w);
        self.rotation.write_cdr(w);
    }
}

/// geometry_msgs/msg/TransformStamped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// Header (the parent frame).
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Child frame pose in the parent frame.
    pub transform: Transform,
}

ros_message!(
    TransformStamped,
    "geometry_msgs",
    "TransformStamped",
    schema::TRANSFORM_STAMPED
);

impl CdrEncode for TransformStamped {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.string(&self.child_frame_id);
        self.transform.write_cdr(w);
    }
}

/// geometry_msgs/msg/Pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

ros_message!(Pose, "geometry_msgs", "Pose", schema::POSE);

impl CdrEncode for Pose {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.position.write_cdr(w);
        self.orientation.write_cdr(w);
    }
}

impl CdrDecode for Pose {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            position: Point::read_cdr(r)?,
            orientation: Quaternion::read_cdr(r)?,
        })
    }
}

/// geometry_msgs/msg/Twist.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity.
    pub linear: Vector3,
    /// Angular velocity.
    pub angular: Vector3,
}

ros_message!(Twist, "geometry_msgs", "Twist", schema::TWIST);

impl CdrEncode for Twist {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.linear.write_cdr(w);
        self.angular.write_cdr(w);
    }
}

impl CdrDecode for Twist {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            linear: Vector3::read_cdr(r)?,
            angular: Vector3::read_cdr(r)?,
        })
    }
}

/// geometry_msgs/msg/PoseWithCovariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCovariance {
    /// Pose.
    pub pose: Pose,
    /// Row-major 6x6 covariance (x, y, z, rot x, rot y, rot z).
    pub covariance: [f64; 36],
}

ros_message!(
    PoseWithCovariance,
    "geometry_msgs",
    "PoseWithCovariance",
    schema::POSE_WITH_COVARIANCE
);

impl CdrEncode for PoseWithCovariance {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.pose.write_cdr(w);
        w.f64_array(&self.covariance);
    }
}

impl CdrDecode for PoseWithCovariance {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            pose: Pose::read_cdr(r)?,
            covariance: r.f64_array()?,
        })
    }
}

/// geometry_msgs/msg/TwistWithCovariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistWithCovariance {
    /// Twist.
    pub twist: Twist,
    /// Row-major 6x6 covariance.
    pub covariance: [f64; 36],
}

ros_message!(
    TwistWithCovariance,
    "geometry_msgs",
    "TwistWithCovariance",
    schema::TWIST_WITH_COVARIANCE
);

impl CdrEncode for TwistWithCovariance {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.twist.write_cdr(w);
        w.f64_array(&self.covariance);
    }
}

impl CdrDecode for TwistWithCovariance {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            twist: Twist::read_cdr(r)?,
            covariance: r.f64_array()?,
        })
    }
}
