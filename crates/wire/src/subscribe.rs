//! Reading HydraView from another process: typed, validated access to the
//! fused frames, the colored points and the per-camera views, straight in
//! shared memory.
//!
//! ```no_run
//! use std::time::Duration;
//! use hydraview_wire::subscribe::FusedSubscriber;
//!
//! let sub = FusedSubscriber::builder().open_timeout(Duration::from_secs(5)).create()?;
//! while let Some(frame) = sub.wait(Duration::from_secs(1))? {
//!     let front = frame.layers(0)?;
//!     println!("scan {} front {}×{}", frame.header().scan_seq, front.width, front.height);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Every received header is checked against its payload before it is
//! handed out (magic, version, counts, each layer inside the payload with
//! the size its kind and the image imply), so the layer slices can be used
//! without further checks. The frame borrows its shared-memory sample:
//! drop it before taking the next one (the service lets each subscriber
//! hold one).

use std::time::Duration;

use crate::header::{
    CameraEntry, FusedHeader, PointsHeader, ViewHeader, MAX_CAMERAS, MAX_LAYERS, WIRE_MAGIC,
    WIRE_VERSION,
};
use crate::layout::{CameraLayers, LayerKind};
use crate::point::ColoredPoint;
use crate::{
    fused_service_name, points_service_name, view_service_name, RawSample, RawSubscriber,
    RawSubscriberBuilder, TransportError, DEFAULT_PREFIX,
};

/// What is wrong with a received header.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Not a HydraView header.
    #[error("header magic {found:#010x}, expected {WIRE_MAGIC:#010x}")]
    Magic {
        /// The magic found.
        found: u32,
    },
    /// A header version this reader does not know.
    #[error("wire version {found}, this reader knows {WIRE_VERSION}")]
    Version {
        /// The version found.
        found: u32,
    },
    /// More cameras than the header has slots.
    #[error("camera_count {count} exceeds the {MAX_CAMERAS} slots")]
    CameraCount {
        /// Count found.
        count: u32,
    },
    /// The header describes more bytes than the sample has.
    #[error("header describes {described} payload bytes, the sample has {actual}")]
    PayloadLength {
        /// `payload_len` of the header.
        described: u64,
        /// Bytes in the sample.
        actual: usize,
    },
    /// A camera index beyond the frame.
    #[error("camera {camera} is not in the frame ({cameras} cameras)")]
    NoSuchCamera {
        /// Index asked for.
        camera: usize,
        /// Cameras in the frame.
        cameras: usize,
    },
    /// An inconsistent camera or layer entry.
    #[error("camera {camera}, layer slot {slot}: {reason}")]
    Layer {
        /// Camera index.
        camera: usize,
        /// Layer slot in the camera entry.
        slot: usize,
        /// What is inconsistent.
        reason: &'static str,
    },
    /// A points header whose element size is not `ColoredPoint`'s.
    #[error("point_size {found}, expected 32; point_count {count} for {actual} points")]
    Points {
        /// `point_size` found.
        found: u32,
        /// `point_count` found.
        count: u64,
        /// Points in the sample.
        actual: usize,
    },
}

/// Why receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum SubscribeError {
    /// The transport failed (service missing, connection broken).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A sample arrived whose header does not describe its payload.
    #[error("service `{service}`, sample {sequence}: {source}")]
    Frame {
        /// The service.
        service: String,
        /// The header's sequence number.
        sequence: u64,
        /// What is wrong.
        source: FrameError,
    },
}

/// Builder shared by the three subscribers.
#[derive(Clone, Debug)]
pub struct SubscriberBuilder {
    prefix: String,
    node_name: String,
    open_timeout: Duration,
    handle_signals: bool,
}

impl SubscriberBuilder {
    fn new(node_name: &str) -> Self {
        SubscriberBuilder {
            prefix: DEFAULT_PREFIX.to_owned(),
            node_name: node_name.to_owned(),
            open_timeout: Duration::ZERO,
            handle_signals: true,
        }
    }

    /// The service prefix (default `hydraview`).
    pub fn prefix(mut self, prefix: &str) -> Self {
        self.prefix = prefix.to_owned();
        self
    }

