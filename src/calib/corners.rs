//! Checkerboard corner detection with sub-pixel refinement.
//!
//! 1. Saddle response: on a Gaussian-smoothed image, `Ixy² − Ixx·Iyy`
//!    (minus the Hessian determinant) is large at the X-junction of four
//!    squares and zero along straight edges, whatever their direction.
//! 2. Local maxima above a fraction of the strongest are kept if a circle
//!    around them crosses dark/light exactly four times (an X-junction, not
//!    the L- or T-junctions at the board's outer border).
//! 3. The lattice is grown from a seed by predicting each neighbour from
//!    the last step (which follows perspective) and snapping to the
//!    nearest candidate.
//! 4. Each corner is refined by Förstner's gradient-orthogonality
//!    condition (the method of OpenCV's `cornerSubPix`): every gradient
//!    near the corner is perpendicular to the line from it to the corner.

use std::collections::HashMap;

use super::board::GrayImage;
use super::BoardSpec;

/// Why a board was not found in an image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// Fewer X-junctions than the board has corners.
    #[error("{found} corner candidates, the board needs {needed}")]
    TooFewCandidates {
        /// Candidates found.
        found: usize,
        /// Corners of the board.
        needed: usize,
    },
    /// No lattice of the board's size could be grown from the candidates.
    #[error("no {cols}×{rows} corner grid found (largest grid {got_cols}×{got_rows})")]
    NoGrid {
        /// Wanted columns.
        cols: usize,
        /// Wanted rows.
        rows: usize,
        /// Columns of the largest lattice grown.
        got_cols: usize,
        /// Rows of the largest lattice grown.
        got_rows: usize,
    },
    /// The image is too small to hold a board.
    #[error("image {width}×{height} is too small")]
    TooSmall {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// Tuning of the detector.
#[derive(Clone, Copy, Debug)]
pub struct DetectOptions {
    /// Gaussian σ of the smoothing before the saddle response, pixels.
    pub sigma: f64,
    /// Candidates must reach this fraction of the strongest response.
    pub relative_threshold: f64,
    /// Radius of the four-crossings circle test, pixels.
    pub circle_radius: f64,
}

impl Default for DetectOptions {
    fn default() -> DetectOptions {
        DetectOptions {
            sigma: 1.5,
            relative_threshold: 0.05,
            circle_radius: 3.5,
        }
    }
}

/// A float image for the filters.
struct Plane {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Plane {
    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }

    /// Bilinear sample, clamped at the border.
    fn sample(&self, x: f64, y: f64) -> f64 {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let a = f64::from(self.at(x0, y0)) * (1.0 - fx) + f64::from(self.at(x1, y0)) * fx;
        let b = f64::from(self.at(x0, y1)) * (1.0 - fx) + f64::from(self.at(x1, y1)) * fx;
        a * (1.0 - fy) + b * fy
    }
}

fn blur(src: &Plane, sigma: f64) -> Plane {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let (w, h) = (src.w as isize, src.h as isize);
    let pass = |input: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; input.len()];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (k, weight) in kernel.iter().enumerate() {
                    let o = k as isize - radius;
                    let (sx, sy) = if horizontal {
                        ((x + o).clamp(0, w - 1), y)
                    } else {
                        (x, (y + o).clamp(0, h - 1))
                    };
                    acc += weight * input[(sy * w + sx) as usize];
                }
                out[(y * w + x) as usize] = acc;
            }
        }
        out
    };
    let tmp = pass(&src.v, true);
    Plane {
        w: src.w,
        h: src.h,
        v: pass(&tmp, false),
    }
}

