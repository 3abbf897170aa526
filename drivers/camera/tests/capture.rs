//! The capture task above the device seam, driven by the scripted camera and by the replay
//! source with the same frames and the same checks: ring contents, stamps, drops, decode of
//! the chosen frame, and fault handling (bad frames, EINTR/EAGAIN, unplug, stall).

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use camera::capture::{BackoffConfig, HealthSnapshot};
use camera::sim::{sim_camera, SimItem};
use camera::timestamp::flags::{ERROR, TIMESTAMP_MONOTONIC, TSTAMP_SRC_SOE};
use camera::{
    CameraEvent, CameraState, CameraTask, CaptureSettings, FrameMeta, FrameRing, ModeRequest,
    Opener, Pacing, PixelFormat, RecordingWriter, ReplayOpener, ReplayOptions, StampConfig,
    TimeBasis,
};
use common::*;
use tokio::sync::{mpsc, oneshot};

const W: u32 = 160;
const H: u32 = 120;
const FLAGS: u32 = TIMESTAMP_MONOTONIC | TSTAMP_SRC_SOE;
const STAMP: StampConfig = StampConfig {
    latency_ns: 1_500_000,
    exposure_ns: 8_000_000,
};

fn mode() -> ModeRequest {
    ModeRequest {
        format: PixelFormat::Mjpeg,
        width: W,
        height: H,
        fps: 30,
    }
}

fn settings(name: &str) -> CaptureSettings {
    let mut s = CaptureSettings::new(name, STAMP);
    // Only a test about stalls may see one: with 300 ms, a loaded machine
    // (CI) sometimes paused a test that long between its frames and the
    // camera was reopened under it. The stall test sets its own.
    s.stall_timeout = Duration::from_secs(60);
    s.backoff = BackoffConfig {
        initial: Duration::from_millis(10),
        max: Duration::from_millis(40),
    };
    s
}

/// The scripted stream: driver sequence numbers with two gaps (3 and 7 missing).
struct Script {
    frames: Vec<(u32, u64, Vec<u8>)>,
}

fn script() -> Script {
    let base: u64 = 5_000_000_000;
    let frames = (0u32..12)
        .filter(|s| *s != 3 && *s != 7)
        .map(|s| {
            (
                s + 100,
                base + u64::from(s) * 33_333_000,
                jpeg_frame(W, H, s),
            )
        })
        .collect();
    Script { frames }
}

fn expected_time(stamp_ns: u64) -> u64 {
    stamp_ns - STAMP.latency_ns as u64 + STAMP.exposure_ns / 2
}

async fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

struct Running {
    stop: Option<oneshot::Sender<()>>,
    join: tokio::task::JoinHandle<Result<(), camera::task::CaptureError>>,
    health: Arc<camera::CameraHealth>,
    events: mpsc::Receiver<CameraEvent>,
}

impl Running {
    fn health(&self) -> HealthSnapshot {
        self.health.snapshot()
    }

    async fn stop(mut self) -> Vec<CameraEvent> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        let r = tokio::time::timeout(Duration::from_secs(5), self.join)
            .await
            .expect("task stops on shutdown")
            .expect("task did not panic");
        assert!(r.is_ok(), "{r:?}");
        let mut evs = Vec::new();
        while let Ok(e) = self.events.try_recv() {
            evs.push(e);
        }
        evs
    }
}

fn spawn<O: Opener + 'static>(opener: O, s: CaptureSettings, ring: Arc<FrameRing>) -> Running
where
    O::Dev: Send,
{
    let (etx, erx) = mpsc::channel(1024);
    let task = CameraTask::new(opener, s, ring).with_events(etx);
    let health = task.health();
    let (tx, rx) = oneshot::channel::<()>();
    let join = tokio::spawn(task.run(async move {
        let _ = rx.await;
    }));
    Running {
        stop: Some(tx),
        join,
        health,
        events: erx,
    }
}

