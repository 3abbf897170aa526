//! The real V4L2 device: open through the `v4l` crate, negotiate, set controls, and stream
//! with mmap buffers dequeued without blocking.
//!
//! Streaming uses `v4l`'s ioctl wrapper and bindings directly rather than its
//! `MmapStream`, because that one polls with a timeout before every dequeue (no
//! `AsyncFd`), requeues the previous buffer before it knows whether a new one is ready
//! (so an EAGAIN leaves it unable to continue), and panics in `Drop` on errors other than
//! ENODEV. Everything else (open, capabilities, enumeration, formats, rates, controls) is
//! `v4l`'s safe API.

use std::io;
use std::mem;
use std::os::fd::RawFd;
use std::path::{Path, PathBuf};

use v4l::control::{Control, Value};
use v4l::v4l2::vidioc;
use v4l::v4l_sys;
use v4l::video::Capture;
use v4l::{Format, FourCC};

use crate::device::{Device, Opener, RawBuffer};
use crate::error::{DeviceError, OpenError};
use crate::format::{
    fourcc_str, negotiate, DeviceCaps, FormatCaps, Interval, Intervals, ModeRequest, SizeCaps,
};

/// `V4L2_CID_GAIN`, for [`V4lConfig::controls`] (the rig's `gain`).
pub const CID_GAIN: u32 = v4l_sys::V4L2_CID_GAIN;

/// How exposure is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exposure {
    /// Auto exposure (aperture priority: the camera picks the time). The exposure in use
    /// is read back (`V4L2_CID_EXPOSURE_ABSOLUTE`) at every dequeue, so each frame's
    /// midpoint uses its own exposure.
    Auto,
    /// Manual exposure of this many nanoseconds (rounded to the V4L2 unit of 100 µs).
    Manual {
        /// Exposure time, ns.
        exposure_ns: u64,
    },
}

/// How to open one camera.
#[derive(Debug, Clone)]
pub struct V4lConfig {
    /// Device node; prefer `/dev/v4l/by-path/…` so camera i stays on USB port i.
    pub path: PathBuf,
    /// Format, size and rate.
    pub mode: ModeRequest,
    /// mmap buffers to request (the driver may grant a different number, at least 2).
    pub buffer_count: u32,
    /// Exposure.
    pub exposure: Exposure,
    /// Further controls as (V4L2 control id, value), set after exposure.
    pub controls: Vec<(u32, i64)>,
}

/// Opens [`V4lDevice`]s from a config (and reopens after faults).
#[derive(Debug, Clone)]
pub struct V4lOpener {
    /// The config.
    pub config: V4lConfig,
}

impl Opener for V4lOpener {
    type Dev = V4lDevice;

    fn open(&mut self) -> Result<V4lDevice, OpenError> {
        V4lDevice::open(&self.config)
    }

    fn describe(&self) -> String {
        self.config.path.display().to_string()
    }
}

struct Mapping {
    ptr: *mut u8,
    len: usize,
}

/// An open, configured V4L2 capture device.
pub struct V4lDevice {
    dev: v4l::Device,
    path: PathBuf,
    mode: ModeRequest,
    maps: Vec<Mapping>,
    /// The buffer lent out by the last dequeue, returned to the driver by the next one.
    outstanding: Option<u32>,
    streaming: bool,
    exposure_ns: Option<u64>,
    /// Auto exposure: read the exposure control back per frame.
    auto_exposure: bool,
}

impl std::fmt::Debug for V4lDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4lDevice")
            .field("path", &self.path)
            .field("mode", &self.mode)
            .field("buffers", &self.maps.len())
            .finish()
    }
}

// SAFETY: the raw pointers are mmap'ed regions of this process, valid from any thread;
// they are only touched through `&mut self` (dequeue) and Drop, so moving the device to
// another thread is sound.
unsafe impl Send for V4lDevice {}

const V4L2_MEMORY_MMAP: u32 = v4l_sys::v4l2_memory_V4L2_MEMORY_MMAP;
const V4L2_BUF_TYPE_VIDEO_CAPTURE: u32 = v4l_sys::v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;

