//! Replay from an MCAP recording: the raw-input topics of a HydraView
//! recording (`<ns>/velodyne_packets`, `<ns>/<camera>/image_raw/compressed`)
//! written back out as a pcap and camera recordings, which the pipeline
//! then replays through its tested paths ([`LidarSource::Pcap`] over real
//! loopback UDP, [`CameraSource::Recording`] through the camera driver's
//! replay device), in real time or as fast as possible.
//!
//! Converting first rather than adding a third replay path keeps one
//! replay to test and to trust: the decisions of a replayed MCAP are the
//! decisions of the original run, by construction of the times (every
//! stamp's CLOCK_MONOTONIC value is recovered exactly from the offset in
//! the file's `hydraview` metadata). The cost is one streaming pass over
//! the file and the raw inputs' size on disk, both linear in the recording.
//! The file is read with the `mcap` crate's sans-IO linear reader: chunk by
//! chunk, CRCs checked, never the whole file in memory; a file cut short
//! (a daemon killed mid-recording) replays up to its last complete chunk.
//!
//! [`LidarSource::Pcap`]: super::LidarSource::Pcap
//! [`CameraSource::Recording`]: super::CameraSource::Recording

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

use camera::{FrameMeta, RecordingWriter};
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use ros2_msgs::sensor_msgs::CompressedImage;
use ros2_msgs::velodyne_msgs::decode_scan;
use velodyne::pcap::PcapWriter;

use crate::export::UtcMapping;
use crate::rig::{PixelFormat, Rig};

/// Why a recording could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum McapImportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP file is malformed.
    #[error("{path}: not a readable MCAP file: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The reader's error.
        source: mcap::McapError,
    },
    /// The file is no HydraView recording with raw inputs, or does not fit
    /// the rig.
    #[error("{path}: {reason}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        reason: String,
    },
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapImport {
    /// The LiDAR capture (`<out>/lidar.pcap`), for [`super::LidarSource::Pcap`].
    pub pcap: PathBuf,
    /// The camera recordings' parent (`<out>/cameras`), for
    /// [`super::CameraSource::Recording`].
    pub cameras: PathBuf,
    /// LiDAR data packets written.
    pub packets: u64,
    /// Frames written per rig camera.
    pub frames: Vec<u64>,
}

/// Where the raw topics go.
enum Sink {
    Packets,
    Camera(usize),
}

