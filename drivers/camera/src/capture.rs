//! The pure part of capture: judge each dequeued buffer, stamp it, count drops, and decide
//! when a camera must be reopened. No I/O and no clock: the arrival time is passed in.

use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use crate::decode::mjpeg_looks_complete;
use crate::device::RawBuffer;
use crate::format::{ModeRequest, PixelFormat};
use crate::frame::FrameMeta;
use crate::sequence::{SeqStep, StreamSequence};
use crate::timestamp::{
    flags, timeval_ns, StampConfig, TimeBasis, TimestampError, TimestampMapper,
};

/// Why a dequeued buffer was not stored.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameFault {
    /// The driver flagged the buffer `V4L2_BUF_FLAG_ERROR`.
    #[error("frame {seq}: driver flagged the buffer as corrupt (V4L2_BUF_FLAG_ERROR)")]
    ErrorFlag {
        /// Driver sequence number.
        seq: u32,
    },
    /// The bytes are not a plausible frame (empty, short, truncated JPEG).
    #[error("frame {seq}: corrupt data: {reason}")]
    Corrupt {
        /// Driver sequence number.
        seq: u32,
        /// What is wrong.
        reason: String,
    },
    /// The timestamp cannot be mapped.
    #[error("frame {seq}: {source}")]
    Timestamp {
        /// Driver sequence number.
        seq: u32,
        /// Why.
        source: TimestampError,
    },
}

/// Per-camera capture policy.
#[derive(Debug, Clone)]
pub struct CaptureSettings {
    /// Camera name (for events and messages).
    pub name: String,
    /// Stamp latency and exposure.
    pub stamp: StampConfig,
    /// No frame for this long while streaming → the camera is reopened.
    pub stall_timeout: Duration,
    /// This many bad frames in a row → the camera is reopened.
    pub max_bad_frames: u32,
    /// Reconnect delays.
    pub backoff: BackoffConfig,
    /// Use the exposure the device reports per frame ([`RawBuffer::exposure_ns`]) for that
    /// frame's midpoint (on by default; off only to measure what it is worth).
    pub exposure_read_back: bool,
    /// The frame rate asked for; a delivered rate below [`FrameRateWatch`]'s threshold of
    /// it is reported. `None` watches nothing.
    pub nominal_fps: Option<f64>,
}

impl CaptureSettings {
    /// Defaults for a 30 fps webcam: 1 s stall timeout (30 frame times), reopen after
    /// 10 bad frames in a row, backoff 100 ms doubling to 5 s.
    pub fn new(name: impl Into<String>, stamp: StampConfig) -> Self {
        Self {
            name: name.into(),
            stamp,
            stall_timeout: Duration::from_secs(1),
            max_bad_frames: 10,
            backoff: BackoffConfig::default(),
            exposure_read_back: true,
            nominal_fps: None,
        }
    }
}

/// Stamps and judges buffers of one camera across reopens.
#[derive(Debug)]
pub struct CaptureCore {
    settings: CaptureSettings,
    mapper: TimestampMapper,
    seq: StreamSequence,
    bad_in_a_row: u32,
}

/// What the loop should do after a bad frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadFrameAction {
    /// Skip it and carry on.
    Skip,
    /// Too many in a row: reopen the device.
    Reopen,
}

impl CaptureCore {
    /// A core for one camera.
    pub fn new(settings: CaptureSettings) -> Self {
        Self {
            mapper: TimestampMapper::new(settings.stamp),
            settings,
            seq: StreamSequence::new(),
            bad_in_a_row: 0,
        }
    }

    /// The settings.
    pub fn settings(&self) -> &CaptureSettings {
        &self.settings
    }

    /// A (re)opened device starts a new stream: new sequence numbering, new clock offset,
    /// and the exposure it reports (if any) replaces the configured one.
    pub fn new_stream(&mut self, reported_exposure_ns: Option<u64>) {
        self.seq.new_stream();
        let mut stamp = self.settings.stamp;
        if let Some(e) = reported_exposure_ns {
            stamp.exposure_ns = e;
        }
        self.mapper = TimestampMapper::new(stamp);
        self.bad_in_a_row = 0;
    }

    /// Frames dropped (sequence gaps) over the camera's life.
    pub fn dropped_total(&self) -> u64 {
        self.seq.dropped_total()
    }

