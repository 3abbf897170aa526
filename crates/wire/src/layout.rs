//! Where each camera's layers live in the fused 360° buffer.
//!
//! The buffer holds the cameras one after another in rig (clockwise) order;
//! inside a camera block the layers follow in the order they were asked
//! for. Every camera block and every layer starts on a 64-byte boundary
//! (cache line, and what SIMD readers on the subscriber side want), so a
//! layer's offset depends only on the sizes before it. The descriptors are
//! plain numbers with a C layout: the wire-format header copies them as
//! they are.

use bytemuck::{Pod, Zeroable};

/// Alignment of every camera block and layer, bytes.
pub const LAYER_ALIGN: u64 = 64;

/// What a layer holds. The discriminants are part of the wire format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum LayerKind {
    /// The camera image, 8-bit R, G, B interleaved, row-major.
    Rgb = 0,
    /// `Z_C` of the nearest LiDAR point on the pixel, metres as f32; 0 where
    /// no point fell. Every other point layer is valid only where this is
    /// non-zero.
    Depth = 1,
    /// Reflectivity byte of the point that won the pixel.
    Intensity = 2,
    /// Ring (laser index by elevation, 0 = lowest) of that point.
    Ring = 3,
    /// Firing time of that point minus the frame's exposure midpoint,
    /// microseconds as i32 (saturating); positive = fired after the
    /// exposure midpoint.
    TimeOffset = 4,
}

impl LayerKind {
    /// Every kind, in discriminant order.
    pub const ALL: [LayerKind; 5] = [
        LayerKind::Rgb,
        LayerKind::Depth,
        LayerKind::Intensity,
        LayerKind::Ring,
        LayerKind::TimeOffset,
    ];

    /// The element type of one channel.
    pub const fn element(self) -> ElementType {
        match self {
            LayerKind::Rgb | LayerKind::Intensity | LayerKind::Ring => ElementType::U8,
            LayerKind::Depth => ElementType::F32,
            LayerKind::TimeOffset => ElementType::I32,
        }
    }

    /// Channels per pixel.
    pub const fn channels(self) -> u32 {
        match self {
            LayerKind::Rgb => 3,
            _ => 1,
        }
    }

    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> u32 {
        self.channels() * self.element().size()
    }

    /// The kind with this wire discriminant.
    pub fn from_u32(v: u32) -> Option<LayerKind> {
        LayerKind::ALL.into_iter().find(|k| *k as u32 == v)
    }

    /// Lower-case name, for configs and logs.
    pub const fn name(self) -> &'static str {
        match self {
            LayerKind::Rgb => "rgb",
            LayerKind::Depth => "depth",
            LayerKind::Intensity => "intensity",
            LayerKind::Ring => "ring",
            LayerKind::TimeOffset => "time_offset",
        }
    }
}

/// Element type of a layer channel. The discriminants are part of the wire
/// format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ElementType {
    /// Unsigned byte.
    U8 = 0,
    /// IEEE-754 single, native (little-endian on every target we ship).
    F32 = 1,
    /// Signed 32-bit integer, native endianness.
    I32 = 2,
}

impl ElementType {
    /// Size in bytes.
    pub const fn size(self) -> u32 {
        match self {
            ElementType::U8 => 1,
            ElementType::F32 | ElementType::I32 => 4,
        }
    }
}

/// One layer of one camera: 32 bytes, no padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct LayerDesc {
    /// What the layer holds.
    pub kind: LayerKind,
    /// Element type of each channel.
    pub element: ElementType,
    /// Channels per pixel.
    pub channels: u32,
    /// Bytes per row (width × bytes per pixel; rows are packed).
    pub row_stride: u32,
    /// Byte offset from the start of the whole buffer, multiple of 64.
    pub offset: u64,
    /// Byte length (`row_stride × height`).
    pub len: u64,
}

/// One camera's block in the buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraLayout {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Byte offset of the block from the start of the buffer.
    pub offset: u64,
    /// Byte length of the block, padding to the next block included.
    pub len: u64,
    /// The layers, in the requested order and ascending offset.
    pub layers: Vec<LayerDesc>,
}

