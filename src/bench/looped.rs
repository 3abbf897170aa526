//! Looping a recording for the bench: the 3 s fixture holds ~29
//! scans, the bench wants hundreds. Copy `n` times, each copy shifted by
//! one period on every clock the pipeline reads (pcap capture time, the
//! sensor's top-of-hour timestamp in each data packet, the frames' time,
//! driver and arrival stamps), so the loop replays as one continuous
//! recording: the LiDAR clock mapping sees no jump, camera sequence
//! numbers keep increasing.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use camera::recording::RecordingError;
use camera::{Recording, RecordingWriter};
use velodyne::packet::{DATA_PACKET_LEN, TIMESTAMP_OFFSET};
use velodyne::pcap::{PcapError, PcapWriteError, PcapWriter};

use crate::rig::Rig;

/// Microseconds in an hour: the sensor's timestamp wraps there.
const HOUR_US: u64 = 3_600_000_000;

/// Why [`write_looped`] failed; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The source capture could not be read.
    #[error("reading {path}")]
    ReadPcap {
        /// The capture.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: PcapError,
    },
    /// The source capture holds no timed data packet.
    #[error("{path}: no timed Velodyne data packets")]
    NoPackets {
        /// The capture.
        path: PathBuf,
    },
    /// A data packet too short for its timestamp.
    #[error("{path} packet {index}: too short")]
    ShortPacket {
        /// The capture.
        path: PathBuf,
        /// Index among the data packets.
        index: usize,
    },
    /// Writing the looped capture failed.
    #[error("writing {path}")]
    WritePcap {
        /// The looped capture.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: PcapWriteError,
    },
    /// A camera recording could not be read or written.
    #[error("camera recording {path}")]
    Camera {
        /// The camera directory.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: RecordingError,
    },
    /// A file or directory of the copy could not be made.
    #[error("writing {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
}

/// What [`write_looped`] made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Looped {
    /// Copies written.
    pub copies: u32,
    /// Shift between copies, ns.
    pub period_ns: u64,
    /// Data packets written.
    pub packets: u64,
    /// Frames written over all cameras.
    pub frames: u64,
}

/// The shift between copies: the LiDAR span plus one packet interval, so
/// the packets (and the sensor clock) carry on across the seam as if the
/// recording went on. A gap would stall the synchronizer at every seam; a
/// rounder period would step the sensor clock against the capture times.
pub fn loop_period_ns(first_ns: u64, last_ns: u64, packet_interval_ns: u64) -> u64 {
    last_ns.saturating_sub(first_ns) + packet_interval_ns.max(1)
}

/// Adds `shift_us` to a data packet's top-of-hour timestamp, wrapping at
/// the hour as the sensor does. `None` when the packet is too short.
pub fn shift_packet_time(packet: &mut [u8], shift_us: u64) -> Option<()> {
    let field = packet.get_mut(TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4)?;
    let old = u64::from(u32::from_le_bytes([field[0], field[1], field[2], field[3]]));
    let new = ((old + shift_us) % HOUR_US) as u32;
    field.copy_from_slice(&new.to_le_bytes());
    Some(())
}

