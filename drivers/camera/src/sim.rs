//! A scripted camera behind the [`Device`] seam, for tests of everything above it.
//!
//! A test holds a [`SimControl`] and feeds frames (real JPEG bytes), errno failures,
//! unplug and replug; the capture task sees a [`SimDevice`] whose readiness fd is one end of
//! a socket pair (one datagram per queued item), so the real `AsyncFd` path is exercised.

use std::collections::VecDeque;
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use crate::device::{Device, Opener, RawBuffer};
use crate::error::{DeviceError, OpenError};
use crate::format::ModeRequest;

/// Auto exposure as the simulated device runs it, for frame `frame` of a drive into a
/// tunnel and out again: the exposure time climbs from 1 ms (daylight) to 30 ms (tunnel)
/// over 30 frames, holds for 10, falls back over 20, and repeats every 60 frames. No two
/// neighbouring frames share an exposure on the ramps, so a stamp that assumes a fixed
/// exposure is wrong by up to half the swing.
pub fn tunnel_exposure_ns(frame: u32) -> u64 {
    const MIN: u64 = 1_000_000;
    const MAX: u64 = 30_000_000;
    let i = u64::from(frame % 60);
    match i {
        0..=29 => MIN + (MAX - MIN) * i / 29,
        30..=39 => MAX,
        _ => MAX - (MAX - MIN) * (i - 39) / 20,
    }
}

/// One scripted result of a dequeue.
#[derive(Debug, Clone)]
pub enum SimItem {
    /// A filled buffer.
    Frame {
        /// Bytes.
        bytes: Vec<u8>,
        /// `sequence`.
        sequence: u32,
        /// Stamp seconds.
        sec: i64,
        /// Stamp microseconds.
        usec: i64,
        /// `flags`.
        flags: u32,
        /// The exposure the simulated device reports for this frame (as a real one does
        /// under auto exposure), if any.
        exposure_ns: Option<u64>,
    },
    /// The dequeue fails with this errno.
    Errno(i32),
}

#[derive(Debug)]
struct Shared {
    queue: VecDeque<SimItem>,
    plugged: bool,
    opens: usize,
    bell: Option<UnixDatagram>,
}

/// The test's handle on a simulated camera.
#[derive(Debug, Clone)]
pub struct SimControl {
    shared: Arc<Mutex<Shared>>,
}

