//! The estimator: its builder, its state between scans, and the steps of
//! one registration.

use std::time::Duration;

use ego_motion::{MotionOrigin, MotionSample, Twist};
use nalgebra::{Isometry3, Point3};

use crate::error::OdometryError;
use crate::icp::{self, IcpFailure, IcpParams};
use crate::normals::RangeImage;
use crate::se3;
use crate::threshold::AdaptiveThreshold;
use crate::voxel::{downsample_indices, Surfel, VoxelMap, VoxelSet};

/// Poses in the deskew table: the scan's span cut in this many steps, each
/// point moved with the nearest (≤ 0.8 ms off in a 100 ms scan: 1.6 cm at
/// 20 m/s), so no point pays for its own SE(3) exponential.
const DESKEW_STEPS: usize = 128;

/// Builds an [`Odometry`]. Values outside a setter's range are clamped
/// into it; a NaN keeps the default.
#[derive(Clone, Debug)]
pub struct OdometryBuilder {
    voxel_m: f64,
    min_range_m: f64,
    max_range_m: f64,
    max_points_per_voxel: usize,
    initial_threshold_m: f64,
    min_motion_m: f64,
    max_iterations: usize,
    convergence: f64,
    min_points: usize,
    max_gap: Duration,
    max_speed_mps: f64,
    max_rate_radps: f64,
    deskew: bool,
    degenerate_share: f64,
    start_search_mps: f64,
}

impl Default for OdometryBuilder {
    fn default() -> Self {
        OdometryBuilder {
            voxel_m: Odometry::DEFAULT_VOXEL_M,
            min_range_m: 1.0,
            max_range_m: 100.0,
            max_points_per_voxel: 10,
            initial_threshold_m: 2.0,
            min_motion_m: 0.1,
            max_iterations: 50,
            convergence: 1e-4,
            min_points: 50,
            max_gap: Duration::from_secs(1),
            max_speed_mps: 80.0,
            max_rate_radps: 3.0,
            deskew: true,
            degenerate_share: 0.01,
            start_search_mps: 40.0,
        }
    }
}

fn clamp(v: f64, lo: f64, hi: f64, default: f64) -> f64 {
    if v.is_nan() {
        default
    } else {
        v.clamp(lo, hi)
    }
}

impl OdometryBuilder {
    /// Side of the map's voxels, m, in [0.05, 10]; the scan is kept at
    /// half of it for the map and at 1.5 times it for the registration
    /// (KISS-ICP's choice: about 1 % of the sensor's range). Default 1 m.
    pub fn voxel_m(mut self, m: f64) -> Self {
        self.voxel_m = clamp(m, 0.05, 10.0, self.voxel_m);
        self
    }

    /// Points nearer than this are ignored (the vehicle itself), m, in
    /// [0, 50]. Default 1 m.
    pub fn min_range_m(mut self, m: f64) -> Self {
        self.min_range_m = clamp(m, 0.0, 50.0, self.min_range_m);
        self
    }

    /// Points farther than this are ignored, and the map is cropped to it
    /// around the pose, m, in [1, 500]. Default 100 m (a VLP-16's range).
    pub fn max_range_m(mut self, m: f64) -> Self {
        self.max_range_m = clamp(m, 1.0, 500.0, self.max_range_m);
        self
    }

    /// Most points a map voxel keeps, in [1, 100]. Default 20.
    pub fn max_points_per_voxel(mut self, n: usize) -> Self {
        self.max_points_per_voxel = n.clamp(1, 100);
        self
    }

    /// The correspondence threshold's σ before any correction is known, m,
    /// in [0.1, 10]; matches are taken within 3σ. Default 2 m.
    pub fn initial_threshold_m(mut self, m: f64) -> Self {
        self.initial_threshold_m = clamp(m, 0.1, 10.0, self.initial_threshold_m);
        self
    }

    /// Corrections of the prediction smaller than this do not narrow the
    /// threshold, m, in [0.001, 1]. Default 0.1 m.
    pub fn min_motion_m(mut self, m: f64) -> Self {
        self.min_motion_m = clamp(m, 0.001, 1.0, self.min_motion_m);
        self
    }

