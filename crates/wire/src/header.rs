//! The `#[repr(C)]` user headers of the HydraView services: what a
//! subscriber in any language needs to read a payload without other
//! knowledge.
//!
//! Every type here has an explicit iceoryx2 type name (`hydraview::…`), a
//! fixed size with no implicit padding, and only plain integers, so C, C++
//! and Python (`ctypes.Structure`) can declare the same layout. The sizes
//! are asserted at compile time; `docs/wire-format.md` lists every field.
//! A header starts with [`WIRE_MAGIC`] and [`WIRE_VERSION`]; a reader
//! rejects a version it does not know instead of misreading the payload.

use iceoryx2::prelude::ZeroCopySend;

use crate::layout::{FusedLayout, LayerDesc, LayerKind};
use crate::point::ColoredPoint;

/// `"HVW1"` as a little-endian u32: the first four bytes of every header.
pub const WIRE_MAGIC: u32 = u32::from_le_bytes(*b"HVW1");

/// Version of the header layout. Bumped on any change of a field's
/// meaning, position or size.
pub const WIRE_VERSION: u32 = 1;

/// Camera slots in [`FusedHeader`]; a rig may use fewer.
pub const MAX_CAMERAS: usize = 8;

/// Layer slots per camera; [`LayerKind`] has 5 kinds today.
pub const MAX_LAYERS: usize = 8;

/// The iceoryx2 type name of [`FusedHeader`].
pub const FUSED_HEADER_TYPE_NAME: &str = "hydraview::FusedHeader";
/// The iceoryx2 type name of [`PointsHeader`].
pub const POINTS_HEADER_TYPE_NAME: &str = "hydraview::PointsHeader";
/// The iceoryx2 type name of [`ViewHeader`].
pub const VIEW_HEADER_TYPE_NAME: &str = "hydraview::ViewHeader";
/// The iceoryx2 type name of the `hydraview/points` payload element.
pub const COLORED_POINT_TYPE_NAME: &str = "hydraview::ColoredPoint";

/// How a camera's frame relates to its target time: the synchronizer's
/// verdict, carried per camera in [`CameraEntry::status`] as the
/// [`status`] codes (the discriminants).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SyncStatus {
    /// A frame within the threshold of the target.
    Fresh = 0,
    /// The nearest frame is outside the threshold (reported, flagged).
    Late = 1,
    /// No usable frame: none stored, or the camera has stalled.
    Missing = 2,
}

impl SyncStatus {
    /// The wire code, one of the [`status`] constants.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// Its lower-case name (`fresh`, `late`, `missing`), as logs, CSV
    /// files and the subscriber lines spell it.
    pub const fn name(self) -> &'static str {
        match self {
            SyncStatus::Fresh => "fresh",
            SyncStatus::Late => "late",
            SyncStatus::Missing => "missing",
        }
    }

    /// The status of a wire code, `None` for an unknown value.
    pub const fn from_code(code: u32) -> Option<SyncStatus> {
        match code {
            status::FRESH => Some(SyncStatus::Fresh),
            status::LATE => Some(SyncStatus::Late),
            status::MISSING => Some(SyncStatus::Missing),
            _ => None,
        }
    }
}

/// Per-camera sync status on the wire (the [`SyncStatus`] discriminants).
pub mod status {
    /// A frame within the threshold of the target.
    pub const FRESH: u32 = 0;
    /// The nearest frame was outside the threshold.
    pub const LATE: u32 = 1;
    /// No usable frame: the camera's layers hold no image.
    pub const MISSING: u32 = 2;
}

/// One layer of one camera: 32 bytes. The same numbers as
/// [`LayerDesc`], as plain integers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("hydraview::WireLayer")]
#[repr(C)]
pub struct WireLayer {
    /// [`LayerKind`] discriminant (0 rgb, 1 depth, 2 intensity, 3 ring,
    /// 4 time offset).
    pub kind: u32,
    /// [`ElementType`](crate::layout::ElementType) discriminant (0 u8, 1 f32, 2 i32).
    pub element: u32,
    /// Channels per pixel.
    pub channels: u32,
    /// Bytes per row.
    pub row_stride: u32,
    /// Byte offset from the start of the payload, multiple of 64.
    pub offset: u64,
    /// Byte length.
    pub len: u64,
}

impl From<&LayerDesc> for WireLayer {
    fn from(l: &LayerDesc) -> Self {
        WireLayer {
            kind: l.kind as u32,
            element: l.element as u32,
            channels: l.channels,
            row_stride: l.row_stride,
            offset: l.offset,
            len: l.len,
        }
    }
}

