//! The ROS 2 output over DDS, read by a different DDS implementation:
//! `tests/ros2_dds/subscriber.py` subscribes with Eclipse Cyclone DDS (the
//! `cyclonedds` package from PyPI) using IDL types of the ROS 2 messages
//! written there, while the pipeline replays the demo fixture. Both sides
//! keep every packet on loopback: interface `lo`, multicast off, unicast
//! peer 127.0.0.1 (Cyclone by its `CYCLONEDDS_URI`, the daemon by its
//! `[ros2]` keys).
//!
//! The replay runs in real time, not fast: the clouds are best effort, and
//! a best-effort subscriber gets only what is written after discovery has
//! matched it (a few hundred ms); a fast replay would be over by then. The
//! same run records MCAP, the reference for what was published: the test
//! checks that from the first cloud the subscriber got, it got every scan,
//! each with the point count of the recorded one.

mod python_common;

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use hydraview::pipeline::{
    self, CameraSource, LidarSource, McapConfig, PipelineConfig, ReplayRate, Ros2Config,
};
use hydraview::rig::Rig;
use ros2_dds::DdsConfig;

const SUBSCRIBER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/ros2_dds/subscriber.py");

/// A domain of its own per test process, so parallel runs do not meet.
pub fn test_domain() -> u16 {
    20 + (std::process::id() % 200) as u16
}

/// The daemon's side of the loopback-only settings.
pub fn loopback_dds(domain_id: u16) -> DdsConfig {
    DdsConfig {
        domain_id,
        interface: Some("lo".into()),
        multicast: false,
        peers: vec![IpAddr::V4(Ipv4Addr::LOCALHOST)],
        ..DdsConfig::default()
    }
}

/// `(header stamp ns, width)` of each `/hydraview/points` in the recording.
fn recorded_clouds(path: &Path) -> BTreeMap<u64, u64> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/hydraview/points" {
            continue;
        }
        // CDR: header (stamp sec, nanosec, frame_id string), height, width.
        let d = &m.data;
        let u32_at = |o: usize| u64::from(u32::from_le_bytes(d[o..o + 4].try_into().unwrap()));
        let stamp = u32_at(4) * 1_000_000_000 + u32_at(8);
        let frame_len = u32_at(12) as usize;
        let after = 16 + frame_len;
        let height_at = 4 + (after - 4).div_ceil(4) * 4;
        out.insert(stamp, u32_at(height_at + 4));
    }
    out
}

/// `got` (JSON numbers) equals `want` to the last bit or two: the doubles
/// go through Python's shortest repr and serde_json's parser, which
/// without its `float_roundtrip` feature may be one ulp off.
fn assert_close(got: &serde_json::Value, want: &[f64], what: &str) {
    let got: Vec<f64> = got
        .as_array()
        .unwrap_or_else(|| panic!("{what}: {got} is no array"))
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= 1e-14 * w.abs().max(1.0),
            "{what}: {got:?} vs {want:?}"
        );
    }
}