    /// Most Gauss-Newton iterations a scan, in [1, 500]. Default 50.
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n.clamp(1, 500);
        self
    }

    /// Fewest registration voxels (and matches) a scan needs, in
    /// [6, 10 000]. Default 50.
    pub fn min_points(mut self, n: usize) -> Self {
        self.min_points = n.clamp(6, 10_000);
        self
    }

    /// A scan ending longer than this after the previous one starts a new
    /// map (the prediction would be a guess). Default 1 s.
    pub fn max_gap(mut self, gap: Duration) -> Self {
        self.max_gap = gap;
        self
    }

    /// Registered motions faster than these are rejected as wrong matches.
    /// Defaults 80 m/s, 3 rad/s.
    pub fn max_motion(mut self, speed_mps: f64, rate_radps: f64) -> Self {
        self.max_speed_mps = clamp(speed_mps, 0.1, 1000.0, self.max_speed_mps);
        self.max_rate_radps = clamp(rate_radps, 0.01, 100.0, self.max_rate_radps);
        self
    }

    /// Whether each scan is deskewed with the previous estimate before it
    /// is registered. Default true; off only to measure what it brings.
    pub fn deskew(mut self, on: bool) -> Self {
        self.deskew = on;
        self
    }

    /// A translation direction whose share of the registration's
    /// information (rotation left free; about 1/3 each in a room) is below
    /// this keeps the constant-velocity prediction (Zhang et al.'s
    /// degeneracy-aware update), in [0, 0.3]; 0 turns it off. Default
    /// 0.01 (of the point-to-plane matches' information): the simulated
    /// street, a corridor with parked cars, gives 0.08–0.12 along it; a
    /// bare corridor (walls, floor, ceiling; 1 cm range noise) 0.004–0.007,
    /// what the normals' noise alone gives.
    pub fn degenerate_share(mut self, share: f64) -> Self {
        self.degenerate_share = clamp(share, 0.0, 0.3, self.degenerate_share);
        self
    }

    /// Speed up to which the map's second scan, registered without a
    /// prediction (no twist set with [`Odometry::set_twist`]), is searched for along the sensor's forward axis and the
    /// weakest direction (whole voxels either way, each start registered
    /// and the best fit kept), m/s, in [0, 100]. Default 40 m/s (4 m
    /// between two scans at 10 Hz); 0 registers from the standing start
    /// only, the behaviour before, which at 20 m/s on a street locks onto
    /// a zero speed along it.
    pub fn start_search_mps(mut self, mps: f64) -> Self {
        self.start_search_mps = clamp(mps, 0.0, 100.0, self.start_search_mps);
        self
    }

    /// The estimator, with an empty map.
    pub fn build(self) -> Odometry {
        let max_range_m = self.max_range_m.max(self.min_range_m + 0.1);
        Odometry {
            map: VoxelMap::new(self.voxel_m, self.max_points_per_voxel),
            threshold: AdaptiveThreshold::new(
                self.initial_threshold_m,
                self.min_motion_m,
                max_range_m,
            ),
            config: OdometryBuilder {
                max_range_m,
                ..self
            },
            last: None,
            bootstrap: None,
            twist: Twist::ZERO,
            stats: RegistrationStats::default(),
            scratch: Scratch::default(),
        }
    }
}

/// What the last successful registration did, for tuning and benchmarks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RegistrationStats {
    /// Points of the scan within the range limits.
    pub in_range: usize,
    /// Points kept for the map (one per half voxel).
    pub frame: usize,
    /// Points registered (one per 1.5 voxels).
    pub source: usize,
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Correspondences in the last iteration.
    pub matched: usize,
    /// Correspondence threshold used, m.
    pub threshold_m: f64,
    /// Points in the map afterwards.
    pub map_points: usize,
    /// The share of the translation's information (rotation left free) in
    /// its weakest direction, in [0, 1/3]: about 1/3 when the matches pin
    /// every direction alike, near 0 along a corridor with nothing across
    /// it.
    pub weakest_share: f64,
    /// That direction, a unit vector in the LiDAR frame at the scan's end.
    pub weakest_direction: [f64; 3],
    /// Directions (0 to 3) whose share was below the builder's
    /// `degenerate_share`: along them the estimate kept the
    /// constant-velocity prediction instead of the registration's answer.
    pub degenerate: usize,
}

#[derive(Default)]
struct Scratch {
    raw: Vec<Point3<f64>>,
    times: Vec<u64>,
    rings: Vec<u8>,
    azimuths: Vec<f32>,
    image: RangeImage,
    surfels: Vec<Surfel>,
    seen: VoxelSet,
    kept: Vec<usize>,
    frame: Vec<Point3<f64>>,
    source: Vec<Point3<f64>>,
    moved: Vec<Point3<f64>>,
    matches: Vec<(usize, Surfel)>,
    table: Vec<Isometry3<f64>>,
    /// The frame (one point per half voxel) before deskewing, and when
    /// each point fired.
    undeskewed: Vec<Surfel>,
    frame_times: Vec<u64>,
    spare: Vec<Surfel>,
    spare_times: Vec<u64>,
}

