//! The pipeline's inputs, opened: the LiDAR receiver (live UDP, or a pcap
//! sent over loopback UDP into that same receiver by a pacing thread) and
//! the camera tasks (V4L2 or recordings), all on one CLOCK_MONOTONIC.
//!
//! A replay maps recording time `t` to `start + (t − origin)` for both the
//! LiDAR and the cameras, with `origin` the first LiDAR data packet's
//! capture time: the pcap sender is paced by it, and every camera task is
//! started at the mapped time of its first frame so the recording's own
//! real-time pacing lines up with the LiDAR.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use camera::{
    CaptureSettings, FrameRing, ModeRequest, PixelFormat as CamFormat, Recording, ReplayOpener,
    ReplayOptions, StampConfig,
};
use velodyne::packet::DATA_PACKET_LEN;
use velodyne::position::POSITION_PACKET_LEN;
use velodyne::replay::{CaptureSpan, Pacer, Rate};
use velodyne::scan::ScanConfig;
use velodyne::stream::StreamConfig;
use velodyne::udp::{monotonic_ns, Receiver};
use velodyne::DecoderConfig;

use super::{CameraSource, LidarSource, PipelineError, ReplayRate};
use crate::rig::{PixelFormat, Rig};

/// Maps a recording's clock onto now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplayClock {
    /// Recording time played at `start_ns`.
    pub origin_ns: u64,
    /// Monotonic time at which `origin_ns` is played.
    pub start_ns: u64,
}

impl ReplayClock {
    /// Monotonic time at which recording time `t` is played.
    pub fn map(&self, t: u64) -> u64 {
        (i128::from(t) - i128::from(self.origin_ns) + i128::from(self.start_ns)).max(0) as u64
    }
}

/// The LiDAR stream configuration of a rig.
pub(super) fn stream_config(
    rig: &Rig,
    reorder_packets: u32,
) -> Result<StreamConfig, PipelineError> {
    Ok(StreamConfig {
        decoder: DecoderConfig {
            model: rig.lidar.model.pinned(),
            ..DecoderConfig::default()
        },
        scan: ScanConfig {
            cut_azimuth_deg: rig.lidar.cut_azimuth_deg as f32,
            rpm: Some(rig.lidar.rpm as f32),
            reorder_window: reorder_packets,
            ..ScanConfig::default()
        },
        ..StreamConfig::default()
    })
}

/// A capture to replay: its time span, found by one pass over the file.
/// The packets are read again, as they are replayed ([`Capture::packets`]),
/// so a capture of an hour needs no more memory than one of a second.
pub(super) struct Capture {
    path: PathBuf,
    pub span: CaptureSpan,
}

impl Capture {
    /// Reads `path` once (a damaged file is refused before anything
    /// starts) for the time span of its data packets; position packets and
    /// other traffic are not replayed: the pipeline does not use them.
    pub fn open(path: &Path) -> Result<Capture, PipelineError> {
        let mut packets = CapturePackets::open(path)?;
        let mut span: Option<CaptureSpan> = None;
        while let Some(p) = packets.next_packet() {
            span = Some(CaptureSpan::extended(span, p?));
        }
        let span =
            span.ok_or_else(|| capture_error(path, "no timed Velodyne data packets", None))?;
        Ok(Capture {
            path: path.to_path_buf(),
            span,
        })
    }

    /// Its data packets from the start, read as they are asked for.
    pub fn packets(&self) -> Result<CapturePackets, PipelineError> {
        CapturePackets::open(&self.path)
    }

    /// Its data and position packets from the start
    /// ([`CapturePackets::is_position`] tells them apart).
    pub fn packets_with_position(&self) -> Result<CapturePackets, PipelineError> {
        let mut p = CapturePackets::open(&self.path)?;
        p.position = true;
        Ok(p)
    }
}

fn capture_error(
    path: &Path,
    reason: &str,
    source: Option<velodyne::pcap::PcapError>,
) -> PipelineError {
    PipelineError::Lidar {
        source_desc: format!("pcap {}", path.display()),
        reason: reason.to_owned(),
        source: source.map(Into::into),
    }
}

/// The timed Velodyne data packets of a capture, streamed from the file.
pub(super) struct CapturePackets {
    stream: velodyne::pcap::PcapStream<std::fs::File>,
    path: PathBuf,
    payload: Vec<u8>,
    /// Position packets (512 bytes) are read too.
    position: bool,
}