/// Enumerate what an open device offers (formats, sizes, rates).
pub fn read_caps(dev: &v4l::Device, path: &Path) -> Result<DeviceCaps, DeviceError> {
    let formats = dev
        .enum_formats()
        .map_err(|e| DeviceError::from_io("VIDIOC_ENUM_FMT", path, e))?;
    let mut caps = DeviceCaps::default();
    for f in formats {
        let mut sizes = Vec::new();
        // Sizes or rates a driver refuses to enumerate leave the format listed without them.
        let frame_sizes = dev.enum_framesizes(f.fourcc).unwrap_or_default();
        for fs in frame_sizes {
            let list: Vec<(u32, u32)> = match fs.size {
                v4l::framesize::FrameSizeEnum::Discrete(d) => vec![(d.width, d.height)],
                // Stepwise: list the ends; a request inside is matched by the driver.
                v4l::framesize::FrameSizeEnum::Stepwise(s) => {
                    vec![(s.min_width, s.min_height), (s.max_width, s.max_height)]
                }
            };
            for (w, h) in list {
                let ivals = dev.enum_frameintervals(f.fourcc, w, h).unwrap_or_default();
                let mut discrete = Vec::new();
                let mut range = None;
                for iv in ivals {
                    match iv.interval {
                        v4l::frameinterval::FrameIntervalEnum::Discrete(fr) => {
                            discrete.push(Interval {
                                numerator: fr.numerator,
                                denominator: fr.denominator,
                            })
                        }
                        v4l::frameinterval::FrameIntervalEnum::Stepwise(s) => {
                            range = Some(Intervals::Range {
                                min: Interval {
                                    numerator: s.min.numerator,
                                    denominator: s.min.denominator,
                                },
                                max: Interval {
                                    numerator: s.max.numerator,
                                    denominator: s.max.denominator,
                                },
                            })
                        }
                    }
                }
                sizes.push(SizeCaps {
                    width: w,
                    height: h,
                    intervals: range.unwrap_or(Intervals::Discrete(discrete)),
                });
            }
        }
        caps.formats.push(FormatCaps {
            fourcc: f.fourcc.repr,
            description: f.description,
            sizes,
        });
    }
    Ok(caps)
}

impl V4lDevice {
    /// Open `cfg.path`, check it is a streaming capture device, negotiate the mode (the
    /// error lists what the device supports), set exposure and controls, and map buffers.
    pub fn open(cfg: &V4lConfig) -> Result<Self, OpenError> {
        let path = cfg.path.clone();
        if path.starts_with("/dev") && !path.starts_with("/dev/v4l/by-path") {
            tracing::warn!(
                device = %path.display(),
                "not a /dev/v4l/by-path name: identical cameras may swap places across reboots"
            );
        }
        let dev =
            v4l::Device::with_path(&path).map_err(|e| DeviceError::from_io("open", &path, e))?;
        let caps = dev
            .query_caps()
            .map_err(|e| DeviceError::from_io("VIDIOC_QUERYCAP", &path, e))?;
        let flags = caps.capabilities;
        if !flags.contains(v4l::capability::Flags::VIDEO_CAPTURE)
            || !flags.contains(v4l::capability::Flags::STREAMING)
        {
            return Err(OpenError::NotCapture {
                device: path,
                caps: format!("{} {}: {flags}", caps.driver, caps.card),
            });
        }
        let offered = read_caps(&dev, &path)?;
        let mode = negotiate(&path, &offered, cfg.mode)?;
        let fourcc = FourCC::new(&mode.format.fourcc());
        let got = dev
            .set_format(&Format::new(mode.width, mode.height, fourcc))
            .map_err(|e| DeviceError::from_io("VIDIOC_S_FMT", &path, e))?;
        if got.width != mode.width || got.height != mode.height || got.fourcc != fourcc {
            return Err(OpenError::Adjusted {
                device: path,
                asked: mode.to_string(),
                got: format!(
                    "{} {}x{}",
                    fourcc_str(got.fourcc.repr),
                    got.width,
                    got.height
                ),
            });
        }
        let params = dev
            .set_params(&v4l::video::capture::Parameters::with_fps(mode.fps))
            .map_err(|e| DeviceError::from_io("VIDIOC_S_PARM", &path, e))?;
        let set = Interval {
            numerator: params.interval.numerator,
            denominator: params.interval.denominator,
        };
        if !set.matches_fps(mode.fps) {
            return Err(OpenError::Adjusted {
                device: path,
                asked: mode.to_string(),
                got: format!("{:.2} fps", set.fps()),
            });
        }
        let exposure_ns = set_exposure(&dev, &path, cfg.exposure)?;
        for &(id, value) in &cfg.controls {
            dev.set_control(Control {
                id,
                value: Value::Integer(value),
            })
            .map_err(|source| OpenError::Control {
                device: path.clone(),
                control: "user control",
                source,
            })?;
        }
        let mut me = Self {
            dev,
            path,
            mode,
            maps: Vec::new(),
            outstanding: None,
            streaming: false,
            exposure_ns,
            auto_exposure: cfg.exposure == Exposure::Auto,
        };
        me.map_buffers(cfg.buffer_count.max(2))?;
        Ok(me)
    }

