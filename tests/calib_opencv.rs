//! Intrinsic calibration against `cv2.calibrateCamera` on the reference
//! observations in `../shared/data/projection/opencv_reference.json`.

use hydraview::calib::{calibrate_intrinsics, calibrate_intrinsics_with, lm, BoardSpec};

const REFERENCE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/projection/opencv_reference.json"
);

fn load() -> serde_json::Value {
    let text = std::fs::read_to_string(REFERENCE).unwrap_or_else(|e| {
        panic!(
            "reference data missing: cannot read {REFERENCE}: {e} (see ../shared/data/README.md)"
        )
    });
    serde_json::from_str(&text).expect("reference JSON parses")
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().expect("number")
}

fn k4(k: &serde_json::Value) -> [f64; 4] {
    [f(&k[0][0]), f(&k[1][1]), f(&k[0][2]), f(&k[1][2])]
}

fn d5(d: &serde_json::Value) -> [f64; 5] {
    std::array::from_fn(|i| f(&d[i]))
}

/// RMS over a grid of normalized image points of the difference between
/// two distortion maps, in pixels at focal length `f`: the meaningful
/// distance between distortion vectors, since k2 and k3 trade off against
/// each other inside the field of view.
fn distortion_map_rms(a: [f64; 5], b: [f64; 5], f: f64, half_w: f64, half_h: f64) -> f64 {
    let distort = |d: [f64; 5], x: f64, y: f64| {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
        (
            x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
            y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y,
        )
    };
    let mut sum = 0.0;
    let mut n = 0.0;
    for i in 0..=20 {
        for j in 0..=20 {
            let x = (i as f64 / 10.0 - 1.0) * half_w / f;
            let y = (j as f64 / 10.0 - 1.0) * half_h / f;
            let (ax, ay) = distort(a, x, y);
            let (bx, by) = distort(b, x, y);
            sum += ((ax - bx) * f).powi(2) + ((ay - by) * f).powi(2);
            n += 1.0;
        }
    }
    (sum / n).sqrt()
}