/// Finds the inner corners of `board` in `image`, in
/// [`BoardSpec::object_points`] order: corner 0 is the one nearest the
/// image's top-left, and the board's x (column) axis turned by +90° gives
/// its y (row) axis in image coordinates (the board faces the camera).
pub fn find_corners(
    image: &GrayImage,
    board: &BoardSpec,
    options: &DetectOptions,
) -> Result<Vec<[f64; 2]>, DetectError> {
    let (w, h) = (image.width as usize, image.height as usize);
    if w < 16 || h < 16 || image.data.len() < w * h {
        return Err(DetectError::TooSmall {
            width: image.width,
            height: image.height,
        });
    }
    let raw = Plane {
        w,
        h,
        v: image.data[..w * h].iter().map(|&b| f32::from(b)).collect(),
    };
    let smooth = blur(&raw, options.sigma);
    let candidates = saddle_candidates(&smooth, &raw, options);
    let needed = board.cols * board.rows;
    if candidates.len() < needed {
        return Err(DetectError::TooFewCandidates {
            found: candidates.len(),
            needed,
        });
    }
    let grid = grow_grid(&candidates, board)?;
    // Enough smoothing that an edge spans a few pixels, so the gradient
    // weights locate it to a fraction of a pixel.
    let grad = Gradients::of(&blur(&raw, 1.0));
    let ordered = orient(&grid, board);
    // Refinement window: under half the local corner spacing, so the
    // window never reaches a neighbouring corner.
    let refined = ordered
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let spacing = nearest_spacing(&ordered, board, k);
            let half = (0.35 * spacing).clamp(2.0, 6.0);
            refine(&grad, *p, half)
        })
        .collect();
    Ok(refined)
}

/// Saddle-response maxima that pass the four-crossings test.
fn saddle_candidates(smooth: &Plane, raw: &Plane, options: &DetectOptions) -> Vec<[f64; 2]> {
    let (w, h) = (smooth.w, smooth.h);
    let mut resp = vec![0.0f32; w * h];
    let mut max_r = 0.0f32;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = smooth.at(x, y);
            let ixx = smooth.at(x + 1, y) - 2.0 * c + smooth.at(x - 1, y);
            let iyy = smooth.at(x, y + 1) - 2.0 * c + smooth.at(x, y - 1);
            let ixy = (smooth.at(x + 1, y + 1) - smooth.at(x - 1, y + 1) - smooth.at(x + 1, y - 1)
                + smooth.at(x - 1, y - 1))
                / 4.0;
            let r = ixy * ixy - ixx * iyy;
            resp[y * w + x] = r;
            max_r = max_r.max(r);
        }
    }
    if max_r <= 0.0 {
        return Vec::new();
    }
    let threshold = max_r * options.relative_threshold as f32;
    let nms = 3usize;
    let border = (options.circle_radius.ceil() as usize + 1).max(nms);
    let mut out = Vec::new();
    for y in border..h.saturating_sub(border) {
        for x in border..w.saturating_sub(border) {
            let r = resp[y * w + x];
            if r < threshold {
                continue;
            }
            let mut is_max = true;
            'scan: for yy in y - nms..=y + nms {
                for xx in x - nms..=x + nms {
                    let o = resp[yy * w + xx];
                    // Ties go to the first in scan order.
                    if o > r || (o == r && (yy, xx) < (y, x)) {
                        is_max = false;
                        break 'scan;
                    }
                }
            }
            if !is_max {
                continue;
            }
            // Quadratic peak interpolation for a better start.
            let fit = |a: f32, b: f32, c: f32| {
                let d = a - 2.0 * b + c;
                if d < 0.0 {
                    (0.5 * (a - c) / d).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            };
            let dx = fit(resp[y * w + x - 1], r, resp[y * w + x + 1]);
            let dy = fit(resp[(y - 1) * w + x], r, resp[(y + 1) * w + x]);
            let p = [x as f64 + f64::from(dx), y as f64 + f64::from(dy)];
            if is_x_junction(raw, p, options.circle_radius) {
                out.push(p);
            }
        }
    }
    out
}

