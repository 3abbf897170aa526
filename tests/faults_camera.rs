//! Camera faults. Through the real pipeline: the fixture with one camera's
//! recording mutated (a stall, driver-flagged frames, corrupt JPEGs,
//! frames of the wrong size), checking the fault is counted (capture
//! health, decode errors, Missing decisions), the other five cameras stay
//! Fresh and no scan is silently lost. Through the camera seam (the
//! scripted device, since a recording cannot be unplugged): an unplug and
//! replug while a second camera keeps streaming.

mod faults_common;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use camera::capture::BackoffConfig;
use camera::sim::sim_camera;
use camera::timestamp::flags::{TIMESTAMP_MONOTONIC, TSTAMP_SRC_SOE};
use camera::{
    CameraState, CameraTask, CaptureSettings, FrameRing, ModeRequest, PixelFormat, StampConfig,
};
use faults_common::*;
use hydraview::faults::FaultRng;
use hydraview::pipeline::{CameraSource, LidarSource, PipelineConfig, ReplayRate};

/// The camera whose recording is damaged.
const TARGET: usize = 1;
/// The frames replaced in the corrupt-JPEG and wrong-size runs: a second
/// late in the 2.9 s recording. Early frames may never be chosen on a
/// loaded machine: a LiDAR replay that starts late arrives as a burst whose
/// scans mostly drop from the queues (counted).
const DAMAGED: std::ops::Range<usize> = 50..80;
/// V4L2_BUF_FLAG_ERROR.
const FLAG_ERROR: u32 = 0x40;

