//! Corner detection on `fixtures/calib_hard/`: rendered chessboards with
//! known corners, composited into real photographs (trays, hands, shadows,
//! tilt, blur, distortion, JPEG), and four negatives that are no chessboard
//! of the requested size.
//!
//! Asserted against the known corners and against OpenCV on the same
//! images: a detection rate at least OpenCV's and a median corner error no
//! worse than `findChessboardCorners` + `cornerSubPix` (11×11). OpenCV's
//! figures are committed (`opencv.json`, written by `generate.py`), so that
//! part always runs; OpenCV is also run live through `HYDRAVIEW_PYTHON`
//! when that interpreter has cv2, and prints `SKIPPED:` when it has not.
//! `HYDRAVIEW_CALIB_HARD_DIR` points the test at a freshly rendered set
//! (`generate.py OUT --seed N`) instead of the committed one.

mod python_common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use hydraview::calib::board::GrayImage;
use hydraview::calib::corners::{find_corners, DetectOptions};
use hydraview::calib::BoardSpec;
use serde_json::Value;

/// The committed set, or another one that `generate.py OUT --seed N`
/// rendered, named by `HYDRAVIEW_CALIB_HARD_DIR`.
fn dir() -> PathBuf {
    std::env::var_os("HYDRAVIEW_CALIB_HARD_DIR").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/calib_hard"),
        PathBuf::from,
    )
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn read_jpeg(path: &Path) -> GrayImage {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h) = camera::decode::mjpeg_dimensions(&bytes).expect("JPEG header");
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    camera::decode::decode_mjpeg_into(&bytes, &mut rgb).expect("JPEG decode");
    GrayImage::from_rgb(w, h, &rgb)
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .expect("corner list")
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

/// Board corner `(c, r)` of a `w × h` board → the corner it is labelled as.
type Relabel = fn(usize, usize, usize, usize) -> (usize, usize);

/// Per-corner errors of `found` against `truth` (both cols×rows, row by
/// row), under the board relabelling that fits best: a detector may
/// number a symmetric board from any of its corners.
fn corner_errors(found: &[[f64; 2]], truth: &[[f64; 2]], cols: usize, rows: usize) -> Vec<f64> {
    let maps: [Relabel; 4] = [
        |c, r, _, _| (c, r),
        |c, r, w, h| (w - 1 - c, h - 1 - r),
        |c, r, w, _| (w - 1 - c, r),
        |c, r, _, h| (c, h - 1 - r),
    ];
    let mut best: Option<Vec<f64>> = None;
    for map in maps {
        let errs: Vec<f64> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (c, r)))
            .map(|(c, r)| {
                let (tc, tr) = map(c, r, cols, rows);
                let f = found[r * cols + c];
                let t = truth[tr * cols + tc];
                (f[0] - t[0]).hypot(f[1] - t[1])
            })
            .collect();
        let sum: f64 = errs.iter().sum();
        if best.as_ref().is_none_or(|b| sum < b.iter().sum()) {
            best = Some(errs);
        }
    }
    best.unwrap_or_default()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Detection rate and pooled median corner error of one detector at one
/// resolution.
#[derive(Debug, Default)]
struct Figures {
    views: usize,
    found: usize,
    errors: Vec<f64>,
}

impl Figures {
    fn median(&mut self) -> f64 {
        median(&mut self.errors)
    }
}

struct Truth {
    board: BoardSpec,
    images: Vec<Value>,
}

fn truth() -> Truth {
    let t = read_json(&dir().join("truth.json"));
    let board = BoardSpec {
        cols: t["board"][0].as_u64().unwrap() as usize,
        rows: t["board"][1].as_u64().unwrap() as usize,
        square_m: 0.025,
    };
    Truth {
        board,
        images: t["images"].as_array().unwrap().clone(),
    }
}

/// Figures per resolution ("640x480", "1280x720") of a detector given as
/// file name → corners (None: not found).
fn score(truth: &Truth, detect: &dyn Fn(&str) -> Option<Vec<[f64; 2]>>) -> Vec<(String, Figures)> {
    let mut out: Vec<(String, Figures)> = Vec::new();
    for img in &truth.images {
        if img["kind"] != "board" {
            continue;
        }
        let res = format!("{}x{}", img["width"], img["height"]);
        let file = img["file"].as_str().unwrap();
        if !out.iter().any(|(r, _)| *r == res) {
            out.push((res.clone(), Figures::default()));
        }
        let fig = &mut out.iter_mut().find(|(r, _)| *r == res).unwrap().1;
        fig.views += 1;
        if let Some(found) = detect(file) {
            fig.found += 1;
            let t = points(&img["corners"]);
            fig.errors.extend(corner_errors(
                &found,
                &t,
                truth.board.cols,
                truth.board.rows,
            ));
        }
    }
    out
}