/// Which lens model a camera's rgb layer (and its depth, projected the
/// same way) follows: the [`WireCameraModel::model`] codes.
pub mod camera_model {
    /// Not stated (a publisher that sets no model; every field zero).
    pub const UNKNOWN: u32 = 0;
    /// The image as the camera took it: K and the Brown–Conrady terms of
    /// the rig (`plumb_bob`, OpenCV order k1 k2 p1 p2 k3).
    pub const DISTORTED: u32 = 1;
    /// Undistorted: an ideal pinhole with the K given (the new K′ of the
    /// rectification), distortion all zero.
    pub const RECTIFIED: u32 = 2;
}

/// A camera's lens model as published: which model and the intrinsics the
/// layers were made with. 80 bytes, appended after the camera entries (so
/// every older field keeps its offset).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("hydraview::WireCameraModel")]
#[repr(C)]
pub struct WireCameraModel {
    /// [`camera_model`]: unknown, distorted or rectified.
    pub model: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// k1, k2, p1, p2, k3; all zero for a rectified image.
    pub distortion: [f64; 5],
}

// The header types derive `Eq`; the model's f64 are plain data that is
// never NaN on the wire (the rig validates them), so equality is total.
impl Eq for WireCameraModel {}

/// One camera's entry: sync outcome, image size and where its layers are.
/// 328 bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("hydraview::CameraEntry")]
#[repr(C)]
pub struct CameraEntry {
    /// [`status`]: fresh, late or missing.
    pub status: u32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Valid entries of `layers`.
    pub layer_count: u32,
    /// The chosen frame's driver sequence number; 0 when missing.
    pub frame_seq: u64,
    /// The chosen frame's exposure midpoint, CLOCK_MONOTONIC ns; 0 when
    /// missing.
    pub frame_time_ns: u64,
    /// When the sweep crossed the camera's ROI (Algorithm 1's target).
    pub target_ns: u64,
    /// `frame_time_ns − target_ns`; 0 when missing.
    pub gap_ns: i64,
    /// The threshold the decision was judged against.
    pub threshold_ns: u64,
    /// Byte offset of the camera's block in the payload.
    pub offset: u64,
    /// Byte length of the block (padding to the next block included).
    pub len: u64,
    /// The layers; entries past `layer_count` are zero.
    pub layers: [WireLayer; MAX_LAYERS],
}

impl CameraEntry {
    /// The entry for one camera of `layout` with no decision yet (status
    /// missing, times zero).
    fn from_layout(layout: &FusedLayout, camera: usize, base: u64) -> CameraEntry {
        let cam = &layout.cameras()[camera];
        let mut layers = [WireLayer::default(); MAX_LAYERS];
        for (slot, l) in layers.iter_mut().zip(&cam.layers) {
            *slot = WireLayer::from(l);
            slot.offset -= base;
        }
        CameraEntry {
            status: status::MISSING,
            width: cam.width,
            height: cam.height,
            layer_count: cam.layers.len() as u32,
            offset: cam.offset - base,
            len: cam.len,
            layers,
            ..CameraEntry::default()
        }
    }

    /// The status as the typed enum, `None` for an unknown value.
    pub fn sync_status(&self) -> Option<SyncStatus> {
        SyncStatus::from_code(self.status)
    }

    /// The valid layer entries.
    pub fn layers(&self) -> &[WireLayer] {
        &self.layers[..(self.layer_count as usize).min(MAX_LAYERS)]
    }

    /// The entry of a layer kind, if the camera has it.
    pub fn layer(&self, kind: LayerKind) -> Option<&WireLayer> {
        self.layers().iter().find(|l| l.kind == kind as u32)
    }
}

/// Bits of the `flags` word of [`FusedHeader`], [`PointsHeader`] and
/// [`ViewHeader`] (the former reserved u32; unknown bits are zero and
/// readers ignore them).
pub mod flags {
    /// The points were motion compensated with the rig's ego motion: the
    /// depth, intensity, ring and time layers of each camera hold the
    /// points moved to that camera's exposure midpoint (its
    /// `frame_time_ns`), and the points of `hydraview/points` are deskewed
    /// to the scan end (`scan_end_ns`). Clear: every point as measured, in
    /// the LiDAR frame at its own firing time.
    pub const COMPENSATED: u32 = 1 << 0;
}

