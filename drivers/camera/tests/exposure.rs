//! Auto exposure: the simulated device varies the exposure per frame (a drive into a
//! tunnel, [`camera::sim::tunnel_exposure_ns`]) and reports each frame's, as a real camera's
//! exposure control read back at dequeue does. Each stored frame's stamp must be its true
//! exposure midpoint with read-back, and is off by up to half the exposure swing without.
//! And a camera that delivers fewer frames than configured is reported, once.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use camera::sim::{sim_camera, tunnel_exposure_ns};
use camera::timestamp::flags::TIMESTAMP_MONOTONIC;
use camera::{
    CameraEvent, CameraTask, CaptureSettings, FrameRing, ModeRequest, PixelFormat, StampConfig,
};
use common::jpeg_frame;
use tokio::sync::{mpsc, oneshot};

const W: u32 = 64;
const H: u32 = 48;
/// UVC cameras stamp the end of frame: the stamp is exposure end + this (readout, USB).
const READOUT_NS: u64 = 4_000_000;
/// What the rig's `exposure_ms` would say: a daylight-ish guess.
const CONFIGURED_EXPOSURE_NS: u64 = 10_000_000;
const FRAMES: u32 = 90;

fn mode() -> ModeRequest {
    ModeRequest {
        format: PixelFormat::Mjpeg,
        width: W,
        height: H,
        fps: 30,
    }
}

fn settings(read_back: bool) -> CaptureSettings {
    let mut s = CaptureSettings::new(
        "front",
        StampConfig {
            latency_ns: READOUT_NS as i64,
            exposure_ns: CONFIGURED_EXPOSURE_NS,
        },
    );
    s.exposure_read_back = read_back;
    s.stall_timeout = Duration::from_secs(60);
    s
}

async fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Streams [`FRAMES`] frames of the tunnel drive through a capture task and returns, per
/// frame, the stamp minus the true exposure midpoint (ns).
async fn midpoint_errors(read_back: bool) -> Vec<i64> {
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-exposure", mode());
    let ring = Arc::new(FrameRing::new(FRAMES as usize, 16 * 1024));
    let task = CameraTask::new(opener, settings(read_back), ring.clone());
    let health = task.health();
    let (tx, rx) = oneshot::channel::<()>();
    let join = tokio::spawn(task.run(async move {
        let _ = rx.await;
    }));
    let jpeg = jpeg_frame(W, H, 0);
    // True exposure starts 33.3 ms apart (the sensor's frame clock), well in the past of
    // CLOCK_MONOTONIC so no stamp is "from the future".
    let base: u64 = 3_000_000_000;
    let mut truth = Vec::new();
    for i in 0..FRAMES {
        let start = base + u64::from(i) * 33_333_333;
        let exposure = tunnel_exposure_ns(i);
        let stamp = start + exposure + READOUT_NS;
        truth.push(start + exposure / 2);
        ctl.frame_exposed(jpeg.clone(), i, stamp, TIMESTAMP_MONOTONIC, exposure);
    }
    wait_until("all frames", Duration::from_secs(10), || {
        health.snapshot().frames == u64::from(FRAMES)
    })
    .await;
    let _ = tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(5), join).await;
    let mut stamps = Vec::new();
    ring.stamps_into(&mut stamps);
    assert_eq!(stamps.len(), FRAMES as usize);
    stamps
        .iter()
        .zip(&truth)
        .map(|(s, t)| s.time_ns as i64 - *t as i64)
        .collect()
}

fn max_abs(v: &[i64]) -> i64 {
    v.iter().map(|e| e.abs()).max().unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn read_back_exposure_puts_each_stamp_on_its_midpoint() {
    let with = midpoint_errors(true).await;
    let without = midpoint_errors(false).await;
    let (w, wo) = (max_abs(&with), max_abs(&without));
    let mean_wo = without.iter().map(|e| e.abs()).sum::<i64>() / without.len() as i64;
    println!(
        "midpoint error over {FRAMES} frames, exposure 1–30 ms: with read-back max {w} ns; \
         without (configured {} ms) max {wo} ns, mean {mean_wo} ns",
        CONFIGURED_EXPOSURE_NS / 1_000_000
    );
    // Stamps carry microseconds (struct timeval): 1 µs is the floor.
    assert!(w <= 1_000, "with read-back the stamp is off by {w} ns");
    // Half the swing above the configured 10 ms: (30 − 10) / 2 = 10 ms.
    assert!(wo >= 9_000_000, "without read-back only {wo} ns off?");
    assert!(
        mean_wo >= 3_000_000,
        "mean error without read-back {mean_wo} ns"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_slower_than_configured_is_reported_once() {
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-slow", mode());
    let ring = Arc::new(FrameRing::new(8, 16 * 1024));
    let mut s = settings(true);
    s.nominal_fps = Some(30.0);
    let (etx, mut erx) = mpsc::channel(1024);
    let task = CameraTask::new(opener, s, ring).with_events(etx);
    let health = task.health();
    let (tx, rx) = oneshot::channel::<()>();
    let join = tokio::spawn(task.run(async move {
        let _ = rx.await;
    }));
    let jpeg = jpeg_frame(W, H, 0);
    // 15 fps delivered (auto exposure at 66 ms frames) for 45 frames: three windows'
    // worth, one report (the next is a minute away).
    let n = 45u32;
    for i in 0..n {
        let stamp = camera::clock::monotonic_now_ns();
        ctl.frame_exposed(jpeg.clone(), i, stamp, TIMESTAMP_MONOTONIC, 60_000_000);
        tokio::time::sleep(Duration::from_millis(66)).await;
    }
    wait_until("all frames", Duration::from_secs(10), || {
        health.snapshot().frames == u64::from(n)
    })
    .await;
    let _ = tx.send(());
    let _ = tokio::time::timeout(Duration::from_secs(5), join).await;
    let mut low = Vec::new();
    while let Ok(e) = erx.try_recv() {
        if let CameraEvent::FrameRateLow {
            delivered_fps,
            nominal_fps,
            ..
        } = e
        {
            low.push((delivered_fps, nominal_fps));
        }
    }
    assert_eq!(low.len(), 1, "reports: {low:?}");
    let (fps, nominal) = low[0];
    assert_eq!(nominal, 30.0);
    // A loaded machine only makes the gaps longer, never shorter.
    assert!(fps > 5.0 && fps < 16.0, "delivered {fps} fps");
}