impl CapturePackets {
    fn open(path: &Path) -> Result<CapturePackets, PipelineError> {
        let stream = velodyne::pcap::open_stream(path)
            .map_err(|e| capture_error(path, "cannot be opened", Some(e)))?;
        Ok(CapturePackets {
            stream,
            path: path.to_path_buf(),
            payload: Vec::with_capacity(DATA_PACKET_LEN),
            position: false,
        })
    }

    /// Reads the next data packet: its capture time, the payload in
    /// [`payload`](Self::payload); `None` at the end of the capture.
    pub fn next_packet(&mut self) -> Option<Result<u64, PipelineError>> {
        loop {
            match self.stream.next_datagram()? {
                Err(e) => return Some(Err(capture_error(&self.path, "cannot be read", Some(e)))),
                Ok(d)
                    if d.payload.len() == DATA_PACKET_LEN
                        || (self.position && d.payload.len() == POSITION_PACKET_LEN) =>
                {
                    if let Some(ts) = d.ts_ns {
                        self.payload.clear();
                        self.payload.extend_from_slice(d.payload);
                        return Some(Ok(ts));
                    }
                }
                Ok(_) => {}
            }
        }
    }

    /// Whether the packet [`next_packet`](Self::next_packet) read is a
    /// position packet.
    pub fn is_position(&self) -> bool {
        self.payload.len() == POSITION_PACKET_LEN
    }

    /// The payload of the packet [`next_packet`](Self::next_packet) read.
    pub fn payload(&self) -> &[u8] {
        &self.payload
    }
}

/// Sends a capture to `to` over UDP, paced in real time from `start_ns`,
/// and its position packets to `position_to` if given.
/// Sets `done` when the last packet is out (or on stop).
pub(super) fn spawn_pcap_sender(
    capture: Capture,
    to: SocketAddr,
    position_to: Option<SocketAddr>,
    start_ns: u64,
    stop: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>, PipelineError> {
    let socket = UdpSocket::bind(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0)).map_err(|e| {
        PipelineError::Lidar {
            source_desc: "pcap replay socket".to_owned(),
            reason: "bind 127.0.0.1:0".to_owned(),
            source: Some(e.into()),
        }
    })?;
    let mut packets = match position_to {
        Some(_) => capture.packets_with_position()?,
        None => capture.packets()?,
    };
    spawn("hv-pcap-replay", move || {
        let mut pacer = Pacer::new(Some(capture.span), Rate::Scaled(1.0), start_ns);
        let mut index = 0u64;
        while let Some(next) = packets.next_packet() {
            let ts = match next {
                Ok(ts) => ts,
                Err(e) => {
                    // The file changed since it was checked at start.
                    tracing::warn!("pcap replay stopped after {index} packets: {e}");
                    break;
                }
            };
            let due = pacer.due(0, Some(ts));
            loop {
                if stop.load(Ordering::Relaxed) {
                    done.store(true, Ordering::Relaxed);
                    return;
                }
                let now = monotonic_ns();
                if now >= due {
                    break;
                }
                std::thread::sleep(Duration::from_nanos(due - now).min(Duration::from_millis(20)));
            }
            let to = match position_to {
                Some(p) if packets.is_position() => p,
                _ => to,
            };
            if let Err(e) = socket.send_to(packets.payload(), to) {
                tracing::warn!("pcap replay: packet {index} to {to}: {e}");
            }
            index += 1;
        }
        done.store(true, Ordering::Relaxed);
    })
}

/// Spawns a named thread, mapping the error.
/// The nice value of the daemon's background threads (the LiDAR odometry
/// estimate, the recorder's `hv-record` and `mcap-record`): the lowest
/// priority. Their work comes in bursts when a scan completes, exactly
/// when that scan's fusion and publishing want the CPU, and on a two-core
/// computer at normal priority they delay them (BENCHMARKS.md, session
/// 10: scan end → subscriber p99 +1.2 ms with recording at 640×480, within
/// the noise at nice 19; the estimate's p50 −1 ms). At nice 19 they still
/// get every idle cycle, and the pipeline is idle most of the time; on a
/// saturated machine they fall behind, and their one-slot channel or
/// bounded queue drops and counts (STATUS line) rather than the views
/// waiting.
pub const BACKGROUND_NICE: i32 = 19;