    /// The iceoryx2 node name.
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = name.to_owned();
        self
    }

    /// How long to wait for the daemon to create the service.
    pub fn open_timeout(mut self, timeout: Duration) -> Self {
        self.open_timeout = timeout;
        self
    }

    /// Whether iceoryx2 catches SIGINT/SIGTERM (default on).
    pub fn handle_signals(mut self, on: bool) -> Self {
        self.handle_signals = on;
        self
    }

    fn raw(&self, service: &str) -> RawSubscriberBuilder {
        RawSubscriberBuilder::new(service)
            .node_name(&self.node_name)
            .open_timeout(self.open_timeout)
            .handle_signals(self.handle_signals)
    }

    /// A subscriber of `<prefix>/fused`.
    pub fn create(self) -> Result<FusedSubscriber, SubscribeError> {
        Ok(FusedSubscriber {
            raw: self.raw(&fused_service_name(&self.prefix)).create()?,
        })
    }

    /// A subscriber of `<prefix>/points`.
    pub fn create_points(self) -> Result<PointsSubscriber, SubscribeError> {
        Ok(PointsSubscriber {
            raw: self.raw(&points_service_name(&self.prefix)).create()?,
        })
    }

    /// A subscriber of `<prefix>/view/<camera>`.
    pub fn create_view(self, camera: usize) -> Result<ViewSubscriber, SubscribeError> {
        Ok(ViewSubscriber {
            raw: self
                .raw(&view_service_name(&self.prefix, camera))
                .create()?,
        })
    }
}

/// Subscriber of the fused 360° frames.
pub struct FusedSubscriber {
    raw: RawSubscriber<u8, FusedHeader>,
}

/// One received, validated fused frame.
pub struct FusedFrame {
    sample: RawSample<u8, FusedHeader>,
}

impl FusedSubscriber {
    /// A builder with the defaults (prefix `hydraview`, no open wait).
    pub fn builder() -> SubscriberBuilder {
        SubscriberBuilder::new("hydraview-subscriber")
    }

    /// The next frame, sleeping up to `timeout`; `None` on timeout or
    /// termination request.
    pub fn wait(&self, timeout: Duration) -> Result<Option<FusedFrame>, SubscribeError> {
        self.raw.wait(timeout)?.map(|s| self.check(s)).transpose()
    }

    /// The next frame if one is queued.
    pub fn try_receive(&self) -> Result<Option<FusedFrame>, SubscribeError> {
        self.raw.try_receive()?.map(|s| self.check(s)).transpose()
    }

    /// Whether SIGINT or SIGTERM arrived.
    pub fn termination_requested(&self) -> bool {
        self.raw.termination_requested()
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        self.raw.service_name()
    }

    fn check(&self, sample: RawSample<u8, FusedHeader>) -> Result<FusedFrame, SubscribeError> {
        let h = sample.header();
        validate_fused(h, sample.payload().len()).map_err(|source| SubscribeError::Frame {
            service: self.raw.service_name().to_owned(),
            sequence: h.sequence,
            source,
        })?;
        Ok(FusedFrame { sample })
    }
}

impl FusedFrame {
    /// The header.
    pub fn header(&self) -> &FusedHeader {
        self.sample.header()
    }

    /// The camera entries (sync outcome, size, layers), clockwise.
    pub fn cameras(&self) -> &[CameraEntry] {
        self.header().cameras()
    }

    /// Typed read-only views of one camera's layers.
    pub fn layers(&self, camera: usize) -> Result<CameraLayers<'_>, FrameError> {
        let cams = self.cameras();
        let entry = cams.get(camera).ok_or(FrameError::NoSuchCamera {
            camera,
            cameras: cams.len(),
        })?;
        camera_layers(camera, entry, self.sample.payload())
    }

    /// The whole payload.
    pub fn payload(&self) -> &[u8] {
        self.sample.payload()
    }

    /// CLOCK_MONOTONIC ns when this process took the frame.
    pub fn received_ns(&self) -> u64 {
        self.sample.received_ns()
    }

    /// Receipt minus the end of the scan: the end-to-end latency, ns
    /// (0 when the scan end is later, e.g. a replayed clock).
    pub fn latency_ns(&self) -> u64 {
        self.received_ns().saturating_sub(self.header().scan_end_ns)
    }

    /// Receipt minus send: the transport's share of the latency, ns.
    pub fn transport_latency_ns(&self) -> u64 {
        self.received_ns().saturating_sub(self.header().publish_ns)
    }
}