fn opencv_lookup(doc: &Value) -> impl Fn(&str) -> Option<Vec<[f64; 2]>> + '_ {
    move |file: &str| {
        let e = doc["images"]
            .as_array()?
            .iter()
            .find(|e| e["file"] == file)?;
        (e["found"] == true).then(|| points(&e["corners"]))
    }
}

/// Ours against OpenCV's figures, per resolution: rate at least OpenCV's,
/// median error no worse.
fn compare(ours: &mut [(String, Figures)], cv: &mut [(String, Figures)], whose: &str) {
    for ((res, o), (_, c)) in ours.iter_mut().zip(cv.iter_mut()) {
        let (om, cm) = (o.median(), c.median());
        println!(
            "{res}: HydraView {}/{} views, median corner error {om:.4} px; \
             OpenCV ({whose}) {}/{} views, median {cm:.4} px",
            o.found, o.views, c.found, c.views
        );
        assert!(
            o.found >= c.found,
            "{res}: HydraView found {} boards, OpenCV {}",
            o.found,
            c.found
        );
        assert!(
            om <= cm,
            "{res}: median corner error {om:.4} px, OpenCV's {cm:.4} px"
        );
    }
}

#[test]
fn hard_views_are_found_as_often_and_as_precisely_as_by_opencv() {
    let truth = truth();
    let board = truth.board;
    let opts = DetectOptions::default();
    let mut ours_map = std::collections::HashMap::new();
    let mut times: Vec<(String, f64)> = Vec::new();
    for img in &truth.images {
        let file = img["file"].as_str().unwrap().to_owned();
        let gray = read_jpeg(&dir().join(&file));
        let t0 = Instant::now();
        let result = find_corners(&gray, &board, &opts);
        times.push((
            format!("{}x{}", gray.width, gray.height),
            t0.elapsed().as_secs_f64(),
        ));
        match &result {
            Ok(_) => println!("{file}: found"),
            Err(e) => println!("{file}: {e}"),
        }
        if img["kind"] != "board" {
            assert!(
                result.is_err(),
                "{file} ({}) is no {}×{} chessboard but was accepted",
                img["kind"],
                board.cols,
                board.rows
            );
        }
        ours_map.insert(file, result.ok());
    }
    for res in ["640x480", "1280x720"] {
        let t: Vec<f64> = times
            .iter()
            .filter(|(r, _)| r == res)
            .map(|(_, t)| *t)
            .collect();
        println!(
            "{res}: detection {:.1} ms per image (this build's profile)",
            1e3 * t.iter().sum::<f64>() / t.len().max(1) as f64
        );
    }
    let ours_fn = |f: &str| ours_map.get(f).cloned().flatten();
    let mut ours = score(&truth, &ours_fn);
    // Against the known corners, absolutely: nearly every view, and well
    // under a tenth of a pixel typical error.
    for (res, fig) in ours.iter_mut() {
        let m = fig.median();
        assert!(
            fig.found * 10 >= fig.views * 9,
            "{res}: only {}/{} views found",
            fig.found,
            fig.views
        );
        assert!(m < 0.1, "{res}: median corner error {m:.4} px");
        let worst = fig.errors.iter().copied().fold(0.0, f64::max);
        assert!(worst < 1.0, "{res}: worst corner error {worst:.3} px");
    }
    // Against OpenCV's committed figures.
    let committed = read_json(&dir().join("opencv.json"));
    let mut cv = score(&truth, &opencv_lookup(&committed));
    compare(
        &mut ours,
        &mut cv,
        committed["opencv"].as_str().unwrap_or("committed"),
    );
    // And against OpenCV run now, where it is installed.
    // (The committed opencv.json figures were checked above either way.)
    let Some(py) = python_common::python_with("cv2, numpy", "opencv-python-headless numpy") else {
        return;
    };
    let out = Command::new(&py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/calib_hard/generate.py"))
        .arg("opencv")
        .arg(dir())
        .arg(format!("{}x{}", board.cols, board.rows))
        .output()
        .expect("run generate.py opencv");
    assert!(
        out.status.success(),
        "generate.py opencv failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let live: Value = serde_json::from_slice(&out.stdout).expect("OpenCV JSON");
    let mut cv = score(&truth, &opencv_lookup(&live));
    let mut ours = score(&truth, &ours_fn);
    compare(
        &mut ours,
        &mut cv,
        &format!("{} live", live["opencv"].as_str().unwrap_or("?")),
    );
}