/// A circle around an X-junction crosses between dark and light exactly
/// four times, with opposite sectors alike.
fn is_x_junction(img: &Plane, p: [f64; 2], radius: f64) -> bool {
    const N: usize = 32;
    let samples: Vec<f64> = (0..N)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / N as f64;
            img.sample(p[0] + radius * a.cos(), p[1] + radius * a.sin())
        })
        .collect();
    let lo = samples.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = samples.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi - lo < 20.0 {
        return false;
    }
    let mid = 0.5 * (lo + hi);
    let bits: Vec<bool> = samples.iter().map(|s| *s > mid).collect();
    let crossings = (0..N).filter(|&k| bits[k] != bits[(k + 1) % N]).count();
    // Opposite points agree on an X-junction (point symmetry).
    let agree = (0..N / 2).filter(|&k| bits[k] == bits[k + N / 2]).count();
    crossings == 4 && agree >= N / 2 - 4
}

/// The lattice grown from the best seed: `(i, j) → pixel`, normalised so
/// that the smallest `i` and `j` are 0.
fn grow_grid(
    candidates: &[[f64; 2]],
    board: &BoardSpec,
) -> Result<HashMap<(i32, i32), [f64; 2]>, DetectError> {
    let n = candidates.len();
    let centroid = candidates.iter().fold([0.0, 0.0], |a, p| {
        [a[0] + p[0] / n as f64, a[1] + p[1] / n as f64]
    });
    let mut order: Vec<usize> = (0..n).collect();
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    order.sort_by(|&a, &b| d2(candidates[a], centroid).total_cmp(&d2(candidates[b], centroid)));
    let mut best: (usize, usize) = (0, 0);
    for &seed in order.iter().take(8) {
        let Some(grid) = grow_from(candidates, seed) else {
            continue;
        };
        let (ci, cj) = extent(&grid);
        let fits = grid.len() == ci * cj
            && ((ci, cj) == (board.cols, board.rows) || (ci, cj) == (board.rows, board.cols));
        if fits {
            return Ok(grid);
        }
        if ci * cj > best.0 * best.1 {
            best = (ci, cj);
        }
    }
    Err(DetectError::NoGrid {
        cols: board.cols,
        rows: board.rows,
        got_cols: best.0,
        got_rows: best.1,
    })
}

fn extent(grid: &HashMap<(i32, i32), [f64; 2]>) -> (usize, usize) {
    let (mut i0, mut i1, mut j0, mut j1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for &(i, j) in grid.keys() {
        i0 = i0.min(i);
        i1 = i1.max(i);
        j0 = j0.min(j);
        j1 = j1.max(j);
    }
    if grid.is_empty() {
        return (0, 0);
    }
    ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize)
}

fn grow_from(candidates: &[[f64; 2]], seed: usize) -> Option<HashMap<(i32, i32), [f64; 2]>> {
    let s = candidates[seed];
    let mut near: Vec<(f64, [f64; 2])> = candidates
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != seed)
        .map(|(_, p)| {
            let v = [p[0] - s[0], p[1] - s[1]];
            (v[0].hypot(v[1]), v)
        })
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (d1, e1) = *near.first()?;
    // The second axis: the nearest neighbour well away from ±e1.
    let e2 = near.iter().skip(1).take(8).find_map(|&(d, v)| {
        let cos = (v[0] * e1[0] + v[1] * e1[1]) / (d * d1);
        (cos.abs() < 0.5 && d < 2.0 * d1).then_some(v)
    })?;
    let mut grid: HashMap<(i32, i32), [f64; 2]> = HashMap::new();
    let mut steps: HashMap<(i32, i32), ([f64; 2], [f64; 2])> = HashMap::new();
    let mut used = vec![false; candidates.len()];
    used[seed] = true;
    grid.insert((0, 0), s);
    steps.insert((0, 0), (e1, e2));
    let mut queue = std::collections::VecDeque::from([(0i32, 0i32)]);
    while let Some((i, j)) = queue.pop_front() {
        let p = grid[&(i, j)];
        let (a, b) = steps[&(i, j)];
        for (di, dj, step) in [
            (1, 0, a),
            (-1, 0, [-a[0], -a[1]]),
            (0, 1, b),
            (0, -1, [-b[0], -b[1]]),
        ] {
            let key = (i + di, j + dj);
            if grid.contains_key(&key) {
                continue;
            }
            let predicted = [p[0] + step[0], p[1] + step[1]];
            let tol = 0.3 * step[0].hypot(step[1]);
            let hit = candidates
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, q)| (k, (q[0] - predicted[0]).hypot(q[1] - predicted[1])))
                .filter(|(_, d)| *d < tol)
                .min_by(|x, y| x.1.total_cmp(&y.1));
            if let Some((k, _)) = hit {
                let q = candidates[k];
                used[k] = true;
                grid.insert(key, q);
                let d = [q[0] - p[0], q[1] - p[1]];
                let new_steps = if di != 0 {
                    ([d[0] * di as f64, d[1] * di as f64], b)
                } else {
                    (a, [d[0] * dj as f64, d[1] * dj as f64])
                };
                steps.insert(key, new_steps);
                queue.push_back(key);
            }
        }
    }
    let i0 = grid.keys().map(|k| k.0).min()?;
    let j0 = grid.keys().map(|k| k.1).min()?;
    Some(
        grid.into_iter()
            .map(|((i, j), p)| ((i - i0, j - j0), p))
            .collect(),
    )
}

