//! Undistortion against OpenCV: the same distorted image rectified by
//! `hydraview::rectify` and by `cv2.initUndistortRectifyMap` + `cv2.remap`
//! (`INTER_LINEAR`) through `tests/rectify_opencv/check.py`; the mean
//! absolute difference over the mask the script states must stay ≤ 0.5
//! grey levels, and K′ must match `cv2.getOptimalNewCameraMatrix(alpha=0)`.

mod python_common;

use std::path::Path;
use std::process::Command;

use hydraview::rectify::{remap_rgb, Rectification};
use hydraview::rig::{Camera, PixelFormat};

const CHECK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/rectify_opencv/check.py");

const W: u32 = 640;
const H: u32 = 480;

fn camera() -> Camera {
    Camera {
        name: "front".into(),
        device: "/dev/null".into(),
        width: W,
        height: H,
        format: PixelFormat::Mjpg,
        fps: 30.0,
        // A wide USB camera with visible barrel distortion and a little
        // decentring (the shipped rig's lenses are of this order).
        fx: 452.3,
        fy: 455.1,
        cx: 322.7,
        cy: 236.4,
        distortion: [-0.31, 0.11, 0.0012, -0.0008, -0.018],
        rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]],
        translation: [0.0, 0.0, 0.0],
        latency_ms: 0.0,
        exposure_ms: 10.0,
        exposure_auto: false,
        gain: None,
        rectify: true,
    }
}

/// A scene with smooth shading, a checkerboard (sharp edges) and fine
/// stripes, different in each channel.
fn scene() -> Vec<u8> {
    let mut img = Vec::with_capacity((W * H * 3) as usize);
    for v in 0..H {
        for u in 0..W {
            let (x, y) = (f64::from(u), f64::from(v));
            let check = ((u / 24 + v / 24) % 2) as f64;
            let r = 128.0 + 100.0 * (x / 37.0).sin() * (y / 53.0).cos();
            let g = 40.0 + 170.0 * check;
            let b = 128.0 + 120.0 * ((x + 2.0 * y) / 9.0).sin();
            img.extend([r, g, b].map(|c| c.round().clamp(0.0, 255.0) as u8));
        }
    }
    img
}

fn write_png(path: &Path, rgb: &[u8]) {
    let file = std::fs::File::create(path).expect("create png");
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), W, H);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().expect("png header");
    w.write_image_data(rgb).expect("png data");
}

#[test]
fn rectified_image_matches_opencv_remap() {
    let cam = camera();
    let rect = Rectification::new(&cam);
    let src = scene();
    let mut ours = vec![0u8; src.len()];
    remap_rgb(&rect, &src, &mut ours).expect("sizes match");
    // Not the identity: the test would pass vacuously on an unchanged
    // image with a near-zero distortion.
    let changed = src.iter().zip(&ours).filter(|(a, b)| a != b).count();
    assert!(changed > src.len() / 2, "only {changed} bytes changed");

    let Some(py) = python_common::python_with("cv2, numpy", "opencv-python-headless numpy") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("hv-rectify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    write_png(&dir.join("src.png"), &src);
    write_png(&dir.join("ours.png"), &ours);
    let params = serde_json::json!({
        "width": W,
        "height": H,
        "k": [cam.fx, cam.fy, cam.cx, cam.cy],
        "d": cam.distortion,
        "new_k": rect.new_k(),
    });
    std::fs::write(dir.join("params.json"), params.to_string()).expect("params");
    let out = Command::new(&py)
        .arg(CHECK)
        .arg(&dir)
        .output()
        .expect("run check.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("check.py: {stdout}");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    let mean = r["mean_abs_diff"].as_f64().expect("mean");
    let masked = r["masked_pixels"].as_u64().expect("masked");
    let k_dev = r["new_k_max_deviation_px"].as_f64().expect("k dev");
    // The mask must cover nearly all of an alpha = 0 image, else the
    // comparison would be over a corner only.
    assert!(masked > u64::from(W * H) * 95 / 100, "mask {masked} px");
    assert!(mean <= 0.5, "mean |ours − OpenCV| = {mean} grey levels");
    // OpenCV undistorts the border grid with 5 fixed iterations (ours
    // converges), hence a small tolerance.
    assert!(
        k_dev < 1.0,
        "K′ is {k_dev} px from getOptimalNewCameraMatrix"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