/// A copy of the fixture's camera recordings in a fresh directory.
fn copy_cameras(name: &str) -> PathBuf {
    let src = fixture().join("cameras");
    let dst = std::env::temp_dir().join(prefix(name)).join("cameras");
    let _ = std::fs::remove_dir_all(&dst);
    for cam in std::fs::read_dir(&src).unwrap() {
        let cam = cam.unwrap().path();
        let to = dst.join(cam.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(&cam).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    dst
}

/// The index of a camera recording: its two header lines and its rows
/// split into fields.
struct Index {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Index {
    fn read(dir: &Path) -> Index {
        let text = std::fs::read_to_string(dir.join("frames.csv")).unwrap();
        let mut lines = text.lines();
        let header = lines.by_ref().take(2).map(str::to_owned).collect();
        let rows = lines
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect();
        Index { header, rows }
    }

    fn write(&self, dir: &Path) {
        let mut out = self.header.join("\n");
        for r in &self.rows {
            out.push('\n');
            out.push_str(&r.join(","));
        }
        out.push('\n');
        std::fs::write(dir.join("frames.csv"), out).unwrap();
    }

    /// Replaces frame `i`'s file with `bytes`.
    fn replace_frame(&mut self, dir: &Path, i: usize, bytes: &[u8]) {
        std::fs::write(dir.join(&self.rows[i][8]), bytes).unwrap();
        self.rows[i][9] = bytes.len().to_string();
    }
}

fn target_dir(cameras: &Path) -> PathBuf {
    cameras.join(&rig().cameras[TARGET].name)
}

fn run_cameras(name: &str, cameras: PathBuf) -> Outcome {
    let mut config = PipelineConfig::new(
        rig(),
        LidarSource::Pcap {
            path: fixture().join("lidar.pcap"),
            rate: ReplayRate::RealTime,
        },
        CameraSource::Recording {
            dir: cameras.clone(),
            rate: ReplayRate::RealTime,
        },
    );
    config.prefix = prefix(name);
    let o = run(config);
    let _ = std::fs::remove_dir_all(cameras.parent().unwrap());
    o
}

/// The undamaged cameras were not touched by the fault: each captured
/// every frame of its recording, none bad, no reconnect, and kept being
/// synchronized (see `assert_cameras_synchronized`). The LiDAR clock was
/// not stepped either: no clock fault is injected here.
fn assert_others_fresh(o: &Outcome) {
    let rig = rig();
    let others: Vec<usize> = (0..rig.cameras.len()).filter(|&c| c != TARGET).collect();
    for &c in &others {
        let recorded = Index::read(&fixture().join("cameras").join(&rig.cameras[c].name))
            .rows
            .len() as u64;
        let health = o.summary.camera_health[c].as_ref().expect("started");
        assert_eq!(
            (health.frames, health.bad_frames, health.reconnects),
            (recorded, 0, 0),
            "camera {c}: {health:?}"
        );
        assert_eq!(o.summary.camera_frames[c], recorded, "camera {c}");
    }
    assert_eq!(o.summary.lidar.clock_resets, 0, "{:?}", o.summary.lidar);
    assert_cameras_synchronized(o, &others);
}

/// The target camera's published decisions that carry a frame stamped
/// within `range` of the recording (indices into its rows): none may,
/// when those frames cannot be fused.
fn fused_from(o: &Outcome, index: &Index, range: std::ops::Range<usize>) -> usize {
    let clock = o.summary.replay_clock.expect("a replay has a clock");
    let time = |i: usize| clock.map(index.rows[i][2].parse::<u64>().expect("time_ns"));
    // Frame stamps are the recorded times shifted by the replay clock (give
    // or take the stamp's µs rounding); a frame period is 33 ms.
    let (from, to) = (
        time(range.start) - 5_000_000,
        time(range.end - 1) + 5_000_000,
    );
    o.frames
        .iter()
        .flatten()
        .filter(|d| d.camera == TARGET)
        .filter_map(|d| d.frame)
        .filter(|f| (from..=to).contains(&f.time_ns))
        .count()
}

#[test]
fn a_stalled_camera_goes_missing_alone() {
    let _g = serial();
    let cameras = copy_cameras("stall");
    let dir = target_dir(&cameras);
    let mut index = Index::read(&dir);
    // 600 ms without a frame: six scans with nothing to choose from.
    index.rows.drain(30..48);
    index.write(&dir);
    let expected = index.rows.len() as u64;
    let o = run_cameras("stall", cameras.clone());
    assert_eq!(o.summary.camera_frames[TARGET], expected);
    let (_, late, missing) = o.decisions[TARGET];
    assert!(late + missing >= 3, "target: {:?}", o.decisions[TARGET]);
    let health = o.summary.camera_health[TARGET].as_ref().expect("started");
    assert_eq!(health.frames, expected, "{health:?}");
    assert_others_fresh(&o);
    assert_every_scan_accounted(&o.summary);
}

#[test]
fn driver_flagged_frames_are_rejected_and_counted() {
    let _g = serial();
    let cameras = copy_cameras("flagged");
    let dir = target_dir(&cameras);
    let mut index = Index::read(&dir);
    let flagged: Vec<usize> = (10..index.rows.len()).step_by(10).collect();
    for &i in &flagged {
        let f = u32::from_str_radix(index.rows[i][4].trim_start_matches("0x"), 16).unwrap();
        index.rows[i][4] = format!("0x{:08x}", f | FLAG_ERROR);
    }
    index.write(&dir);
    let total = index.rows.len() as u64;
    let o = run_cameras("flagged", cameras.clone());
    let health = o.summary.camera_health[TARGET].as_ref().expect("started");
    assert_eq!(health.bad_frames, flagged.len() as u64, "{health:?}");
    assert_eq!(health.frames, total - flagged.len() as u64, "{health:?}");
    assert_eq!(health.reconnects, 0, "isolated bad frames do not reopen");
    assert_eq!(
        o.summary.camera_frames[TARGET],
        total - flagged.len() as u64
    );
    assert_others_fresh(&o);
    assert_every_scan_accounted(&o.summary);
}

#[test]
fn corrupt_jpegs_are_counted_published_as_missing_and_logged_rate_limited() {
    let _g = serial();
    capture_log();
    let cameras = copy_cameras("corrupt");
    let dir = target_dir(&cameras);
    let mut index = Index::read(&dir);
    let mut rng = FaultRng::new(11);
    // A second of frames that look like JPEGs (start and end markers) but
    // hold noise: they pass capture and fail in the decoder.
    for i in DAMAGED {
        let len: usize = index.rows[i][9].parse().unwrap();
        let mut bytes = vec![0xFF, 0xD8];
        bytes.extend(rng.bytes(len - 4).into_iter().map(|b| b & 0x7F));
        bytes.extend([0xFF, 0xD9]);
        index.replace_frame(&dir, i, &bytes);
    }
    index.write(&dir);
    let mark = captured_log().len();
    let o = run_cameras("corrupt", cameras.clone());
    let health = o.summary.camera_health[TARGET].as_ref().expect("started");
    let decode_errors = o.summary.counters.decode_errors;
    // The noise frames pass capture (they look like JPEGs), and each scan
    // that chose one failed to decode it and sent it out as Missing: no
    // published decision carries one. (How many scans chose one depends on
    // how late frames reached the synchronizer: on a loaded machine most
    // decisions are Missing before any frame is chosen; ~10 when idle.)
    assert_eq!(health.frames, index.rows.len() as u64, "{health:?}");
    let fused = fused_from(&o, &index, DAMAGED);
    assert_eq!(
        fused, 0,
        "{fused} published decisions carry a noise frame ({decode_errors} decode errors, \
         decisions {:?})",
        o.decisions
    );
    // Failures are logged at most once a second (the limiter is per log
    // site, whichever camera failed), and never more often than they
    // happen; the view stage, when on, decodes and logs on its own.
    let log = captured_log()[mark..].to_owned();
    let warnings = |stage: &str| {
        log.lines()
            .filter(|l| l.contains(stage) && l.contains("WARN"))
            .count() as u64
    };
    let (fuse, views) = (warnings("fuse_stage"), warnings("view_stage"));
    let bound = o.summary.elapsed_ns.div_ceil(1_000_000_000) + 1;
    assert!(
        (decode_errors == 0 || fuse + views >= 1) && fuse <= bound.min(decode_errors),
        "{decode_errors} decode errors logged as {fuse} fuse warnings (bound {bound}), \
         {views} view warnings:\n{log}"
    );
    assert_others_fresh(&o);
    assert_every_scan_accounted(&o.summary);
}

#[test]
fn frames_of_the_wrong_size_are_counted_not_fused() {
    let _g = serial();
    let cameras = copy_cameras("size");
    let dir = target_dir(&cameras);
    let mut index = Index::read(&dir);
    let small = small_jpeg(160, 120);
    for i in DAMAGED {
        index.replace_frame(&dir, i, &small);
    }
    index.write(&dir);
    let o = run_cameras("size", cameras.clone());
    let health = o.summary.camera_health[TARGET].as_ref().expect("started");
    let decode_errors = o.summary.counters.decode_errors;
    // As with corrupt JPEGs: captured, or rejected by capture and counted;
    // whichever scans chose one sent it out as Missing, none fused (how
    // many chose one depends on delivery timing).
    assert_eq!(
        health.frames + health.bad_frames,
        index.rows.len() as u64,
        "{health:?}"
    );
    let fused = fused_from(&o, &index, DAMAGED);
    assert_eq!(
        fused, 0,
        "{fused} published decisions carry a 160x120 frame ({decode_errors} decode errors)"
    );
    assert_others_fresh(&o);
    assert_every_scan_accounted(&o.summary);
}

/// A valid grey JPEG of `w`×`h`.
fn small_jpeg(w: u16, h: u16) -> Vec<u8> {
    let pixels: Vec<u8> = (0..usize::from(w) * usize::from(h))
        .map(|i| (i % 251) as u8)
        .collect();
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 90)
        .encode(&pixels, w, h, jpeg_encoder::ColorType::Luma)
        .unwrap();
    out
}

fn mode() -> ModeRequest {
    ModeRequest {
        format: PixelFormat::Mjpeg,
        width: 160,
        height: 120,
        fps: 30,
    }
}

fn settings(name: &str) -> CaptureSettings {
    let mut s = CaptureSettings::new(
        name,
        StampConfig {
            latency_ns: 0,
            exposure_ns: 8_000_000,
        },
    );
    s.backoff = BackoffConfig {
        initial: Duration::from_millis(20),
        max: Duration::from_millis(100),
    };
    s
}

async fn wait_until(what: &str, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplug_and_replug_leave_the_other_camera_streaming() {
    let flags = TIMESTAMP_MONOTONIC | TSTAMP_SRC_SOE;
    let jpeg = small_jpeg(160, 120);
    let (open_a, ctl_a) = sim_camera("/dev/v4l/by-path/sim-a", mode());
    let (open_b, ctl_b) = sim_camera("/dev/v4l/by-path/sim-b", mode());
    let ring_a = Arc::new(FrameRing::new(8, 64 * 1024));
    let ring_b = Arc::new(FrameRing::new(8, 64 * 1024));
    let task_a = CameraTask::new(open_a, settings("a"), ring_a.clone());
    let task_b = CameraTask::new(open_b, settings("b"), ring_b.clone());
    let (health_a, health_b) = (task_a.health(), task_b.health());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let run_a = tokio::spawn(task_a.run(stopped(stop_rx.clone())));
    let run_b = tokio::spawn(task_b.run(stopped(stop_rx)));

    // (driver sequence, stamp) of the next frame.
    let mut clock = (0u32, 1_000_000_000u64);
    let feed = |clock: &mut (u32, u64), both: bool| {
        ctl_b.frame(jpeg.clone(), clock.0, clock.1, flags);
        if both {
            ctl_a.frame(jpeg.clone(), clock.0, clock.1, flags);
        }
        clock.0 += 1;
        clock.1 += 33_333_333;
    };
    for _ in 0..10 {
        feed(&mut clock, true);
    }
    wait_until("10 frames each", || {
        health_a.snapshot().frames == 10 && health_b.snapshot().frames == 10
    })
    .await;
    ctl_a.unplug();
    wait_until("a reconnecting", || {
        health_a.snapshot().state == CameraState::Reconnecting
    })
    .await;
    for _ in 0..10 {
        feed(&mut clock, false);
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    wait_until("b unaffected", || health_b.snapshot().frames == 20).await;
    assert_eq!(health_b.snapshot().state, CameraState::Streaming);
    assert_eq!(health_b.snapshot().reconnects, 0);
    ctl_a.replug();
    wait_until("a reopened", || ctl_a.opens() == 2).await;
    // The reopened stream restarts the driver's numbering.
    clock.0 = 0;
    for _ in 0..5 {
        feed(&mut clock, true);
    }
    wait_until("a streams again", || health_a.snapshot().frames == 15).await;
    let a = health_a.snapshot();
    assert_eq!(a.state, CameraState::Streaming);
    assert!(a.reconnects >= 1, "{a:?}");
    assert_eq!(health_b.snapshot().frames, 25);
    assert!(
        ring_a.latest().is_some_and(|f| f.seq >= 10),
        "numbering continues across the reopen"
    );
    let _ = stop_tx.send(true);
    assert!(run_a.await.unwrap().is_ok());
    assert!(run_b.await.unwrap().is_ok());
}