/// The checks both sources must pass after streaming [`script`].
fn check_ring(ring: &FrameRing, sc: &Script, h: &HealthSnapshot) {
    let mut stamps = Vec::new();
    ring.stamps_into(&mut stamps);
    assert_eq!(stamps.len(), sc.frames.len());
    for (st, (dseq, stamp, _)) in stamps.iter().zip(&sc.frames) {
        assert_eq!(st.time_ns, expected_time(*stamp), "driver seq {dseq}");
        // Extended numbers follow the driver's, from 0 at the first frame.
        assert_eq!(st.seq, u64::from(dseq - 100));
    }
    assert_eq!(h.frames, sc.frames.len() as u64);
    assert_eq!(h.dropped, 2, "sequence gaps 3 and 7");
    assert_eq!(h.bad_frames, 0);
    assert_eq!(h.non_monotonic, 0);
    let after_gap: FrameMeta = ring
        .with_frame(4, |m, _| *m)
        .expect("frame after the first gap");
    assert_eq!(after_gap.dropped_before, 1);
    assert_eq!(after_gap.basis, TimeBasis::Monotonic);
    // The synchronizer's pick: decode it into caller memory and compare with the source.
    let pick = stamps[5];
    let mut scratch = Vec::new();
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    let m = ring.decode_into(pick.seq, &mut scratch, &mut rgb).unwrap();
    let src = pattern(W, H, (m.driver_seq - 100) as u32);
    let mad = mean_abs_diff(&rgb, &src);
    assert!(mad < 4.0, "decoded frame differs from its source: {mad}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_camera_fills_ring_with_stamped_frames() {
    let sc = script();
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-0", mode());
    let ring = Arc::new(FrameRing::new(16, 64 * 1024));
    let run = spawn(opener, settings("front"), ring.clone());
    for (seq, stamp, jpeg) in &sc.frames {
        ctl.frame(jpeg.clone(), *seq, *stamp, FLAGS);
    }
    let n = sc.frames.len() as u64;
    wait_until("all frames", Duration::from_secs(5), || {
        run.health().frames == n
    })
    .await;
    check_ring(&ring, &sc, &run.health());
    assert_eq!(run.health().state, CameraState::Streaming);
    let evs = run.stop().await;
    assert!(evs.contains(&CameraEvent::Opened {
        camera: "front".into()
    }));
    assert!(evs.contains(&CameraEvent::Dropped {
        camera: "front".into(),
        count: 1
    }));
}

fn write_recording(dir: &std::path::Path, sc: &Script) {
    let mut w = RecordingWriter::create(dir, PixelFormat::Mjpeg, W, H).unwrap();
    for (i, (seq, stamp, jpeg)) in sc.frames.iter().enumerate() {
        let meta = FrameMeta {
            seq: i as u64,
            driver_seq: *seq,
            time_ns: expected_time(*stamp),
            basis: TimeBasis::Monotonic,
            driver_ts_ns: *stamp,
            flags: FLAGS,
            arrival_ns: stamp + 20_000_000,
            dropped_before: 0,
            format: PixelFormat::Mjpeg,
            width: W,
            height: H,
            len: jpeg.len(),
        };
        w.write(&meta, jpeg).unwrap();
    }
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hydraview-camera-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_feeds_the_same_ring_and_passes_the_same_checks() {
    let sc = script();
    let dir = tmpdir("replay-afap");
    write_recording(&dir, &sc);
    let ring = Arc::new(FrameRing::new(16, 64 * 1024));
    let opener = ReplayOpener::new(
        &dir,
        ReplayOptions {
            pacing: Pacing::AsFastAsPossible,
            shift_to_now: false,
            first_due_ns: None,
        },
    );
    let run = spawn(opener, settings("front"), ring.clone());
    let n = sc.frames.len() as u64;
    wait_until("replay end", Duration::from_secs(5), || {
        run.health().state == CameraState::Stopped
    })
    .await;
    check_ring(&ring, &sc, &run.health());
    let evs = run.stop().await;
    assert!(evs.contains(&CameraEvent::Stopped {
        camera: "front".into()
    }));
    assert_eq!(ring.len() as u64, n);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A replay on an absolute schedule (`first_due_ns`) that starts late sends
/// the frames already due at once and the rest on time: a slow start
/// delays no frame past its due time (it used to delay every one).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_started_late_catches_up_with_its_schedule() {
    let sc = script();
    let dir = tmpdir("replay-due");
    write_recording(&dir, &sc);
    let ring = Arc::new(FrameRing::new(16, 64 * 1024));
    // Due 200 ms ago: the first six frames (0–167 ms after the first) are late.
    let first_due = camera::clock::monotonic_now_ns() - 200_000_000;
    let opener = ReplayOpener::new(
        &dir,
        ReplayOptions {
            pacing: Pacing::RealTime,
            shift_to_now: false,
            first_due_ns: Some(first_due),
        },
    );
    let run = spawn(opener, settings("front"), ring.clone());
    wait_until("replay end", Duration::from_secs(5), || {
        run.health().state == CameraState::Stopped
    })
    .await;
    let mut stamps = Vec::new();
    ring.stamps_into(&mut stamps);
    assert_eq!(stamps.len(), sc.frames.len());
    let t0 = sc.frames[0].1;
    for (i, s) in stamps.iter().enumerate() {
        let arrival = ring.with_frame(s.seq, |m, _| m.arrival_ns).unwrap();
        let due = first_due + (sc.frames[i].1 - t0);
        // Never before its due time; the late ones right away, the others
        // on time (within a loaded machine's scheduling delay).
        assert!(arrival >= due, "frame {i} came {} ns early", due - arrival);
        if due > first_due + 200_000_000 {
            assert!(
                arrival - due < 100_000_000,
                "frame {i}: {} ms after its due time",
                (arrival - due) / 1_000_000
            );
        }
    }
    run.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_in_real_time_keeps_the_recorded_spacing() {
    let sc = script();
    let dir = tmpdir("replay-rt");
    write_recording(&dir, &sc);
    let ring = Arc::new(FrameRing::new(16, 64 * 1024));
    let opener = ReplayOpener::new(
        &dir,
        ReplayOptions {
            pacing: Pacing::RealTime,
            shift_to_now: true,
            first_due_ns: None,
        },
    );
    let t0 = Instant::now();
    let run = spawn(opener, settings("front"), ring.clone());
    wait_until("replay end", Duration::from_secs(5), || {
        run.health().state == CameraState::Stopped
    })
    .await;
    let elapsed = t0.elapsed();
    // First to last recorded frame: 11 × 33.333 ms = 366.7 ms.
    assert!(elapsed >= Duration::from_millis(360), "{elapsed:?}");
    assert!(elapsed < Duration::from_millis(1500), "{elapsed:?}");
    let mut stamps = Vec::new();
    ring.stamps_into(&mut stamps);
    assert_eq!(stamps.len(), sc.frames.len());
    // Shifted to now: stamps keep their spacing (to the µs of a timeval).
    let d = stamps[1].time_ns as i64 - stamps[0].time_ns as i64;
    assert!((d - 33_333_000).abs() <= 1_000, "{d}");
    let now = camera::clock::monotonic_now_ns();
    assert!(stamps[0].time_ns < now && now - stamps[0].time_ns < 5_000_000_000);
    // Arrivals follow the pacing.
    let first = ring.with_frame(stamps[0].seq, |m, _| m.arrival_ns).unwrap();
    let last = ring.with_frame(stamps[9].seq, |m, _| m.arrival_ns).unwrap();
    let span = last - first;
    assert!((360_000_000..600_000_000).contains(&span), "{span}");
    run.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_frames_and_transient_errors_are_skipped_and_counted() {
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-1", mode());
    let ring = Arc::new(FrameRing::new(8, 64 * 1024));
    let run = spawn(opener, settings("left"), ring.clone());
    let good = jpeg_frame(W, H, 0);
    ctl.frame(good.clone(), 0, 1_000_000_000, FLAGS);
    ctl.push(SimItem::Errno(libc::EINTR));
    ctl.frame(good.clone(), 1, 1_033_000_000, FLAGS | ERROR);
    ctl.push(SimItem::Errno(libc::EAGAIN));
    let mut cut = good.clone();
    cut.truncate(good.len() / 2);
    ctl.frame(cut, 2, 1_066_000_000, FLAGS);
    ctl.frame(good.clone(), 3, 1_100_000_000, FLAGS);
    wait_until("good frames", Duration::from_secs(5), || {
        run.health().frames == 2
    })
    .await;
    let h = run.health();
    assert_eq!(h.bad_frames, 2);
    assert_eq!(h.dropped, 0, "bad frames are not drops");
    assert_eq!(h.reconnects, 0, "EINTR/EAGAIN do not reopen");
    assert!(h.last_error.unwrap_or_default().contains("corrupt"));
    assert_eq!(ctl.opens(), 1);
    let evs = run.stop().await;
    let bad = evs
        .iter()
        .filter(|e| matches!(e, CameraEvent::BadFrame { .. }))
        .count();
    assert_eq!(bad, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplugged_camera_is_reopened_when_it_comes_back() {
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-2", mode());
    let ring = Arc::new(FrameRing::new(8, 64 * 1024));
    let run = spawn(opener, settings("rear"), ring.clone());
    let jpeg = jpeg_frame(W, H, 0);
    ctl.frame(jpeg.clone(), 40, 2_000_000_000, FLAGS);
    wait_until("first frame", Duration::from_secs(5), || {
        run.health().frames == 1
    })
    .await;
    ctl.unplug();
    wait_until("lost", Duration::from_secs(5), || {
        run.health().state == CameraState::Reconnecting
    })
    .await;
    // Several failed opens (ENOENT) with backoff while unplugged.
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert_eq!(ctl.opens(), 1);
    ctl.replug();
    wait_until("reopened", Duration::from_secs(5), || ctl.opens() == 2).await;
    // The new stream restarts the driver's numbering at 0.
    ctl.frame(jpeg.clone(), 0, 2_500_000_000, FLAGS);
    wait_until("frame after replug", Duration::from_secs(5), || {
        run.health().frames == 2
    })
    .await;
    let latest = ring.latest().unwrap();
    assert_eq!(latest.driver_seq, 0);
    assert!(
        latest.seq > 0,
        "extended numbering keeps increasing across the reopen"
    );
    assert_eq!(run.health().state, CameraState::Streaming);
    assert!(run.health().reconnects >= 2, "{:?}", run.health());
    let evs = run.stop().await;
    assert!(evs
        .iter()
        .any(|e| matches!(e, CameraEvent::Lost { reason, .. } if reason.contains("device gone"))));
    let delays: Vec<Duration> = evs
        .iter()
        .filter_map(|e| match e {
            CameraEvent::Reopening { delay, .. } => Some(*delay),
            _ => None,
        })
        .collect();
    assert!(delays.len() >= 3, "{delays:?}");
    assert!(
        delays.windows(2).all(|w| w[1] >= w[0]),
        "backoff grows: {delays:?}"
    );
    assert!(delays.iter().all(|d| *d <= Duration::from_millis(40)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_camera_is_reopened_and_others_never_notice() {
    let (stall_opener, stall_ctl) = sim_camera("/dev/v4l/by-path/sim-3", mode());
    let (ok_opener, ok_ctl) = sim_camera("/dev/v4l/by-path/sim-4", mode());
    let stall_ring = Arc::new(FrameRing::new(8, 64 * 1024));
    let ok_ring = Arc::new(FrameRing::new(64, 64 * 1024));
    let mut s = settings("stalls");
    s.stall_timeout = Duration::from_millis(100);
    let stalled = spawn(stall_opener, s, stall_ring.clone());
    let healthy = spawn(ok_opener, settings("healthy"), ok_ring.clone());
    let jpeg = jpeg_frame(W, H, 2);
    stall_ctl.frame(jpeg.clone(), 0, 1_000_000_000, FLAGS);
    // The healthy camera streams 30 frames at ~100 fps while the other stalls.
    for i in 0..30u32 {
        ok_ctl.frame(
            jpeg.clone(),
            i,
            1_000_000_000 + u64::from(i) * 33_333_000,
            FLAGS,
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    wait_until("healthy frames", Duration::from_secs(5), || {
        healthy.health().frames == 30
    })
    .await;
    wait_until("stall reopen", Duration::from_secs(5), || {
        stall_ctl.opens() >= 2
    })
    .await;
    let h = healthy.health();
    assert_eq!((h.dropped, h.bad_frames, h.reconnects), (0, 0, 0));
    assert_eq!(h.state, CameraState::Streaming);
    assert!(stalled
        .health()
        .last_error
        .unwrap_or_default()
        .contains("no frame for 100 ms"));
    let evs = stalled.stop().await;
    assert!(evs.iter().any(|e| matches!(e, CameraEvent::Lost { .. })));
    healthy.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn persistent_bad_frames_reopen_the_device() {
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-5", mode());
    let ring = Arc::new(FrameRing::new(8, 64 * 1024));
    let mut s = settings("front-right");
    s.max_bad_frames = 3;
    let run = spawn(opener, s, ring.clone());
    for i in 0..3u32 {
        ctl.frame(
            vec![0xFF, 0xD8, 1, 2, 3],
            i,
            1_000_000_000 + u64::from(i),
            FLAGS,
        );
    }
    wait_until("reopen", Duration::from_secs(5), || ctl.opens() >= 2).await;
    assert_eq!(run.health().bad_frames, 3);
    assert!(run
        .health()
        .last_error
        .unwrap_or_default()
        .contains("3 bad frames in a row"));
    run.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unworkable_config_ends_the_task_with_an_error() {
    let ring = Arc::new(FrameRing::new(4, 1024));
    let opener = ReplayOpener::new(
        tmpdir("missing"),
        ReplayOptions {
            pacing: Pacing::AsFastAsPossible,
            shift_to_now: false,
            first_due_ns: None,
        },
    );
    let task = CameraTask::new(opener, settings("ghost"), ring);
    let health = task.health();
    let r = tokio::time::timeout(Duration::from_secs(2), task.run(std::future::pending()))
        .await
        .expect("gives up at once");
    let msg = r.unwrap_err().to_string();
    assert!(msg.contains("ghost") && msg.contains("frames.csv"), "{msg}");
    assert_eq!(health.snapshot().state, CameraState::Failed);
}