/// Writes `copies` back-to-back copies of the recording in `src`
/// (`lidar.pcap`, `cameras/<name>/`, `rig.toml`) into `dst`.
pub fn write_looped(src: &Path, dst: &Path, rig: &Rig, copies: u32) -> Result<Looped, LoopError> {
    let pcap_in = src.join("lidar.pcap");
    let datagrams =
        velodyne::pcap::read_udp_file(&pcap_in).map_err(|source| LoopError::ReadPcap {
            path: pcap_in.clone(),
            source,
        })?;
    let packets: Vec<_> = datagrams
        .into_iter()
        .filter(|d| d.payload.len() == DATA_PACKET_LEN)
        .filter_map(|d| d.ts_ns.map(|t| (t, d)))
        .collect();
    let camera_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| LoopError::Camera { path, source }
    };
    let mut recordings = Vec::with_capacity(rig.cameras.len());
    for cam in &rig.cameras {
        let dir = src.join("cameras").join(&cam.name);
        recordings.push(Recording::open(&dir).map_err(camera_err(&dir))?);
    }
    let (Some(first), Some(last)) = (packets.first().map(|p| p.0), packets.last().map(|p| p.0))
    else {
        return Err(LoopError::NoPackets { path: pcap_in });
    };
    let interval = (last - first) / (packets.len() as u64 - 1).max(1);
    let period_ns = loop_period_ns(first, last, interval);

    let io_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| LoopError::Io { path, source }
    };
    std::fs::create_dir_all(dst).map_err(io_err(dst))?;
    let rig_path = dst.join("rig.toml");
    std::fs::write(&rig_path, rig.to_toml_string()).map_err(io_err(&rig_path))?;
    let pcap_out = dst.join("lidar.pcap");
    let file = File::create(&pcap_out).map_err(io_err(&pcap_out))?;
    let write_err = |source| LoopError::WritePcap {
        path: pcap_out.clone(),
        source,
    };
    let mut pcap = PcapWriter::new(BufWriter::new(file)).map_err(write_err)?;
    let mut out = Looped {
        copies,
        period_ns,
        packets: 0,
        frames: 0,
    };
    let mut payload = Vec::with_capacity(DATA_PACKET_LEN);
    for copy in 0..u64::from(copies) {
        let shift = copy * period_ns;
        for (index, (ts, d)) in packets.iter().enumerate() {
            payload.clear();
            payload.extend_from_slice(&d.payload);
            shift_packet_time(&mut payload, shift / 1000).ok_or_else(|| {
                LoopError::ShortPacket {
                    path: pcap_in.clone(),
                    index,
                }
            })?;
            pcap.write_udp(ts + shift, d.src, d.dst, &payload)
                .map_err(write_err)?;
            out.packets += 1;
        }
    }
    pcap.flush().map_err(write_err)?;

    let mut bytes = Vec::new();
    for (cam, rec) in rig.cameras.iter().zip(&recordings) {
        let dir = dst.join("cameras").join(&cam.name);
        let mut w = RecordingWriter::create(&dir, rec.format, rec.width, rec.height)
            .map_err(camera_err(&dir))?;
        let seq_step = rec.frames.last().map_or(0, |f| f.meta.seq + 1);
        for copy in 0..u64::from(copies) {
            let shift = copy * period_ns;
            for i in 0..rec.frames.len() {
                // A frame past one period would overlap the next copy.
                let t = rec.frames[i].meta.time_ns;
                if t >= first + period_ns || t + period_ns <= first {
                    continue;
                }
                let f = rec
                    .read_frame(i, &mut bytes)
                    .map_err(camera_err(&rec.dir))?;
                let mut meta = f.meta;
                meta.seq += copy * seq_step;
                meta.time_ns += shift;
                meta.driver_ts_ns += shift;
                meta.arrival_ns += shift;
                w.write(&meta, &bytes).map_err(camera_err(&dir))?;
                out.frames += 1;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_is_the_span_plus_one_packet() {
        assert_eq!(loop_period_ns(0, 2_999_162_543, 1_327_000), 3_000_489_543);
        assert_eq!(loop_period_ns(5, 105, 0), 101, "never the span itself");
    }

    #[test]
    fn packet_time_shifts_and_wraps_at_the_hour() {
        let mut p = vec![0u8; DATA_PACKET_LEN];
        let t = (HOUR_US - 10) as u32;
        p[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4].copy_from_slice(&t.to_le_bytes());
        shift_packet_time(&mut p, 25).unwrap();
        let got = u32::from_le_bytes(
            p[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4]
                .try_into()
                .unwrap(),
        );
        assert_eq!(got, 15);
        assert!(shift_packet_time(&mut [0u8; 10], 1).is_none());
    }

    #[test]
    fn looped_fixture_is_continuous() {
        let src = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"));
        assert!(
            src.join("rig.toml").is_file(),
            "fixture {} missing (regenerate with `hydraview sim`)",
            src.display()
        );
        let rig = Rig::load(&src.join("rig.toml")).unwrap();
        let dst = std::env::temp_dir().join(format!("hv-bench-loop-test-{}", std::process::id()));
        let looped = write_looped(src, &dst, &rig, 2).unwrap();
        let orig = Recording::open(src.join("cameras").join(&rig.cameras[0].name)).unwrap();
        let rec = Recording::open(dst.join("cameras").join(&rig.cameras[0].name)).unwrap();
        assert!(rec.frames.len() > orig.frames.len() && rec.frames.len() <= 2 * orig.frames.len());
        assert!(rec
            .frames
            .windows(2)
            .all(|w| w[0].meta.seq < w[1].meta.seq && w[0].meta.time_ns < w[1].meta.time_ns));
        // The fixture's packets are ~1.33 ms apart; the seam adds no gap.
        assert!(looped.period_ns > 2_999_000_000 && looped.period_ns < 3_001_000_000);
        // At 30 fps the seam keeps the frame spacing.
        let gaps: Vec<u64> = rec
            .frames
            .windows(2)
            .map(|w| w[1].meta.time_ns - w[0].meta.time_ns)
            .collect();
        let max = gaps.iter().max().copied().unwrap_or(0);
        let orig_max = orig
            .frames
            .windows(2)
            .map(|w| w[1].meta.time_ns - w[0].meta.time_ns)
            .max()
            .unwrap_or(0);
        assert!(
            max <= orig_max,
            "seam gap {max} ns > the recording's own {orig_max} ns"
        );
        let d = velodyne::pcap::read_udp_file(dst.join("lidar.pcap")).unwrap();
        assert_eq!(d.len() as u64, looped.packets);
        assert!(d.windows(2).all(|w| w[0].ts_ns < w[1].ts_ns));
        let _ = std::fs::remove_dir_all(&dst);
    }
}
