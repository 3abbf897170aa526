//! The MCAP recording of the fused output, read by independent readers:
//! the Python `mcap` package and `rosbags` (`tests/mcap_recording/check.py`),
//! which decode every topic and check it against the rig file. Also: a
//! daemon killed with SIGKILL mid-recording leaves a file whose complete
//! chunks are readable, and a recording that cannot be opened is refused
//! before the pipeline starts, naming the path.

mod daemon_config;
mod python_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hydraview::pipeline::{
    self, CameraSource, LidarSource, McapConfig, PipelineConfig, PipelineError, ReplayRate,
};
use hydraview::rig::Rig;

const CHECK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_recording/check.py");

fn fixture() -> PathBuf {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"));
    assert!(
        dir.join("lidar.pcap").is_file(),
        "fixture {} missing",
        dir.display()
    );
    dir.to_path_buf()
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hv-mcap-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn fast_config(tag: &str) -> PipelineConfig {
    let dir = fixture();
    let mut config = PipelineConfig::new(
        Rig::load(&dir.join("rig.toml")).unwrap(),
        LidarSource::Pcap {
            path: dir.join("lidar.pcap"),
            rate: ReplayRate::AsFastAsPossible,
        },
        CameraSource::Recording {
            dir: dir.join("cameras"),
            rate: ReplayRate::AsFastAsPossible,
        },
    );
    config.prefix = format!("hv-mcap-{}-{tag}", std::process::id());
    config
}

fn wall_ns() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

#[test]
fn a_fast_replay_records_every_topic_for_mcap_and_rosbags() {
    let out = scratch("fast");
    let path = out.join("hydraview.mcap");
    let mut config = fast_config("fast");
    config.mcap = Some(McapConfig::new(path.to_string_lossy().into_owned()));
    let wall_start = wall_ns();
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None).unwrap();
    let wall_end = wall_ns();
    let c = &summary.counters;
    assert!(c.published > 10, "only {} fused frames", c.published);
    assert_eq!(c.mcap_dropped, 0, "a fast replay drops nothing");
    // Per fused frame: two clouds, six images, one sync record; plus the
    // camera info and TF written at the start.
    assert!(
        c.mcap_messages >= 9 * c.published + 7,
        "{} messages for {} frames",
        c.mcap_messages,
        c.published
    );
    let size = std::fs::metadata(&path)
        .expect("the recording exists")
        .len();
    assert!(size > 1_000_000, "{size} bytes");

    let Some(py) = python_common::python_with("mcap, rosbags", "mcap rosbags") else {
        return;
    };
    let out = Command::new(&py)
        .arg(CHECK)
        .arg(&path)
        .arg("--rig")
        .arg(fixture().join("rig.toml"))
        .args(["--frames", &c.published.to_string()])
        .args(["--wall-start", &wall_start.to_string()])
        .args(["--wall-end", &wall_end.to_string()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("check.py: {stdout}");
    assert!(stdout.contains("\"clouds\""), "{stdout}");
}

#[test]
fn a_recording_that_cannot_open_is_refused_naming_the_path() {
    let mut config = fast_config("ro");
    // /proc refuses new files even to root.
    config.mcap = Some(McapConfig::new("/proc/hydraview-test.mcap"));
    let err = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None)
        .expect_err("an unwritable recording path must stop the start");
    assert!(matches!(err, PipelineError::Mcap(_)), "{err:?}");
    let chain = format!("{:#}", anyhow::Error::from(err));
    assert!(chain.contains("/proc/hydraview-test.mcap"), "{chain}");
}

/// `hydraview run` recording in real time, killed with SIGKILL: no summary
/// is written, but every chunk that reached the file reads back.
#[test]
fn a_killed_daemon_leaves_its_complete_chunks_readable() {
    let dir = scratch("kill");
    let config = daemon_config::write_config(
        &dir,
        &fixture(),
        &format!("hv-mcap-kill-{}", std::process::id()),
    );
    let path = dir.join("rec.mcap");
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str(&format!("[record]\nmcap = \"{}\"\n", path.display()));
    std::fs::write(&config, text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&config)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr.log")).unwrap())
        .spawn()
        .expect("spawn hydraview run");
    // Wait until the recording has flushed some chunks (the writer closes
    // a chunk at least once a second), then kill without warning.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut size = 0;
    while Instant::now() < deadline {
        size = std::fs::metadata(&path).map_or(0, |m| m.len());
        if size > 2_000_000 {
            break;
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "the daemon exited early ({status}):\n{}",
                std::fs::read_to_string(dir.join("stderr.log")).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    assert!(
        size > 2_000_000,
        "the recording did not grow within 60 s ({size} bytes):\n{}",
        std::fs::read_to_string(dir.join("stderr.log")).unwrap_or_default()
    );

    let Some(py) = python_common::python_with("mcap", "mcap") else {
        return;
    };
    let out = Command::new(&py)
        .arg(CHECK)
        .arg(&path)
        .arg("--partial")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check.py --partial failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("check.py --partial: {stdout}");
}