impl CameraLayout {
    /// The descriptor of a layer kind, if the layout has it.
    pub fn layer(&self, kind: LayerKind) -> Option<&LayerDesc> {
        self.layers.iter().find(|l| l.kind == kind)
    }

    /// Pixels per layer.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// The whole 360° buffer: the cameras clockwise, one block each.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FusedLayout {
    cameras: Vec<CameraLayout>,
    kinds: Vec<LayerKind>,
    total: u64,
}

/// Why a layout or a view into a buffer could not be made.
#[derive(Clone, Debug, thiserror::Error, PartialEq, Eq)]
pub enum LayoutError {
    /// No camera was given.
    #[error("fused layout needs at least one camera")]
    NoCameras,
    /// A camera with a zero dimension.
    #[error("camera {camera}: image size {width}×{height} has a zero side")]
    EmptyImage {
        /// Camera index.
        camera: usize,
        /// Width given.
        width: u32,
        /// Height given.
        height: u32,
    },
    /// The same layer kind twice.
    #[error("layer `{}` is listed twice", kind.name())]
    DuplicateLayer {
        /// The repeated kind.
        kind: LayerKind,
    },
    /// Sizes that do not fit the address space.
    #[error("camera {camera}: layout size overflows")]
    TooLarge {
        /// Camera whose block overflowed.
        camera: usize,
    },
    /// A camera index beyond the layout.
    #[error("camera {camera} is not in the layout ({cameras} cameras)")]
    NoSuchCamera {
        /// Index asked for.
        camera: usize,
        /// Cameras in the layout.
        cameras: usize,
    },
    /// The buffer is smaller than the layout.
    #[error("buffer of {len} bytes is smaller than the layout's {needed}")]
    BufferTooSmall {
        /// Buffer length.
        len: usize,
        /// Layout size.
        needed: u64,
    },
    /// A 4-byte layer does not start on a 4-byte address.
    #[error("camera {camera}: layer `{}` is not {align}-byte aligned in this buffer (align the buffer start to 64 bytes)", kind.name())]
    Misaligned {
        /// Camera index.
        camera: usize,
        /// The layer.
        kind: LayerKind,
        /// Alignment needed.
        align: usize,
    },
}

fn align_up(v: u64) -> Option<u64> {
    v.checked_add(LAYER_ALIGN - 1)
        .map(|x| x & !(LAYER_ALIGN - 1))
}

impl FusedLayout {
    /// Lays out `sizes` (width, height per camera, clockwise from the front)
    /// with the given layers in each camera block.
    pub fn new(sizes: &[(u32, u32)], layers: &[LayerKind]) -> Result<FusedLayout, LayoutError> {
        if sizes.is_empty() {
            return Err(LayoutError::NoCameras);
        }
        for (i, k) in layers.iter().enumerate() {
            if layers[..i].contains(k) {
                return Err(LayoutError::DuplicateLayer { kind: *k });
            }
        }
        let mut cameras = Vec::with_capacity(sizes.len());
        let mut cursor = 0u64;
        for (camera, &(width, height)) in sizes.iter().enumerate() {
            if width == 0 || height == 0 {
                return Err(LayoutError::EmptyImage {
                    camera,
                    width,
                    height,
                });
            }
            let too_large = LayoutError::TooLarge { camera };
            let start = cursor;
            let mut descs = Vec::with_capacity(layers.len());
            for &kind in layers {
                let row_stride = width
                    .checked_mul(kind.bytes_per_pixel())
                    .ok_or(too_large.clone())?;
                let len = u64::from(row_stride) * u64::from(height);
                descs.push(LayerDesc {
                    kind,
                    element: kind.element(),
                    channels: kind.channels(),
                    row_stride,
                    offset: cursor,
                    len,
                });
                cursor = cursor
                    .checked_add(len)
                    .and_then(align_up)
                    .ok_or(too_large.clone())?;
            }
            if usize::try_from(cursor).is_err() {
                return Err(too_large);
            }
            cameras.push(CameraLayout {
                width,
                height,
                offset: start,
                len: cursor - start,
                layers: descs,
            });
        }
        Ok(FusedLayout {
            cameras,
            kinds: layers.to_vec(),
            total: cursor,
        })
    }