#[test]
fn at_least_as_close_to_the_truth_as_opencv() {
    let json = load();
    let c = &json["checkerboard_calibration"];
    let size = &c["board_inner_corners"];
    let board = BoardSpec {
        cols: size[0].as_u64().expect("cols") as usize,
        rows: size[1].as_u64().expect("rows") as usize,
        square_m: f(&c["square_m"]),
    };
    // The file's object points are f32-rounded multiples of the square;
    // use them as given so both solvers see the same problem.
    let object: Vec<[f64; 3]> = c["object_points"]
        .as_array()
        .expect("object_points")
        .iter()
        .map(|p| [f(&p[0]), f(&p[1]), f(&p[2])])
        .collect();
    let ours_object = board.object_points();
    assert_eq!(object.len(), ours_object.len());
    for (a, b) in object.iter().zip(&ours_object) {
        assert!((a[0] - b[0]).abs() < 1e-7 && (a[1] - b[1]).abs() < 1e-7);
    }
    let views: Vec<Vec<[f64; 2]>> = c["views"]
        .as_array()
        .expect("views")
        .iter()
        .map(|v| {
            v["image_points"]
                .as_array()
                .expect("image_points")
                .iter()
                .map(|p| [f(&p[0]), f(&p[1])])
                .collect()
        })
        .collect();
    let truth_k = k4(&c["true_K"]);
    let truth_d = d5(&c["true_dist"]);
    let cv = &c["opencv_calibrateCamera"];
    let cv_k = k4(&cv["K"]);
    let cv_d = d5(&cv["dist_k1_k2_p1_p2_k3"]);
    let cv_rms = f(&cv["rms_px"]);

    let t0 = std::time::Instant::now();
    let cal = calibrate_intrinsics(&board, &views).expect("calibrates");
    eprintln!(
        "calibrated in {:?}, {} iterations: K {:?} d {:?} rms {:.9} (OpenCV {cv_rms:.9})",
        t0.elapsed(),
        cal.iterations,
        [cal.lens.fx, cal.lens.fy, cal.lens.cx, cal.lens.cy],
        cal.lens.distortion,
        cal.rms_px
    );
    let ours_k = [cal.lens.fx, cal.lens.fy, cal.lens.cx, cal.lens.cy];
    // Ours is the least-squares minimum itself: run on with no stopping
    // rule but the iteration cap, LM moves nothing (asserted below). OpenCV
    // stops (its default criteria: 30 iterations) 3.8e-7 px RMS above that
    // minimum, a few 1e-5 along the flat k2–k3 valley, which by chance puts
    // its distortion map 3.5e-4 px (0.01 %) nearer the truth. Beating that
    // would mean fitting the data worse, so differences under 0.1 % of
    // OpenCV's own error (or 1e-4 px) count as a tie.
    let tie = |theirs: f64| (theirs * 1e-3).max(1e-4);
    assert!(
        cal.rms_px <= cv_rms,
        "our minimum {} is above OpenCV's {cv_rms}",
        cal.rms_px
    );
    for (i, name) in ["fx", "fy", "cx", "cy"].iter().enumerate() {
        let ours = (ours_k[i] - truth_k[i]).abs();
        let theirs = (cv_k[i] - truth_k[i]).abs();
        eprintln!("{name}: ours off by {ours:.5} px, OpenCV by {theirs:.5} px");
        assert!(
            ours <= theirs + tie(theirs),
            "{name}: ours {ours} vs OpenCV {theirs}"
        );
    }
    let (hw, hh) = (
        truth_k[2].max(640.0 - truth_k[2]),
        truth_k[3].max(480.0 - truth_k[3]),
    );
    let ours_d = distortion_map_rms(cal.lens.distortion, truth_d, truth_k[0], hw, hh);
    let theirs_d = distortion_map_rms(cv_d, truth_d, truth_k[0], hw, hh);
    eprintln!("distortion map: ours off by {ours_d:.5} px RMS, OpenCV by {theirs_d:.5} px");
    assert!(
        ours_d <= theirs_d + tie(theirs_d),
        "distortion: ours {ours_d} vs OpenCV {theirs_d}"
    );
    assert!(
        cal.rms_px <= cv_rms * 1.05,
        "RMS {} vs OpenCV {cv_rms}",
        cal.rms_px
    );
    let run_on = calibrate_intrinsics_with(
        &board,
        &views,
        &lm::Options {
            max_iterations: 4 * cal.iterations,
            cost_tolerance: 0.0,
            step_tolerance: 0.0,
        },
    )
    .expect("calibrates");
    let moved = run_on
        .lens
        .params()
        .iter()
        .zip(cal.lens.params())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    assert!(
        moved < 1e-9 && run_on.rms_px >= cal.rms_px - 1e-12,
        "not converged: running on moved the lens by {moved}"
    );
    assert_eq!(cal.view_rms_px.len(), views.len());
    assert!(cal.view_rms_px.iter().all(|r| *r > 0.0 && *r < 0.5));
    // The recovered poses match the generating ones.
    for (pose, v) in cal.poses.iter().zip(c["views"].as_array().expect("views")) {
        let truth = hydraview::calib::Pose::from_rvec_tvec(d3(&v["rvec"]), d3(&v["tvec"]));
        assert!(pose.rotation_error_deg(&truth) < 0.5);
        assert!((pose.translation - truth.translation).norm() < 0.005);
    }
}

fn d3(v: &serde_json::Value) -> [f64; 3] {
    std::array::from_fn(|i| f(&v[i]))
}

#[test]
fn fewer_than_three_views_is_an_error() {
    let board = BoardSpec {
        cols: 8,
        rows: 6,
        square_m: 0.025,
    };
    let view: Vec<[f64; 2]> = board
        .object_points()
        .iter()
        .map(|p| [100.0 + 1000.0 * p[0], 100.0 + 1000.0 * p[1]])
        .collect();
    let err = calibrate_intrinsics(&board, &[view.clone(), view]).unwrap_err();
    assert!(err.to_string().contains("need at least 3"), "{err}");
}
