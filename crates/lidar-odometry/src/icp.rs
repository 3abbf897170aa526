//! Robust ICP of a scan against the voxel map: Gauss-Newton on SE(3), each
//! correspondence the map point nearest the moved scan point within a
//! threshold, its residual the distance along the map point's normal when
//! it has one (point to plane) and the difference vector otherwise (point
//! to point), weighted by the Geman-McClure kernel.
//!
//! Degeneracy (Zhang, Kaess and Singh, "On degeneracy of optimization-based
//! state estimation problems", ICRA 2016): the update is linearised about
//! the sensor (a rotation about the LiDAR, then a shift of it), and the
//! translation's information with the rotation left free (the Schur
//! complement of the Hessian) is decomposed; along a direction whose share
//! of it is below [`IcpParams::degenerate_share`] the update is held at
//! zero, so the pose keeps the constant-velocity prediction there instead
//! of taking whatever the few matches along it (or the sensor's own ring
//! pattern on the ground) would pull it to.

use ego_motion::Twist;
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Translation3, Vector3, Vector6};

use crate::voxel::{Surfel, VoxelMap};

/// How one registration went.
#[derive(Clone, Copy, Debug)]
pub(crate) struct IcpResult {
    /// The scan's pose in the map.
    pub pose: Isometry3<f64>,
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Correspondences in the last iteration.
    pub matched: usize,
    /// How well the last iteration's matches pinned the translation.
    pub information: TranslationInformation,
    /// Directions the update was held along in the last iteration (their
    /// share below [`IcpParams::degenerate_share`]), 0 to 3.
    pub degenerate: usize,
}

/// The translation's information in the Gauss-Newton Hessian `H = JᵀWJ`
/// of the last iteration's point-to-plane matches, with the rotation left
/// free (the Schur complement `H_tt − H_tr H_rr⁻¹ H_rt`): its eigenvalues
/// are how strongly the matches resist a shift along each eigenvector once
/// the rotation has adapted. Shares of its trace, so that the figure does
/// not depend on the number of matches or the kernel's scale: in a room
/// each direction holds about a third; a corridor's walls and floor leave
/// the axis along it with almost none (only the objects' faces across it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct TranslationInformation {
    /// Eigenvalues divided by their sum, ascending.
    pub shares: [f64; 3],
    /// Unit eigenvectors (map frame), in the order of `shares`.
    pub directions: [Vector3<f64>; 3],
}

impl TranslationInformation {
    pub(crate) fn of(jtj: &Matrix6<f64>) -> Option<TranslationInformation> {
        let htt = jtj.fixed_view::<3, 3>(0, 0).into_owned();
        let htr = jtj.fixed_view::<3, 3>(0, 3).into_owned();
        let hrr = jtj.fixed_view::<3, 3>(3, 3).into_owned();
        let schur = htt - htr * hrr.cholesky()?.solve(&htr.transpose());
        let eig = nalgebra::SymmetricEigen::new(schur);
        let total: f64 = eig.eigenvalues.iter().map(|v| v.max(0.0)).sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        Some(TranslationInformation {
            shares: order.map(|i| eig.eigenvalues[i].max(0.0) / total),
            directions: order.map(|i| eig.eigenvectors.column(i).into_owned()),
        })
    }
}

/// Why ICP gave no pose.
#[derive(Clone, Copy, Debug)]
pub(crate) enum IcpFailure {
    /// Fewer than `needed` scan points found a map point within the
    /// threshold.
    TooFewMatches { matched: usize },
    /// The normal equations are singular: the matched points do not pin
    /// down all six degrees of freedom.
    Degenerate,
}

/// The parameters of one registration.
#[derive(Clone, Copy, Debug)]
pub(crate) struct IcpParams {
    /// Correspondences farther than this are ignored, m.
    pub max_distance: f64,
    /// Scale of the robust kernel, m.
    pub kernel: f64,
    pub max_iterations: usize,
    /// Stop when the update is smaller than this (metres and radians).
    pub convergence: f64,
    pub min_matches: usize,
    /// Search the 27 voxels around each point rather than the 8 nearest:
    /// for the registration without a prediction (the map's second scan),
    /// where the scan may be a voxel or more off.
    pub wide: bool,
    /// A translation direction whose share of the information (see
    /// [`TranslationInformation`]) is below this is not updated: the pose
    /// keeps the guess along it. 0 updates every direction.
    pub degenerate_share: f64,
}