    /// The camera blocks, clockwise.
    pub fn cameras(&self) -> &[CameraLayout] {
        &self.cameras
    }

    /// The layer kinds of every camera block, in order.
    pub fn layer_kinds(&self) -> &[LayerKind] {
        &self.kinds
    }

    /// Bytes the whole buffer needs.
    pub fn total_size(&self) -> usize {
        // Checked against usize in `new`.
        self.total as usize
    }

    /// A layer's descriptor.
    pub fn layer(&self, camera: usize, kind: LayerKind) -> Option<&LayerDesc> {
        self.cameras.get(camera)?.layer(kind)
    }

    /// A zeroed buffer of the right size whose start is 64-byte aligned.
    pub fn allocate(&self) -> FusedBuffer {
        FusedBuffer::zeroed(self.total_size())
    }

    /// Mutable typed views of every camera's layers, clockwise; the views
    /// are disjoint, so the cameras can be fused in parallel.
    pub fn split_mut<'a>(
        &self,
        buf: &'a mut [u8],
    ) -> Result<Vec<CameraLayersMut<'a>>, LayoutError> {
        self.check_len(buf.len())?;
        let mut rest = buf;
        let mut consumed = 0u64;
        let mut out = Vec::with_capacity(self.cameras.len());
        for (i, cam) in self.cameras.iter().enumerate() {
            let (block, tail) = std::mem::take(&mut rest).split_at_mut(cam.len as usize);
            rest = tail;
            out.push(camera_view(i, cam, block, consumed)?);
            consumed += cam.len;
        }
        Ok(out)
    }

    /// Mutable typed views of one camera's layers.
    pub fn camera_layers_mut<'a>(
        &self,
        buf: &'a mut [u8],
        camera: usize,
    ) -> Result<CameraLayersMut<'a>, LayoutError> {
        self.check_len(buf.len())?;
        let cam = self.camera(camera)?;
        let block = &mut buf[cam.offset as usize..(cam.offset + cam.len) as usize];
        camera_view(camera, cam, block, cam.offset)
    }

    /// Read-only typed views of one camera's layers.
    pub fn camera_layers<'a>(
        &self,
        buf: &'a [u8],
        camera: usize,
    ) -> Result<CameraLayers<'a>, LayoutError> {
        self.check_len(buf.len())?;
        let cam = self.camera(camera)?;
        let mut v = CameraLayers {
            width: cam.width,
            height: cam.height,
            ..CameraLayers::default()
        };
        for l in &cam.layers {
            let bytes = &buf[l.offset as usize..(l.offset + l.len) as usize];
            let misaligned = || LayoutError::Misaligned {
                camera,
                kind: l.kind,
                align: 4,
            };
            match l.kind {
                LayerKind::Rgb => v.rgb = Some(bytes),
                LayerKind::Intensity => v.intensity = Some(bytes),
                LayerKind::Ring => v.ring = Some(bytes),
                LayerKind::Depth => {
                    v.depth = Some(bytemuck::try_cast_slice(bytes).map_err(|_| misaligned())?)
                }
                LayerKind::TimeOffset => {
                    v.time_offset_us =
                        Some(bytemuck::try_cast_slice(bytes).map_err(|_| misaligned())?)
                }
            }
        }
        Ok(v)
    }

    fn camera(&self, camera: usize) -> Result<&CameraLayout, LayoutError> {
        self.cameras.get(camera).ok_or(LayoutError::NoSuchCamera {
            camera,
            cameras: self.cameras.len(),
        })
    }

    fn check_len(&self, len: usize) -> Result<(), LayoutError> {
        if (len as u64) < self.total {
            return Err(LayoutError::BufferTooSmall {
                len,
                needed: self.total,
            });
        }
        Ok(())
    }
}

