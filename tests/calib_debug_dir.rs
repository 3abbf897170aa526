//! `hydraview calib intrinsics --debug-dir`: a picture per view, a
//! coverage picture, and a report that names the rejected views and warns
//! about poor coverage.

use std::path::{Path, PathBuf};
use std::process::Command;

use hydraview::overlay::read_png;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydraview-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn debug_dir_holds_every_view_and_the_coverage_and_the_report_names_rejects() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/calib_hard");
    let dir = temp_dir("calib-debug");
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let boards: Vec<String> = (0..6).map(|i| format!("board_640x480_{i:02}")).collect();
    let negatives = ["negative_circle_grid", "negative_wrong_size"];
    for name in boards.iter().map(String::as_str).chain(negatives) {
        std::fs::copy(
            fixtures.join(format!("{name}.jpg")),
            images.join(format!("{name}.jpg")),
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let debug = dir.join("debug");
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["calib", "intrinsics", "--board", "7x5"])
        .arg("--images")
        .arg(&images)
        .arg("--out")
        .arg(dir.join("cam.toml"))
        .arg("--debug-dir")
        .arg(&debug)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("2 of 8 views rejected"), "{stdout}");
    // Each rejected negative is named, with why.
    assert!(
        stdout
            .lines()
            .any(|l| l.contains("negative_wrong_size.jpg") && l.contains("larger than 7×5")),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("  negative_circle_grid.jpg: ") && l.len() > 30),
        "{stdout}"
    );
    // Six views in the middle of the frame: the corners leave the image's
    // edges bare, which the report warns about.
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("warning:") && l.contains("cover")),
        "{stdout}"
    );
    let mut expected: Vec<String> = boards.iter().map(|b| format!("{b}.corners.png")).collect();
    expected.extend(negatives.iter().map(|n| format!("{n}.rejected.png")));
    expected.push("coverage.png".into());
    for name in &expected {
        let path = debug.join(name);
        let img = read_png(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!((img.width(), img.height()), (640, 480), "{name}");
    }
    // The corner pictures are more than the grey photo: coloured marks.
    let img = read_png(&debug.join(&expected[0])).unwrap();
    let coloured = img
        .data()
        .chunks_exact(3)
        .filter(|p| p[0] != p[1] || p[1] != p[2])
        .count();
    assert!(coloured > 100, "{coloured} coloured pixels");
    let _ = std::fs::remove_dir_all(&dir);
}