/// User header of `hydraview/fused`: one 360° frame, the cameras clockwise
/// from the front. 2688 bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("hydraview::FusedHeader")]
#[repr(C)]
pub struct FusedHeader {
    /// [`WIRE_MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Sample counter of this publisher, from 0, +1 per sent sample; a
    /// subscriber sees a gap when it fell behind (safe overflow).
    pub sequence: u64,
    /// The LiDAR scan this frame fuses.
    pub scan_seq: u64,
    /// First firing of the scan, CLOCK_MONOTONIC ns.
    pub scan_start_ns: u64,
    /// Last firing of the scan, CLOCK_MONOTONIC ns.
    pub scan_end_ns: u64,
    /// CLOCK_MONOTONIC ns when the publisher sent the sample; a subscriber's
    /// receipt time minus this is the transport latency, minus
    /// `scan_end_ns` the end-to-end latency.
    pub publish_ns: u64,
    /// Bytes of the payload that the layout covers.
    pub payload_len: u64,
    /// Valid entries of `cameras`.
    pub camera_count: u32,
    /// [`flags`] bits (was reserved, zero: a publisher before the flags
    /// sends none set).
    pub flags: u32,
    /// Per camera, clockwise; entries past `camera_count` are zero.
    pub cameras: [CameraEntry; MAX_CAMERAS],
    /// Per camera, the lens model its layers follow; entries past
    /// `camera_count` are zero.
    pub models: [WireCameraModel; MAX_CAMERAS],
}

impl FusedHeader {
    /// A header describing `layout`, every camera missing, times zero.
    /// `None` when the layout has more cameras or layers than the header
    /// has slots (checked by the publisher builder first).
    pub fn for_layout(layout: &FusedLayout) -> Option<FusedHeader> {
        if layout.cameras().len() > MAX_CAMERAS || layout.layer_kinds().len() > MAX_LAYERS {
            return None;
        }
        let mut cameras = [CameraEntry::default(); MAX_CAMERAS];
        for (i, slot) in cameras.iter_mut().enumerate().take(layout.cameras().len()) {
            *slot = CameraEntry::from_layout(layout, i, 0);
        }
        Some(FusedHeader {
            magic: WIRE_MAGIC,
            version: WIRE_VERSION,
            sequence: 0,
            scan_seq: 0,
            scan_start_ns: 0,
            scan_end_ns: 0,
            publish_ns: 0,
            payload_len: layout.total_size() as u64,
            camera_count: layout.cameras().len() as u32,
            flags: 0,
            cameras,
            models: [WireCameraModel::default(); MAX_CAMERAS],
        })
    }

    /// The valid camera models (one per entry of [`cameras`](Self::cameras)).
    pub fn models(&self) -> &[WireCameraModel] {
        &self.models[..(self.camera_count as usize).min(MAX_CAMERAS)]
    }

    /// The valid camera entries.
    pub fn cameras(&self) -> &[CameraEntry] {
        &self.cameras[..(self.camera_count as usize).min(MAX_CAMERAS)]
    }

    /// The valid camera entries, mutable.
    pub fn cameras_mut(&mut self) -> &mut [CameraEntry] {
        let n = (self.camera_count as usize).min(MAX_CAMERAS);
        &mut self.cameras[..n]
    }
}

/// User header of `hydraview/points`: the colored cloud of one scan.
/// 72 bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("hydraview::PointsHeader")]
#[repr(C)]
pub struct PointsHeader {
    /// [`WIRE_MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Sample counter of this publisher.
    pub sequence: u64,
    /// The LiDAR scan.
    pub scan_seq: u64,
    /// First firing of the scan, CLOCK_MONOTONIC ns.
    pub scan_start_ns: u64,
    /// Last firing of the scan, CLOCK_MONOTONIC ns.
    pub scan_end_ns: u64,
    /// When the sample was sent, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Points in the payload (the slice length, repeated for readers that
    /// only see bytes).
    pub point_count: u64,
    /// `size_of::<ColoredPoint>()`, 32: lets a reader check its struct.
    pub point_size: u32,
    /// [`flags`] bits (was reserved, zero).
    pub flags: u32,
    /// Reserved, zero.
    pub reserved2: u64,
}

/// User header of a per-camera view service `hydraview/view/<i>`: one
/// camera's layers, sent as soon as its sector was swept. The layer
/// offsets in `camera` are relative to the start of this payload.
/// 384 bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("hydraview::ViewHeader")]
#[repr(C)]
pub struct ViewHeader {
    /// [`WIRE_MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Sample counter of this view's publisher.
    pub sequence: u64,
    /// The scan the sector belongs to.
    pub scan_seq: u64,
    /// When the scan assembler reported the sector swept, CLOCK_MONOTONIC
    /// ns; receipt minus this is the sector-to-subscriber latency.
    pub swept_ns: u64,
    /// When the sample was sent, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Bytes of the payload the layout covers.
    pub payload_len: u64,
    /// Camera index, clockwise from the front.
    pub camera_index: u32,
    /// [`flags`] bits (was reserved, zero).
    pub flags: u32,
    /// Sync outcome, size and layers (offsets from the payload start).
    pub camera: CameraEntry,
    /// The lens model the layers follow.
    pub model: WireCameraModel,
}

