//! The MCAP recording of the fused output, read by independent readers:
//! the Python `mcap` package and `rosbags` (`tests/mcap_recording/check.py`),
//! which decode every topic and check it against the rig file. Also: a
//! daemon killed with SIGKILL mid-recording leaves a file whose complete
//! chunks are readable; a recording that cannot be opened, or that fills
//! its disk, stops alone while publishing goes on.

mod daemon_config;
mod python_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hydraview::pipeline::{
    self, CameraSource, LidarSource, McapConfig, PipelineConfig, ReplayRate,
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
    let mut config = PipelineConfig::replay(
        Rig::load(&dir.join("rig.toml")).unwrap(),
        &dir,
        ReplayRate::AsFastAsPossible,
    );
    config.prefix = format!("hv-mcap-{}-{tag}", std::process::id());
    config
}

/// The fused frames published, from `hydraview run`'s final summary.
fn published_in(stderr: &str) -> u64 {
    stderr
        .lines()
        .find_map(|l| {
            let (_, rest) = l.split_once("run ended after")?;
            let (head, _) = rest.split_once(" published")?;
            head.rsplit(' ').next()?.parse().ok()
        })
        .unwrap_or_else(|| panic!("no final summary:\n{stderr}"))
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
    config.ros.mcap = Some(McapConfig::new(path.to_string_lossy().into_owned()));
    let wall_start = wall_ns();
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None).unwrap();
    // A fast replay stamps on the recording's clock mapped onto the wall
    // clock at its start, so its stamps run to start + the recording's
    // span, which a release build reaches before the wall clock does.
    let span = velodyne::replay::CaptureSpan::of_file(fixture().join("lidar.pcap"))
        .expect("fixture capture")
        .expect("a timed capture");
    let wall_end = wall_ns().max(wall_start + u128::from(span.duration_ns()));
    let c = &summary.counters;
    let camera_frames: u64 = summary.camera_frames.iter().sum();
    assert!(c.published > 10, "only {} fused frames", c.published);
    assert_eq!(c.mcap_dropped, 0, "a fast replay drops nothing");
    // Per fused frame: two clouds, six images, one sync record; plus the
    // camera info and TF written at the start, and the raw inputs.
    assert!(
        c.mcap_messages >= 9 * c.published + 7 + camera_frames,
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
        .args(["--packets", &c.packets.to_string()])
        .args(["--camera-frames", &camera_frames.to_string()])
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
fn a_recording_that_cannot_open_leaves_the_pipeline_publishing() {
    let mut config = fast_config("ro");
    // /proc refuses new files even to root.
    config.ros.mcap = Some(McapConfig::new("/proc/hydraview-test.mcap"));
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None)
        .expect("an unwritable recording must not stop the pipeline");
    let c = &summary.counters;
    assert!(c.published > 10, "only {} fused frames", c.published);
    assert_eq!(c.mcap_messages, 0);
    assert!(
        c.mcap_dropped >= 9 * c.published,
        "every message not recorded is counted: {} for {} frames",
        c.mcap_dropped,
        c.published
    );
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
    // a chunk at least once a second) and one of them holds a cloud, then
    // kill without warning. Size alone is not enough: on a loaded machine
    // a debug daemon records the cameras' 2 MB before its first fused
    // frame. A cloud's PointField names are plain bytes in an
    // uncompressed chunk ("intensity" is in no other message or schema);
    // after the first, one more flush interval lets a complete chunk of
    // clouds follow it.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut size = 0;
    let mut cloud_seen: Option<Instant> = None;
    while Instant::now() < deadline {
        size = std::fs::metadata(&path).map_or(0, |m| m.len());
        if cloud_seen.is_none() && size > 2_000_000 {
            let bytes = std::fs::read(&path).unwrap_or_default();
            if bytes.windows(10).any(|w| w == b"intensity\0") {
                cloud_seen = Some(Instant::now());
            }
        }
        if cloud_seen.is_some_and(|t| t.elapsed() > Duration::from_millis(2500)) {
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
        size > 2_000_000 && cloud_seen.is_some(),
        "the recording did not grow or hold a cloud within 60 s ({size} bytes):\n{}",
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

/// `hydraview run` recording onto a 3 MB tmpfs (in a mount namespace of the
/// test's own): the disk fills, the recording stops with the OS's reason,
/// and the replay is published to its end.
#[test]
fn a_full_disk_stops_the_recording_not_the_daemon() {
    let dir = scratch("full");
    let disk = dir.join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let config = daemon_config::write_config(
        &dir,
        &fixture(),
        &format!("hv-mcap-full-{}", std::process::id()),
    );
    let mut text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("pace = \"realtime\"", "pace = \"fast\"");
    text.push_str(&format!(
        "[record]\nmcap = \"{}\"\n",
        disk.join("rec.mcap").display()
    ));
    std::fs::write(&config, text).unwrap();
    let probe = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            "mount -t tmpfs -o size=1m tmpfs \"$1\"",
            "sh",
        ])
        .arg(&disk)
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        other => {
            println!(
                "SKIPPED: cannot mount a tmpfs in a private mount namespace here \
                 (needs root and util-linux `unshare`): {other:?}"
            );
            return;
        }
    }
    let out = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            "mount -t tmpfs -o size=3m tmpfs \"$1\" && exec \"$2\" run --config \"$3\"",
            "sh",
        ])
        .arg(&disk)
        .arg(env!("CARGO_BIN_EXE_hydraview"))
        .arg(&config)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .output()
        .expect("run the daemon");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the daemon failed:\n{stderr}");
    assert!(
        stderr.contains("No space left on device"),
        "the OS's reason is not in the log:\n{stderr}"
    );
    let published = published_in(&stderr);
    assert!(
        published > 10,
        "only {published} frames published:\n{stderr}"
    );
    assert!(
        stderr.contains("dropped") && stderr.contains("MCAP recording:"),
        "no recording summary:\n{stderr}"
    );
}

