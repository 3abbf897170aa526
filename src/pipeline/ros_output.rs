//! The MCAP recording of the fused output (ROS 2 profile: the format
//! `ros2 bag record -s mcap` writes and Foxglove, Lichtblick and `rosbags`
//! open), written by the fuse stage after each fused frame is published.
//!
//! The stage only encodes (a 30k-point cloud in ~50 µs) and queues: the
//! `mcap-record` writer thread does the file I/O behind a bounded queue, so
//! a slow or full disk drops messages and counts them
//! ([`Counter::mcap_dropped`]), and never holds the pipeline back. A write
//! error stops the recording alone; publishing goes on. So does a
//! recording that cannot even start (a read-only or missing directory):
//! the error is logged with its cause and every message is counted as
//! dropped, but the vehicle keeps its perception.
//!
//! Topics: see [`crate::export::Topics`]. `camera_info` and `/tf_static`
//! are written at the start and again once a second of scan time, so a
//! rotated file or a reader that seeks into the middle still has them.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use mcap_record::{ChannelId, Compression, Recorder, Recording};
use ros2_msgs::hydraview_msgs::SyncStatus;
use ros2_msgs::point_cloud::{encode_colored_cloud, encode_velodyne_cloud};
use ros2_msgs::sensor_msgs::{CameraInfo, CompressedImage, PointCloud2};
use ros2_msgs::std_msgs::Header;
use ros2_msgs::tf2_msgs::TFMessage;
use ros2_msgs::{CdrEncode, RosMessage};
use velodyne::scan::Scan;

use super::fuse_stage::CameraCtx;
use super::stats::{Counter, PipelineStats};
use crate::export::{self, Topics, UtcMapping, LIDAR_FRAME};
use crate::fusion::ColoredPoint;
use crate::rig::Rig;
use crate::sync::SyncDecision;

/// What to record and where.
#[derive(Clone, Debug, PartialEq)]
pub struct McapConfig {
    /// File path, with `%Y %m %d %H %M %S` replaced by the UTC time the
    /// file is opened (an existing file is never overwritten).
    pub path: String,
    /// Topic namespace (`""`: [`export::DEFAULT_NAMESPACE`]).
    pub namespace: String,
    /// Start a new file past this size.
    pub rotate_bytes: Option<u64>,
    /// Start a new file after this long.
    pub rotate_after: Option<Duration>,
}

impl McapConfig {
    /// Record into `path` under the default namespace, no rotation.
    pub fn new(path: impl Into<String>) -> McapConfig {
        McapConfig {
            path: path.into(),
            namespace: String::new(),
            rotate_bytes: None,
            rotate_after: None,
        }
    }
}

struct CameraChannels {
    image: ChannelId,
    info: ChannelId,
}

/// Encodes each fused frame's topics into a running recording.
pub(super) struct McapOutput {
    /// `None` once finished.
    recording: Option<Recording>,
    utc: UtcMapping,
    rig: Rig,
    names: Vec<String>,
    points: ChannelId,
    points_colored: ChannelId,
    sync: ChannelId,
    tf_static: ChannelId,
    cameras: Vec<CameraChannels>,
    /// Scan time of the last camera_info and tf_static.
    static_at_ns: Option<u64>,
    velodyne: Vec<ros2_msgs::point_cloud::VelodynePoint>,
    colored: Vec<ros2_msgs::point_cloud::ColoredPoint>,
    jpeg: Vec<u8>,
    stats: Arc<PipelineStats>,
    reported_error: bool,
}

/// How often camera_info and tf_static are repeated, in scan time.
const STATIC_EVERY_NS: u64 = 1_000_000_000;

