//! `hydraview calib intrinsics` and `calib extrinsics` through the binary.

use std::path::PathBuf;
use std::process::Command;

use hydraview::calib::board::{render, RenderStyle};
use hydraview::calib::lens::Lens;
use hydraview::calib::{BoardSpec, Pose};
use hydraview::overlay::{write_png, RgbImage};
use hydraview::rig::camera_info::from_camera_info_yaml;
use nalgebra::{Rotation3, Vector3};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydraview-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn intrinsics_from_a_directory_of_pngs() {
    let dir = temp_dir("calib-intrinsics");
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let board = BoardSpec {
        cols: 8,
        rows: 6,
        square_m: 0.025,
    };
    let lens = Lens {
        fx: 300.0,
        fy: 300.0,
        cx: 158.0,
        cy: 121.0,
        distortion: [-0.12, 0.03, 0.0, 0.0, 0.0],
    };
    let centre = Vector3::new(0.0875, 0.0625, 0.0);
    let poses: Vec<Pose> = [
        ([0.0, 0.0, 0.0], [0.0, 0.0]),
        ([0.45, 0.1, 0.0], [0.02, 0.0]),
        ([0.0, -0.45, 0.1], [-0.02, 0.01]),
        ([-0.3, 0.3, 0.2], [0.07, 0.04]),
        ([0.3, 0.3, -0.2], [-0.07, -0.04]),
        ([-0.25, -0.3, 0.0], [0.07, -0.04]),
        ([0.25, -0.25, 0.1], [-0.07, 0.04]),
    ]
    .iter()
    .map(|(rv, s)| {
        let r = Rotation3::new(Vector3::from(*rv));
        Pose {
            rotation: r,
            translation: Vector3::new(s[0], s[1], 0.42) - r * centre,
        }
    })
    .collect();
    for (i, p) in poses.iter().enumerate() {
        let g = render(&board, &lens, 320, 240, p, &RenderStyle::default());
        let rgb: Vec<u8> = g.data.iter().flat_map(|&v| [v, v, v]).collect();
        let img = RgbImage::from_raw(320, 240, rgb).unwrap();
        write_png(&images.join(format!("view{i:02}.png")), &img).unwrap();
    }
    // A frame without a board is listed as rejected, not fatal.
    let blank = RgbImage::from_raw(320, 240, vec![128; 320 * 240 * 3]).unwrap();
    write_png(&images.join("view99.png"), &blank).unwrap();
    let out = dir.join("front.toml");
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args([
            "calib",
            "intrinsics",
            "--board",
            "8x6",
            "--square",
            "0.025",
            "--name",
            "front",
        ])
        .arg("--images")
        .arg(&images)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("rejected") && stdout.contains("view99.png"),
        "{stdout}"
    );
    assert!(stdout.contains("7 of 8 views used"), "{stdout}");
    // The camera entry reads back as a rig with a [lidar] section added.
    let entry = std::fs::read_to_string(&out).unwrap();
    let rig = hydraview::rig::Rig::from_toml_str(&format!(
        "[lidar]\nmodel = \"auto\"\nrpm = 600\ncut_azimuth_deg = 180.0\n\n{entry}"
    ))
    .expect("the entry is a valid rig camera");
    let cam = &rig.cameras[0];
    assert_eq!(
        (cam.name.as_str(), cam.width, cam.height),
        ("front", 320, 240)
    );
    for (got, want) in [
        (cam.fx, lens.fx),
        (cam.fy, lens.fy),
        (cam.cx, lens.cx),
        (cam.cy, lens.cy),
    ] {
        assert!((got - want).abs() < 0.005 * want, "{got} vs {want}");
    }
    let info = from_camera_info_yaml(&std::fs::read_to_string(out.with_extension("yaml")).unwrap())
        .expect("camera_info parses");
    assert_eq!(info.fx, cam.fx);
    assert_eq!(info.distortion, cam.distortion);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn extrinsics_from_corner_csvs_and_bad_input() {
    let dir = temp_dir("calib-extrinsics");
    let truth = Pose::from_rig(
        &[[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]],
        [0.05, -0.1, -0.02],
    );
    let lidar: Vec<[f64; 3]> = (0..12)
        .map(|i| {
            let f = i as f64;
            [
                2.0 + (f * 0.7) % 2.0,
                (f * 1.3).sin(),
                (f * 0.9).cos() * 0.5,
            ]
        })
        .collect();
    let mut l_csv = String::from("x,y,z\n");
    let mut c_csv = String::from("x,y,z\n");
    for p in &lidar {
        let c = truth.apply(&Vector3::from(*p));
        l_csv.push_str(&format!("{},{},{}\n", p[0], p[1], p[2]));
        c_csv.push_str(&format!("{},{},{}\n", c.x, c.y, c.z));
    }
    std::fs::write(dir.join("lidar.csv"), l_csv).unwrap();
    std::fs::write(dir.join("cam.csv"), c_csv).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["calib", "extrinsics"])
        .arg("--lidar-points")
        .arg(dir.join("lidar.csv"))
        .arg("--camera-points")
        .arg(dir.join("cam.csv"))
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("translation = [0.05"), "{stdout}");
    assert!(stdout.contains("ICP: 12 pairs"), "{stdout}");
    // A CSV without the columns is a clear error naming the file and column.
    std::fs::write(dir.join("bad.csv"), "a,b\n1,2\n").unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["calib", "extrinsics"])
        .arg("--lidar-points")
        .arg(dir.join("bad.csv"))
        .arg("--camera-points")
        .arg(dir.join("cam.csv"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("bad.csv") && stderr.contains("no column `x`"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