    /// Judge and stamp one buffer dequeued at `arrival_ns` (CLOCK_MONOTONIC).
    pub fn on_buffer(
        &mut self,
        raw: &RawBuffer<'_>,
        mode: ModeRequest,
        arrival_ns: u64,
    ) -> Result<FrameMeta, FrameFault> {
        // Every buffer, good or bad, advances the sequence so that a bad frame is not also
        // counted as a drop.
        let (step, seq) = self.seq.observe(raw.sequence);
        let dropped_before = match step {
            SeqStep::Next { dropped } => dropped,
            SeqStep::First | SeqStep::Restart => 0,
        };
        let result = self.judge(raw, mode, arrival_ns, seq, dropped_before);
        match result {
            Ok(_) => self.bad_in_a_row = 0,
            Err(_) => self.bad_in_a_row = self.bad_in_a_row.saturating_add(1),
        }
        result
    }

    /// After a bad frame: skip it, or reopen when they keep coming.
    pub fn bad_frame_action(&self) -> BadFrameAction {
        if self.bad_in_a_row >= self.settings.max_bad_frames.max(1) {
            BadFrameAction::Reopen
        } else {
            BadFrameAction::Skip
        }
    }

    fn judge(
        &mut self,
        raw: &RawBuffer<'_>,
        mode: ModeRequest,
        arrival_ns: u64,
        seq: u64,
        dropped_before: u32,
    ) -> Result<FrameMeta, FrameFault> {
        let dseq = raw.sequence;
        if raw.flags & flags::ERROR != 0 {
            return Err(FrameFault::ErrorFlag { seq: dseq });
        }
        let corrupt = |reason: String| FrameFault::Corrupt { seq: dseq, reason };
        match mode.format {
            PixelFormat::Mjpeg => {
                if !mjpeg_looks_complete(raw.bytes) {
                    return Err(corrupt(format!(
                        "{} bytes without JPEG start/end markers",
                        raw.bytes.len()
                    )));
                }
            }
            PixelFormat::Yuyv => {
                let need = mode.width as usize * mode.height as usize * 2;
                if raw.bytes.len() < need {
                    return Err(corrupt(format!(
                        "{} bytes, {}x{} YUYV needs {need}",
                        raw.bytes.len(),
                        mode.width,
                        mode.height
                    )));
                }
            }
        }
        // The frame's own exposure when the device reported it (auto exposure), unless
        // read-back is off; else the configured one.
        let exposure = raw.exposure_ns.filter(|_| self.settings.exposure_read_back);
        let time = self
            .mapper
            .map_with_exposure(raw.sec, raw.usec, raw.flags, arrival_ns, exposure)
            .map_err(|source| FrameFault::Timestamp { seq: dseq, source })?;
        let driver_ts_ns = timeval_ns(raw.sec, raw.usec)
            .ok()
            .and_then(|v| u64::try_from(v).ok())
            .unwrap_or(0);
        Ok(FrameMeta {
            seq,
            driver_seq: dseq,
            time_ns: time.mono_ns,
            basis: time.basis,
            driver_ts_ns,
            flags: raw.flags,
            arrival_ns,
            dropped_before,
            format: mode.format,
            width: mode.width,
            height: mode.height,
            len: raw.bytes.len(),
        })
    }
}

/// Frames over which the delivered rate is measured: one second at 30 fps, long enough
/// that scheduling jitter of the arrival times averages out.
pub const RATE_WINDOW_FRAMES: usize = 30;

/// A delivered rate below this fraction of the nominal one is reported (auto exposure
/// lengthening frames in the dark halves it; jitter never costs 10 %).
pub const RATE_LOW_FRACTION: f64 = 0.9;

/// At most one low-rate report per this long, per camera.
pub const RATE_REPORT_INTERVAL_NS: u64 = 60_000_000_000;

/// Watches the frame rate a camera actually delivers (pure: fed each stored frame's
/// arrival time). Auto exposure may lengthen the frame interval beyond the configured
/// rate (UVC's "exposure priority"); the synchronizer's choice of frames then gets worse,
/// and the operator should know.
#[derive(Debug, Clone)]
pub struct FrameRateWatch {
    nominal_fps: f64,
    arrivals: [u64; RATE_WINDOW_FRAMES],
    filled: usize,
    next: usize,
    last_report_ns: Option<u64>,
}

/// A delivered frame rate below the configured one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowFrameRate {
    /// Frames per second over the last [`RATE_WINDOW_FRAMES`] frames.
    pub delivered_fps: f64,
    /// The configured rate.
    pub nominal_fps: f64,
}

