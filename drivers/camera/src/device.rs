//! The seam between the V4L2 calls and everything else.
//!
//! [`Device`] is what a streaming camera looks like to the capture loop: a readiness fd and
//! a non-blocking dequeue that lends one buffer. The real implementation
//! ([`crate::v4l_device::V4lDevice`]), the replay ([`crate::replay::ReplayDevice`]) and the
//! scripted test camera ([`crate::sim::SimDevice`]) all sit behind it, so the timestamp
//! mapping, drop counting, ring filling and reconnect logic above it run the same in tests.

use std::os::fd::RawFd;
use std::path::Path;

use crate::error::{DeviceError, OpenError};
use crate::format::ModeRequest;

/// One dequeued buffer, lent until the next [`Device::dequeue`].
#[derive(Debug, Clone, Copy)]
pub struct RawBuffer<'a> {
    /// The `bytesused` bytes of the buffer, as the driver filled them (a JPEG for MJPEG).
    pub bytes: &'a [u8],
    /// `v4l2_buffer.sequence`.
    pub sequence: u32,
    /// `v4l2_buffer.timestamp.tv_sec`.
    pub sec: i64,
    /// `v4l2_buffer.timestamp.tv_usec`.
    pub usec: i64,
    /// `v4l2_buffer.flags`, raw.
    pub flags: u32,
    /// This frame's exposure time as the device reported it (per-buffer metadata, or the
    /// exposure control read back at dequeue under auto exposure); `None` when the device
    /// reports none and the configured exposure stands.
    pub exposure_ns: Option<u64>,
}

/// A streaming capture device.
pub trait Device {
    /// The path it was opened by (for messages).
    fn path(&self) -> &Path;

    /// The mode it streams in (negotiated).
    fn mode(&self) -> ModeRequest;

    /// The exposure time the device reports after configuration, if it reports one; the
    /// configured value is used otherwise.
    fn exposure_ns(&self) -> Option<u64> {
        None
    }

    /// Queue all buffers and start streaming. Called once after opening.
    fn start(&mut self) -> Result<(), DeviceError>;

    /// A file descriptor that becomes readable when [`Device::dequeue`] may succeed. Valid
    /// until the device is dropped; the caller registers it with its reactor after `start`.
    fn ready_fd(&self) -> RawFd;

    /// Return the previously lent buffer to the driver, then take the next filled one
    /// without blocking: `Err(WouldBlock)` when none is ready.
    fn dequeue(&mut self) -> Result<RawBuffer<'_>, DeviceError>;
}

/// Opens (and after a fault, reopens) one camera's device.
pub trait Opener: Send {
    /// The device type it opens.
    type Dev: Device;

    /// Open and configure the device; the caller then calls `start`.
    fn open(&mut self) -> Result<Self::Dev, OpenError>;

    /// What is opened (a path), for messages.
    fn describe(&self) -> String;
}
