//! Shared helpers of the mcap-record tests: scratch directories, the
//! example messages, and the readers (rust `mcap`, Python via `HYDRAVIEW_PYTHON`).
#![allow(dead_code)] // each test crate uses a different part

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ros2_msgs::point_cloud::{encode_velodyne_cloud, VelodynePoint};
use ros2_msgs::sensor_msgs::{CompressedImage, PointCloud2};
use ros2_msgs::std_msgs::Header;
use ros2_msgs::{CdrEncode, RosMessage};
use serde_json::Value;

pub const POINTS_TOPIC: &str = "/velodyne_points";
pub const IMAGE_TOPIC: &str = "/camera_0/image_raw/compressed";

/// A fresh directory under the system temp dir.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mcap-record-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Registers the two example channels and a metadata record.
pub fn two_channels(
    rec: &mut mcap_record::Recorder,
) -> (mcap_record::ChannelId, mcap_record::ChannelId) {
    let points = rec.add_channel(POINTS_TOPIC, PointCloud2::TYPE_NAME, &PointCloud2::schema());
    let image = rec.add_channel(
        IMAGE_TOPIC,
        CompressedImage::TYPE_NAME,
        &CompressedImage::schema(),
    );
    let mut meta = BTreeMap::new();
    meta.insert("vehicle".to_owned(), "hv-test".to_owned());
    rec.add_metadata("hydraview", meta);
    (points, image)
}

/// A velodyne-layout cloud of `n` points, message `i`.
pub fn cloud(i: u64, n: usize) -> Vec<u8> {
    let points: Vec<VelodynePoint> = (0..n)
        .map(|k| VelodynePoint {
            x: k as f32 * 0.1,
            y: i as f32,
            z: -1.0,
            intensity: (k % 100) as f32,
            ring: (k % 16) as u16,
            time: k as f32 * 1e-5,
        })
        .collect();
    let mut buf = Vec::new();
    encode_velodyne_cloud(
        &Header::new(1_700_000_000_000_000_000 + i, "velodyne"),
        &points,
        &mut buf,
    );
    buf
}

/// A CompressedImage with `len` pseudo-random "JPEG" bytes.
pub fn jpeg(i: u64, len: usize) -> Vec<u8> {
    let mut state = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let data: Vec<u8> = (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        })
        .collect();
    CompressedImage {
        header: Header::new(1_700_000_000_000_000_000 + i, "camera_0"),
        format: "jpeg".into(),
        data: &data,
    }
    .to_cdr()
}

/// What the rust `mcap` crate reads linearly (no summary needed) from a
/// file: messages per topic until the end or the first error.
pub struct Scan {
    pub per_topic: BTreeMap<String, u64>,
    pub sequences: BTreeMap<String, Vec<u32>>,
    pub error: Option<String>,
}

pub fn rust_scan(path: &Path) -> Scan {
    let bytes = std::fs::read(path).expect("read mcap");
    rust_scan_bytes(&bytes)
}

pub fn rust_scan_bytes(bytes: &[u8]) -> Scan {
    let mut scan = Scan {
        per_topic: BTreeMap::new(),
        sequences: BTreeMap::new(),
        error: None,
    };
    let stream = match mcap::MessageStream::new(bytes) {
        Ok(s) => s,
        Err(e) => {
            scan.error = Some(e.to_string());
            return scan;
        }
    };
    for message in stream {
        match message {
            Ok(m) => {
                *scan.per_topic.entry(m.channel.topic.clone()).or_default() += 1;
                scan.sequences
                    .entry(m.channel.topic.clone())
                    .or_default()
                    .push(m.sequence);
            }
            Err(e) => {
                scan.error = Some(e.to_string());
                break;
            }
        }
    }
    scan
}

/// The Python named by `HYDRAVIEW_PYTHON`, or None after printing the
/// `SKIPPED:` line.
pub fn python(what: &str) -> Option<String> {
    match std::env::var("HYDRAVIEW_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            println!(
                "SKIPPED: {what}: set HYDRAVIEW_PYTHON to a Python with the mcap and rosbags \
                 packages (python3 -m venv /tmp/hv-venv && /tmp/hv-venv/bin/pip install rosbags mcap)"
            );
            None
        }
    }
}

/// Runs `tests/python_readers.py MODE FILES...` and returns its JSON.
pub fn python_read(python: &str, mode: &str, files: &[PathBuf]) -> Value {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python_readers.py");
    let out = Command::new(python)
        .arg(script)
        .arg(mode)
        .args(files)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python_readers.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from python_readers.py")
}

/// Polls until `done()` or 10 s pass.
pub fn wait_until(mut done: impl FnMut() -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !done() {
        assert!(std::time::Instant::now() < deadline, "timed out");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
