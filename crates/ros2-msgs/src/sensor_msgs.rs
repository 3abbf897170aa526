//! sensor_msgs: PointField, PointCloud2, CompressedImage, Image,
//! RegionOfInterest and CameraInfo (encode only).

use std::borrow::Cow;

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::message::{ros_message, CdrDecode, CdrEncode};
use crate::schema;
use crate::std_msgs::Header;

/// sensor_msgs/msg/PointField.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointField {
    /// Field name, e.g. `x`.
    pub name: Cow<'static, str>,
    /// Byte offset within a point.
    pub offset: u32,
    /// One of the `PointField::*` datatype constants.
    pub datatype: u8,
    /// Number of elements.
    pub count: u32,
}

impl PointField {
    /// `int8`
    pub const INT8: u8 = 1;
    /// `uint8`
    pub const UINT8: u8 = 2;
    /// `int16`
    pub const INT16: u8 = 3;
    /// `uint16`
    pub const UINT16: u8 = 4;
    /// `int32`
    pub const INT32: u8 = 5;
    /// `uint32`
    pub const UINT32: u8 = 6;
    /// `float32`
    pub const FLOAT32: u8 = 7;
    /// `float64`
    pub const FLOAT64: u8 = 8;

    /// A one-element field with a static name.
    pub const fn new(name: &'static str, offset: u32, datatype: u8) -> Self {
        Self {
            name: Cow::Borrowed(name),
            offset,
            datatype,
            count: 1,
        }
    }
}

ros_message!(PointField, "sensor_msgs", "PointField", schema::POINT_FIELD);

impl CdrEncode for PointField {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.string(&self.name);
        w.u32(self.offset);
        w.u8(self.datatype);
        w.u32(self.count);
    }
}

/// sensor_msgs/msg/PointCloud2 with borrowed point data. For the two
/// HydraView layouts, [`crate::point_cloud`] writes points straight into the
/// message buffer instead.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2<'a> {
    /// Header.
    pub header: Header,
    /// Rows (1 for an unordered cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Point layout.
    pub fields: Cow<'a, [PointField]>,
    /// Whether the data is big-endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// `row_step * height` bytes of points.
    pub data: &'a [u8],
    /// True when no point is invalid (NaN).
    pub is_dense: bool,
}

ros_message!(
    PointCloud2<'a>,
    "sensor_msgs",
    "PointCloud2",
    schema::POINT_CLOUD2
);

impl PointCloud2<'_> {
    /// Writes the fields before `data` (header to `row_step`); `data` and
    /// `is_dense` follow.
    pub(crate) fn write_before_data(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.u32(self.height);
        w.u32(self.width);
        w.seq_len(self.fields.len());
        for f in self.fields.iter() {
            f.write_cdr(w);
        }
        w.bool(self.is_bigendian);
        w.u32(self.point_step);
        w.u32(self.row_step);
    }
}

impl CdrEncode for PointCloud2<'_> {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.write_before_data(w);
        w.bytes(self.data);
        w.bool(self.is_dense);
    }
}

/// sensor_msgs/msg/CompressedImage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompressedImage<'a> {
    /// Header.
    pub header: Header,
    /// Image format, e.g. `jpeg`.
    pub format: Cow<'a, str>,
    /// The compressed bytes.
    pub data: &'a [u8],
}

ros_message!(
    CompressedImage<'a>,
    "sensor_msgs",
    "CompressedImage",
    schema::COMPRESSED_IMAGE
);

impl CdrEncode for CompressedImage<'_> {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.string(&self.format);
        w.bytes(self.data);
    }
}

impl<'a> CompressedImage<'a> {
    /// Decodes a CDR message, borrowing the image bytes from it.
    pub fn decode(message: &'a [u8]) -> Result<CompressedImage<'a>, DecodeError> {
        let mut r = CdrReader::new(message)?;
        let header = Header::read_cdr(&mut r)?;
        let format = r.string()?;
        let data = r.bytes()?;
        Ok(CompressedImage {
            header,
            format: format.into(),
            data,
        })
    }
}

/// sensor_msgs/msg/Image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image<'a> {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `32FC1`, `rgb8`.
    pub encoding: Cow<'a, str>,
    /// 1 when the data is big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    pub data: &'a [u8],
}

ros_message!(Image<'a>, "sensor_msgs", "Image", schema::IMAGE);

impl CdrEncode for Image<'_> {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(self.data);
    }
}

/// Appends a `32FC1` depth image (little-endian float32 metres, row-major
/// `width * height` values) as a whole sensor_msgs/Image CDR message,
/// writing the floats straight into `buf`. Missing values (fewer than
/// `width * height`) are written as NaN; extra values are ignored.
pub fn encode_depth_32fc1(
    header: &Header,
    width: u32,
    height: u32,
    depth: &[f32],
    buf: &mut Vec<u8>,
) {
    let n = width as usize * height as usize;
    buf.reserve(64 + header.frame_id.len() + n * 4);
    let mut w = CdrWriter::new(buf);
    header.write_cdr(&mut w);
    w.u32(height);
    w.u32(width);
    w.string("32FC1");
    w.u8(0);
    w.u32(width.saturating_mul(4));
    w.seq_len(n * 4);
    let out = w.raw_zeroed(n * 4);
    let values = depth.iter().copied().chain(std::iter::repeat(f32::NAN));
    for (chunk, v) in out.chunks_exact_mut(4).zip(values) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

/// sensor_msgs/msg/RegionOfInterest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    /// Leftmost pixel.
    pub x_offset: u32,
    /// Topmost pixel.
    pub y_offset: u32,
    /// Height in pixels.
    pub height: u32,
    /// Width in pixels.
    pub width: u32,
    /// Whether a rectified ROI is wanted.
    pub do_rectify: bool,
}

ros_message!(
    RegionOfInterest,
    "sensor_msgs",
    "RegionOfInterest",
    schema::REGION_OF_INTEREST
);

impl CdrEncode for RegionOfInterest {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.u32(self.x_offset);
        w.u32(self.y_offset);
        w.u32(self.height);
        w.u32(self.width);
        w.bool(self.do_rectify);
    }
}

/// sensor_msgs/msg/CameraInfo.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// Distortion model, e.g. `plumb_bob`.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major.
    pub k: [f64; 9],
    /// Rectification matrix, row-major.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3x4.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

ros_message!(CameraInfo, "sensor_msgs", "CameraInfo", schema::CAMERA_INFO);

impl CdrEncode for CameraInfo {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.header.write_cdr(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        self.roi.write_cdr(w);
    }
}
