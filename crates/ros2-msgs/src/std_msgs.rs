//! builtin_interfaces/Time and std_msgs/Header.

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::message::{ros_message, CdrDecode, CdrEncode};
use crate::schema;

/// builtin_interfaces/msg/Time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (seconds saturate at `i32::MAX`).
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds after the epoch (negative seconds count as 0).
    pub fn as_nanos(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

ros_message!(Time, "builtin_interfaces", "Time", schema::TIME);

impl CdrEncode for Time {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
}

impl CdrDecode for Time {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            sec: r.i32()?,
            nanosec: r.u32()?,
        })
    }
}

/// std_msgs/msg/Header.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

impl Header {
    /// A header with the given stamp (ns since the epoch) and frame.
    pub fn new(stamp_ns: u64, frame_id: impl Into<String>) -> Self {
        Self {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: frame_id.into(),
        }
    }
}

ros_message!(Header, "std_msgs", "Header", schema::HEADER);

impl CdrEncode for Header {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.stamp.write_cdr(w);
        w.string(&self.frame_id);
    }
}

impl CdrDecode for Header {
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            stamp: Time::read_cdr(r)?,
            frame_id: r.string()?,
        })
    }
}