/// Cuts a camera block (starting at buffer offset `base`) into its layers.
fn camera_view<'a>(
    camera: usize,
    cam: &CameraLayout,
    block: &'a mut [u8],
    base: u64,
) -> Result<CameraLayersMut<'a>, LayoutError> {
    let mut v = CameraLayersMut {
        width: cam.width,
        height: cam.height,
        ..CameraLayersMut::default()
    };
    let mut rest = block;
    let mut cursor = base;
    for l in &cam.layers {
        let pad = (l.offset - cursor) as usize;
        let (_, tail) = std::mem::take(&mut rest).split_at_mut(pad);
        let (bytes, tail) = tail.split_at_mut(l.len as usize);
        rest = tail;
        cursor = l.offset + l.len;
        let misaligned = LayoutError::Misaligned {
            camera,
            kind: l.kind,
            align: 4,
        };
        match l.kind {
            LayerKind::Rgb => v.rgb = Some(bytes),
            LayerKind::Intensity => v.intensity = Some(bytes),
            LayerKind::Ring => v.ring = Some(bytes),
            LayerKind::Depth => {
                v.depth = Some(bytemuck::try_cast_slice_mut(bytes).map_err(|_| misaligned)?)
            }
            LayerKind::TimeOffset => {
                v.time_offset_us =
                    Some(bytemuck::try_cast_slice_mut(bytes).map_err(|_| misaligned)?)
            }
        }
    }
    Ok(v)
}

/// Mutable views of one camera's layers; a layer the layout lacks is `None`.
#[derive(Debug, Default)]
pub struct CameraLayersMut<'a> {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// RGB, 3 bytes per pixel; filled by the JPEG decoder, read by fusion
    /// for the colored cloud.
    pub rgb: Option<&'a mut [u8]>,
    /// Depth `Z_C`, metres, 0 = no point.
    pub depth: Option<&'a mut [f32]>,
    /// Intensity of the winning point.
    pub intensity: Option<&'a mut [u8]>,
    /// Ring of the winning point.
    pub ring: Option<&'a mut [u8]>,
    /// Firing time of the winning point minus the frame's exposure
    /// midpoint, µs.
    pub time_offset_us: Option<&'a mut [i32]>,
}

/// Read-only views of one camera's layers.
#[derive(Clone, Copy, Debug, Default)]
pub struct CameraLayers<'a> {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// RGB, 3 bytes per pixel.
    pub rgb: Option<&'a [u8]>,
    /// Depth `Z_C`, metres, 0 = no point.
    pub depth: Option<&'a [f32]>,
    /// Intensity of the winning point.
    pub intensity: Option<&'a [u8]>,
    /// Ring of the winning point.
    pub ring: Option<&'a [u8]>,
    /// Time offset of the winning point, µs.
    pub time_offset_us: Option<&'a [i32]>,
}

/// One 64-byte aligned, 64-byte long chunk of a [`FusedBuffer`].
#[derive(Clone, Copy, Pod, Zeroable)]
#[repr(C, align(64))]
struct Chunk([u8; 64]);

/// Heap storage for a fused view whose start is 64-byte aligned, for
/// callers that do not write into a shared-memory sample (tests, replay to
/// disk, benchmarks).
#[derive(Clone)]
pub struct FusedBuffer {
    chunks: Vec<Chunk>,
    len: usize,
}

impl FusedBuffer {
    /// `len` zero bytes.
    pub fn zeroed(len: usize) -> FusedBuffer {
        FusedBuffer {
            chunks: vec![Chunk([0; 64]); len.div_ceil(64)],
            len,
        }
    }

    /// The bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.chunks)[..self.len]
    }

    /// The bytes, mutable.
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut(&mut self.chunks)[..self.len]
    }

    /// Length in bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the buffer holds no bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl std::fmt::Debug for FusedBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FusedBuffer")
            .field("len", &self.len)
            .finish()
    }
}