/// Subscriber of the colored points.
pub struct PointsSubscriber {
    raw: RawSubscriber<ColoredPoint, PointsHeader>,
}

/// One received cloud.
pub struct PointsFrame {
    sample: RawSample<ColoredPoint, PointsHeader>,
}

impl PointsSubscriber {
    /// A builder with the defaults; finish with `create_points`.
    pub fn builder() -> SubscriberBuilder {
        SubscriberBuilder::new("hydraview-points-subscriber")
    }

    /// The next cloud, sleeping up to `timeout`.
    pub fn wait(&self, timeout: Duration) -> Result<Option<PointsFrame>, SubscribeError> {
        let Some(sample) = self.raw.wait(timeout)? else {
            return Ok(None);
        };
        let h = sample.header();
        let n = sample.payload().len();
        let checked = check_magic(h.magic, h.version).and_then(|()| {
            let size_ok = h.point_size as usize == std::mem::size_of::<ColoredPoint>();
            if size_ok && h.point_count == n as u64 {
                return Ok(());
            }
            Err(FrameError::Points {
                found: h.point_size,
                count: h.point_count,
                actual: n,
            })
        });
        checked.map_err(|source| SubscribeError::Frame {
            service: self.raw.service_name().to_owned(),
            sequence: h.sequence,
            source,
        })?;
        Ok(Some(PointsFrame { sample }))
    }
}

impl PointsFrame {
    /// The header.
    pub fn header(&self) -> &PointsHeader {
        self.sample.header()
    }

    /// The points, in shared memory.
    pub fn points(&self) -> &[ColoredPoint] {
        self.sample.payload()
    }

    /// CLOCK_MONOTONIC ns when this process took the cloud.
    pub fn received_ns(&self) -> u64 {
        self.sample.received_ns()
    }
}

/// Subscriber of one camera's streaming view.
pub struct ViewSubscriber {
    raw: RawSubscriber<u8, ViewHeader>,
}

/// One received camera view.
pub struct ViewFrame {
    sample: RawSample<u8, ViewHeader>,
}

impl ViewSubscriber {
    /// A builder with the defaults; finish with `create_view(camera)`.
    pub fn builder() -> SubscriberBuilder {
        SubscriberBuilder::new("hydraview-view-subscriber")
    }

    /// The next view, sleeping up to `timeout`.
    pub fn wait(&self, timeout: Duration) -> Result<Option<ViewFrame>, SubscribeError> {
        let Some(sample) = self.raw.wait(timeout)? else {
            return Ok(None);
        };
        let h = sample.header();
        let len = sample.payload().len();
        check_magic(h.magic, h.version)
            .and_then(|()| check_payload_len(h.payload_len, len))
            .and_then(|()| validate_entry(h.camera_index as usize, &h.camera, len))
            .map_err(|source| SubscribeError::Frame {
                service: self.raw.service_name().to_owned(),
                sequence: h.sequence,
                source,
            })?;
        Ok(Some(ViewFrame { sample }))
    }

    /// Whether SIGINT or SIGTERM arrived.
    pub fn termination_requested(&self) -> bool {
        self.raw.termination_requested()
    }

    /// The service name (`<prefix>/view/<camera>`).
    pub fn service_name(&self) -> &str {
        self.raw.service_name()
    }
}

impl ViewFrame {
    /// The header.
    pub fn header(&self) -> &ViewHeader {
        self.sample.header()
    }