    fn fd(&self) -> RawFd {
        self.dev.handle().fd()
    }

    fn ioctl<T>(
        &self,
        op: &'static str,
        request: vidioc::_IOC_TYPE,
        arg: &mut T,
    ) -> Result<(), DeviceError> {
        loop {
            // SAFETY: every request used here takes a pointer to the struct type passed in
            // (`v4l2_requestbuffers`, `v4l2_buffer`, or `u32` for STREAMON/OFF), which is
            // valid, exclusively borrowed and initialised for the call's duration.
            let r = unsafe { v4l::v4l2::ioctl(self.fd(), request, (arg as *mut T).cast()) };
            match r {
                Ok(()) => return Ok(()),
                Err(e) => match DeviceError::from_io(op, &self.path, e) {
                    DeviceError::Interrupted { .. } => continue,
                    other => return Err(other),
                },
            }
        }
    }

    fn map_buffers(&mut self, count: u32) -> Result<(), DeviceError> {
        // SAFETY: all-zero is a valid value of these plain C structs.
        let mut req: v4l_sys::v4l2_requestbuffers = unsafe { mem::zeroed() };
        req.count = count;
        req.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = V4L2_MEMORY_MMAP;
        self.ioctl("VIDIOC_REQBUFS", vidioc::VIDIOC_REQBUFS, &mut req)?;
        for index in 0..req.count {
            // SAFETY: as above.
            let mut buf: v4l_sys::v4l2_buffer = unsafe { mem::zeroed() };
            buf.index = index;
            buf.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            buf.memory = V4L2_MEMORY_MMAP;
            self.ioctl("VIDIOC_QUERYBUF", vidioc::VIDIOC_QUERYBUF, &mut buf)?;
            let len = buf.length as usize;
            // SAFETY: MMAP-memory buffers: `m.offset` is the field QUERYBUF set.
            let offset = unsafe { buf.m.offset };
            // SAFETY: maps `len` bytes of the device at the offset the driver gave; a
            // failure is checked, and the mapping is unmapped in Drop.
            let ptr = unsafe {
                v4l::v4l2::mmap(
                    std::ptr::null_mut(),
                    len,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd(),
                    offset as libc::off_t,
                )
            }
            .map_err(|e| DeviceError::from_io("mmap", &self.path, e))?;
            self.maps.push(Mapping {
                ptr: ptr.cast(),
                len,
            });
        }
        Ok(())
    }

    fn queue(&self, index: u32) -> Result<(), DeviceError> {
        // SAFETY: all-zero is a valid v4l2_buffer.
        let mut buf: v4l_sys::v4l2_buffer = unsafe { mem::zeroed() };
        buf.index = index;
        buf.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        buf.memory = V4L2_MEMORY_MMAP;
        self.ioctl("VIDIOC_QBUF", vidioc::VIDIOC_QBUF, &mut buf)
    }

    /// Buffers granted by the driver.
    pub fn buffer_count(&self) -> usize {
        self.maps.len()
    }

    /// Wait (blocking) up to `timeout_ms` for a buffer; `Ok(false)` on timeout. For simple
    /// synchronous tools; the capture task uses `AsyncFd` instead.
    pub fn wait_ready(&self, timeout_ms: i32) -> Result<bool, DeviceError> {
        loop {
            match self.dev.handle().poll(libc::POLLIN, timeout_ms) {
                Ok(n) => return Ok(n > 0),
                Err(e) => match DeviceError::from_io("poll", &self.path, e) {
                    DeviceError::Interrupted { .. } => continue,
                    other => return Err(other),
                },
            }
        }
    }
}

