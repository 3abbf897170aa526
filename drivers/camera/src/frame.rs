//! What is known about one captured frame besides its bytes.

use crate::format::PixelFormat;
use crate::timestamp::TimeBasis;

/// Metadata of one frame, as stored in the ring and in recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Sequence number extended to 64 bits, strictly increasing across reopens.
    pub seq: u64,
    /// The driver's raw `v4l2_buffer.sequence`.
    pub driver_seq: u32,
    /// Exposure midpoint, CLOCK_MONOTONIC nanoseconds.
    pub time_ns: u64,
    /// How `time_ns` was obtained.
    pub basis: TimeBasis,
    /// The driver's stamp (`timeval` as nanoseconds, on the clock the flags name).
    pub driver_ts_ns: u64,
    /// Raw `v4l2_buffer.flags`.
    pub flags: u32,
    /// Host CLOCK_MONOTONIC when the buffer was dequeued.
    pub arrival_ns: u64,
    /// Frames lost between the previous frame and this one.
    pub dropped_before: u32,
    /// Pixel format of the bytes.
    pub format: PixelFormat,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Number of bytes (`bytesused`).
    pub len: usize,
}

/// The part of [`FrameMeta`] a synchronizer chooses by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// Extended sequence number: the key to fetch the frame with.
    pub seq: u64,
    /// Exposure midpoint, CLOCK_MONOTONIC nanoseconds.
    pub time_ns: u64,
}