impl FrameRateWatch {
    /// A watch for a camera configured at `nominal_fps`.
    pub fn new(nominal_fps: f64) -> Self {
        Self {
            nominal_fps,
            arrivals: [0; RATE_WINDOW_FRAMES],
            filled: 0,
            next: 0,
            last_report_ns: None,
        }
    }

    /// Forget the window (a new stream starts).
    pub fn reset(&mut self) {
        self.filled = 0;
        self.next = 0;
    }

    /// One stored frame arrived at `arrival_ns`; returns a report when the window's rate
    /// is below [`RATE_LOW_FRACTION`] of nominal and none was given for
    /// [`RATE_REPORT_INTERVAL_NS`].
    pub fn on_frame(&mut self, arrival_ns: u64) -> Option<LowFrameRate> {
        self.arrivals[self.next] = arrival_ns;
        self.next = (self.next + 1) % RATE_WINDOW_FRAMES;
        self.filled = (self.filled + 1).min(RATE_WINDOW_FRAMES);
        if self.filled < RATE_WINDOW_FRAMES {
            return None;
        }
        // `next` now indexes the oldest arrival of the full window.
        let oldest = self.arrivals[self.next];
        let span = arrival_ns.checked_sub(oldest).filter(|&s| s > 0)?;
        let delivered_fps = (RATE_WINDOW_FRAMES - 1) as f64 * 1e9 / span as f64;
        if delivered_fps >= self.nominal_fps * RATE_LOW_FRACTION {
            return None;
        }
        if self
            .last_report_ns
            .is_some_and(|t| arrival_ns.saturating_sub(t) < RATE_REPORT_INTERVAL_NS)
        {
            return None;
        }
        self.last_report_ns = Some(arrival_ns);
        Some(LowFrameRate {
            delivered_fps,
            nominal_fps: self.nominal_fps,
        })
    }
}

/// Reconnect delay policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackoffConfig {
    /// First delay.
    pub initial: Duration,
    /// Largest delay.
    pub max: Duration,
}

impl Default for BackoffConfig {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
        }
    }
}

/// Exponential backoff: initial, ×2 each failure, capped; reset after a good frame.
#[derive(Debug, Clone)]
pub struct Backoff {
    cfg: BackoffConfig,
    next: Duration,
    attempts: u32,
}

impl Backoff {
    /// At the initial delay.
    pub fn new(cfg: BackoffConfig) -> Self {
        Self {
            next: cfg.initial,
            cfg,
            attempts: 0,
        }
    }

    /// The delay before the next attempt; doubles the one after.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next.min(self.cfg.max);
        self.next = (self.next * 2).min(self.cfg.max);
        self.attempts += 1;
        d
    }

    /// Attempts since the last reset.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// The camera works again.
    pub fn reset(&mut self) {
        self.next = self.cfg.initial;
        self.attempts = 0;
    }
}

/// A camera's state as others see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CameraState {
    /// Opening for the first time.
    Starting = 0,
    /// Frames are arriving.
    Streaming = 1,
    /// Lost; waiting to reopen.
    Reconnecting = 2,
    /// Stopped (shutdown or end of recording).
    Stopped = 3,
    /// Gave up: the configuration cannot work (unsupported mode, not a camera).
    Failed = 4,
}

/// Shared, lock-free counters of one camera, updated by its task.
#[derive(Debug, Default)]
pub struct CameraHealth {
    state: AtomicU8,
    frames: AtomicU64,
    dropped: AtomicU64,
    bad_frames: AtomicU64,
    reconnects: AtomicU64,
    non_monotonic: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// A copy of [`CameraHealth`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HealthSnapshot {
    /// State.
    pub state: CameraState,
    /// Frames stored in the ring.
    pub frames: u64,
    /// Frames lost (sequence gaps).
    pub dropped: u64,
    /// Frames rejected (error flag, corrupt, bad timestamp).
    pub bad_frames: u64,
    /// Times the device was reopened.
    pub reconnects: u64,
    /// Frames whose time was not a monotonic driver stamp (mapped or arrival).
    pub non_monotonic: u64,
    /// The last fault, as text.
    pub last_error: Option<String>,
}

impl CameraHealth {
    /// Set the state.
    pub fn set_state(&self, s: CameraState) {
        self.state.store(s as u8, Ordering::Relaxed);
    }