impl McapOutput {
    /// Opens the first file and starts the writer thread. If the file
    /// cannot be opened, the error is logged and the output only counts
    /// what it could not record.
    pub fn start(
        config: &McapConfig,
        rig: &Rig,
        utc: UtcMapping,
        stats: Arc<PipelineStats>,
    ) -> McapOutput {
        let topics = Topics::new(&config.namespace, rig);
        // JPEG does not compress (zstd: 96 % for +3.7 ms a frame, measured
        // in mcap-record): chunks are stored as they are.
        let mut rec = Recorder::new(config.path.clone()).compression(Compression::None);
        if let Some(b) = config.rotate_bytes {
            rec = rec.rotate_size(b);
        }
        if let Some(d) = config.rotate_after {
            rec = rec.rotate_duration(d);
        }
        let cloud_schema = PointCloud2::schema();
        let points = rec.add_channel(&topics.points, PointCloud2::TYPE_NAME, &cloud_schema);
        let points_colored = rec.add_channel(
            &topics.points_colored,
            PointCloud2::TYPE_NAME,
            &cloud_schema,
        );
        let sync = rec.add_channel(&topics.sync, SyncStatus::TYPE_NAME, &SyncStatus::schema());
        let tf_static = rec.add_channel(
            &topics.tf_static,
            TFMessage::TYPE_NAME,
            &TFMessage::schema(),
        );
        let image_schema = CompressedImage::schema();
        let info_schema = CameraInfo::schema();
        let cameras = topics
            .cameras
            .iter()
            .map(|c| CameraChannels {
                image: rec.add_channel(&c.fused_image, CompressedImage::TYPE_NAME, &image_schema),
                info: rec.add_channel(&c.camera_info, CameraInfo::TYPE_NAME, &info_schema),
            })
            .collect();
        rec.add_metadata("hydraview", metadata(rig, &topics, utc));
        let recording = match rec.start() {
            Ok(r) => Some(r),
            Err(source) => {
                tracing::error!(
                    "MCAP recording {}: {}: not recording; publishing goes on",
                    config.path,
                    error_chain(&source)
                );
                None
            }
        };
        McapOutput {
            recording,
            utc,
            rig: rig.clone(),
            names: rig.cameras.iter().map(|c| c.name.clone()).collect(),
            points,
            points_colored,
            sync,
            tf_static,
            cameras,
            static_at_ns: None,
            velodyne: Vec::new(),
            colored: Vec::new(),
            jpeg: Vec::new(),
            stats,
            reported_error: false,
        }
    }

    fn log(&mut self, channel: ChannelId, stamp_utc_ns: u64, data: Vec<u8>) {
        let Some(recording) = &self.recording else {
            self.stats.bump(Counter::mcap_dropped);
            return;
        };
        if recording.try_log(channel, stamp_utc_ns, stamp_utc_ns, data) {
            self.stats.bump(Counter::mcap_messages);
        } else {
            self.stats.bump(Counter::mcap_dropped);
            if !self.reported_error {
                if let Some(e) = recording.stats().last_error {
                    // The writer thread logged the cause; say once here
                    // what it means for the daemon.
                    tracing::error!(
                        "MCAP recording stopped ({e}); publishing goes on, messages are counted as dropped"
                    );
                    self.reported_error = true;
                }
            }
        }
    }

