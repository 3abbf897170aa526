//! Corner detection and intrinsic calibration on rendered checkerboards
//! with known K, distortion and poses.

use hydraview::calib::board::{render, true_corners, RenderStyle};
use hydraview::calib::corners::{find_corners, DetectOptions};
use hydraview::calib::lens::Lens;
use hydraview::calib::{calibrate_intrinsics, BoardSpec, Pose};
use nalgebra::{Rotation3, Vector3};

const W: u32 = 320;
const H: u32 = 240;

fn board() -> BoardSpec {
    BoardSpec {
        cols: 8,
        rows: 6,
        square_m: 0.025,
    }
}

fn truth() -> Lens {
    Lens {
        fx: 300.0,
        fy: 302.0,
        cx: 161.3,
        cy: 118.7,
        distortion: [-0.18, 0.06, 0.001, -0.0008, 0.0],
    }
}

/// The board centred `z` metres ahead after turning by `rvec`, shifted by
/// `shift` (metres, camera frame).
fn pose(rvec: [f64; 3], z: f64, shift: [f64; 2]) -> Pose {
    let b = board();
    let centre = Vector3::new(
        (b.cols - 1) as f64 * b.square_m / 2.0,
        (b.rows - 1) as f64 * b.square_m / 2.0,
        0.0,
    );
    let r = Rotation3::new(Vector3::from(rvec));
    Pose {
        rotation: r,
        translation: Vector3::new(shift[0], shift[1], z) - r * centre,
    }
}

fn views() -> Vec<Pose> {
    vec![
        pose([0.0, 0.0, 0.05], 0.45, [0.0, 0.0]),
        pose([0.5, 0.0, 0.0], 0.45, [0.02, 0.01]),
        pose([0.0, 0.5, 0.1], 0.45, [-0.02, 0.0]),
        pose([-0.4, 0.3, -0.1], 0.5, [0.03, -0.02]),
        pose([0.3, -0.45, 0.2], 0.5, [-0.03, 0.02]),
        pose([-0.3, -0.35, 1.5], 0.42, [0.0, 0.01]),
        // Towards the image corners, where distortion is strongest.
        pose([0.25, 0.25, 0.0], 0.4, [-0.075, -0.05]),
        pose([-0.25, 0.25, 0.1], 0.4, [-0.075, 0.05]),
        pose([0.25, -0.25, -0.1], 0.4, [0.075, -0.05]),
        pose([-0.25, -0.25, 0.0], 0.4, [0.075, 0.05]),
    ]
}

fn fully_visible(corners: &[Option<[f64; 2]>], margin: f64) -> bool {
    fully_visible_in(corners, margin, W, H)
}

fn fully_visible_in(corners: &[Option<[f64; 2]>], margin: f64, w: u32, h: u32) -> bool {
    corners.iter().all(|c| {
        c.is_some_and(|p| {
            p[0] > margin && p[1] > margin && p[0] < w as f64 - margin && p[1] < h as f64 - margin
        })
    })
}

/// Worst corner distance, pixels, under whichever of the two labellings of
/// a 180°-symmetric board matches.
fn worst_corner_px(found: &[[f64; 2]], truth_px: &[Option<[f64; 2]>]) -> f64 {
    let worst = |it: &mut dyn Iterator<Item = &Option<[f64; 2]>>| {
        found
            .iter()
            .zip(it)
            .map(|(f, t)| t.map_or(f64::INFINITY, |t| (f[0] - t[0]).hypot(f[1] - t[1])))
            .fold(0.0, f64::max)
    };
    worst(&mut truth_px.iter()).min(worst(&mut truth_px.iter().rev()))
}

#[test]
fn finds_every_fully_visible_board_and_recovers_k() {
    let b = board();
    let lens = truth();
    let style = RenderStyle {
        noise_sigma: 1.0,
        ..RenderStyle::default()
    };
    let mut detected = Vec::new();
    let mut worst_px: f64 = 0.0;
    let t0 = std::time::Instant::now();
    for (v, p) in views().iter().enumerate() {
        let truth_px = true_corners(&b, &lens, p);
        assert!(
            fully_visible(&truth_px, 8.0),
            "test view {v} must show the whole board"
        );
        let img = render(
            &b,
            &lens,
            W,
            H,
            p,
            &RenderStyle {
                seed: v as u64,
                ..style
            },
        );
        let found = find_corners(&img, &b, &DetectOptions::default())
            .unwrap_or_else(|e| panic!("view {v}: board not found: {e}"));
        assert_eq!(found.len(), b.cols * b.rows);
        // Detection may label the board from either end (180° symmetry of
        // an 8×6 board); compare with whichever labelling matches.
        let direct: f64 = found
            .iter()
            .zip(&truth_px)
            .map(|(f, t)| t.map_or(f64::INFINITY, |t| (f[0] - t[0]).hypot(f[1] - t[1])))
            .fold(0.0, f64::max);
        let flipped: f64 = found
            .iter()
            .zip(truth_px.iter().rev())
            .map(|(f, t)| t.map_or(f64::INFINITY, |t| (f[0] - t[0]).hypot(f[1] - t[1])))
            .fold(0.0, f64::max);
        let err = direct.min(flipped);
        eprintln!("view {v}: worst corner error {err:.3} px");
        assert!(err < 0.15, "view {v}: worst corner {err} px off");
        worst_px = worst_px.max(err);
        detected.push(found);
    }
    eprintln!(
        "rendered + detected {} views in {:?}",
        detected.len(),
        t0.elapsed()
    );
    let cal = calibrate_intrinsics(&b, &detected).expect("calibrates");
    let t = truth();
    eprintln!(
        "fx {:.3} fy {:.3} cx {:.3} cy {:.3} d {:?} rms {:.4} px (worst corner {worst_px:.3})",
        cal.lens.fx, cal.lens.fy, cal.lens.cx, cal.lens.cy, cal.lens.distortion, cal.rms_px
    );
    for (got, want, name) in [
        (cal.lens.fx, t.fx, "fx"),
        (cal.lens.fy, t.fy, "fy"),
        (cal.lens.cx, t.cx, "cx"),
        (cal.lens.cy, t.cy, "cy"),
    ] {
        assert!(
            (got - want).abs() < 0.005 * want,
            "{name} = {got}, truth {want} (more than 0.5 % off)"
        );
    }
    assert!(cal.rms_px < 0.2, "rms {}", cal.rms_px);
}

