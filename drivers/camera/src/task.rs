//! One capture task per camera: wait on the device fd with tokio's `AsyncFd`, drain every
//! ready buffer into the ring, and survive faults by reopening with backoff.
//!
//! Each camera has its own task, its own device and its own ring; a fault in one is handled
//! entirely inside its task, so the other cameras never notice. Dequeue happens on the
//! reactor wakeup itself (no thread hop), and the stamp comes from the driver, so the task's
//! scheduling delay only shows in `arrival_ns`, never in `time_ns` for monotonic stamps.

use std::future::Future;
use std::os::fd::{AsRawFd, RawFd};
use std::sync::Arc;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::sync::mpsc;

use crate::capture::{
    Backoff, BadFrameAction, CameraEvent, CameraHealth, CameraState, CaptureCore, CaptureSettings,
    FrameRateWatch,
};
use crate::clock::monotonic_now_ns;
use crate::device::{Device, Opener};
use crate::error::{OpenError, Recovery};
use crate::ring::FrameRing;
use sensor_log::{Condition, SensorLog};

/// Why a camera task ended with an error.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The configuration cannot work (unsupported mode, not a capture device, bad recording).
    #[error("camera {camera}: {source}")]
    Config {
        /// Camera name.
        camera: String,
        /// Why.
        source: OpenError,
    },
}

/// A device fd as tokio sees it; the device owns and closes the fd.
struct FdRef(RawFd);

impl AsRawFd for FdRef {
    fn as_raw_fd(&self) -> RawFd {
        self.0
    }
}

/// Everything a camera task touches besides its device.
pub struct CameraTask<O: Opener> {
    opener: O,
    core: CaptureCore,
    ring: Arc<FrameRing>,
    health: Arc<CameraHealth>,
    events: Option<mpsc::Sender<CameraEvent>>,
    /// Which of its events reach the log: changes once, reminders per minute.
    log: SensorLog,
    /// The log's epoch. tokio's clock: the same monotonic time in a run, and
    /// the virtual one in a test with paused time.
    started: tokio::time::Instant,
    rate: Option<FrameRateWatch>,
}

enum StreamEnd {
    Fault(String),
    Finished,
    Shutdown,
}

/// Frames drained in one go before yielding to other tasks (matters for a replay paced as
/// fast as possible, which is always ready).
const DRAIN_BUDGET: u32 = 16;

impl<O: Opener> CameraTask<O> {
    /// A task that opens with `opener` and fills `ring`.
    pub fn new(opener: O, settings: CaptureSettings, ring: Arc<FrameRing>) -> Self {
        Self {
            opener,
            rate: settings.nominal_fps.map(FrameRateWatch::new),
            core: CaptureCore::new(settings),
            ring,
            health: Arc::new(CameraHealth::default()),
            events: None,
            log: SensorLog::default(),
            started: tokio::time::Instant::now(),
        }
    }

    /// Report events on `tx` (never blocks: events are dropped when the channel is full).
    pub fn with_events(mut self, tx: mpsc::Sender<CameraEvent>) -> Self {
        self.events = Some(tx);
        self
    }

    /// The counters this task updates.
    pub fn health(&self) -> Arc<CameraHealth> {
        self.health.clone()
    }

    fn name(&self) -> String {
        self.core.settings().name.clone()
    }

    fn emit(&mut self, ev: CameraEvent) {
        let now = self.started.elapsed();
        let line = match &ev {
            CameraEvent::Opened { .. } => self.log.observe(Condition::Up, "", now),
            CameraEvent::Lost { reason, .. } => self.log.observe(Condition::Gone, reason, now),
            _ => None,
        };
        if let Some(line) = line {
            if line.is_warning() {
                tracing::warn!(camera = %self.core.settings().name, "{line}");
            } else {
                tracing::info!(camera = %self.core.settings().name, "{line}");
            }
        }
        match &ev {
            CameraEvent::Failed { camera, reason } => {
                tracing::warn!(camera = %camera, "{reason}")
            }
            CameraEvent::Lost { camera, reason } => {
                tracing::debug!(camera = %camera, "{reason}")
            }
            CameraEvent::BadFrame { camera, reason } => {
                tracing::debug!(camera = %camera, "bad frame: {reason}")
            }
            CameraEvent::FrameRateLow {
                camera,
                delivered_fps,
                nominal_fps,
            } => tracing::warn!(
                camera = %camera,
                "delivers {delivered_fps:.1} fps, configured {nominal_fps:.1} (auto exposure \
                 lengthening frames? set exposure to a number of ms, or turn off the \
                 camera's exposure priority)"
            ),
            other => tracing::debug!("{other:?}"),
        }
        if let Some(tx) = &self.events {
            let _ = tx.try_send(ev);
        }
    }

