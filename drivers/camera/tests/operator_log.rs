//! What the operator reads about a camera that is not plugged in: the real capture task,
//! with its default backoff, on tokio's paused clock (ten virtual seconds run in
//! milliseconds), its log captured from `tracing`.

use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use camera::sim::sim_camera;
use camera::{CameraTask, CaptureSettings, FrameRing, ModeRequest, PixelFormat, StampConfig};
use tokio::sync::oneshot;

/// Everything logged, as text.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap_or_else(|p| p.into_inner())).into_owned()
    }
}

#[tokio::test(start_paused = true)]
async fn a_camera_missing_for_ten_seconds_yields_at_most_two_warnings() {
    let captured = Captured::default();
    let writer = captured.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .with_max_level(tracing::Level::DEBUG)
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);

    let mode = ModeRequest {
        format: PixelFormat::Mjpeg,
        width: 160,
        height: 120,
        fps: 30,
    };
    let (opener, ctl) = sim_camera("/dev/v4l/by-path/sim-missing", mode);
    ctl.unplug();
    // The shipped settings: the default backoff (100 ms doubling to 5 s).
    let settings = CaptureSettings::new(
        "front",
        StampConfig {
            latency_ns: 0,
            exposure_ns: 8_000_000,
        },
    );
    let task = CameraTask::new(opener, settings, Arc::new(FrameRing::new(4, 1024)));
    let health = task.health();
    let (stop, stopped) = oneshot::channel::<()>();
    let join = tokio::spawn(task.run(async move {
        let _ = stopped.await;
    }));
    tokio::time::sleep(Duration::from_secs(10)).await;
    let _ = stop.send(());
    join.await
        .expect("no panic")
        .expect("a missing camera is no error");

    let text = captured.text();
    let retries = health.snapshot().reconnects;
    assert!(retries >= 6, "the task kept retrying: {retries}\n{text}");
    let warnings: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("front"))
        .collect();
    assert!(
        (1..=2).contains(&warnings.len()),
        "{} warnings for {retries} retries:\n{text}",
        warnings.len()
    );
    assert!(
        warnings[0].contains("gone") && warnings[0].contains("sim-missing"),
        "{}",
        warnings[0]
    );
    // Every retry is still there for whoever turns on debug.
    let debug = text
        .lines()
        .filter(|l| l.contains("DEBUG") && l.contains("device gone"))
        .count();
    assert!(debug as u64 >= retries, "{debug} debug lines\n{text}");
}
