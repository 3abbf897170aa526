//! Live round trip through the Python `rosbags` package: Rust encodes each
//! example, rosbags parses the schema text Rust produced and deserializes
//! the CDR with it, prints JSON, and the fields are checked here.
//!
//! Enabled by `HYDRAVIEW_PYTHON=/path/to/python` (a Python with `rosbags`:
//! `python3 -m venv /tmp/hv-venv && /tmp/hv-venv/bin/pip install rosbags mcap`);
//! without it the test prints a `SKIPPED:` line and passes.

mod example_values;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn python() -> Option<String> {
    match std::env::var("HYDRAVIEW_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            println!(
                "SKIPPED: rosbags live round trip; set HYDRAVIEW_PYTHON to a Python with \
                 rosbags (python3 -m venv /tmp/hv-venv && /tmp/hv-venv/bin/pip install rosbags mcap)"
            );
            None
        }
    }
}

fn scratch_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ros2-msgs-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn decode_with_rosbags(python: &str, dir: &Path) -> Value {
    let mut manifest = Vec::new();
    for ex in example_values::all() {
        let schema = dir.join(format!("{}.msg", ex.name));
        let cdr = dir.join(format!("{}.cdr", ex.name));
        std::fs::write(&schema, &ex.schema).expect("write schema");
        std::fs::write(&cdr, &ex.cdr).expect("write cdr");
        manifest.push(serde_json::json!({
            "name": ex.name, "type": ex.type_name,
            "schema": schema, "cdr": cdr,
        }));
    }
    let manifest_path = dir.join("manifest.json");
    std::fs::write(&manifest_path, Value::Array(manifest).to_string()).expect("manifest");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rosbags_decode.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(&manifest_path)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "rosbags_decode.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from rosbags_decode.py")
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn rosbags_decodes_rust_messages_with_rust_schemas() {
    let Some(python) = python() else { return };
    let dir = scratch_dir();
    let all = decode_with_rosbags(&python, &dir);
    let _ = std::fs::remove_dir_all(&dir);

    // PointCloud2, velodyne layout: unpack the points from rosbags' data.
    let cloud = &all["velodyne_cloud"];
    assert_eq!(cloud["header"]["frame_id"], "velodyne");
    assert_eq!(cloud["header"]["stamp"]["sec"], 1_700_000_000);
    assert_eq!(cloud["header"]["stamp"]["nanosec"], 123_456_789);
    assert_eq!(cloud["width"], 3);
    assert_eq!(cloud["point_step"], 24);
    assert_eq!(cloud["row_step"], 72);
    assert_eq!(cloud["is_dense"], true);
    let names: Vec<&str> = cloud["fields"]
        .as_array()
        .expect("fields")
        .iter()
        .map(|f| f["name"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["x", "y", "z", "intensity", "ring", "time"]);
    assert_eq!(cloud["fields"][4]["datatype"], 4);
    assert_eq!(cloud["fields"][5]["offset"], 20);
    let data: Vec<u8> = cloud["data"]
        .as_array()
        .expect("data")
        .iter()
        .map(|b| b.as_u64().expect("byte") as u8)
        .collect();
    for (chunk, p) in data.chunks_exact(24).zip(example_values::velodyne_points()) {
        let f32_at =
            |o: usize| f32::from_le_bytes([chunk[o], chunk[o + 1], chunk[o + 2], chunk[o + 3]]);
        assert_eq!(f32_at(0), p.x);
        assert_eq!(f32_at(8), p.z);
        assert_eq!(u16::from_le_bytes([chunk[16], chunk[17]]), p.ring);
        assert_eq!(f32_at(20), p.time);
    }

    let colored = &all["colored_cloud"];
    assert_eq!(colored["fields"][4]["name"], "rgb");
    assert_eq!(colored["fields"][5]["datatype"], 2);
    let cdata = colored["data"].as_array().expect("data");
    // rgb of point 0 (r 255, g 128, b 1): bytes b g r 0 at 16..20, camera at 20.
    let bytes: Vec<u64> = cdata[16..21]
        .iter()
        .map(|b| b.as_u64().expect("byte"))
        .collect();
    assert_eq!(bytes, [1, 128, 255, 0, 0]);
    assert_eq!(cdata[24 + 20], 5);

    let jpeg = &all["compressed_image"];
    assert_eq!(jpeg["format"], "jpeg");
    assert_eq!(jpeg["data"].as_array().expect("data").len(), 11);

    let depth = &all["depth_image"];
    assert_eq!(depth["encoding"], "32FC1");
    assert_eq!(
        (
            depth["width"].clone(),
            depth["height"].clone(),
            depth["step"].clone()
        ),
        (3.into(), 2.into(), 12.into())
    );

    let info = &all["camera_info"];
    assert_eq!(info["distortion_model"], "plumb_bob");
    assert_eq!(f(&info["d"][0]), -0.1);
    assert_eq!(f(&info["k"][4]), 501.0);
    assert_eq!(f(&info["p"][10]), 1.0);
    assert_eq!(info["roi"]["width"], 200);
    assert_eq!(info["roi"]["do_rectify"], true);

    let tf = &all["tf"]["transforms"];
    assert_eq!(tf.as_array().expect("transforms").len(), 2);
    assert_eq!(tf[1]["child_frame_id"], "camera_0");
    assert_eq!(f(&tf[0]["transform"]["rotation"]["w"]), 0.9238795);
    assert_eq!(f(&tf[1]["transform"]["translation"]["x"]), -0.05);

    let scan = &all["velodyne_scan"];
    let packets = scan["packets"].as_array().expect("packets");
    assert_eq!(packets.len(), 2);
    assert_eq!(packets[1]["stamp"]["nanosec"], 101);
    let pdata = packets[1]["data"].as_array().expect("packet data");
    assert_eq!(pdata.len(), 1206);
    assert_eq!(pdata[1205], (1205 * 7 + 1) % 256);

    let odom = &all["odometry"];
    assert_eq!(odom["child_frame_id"], "base_link");
    assert_eq!(f(&odom["pose"]["pose"]["orientation"]["z"]), 0.6);
    assert_eq!(f(&odom["pose"]["covariance"][35]), 17.5);
    assert_eq!(f(&odom["twist"]["twist"]["angular"]["z"]), 0.1);
    println!("rosbags live round trip: 8 messages decoded with the Rust schemas");
}