/// Lowers the calling thread (only it: Linux `setpriority` on a thread id)
/// to [`BACKGROUND_NICE`]. A refusal is logged, not fatal.
pub(super) fn run_in_background(thread: &str) {
    let tid = rustix::thread::gettid();
    if let Err(e) = rustix::process::setpriority_process(Some(tid), BACKGROUND_NICE) {
        tracing::warn!("{thread}: could not lower its priority to nice {BACKGROUND_NICE}: {e}");
    }
}

pub(super) fn spawn<F: FnOnce() + Send + 'static>(
    name: &'static str,
    f: F,
) -> Result<std::thread::JoinHandle<()>, PipelineError> {
    std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(f)
        .map_err(|e| PipelineError::Thread {
            thread: name,
            reason: "cannot be started".to_owned(),
            source: Some(e.into()),
        })
}

/// Binds the LiDAR receiver asking for a `recv_buffer` bytes socket
/// buffer; with `sensor`, packets from any other address are dropped (and
/// counted) before they are parsed. For a live sensor (`live`) the buffer
/// granted is logged against the one asked for, as a warning when the
/// kernel granted less (`net.core.rmem_max`; the unit has no
/// `CAP_NET_ADMIN` for `SO_RCVBUFFORCE`, docs/systemd.md says why): that
/// buffer is what rides out a stalled reader. A replay over loopback is
/// paced by this process, so only at debug.
pub(super) fn bind_receiver(
    bind: SocketAddr,
    sensor: Option<IpAddr>,
    recv_buffer: usize,
    live: bool,
) -> Result<Receiver, PipelineError> {
    let receiver = Receiver::builder()
        .bind(bind)
        .source_filter(sensor)
        .recv_buffer(recv_buffer)
        .nonblocking(true)
        .build()
        .map_err(|e| PipelineError::Lidar {
            source_desc: format!("UDP {bind}"),
            reason: "cannot receive".to_owned(),
            source: Some(e.into()),
        })?;
    // Linux reports twice what was granted (half pays its bookkeeping), so
    // half of it is what the request is compared with.
    let granted = receiver.recv_buffer() / 2;
    if live && granted >= recv_buffer {
        tracing::info!(
            "LiDAR socket {bind}: receive buffer {granted} bytes, asked for {recv_buffer}"
        );
    }
    if granted < recv_buffer {
        if live {
            tracing::warn!(
                "LiDAR socket {bind}: receive buffer {granted} bytes, asked for {recv_buffer}; \
                 raise net.core.rmem_max to at least {recv_buffer} (systemd/install.sh installs \
                 /etc/sysctl.d/60-hydraview.conf)"
            );
        } else {
            tracing::debug!("LiDAR replay socket: receive buffer {granted} of {recv_buffer} bytes");
        }
    }
    Ok(receiver)
}

/// One camera's input, ready to start.
pub(super) struct CameraInput {
    pub name: String,
    pub ring: Arc<FrameRing>,
    pub settings: CaptureSettings,
    pub opener: CameraOpener,
    /// Added to every frame time to put it on the pipeline clock.
    pub shift_ns: i128,
    /// Monotonic time to start the task at (a replay's first frame).
    pub start_at_ns: Option<u64>,
}

/// The two kinds of camera the pipeline opens.
pub(super) enum CameraOpener {
    V4l2(camera::V4lOpener),
    Replay(ReplayOpener),
}