    /// Typed views of the camera's layers.
    pub fn layers(&self) -> Result<CameraLayers<'_>, FrameError> {
        let h = self.header();
        camera_layers(h.camera_index as usize, &h.camera, self.sample.payload())
    }

    /// Receipt minus the time the sector was swept, ns.
    pub fn latency_ns(&self) -> u64 {
        self.sample
            .received_ns()
            .saturating_sub(self.header().swept_ns)
    }

    /// Receipt minus send: the transport's share of the latency, ns.
    pub fn transport_latency_ns(&self) -> u64 {
        self.sample
            .received_ns()
            .saturating_sub(self.header().publish_ns)
    }
}

fn check_magic(magic: u32, version: u32) -> Result<(), FrameError> {
    if magic != WIRE_MAGIC {
        return Err(FrameError::Magic { found: magic });
    }
    if version != WIRE_VERSION {
        return Err(FrameError::Version { found: version });
    }
    Ok(())
}

fn check_payload_len(described: u64, actual: usize) -> Result<(), FrameError> {
    if described > actual as u64 {
        return Err(FrameError::PayloadLength { described, actual });
    }
    Ok(())
}

/// Checks a fused header against a payload of `len` bytes.
pub fn validate_fused(h: &FusedHeader, len: usize) -> Result<(), FrameError> {
    check_magic(h.magic, h.version)?;
    if h.camera_count as usize > MAX_CAMERAS {
        return Err(FrameError::CameraCount {
            count: h.camera_count,
        });
    }
    check_payload_len(h.payload_len, len)?;
    for (i, cam) in h.cameras().iter().enumerate() {
        validate_entry(i, cam, len)?;
    }
    Ok(())
}

/// Checks one camera entry against a payload of `len` bytes: every layer
/// inside it, sized by its kind and the image, 4-byte layers on 4-byte
/// offsets, no kind twice.
pub fn validate_entry(camera: usize, cam: &CameraEntry, len: usize) -> Result<(), FrameError> {
    let bad = |slot, reason| {
        Err(FrameError::Layer {
            camera,
            slot,
            reason,
        })
    };
    if cam.layer_count as usize > MAX_LAYERS {
        return bad(0, "layer_count exceeds the layer slots");
    }
    let pixels = u64::from(cam.width) * u64::from(cam.height);
    let mut seen = [false; LayerKind::ALL.len()];
    for (slot, l) in cam.layers().iter().enumerate() {
        let Some(kind) = LayerKind::from_u32(l.kind) else {
            return bad(slot, "unknown layer kind");
        };
        if std::mem::replace(&mut seen[kind as usize], true) {
            return bad(slot, "layer kind appears twice");
        }
        if l.element != kind.element() as u32 || l.channels != kind.channels() {
            return bad(slot, "element type or channels do not match the kind");
        }
        if u64::from(l.row_stride) != u64::from(cam.width) * u64::from(kind.bytes_per_pixel()) {
            return bad(slot, "row_stride is not width × bytes per pixel");
        }
        if l.len != pixels * u64::from(kind.bytes_per_pixel()) {
            return bad(slot, "len is not width × height × bytes per pixel");
        }
        if l.offset % u64::from(kind.element().size()) != 0 {
            return bad(slot, "offset is not aligned to the element size");
        }
        match l.offset.checked_add(l.len) {
            Some(end) if end <= len as u64 => {}
            _ => return bad(slot, "layer extends past the payload"),
        }
    }
    Ok(())
}