#[test]
fn cyclone_dds_decodes_clouds_camera_info_and_a_late_tf_static() {
    let Some(py) = python_common::python_with("cyclonedds", "cyclonedds") else {
        return;
    };
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"));
    let rig = Rig::load(&dir.join("rig.toml")).unwrap();
    let scratch = std::env::temp_dir().join(format!("hv-ros2-dds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let mcap_path = scratch.join("reference.mcap");
    let domain = test_domain();

    let mut config = PipelineConfig::new(
        rig.clone(),
        LidarSource::Pcap {
            path: dir.join("lidar.pcap"),
            rate: ReplayRate::RealTime,
        },
        CameraSource::Recording {
            dir: dir.join("cameras"),
            rate: ReplayRate::RealTime,
        },
    );
    config.prefix = format!("hv-ros2-dds-{}", std::process::id());
    config.ros.mcap = Some(McapConfig::new(mcap_path.to_string_lossy().into_owned()));
    config.ros.ros2 = Some(Ros2Config {
        dds: loopback_dds(domain),
        odometry_topic: None,
    });

    let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    let sub = Command::new(&py)
        .arg(SUBSCRIBER)
        .args(["--domain", &domain.to_string()])
        .args(["--cameras", &names.join(",")])
        .args(["--image-camera", names[0]])
        .args(["--late-after", "4", "--idle", "2", "--timeout", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The subscriber's interpreter and readers come up before the replay.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None).unwrap();
    let out = sub.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "subscriber failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    let c = &summary.counters;
    println!(
        "ROS 2 messages {}, dropped {}",
        c.ros2_messages, c.ros2_dropped
    );
    assert!(c.ros2_messages > 0, "{c:?}");

    // A PointCloud2 per scan, from the first one the subscriber got.
    let recorded = recorded_clouds(&mcap_path);
    let clouds = v["clouds"].as_array().unwrap();
    assert!(
        clouds.len() >= recorded.len() / 2,
        "{} of {} clouds",
        clouds.len(),
        recorded.len()
    );
    let first = clouds[0]["stamp_ns"].as_u64().unwrap();
    let expected: Vec<(u64, u64)> = recorded.range(first..).map(|(s, w)| (*s, *w)).collect();
    let got: Vec<(u64, u64)> = clouds
        .iter()
        .map(|c| {
            (
                c["stamp_ns"].as_u64().unwrap(),
                c["width"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        got, expected,
        "every scan from the first received, with its point count"
    );
    let fields = serde_json::json!([
        ["x", 0, 7, 1],
        ["y", 4, 7, 1],
        ["z", 8, 7, 1],
        ["intensity", 12, 7, 1],
        ["ring", 16, 4, 1],
        ["time", 20, 7, 1]
    ]);
    for c in clouds {
        assert_eq!(c["fields"], fields, "velodyne fields");
        assert_eq!(c["frame_id"], "lidar");
        assert_eq!(c["height"], 1);
        let (w, step) = (
            c["width"].as_u64().unwrap(),
            c["point_step"].as_u64().unwrap(),
        );
        assert_eq!(c["data_len"].as_u64(), Some(w * step));
    }

    // camera_info equal to the rig.
    let infos = &v["camera_info"];
    for cam in &rig.cameras {
        let i = &infos[&cam.name];
        assert_eq!(i["width"], cam.width, "{}", cam.name);
        assert_eq!(i["height"], cam.height, "{}", cam.name);
        assert_eq!(i["distortion_model"], "plumb_bob");
        assert_close(&i["d"], &cam.distortion, &cam.name);
        let k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0];
        assert_close(&i["k"], &k, &cam.name);
        let p = [
            cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        assert_close(&i["p"], &p, &cam.name);
        assert_close(
            &i["r"],
            &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            &cam.name,
        );
    }

    // The fused image of the first camera, as captured.
    let images = v["images"].as_array().unwrap();
    assert!(!images.is_empty());
    assert!(images
        .iter()
        .all(|i| i["jpeg"] == true && i["format"] == "jpeg"));

    // The late joiner's /tf_static: the lidar → camera transforms, the
    // first one written before its reader existed (transient local: the
    // writer kept it) and delivered right after it matched.
    let late = &v["tf_static_late"];
    let tf = late["transforms"].as_array().expect("late /tf_static");
    let expected_tf = hydraview::export::tf_static(&rig, 0);
    assert_eq!(tf.len(), expected_tf.transforms.len());
    for (t, e) in tf.iter().zip(&expected_tf.transforms) {
        assert_eq!(t["parent"], "lidar");
        assert_eq!(t["child"], e.child_frame_id);
        let (tr, q) = (&e.transform.translation, &e.transform.rotation);
        assert_close(&t["translation"], &[tr.x, tr.y, tr.z], &e.child_frame_id);
        assert_close(&t["rotation"], &[q.x, q.y, q.z, q.w], &e.child_frame_id);
    }
    let created = late["reader_created_ns"].as_u64().unwrap();
    let written = late["written_ns"].as_u64().unwrap();
    let received = late["received_ns"].as_u64().unwrap();
    assert!(
        written < created,
        "written {written} after the late reader {created}"
    );
    assert!(
        received - created < 900_000_000,
        "the kept /tf_static came {} ms after the late reader",
        (received - created) / 1_000_000
    );
    println!(
        "DDS: {} clouds of {} scans, {} images; late /tf_static {} ms after its reader",
        clouds.len(),
        recorded.len(),
        images.len(),
        (received - created) / 1_000_000
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
