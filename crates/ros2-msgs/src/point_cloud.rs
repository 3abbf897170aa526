//! The two HydraView PointCloud2 layouts, written straight from plain
//! point structs into the CDR buffer (no intermediate data vector).
//!
//! Velodyne layout (the velodyne_pointcloud field names, padded to 24 bytes
//! so every float is 4-aligned): `x` 0, `y` 4, `z` 8, `intensity` 12
//! (float32), `ring` 16 (uint16), `time` 20 (float32, seconds from the
//! scan's first point); `point_step` 24.
//!
//! Colored layout: `x` 0, `y` 4, `z` 8, `intensity` 12 (float32), `rgb` 16
//! (float32 holding the PCL-packed `0x00RRGGBB` bits), `camera` 20 (uint8);
//! `point_step` 24.
//!
//! Both: `height` 1, `width` n, `row_step` 24 n, little-endian, `is_dense`
//! true.

use crate::cdr::CdrWriter;
use std::borrow::Cow;

use crate::sensor_msgs::{PointCloud2, PointField};
use crate::std_msgs::Header;

/// Bytes per point in both layouts.
pub const POINT_STEP: u32 = 24;

/// One LiDAR return.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelodynePoint {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// Reflectivity.
    pub intensity: f32,
    /// Laser index.
    pub ring: u16,
    /// Seconds after the scan's first point.
    pub time: f32,
}

/// One LiDAR point colored by a camera.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ColoredPoint {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// Reflectivity.
    pub intensity: f32,
    /// Red.
    pub r: u8,
    /// Green.
    pub g: u8,
    /// Blue.
    pub b: u8,
    /// Index of the camera the color comes from.
    pub camera: u8,
}

impl ColoredPoint {
    /// The PCL packed color: `0x00RRGGBB` bits as an `f32`.
    pub fn packed_rgb(&self) -> f32 {
        f32::from_bits(u32::from(self.r) << 16 | u32::from(self.g) << 8 | u32::from(self.b))
    }
}

/// The fields of the velodyne layout.
pub fn velodyne_fields() -> [PointField; 6] {
    [
        PointField::new("x", 0, PointField::FLOAT32),
        PointField::new("y", 4, PointField::FLOAT32),
        PointField::new("z", 8, PointField::FLOAT32),
        PointField::new("intensity", 12, PointField::FLOAT32),
        PointField::new("ring", 16, PointField::UINT16),
        PointField::new("time", 20, PointField::FLOAT32),
    ]
}

/// The fields of the colored layout.
pub fn colored_fields() -> [PointField; 6] {
    [
        PointField::new("x", 0, PointField::FLOAT32),
        PointField::new("y", 4, PointField::FLOAT32),
        PointField::new("z", 8, PointField::FLOAT32),
        PointField::new("intensity", 12, PointField::FLOAT32),
        PointField::new("rgb", 16, PointField::FLOAT32),
        PointField::new("camera", 20, PointField::UINT8),
    ]
}

/// Writes a whole PointCloud2 CDR message whose `data` is filled by
/// `fill` with `n` points of 24 bytes each.
fn encode_cloud(
    header: &Header,
    fields: &[PointField],
    n: usize,
    buf: &mut Vec<u8>,
    fill: impl FnOnce(&mut [u8]),
) {
    let step = POINT_STEP as usize;
    let data_len = n * step;
    buf.reserve(256 + header.frame_id.len() + data_len);
    let width = u32::try_from(n).unwrap_or(u32::MAX);
    let prefix = PointCloud2 {
        header: header.clone(),
        height: 1,
        width,
        fields: Cow::Borrowed(fields),
        is_bigendian: false,
        point_step: POINT_STEP,
        row_step: width.saturating_mul(POINT_STEP),
        data: &[],
        is_dense: true,
    };
    let mut w = CdrWriter::new(buf);
    prefix.write_before_data(&mut w);
    w.seq_len(data_len);
    fill(w.raw_zeroed(data_len));
    w.bool(true);
}

/// Appends a whole sensor_msgs/PointCloud2 CDR message (header included)
/// in the velodyne layout to `buf`.
pub fn encode_velodyne_cloud(header: &Header, points: &[VelodynePoint], buf: &mut Vec<u8>) {
    encode_cloud(header, &velodyne_fields(), points.len(), buf, |data| {
        for (out, p) in data.chunks_exact_mut(POINT_STEP as usize).zip(points) {
            out[0..4].copy_from_slice(&p.x.to_le_bytes());
            out[4..8].copy_from_slice(&p.y.to_le_bytes());
            out[8..12].copy_from_slice(&p.z.to_le_bytes());
            out[12..16].copy_from_slice(&p.intensity.to_le_bytes());
            out[16..18].copy_from_slice(&p.ring.to_le_bytes());
            out[20..24].copy_from_slice(&p.time.to_le_bytes());
        }
    });
}

/// Appends a whole sensor_msgs/PointCloud2 CDR message (header included)
/// in the colored layout to `buf`.
pub fn encode_colored_cloud(header: &Header, points: &[ColoredPoint], buf: &mut Vec<u8>) {
    encode_cloud(header, &colored_fields(), points.len(), buf, |data| {
        for (out, p) in data.chunks_exact_mut(POINT_STEP as usize).zip(points) {
            out[0..4].copy_from_slice(&p.x.to_le_bytes());
            out[4..8].copy_from_slice(&p.y.to_le_bytes());
            out[8..12].copy_from_slice(&p.z.to_le_bytes());
            out[12..16].copy_from_slice(&p.intensity.to_le_bytes());
            out[16..20].copy_from_slice(&p.packed_rgb().to_le_bytes());
            out[20] = p.camera;
        }
    });
}
