//! Replay of a recording (see [`crate::recording`]) behind the same [`Device`] seam as a
//! live camera, so it feeds the same capture task and ring.
//!
//! Buffers come back with their recorded driver stamp, flags and sequence number and go
//! through the same timestamp mapping as live frames. Real-time pacing uses a `timerfd` on
//! CLOCK_MONOTONIC as the readiness fd: it fires when the next frame is due, the same way a
//! V4L2 fd becomes readable when a buffer is filled.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

use crate::clock::monotonic_now_ns;
use crate::device::{Device, Opener, RawBuffer};
use crate::error::{DeviceError, OpenError};
use crate::format::ModeRequest;
use crate::recording::Recording;
use crate::timestamp::flags;

/// How fast a recording is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Frame i is delivered (time_ns[i] − time_ns[0]) after the first one.
    RealTime,
    /// Every frame as soon as it is asked for.
    AsFastAsPossible,
}

/// Replay options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplayOptions {
    /// Pacing.
    pub pacing: Pacing,
    /// Shift every driver stamp so the first frame is stamped "now" (a live-looking stream);
    /// `false` keeps the recorded stamps (to replay against a recorded LiDAR capture).
    pub shift_to_now: bool,
    /// Host `CLOCK_MONOTONIC` time at which the first frame is due, for a
    /// replay on the same absolute schedule as a LiDAR replay: frames
    /// already due when the device starts go out at once, so a late start
    /// delays no frame past its due time. `None`: the first frame is due
    /// when the device starts.
    pub first_due_ns: Option<u64>,
}

/// Opens a recording directory as a camera.
#[derive(Debug, Clone)]
pub struct ReplayOpener {
    dir: PathBuf,
    options: ReplayOptions,
}

impl ReplayOpener {
    /// Replay the recording in `dir`.
    pub fn new(dir: impl Into<PathBuf>, options: ReplayOptions) -> Self {
        Self {
            dir: dir.into(),
            options,
        }
    }
}

impl Opener for ReplayOpener {
    type Dev = ReplayDevice;

    fn open(&mut self) -> Result<ReplayDevice, OpenError> {
        ReplayDevice::open(&self.dir, self.options)
    }

    fn describe(&self) -> String {
        format!("recording {}", self.dir.display())
    }
}

/// A recording being replayed.
#[derive(Debug)]
pub struct ReplayDevice {
    rec: Recording,
    options: ReplayOptions,
    timer: OwnedFd,
    next: usize,
    buf: Vec<u8>,
    host_t0: u64,
    shift_ns: i128,
    mode: ModeRequest,
}

fn timerfd_new(dir: &Path) -> Result<OwnedFd, DeviceError> {
    // SAFETY: timerfd_create takes no pointers; a non-negative result is a fresh fd that
    // nothing else owns, so OwnedFd may take it.
    let fd = unsafe {
        libc::timerfd_create(
            libc::CLOCK_MONOTONIC,
            libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
        )
    };
    if fd < 0 {
        return Err(DeviceError::from_io(
            "timerfd_create",
            dir,
            io::Error::last_os_error(),
        ));
    }
    // SAFETY: see above: `fd` is a valid fd owned by nobody else.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

impl ReplayDevice {
    /// Open the recording in `dir`.
    pub fn open(dir: &Path, options: ReplayOptions) -> Result<Self, OpenError> {
        let rec = Recording::open(dir)?;
        let timer = timerfd_new(dir)?;
        let fps = match (rec.frames.first(), rec.frames.last()) {
            (Some(a), Some(b)) if rec.frames.len() > 1 && b.meta.time_ns > a.meta.time_ns => {
                let span = (b.meta.time_ns - a.meta.time_ns) as f64 / 1e9;
                ((rec.frames.len() - 1) as f64 / span).round() as u32
            }
            _ => 0,
        };
        let mode = ModeRequest {
            format: rec.format,
            width: rec.width,
            height: rec.height,
            fps,
        };
        Ok(Self {
            rec,
            options,
            timer,
            next: 0,
            buf: Vec::new(),
            host_t0: 0,
            shift_ns: 0,
            mode,
        })
    }

    /// Frames in the recording.
    pub fn len(&self) -> usize {
        self.rec.frames.len()
    }

    /// The recording has no frames.
    pub fn is_empty(&self) -> bool {
        self.rec.frames.is_empty()
    }

    fn arm_at(&self, due_ns: u64) -> Result<(), DeviceError> {
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            // A zero it_value disarms, so "now" is at least 1 ns.
            it_value: libc::timespec {
                tv_sec: (due_ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (due_ns % 1_000_000_000).max(1) as libc::c_long,
            },
        };
        // SAFETY: `spec` is a valid itimerspec; the old-value pointer may be null.
        let rc = unsafe {
            libc::timerfd_settime(
                self.timer.as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &spec,
                std::ptr::null_mut(),
            )
        };
        if rc < 0 {
            return Err(DeviceError::from_io(
                "timerfd_settime",
                &self.rec.dir,
                io::Error::last_os_error(),
            ));
        }
        Ok(())
    }

    fn drain_timer(&self) {
        let mut expirations = [0u8; 8];
        // SAFETY: reads at most 8 bytes into an 8-byte buffer we own. EAGAIN (not yet
        // expired) is expected and harmless, so the result is not needed.
        unsafe {
            libc::read(
                self.timer.as_raw_fd(),
                expirations.as_mut_ptr().cast(),
                expirations.len(),
            );
        }
    }
}

impl Device for ReplayDevice {
    fn path(&self) -> &Path {
        &self.rec.dir
    }

    fn mode(&self) -> ModeRequest {
        self.mode
    }

    fn start(&mut self) -> Result<(), DeviceError> {
        self.host_t0 = self.options.first_due_ns.unwrap_or_else(monotonic_now_ns);
        if self.options.shift_to_now {
            if let Some(f) = self.rec.frames.first() {
                self.shift_ns = i128::from(self.host_t0) - i128::from(f.meta.driver_ts_ns);
            }
        }
        self.arm_at(self.host_t0)
    }

    fn ready_fd(&self) -> RawFd {
        self.timer.as_raw_fd()
    }

    fn dequeue(&mut self) -> Result<RawBuffer<'_>, DeviceError> {
        let Some(frame) = self.rec.frames.get(self.next) else {
            return Err(DeviceError::EndOfStream {
                device: self.rec.dir.clone(),
            });
        };
        if self.options.pacing == Pacing::RealTime {
            let t0 = self.rec.frames[0].meta.time_ns;
            let due = self.host_t0 + frame.meta.time_ns.saturating_sub(t0);
            if monotonic_now_ns() < due {
                self.drain_timer();
                self.arm_at(due)?;
                return Err(DeviceError::WouldBlock { op: "replay" });
            }
        }
        self.drain_timer();
        let i = self.next;
        self.next += 1;
        let meta = frame.meta;
        let mut flags_bits = meta.flags;
        // An unreadable frame file behaves like a driver buffer flagged as corrupt: it is
        // counted and skipped, and the replay goes on.
        if self.rec.read_frame(i, &mut self.buf).is_err() {
            self.buf.clear();
            flags_bits |= flags::ERROR;
        }
        let stamp = (i128::from(meta.driver_ts_ns) + self.shift_ns).max(0);
        Ok(RawBuffer {
            bytes: &self.buf,
            sequence: meta.driver_seq,
            sec: (stamp / 1_000_000_000) as i64,
            usec: ((stamp % 1_000_000_000) / 1_000) as i64,
            flags: flags_bits,
            // The recorded stamps are midpoints already; nothing to re-derive.
            exposure_ns: None,
        })
    }
}