/// Per published scan and camera, relative to the replay's start: (scan,
/// camera, status, chosen frame time, target time).
type Decisions = Vec<(u64, usize, hydraview::sync::SyncStatus, Option<u64>, u64)>;

fn decisions(config: PipelineConfig) -> (hydraview::pipeline::Summary, Decisions) {
    let (tx, rx) = crossbeam_channel::unbounded();
    let summary =
        pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), Some(tx)).unwrap();
    let start = summary.replay_clock.expect("a replay has a clock").start_ns;
    let mut out = Decisions::new();
    for e in rx.try_iter() {
        if let hydraview::pipeline::PipelineEvent::Published(f) = e {
            for d in f.decisions {
                out.push((
                    f.scan_seq,
                    d.camera,
                    d.status,
                    d.frame.map(|fr| fr.time_ns - start),
                    d.target_ns - start,
                ));
            }
        }
    }
    (summary, out)
}

/// Record a fast replay with its raw inputs, import the MCAP back into the
/// replay formats, replay that fast: the same decisions, scan for scan.
#[test]
fn a_recording_replays_with_the_decisions_of_the_original() {
    let out = scratch("replay");
    let path = out.join("rec.mcap");
    let mut config = fast_config("orig");
    config.ros.mcap = Some(McapConfig::new(path.to_string_lossy().into_owned()));
    let (original, want) = decisions(config);
    assert!(want.len() > 60, "{} decisions", want.len());

    let dir = fixture();
    let rig = Rig::load(&dir.join("rig.toml")).unwrap();
    let imported = pipeline::import_mcap(&path, &rig, &out.join("imported")).unwrap();
    assert_eq!(imported.packets, original.counters.packets);
    assert_eq!(imported.frames, original.camera_frames);
    let mut again = PipelineConfig::new(
        rig,
        LidarSource::Pcap {
            path: imported.pcap.clone(),
            rate: ReplayRate::AsFastAsPossible,
        },
        CameraSource::Recording {
            dir: imported.cameras.clone(),
            rate: ReplayRate::AsFastAsPossible,
        },
    );
    again.prefix = format!("hv-mcap-{}-again", std::process::id());
    let (replayed, got) = decisions(again);
    assert_eq!(replayed.counters.published, original.counters.published);
    assert_eq!(got, want, "the replayed recording decides differently");
}

#[test]
fn a_file_that_is_no_recording_is_refused_with_the_reason() {
    let out = scratch("bad");
    let rig = Rig::load(&fixture().join("rig.toml")).unwrap();
    let not_mcap = out.join("not.mcap");
    std::fs::write(&not_mcap, b"this is not an MCAP file at all").unwrap();
    let e = pipeline::import_mcap(&not_mcap, &rig, &out.join("x")).unwrap_err();
    assert!(e.to_string().contains("not a readable MCAP file"), "{e}");
    // A recording without raw inputs has nothing to replay.
    let fused_only = out.join("fused.mcap");
    let mut config = fast_config("fusedonly");
    let mut m = McapConfig::new(fused_only.to_string_lossy().into_owned());
    m.raw_inputs = false;
    config.ros.mcap = Some(m);
    pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None).unwrap();
    let e = pipeline::import_mcap(&fused_only, &rig, &out.join("y")).unwrap_err();
    assert!(e.to_string().contains("raw_inputs"), "{e}");
}

/// `hydraview run` with both sources `"mcap"`: the daemon replays a
/// recording's raw inputs, and refuses half a recording as a config error.
#[test]
fn the_daemon_replays_an_mcap_recording() {
    let out = scratch("daemon-replay");
    let path = out.join("rec.mcap");
    let mut config = fast_config("daemon-src");
    config.ros.mcap = Some(McapConfig::new(path.to_string_lossy().into_owned()));
    let original = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None).unwrap();

    let rig = fixture().join("rig.toml");
    let write = |name: &str, camera_source: &str| {
        let text = format!(
            "rig = \"{rig}\"\n[lidar_input]\nsource = \"mcap\"\npath = \"{mcap}\"\npace = \"fast\"\n\
             [camera_input]\n{camera_source}\n[transport]\nprefix = \"hv-mcap-run-{pid}-{name}\"\n",
            rig = rig.display(),
            mcap = path.display(),
            pid = std::process::id(),
        );
        let p = out.join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        p
    };
    let good = write(
        "good",
        &format!(
            "source = \"mcap\"\npath = \"{}\"\npace = \"fast\"",
            path.display()
        ),
    );
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&good)
        .env("RUST_LOG", "info")
        .env("TMPDIR", &out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "hydraview run failed:\n{stderr}");
    let published = published_in(&stderr);
    assert_eq!(published, original.counters.published, "{stderr}");
    assert!(stderr.contains("ready to replay"), "{stderr}");
    // The imported inputs are removed when the daemon ends.
    let left: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("hydraview-replay-")
        })
        .collect();
    assert!(left.is_empty(), "replay directory left behind: {left:?}");

    let half = write("half", "source = \"v4l2\"");
    let run = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&half)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("camera_input.source"), "{stderr}");
}
