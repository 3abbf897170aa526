//! Recording the raw inputs while the pipeline runs: every LiDAR datagram
//! into `lidar.pcap` and every camera frame into `cameras/<name>/` in the
//! camera recording format, on one writer thread so file I/O never touches
//! the receive paths (they hand items over a drop-oldest channel).
//!
//! Pcap capture times are CLOCK_MONOTONIC arrival times, the same clock as
//! the frames' `time_ns`, so a recording replays through
//! [`LidarSource::Pcap`](super::LidarSource::Pcap) +
//! [`CameraSource::Recording`](super::CameraSource::Recording) unchanged.

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};

use camera::{FrameMeta, RecordingWriter};
use crossbeam_channel::Receiver;
use velodyne::pcap::PcapWriter;

use super::ros_output::RawInputs;
use crate::rig::{PixelFormat, Rig};

/// Why recording could not start.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The directory or pcap file could not be created.
    #[error("recording into {path}: {reason}")]
    Create {
        /// The path.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// LiDAR datagrams handed over together: one channel send and one
/// wake-up of the recorder thread per batch instead of per packet (754 a
/// second for a VLP-16), the payloads in one buffer.
pub(super) struct PacketBatch {
    /// Where they were received (the pcap's destination address).
    pub dst: SocketAddrV4,
    packets: Vec<(u64, SocketAddrV4, std::ops::Range<usize>)>,
    bytes: Vec<u8>,
}

impl PacketBatch {
    /// Packets per batch: about a tenth of a second of a VLP-16, so the
    /// recording lags the sensor by no more than that.
    pub const PACKETS: usize = 64;

    /// An empty batch with room for [`PACKETS`](Self::PACKETS) data packets.
    pub fn new(dst: SocketAddrV4) -> PacketBatch {
        PacketBatch {
            dst,
            packets: Vec::with_capacity(Self::PACKETS),
            bytes: Vec::with_capacity(Self::PACKETS * velodyne::packet::DATA_PACKET_LEN),
        }
    }

    /// Adds a datagram that arrived at `ts_ns` from `src`.
    pub fn push(&mut self, ts_ns: u64, src: SocketAddrV4, payload: &[u8]) {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(payload);
        self.packets.push((ts_ns, src, start..self.bytes.len()));
    }

    /// Datagrams held.
    pub fn len(&self) -> usize {
        self.packets.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.packets.is_empty()
    }

    /// (arrival, source, payload) of each, in arrival order.
    pub fn iter(&self) -> impl Iterator<Item = (u64, SocketAddrV4, &[u8])> + '_ {
        self.packets
            .iter()
            .filter_map(|(t, src, r)| Some((*t, *src, self.bytes.get(r.clone())?)))
    }
}

/// One thing to record.
pub(super) enum RecordItem {
    /// LiDAR datagrams, in arrival order.
    Packets(PacketBatch),
    /// A camera frame as captured.
    Frame {
        camera: usize,
        /// As captured (a replay's recording clock).
        meta: FrameMeta,
        /// Exposure midpoint on the pipeline's clock (a replay's stamps
        /// shifted as the synchronizer sees them).
        time_ns: u64,
        /// When the camera task dequeued it (CLOCK_MONOTONIC of this host).
        arrival_ns: u64,
        bytes: Vec<u8>,
    },
}

/// The open files of a recording.
pub(super) struct Recorder {
    pcap: PcapWriter<BufWriter<File>>,
    cameras: Vec<RecordingWriter>,
    dir: PathBuf,
    pcap_failed: bool,
    frame_failed: bool,
}