/// The cameras of `rig` from `source`. For recordings, `clock` maps their
/// times (None: shift each to now at `fallback_start_ns`).
pub(super) fn camera_inputs(
    rig: &Rig,
    source: &CameraSource,
    clock: Option<ReplayClock>,
    fallback_start_ns: u64,
    ring_frames: usize,
) -> Result<Vec<CameraInput>, PipelineError> {
    let mut out = Vec::with_capacity(rig.cameras.len());
    for cam in &rig.cameras {
        let stamp = StampConfig {
            latency_ns: (cam.latency_ms * 1e6).round() as i64,
            exposure_ns: (cam.exposure_ms * 1e6).max(0.0).round() as u64,
        };
        let mut settings = CaptureSettings::new(cam.name.clone(), stamp);
        settings.nominal_fps = Some(cam.fps);
        let format = match cam.format {
            PixelFormat::Mjpg => CamFormat::Mjpeg,
            PixelFormat::Yuyv => CamFormat::Yuyv,
        };
        // Initial slot size: YUYV is 2 bytes a pixel; a JPEG rarely
        // passes 1 (slots grow if one does).
        let pixels = (cam.width as usize) * (cam.height as usize);
        let frame_bytes = match format {
            CamFormat::Yuyv => pixels * 2,
            CamFormat::Mjpeg => pixels,
        };
        let ring = Arc::new(FrameRing::new(ring_frames.max(2), frame_bytes));
        let (opener, shift_ns, start_at_ns) = match source {
            CameraSource::V4l2 => {
                let opener = camera::V4lOpener {
                    config: camera::V4lConfig {
                        path: PathBuf::from(&cam.device),
                        mode: ModeRequest {
                            format,
                            width: cam.width,
                            height: cam.height,
                            fps: cam.fps.round() as u32,
                        },
                        buffer_count: 4,
                        exposure: if cam.exposure_auto {
                            camera::Exposure::Auto
                        } else {
                            camera::Exposure::Manual {
                                exposure_ns: stamp.exposure_ns,
                            }
                        },
                        // V4L2 gain is an integer in the device's own units.
                        controls: cam
                            .gain
                            .map(|g| vec![(camera::v4l_device::CID_GAIN, g.round() as i64)])
                            .unwrap_or_default(),
                    },
                };
                (CameraOpener::V4l2(opener), 0, None)
            }
            CameraSource::Recording { dir, .. } => {
                let rdir = dir.join(&cam.name);
                let rec = Recording::open(&rdir).map_err(|e| PipelineError::Camera {
                    camera: cam.name.clone(),
                    reason: format!("recording {}", rdir.display()),
                    source: Some(e.into()),
                })?;
                if (rec.width, rec.height) != (cam.width, cam.height) {
                    return Err(PipelineError::Camera {
                        camera: cam.name.clone(),
                        reason: format!(
                            "recording {} is {}x{}, the rig says {}x{}",
                            rdir.display(),
                            rec.width,
                            rec.height,
                            cam.width,
                            cam.height
                        ),
                        source: None,
                    });
                }
                let first = rec.frames.first().map(|f| f.meta.time_ns).ok_or_else(|| {
                    PipelineError::Camera {
                        camera: cam.name.clone(),
                        reason: format!("recording {} has no frames", rdir.display()),
                        source: None,
                    }
                })?;
                let clock = clock.unwrap_or(ReplayClock {
                    origin_ns: first,
                    start_ns: fallback_start_ns,
                });
                let opener = ReplayOpener::new(
                    rdir,
                    ReplayOptions {
                        pacing: camera::Pacing::RealTime,
                        shift_to_now: false,
                        first_due_ns: Some(clock.map(first)),
                    },
                );
                let shift = i128::from(clock.start_ns) - i128::from(clock.origin_ns);
                (CameraOpener::Replay(opener), shift, Some(clock.map(first)))
            }
        };
        out.push(CameraInput {
            name: cam.name.clone(),
            ring,
            settings,
            opener,
            shift_ns,
            start_at_ns,
        });
    }
    Ok(out)
}

/// Shifts a camera time onto the pipeline clock.
pub(super) fn shift(t: u64, shift_ns: i128) -> u64 {
    (i128::from(t) + shift_ns).clamp(0, i128::from(u64::MAX)) as u64
}

/// Whether `ReplayRate` is supported for a source pair.
pub(super) fn check_rates(
    lidar: &LidarSource,
    cameras: &CameraSource,
) -> Result<(), PipelineError> {
    let rates = [
        match lidar {
            LidarSource::Pcap { rate, .. } => Some(*rate),
            _ => None,
        },
        match cameras {
            CameraSource::Recording { rate, .. } => Some(*rate),
            _ => None,
        },
    ];
    if let [Some(a), Some(b)] = rates {
        if a != b {
            return Err(PipelineError::config(
                "cameras.rate",
                format!("{b:?} differs from the LiDAR replay's {a:?}"),
            ));
        }
    }
    if rates.contains(&Some(ReplayRate::AsFastAsPossible)) {
        let both = matches!(
            (lidar, cameras),
            (LidarSource::Pcap { .. }, CameraSource::Recording { .. })
        );
        if !both {
            return Err(PipelineError::config(
                "rate",
                "as-fast-as-possible needs both the LiDAR and the cameras replayed",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_clock_shifts_by_one_offset() {
        let c = ReplayClock {
            origin_ns: 1_000_000,
            start_ns: 5_000,
        };
        assert_eq!(c.map(1_000_000), 5_000);
        assert_eq!(c.map(1_250_000), 255_000);
        assert_eq!(c.map(0), 0, "before the origin and the start clamps at 0");
        assert_eq!(shift(100, -30), 70);
        assert_eq!(shift(10, -30), 0);
    }
}
