//! The rig loader's order and range checks, each rejection with its
//! message, and `hydraview rig show --png`: the picture decodes, has the
//! size asked for, and shows each camera's wedge in its colour where only
//! that camera sees, and mixed colours where two overlap.

use std::path::Path;
use std::process::Command;

use hydraview::plot::rig_top::TopView;
use hydraview::rig::validate::{FPS_RANGE, LATENCY_MS_RANGE};
use hydraview::rig::{Rig, RigError};
use hydraview::roi::{wrap_deg, Roi, DEFAULT_DEPTH_M};

const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");

fn shipped_text() -> String {
    std::fs::read_to_string(SHIPPED).unwrap()
}

/// The shipped rig's `[[camera]]` blocks, and what precedes them.
fn blocks(text: &str) -> (String, Vec<String>) {
    let mut parts = text.split("[[camera]]");
    let head = parts.next().unwrap().to_string();
    (head, parts.map(|p| format!("[[camera]]{p}")).collect())
}

fn err_of(text: &str) -> String {
    match Rig::from_toml_str(text) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}

/// The shipped rig with the first `key = ...` line of camera `index` set.
fn with_field(index: usize, key: &str, value: &str) -> String {
    let (head, mut cams) = blocks(&shipped_text());
    let mut done = false;
    cams[index] = cams[index]
        .lines()
        .map(|l| {
            if !done && l.starts_with(&format!("{key} =")) {
                done = true;
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    assert!(done, "no {key} in camera {index}");
    head + &cams.concat()
}

#[test]
fn the_shipped_rig_is_clockwise_and_in_range() {
    let rig = Rig::load(Path::new(SHIPPED)).unwrap();
    assert_eq!(rig.cameras.len(), 6);
}

#[test]
fn cameras_out_of_clockwise_order_are_named() {
    let (head, mut cams) = blocks(&shipped_text());
    // rear_right (index 2) and rear (3) swapped.
    cams.swap(2, 3);
    let text = head + &cams.concat();
    let e = Rig::from_toml_str(&text).unwrap_err();
    match &e {
        RigError::NotClockwise { first, second, .. } => {
            assert_eq!((first.as_str(), second.as_str()), ("rear", "rear_right"))
        }
        other => panic!("{other}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("clockwise"), "{msg}");
    assert!(
        msg.contains("`rear`") && msg.contains("`rear_right`"),
        "{msg}"
    );

    // The whole list reversed (counter-clockwise) is refused too.
    let (head, mut cams) = blocks(&shipped_text());
    cams.reverse();
    assert!(err_of(&(head + &cams.concat())).contains("clockwise"));

    // Any rotation of a clockwise list is still clockwise.
    let (head, mut cams) = blocks(&shipped_text());
    cams.rotate_left(2);
    Rig::from_toml_str(&(head + &cams.concat())).unwrap();
}

#[test]
fn fps_out_of_range_is_refused() {
    for bad in ["0.5", "3000", "0"] {
        let msg = err_of(&with_field(1, "fps", bad));
        assert!(
            msg.contains("front_right") && msg.contains("`fps`"),
            "{bad}: {msg}"
        );
        assert!(
            msg.contains(&format!("[{}, {}]", FPS_RANGE.start(), FPS_RANGE.end())),
            "{msg}"
        );
    }
    Rig::from_toml_str(&with_field(1, "fps", "60")).unwrap();
}

#[test]
fn latency_out_of_range_is_refused() {
    for bad in ["-20.0", "900.0", "nan"] {
        let msg = err_of(&with_field(0, "latency_ms", bad));
        assert!(
            msg.contains("camera `front` field `latency_ms`"),
            "{bad}: {msg}"
        );
        assert!(
            msg.contains(&format!(
                "[{}, {}] ms",
                LATENCY_MS_RANGE.start(),
                LATENCY_MS_RANGE.end()
            )),
            "{msg}"
        );
    }
    Rig::from_toml_str(&with_field(0, "latency_ms", "-2.5")).unwrap();
    Rig::from_toml_str(&with_field(0, "latency_ms", "120")).unwrap();
}

#[test]
fn exposure_longer_than_a_frame_or_negative_is_refused() {
    // 30 fps: at most 33.333 ms.
    let msg = err_of(&with_field(4, "exposure_ms", "40.0"));
    assert!(
        msg.contains("camera `rear_left` field `exposure_ms`"),
        "{msg}"
    );
    assert!(
        msg.contains("33.333") && msg.contains("30 fps") && msg.contains("got 40"),
        "{msg}"
    );
    let msg = err_of(&with_field(4, "exposure_ms", "-1.0"));
    assert!(
        msg.contains("exposure_ms") && msg.contains("got -1"),
        "{msg}"
    );
    Rig::from_toml_str(&with_field(4, "exposure_ms", "33.0")).unwrap();
}

fn decode(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn at(rgb: &[u8], width: u32, (x, y): (i32, i32)) -> [f64; 3] {
    let i = (y as usize * width as usize + x as usize) * 3;
    [
        f64::from(rgb[i]),
        f64::from(rgb[i + 1]),
        f64::from(rgb[i + 2]),
    ]
}

fn close(got: [f64; 3], want: [f64; 3]) -> bool {
    got.iter().zip(want).all(|(g, w)| (g - w).abs() <= 3.0)
}

#[test]
fn rig_show_draws_each_wedge_in_its_colour_and_the_overlaps_mixed() {
    let dir = std::env::temp_dir().join(format!("hv-rig-png-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("rig.png");
    let size = 640;
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["rig", "show", SHIPPED, "--size", &size.to_string(), "--png"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let (w, h, rgb) = decode(&std::fs::read(&out).unwrap());
    assert_eq!((w, h), (size, size));

    let rig = Rig::load(Path::new(SHIPPED)).unwrap();
    let rois: Vec<Roi> = rig
        .cameras
        .iter()
        .map(|c| Roi::of_camera(c, DEFAULT_DEPTH_M))
        .collect();
    let view = TopView { size };
    let r = view.wedge_radius();
    for (i, roi) in rois.iter().enumerate() {
        // Beside the optical axis (drawn as a line), inside this ROI only.
        let az = wrap_deg(roi.center_deg() + 0.2 * roi.width_deg());
        for (j, other) in rois.iter().enumerate() {
            assert!(j == i || !other.contains(az), "test point in two ROIs");
        }
        let p = view.pixel(az, r * 0.5);
        let got = at(&rgb, w, p);
        let want = TopView::blended(&[i]);
        assert!(
            close(got, want),
            "{} at {p:?}: {got:?}, want {want:?}",
            rig.cameras[i].name
        );
    }
    // Inside the overlap of front (0) and front_right (1), near the centre
    // (away from the label): both colours.
    let o = rois[0].overlap_deg(&rois[1]);
    assert!(o > 1.0, "{o}");
    let mid = rois[0].min_deg + o / 2.0;
    let got = at(&rgb, w, view.pixel(mid, r * 0.45));
    let single = [TopView::blended(&[0]), TopView::blended(&[1])];
    assert!(
        !close(got, single[0]) && !close(got, single[1]),
        "overlap pixel {got:?} shows one camera only"
    );
    assert!(
        close(got, TopView::blended(&[0, 1])),
        "overlap {got:?} vs {:?}",
        TopView::blended(&[0, 1])
    );
    // Outside the wedges: the white background.
    assert!(close(at(&rgb, w, view.pixel(45.0, r * 1.35)), [255.0; 3]));
    // The LiDAR: black at the centre.
    assert!(close(at(&rgb, w, view.pixel(0.0, 0.0)), [0.0; 3]));
    let _ = std::fs::remove_dir_all(&dir);
}