impl ViewHeader {
    /// A header for camera `camera` of `layout`, status missing, times
    /// zero; `None` when the camera does not exist or has too many layers.
    pub fn for_camera(layout: &FusedLayout, camera: usize) -> Option<ViewHeader> {
        let cam = layout.cameras().get(camera)?;
        if cam.layers.len() > MAX_LAYERS {
            return None;
        }
        Some(ViewHeader {
            magic: WIRE_MAGIC,
            version: WIRE_VERSION,
            payload_len: cam.len,
            camera_index: camera as u32,
            camera: CameraEntry::from_layout(layout, camera, cam.offset),
            ..ViewHeader::default()
        })
    }
}

// SAFETY: `ColoredPoint` is `#[repr(C)]`, `Pod` (checked by bytemuck's
// derive: no padding, no pointers), so it is self-contained and valid in
// any process that maps it. The name is what C, C++ and Python declare.
unsafe impl ZeroCopySend for ColoredPoint {
    // SAFETY: every reader declares the 32-byte layout of
    // `docs/wire-format.md` under this name.
    unsafe fn type_name() -> &'static str {
        COLORED_POINT_TYPE_NAME
    }
}

const _: () = assert!(std::mem::size_of::<WireLayer>() == 32);
const _: () = assert!(std::mem::size_of::<CameraEntry>() == 72 + 32 * MAX_LAYERS);
const _: () = assert!(std::mem::size_of::<WireCameraModel>() == 80);
const _: () = assert!(std::mem::size_of::<FusedHeader>() == 64 + (328 + 80) * MAX_CAMERAS);
const _: () = assert!(std::mem::size_of::<PointsHeader>() == 72);
const _: () = assert!(std::mem::size_of::<ViewHeader>() == 56 + 328 + 80);
const _: () = assert!(std::mem::align_of::<FusedHeader>() == 8);

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> FusedLayout {
        FusedLayout::new(
            &[(64, 48), (32, 24)],
            &[LayerKind::Rgb, LayerKind::Depth, LayerKind::Intensity],
        )
        .unwrap()
    }

    #[test]
    fn type_names_are_the_documented_ones() {
        // SAFETY: type_name only returns a string.
        unsafe {
            assert_eq!(FusedHeader::type_name(), FUSED_HEADER_TYPE_NAME);
            assert_eq!(PointsHeader::type_name(), POINTS_HEADER_TYPE_NAME);
            assert_eq!(ViewHeader::type_name(), VIEW_HEADER_TYPE_NAME);
            assert_eq!(ColoredPoint::type_name(), COLORED_POINT_TYPE_NAME);
        }
    }

    #[test]
    fn header_copies_the_layout() {
        let l = layout();
        let h = FusedHeader::for_layout(&l).unwrap();
        assert_eq!(h.magic, WIRE_MAGIC);
        assert_eq!(h.camera_count, 2);
        assert_eq!(h.payload_len, l.total_size() as u64);
        for (i, cam) in h.cameras().iter().enumerate() {
            let lc = &l.cameras()[i];
            assert_eq!((cam.width, cam.height), (lc.width, lc.height));
            assert_eq!(cam.offset, lc.offset);
            assert_eq!(cam.status, status::MISSING);
            for (w, d) in cam.layers().iter().zip(&lc.layers) {
                assert_eq!(w.offset, d.offset);
                assert_eq!(w.len, d.len);
                assert_eq!(w.kind, d.kind as u32);
            }
        }
        assert_eq!(h.cameras[2], CameraEntry::default());
    }

    #[test]
    fn view_offsets_are_relative_to_the_camera() {
        let l = layout();
        let v = ViewHeader::for_camera(&l, 1).unwrap();
        let rgb = v.camera.layer(LayerKind::Rgb).unwrap();
        assert_eq!(rgb.offset, 0);
        assert_eq!(v.camera.offset, 0);
        assert_eq!(v.payload_len, l.cameras()[1].len);
        let depth = v.camera.layer(LayerKind::Depth).unwrap();
        assert_eq!(
            depth.offset,
            l.layer(1, LayerKind::Depth).unwrap().offset - l.cameras()[1].offset
        );
        assert!(ViewHeader::for_camera(&l, 2).is_none());
    }

    #[test]
    fn status_codes_round_trip() {
        for s in [SyncStatus::Fresh, SyncStatus::Late, SyncStatus::Missing] {
            assert_eq!(SyncStatus::from_code(s.code()), Some(s));
        }
        assert_eq!(SyncStatus::Missing.code(), status::MISSING);
        assert_eq!(SyncStatus::from_code(3), None);
        let e = CameraEntry {
            status: status::LATE,
            ..CameraEntry::default()
        };
        assert_eq!(e.sync_status(), Some(SyncStatus::Late));
    }

    #[test]
    fn too_many_cameras_are_refused() {
        let sizes = vec![(8, 8); MAX_CAMERAS + 1];
        let l = FusedLayout::new(&sizes, &[LayerKind::Rgb]).unwrap();
        assert!(FusedHeader::for_layout(&l).is_none());
    }
}