    /// Run until `shutdown` resolves, the recording ends, or the configuration proves
    /// unworkable. Device faults never end the task: it reopens with backoff.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> Result<(), CaptureError> {
        tokio::pin!(shutdown);
        let mut backoff = Backoff::new(self.core.settings().backoff);
        self.health.set_state(CameraState::Starting);
        loop {
            let end = match self.opener.open() {
                Ok(dev) => self.stream(dev, &mut backoff, &mut shutdown).await,
                Err(e) if !e.is_transient() => {
                    self.health.set_state(CameraState::Failed);
                    self.health.error(e.to_string());
                    self.emit(CameraEvent::Failed {
                        camera: self.name(),
                        reason: e.to_string(),
                    });
                    return Err(CaptureError::Config {
                        camera: self.name(),
                        source: e,
                    });
                }
                Err(e) => StreamEnd::Fault(e.to_string()),
            };
            match end {
                StreamEnd::Finished | StreamEnd::Shutdown => {
                    self.health.set_state(CameraState::Stopped);
                    self.emit(CameraEvent::Stopped {
                        camera: self.name(),
                    });
                    return Ok(());
                }
                StreamEnd::Fault(reason) => {
                    self.health.set_state(CameraState::Reconnecting);
                    self.health.error(reason.clone());
                    self.emit(CameraEvent::Lost {
                        camera: self.name(),
                        reason,
                    });
                    let delay = backoff.next_delay();
                    self.emit(CameraEvent::Reopening {
                        camera: self.name(),
                        attempt: backoff.attempts(),
                        delay,
                    });
                    tokio::select! {
                        _ = tokio::time::sleep(delay) => {}
                        _ = &mut shutdown => {
                            self.health.set_state(CameraState::Stopped);
                            self.emit(CameraEvent::Stopped { camera: self.name() });
                            return Ok(());
                        }
                    }
                    self.health.reconnect();
                }
            }
        }
    }

    async fn stream<S: Future<Output = ()>>(
        &mut self,
        mut dev: O::Dev,
        backoff: &mut Backoff,
        shutdown: &mut std::pin::Pin<&mut S>,
    ) -> StreamEnd {
        let desc = dev.path().display().to_string();
        if let Err(e) = dev.start() {
            return StreamEnd::Fault(e.to_string());
        }
        self.core.new_stream(dev.exposure_ns());
        if let Some(r) = &mut self.rate {
            r.reset();
        }
        // SAFETY: `Device::ready_fd` stays open and the same until the device is dropped,
        // and `afd` is dropped before `dev` at the end of this function (both paths).
        let registered =
            unsafe { AsyncFd::register_with_interest(FdRef(dev.ready_fd()), Interest::READABLE) };
        let afd = match registered {
            Ok(a) => a,
            Err(e) => return StreamEnd::Fault(format!("{desc}: cannot watch fd: {e}")),
        };
        self.health.set_state(CameraState::Streaming);
        self.emit(CameraEvent::Opened {
            camera: self.name(),
        });
        let stall = self.core.settings().stall_timeout;
        let end = 'outer: loop {
            let mut budget = DRAIN_BUDGET;
            // Drain until EAGAIN: with edge-triggered readiness a buffer left behind would
            // wait for the next frame's wakeup.
            loop {
                if budget == 0 {
                    tokio::task::yield_now().await;
                    budget = DRAIN_BUDGET;
                }
                budget -= 1;
                let mode = dev.mode();
                let result = dev.dequeue();
                let arrival = monotonic_now_ns();
                match result {
                    Ok(raw) => match self.core.on_buffer(&raw, mode, arrival) {
                        Ok(meta) => {
                            self.ring.push(meta, raw.bytes);
                            self.health.frame(&meta, self.core.dropped_total());
                            if let Some(low) =
                                self.rate.as_mut().and_then(|r| r.on_frame(meta.arrival_ns))
                            {
                                self.emit(CameraEvent::FrameRateLow {
                                    camera: self.name(),
                                    delivered_fps: low.delivered_fps,
                                    nominal_fps: low.nominal_fps,
                                });
                            }
                            backoff.reset();
                            if meta.dropped_before > 0 {
                                self.emit(CameraEvent::Dropped {
                                    camera: self.name(),
                                    count: meta.dropped_before,
                                });
                            }
                        }
                        Err(fault) => {
                            self.health.bad_frame(&fault);
                            self.emit(CameraEvent::BadFrame {
                                camera: self.name(),
                                reason: fault.to_string(),
                            });
                            if self.core.bad_frame_action() == BadFrameAction::Reopen {
                                break 'outer StreamEnd::Fault(format!(
                                    "{desc}: {} bad frames in a row, last: {fault}",
                                    self.core.settings().max_bad_frames
                                ));
                            }
                        }
                    },
                    Err(e) => match e.recovery() {
                        Recovery::WaitReady => break,
                        Recovery::RetryNow => continue,
                        Recovery::Reopen => break 'outer StreamEnd::Fault(e.to_string()),
                        Recovery::Finish => break 'outer StreamEnd::Finished,
                    },
                }
            }
            tokio::select! {
                ready = tokio::time::timeout(stall, afd.readable()) => match ready {
                    Ok(Ok(mut guard)) => guard.clear_ready(),
                    Ok(Err(e)) => break StreamEnd::Fault(format!("{desc}: poll: {e}")),
                    Err(_) => break StreamEnd::Fault(format!(
                        "{desc}: no frame for {} ms", stall.as_millis()
                    )),
                },
                _ = shutdown.as_mut() => break StreamEnd::Shutdown,
            }
        };
        // Deregister before the device closes the fd.
        drop(afd);
        drop(dev);
        end
    }
}
