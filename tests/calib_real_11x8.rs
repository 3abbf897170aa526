//! Regression floor on real photographs: the 13 clean 1920×1080 views of
//! an 11×8 board in `../shared/data/calibration/real_11x8/`, where OpenCV
//! 5.1 (findChessboardCorners + cornerSubPix 11×11 + calibrateCamera)
//! finds 13 of 13 views, fx 2361.29, fy 2361.01, RMS 0.064 px (see
//! `../shared/data/README.md`). HydraView must find every view and land
//! within 0.3 % of OpenCV's focal lengths.

use std::path::Path;

use hydraview::calib::board::GrayImage;
use hydraview::calib::corners::{find_corners, DetectOptions};
use hydraview::calib::{calibrate_intrinsics, BoardSpec};

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/calibration/real_11x8"
);

fn read_jpeg(path: &Path) -> GrayImage {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h) = camera::decode::mjpeg_dimensions(&bytes).expect("JPEG header");
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    camera::decode::decode_mjpeg_into(&bytes, &mut rgb).expect("JPEG decode");
    GrayImage::from_rgb(w, h, &rgb)
}

#[test]
fn real_11x8_views_all_found_and_focal_length_matches_opencv() {
    let mut files: Vec<_> = std::fs::read_dir(DIR)
        .unwrap_or_else(|e| {
            panic!(
                "reference photos missing: cannot list {DIR}: {e} (see ../shared/data/README.md)"
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 13, "expected 13 photos in {DIR}");
    let board = BoardSpec {
        cols: 11,
        rows: 8,
        square_m: 0.02,
    };
    let mut views = Vec::new();
    for f in &files {
        let img = read_jpeg(f);
        let c = find_corners(&img, &board, &DetectOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        views.push(c);
    }
    let cal = calibrate_intrinsics(&board, &views).expect("calibrates");
    let l = &cal.lens;
    println!(
        "real_11x8: {} views, fx {:.2} fy {:.2} cx {:.2} cy {:.2} RMS {:.4} px (OpenCV: fx 2361.29 fy 2361.01 RMS 0.064)",
        views.len(),
        l.fx,
        l.fy,
        l.cx,
        l.cy,
        cal.rms_px
    );
    for (got, want, name) in [(l.fx, 2361.29, "fx"), (l.fy, 2361.01, "fy")] {
        assert!(
            (got - want).abs() <= 0.003 * want,
            "{name} {got:.2} is more than 0.3 % from OpenCV's {want}"
        );
    }
    assert!(cal.rms_px < 0.1, "RMS {:.4} px", cal.rms_px);
}