#[derive(Clone, Copy, Debug)]
struct LastScan {
    end_ns: u64,
    /// The LiDAR's pose at the scan's end in the map.
    pose: Isometry3<f64>,
}

/// LiDAR-only ego-motion, KISS-ICP style: each scan is deskewed with the
/// previous twist, downsampled, registered by robust point-to-point ICP
/// against a voxel map of the recent scans (starting from the
/// constant-velocity prediction), and added to the map; the pose increment
/// since the previous scan's end gives the twist.
///
/// Sans-IO: fed one scan's points at a time (their `time_ns` is the only
/// clock), no thread; cost linear in the scan's points.
pub struct Odometry {
    config: OdometryBuilder,
    map: VoxelMap,
    threshold: AdaptiveThreshold,
    last: Option<LastScan>,
    bootstrap: Option<Bootstrap>,
    twist: Twist,
    stats: RegistrationStats,
    scratch: Scratch,
}

impl Odometry {
    /// Default map voxel, m.
    pub const DEFAULT_VOXEL_M: f64 = 1.0;

    /// A builder with the defaults (tuned for a VLP-16 on a vehicle).
    pub fn builder() -> OdometryBuilder {
        OdometryBuilder::default()
    }

    /// The twist of the last registered scan (zero before the first).
    pub fn twist(&self) -> Twist {
        self.twist
    }

    /// The LiDAR's pose at the last registered scan's end, in the frame of
    /// the LiDAR at the end of the map's first scan.
    pub fn pose(&self) -> Option<Isometry3<f64>> {
        self.last.map(|l| l.pose)
    }

    /// What the last successful registration did.
    pub fn stats(&self) -> RegistrationStats {
        self.stats
    }

    /// Sets the twist the next scan is predicted and deskewed with (a
    /// localization input's last sample, or a known start at rest).
    pub fn set_twist(&mut self, twist: Twist) {
        self.twist = twist;
    }

    /// Forgets the map and the motion: the next scan starts afresh.
    pub fn reset(&mut self) {
        self.map.clear();
        self.threshold.reset();
        self.last = None;
        self.bootstrap = None;
        self.twist = Twist::ZERO;
    }