/// Switch to manual exposure and set the time; returns the exposure the device reports.
fn set_exposure(
    dev: &v4l::Device,
    path: &Path,
    exposure: Exposure,
) -> Result<Option<u64>, OpenError> {
    let ctl_err = |control: &'static str| {
        move |source: io::Error| OpenError::Control {
            device: path.to_path_buf(),
            control,
            source,
        }
    };
    let Exposure::Manual { exposure_ns } = exposure else {
        dev.set_control(Control {
            id: v4l_sys::V4L2_CID_EXPOSURE_AUTO,
            value: Value::Integer(i64::from(
                v4l_sys::v4l2_exposure_auto_type_V4L2_EXPOSURE_APERTURE_PRIORITY,
            )),
        })
        .map_err(ctl_err("exposure_auto=aperture_priority"))?;
        return Ok(read_exposure(dev));
    };
    dev.set_control(Control {
        id: v4l_sys::V4L2_CID_EXPOSURE_AUTO,
        value: Value::Integer(i64::from(
            v4l_sys::v4l2_exposure_auto_type_V4L2_EXPOSURE_MANUAL,
        )),
    })
    .map_err(ctl_err("exposure_auto=manual"))?;
    // Without this, UVC cameras may stretch the frame interval in the dark; not every
    // camera has the control, so a refusal is only logged.
    if let Err(e) = dev.set_control(Control {
        id: v4l_sys::V4L2_CID_EXPOSURE_AUTO_PRIORITY,
        value: Value::Integer(0),
    }) {
        tracing::debug!(device = %path.display(), "exposure_auto_priority: {e}");
    }
    // V4L2_CID_EXPOSURE_ABSOLUTE is in units of 100 µs.
    let units = (exposure_ns / 100_000).max(1) as i64;
    dev.set_control(Control {
        id: v4l_sys::V4L2_CID_EXPOSURE_ABSOLUTE,
        value: Value::Integer(units),
    })
    .map_err(ctl_err("exposure_time_absolute"))?;
    let read = dev
        .control(v4l_sys::V4L2_CID_EXPOSURE_ABSOLUTE)
        .map_err(ctl_err("exposure_time_absolute (read back)"))?;
    Ok(match read.value {
        Value::Integer(v) if v > 0 => Some(v as u64 * 100_000),
        _ => Some(units as u64 * 100_000),
    })
}

/// The exposure in use, from `V4L2_CID_EXPOSURE_ABSOLUTE` (units of 100 µs); `None` when
/// the device does not report it.
fn read_exposure(dev: &v4l::Device) -> Option<u64> {
    match dev.control(v4l_sys::V4L2_CID_EXPOSURE_ABSOLUTE) {
        Ok(Control {
            value: Value::Integer(v),
            ..
        }) if v > 0 => Some(v as u64 * 100_000),
        _ => None,
    }
}

impl Device for V4lDevice {
    fn path(&self) -> &Path {
        &self.path
    }

    fn mode(&self) -> ModeRequest {
        self.mode
    }

    fn exposure_ns(&self) -> Option<u64> {
        self.exposure_ns
    }

    fn start(&mut self) -> Result<(), DeviceError> {
        for i in 0..self.maps.len() as u32 {
            self.queue(i)?;
        }
        let mut typ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        self.ioctl("VIDIOC_STREAMON", vidioc::VIDIOC_STREAMON, &mut typ)?;
        self.streaming = true;
        Ok(())
    }

    fn ready_fd(&self) -> RawFd {
        self.fd()
    }

    fn dequeue(&mut self) -> Result<RawBuffer<'_>, DeviceError> {
        if let Some(i) = self.outstanding.take() {
            self.queue(i)?;
        }
        // SAFETY: all-zero is a valid v4l2_buffer.
        let mut buf: v4l_sys::v4l2_buffer = unsafe { mem::zeroed() };
        buf.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        buf.memory = V4L2_MEMORY_MMAP;
        // The fd is non-blocking (v4l opens with O_NONBLOCK): EAGAIN when nothing is ready.
        self.ioctl("VIDIOC_DQBUF", vidioc::VIDIOC_DQBUF, &mut buf)?;
        let Some(map) = self.maps.get(buf.index as usize) else {
            return Err(DeviceError::from_io(
                "VIDIOC_DQBUF",
                &self.path,
                io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!("buffer index {} out of range", buf.index),
                ),
            ));
        };
        self.outstanding = Some(buf.index);
        let used = (buf.bytesused as usize).min(map.len);
        // SAFETY: the mapping is live until Drop; the driver does not write a dequeued
        // buffer until it is queued again, which only the next `dequeue` (needing
        // `&mut self`, so after this borrow ends) does.
        let bytes = unsafe { std::slice::from_raw_parts(map.ptr, used) };
        // UVC has no per-buffer exposure metadata that V4L2 passes on, so under auto
        // exposure the control is read right after the dequeue: the camera's auto
        // exposure moves over several frames, so the value read is this frame's to
        // within one step of that loop.
        let exposure_ns = if self.auto_exposure {
            read_exposure(&self.dev)
        } else {
            None
        };
        Ok(RawBuffer {
            bytes,
            sequence: buf.sequence,
            sec: buf.timestamp.tv_sec as i64,
            usec: buf.timestamp.tv_usec as i64,
            flags: buf.flags,
            exposure_ns,
        })
    }
}

