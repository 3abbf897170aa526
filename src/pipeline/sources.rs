//! The pipeline's inputs: the LiDAR receive thread (live UDP, or a pcap
//! sent over loopback UDP into that same receiver) and the camera tasks
//! (V4L2 or recordings), all on one CLOCK_MONOTONIC.
//!
//! A replay maps recording time `t` to `start + (t − origin)` for both the
//! LiDAR and the cameras, with `origin` the first LiDAR data packet's
//! capture time: the pcap sender is paced by it, and every camera task is
//! started at the mapped time of its first frame so the recording's own
//! real-time pacing lines up with the LiDAR.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use camera::{
    CaptureSettings, FrameRing, ModeRequest, PixelFormat as CamFormat, Recording, ReplayOpener,
    ReplayOptions, StampConfig,
};
use velodyne::packet::DATA_PACKET_LEN;
use velodyne::position::POSITION_PACKET_LEN;
use velodyne::replay::{CaptureSpan, Pacer, Rate};
use velodyne::scan::{Scan, ScanConfig};
use velodyne::stream::{LidarStream, StreamConfig};
use velodyne::udp::{monotonic_ns, Receiver};
use velodyne::{DecoderConfig, Model};

use super::channels::DropSender;
use super::record::{PacketBatch, RecordItem};
use super::stats::{Counter, PipelineStats};
use super::{CameraSource, LidarSource, PipelineError, ReplayRate};
use crate::rig::{PixelFormat, Rig};
use crate::sync::FrameStamp;

/// How long a replay waits for stray packets after its last one.
const REPLAY_TAIL: Duration = Duration::from_millis(300);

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

/// A scan handed from the LiDAR thread to the synchronizer.
pub(super) type ScanMsg = Scan;

/// A frame stamp from a camera's ring, on the pipeline clock.
#[derive(Clone, Copy, Debug)]
pub(super) struct FrameMsg {
    pub camera: usize,
    pub stamp: FrameStamp,
}

