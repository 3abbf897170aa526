//! Points into one camera's layers: ROI filter (Formula 8), projection
//! (Formula 9), and a z-buffer so the nearest point owns each pixel.

use velodyne::{MonoNs, Point};

pub use super::azimuth::AzimuthFilter;
use super::cloud::ColoredPoint;
use super::layout::{CameraLayersMut, LayerKind};
use super::sectors::SectorIndex;
use crate::projection::{CameraModel, ProjectedLanes, LANES};
use crate::roi::Roi;

/// How the depth layer is brought back to "no point" before fusing.
///
/// The buffer is usually a recycled shared-memory sample still holding an
/// older view. `Fill` clears the whole depth layer (1.2 MB at 640×480);
/// `Tracked` zeroes only the pixels listed (the ones a previous fuse into
/// this same memory wrote) and records the new ones, a few thousand
/// instead of 300 k; the other point layers need no clearing because they
/// are only valid where depth is non-zero.
#[derive(Debug, Default)]
pub enum DepthClear<'a> {
    /// Zero the whole depth layer.
    #[default]
    Fill,
    /// Zero the listed pixel indices, then replace the list with the pixels
    /// this fuse writes. The list must describe this buffer's current
    /// content (start with an all-zero depth layer and an empty list).
    Tracked(&'a mut Vec<u32>),
    /// The depth layer is already all zeros (a fresh buffer).
    AlreadyClear,
}

/// Where the colored points of one camera go.
#[derive(Debug)]
pub struct CloudOut<'a> {
    /// Camera index written into every point.
    pub camera: u8,
    /// Points are appended; the vector is not cleared.
    pub points: &'a mut Vec<ColoredPoint>,
}

/// Options of [`fuse_camera_with`].
#[derive(Debug, Default)]
pub struct FuseOptions<'a> {
    /// Depth clearing strategy.
    pub clear: DepthClear<'a>,
    /// Colored point cloud output; needs the RGB layer already filled.
    pub cloud: Option<CloudOut<'a>>,
}

/// What happened to the points of one fuse.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FuseStats {
    /// Points given.
    pub input: usize,
    /// Points inside the ROI's azimuths.
    pub in_roi: usize,
    /// Points that projected inside the image.
    pub in_image: usize,
    /// Pixels that got their first point.
    pub new_pixels: usize,
    /// Points that replaced a farther point on their pixel.
    pub replaced: usize,
    /// Points hidden by a nearer (or equally near, earlier) point.
    pub occluded: usize,
    /// Depth pixels zeroed before fusing.
    pub cleared: usize,
}

/// Why a fuse could not run: always a mismatch between model and layout.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FuseError {
    /// The layers have no depth layer, which the z-buffer needs.
    #[error("fusion needs a depth layer")]
    NoDepthLayer,
    /// The colored cloud was asked for without an RGB layer.
    #[error("camera {camera}: colored cloud needs the RGB layer")]
    NoRgbLayer {
        /// Camera index of the cloud.
        camera: u8,
    },
    /// Layers and camera model disagree on the image size.
    #[error("camera model is {model_w}×{model_h} but the layers are {layers_w}×{layers_h}")]
    SizeMismatch {
        /// Model width.
        model_w: u32,
        /// Model height.
        model_h: u32,
        /// Layers width.
        layers_w: u32,
        /// Layers height.
        layers_h: u32,
    },
    /// The sector index was built from another number of points.
    #[error("sector index describes {index} points but {points} were given")]
    StaleIndex {
        /// Points of the index.
        index: usize,
        /// Points given.
        points: usize,
    },
    /// A layer slice of the wrong length.
    #[error("layer `{}` has {got} elements, expected {expected}", kind.name())]
    LayerLength {
        /// The layer.
        kind: LayerKind,
        /// Expected elements.
        expected: usize,
        /// Elements given.
        got: usize,
    },
}

/// Fuses `points` into one camera's layers, clearing the whole depth layer
/// first. `frame_time_ns` is the chosen frame's exposure midpoint, the
/// reference of the time-offset layer. The RGB layer is not touched.
pub fn fuse_camera(
    model: &CameraModel,
    roi: &Roi,
    points: &[Point],
    frame_time_ns: MonoNs,
    layers: &mut CameraLayersMut<'_>,
) -> Result<FuseStats, FuseError> {
    fuse_camera_with(
        model,
        roi,
        points,
        frame_time_ns,
        layers,
        FuseOptions::default(),
    )
}