/// A step smaller than this (metres, radians) moves no point far enough to
/// change its nearest map point but in rare cases: the correspondences
/// found before it are kept for the next iterations, which then cost the
/// normal equations only (the search is ~95 % of an iteration).
const KEEP_MATCHES_BELOW: f64 = 0.01;

/// Aligns `source` (sensor frame) to `map` starting from `guess`;
/// `moved` and `matches` are scratch.
pub(crate) fn register(
    source: &[Point3<f64>],
    map: &VoxelMap,
    guess: Isometry3<f64>,
    params: &IcpParams,
    moved: &mut Vec<Point3<f64>>,
    matches: &mut Vec<(usize, Surfel)>,
) -> Result<IcpResult, IcpFailure> {
    let max_d2 = params.max_distance * params.max_distance;
    let mut pose = guess;
    moved.clear();
    moved.extend(source.iter().map(|p| pose * p));
    let mut iterations = 0;
    let mut search = true;
    let mut information = TranslationInformation::default();
    let mut degenerate = 0;
    // Geman-McClure, as KISS-ICP weighs it: w = k² / (k + r²)².
    let weight = |r2: f64| {
        let denom = params.kernel + r2;
        params.kernel * params.kernel / (denom * denom)
    };
    while iterations < params.max_iterations {
        iterations += 1;
        if search {
            matches.clear();
            for (i, p) in moved.iter().enumerate() {
                if let Some((q, d2)) = map.nearest(p, params.wide) {
                    if d2 <= max_d2 {
                        matches.push((i, q));
                    }
                }
            }
            if matches.len() < params.min_matches {
                return Err(IcpFailure::TooFewMatches {
                    matched: matches.len(),
                });
            }
        }
        // The update is a rotation about the sensor's current position
        // and a shift of it: the shift is then the sensor's own motion,
        // which the degeneracy test below is about (about the map's
        // origin, hundreds of metres away, every rotation is a shift too).
        let centre = pose.translation.vector;
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        // The point-to-plane part alone, for the degeneracy test: a match
        // without a normal constrains every direction, but on the ground
        // those are mostly the rings that move with the sensor, the very
        // pull towards standing still the test is there to catch.
        let mut planes = Matrix6::<f64>::zeros();
        for (i, q) in matches.iter() {
            let p = &moved[*i];
            let r = p - q.p;
            let arm = p.coords - centre;
            if q.n == Vector3::zeros() {
                // J = [I | −[p − c]×] for a left-multiplied update (δt, δθ)
                // about the centre c.
                let w = weight(r.norm_squared());
                let px = skew(&arm);
                let mut j = nalgebra::Matrix3x6::<f64>::zeros();
                j.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&Matrix3::identity());
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-px));
                jtj += j.transpose() * j * w;
                jtr += j.transpose() * r * w;
            } else {
                // r = n·(p − q); J = [n, (p − c) × n].
                let rn = q.n.dot(&r);
                let w = weight(rn * rn);
                let pn = arm.cross(&q.n);
                let j = Vector6::new(q.n.x, q.n.y, q.n.z, pn.x, pn.y, pn.z);
                let h = j * j.transpose() * w;
                jtj += h;
                planes += h;
                jtr += j * (rn * w);
            }
        }
        information = TranslationInformation::of(&planes).unwrap_or_default();
        // Holding the update at zero along the weak directions: a stiff
        // penalty on the step's component along each (the constrained
        // solution of Zhang et al. as its weight grows), which keeps the
        // coupling to the rotation right.
        degenerate = 0;
        let stiff = 1e6 * (jtj[(0, 0)] + jtj[(1, 1)] + jtj[(2, 2)]).max(1e-9);
        for (share, d) in information.shares.iter().zip(&information.directions) {
            if *share < params.degenerate_share {
                degenerate += 1;
                let mut top = jtj.fixed_view_mut::<3, 3>(0, 0);
                top += d * d.transpose() * stiff;
            }
        }
        let Some(chol) = jtj.cholesky() else {
            return Err(IcpFailure::Degenerate);
        };
        let dx = -chol.solve(&jtr);
        let about = Translation3::from(centre);
        let step = about
            * Twist {
                linear_mps: Vector3::new(dx[0], dx[1], dx[2]),
                angular_radps: Vector3::new(dx[3], dx[4], dx[5]),
            }
            .displacement(1.0)
            * about.inverse();
        for p in moved.iter_mut() {
            *p = step * *p;
        }
        pose = step * pose;
        let size = dx.norm();
        if size < params.convergence {
            break;
        }
        search = size >= KEEP_MATCHES_BELOW;
    }
    Ok(IcpResult {
        pose,
        iterations,
        matched: matches.len(),
        information,
        degenerate,
    })
}