/// Writes the raw inputs of the MCAP recording `path` under `out` as
/// `lidar.pcap` and `cameras/<name>/` for the cameras of `rig`.
pub fn import_mcap(path: &Path, rig: &Rig, out: &Path) -> Result<McapImport, McapImportError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| McapImportError::Io { path: p, source }
    };
    let content = |reason: String| McapImportError::Content {
        path: path.to_path_buf(),
        reason,
    };
    let mut file = File::open(path).map_err(io(path))?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let pcap_path = out.join("lidar.pcap");
    let pcap_file = File::create(&pcap_path).map_err(io(&pcap_path))?;
    let mut pcap = PcapWriter::new(BufWriter::new(pcap_file))
        .map_err(|e| content(format!("creating {}: {e}", pcap_path.display())))?;
    let cameras_dir = out.join("cameras");
    let mut writers = Vec::with_capacity(rig.cameras.len());
    for c in &rig.cameras {
        if c.format != PixelFormat::Mjpg {
            return Err(content(format!(
                "camera {} is {}; recorded frames are JPEG (MJPG cameras only)",
                c.name, c.format
            )));
        }
        let dir = cameras_dir.join(&c.name);
        let w = RecordingWriter::create(&dir, camera::PixelFormat::Mjpeg, c.width, c.height)
            .map_err(|e| content(format!("creating {}: {e}", dir.display())))?;
        writers.push(w);
    }
    // The addresses a replay sends from and to do not matter; these say
    // where the packets came from.
    let src = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 2368);
    let dst = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 2368);

    let mut utc: Option<UtcMapping> = None;
    let mut sinks: HashMap<u16, Sink> = HashMap::new();
    let mut packets = 0u64;
    let mut frames = vec![0u64; rig.cameras.len()];
    let mut failure: Option<McapImportError> = None;
    let mut reader = LinearReader::new_with_options(LinearReaderOptions::default());
    let mut torn = false;
    loop {
        let event = match reader.next_event() {
            None => break,
            Some(Err(e)) => {
                // A file cut short ends in a torn record: what came before
                // it is kept (the recorder writes whole chunks).
                if packets > 0 {
                    tracing::warn!(
                        "{}: stops early ({e}); replaying what came before",
                        path.display()
                    );
                    torn = true;
                    break;
                }
                return Err(McapImportError::Mcap {
                    path: path.to_path_buf(),
                    source: e,
                });
            }
            Some(Ok(ev)) => ev,
        };
        let request = match event {
            LinearReadEvent::ReadRequest(n) => n,
            LinearReadEvent::Record { data, opcode } => {
                let record =
                    mcap::parse_record(opcode, data).map_err(|e| McapImportError::Mcap {
                        path: path.to_path_buf(),
                        source: e,
                    })?;
                match record {
                    Record::Metadata(m) if m.name == "hydraview" => {
                        let offset = m
                            .metadata
                            .get("realtime_minus_monotonic_ns")
                            .and_then(|v| v.parse::<i64>().ok())
                            .ok_or_else(|| {
                                content(
                                    "hydraview metadata without realtime_minus_monotonic_ns".into(),
                                )
                            })?;
                        utc = Some(UtcMapping::new(offset));
                    }
                    Record::Channel(c) => {
                        if c.topic.ends_with("/velodyne_packets") {
                            sinks.insert(c.id, Sink::Packets);
                        } else if let Some(name) = c
                            .topic
                            .strip_suffix("/image_raw/compressed")
                            .and_then(|t| t.rsplit('/').next())
                        {
                            if let Some(i) = rig.cameras.iter().position(|k| k.name == name) {
                                sinks.insert(c.id, Sink::Camera(i));
                            }
                        }
                    }
                    Record::Message { header, data } => {
                        let Some(sink) = sinks.get(&header.channel_id) else {
                            continue;
                        };
                        let Some(utc) = utc else {
                            return Err(content(
                                "no hydraview metadata before the first raw input: not a HydraView \
                                 recording (its stamps cannot be mapped back to CLOCK_MONOTONIC)"
                                    .into(),
                            ));
                        };
                        let r = match sink {
                            Sink::Packets => decode_scan(&data, |stamp, bytes| {
                                let t = utc.mono_ns(stamp.as_nanos());
                                match pcap.write_udp(t, src, dst, bytes) {
                                    Ok(()) => packets += 1,
                                    Err(e) => {
                                        failure.get_or_insert(content(format!(
                                            "writing {}: {e}",
                                            pcap_path.display()
                                        )));
                                    }
                                }
                            })
                            .map(|_| ())
                            .map_err(|e| content(format!("velodyne_packets: {e}"))),
                            Sink::Camera(i) => {
                                let i = *i;
                                CompressedImage::decode(&data)
                                    .map_err(|e| content(format!("{}: {e}", rig.cameras[i].name)))
                                    .and_then(|img| {
                                        let c = &rig.cameras[i];
                                        let seq = frames[i];
                                        let time_ns = utc.mono_ns(img.header.stamp.as_nanos());
                                        let meta = FrameMeta {
                                            seq,
                                            driver_seq: seq as u32,
                                            time_ns,
                                            basis: camera::timestamp::TimeBasis::Monotonic,
                                            driver_ts_ns: time_ns,
                                            flags: 0,
                                            arrival_ns: utc.mono_ns(header.log_time),
                                            dropped_before: 0,
                                            format: camera::PixelFormat::Mjpeg,
                                            width: c.width,
                                            height: c.height,
                                            len: img.data.len(),
                                        };
                                        writers[i]
                                            .write(&meta, img.data)
                                            .map_err(|e| content(format!("{}: {e}", c.name)))?;
                                        frames[i] += 1;
                                        Ok(())
                                    })
                            }
                        };
                        r?;
                        if let Some(e) = failure.take() {
                            return Err(e);
                        }
                    }
                    _ => {}
                }
                continue;
            }
        };
        let buf = reader.insert(request);
        let n = file.read(buf).map_err(io(path))?;
        reader.notify_read(n);
    }
    pcap.flush()
        .map_err(|e| content(format!("writing {}: {e}", pcap_path.display())))?;
    if packets == 0 {
        return Err(content(
            "no LiDAR packets: record with `record.raw_inputs = true` to replay a recording".into(),
        ));
    }
    if torn {
        tracing::info!(
            "{}: imported {packets} packets up to the torn end",
            path.display()
        );
    }
    Ok(McapImport {
        pcap: pcap_path,
        cameras: cameras_dir,
        packets,
        frames,
    })
}