fn lock(s: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

impl SimControl {
    /// Queue an item; the device becomes readable.
    pub fn push(&self, item: SimItem) {
        let mut s = lock(&self.shared);
        s.queue.push_back(item);
        if let Some(bell) = &s.bell {
            // A full socket buffer only means the reader is already far behind.
            let _ = bell.send(&[1]);
        }
    }

    /// Queue a frame.
    pub fn frame(&self, bytes: Vec<u8>, sequence: u32, stamp_ns: u64, flags: u32) {
        self.push(SimItem::Frame {
            bytes,
            sequence,
            sec: (stamp_ns / 1_000_000_000) as i64,
            usec: ((stamp_ns % 1_000_000_000) / 1_000) as i64,
            flags,
            exposure_ns: None,
        });
    }

    /// Queue a frame exposed for `exposure_ns`, which the device reports with it.
    pub fn frame_exposed(
        &self,
        bytes: Vec<u8>,
        sequence: u32,
        stamp_ns: u64,
        flags: u32,
        exposure_ns: u64,
    ) {
        self.push(SimItem::Frame {
            bytes,
            sequence,
            sec: (stamp_ns / 1_000_000_000) as i64,
            usec: ((stamp_ns % 1_000_000_000) / 1_000) as i64,
            flags,
            exposure_ns: Some(exposure_ns),
        });
    }

    /// Pull the cable: the open device fails with ENODEV, opens fail until [`Self::replug`].
    pub fn unplug(&self) {
        let mut s = lock(&self.shared);
        s.plugged = false;
        s.queue.clear();
        s.queue.push_back(SimItem::Errno(libc::ENODEV));
        if let Some(bell) = &s.bell {
            let _ = bell.send(&[1]);
        }
    }

    /// Plug it back in.
    pub fn replug(&self) {
        lock(&self.shared).plugged = true;
    }

    /// Successful opens so far.
    pub fn opens(&self) -> usize {
        lock(&self.shared).opens
    }

    /// Items not yet dequeued.
    pub fn pending(&self) -> usize {
        lock(&self.shared).queue.len()
    }
}

/// Opens [`SimDevice`]s.
#[derive(Debug)]
pub struct SimOpener {
    shared: Arc<Mutex<Shared>>,
    mode: ModeRequest,
    path: PathBuf,
}

/// A simulated camera streaming in `mode`, and the handle to script it.
pub fn sim_camera(path: impl Into<PathBuf>, mode: ModeRequest) -> (SimOpener, SimControl) {
    let shared = Arc::new(Mutex::new(Shared {
        queue: VecDeque::new(),
        plugged: true,
        opens: 0,
        bell: None,
    }));
    (
        SimOpener {
            shared: shared.clone(),
            mode,
            path: path.into(),
        },
        SimControl { shared },
    )
}

impl Opener for SimOpener {
    type Dev = SimDevice;

    fn open(&mut self) -> Result<SimDevice, OpenError> {
        let mut s = lock(&self.shared);
        if !s.plugged {
            return Err(DeviceError::from_io(
                "open",
                &self.path,
                io::Error::from_raw_os_error(libc::ENOENT),
            )
            .into());
        }
        let (bell_tx, bell_rx) =
            UnixDatagram::pair().map_err(|e| DeviceError::from_io("socketpair", &self.path, e))?;
        bell_rx
            .set_nonblocking(true)
            .map_err(|e| DeviceError::from_io("socketpair", &self.path, e))?;
        bell_tx
            .set_nonblocking(true)
            .map_err(|e| DeviceError::from_io("socketpair", &self.path, e))?;
        // A stale ENODEV from the previous unplug belongs to the old device.
        s.queue
            .retain(|i| !matches!(i, SimItem::Errno(libc::ENODEV)));
        for _ in 0..s.queue.len() {
            let _ = bell_tx.send(&[1]);
        }
        s.bell = Some(bell_tx);
        s.opens += 1;
        Ok(SimDevice {
            shared: self.shared.clone(),
            bell: bell_rx,
            mode: self.mode,
            path: self.path.clone(),
            current: Vec::new(),
            gone: false,
        })
    }

    fn describe(&self) -> String {
        format!("simulated camera {}", self.path.display())
    }
}

/// A simulated open camera.
#[derive(Debug)]
pub struct SimDevice {
    shared: Arc<Mutex<Shared>>,
    bell: UnixDatagram,
    mode: ModeRequest,
    path: PathBuf,
    current: Vec<u8>,
    gone: bool,
}

impl Device for SimDevice {
    fn path(&self) -> &Path {
        &self.path
    }

    fn mode(&self) -> ModeRequest {
        self.mode
    }

    fn start(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn ready_fd(&self) -> RawFd {
        self.bell.as_raw_fd()
    }

    fn dequeue(&mut self) -> Result<RawBuffer<'_>, DeviceError> {
        let errno = |code: i32, path: &Path| {
            DeviceError::from_io("VIDIOC_DQBUF", path, io::Error::from_raw_os_error(code))
        };
        if self.gone {
            return Err(errno(libc::ENODEV, &self.path));
        }
        let mut one = [0u8; 1];
        if let Err(e) = self.bell.recv(&mut one) {
            return Err(DeviceError::from_io("VIDIOC_DQBUF", &self.path, e));
        }
        let item = lock(&self.shared).queue.pop_front();
        match item {
            None => Err(errno(libc::EAGAIN, &self.path)),
            Some(SimItem::Errno(code)) => {
                if code == libc::ENODEV {
                    self.gone = true;
                }
                if code == libc::EAGAIN {
                    // Items queued behind a scripted EAGAIN model frames that arrive after
                    // it: each such arrival is a fresh readiness edge, as on a real device.
                    let s = lock(&self.shared);
                    if let (Some(bell), false) = (&s.bell, s.queue.is_empty()) {
                        let _ = bell.send(&[1]);
                    }
                }
                Err(errno(code, &self.path))
            }
            Some(SimItem::Frame {
                bytes,
                sequence,
                sec,
                usec,
                flags,
                exposure_ns,
            }) => {
                self.current = bytes;
                Ok(RawBuffer {
                    bytes: &self.current,
                    sequence,
                    sec,
                    usec,
                    flags,
                    exposure_ns,
                })
            }
        }
    }
}

impl Drop for SimDevice {
    fn drop(&mut self) {
        lock(&self.shared).bell = None;
    }
}