    /// Registers one scan (its points ordered by `time_ns`, as the driver
    /// assembles them; small steps back are fine) and returns the twist of
    /// the LiDAR over the time since the previous scan's end, stamped at
    /// this scan's last firing (its latest `time_ns`), in the LiDAR frame, origin
    /// [`MotionOrigin::Estimated`].
    ///
    /// The first scan (and the first after a gap longer than `max_gap`)
    /// only starts the map: [`OdometryError::NoMotionYet`]. Any other error
    /// leaves the estimator as it was.
    pub fn register(&mut self, points: &[velodyne::Point]) -> Result<MotionSample, OdometryError> {
        let (first_ns, end_ns) = check(points)?;
        if end_ns - first_ns > self.config.max_gap.as_nanos() as u64 {
            return Err(OdometryError::Span { first_ns, end_ns });
        }
        if let Some(last) = self.last {
            if end_ns <= last.end_ns {
                return Err(OdometryError::OutOfOrder {
                    end_ns,
                    previous_ns: last.end_ns,
                });
            }
        }
        self.prepare(points)?;
        let span = Span { first_ns, end_ns };
        let Some(last) = self.last else {
            return Err(self.start_map(span));
        };
        if end_ns - last.end_ns > self.config.max_gap.as_nanos() as u64 {
            self.reset();
            return Err(self.start_map(span));
        }
        let deskew_with = if self.config.deskew {
            self.twist
        } else {
            Twist::ZERO
        };
        self.deskew(deskew_with, span);
        let c = &self.config;
        let s = &mut self.scratch;
        downsample_indices(&s.frame, None, 1.5 * c.voxel_m, &mut s.seen, &mut s.kept);
        s.source.clear();
        s.source.extend(s.kept.iter().map(|&i| s.frame[i]));
        if s.source.len() < c.min_points {
            return Err(OdometryError::TooFewPoints {
                points: s.raw.len(),
                voxels: s.source.len(),
                voxel_m: 1.5 * c.voxel_m,
                needed: c.min_points,
            });
        }
        let dt = (end_ns - last.end_ns) as f64 * 1e-9;
        let guess = last.pose * self.twist.displacement(dt);
        let sigma = self.threshold.sigma();
        // The map's second scan has no prediction unless a twist was set.
        let searching = self.bootstrap.is_some() && self.twist == Twist::ZERO;
        let params = IcpParams {
            max_distance: 3.0 * sigma,
            kernel: sigma / 3.0,
            max_iterations: c.max_iterations,
            convergence: c.convergence,
            min_matches: c.min_points,
            // Past the first registration the prediction is within a
            // fraction of a voxel: 8 voxels hold every neighbour within
            // half a voxel, at a third of the 27's cost.
            wide: self.bootstrap.is_some(),
            // Without a prediction (a standing start) there is nothing to
            // keep: the start is searched for instead.
            degenerate_share: if searching { 0.0 } else { c.degenerate_share },
        };
        let result = if searching {
            icp::register_searching(
                &s.source,
                &self.map,
                guess,
                &params,
                c.start_search_mps * dt,
                c.voxel_m,
                &mut s.moved,
                &mut s.matches,
            )
        } else {
            icp::register(
                &s.source,
                &self.map,
                guess,
                &params,
                &mut s.moved,
                &mut s.matches,
            )
        }
        .map_err(|e| match e {
            IcpFailure::TooFewMatches { matched } => OdometryError::NoOverlap {
                matched,
                threshold_m: params.max_distance,
                needed: params.min_matches,
            },
            IcpFailure::Degenerate => OdometryError::Degenerate,
        })?;
        let pose = result.pose;
        let step = se3::log(&(last.pose.inverse() * pose));
        let twist = Twist {
            linear_mps: step.linear_mps / dt,
            angular_radps: step.angular_radps / dt,
        };
        let (speed, rate) = (twist.linear_mps.norm(), twist.angular_radps.norm());
        if !twist.is_finite() || speed > c.max_speed_mps || rate > c.max_rate_radps {
            return Err(OdometryError::Implausible {
                speed_mps: speed,
                rate_radps: rate,
                max_speed_mps: c.max_speed_mps,
                max_rate_radps: c.max_rate_radps,
            });
        }
        self.threshold.update(&(guess.inverse() * pose));
        // The map gets the scan deskewed with the motion just measured, so
        // a change of speed does not smear it.
        let map_twist = if self.config.deskew {
            twist
        } else {
            Twist::ZERO
        };
        if let Some(first) = self.bootstrap.take() {
            // The map's first scan went in skewed, before any motion was
            // known, and this scan was registered to it skewed alike: that
            // gives the motion between their ends, but a map that matches
            // neither a deskewed scan nor the end pose. Both go in again,
            // deskewed with it.
            self.map.clear();
            std::mem::swap(&mut self.scratch.undeskewed, &mut self.scratch.spare);
            std::mem::swap(&mut self.scratch.frame_times, &mut self.scratch.spare_times);
            self.scratch.undeskewed.clone_from(&first.surfels);
            self.scratch.frame_times.clone_from(&first.times);
            self.deskew(map_twist, first.span);
            self.map.insert(&self.scratch.surfels, &last.pose);
            std::mem::swap(&mut self.scratch.undeskewed, &mut self.scratch.spare);
            std::mem::swap(&mut self.scratch.frame_times, &mut self.scratch.spare_times);
        }
        self.deskew(map_twist, span);
        self.map.insert(&self.scratch.surfels, &pose);
        self.map.crop(
            &Point3::from(pose.translation.vector),
            self.config.max_range_m,
        );
        self.last = Some(LastScan { end_ns, pose });
        self.twist = twist;
        self.stats = RegistrationStats {
            in_range: self.scratch.raw.len(),
            frame: self.scratch.frame.len(),
            source: self.scratch.source.len(),
            iterations: result.iterations,
            matched: result.matched,
            threshold_m: params.max_distance,
            map_points: self.map.len(),
            weakest_share: result.information.shares[0],
            degenerate: result.degenerate,
            weakest_direction: {
                let d = pose.rotation.inverse() * result.information.directions[0];
                [d.x, d.y, d.z]
            },
        };
        Ok(MotionSample {
            stamp_ns: end_ns,
            twist,
            covariance: None,
            origin: MotionOrigin::Estimated,
        })
    }

    /// The scan's frame as the map's first scan, as it is (no motion is
    /// known to deskew it with); kept to be put in again deskewed once the
    /// next scan gives the motion.
    fn start_map(&mut self, span: Span) -> OdometryError {
        let origin = Isometry3::identity();
        let s = &mut self.scratch;
        self.map.insert(&s.undeskewed, &origin);
        self.bootstrap = Some(Bootstrap {
            surfels: s.undeskewed.clone(),
            times: s.frame_times.clone(),
            span,
        });
        self.last = Some(LastScan {
            end_ns: span.end_ns,
            pose: origin,
        });
        self.stats = RegistrationStats {
            in_range: s.raw.len(),
            frame: s.undeskewed.len(),
            map_points: self.map.len(),
            ..RegistrationStats::default()
        };
        OdometryError::NoMotionYet {
            end_ns: span.end_ns,
        }
    }