#[test]
fn partly_visible_or_missing_board_is_rejected_not_misread() {
    let b = board();
    let lens = truth();
    let style = RenderStyle {
        samples: 2,
        ..RenderStyle::default()
    };
    // Shifted so that the right part of the board leaves the image.
    let p = pose([0.0, 0.2, 0.0], 0.45, [0.17, 0.0]);
    assert!(!fully_visible(&true_corners(&b, &lens, &p), 0.0));
    let img = render(&b, &lens, W, H, &p, &style);
    assert!(find_corners(&img, &b, &DetectOptions::default()).is_err());
    // No board at all: the board is behind the camera.
    let behind = pose([0.0, 0.0, 0.0], -0.5, [0.0, 0.0]);
    let img = render(&b, &lens, W, H, &behind, &style);
    assert!(find_corners(&img, &b, &DetectOptions::default()).is_err());
    // A board of another size is not taken for this one.
    let other = BoardSpec {
        cols: 7,
        rows: 6,
        square_m: 0.025,
    };
    let img = render(
        &other,
        &lens,
        W,
        H,
        &pose([0.1, 0.1, 0.0], 0.45, [0.0, 0.0]),
        &style,
    );
    assert!(find_corners(&img, &b, &DetectOptions::default()).is_err());
}

#[test]
fn vga_views_with_large_squares_are_found_and_recover_k() {
    let (w, h) = (640u32, 480u32);
    let b = board();
    let lens = Lens {
        fx: 610.0,
        fy: 606.0,
        cx: 322.4,
        cy: 237.9,
        distortion: [-0.21, 0.09, 0.0008, -0.0011, -0.01],
    };
    // 0.22-0.26 m away: squares of 45-70 px, several times the corner
    // filters' small-image scale.
    let views = [
        pose([0.0, 0.0, 0.05], 0.24, [0.0, 0.0]),
        pose([0.5, 0.0, 0.0], 0.24, [0.01, 0.005]),
        pose([0.0, 0.5, 0.1], 0.24, [-0.01, 0.0]),
        pose([-0.4, 0.3, -0.1], 0.26, [0.02, -0.01]),
        pose([0.3, -0.45, 0.2], 0.26, [-0.02, 0.01]),
        pose([-0.3, -0.35, 1.5], 0.3, [0.0, 0.005]),
        pose([0.25, 0.25, 0.0], 0.25, [-0.02, -0.015]),
        pose([-0.25, 0.25, 0.1], 0.25, [-0.02, 0.015]),
        pose([0.25, -0.25, -0.1], 0.25, [0.02, -0.015]),
        pose([-0.25, -0.25, 0.0], 0.25, [0.02, 0.015]),
    ];
    let mut detected = Vec::new();
    let mut min_square: f64 = f64::INFINITY;
    for (v, p) in views.iter().enumerate() {
        let truth_px = true_corners(&b, &lens, p);
        assert!(
            fully_visible_in(&truth_px, 12.0, w, h),
            "test view {v} must show the whole board"
        );
        let t: Vec<[f64; 2]> = truth_px.iter().flatten().copied().collect();
        let d = |a: usize, b: usize| (t[a][0] - t[b][0]).hypot(t[a][1] - t[b][1]);
        // Tilt shortens one axis only: the longer side is the square's size.
        min_square = min_square.min(d(0, 1).max(d(0, b.cols)));
        let img = render(
            &b,
            &lens,
            w,
            h,
            p,
            &RenderStyle {
                noise_sigma: 1.0,
                seed: 100 + v as u64,
                ..RenderStyle::default()
            },
        );
        let found = find_corners(&img, &b, &DetectOptions::default())
            .unwrap_or_else(|e| panic!("640×480 view {v}: board not found: {e}"));
        let err = worst_corner_px(&found, &truth_px);
        eprintln!("640×480 view {v}: worst corner error {err:.3} px");
        assert!(err < 0.2, "640×480 view {v}: worst corner {err} px off");
        detected.push(found);
    }
    assert!(
        min_square > 45.0,
        "squares of {min_square} px are not large"
    );
    let cal = calibrate_intrinsics(&b, &detected).expect("calibrates");
    eprintln!(
        "640×480: fx {:.3} fy {:.3} cx {:.3} cy {:.3} d {:?} rms {:.4} px",
        cal.lens.fx, cal.lens.fy, cal.lens.cx, cal.lens.cy, cal.lens.distortion, cal.rms_px
    );
    for (got, want, name) in [
        (cal.lens.fx, lens.fx, "fx"),
        (cal.lens.fy, lens.fy, "fy"),
        (cal.lens.cx, lens.cx, "cx"),
        (cal.lens.cy, lens.cy, "cy"),
    ] {
        assert!(
            (got - want).abs() < 0.005 * want,
            "640×480 {name} = {got}, truth {want} (more than 0.5 % off)"
        );
    }
    assert!(cal.rms_px < 0.25, "rms {}", cal.rms_px);
}