/// A map from board (column, row) to lattice (i, j).
type Labelling = Box<dyn Fn(i32, i32) -> (i32, i32)>;

/// Maps the lattice onto the board's (column, row) order.
fn orient(grid: &HashMap<(i32, i32), [f64; 2]>, board: &BoardSpec) -> Vec<[f64; 2]> {
    let (ni, nj) = extent(grid);
    let (cols, rows) = (board.cols as i32, board.rows as i32);
    // Candidate labellings: (c, r) → (i, j).
    let mut options: Vec<Labelling> = Vec::new();
    let (ni, nj) = (ni as i32, nj as i32);
    if ni == cols && nj == rows {
        options.push(Box::new(|c, r| (c, r)));
        options.push(Box::new(move |c, r| (cols - 1 - c, rows - 1 - r)));
        options.push(Box::new(move |c, r| (cols - 1 - c, r)));
        options.push(Box::new(move |c, r| (c, rows - 1 - r)));
    }
    if ni == rows && nj == cols {
        options.push(Box::new(|c, r| (r, c)));
        options.push(Box::new(move |c, r| (rows - 1 - r, cols - 1 - c)));
        options.push(Box::new(move |c, r| (rows - 1 - r, c)));
        options.push(Box::new(move |c, r| (r, cols - 1 - c)));
    }
    let mut best: Option<(f64, Vec<[f64; 2]>)> = None;
    for map in &options {
        let mut pts = Vec::with_capacity(board.cols * board.rows);
        for r in 0..rows {
            for c in 0..cols {
                match grid.get(&map(c, r)) {
                    Some(p) => pts.push(*p),
                    None => break,
                }
            }
        }
        if pts.len() != board.cols * board.rows {
            continue;
        }
        let at = |c: usize, r: usize| pts[r * board.cols + c];
        let o = at(0, 0);
        let dc = [at(1, 0)[0] - o[0], at(1, 0)[1] - o[1]];
        let dr = [at(0, 1)[0] - o[0], at(0, 1)[1] - o[1]];
        // Board x × y points away from the camera: clockwise on screen.
        if dc[0] * dr[1] - dc[1] * dr[0] <= 0.0 {
            continue;
        }
        let score = o[0] + o[1];
        if best.as_ref().is_none_or(|(s, _)| score < *s) {
            best = Some((score, pts));
        }
    }
    best.map(|(_, p)| p).unwrap_or_default()
}

fn nearest_spacing(pts: &[[f64; 2]], board: &BoardSpec, k: usize) -> f64 {
    let (c, r) = (k % board.cols, k / board.cols);
    let mut best = f64::INFINITY;
    for (dc, dr) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
        let (cc, rr) = (c as i64 + dc, r as i64 + dr);
        if cc < 0 || rr < 0 || cc >= board.cols as i64 || rr >= board.rows as i64 {
            continue;
        }
        let q = pts[rr as usize * board.cols + cc as usize];
        best = best.min((q[0] - pts[k][0]).hypot(q[1] - pts[k][1]));
    }
    best
}

