//! The traits every message implements: its names and schema, and CDR
//! encoding and decoding.

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::schema::MsgDef;

/// A ROS 2 message type: its names and its `ros2msg` schema.
pub trait RosMessage {
    /// The ROS 2 type name, e.g. `sensor_msgs/msg/PointCloud2`.
    const TYPE_NAME: &'static str;
    /// The DDS type name, e.g. `sensor_msgs::msg::dds_::PointCloud2_`.
    const DDS_TYPE_NAME: &'static str;

    /// The `.msg` definition of this type and its dependencies.
    fn definition() -> &'static MsgDef;

    /// The concatenated `ros2msg` schema text (as rosbag2 writes it into
    /// MCAP schema records).
    fn schema() -> String {
        Self::definition().schema()
    }
}

/// Encodes a value in CDR.
pub trait CdrEncode {
    /// Writes the value's fields (no encapsulation header) at the writer's
    /// position, aligned as CDR requires.
    fn write_cdr(&self, w: &mut CdrWriter<'_>);

    /// Appends a whole CDR message (header then body) to `buf`.
    fn encode_into(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        self.write_cdr(&mut w);
    }

    /// Returns the whole CDR message (header then body).
    fn to_cdr(&self) -> Vec<u8> {
        let mut buf = Vec::new();
        self.encode_into(&mut buf);
        buf
    }
}

/// Decodes a value from CDR.
pub trait CdrDecode: Sized {
    /// Reads the value's fields at the reader's position.
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError>;

    /// Decodes a whole CDR message (header then body). Bytes after the
    /// value (CDR end padding) are ignored.
    fn from_cdr(message: &[u8]) -> Result<Self, DecodeError> {
        let mut r = CdrReader::new(message)?;
        Self::read_cdr(&mut r)
    }
}

/// Implements [`RosMessage`] for a type from its package, name and definition.
macro_rules! ros_message {
    ($ty:ident, $pkg:literal, $name:literal, $def:path) => {
        impl $crate::message::RosMessage for $ty {
            const TYPE_NAME: &'static str = concat!($pkg, "/msg/", $name);
            const DDS_TYPE_NAME: &'static str = concat!($pkg, "::msg::dds_::", $name, "_");
            fn definition() -> &'static $crate::schema::MsgDef {
                &$def
            }
        }
    };
    ($ty:ident<$lt:lifetime>, $pkg:literal, $name:literal, $def:path) => {
        impl<$lt> $crate::message::RosMessage for $ty<$lt> {
            const TYPE_NAME: &'static str = concat!($pkg, "/msg/", $name);
            const DDS_TYPE_NAME: &'static str = concat!($pkg, "::msg::dds_::", $name, "_");
            fn definition() -> &'static $crate::schema::MsgDef {
                &$def
            }
        }
    };
}
pub(crate) use ros_message;