/// Registration without a prediction (the map's second scan), for a scan
/// that may be several voxels off: the plain registration from `guess`,
/// then again from `guess` shifted by whole steps of `step_m` up to
/// `reach_m` either way along the sensor's forward axis and along the
/// weakest direction of the first result (when that is mostly level),
/// keeping the result whose scan
/// fits the map best (truncated least squares, [`misfit`]).
///
/// Why: from a guess two voxels off, the nearest map points of the
/// objects' faces are other surfaces, so nothing pulls the pose along a
/// street; the walls and the floor fit at any shift along it. One of the
/// shifted starts is within a voxel of the truth, where the faces match.
#[allow(clippy::too_many_arguments)]
pub(crate) fn register_searching(
    source: &[Point3<f64>],
    map: &VoxelMap,
    guess: Isometry3<f64>,
    params: &IcpParams,
    reach_m: f64,
    step_m: f64,
    moved: &mut Vec<Point3<f64>>,
    matches: &mut Vec<(usize, Surfel)>,
) -> Result<IcpResult, IcpFailure> {
    let first = register(source, map, guess, params, moved, matches);
    // A vehicle moves in the sensor's horizontal plane: searching along
    // its vertical would only offer the fit a wrong tilt to settle in.
    let (forward, up) = (guess.rotation * Vector3::x(), guess.rotation * Vector3::z());
    let mut axes = vec![forward];
    if let Ok(r) = &first {
        let weak = r.information.directions[0];
        let level = weak - up * weak.dot(&up);
        if level.norm() > 0.7 && level.normalize().dot(&forward).abs() < 0.9 {
            axes.push(level.normalize());
        }
    }
    let tau = step_m * 0.3;
    let mut best = first.map(|r| (misfit(source, map, &r.pose, tau), r));
    let steps = (reach_m / step_m).round().max(0.0) as i32;
    for axis in &axes {
        for k in (-steps..=steps).filter(|&k| k != 0) {
            let start = Translation3::from(axis * (f64::from(k) * step_m)) * guess;
            let Ok(r) = register(source, map, start, params, moved, matches) else {
                continue;
            };
            let m = misfit(source, map, &r.pose, tau);
            if best.as_ref().map_or(true, |(b, _)| m < *b) {
                best = Ok((m, r));
            }
        }
    }
    best.map(|(_, r)| r)
}

/// The mean of min(r², τ²) over the scan's points at `pose` that have a
/// map point within reach, r the distance to it along its normal where it
/// has one (the point's distance otherwise).
///
/// Only over the points with a neighbour: the map is one scan here, and a
/// 16-beam sensor samples the ground in rings metres apart that move with
/// it; at the true shift many of the new scan's ground points fall
/// between the map's rings, out of reach, while at no shift they lie on
/// them. Counting those as misfits (or counting matches) favours standing
/// still; the fit of the points that do meet the map does not.
fn misfit(source: &[Point3<f64>], map: &VoxelMap, pose: &Isometry3<f64>, tau: f64) -> f64 {
    let t2 = tau * tau;
    let (mut sum, mut found) = (0.0, 0usize);
    for p in source {
        let p = pose * p;
        if let Some((q, d2)) = map.nearest(&p, true) {
            let r2 = if q.n == Vector3::zeros() {
                d2
            } else {
                let rn = q.n.dot(&(p - q.p));
                rn * rn
            };
            sum += r2.min(t2);
            found += 1;
        }
    }
    if found == 0 {
        f64::INFINITY
    } else {
        sum / found as f64
    }
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}