impl Drop for V4lDevice {
    fn drop(&mut self) {
        if self.streaming {
            let mut typ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            // ENODEV after an unplug is expected; nothing else can be done in Drop.
            if let Err(e) = self.ioctl("VIDIOC_STREAMOFF", vidioc::VIDIOC_STREAMOFF, &mut typ) {
                tracing::debug!("{e}");
            }
        }
        for m in self.maps.drain(..) {
            // SAFETY: (ptr, len) is exactly a mapping made in `map_buffers`, unmapped once.
            if let Err(e) = unsafe { v4l::v4l2::munmap(m.ptr.cast(), m.len) } {
                tracing::debug!(device = %self.path.display(), "munmap: {e}");
            }
        }
    }
}

/// One V4L2 node, for listing.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// `/dev/videoN`.
    pub node: PathBuf,
    /// Stable `/dev/v4l/by-path/…` names pointing at it.
    pub by_path: Vec<PathBuf>,
    /// Driver ("uvcvideo").
    pub driver: String,
    /// Card ("HD Webcam C270").
    pub card: String,
    /// Bus ("usb-0000:00:14.0-1").
    pub bus: String,
    /// Streaming capture node (UVC cameras also have metadata nodes).
    pub is_capture: bool,
    /// What it offers (empty for non-capture nodes).
    pub caps: DeviceCaps,
    /// Why it could not be queried, if it could not.
    pub error: Option<String>,
}

/// All `/dev/video*` nodes with their by-path names, capabilities and modes.
pub fn list_devices() -> Vec<DeviceInfo> {
    let mut by_path: Vec<(PathBuf, PathBuf)> = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/dev/v4l/by-path") {
        for e in rd.flatten() {
            if let Ok(target) = std::fs::canonicalize(e.path()) {
                by_path.push((target, e.path()));
            }
        }
    }
    let mut nodes: Vec<PathBuf> = std::fs::read_dir("/dev")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("video") && n[5..].parse::<u32>().is_ok())
                })
                .collect()
        })
        .unwrap_or_default();
    nodes.sort_by_key(|p| {
        p.file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n[5..].parse::<u32>().ok())
            .unwrap_or(u32::MAX)
    });
    nodes
        .into_iter()
        .map(|node| {
            let mut names: Vec<PathBuf> = by_path
                .iter()
                .filter(|(t, _)| *t == node)
                .map(|(_, l)| l.clone())
                .collect();
            names.sort();
            let mut info = DeviceInfo {
                node: node.clone(),
                by_path: names,
                driver: String::new(),
                card: String::new(),
                bus: String::new(),
                is_capture: false,
                caps: DeviceCaps::default(),
                error: None,
            };
            match v4l::Device::with_path(&node).and_then(|d| d.query_caps().map(|c| (d, c))) {
                Ok((dev, c)) => {
                    info.driver = c.driver;
                    info.card = c.card;
                    info.bus = c.bus;
                    info.is_capture = c
                        .capabilities
                        .contains(v4l::capability::Flags::VIDEO_CAPTURE)
                        && c.capabilities.contains(v4l::capability::Flags::STREAMING);
                    if info.is_capture {
                        match read_caps(&dev, &node) {
                            Ok(caps) => info.caps = caps,
                            Err(e) => info.error = Some(e.to_string()),
                        }
                    }
                }
                Err(e) => info.error = Some(e.to_string()),
            }
            info
        })
        .collect()
}