    /// Records one fused frame: its scan, colored cloud (per camera), the
    /// chosen JPEGs as captured, and its sync decisions.
    pub fn on_fused<'a>(
        &mut self,
        scan: &Scan,
        decisions: &[SyncDecision],
        clouds: impl Iterator<Item = &'a [ColoredPoint]>,
        cameras: &[CameraCtx],
    ) {
        let scan_utc = self.utc.utc_ns(scan.start_ns);
        if self
            .static_at_ns
            .is_none_or(|t| scan.start_ns.saturating_sub(t) >= STATIC_EVERY_NS)
        {
            self.static_at_ns = Some(scan.start_ns);
            let tf = export::tf_static(&self.rig, scan_utc).to_cdr();
            self.log(self.tf_static, scan_utc, tf);
            for i in 0..self.cameras.len() {
                let info = self
                    .rig
                    .cameras
                    .get(i)
                    .map(|c| export::camera_info(c, scan_utc).to_cdr());
                if let Some(info) = info {
                    self.log(self.cameras[i].info, scan_utc, info);
                }
            }
        }

        let mut buf = Vec::new();
        export::velodyne_points(&scan.points, scan.start_ns, &mut self.velodyne);
        encode_velodyne_cloud(
            &Header::new(scan_utc, LIDAR_FRAME),
            &self.velodyne,
            &mut buf,
        );
        self.log(self.points, scan_utc, buf);

        self.colored.clear();
        let mut colored = std::mem::take(&mut self.colored);
        for c in clouds {
            let mut part = Vec::new();
            export::colored_points(c, &mut part);
            colored.extend_from_slice(&part);
        }
        let mut buf = Vec::new();
        encode_colored_cloud(&Header::new(scan_utc, LIDAR_FRAME), &colored, &mut buf);
        self.colored = colored;
        self.log(self.points_colored, scan_utc, buf);

        for d in decisions {
            let (Some(frame), Some(ctx), Some(ch)) =
                (d.frame, cameras.get(d.camera), self.cameras.get(d.camera))
            else {
                continue;
            };
            let image = ch.image;
            if ctx.ring.copy_frame(frame.seq, &mut self.jpeg).is_none() {
                // Overwritten in the ring since the decision: nothing to
                // record as captured.
                self.stats.bump(Counter::mcap_dropped);
                continue;
            }
            let stamp = self.utc.utc_ns(frame.time_ns);
            let name = self.names.get(d.camera).cloned().unwrap_or_default();
            let msg = CompressedImage {
                header: Header::new(stamp, name),
                format: "jpeg".into(),
                data: &self.jpeg,
            }
            .to_cdr();
            self.log(image, stamp, msg);
        }

        let sync = export::sync_status(
            scan.seq,
            scan.start_ns,
            scan.end_ns,
            decisions,
            &self.names,
            scan_utc,
        )
        .to_cdr();
        self.log(self.sync, scan_utc, sync);
    }

    /// Closes the file with its summary and says what was recorded.
    fn finish(&mut self) {
        let Some(recording) = self.recording.take() else {
            return;
        };
        match recording.finish() {
            Ok(s) => tracing::info!(
                "MCAP recording: {} messages in {} file(s), {} dropped, {} bytes",
                s.messages_written,
                s.files_opened,
                s.messages_dropped,
                s.bytes_written
            ),
            Err(e) => tracing::error!("MCAP recording did not close cleanly: {e}"),
        }
    }
}

impl Drop for McapOutput {
    fn drop(&mut self) {
        self.finish();
    }
}

/// `error: cause: cause…`, the whole source chain on one log line.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        next = cause.source();
    }
    s
}

/// The `hydraview` metadata record: enough to recover the monotonic time of
/// every stamp and to know the rig the recording was made with.
fn metadata(rig: &Rig, topics: &Topics, utc: UtcMapping) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(
        "realtime_minus_monotonic_ns".to_owned(),
        utc.realtime_minus_monotonic_ns.to_string(),
    );
    m.insert("namespace".to_owned(), topics.namespace.clone());
    m.insert("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
    m.insert("host".to_owned(), host_name());
    m.insert("rig_toml".to_owned(), rig.to_toml_string());
    m
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}

/// `CLOCK_REALTIME − CLOCK_MONOTONIC` now: both clocks read back to back,
/// the pair with the shortest monotonic gap of a few tries.
pub(super) fn measure_utc() -> UtcMapping {
    let mut best: Option<(u64, i64)> = None;
    for _ in 0..5 {
        let m0 = velodyne::udp::monotonic_ns();
        let real = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let m1 = velodyne::udp::monotonic_ns();
        let gap = m1.saturating_sub(m0);
        let offset = real - (m0 / 2 + m1 / 2) as i64;
        if best.is_none_or(|(g, _)| gap < g) {
            best = Some((gap, offset));
        }
    }
    UtcMapping::new(best.map_or(0, |(_, o)| o))
}