/// [`fuse_camera`] with a choice of depth clearing and an optional colored
/// point cloud, all in one pass over the points.
pub fn fuse_camera_with(
    model: &CameraModel,
    roi: &Roi,
    points: &[Point],
    frame_time_ns: MonoNs,
    layers: &mut CameraLayersMut<'_>,
    options: FuseOptions<'_>,
) -> Result<FuseStats, FuseError> {
    fuse(model, roi, points, None, frame_time_ns, layers, options)
}

/// [`fuse_camera_with`] looking only at the blocks of points that `index`
/// (built from these `points`) says may lie in the ROI: the same result,
/// for about the ROI's share of the work when the points are in firing
/// order. Build the index once per scan and share it between the cameras.
pub fn fuse_camera_indexed(
    model: &CameraModel,
    roi: &Roi,
    points: &[Point],
    index: &SectorIndex,
    frame_time_ns: MonoNs,
    layers: &mut CameraLayersMut<'_>,
    options: FuseOptions<'_>,
) -> Result<FuseStats, FuseError> {
    if index.len() != points.len() {
        return Err(FuseError::StaleIndex {
            index: index.len(),
            points: points.len(),
        });
    }
    fuse(
        model,
        roi,
        points,
        Some(index),
        frame_time_ns,
        layers,
        options,
    )
}

fn fuse(
    model: &CameraModel,
    roi: &Roi,
    points: &[Point],
    index: Option<&SectorIndex>,
    frame_time_ns: MonoNs,
    layers: &mut CameraLayersMut<'_>,
    options: FuseOptions<'_>,
) -> Result<FuseStats, FuseError> {
    check_layers(model, layers)?;
    let FuseOptions { clear, cloud } = options;
    let width = layers.width as usize;
    let depth = layers.depth.as_deref_mut().ok_or(FuseError::NoDepthLayer)?;
    let rgb = layers.rgb.as_deref();
    let cloud = match cloud {
        Some(c) if rgb.is_none() => return Err(FuseError::NoRgbLayer { camera: c.camera }),
        c => c,
    };
    let mut stats = FuseStats {
        input: points.len(),
        ..FuseStats::default()
    };
    let track = match clear {
        DepthClear::Fill => {
            depth.fill(0.0);
            stats.cleared = depth.len();
            None
        }
        DepthClear::Tracked(list) => {
            for &i in list.iter() {
                if let Some(d) = depth.get_mut(i as usize) {
                    *d = 0.0;
                }
            }
            stats.cleared = list.len();
            list.clear();
            Some(list)
        }
        DepthClear::AlreadyClear => None,
    };
    let mut zb = ZBuffer {
        width,
        depth,
        intensity: layers.intensity.as_deref_mut(),
        ring: layers.ring.as_deref_mut(),
        time: layers.time_offset_us.as_deref_mut(),
        rgb,
        track,
        cloud,
        frame_time_ns,
        stats,
    };
    let filter = AzimuthFilter::new(roi);
    match index {
        None => zb.run(model, &filter, points),
        Some(index) => {
            for range in index.ranges(roi) {
                zb.run(model, &filter, &points[range]);
            }
        }
    }
    Ok(zb.stats)
}

/// One camera's layers during a fuse, and what it has counted.
struct ZBuffer<'l, 'o> {
    width: usize,
    depth: &'l mut [f32],
    intensity: Option<&'l mut [u8]>,
    ring: Option<&'l mut [u8]>,
    time: Option<&'l mut [i32]>,
    rgb: Option<&'l [u8]>,
    track: Option<&'o mut Vec<u32>>,
    cloud: Option<CloudOut<'o>>,
    frame_time_ns: MonoNs,
    stats: FuseStats,
}

impl ZBuffer<'_, '_> {
    /// ROI filter and projection [`LANES`] points at a time (vector code),
    /// then the z-buffer point by point for the lanes that landed.
    fn run(&mut self, model: &CameraModel, filter: &AzimuthFilter, points: &[Point]) {
        let mut q = ProjectedLanes::default();
        for chunk in points.chunks(LANES) {
            // NaN padding fails the filter, so a short chunk needs no
            // special case.
            let (mut x, mut y, mut z) = ([f32::NAN; LANES], [f32::NAN; LANES], [0.0; LANES]);
            for (i, p) in chunk.iter().enumerate() {
                (x[i], y[i], z[i]) = (p.x, p.y, p.z);
            }
            let in_roi = filter.contains_lanes(&x, &y);
            let n = in_roi.iter().filter(|&&k| k).count();
            if n == 0 {
                continue;
            }
            self.stats.in_roi += n;
            model.project_lanes(&x, &y, &z, &mut q);
            for (i, p) in chunk.iter().enumerate() {
                if in_roi[i] && q.inside[i] {
                    self.put(p, q.u[i], q.v[i], q.depth[i]);
                }
            }
        }
    }