/// Typed views of a validated camera entry's layers in `payload`.
fn camera_layers<'a>(
    camera: usize,
    cam: &CameraEntry,
    payload: &'a [u8],
) -> Result<CameraLayers<'a>, FrameError> {
    validate_entry(camera, cam, payload.len())?;
    let mut v = CameraLayers {
        width: cam.width,
        height: cam.height,
        ..CameraLayers::default()
    };
    for (slot, l) in cam.layers().iter().enumerate() {
        let bytes = &payload[l.offset as usize..(l.offset + l.len) as usize];
        let misaligned = FrameError::Layer {
            camera,
            slot,
            reason: "layer is not aligned in memory (payload start not 4-byte aligned)",
        };
        match LayerKind::from_u32(l.kind) {
            Some(LayerKind::Rgb) => v.rgb = Some(bytes),
            Some(LayerKind::Intensity) => v.intensity = Some(bytes),
            Some(LayerKind::Ring) => v.ring = Some(bytes),
            Some(LayerKind::Depth) => {
                v.depth = Some(bytemuck::try_cast_slice(bytes).map_err(|_| misaligned)?)
            }
            Some(LayerKind::TimeOffset) => {
                v.time_offset_us = Some(bytemuck::try_cast_slice(bytes).map_err(|_| misaligned)?)
            }
            // validate_entry rejected unknown kinds.
            None => {}
        }
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::FusedLayout;

    fn header() -> (FusedHeader, usize) {
        let l = FusedLayout::new(
            &[(16, 8), (8, 8)],
            &[LayerKind::Rgb, LayerKind::Depth, LayerKind::TimeOffset],
        )
        .unwrap();
        (FusedHeader::for_layout(&l).unwrap(), l.total_size())
    }

    #[test]
    fn a_header_from_a_layout_validates() {
        let (h, len) = header();
        validate_fused(&h, len).unwrap();
    }

    #[test]
    fn short_payload_is_rejected() {
        let (h, len) = header();
        assert!(matches!(
            validate_fused(&h, len - 1),
            Err(FrameError::PayloadLength { .. })
        ));
    }

    #[test]
    fn corrupt_layers_are_rejected() {
        let (h0, len) = header();
        let mut h = h0;
        h.cameras[1].layers[1].len += 4;
        assert!(matches!(
            validate_fused(&h, len),
            Err(FrameError::Layer {
                camera: 1,
                slot: 1,
                ..
            })
        ));
        let mut h = h0;
        h.cameras[0].layers[2].kind = 99;
        assert!(validate_fused(&h, len).is_err());
        let mut h = h0;
        h.cameras[0].layers[1].kind = LayerKind::Rgb as u32;
        assert!(validate_fused(&h, len).is_err());
        let mut h = h0;
        h.cameras[1].layers[0].offset = len as u64;
        assert!(validate_fused(&h, len).is_err());
        let mut h = h0;
        h.version = 2;
        assert_eq!(
            validate_fused(&h, len),
            Err(FrameError::Version { found: 2 })
        );
        let mut h = h0;
        h.camera_count = 9;
        assert!(matches!(
            validate_fused(&h, len),
            Err(FrameError::CameraCount { count: 9 })
        ));
    }

    #[test]
    fn layers_come_out_typed() {
        let (h, len) = header();
        let buf = crate::layout::FusedBuffer::zeroed(len);
        let v = camera_layers(1, &h.cameras[1], buf.as_bytes()).unwrap();
        assert_eq!(v.rgb.unwrap().len(), 8 * 8 * 3);
        assert_eq!(v.depth.unwrap().len(), 64);
        assert_eq!(v.time_offset_us.unwrap().len(), 64);
        assert!(v.intensity.is_none());
    }
}

/// A position-sensitive checksum of a layer's bytes:
/// `Σ bᵢ·((i mod 65521) + 1) mod 2⁶⁴`. Cheap in NumPy as in Rust, so
/// `hydraview view --checksum`, the Python example and the tests can
/// compare what two processes saw without copying frames around.
pub fn layer_checksum(bytes: &[u8]) -> u64 {
    let mut sum = 0u64;
    for chunk in bytes.chunks(65521) {
        for (i, &b) in chunk.iter().enumerate() {
            sum = sum.wrapping_add(u64::from(b) * (i as u64 + 1));
        }
    }
    sum
}

#[cfg(test)]
mod checksum_tests {
    use super::layer_checksum;

    #[test]
    fn checksum_weights_by_position_modulo_65521() {
        assert_eq!(layer_checksum(&[]), 0);
        assert_eq!(layer_checksum(&[1, 2, 3]), 1 + 4 + 9);
        assert_ne!(layer_checksum(&[1, 2]), layer_checksum(&[2, 1]));
        let mut v = vec![0u8; 65522];
        v[65521] = 5; // index 65521 has weight (0 + 1)
        assert_eq!(layer_checksum(&v), 5);
    }
}