    /// Count a stored frame.
    pub fn frame(&self, meta: &FrameMeta, dropped_total: u64) {
        self.frames.fetch_add(1, Ordering::Relaxed);
        self.dropped.store(dropped_total, Ordering::Relaxed);
        if meta.basis != TimeBasis::Monotonic {
            self.non_monotonic.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Count a rejected frame.
    pub fn bad_frame(&self, fault: &FrameFault) {
        self.bad_frames.fetch_add(1, Ordering::Relaxed);
        self.error(fault.to_string());
    }

    /// Count a reopen.
    pub fn reconnect(&self) {
        self.reconnects.fetch_add(1, Ordering::Relaxed);
    }

    /// Remember a fault.
    pub fn error(&self, msg: String) {
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(msg);
    }

    /// A copy of everything.
    pub fn snapshot(&self) -> HealthSnapshot {
        let state = match self.state.load(Ordering::Relaxed) {
            1 => CameraState::Streaming,
            2 => CameraState::Reconnecting,
            3 => CameraState::Stopped,
            4 => CameraState::Failed,
            _ => CameraState::Starting,
        };
        HealthSnapshot {
            state,
            frames: self.frames.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            bad_frames: self.bad_frames.load(Ordering::Relaxed),
            reconnects: self.reconnects.load(Ordering::Relaxed),
            non_monotonic: self.non_monotonic.load(Ordering::Relaxed),
            last_error: self
                .last_error
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone(),
        }
    }
}

/// Something a camera task reports.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraEvent {
    /// The device was opened and streams.
    Opened {
        /// Camera name.
        camera: String,
    },
    /// Frames were lost (sequence gap).
    Dropped {
        /// Camera name.
        camera: String,
        /// How many.
        count: u32,
    },
    /// A frame was rejected.
    BadFrame {
        /// Camera name.
        camera: String,
        /// Why.
        reason: String,
    },
    /// The device failed (unplugged, I/O error, stalled, open failed).
    Lost {
        /// Camera name.
        camera: String,
        /// Why.
        reason: String,
    },
    /// Waiting before the next open attempt.
    Reopening {
        /// Camera name.
        camera: String,
        /// Attempt number since the last good frame.
        attempt: u32,
        /// The delay.
        delay: Duration,
    },
    /// The task ended: shutdown or end of recording.
    Stopped {
        /// Camera name.
        camera: String,
    },
    /// The camera delivers fewer frames than configured (auto exposure lengthening
    /// frames, USB bandwidth); reported at most once a minute.
    FrameRateLow {
        /// Camera name.
        camera: String,
        /// Frames per second delivered over the last second or so.
        delivered_fps: f64,
        /// The configured rate.
        nominal_fps: f64,
    },
    /// The task gave up on a configuration that cannot work.
    Failed {
        /// Camera name.
        camera: String,
        /// Why.
        reason: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timestamp::flags::*;

    fn mode(format: PixelFormat) -> ModeRequest {
        ModeRequest {
            format,
            width: 4,
            height: 2,
            fps: 30,
        }
    }

    fn raw(bytes: &[u8], sequence: u32, flags: u32) -> RawBuffer<'_> {
        RawBuffer {
            bytes,
            sequence,
            sec: 10,
            usec: sequence as i64 * 33_333,
            flags,
            exposure_ns: None,
        }
    }

    const JPEGISH: &[u8] = &[0xFF, 0xD8, 0, 0, 0xFF, 0xD9];
    const MONO_SOE: u32 = TIMESTAMP_MONOTONIC | TSTAMP_SRC_SOE;

    #[test]
    fn stamps_and_counts_drops() {
        let mut core = CaptureCore::new(CaptureSettings::new(
            "front",
            StampConfig {
                latency_ns: 0,
                exposure_ns: 10_000_000,
            },
        ));
        let m = mode(PixelFormat::Mjpeg);
        let a = core
            .on_buffer(&raw(JPEGISH, 5, MONO_SOE), m, 11_000_000_000)
            .unwrap();
        assert_eq!(a.time_ns, 10_000_000_000 + 5 * 33_333_000 + 5_000_000);
        assert_eq!((a.seq, a.dropped_before), (0, 0));
        let b = core
            .on_buffer(&raw(JPEGISH, 8, MONO_SOE), m, 11_000_000_000)
            .unwrap();
        assert_eq!((b.seq, b.dropped_before, b.driver_seq), (3, 2, 8));
        assert_eq!(b.time_ns, 10_000_000_000 + 8 * 33_333_000 + 5_000_000);
        assert_eq!(b.driver_ts_ns, 10_000_000_000 + 8 * 33_333_000);
        assert_eq!(core.dropped_total(), 2);
    }

    #[test]
    fn rejects_bad_frames_and_asks_for_reopen_when_they_persist() {
        let mut s = CaptureSettings::new("left", StampConfig::default());
        s.max_bad_frames = 3;
        let mut core = CaptureCore::new(s);
        let m = mode(PixelFormat::Mjpeg);
        let e = core
            .on_buffer(&raw(JPEGISH, 1, MONO_SOE | ERROR), m, 11_000_000_000)
            .unwrap_err();
        assert_eq!(e, FrameFault::ErrorFlag { seq: 1 });
        assert_eq!(core.bad_frame_action(), BadFrameAction::Skip);
        let truncated = &JPEGISH[..4];
        assert!(matches!(
            core.on_buffer(&raw(truncated, 2, MONO_SOE), m, 11_000_000_000),
            Err(FrameFault::Corrupt { seq: 2, .. })
        ));
        assert!(core
            .on_buffer(&raw(&[], 3, MONO_SOE), m, 11_000_000_000)
            .is_err());
        assert_eq!(core.bad_frame_action(), BadFrameAction::Reopen);
        // Bad frames are not also counted as drops.
        assert!(core
            .on_buffer(&raw(JPEGISH, 4, MONO_SOE), m, 11_000_000_000)
            .is_ok());
        assert_eq!(core.dropped_total(), 0);
        assert_eq!(core.bad_frame_action(), BadFrameAction::Skip);
        // Short YUYV.
        let y = mode(PixelFormat::Yuyv);
        assert!(matches!(
            core.on_buffer(&raw(&[0; 15], 5, MONO_SOE), y, 11_000_000_000),
            Err(FrameFault::Corrupt { .. })
        ));
        assert!(core
            .on_buffer(&raw(&[0; 16], 6, MONO_SOE), y, 11_000_000_000)
            .is_ok());
    }

    #[test]
    fn reopened_stream_keeps_numbers_increasing_and_uses_reported_exposure() {
        let mut core = CaptureCore::new(CaptureSettings::new(
            "rear",
            StampConfig {
                latency_ns: 0,
                exposure_ns: 10_000_000,
            },
        ));
        let m = mode(PixelFormat::Mjpeg);
        core.on_buffer(&raw(JPEGISH, 10, MONO_SOE), m, 20_000_000_000)
            .unwrap();
        core.new_stream(Some(2_000_000));
        let f = core
            .on_buffer(&raw(JPEGISH, 0, MONO_SOE), m, 20_000_000_000)
            .unwrap();
        assert_eq!(f.seq, 1);
        assert_eq!(f.time_ns, 10_000_000_000 + 1_000_000);
    }

    #[test]
    fn backoff_doubles_caps_and_resets() {
        let mut b = Backoff::new(BackoffConfig {
            initial: Duration::from_millis(100),
            max: Duration::from_millis(350),
        });
        let d: Vec<u64> = (0..4).map(|_| b.next_delay().as_millis() as u64).collect();
        assert_eq!(d, vec![100, 200, 350, 350]);
        assert_eq!(b.attempts(), 4);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
    }

    #[test]
    fn frame_rate_watch_reports_a_slow_camera_once_a_minute() {
        let mut w = FrameRateWatch::new(30.0);
        // At the configured rate (with ±3 ms jitter): nothing.
        let mut t = 1_000_000_000u64;
        for i in 0..200u64 {
            t += 33_333_333 + (i % 3) * 3_000_000 - 3_000_000;
            assert_eq!(w.on_frame(t), None, "frame {i}");
        }
        // 20 fps: reported as soon as the window's rate falls under 27 fps…
        let mut reports = Vec::new();
        for _ in 0..(20 * 120) {
            t += 50_000_000;
            if let Some(r) = w.on_frame(t) {
                reports.push((t, r));
            }
        }
        // …then again a minute later: 120 s → 2 reports.
        assert_eq!(reports.len(), 2, "{reports:?}");
        let first = reports[0].1.delivered_fps;
        assert!(first > 19.5 && first < 27.0, "{first}");
        assert!((reports[1].1.delivered_fps - 20.0).abs() < 0.5);
        assert!(reports[1].0 - reports[0].0 >= RATE_REPORT_INTERVAL_NS);
        // 28 fps is within the tolerance.
        let mut w = FrameRateWatch::new(30.0);
        for _ in 0..100 {
            t += 35_700_000;
            assert_eq!(w.on_frame(t), None);
        }
    }
}