/// The LiDAR stream configuration of a rig.
pub(super) fn stream_config(
    rig: &Rig,
    reorder_packets: u32,
) -> Result<StreamConfig, PipelineError> {
    let model = if rig.lidar.model.eq_ignore_ascii_case("auto") {
        None
    } else {
        Some(
            rig.lidar
                .model
                .parse::<Model>()
                .map_err(|e| PipelineError::Config {
                    field: "rig.lidar.model",
                    reason: format!("{}: {e}", rig.lidar.model),
                })?,
        )
    };
    Ok(StreamConfig {
        decoder: DecoderConfig {
            model,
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
            span.ok_or_else(|| capture_error(path, "no timed Velodyne data packets".to_owned()))?;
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

fn capture_error(path: &Path, reason: String) -> PipelineError {
    PipelineError::Lidar {
        source_desc: format!("pcap {}", path.display()),
        reason,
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
        let stream =
            velodyne::pcap::open_stream(path).map_err(|e| capture_error(path, e.to_string()))?;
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
                Err(e) => return Some(Err(capture_error(&self.path, e.to_string()))),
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
            reason: format!("bind 127.0.0.1:0: {e}"),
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
pub(super) fn spawn<F: FnOnce() + Send + 'static>(
    name: &'static str,
    f: F,
) -> Result<std::thread::JoinHandle<()>, PipelineError> {
    std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(f)
        .map_err(|e| PipelineError::Thread {
            thread: name,
            reason: e.to_string(),
        })
}

/// Binds the LiDAR receiver asking for a `recv_buffer` bytes socket
/// buffer; with `sensor`, packets from any other address are dropped (and
/// counted) before they are parsed. A kernel that grants less than asked
/// (`net.core.rmem_max`, no `CAP_NET_ADMIN`) is logged, as a warning for
/// a live sensor (`live`): that buffer is what rides out a stalled reader.
/// A replay over loopback is paced by this process, so only at debug.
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
        .read_timeout(Some(Duration::from_millis(50)))
        .build()
        .map_err(|e| PipelineError::Lidar {
            source_desc: format!("UDP {bind}"),
            reason: e.to_string(),
        })?;
    // Linux reports twice what was granted (half pays its bookkeeping), so
    // half of it is what the request is compared with.
    let granted = receiver.recv_buffer() / 2;
    if granted < recv_buffer {
        if live {
            tracing::warn!(
                "LiDAR socket {bind}: asked for a {recv_buffer}-byte receive buffer, the kernel \
                 granted {granted}; raise net.core.rmem_max (or give the daemon CAP_NET_ADMIN)"
            );
        } else {
            tracing::debug!("LiDAR replay socket: receive buffer {granted} of {recv_buffer} bytes");
        }
    }
    Ok(receiver)
}

/// Everything the LiDAR thread owns.
pub(super) struct LidarThread {
    pub receiver: Receiver,
    pub stream: LidarStream,
    pub scans: DropSender<ScanMsg>,
    pub stats: Arc<PipelineStats>,
    pub stop: Arc<AtomicBool>,
    /// Set by a replay sender when it has sent everything.
    pub replay_done: Option<Arc<AtomicBool>>,
    /// Monotonic ns of the last packet, for the streaming check.
    pub last_packet_ns: Arc<AtomicU64>,
    pub record: Option<DropSender<RecordItem>>,
    /// Where the receiver's and stream's counters are copied to.
    pub counters: super::accounting::LidarSlot,
    /// Sector-swept events for the streaming views, if enabled.
    pub sectors: Option<SectorTap>,
}

/// Hands the assembler's sector-swept events, with the sector's points,
/// to the view stage.
pub(super) struct SectorTap {
    /// Camera of each registered sector, by `SectorId::index`.
    pub cameras: Vec<usize>,
    pub tx: DropSender<super::view_stage::SectorMsg>,
}

impl LidarThread {
    /// Receives until stopped or the replay is over; never blocks on the
    /// rest of the pipeline (the scan channel drops the oldest).
    pub fn run(mut self) {
        let local = self.receiver.local_addr();
        let dst = match local {
            SocketAddr::V4(a) => a,
            SocketAddr::V6(_) => SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, local.port()),
        };
        let mut idle_since: Option<u64> = None;
        let mut product_watch = super::accounting::ProductWatch::default();
        let mut recorded = PacketBatch::new(dst);
        while !self.stop.load(Ordering::Relaxed) {
            let batch = match self.receiver.recv_batch() {
                Ok(b) => b,
                Err(e) => {
                    tracing::warn!("LiDAR receive: {e}");
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                }
            };
            if batch.is_empty() {
                // Idle: what is held goes to the recorder now.
                self.send_recorded(&mut recorded);
                let now = monotonic_ns();
                if let Some(done) = &self.replay_done {
                    if done.load(Ordering::Relaxed) {
                        let since = *idle_since.get_or_insert(now);
                        if now - since >= REPLAY_TAIL.as_nanos() as u64 {
                            break;
                        }
                    }
                }
                continue;
            }
            idle_since = None;
            for r in batch.iter() {
                self.stats.bump(Counter::packets);
                self.last_packet_ns.store(r.arrival_ns, Ordering::Relaxed);
                if self.record.is_some() {
                    let src = match r.src {
                        SocketAddr::V4(a) => a,
                        SocketAddr::V6(_) => SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0),
                    };
                    // Pcap times are the monotonic arrival: the same clock
                    // as the recorded camera frames, so the recording
                    // replays through this pipeline unchanged.
                    recorded.push(r.arrival_ns, src, r.payload);
                }
                if self.stream.push(r.payload, r.arrival_ns).is_err() {
                    self.stats.bump(Counter::bad_packets);
                }
            }
            if recorded.len() >= PacketBatch::PACKETS {
                self.send_recorded(&mut recorded);
            }
            product_watch.check(&self.stream, monotonic_ns());
            self.forward_scans();
            self.publish_counters();
        }
        self.send_recorded(&mut recorded);
        self.stream.flush();
        self.forward_scans();
        self.publish_counters();
    }

    /// Hands the packets held for the recorder over, if any.
    fn send_recorded(&self, batch: &mut PacketBatch) {
        if let (Some(rec), false) = (&self.record, batch.is_empty()) {
            let full = std::mem::replace(batch, PacketBatch::new(batch.dst));
            let _ = rec.send(RecordItem::Packets(full));
        }
    }

    fn publish_counters(&mut self) {
        let c = super::accounting::LidarCounters::collect(&self.receiver, &mut self.stream);
        super::accounting::store(&self.counters, c);
    }

    fn forward_sectors(&mut self) {
        let Some(tap) = &self.sectors else {
            return;
        };
        let tx = &tap.tx;
        if !drain_sectors(&mut self.stream, &tap.cameras, |msg| tx.send(msg).is_ok()) {
            self.sectors = None;
        }
    }

    fn forward_scans(&mut self) {
        self.forward_sectors();
        while let Some(scan) = self.stream.poll_scan() {
            self.stats.bump(Counter::scans);
            if self.scans.send(scan).is_err() {
                return;
            }
        }
    }
}

/// Hands every sector-swept event of `stream`, with the sector's points,
/// to `send` (`cameras`: the camera of each sector, by `SectorId::index`).
/// False when `send` refused one (its receiver is gone).
pub(super) fn drain_sectors(
    stream: &mut LidarStream,
    cameras: &[usize],
    mut send: impl FnMut(super::view_stage::SectorMsg) -> bool,
) -> bool {
    let assembler = stream.assembler();
    while let Some(ev) = assembler.poll_sector_swept() {
        let Some(&camera) = cameras.get(ev.sector.index()) else {
            continue;
        };
        let mut points = Vec::with_capacity(ev.points as usize);
        // An evicted sector (history overrun) has no points to fuse.
        if assembler.swept_points_into(&ev, &mut points).is_err() {
            continue;
        }
        let msg = super::view_stage::SectorMsg {
            camera,
            revolution: ev.revolution,
            end_ns: ev.end_ns,
            points,
        };
        if !send(msg) {
            return false;
        }
    }
    true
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
        let settings = CaptureSettings::new(cam.name.clone(), stamp);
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
                        exposure: camera::Exposure::Manual {
                            exposure_ns: stamp.exposure_ns,
                        },
                        controls: Vec::new(),
                    },
                };
                (CameraOpener::V4l2(opener), 0, None)
            }
            CameraSource::Recording { dir, .. } => {
                let rdir = dir.join(&cam.name);
                let rec = Recording::open(&rdir).map_err(|e| PipelineError::Camera {
                    camera: cam.name.clone(),
                    reason: format!("recording {}: {e}", rdir.display()),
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
                    });
                }
                let first = rec.frames.first().map(|f| f.meta.time_ns).ok_or_else(|| {
                    PipelineError::Camera {
                        camera: cam.name.clone(),
                        reason: format!("recording {} has no frames", rdir.display()),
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
            return Err(PipelineError::Config {
                field: "cameras.rate",
                reason: format!("{b:?} differs from the LiDAR replay's {a:?}"),
            });
        }
    }
    if rates.contains(&Some(ReplayRate::AsFastAsPossible)) {
        let both = matches!(
            (lidar, cameras),
            (LidarSource::Pcap { .. }, CameraSource::Recording { .. })
        );
        if !both {
            return Err(PipelineError::Config {
                field: "rate",
                reason: "as-fast-as-possible needs both the LiDAR and the cameras replayed"
                    .to_owned(),
            });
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