/// Förstner / `cornerSubPix` refinement: the corner `q` minimises
/// `Σ wᵢ (gᵢ·(pᵢ − q))²` over the pixels `pᵢ` near it, with gradients `gᵢ`
/// at whole pixels and a Gaussian weight centred on the current estimate
/// (so the solution moves smoothly with it; interpolating the image
/// instead locks estimates onto half pixels).
fn refine(grad: &Gradients, start: [f64; 2], half: f64) -> [f64; 2] {
    let mut q = start;
    let sigma = half * 0.6;
    let reach = half.ceil() as i64;
    for _ in 0..50 {
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (qx, qy) = (q[0].round() as i64, q[1].round() as i64);
        for y in qy - reach..=qy + reach {
            for x in qx - reach..=qx + reach {
                if x < 1 || y < 1 || x >= grad.w as i64 - 1 || y >= grad.h as i64 - 1 {
                    continue;
                }
                let (ox, oy) = (x as f64 - q[0], y as f64 - q[1]);
                if ox.abs() > half || oy.abs() > half {
                    continue;
                }
                let k = y as usize * grad.w + x as usize;
                let (gx, gy) = (f64::from(grad.gx[k]), f64::from(grad.gy[k]));
                let wgt = (-(ox * ox + oy * oy) / (2.0 * sigma * sigma)).exp();
                let (gxx, gxy, gyy) = (gx * gx * wgt, gx * gy * wgt, gy * gy * wgt);
                let (px, py) = (x as f64, y as f64);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * px + gxy * py;
                by += gxy * px + gyy * py;
            }
        }
        let det = a * c - b * b;
        if det.is_nan() || det.abs() <= 1e-9 {
            break;
        }
        let nx = (c * bx - b * by) / det;
        let ny = (a * by - b * bx) / det;
        // A jump past the window means the fit lost the corner: keep the
        // last estimate.
        if (nx - start[0]).hypot(ny - start[1]) > half {
            break;
        }
        let moved = (nx - q[0]).hypot(ny - q[1]);
        q = [nx, ny];
        if moved < 1e-5 {
            break;
        }
    }
    q
}

/// Central-difference gradients of a smoothed image.
struct Gradients {
    w: usize,
    h: usize,
    gx: Vec<f32>,
    gy: Vec<f32>,
}

impl Gradients {
    fn of(img: &Plane) -> Gradients {
        let (w, h) = (img.w, img.h);
        let mut gx = vec![0.0f32; w * h];
        let mut gy = vec![0.0f32; w * h];
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                gx[y * w + x] = 0.5 * (img.at(x + 1, y) - img.at(x - 1, y));
                gy[y * w + x] = 0.5 * (img.at(x, y + 1) - img.at(x, y - 1));
            }
        }
        Gradients { w, h, gx, gy }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::board::{render, true_corners, RenderStyle};
    use crate::calib::lens::Lens;
    use crate::calib::Pose;

    #[test]
    fn tilted_distorted_board_corners_to_a_tenth_of_a_pixel() {
        let board = BoardSpec {
            cols: 5,
            rows: 4,
            square_m: 0.02,
        };
        let lens = Lens {
            fx: 400.0,
            fy: 400.0,
            cx: 79.3,
            cy: 60.6,
            distortion: [-0.18, 0.06, 0.001, -0.0008, 0.0],
        };
        let pose = Pose::from_rvec_tvec([0.1, -0.15, 0.2], [-0.04, -0.03, 0.5]);
        let img = render(&board, &lens, 160, 120, &pose, &RenderStyle::default());
        let found = find_corners(&img, &board, &DetectOptions::default()).unwrap();
        let truth = true_corners(&board, &lens, &pose);
        let mut worst: f64 = 0.0;
        for (f, t) in found.iter().zip(&truth) {
            let t = t.unwrap();
            worst = worst.max((f[0] - t[0]).hypot(f[1] - t[1]));
        }
        assert!(worst < 0.1, "worst corner {worst} px");
    }
}