    /// Fills the scratch: the points in range, and the frame (one per half
    /// voxel) with their normals and firing times, not yet deskewed.
    fn prepare(&mut self, points: &[velodyne::Point]) -> Result<(), OdometryError> {
        let c = &self.config;
        let s = &mut self.scratch;
        let (lo2, hi2) = (c.min_range_m * c.min_range_m, c.max_range_m * c.max_range_m);
        s.raw.clear();
        s.times.clear();
        s.rings.clear();
        s.azimuths.clear();
        for p in points {
            let q = Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
            let r2 = q.coords.norm_squared();
            if r2 >= lo2 && r2 <= hi2 {
                s.raw.push(q);
                s.times.push(p.time_ns);
                s.rings.push(p.ring);
                s.azimuths.push(p.azimuth_deg);
            }
        }
        downsample_indices(
            &s.raw,
            Some(&s.rings),
            0.5 * c.voxel_m,
            &mut s.seen,
            &mut s.kept,
        );
        s.image.fill(&s.rings, &s.azimuths);
        s.undeskewed.clear();
        s.frame_times.clear();
        for &i in &s.kept {
            let n = s.image.normal(&s.raw, i, s.rings[i], s.azimuths[i]);
            s.undeskewed.push(Surfel { p: s.raw[i], n });
            s.frame_times.push(s.times[i]);
        }
        // Checked here, on the coarse grid the registration uses, so that
        // a scan too poor to register never starts a map either.
        let voxels = {
            s.frame.clear();
            s.frame.extend(s.undeskewed.iter().map(|x| x.p));
            downsample_indices(&s.frame, None, 1.5 * c.voxel_m, &mut s.seen, &mut s.kept);
            s.kept.len()
        };
        if voxels < c.min_points {
            return Err(OdometryError::TooFewPoints {
                points: s.raw.len(),
                voxels,
                voxel_m: 1.5 * c.voxel_m,
                needed: c.min_points,
            });
        }
        Ok(())
    }

    /// Moves the frame's points (`undeskewed`, fired at `frame_times`) to
    /// the scan's end with `twist` held over the scan: `surfels`, `frame`.
    fn deskew(&mut self, twist: Twist, span: Span) {
        let s = &mut self.scratch;
        s.table.clear();
        let width = (span.end_ns - span.first_ns) as f64;
        let moving = twist != Twist::ZERO && width > 0.0;
        if moving {
            // The pose of the LiDAR at each step of the scan, in the frame
            // at its end: the twist held backwards from the end.
            let steps = DESKEW_STEPS - 1;
            s.table.extend((0..=steps).map(|k| {
                let back_s = width * (1.0 - k as f64 / steps as f64) * 1e-9;
                twist.displacement(-back_s)
            }));
        }
        s.surfels.clear();
        s.frame.clear();
        for (x, &t) in s.undeskewed.iter().zip(&s.frame_times) {
            let moved = if moving {
                let k = (t.saturating_sub(span.first_ns) as f64 / width
                    * (DESKEW_STEPS - 1) as f64)
                    .round();
                let at = &s.table[(k as usize).min(DESKEW_STEPS - 1)];
                Surfel {
                    p: at * x.p,
                    n: at.rotation * x.n,
                }
            } else {
                *x
            };
            s.surfels.push(moved);
            s.frame.push(moved.p);
        }
    }
}

/// A scan's first and last firing.
#[derive(Clone, Copy, Debug)]
struct Span {
    first_ns: u64,
    end_ns: u64,
}

/// The map's first scan as it came, until the motion is known.
struct Bootstrap {
    surfels: Vec<Surfel>,
    times: Vec<u64>,
    span: Span,
}

/// The scan's earliest and latest firing times, after checking it is not
/// empty and finite. The points need not be in time order: the driver's
/// clock mapping may step a packet's times back by a fraction of a
/// millisecond (seen on the real HDL-32E capture), and deskewing takes each
/// point's own time.
fn check(points: &[velodyne::Point]) -> Result<(u64, u64), OdometryError> {
    if points.is_empty() {
        return Err(OdometryError::EmptyScan);
    }
    let (mut first_ns, mut end_ns) = (u64::MAX, 0);
    for (index, p) in points.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(OdometryError::NotFinite {
                index,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        first_ns = first_ns.min(p.time_ns);
        end_ns = end_ns.max(p.time_ns);
    }
    Ok((first_ns, end_ns))
}