    /// One point that projected to `(u, v)` at depth `z` (inside the
    /// image, `z > 0`).
    #[inline]
    fn put(&mut self, p: &Point, u: f32, v: f32, z: f32) {
        self.stats.in_image += 1;
        // Same pixel as `Projected::pixel` (u, v ≥ −0.5, so adding 0.5 and
        // truncating is rounding) without the `roundf` library call, which
        // baseline x86-64 has no instruction for; through i32 because the
        // saturating f32 → usize conversion costs a dozen instructions.
        let (col, row) = ((u + 0.5) as i32 as usize, (v + 0.5) as i32 as usize);
        let idx = row.wrapping_mul(self.width).wrapping_add(col);
        if col >= self.width || idx >= self.depth.len() {
            // Unreachable while the model honours its bounds contract; a
            // skipped point is better than a panic in the daemon.
            return;
        }
        if let (Some(c), Some(rgb)) = (self.cloud.as_mut(), self.rgb) {
            let px = &rgb[idx * 3..idx * 3 + 3];
            c.points.push(ColoredPoint {
                x: p.x,
                y: p.y,
                z: p.z,
                u,
                v,
                depth: z,
                intensity: p.intensity,
                r: px[0],
                g: px[1],
                b: px[2],
                camera: c.camera,
                ring: p.ring,
                reserved: [0; 2],
            });
        }
        let old = self.depth[idx];
        if old != 0.0 && z >= old {
            self.stats.occluded += 1;
            return;
        }
        if old == 0.0 {
            self.stats.new_pixels += 1;
            if let Some(list) = self.track.as_mut() {
                list.push(idx as u32);
            }
        } else {
            self.stats.replaced += 1;
        }
        self.depth[idx] = z;
        if let Some(l) = self.intensity.as_deref_mut() {
            l[idx] = p.intensity;
        }
        if let Some(l) = self.ring.as_deref_mut() {
            l[idx] = p.ring;
        }
        if let Some(l) = self.time.as_deref_mut() {
            l[idx] = time_offset_us(p.time_ns, self.frame_time_ns);
        }
    }
}

/// `point − frame` in whole microseconds, saturated to i32.
#[inline]
pub fn time_offset_us(point_ns: MonoNs, frame_ns: MonoNs) -> i32 {
    // i64 arithmetic (i128 division is a library call, 30× slower on the
    // hot path); saturating so a wild clock cannot wrap the sign.
    let d = if point_ns >= frame_ns {
        i64::try_from(point_ns - frame_ns).unwrap_or(i64::MAX)
    } else {
        i64::try_from(frame_ns - point_ns).map_or(i64::MIN, |v| -v)
    } / 1000;
    d.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

fn check_layers(model: &CameraModel, layers: &CameraLayersMut<'_>) -> Result<(), FuseError> {
    if model.width() != layers.width || model.height() != layers.height {
        return Err(FuseError::SizeMismatch {
            model_w: model.width(),
            model_h: model.height(),
            layers_w: layers.width,
            layers_h: layers.height,
        });
    }
    let px = layers.width as usize * layers.height as usize;
    let check = |kind: LayerKind, got: Option<usize>| match got {
        Some(got) if got != px * kind.channels() as usize => Err(FuseError::LayerLength {
            kind,
            expected: px * kind.channels() as usize,
            got,
        }),
        _ => Ok(()),
    };
    check(LayerKind::Rgb, layers.rgb.as_ref().map(|s| s.len()))?;
    check(LayerKind::Depth, layers.depth.as_ref().map(|s| s.len()))?;
    check(
        LayerKind::Intensity,
        layers.intensity.as_ref().map(|s| s.len()),
    )?;
    check(LayerKind::Ring, layers.ring.as_ref().map(|s| s.len()))?;
    check(
        LayerKind::TimeOffset,
        layers.time_offset_us.as_ref().map(|s| s.len()),
    )?;
    Ok(())
}