impl Recorder {
    /// Creates `dir/lidar.pcap` and `dir/cameras/<name>/` for every camera.
    pub fn create(dir: &Path, rig: &Rig) -> Result<Recorder, RecordError> {
        let create = |path: &Path, reason: String| RecordError::Create {
            path: path.to_path_buf(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| create(dir, e.to_string()))?;
        let pcap_path = dir.join("lidar.pcap");
        let file = File::create(&pcap_path).map_err(|e| create(&pcap_path, e.to_string()))?;
        let pcap =
            PcapWriter::new(BufWriter::new(file)).map_err(|e| create(&pcap_path, e.to_string()))?;
        let mut cameras = Vec::new();
        for cam in &rig.cameras {
            let cdir = dir.join("cameras").join(&cam.name);
            let format = match cam.format {
                PixelFormat::Mjpg => camera::PixelFormat::Mjpeg,
                PixelFormat::Yuyv => camera::PixelFormat::Yuyv,
            };
            let w = RecordingWriter::create(&cdir, format, cam.width, cam.height)
                .map_err(|e| create(&cdir, e.to_string()))?;
            cameras.push(w);
        }
        Ok(Recorder {
            pcap,
            cameras,
            dir: dir.to_path_buf(),
            pcap_failed: false,
            frame_failed: false,
        })
    }

    /// Writes one item. A failing write is logged once per kind and the
    /// recording goes on.
    fn write(&mut self, item: &RecordItem) {
        let (pcap_failed, frame_failed) = (&mut self.pcap_failed, &mut self.frame_failed);
        {
            match item {
                RecordItem::Packets(batch) => {
                    for (ts_ns, src, payload) in batch.iter() {
                        if let Err(e) = self.pcap.write_udp(ts_ns, src, batch.dst, payload) {
                            if !*pcap_failed {
                                tracing::warn!("recording {}/lidar.pcap: {e}", self.dir.display());
                                *pcap_failed = true;
                            }
                        }
                    }
                }
                RecordItem::Frame {
                    camera,
                    meta,
                    bytes,
                    ..
                } => {
                    let Some(w) = self.cameras.get_mut(*camera) else {
                        return;
                    };
                    if let Err(e) = w.write(meta, bytes) {
                        if !*frame_failed {
                            tracing::warn!("recording camera {camera}: {e}");
                            *frame_failed = true;
                        }
                    }
                }
            }
        }
    }

    fn finish(&mut self) {
        if let Err(e) = self.pcap.flush() {
            tracing::warn!("recording {}/lidar.pcap: flush: {e}", self.dir.display());
        }
    }
}

/// The recorder thread: writes every item to the directory recording and
/// the MCAP raw-input topics (whichever are on) until every sender is gone.
pub(super) fn run(
    mut dir: Option<Recorder>,
    mut raw: Option<RawInputs>,
    items: Receiver<RecordItem>,
) {
    super::sources::run_in_background("hv-record");
    // Everything queued at a wake-up, then a nap, as the MCAP writer does:
    // a wake-up per frame (180 a second) spent more in the channel's
    // spin-then-yield wait than in writing.
    while let Ok(first) = items.recv() {
        for item in std::iter::once(first).chain(items.try_iter()) {
            write_item(&mut dir, &mut raw, item);
        }
        std::thread::sleep(mcap_record::DEFAULT_WAKE_INTERVAL);
    }
    if let Some(d) = dir.as_mut() {
        d.finish();
    }
}

/// One item into the directory recording and the MCAP raw inputs.
fn write_item(dir: &mut Option<Recorder>, raw: &mut Option<RawInputs>, item: RecordItem) {
    {
        if let Some(d) = dir.as_mut() {
            d.write(&item);
        }
        if let Some(r) = raw.as_mut() {
            match &item {
                RecordItem::Packets(batch) => {
                    for (ts_ns, _, payload) in batch.iter() {
                        r.packet(ts_ns, payload);
                    }
                }
                RecordItem::Frame {
                    camera,
                    time_ns,
                    arrival_ns,
                    bytes,
                    ..
                } => r.frame(*camera, *time_ns, *arrival_ns, bytes),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::Ipv4Addr;

    #[test]
    fn a_packet_batch_gives_back_what_it_took_in_order() {
        let dst = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 2368);
        let src = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 201), 2368);
        let mut b = PacketBatch::new(dst);
        assert!(b.is_empty());
        b.push(10, src, &[1, 2, 3]);
        b.push(20, src, &[]);
        b.push(30, src, &[9; 1206]);
        assert_eq!(b.len(), 3);
        let got: Vec<(u64, usize, u8)> = b
            .iter()
            .map(|(t, s, p)| {
                assert_eq!(s, src);
                (t, p.len(), p.first().copied().unwrap_or(0))
            })
            .collect();
        assert_eq!(got, vec![(10, 3, 1), (20, 0, 0), (30, 1206, 9)]);
    }
}
