//! The decoded point, the unit every later stage works on.

/// Nanoseconds on the host's `CLOCK_MONOTONIC`, the one clock of HydraView.
pub type MonoNs = u64;

/// Return type of a point: which echo of the laser pulse it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ReturnType {
    /// The strongest echo (or, in dual mode, the second strongest when the
    /// strongest is also the last).
    Strongest = 1,
    /// The last echo.
    Last = 2,
    /// Dual mode, where the strongest and the last echo coincide.
    Both = 3,
}

/// One LiDAR measurement in the ROS frame (x forward, y left, z up), metres.
///
/// `time_ns` is the firing time: the packet stamp the caller handed to the
/// decoder plus this firing's offset from the model's timing table. The
/// decode command stamps packets with device time (ns past the top of the
/// hour); [`crate::stream::LidarStream`] stamps them with mapped
/// `CLOCK_MONOTONIC` time, so every point of a scan it emits is on the host
/// clock.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[repr(C)]
pub struct Point {
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Measured range, metres.
    pub distance: f32,
    /// Encoder azimuth of this firing interpolated inside the packet plus the
    /// laser's rotational correction, degrees in `[0, 360)`, clockwise seen
    /// from above with 0 forward (the Velodyne convention).
    pub azimuth_deg: f32,
    /// Calibrated reflectivity byte.
    pub intensity: u8,
    /// Laser index ordered by elevation, 0 = lowest beam.
    pub ring: u8,
    /// 1 strongest, 2 last, 3 both (see [`ReturnType`]).
    pub return_type: u8,
    /// Laser channel index in firing order, as in the packet.
    pub laser: u8,
    /// Firing time in nanoseconds (see the type's documentation).
    pub time_ns: u64,
}

impl Point {
    /// LiDAR-frame azimuth `atan2(y, x)` in degrees, in `(-180, 180]`: the
    /// angle the rig file and the fusion core use (counter-clockwise, 0
    /// forward).
    pub fn frame_azimuth_deg(&self) -> f32 {
        self.y.atan2(self.x).to_degrees()
    }
}
