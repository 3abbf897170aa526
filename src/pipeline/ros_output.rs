//! The fused output in ROS 2 messages, encoded once per fused frame and
//! handed to every sink configured: the MCAP recording (ROS 2 profile: the
//! format `ros2 bag record -s mcap` writes and Foxglove, Lichtblick and
//! `rosbags` open) and the Foxglove WebSocket live server. Both sinks see
//! the same topic table ([`Topics`]), registered once from one list.
//!
//! The fuse stage only encodes (a 30k-point cloud in ~50 µs) and hands
//! over: the `mcap-record` writer thread does the file I/O behind a bounded
//! queue, and the live server keeps the newest message per client and
//! subscription. A slow or full disk, or a slow client, drops messages and
//! counts them ([`Counter::mcap_dropped`], the server's stats), never holds
//! the pipeline back. A write error stops the recording alone; publishing
//! goes on. So does a recording that cannot even start (a read-only or
//! missing directory) or a live server whose port is taken: the error is
//! logged with its cause, but the vehicle keeps its perception. A topic
//! no sink wants (no recording, no live subscriber) is not encoded.
//!
//! `camera_info` and `/tf_static` are sent at the start and again once a
//! second of scan time, so a rotated file, a reader that seeks into the
//! middle or a client that connects late still has them.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use foxglove_live::{Channel, Server};
use mcap_record::{Compression, Recorder, Recording};
use ros2_msgs::hydraview_msgs::SyncStatus;
use ros2_msgs::point_cloud::{encode_colored_cloud, encode_velodyne_cloud};
use ros2_msgs::sensor_msgs::{encode_depth_32fc1, CameraInfo, CompressedImage, Image, PointCloud2};
use ros2_msgs::std_msgs::{Header, Time};
use ros2_msgs::tf2_msgs::TFMessage;
use ros2_msgs::velodyne_msgs::{VelodynePacket, VelodyneScan, VELODYNE_PACKET_SIZE};
use ros2_msgs::{CdrEncode, RosMessage};
use velodyne::scan::Scan;

use super::cameras::CameraCtx;
use super::gps_time::ExportClock;
use super::ros_dds::{DdsSink, Ros2Config};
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
    /// Start a new file past this size.
    pub rotate_bytes: Option<u64>,
    /// Start a new file after this long.
    pub rotate_after: Option<Duration>,
    /// Also record the raw inputs: every LiDAR packet (a
    /// `velodyne_msgs/msg/VelodyneScan` per revolution, as the ROS velodyne
    /// driver records them) and every captured frame
    /// (`<ns>/<camera>/image_raw/compressed`).
    pub raw_inputs: bool,
    /// Also record `<ns>/fused/<camera>/depth`: each fused frame's depth
    /// layer as a 32FC1 `sensor_msgs/msg/Image` (1.2 MB a camera at
    /// 640×480, 74 MB/s for six at 10 Hz: off unless asked for).
    pub depth: bool,
}

impl McapConfig {
    /// Record into `path`, no rotation.
    pub fn new(path: impl Into<String>) -> McapConfig {
        McapConfig {
            path: path.into(),
            rotate_bytes: None,
            rotate_after: None,
            raw_inputs: true,
            depth: false,
        }
    }
}

/// The ROS 2 outputs of the pipeline.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosOutputConfig {
    /// Topic namespace of every ROS output (`""`:
    /// [`export::DEFAULT_NAMESPACE`]).
    pub namespace: String,
    /// Record as MCAP.
    pub mcap: Option<McapConfig>,
    /// Serve live over the Foxglove WebSocket protocol on this address.
    pub foxglove: Option<SocketAddr>,
    /// Publish on ROS 2 over DDS.
    pub ros2: Option<Ros2Config>,
    /// Where the UTC stamps come from (`[record] time_source`).
    pub time_source: super::TimeSource,
}

impl RosOutputConfig {
    /// Whether any ROS output is configured.
    pub fn any(&self) -> bool {
        self.mcap.is_some() || self.foxglove.is_some() || self.ros2.is_some()
    }
}

/// Index of a topic in the table both sinks registered.
#[derive(Clone, Copy)]
struct Topic(usize);

struct CameraTopics {
    image: Topic,
    info: Topic,
    depth: Topic,
}

/// The table of topics: (name, type, schema, recorded), in registration
/// order. A topic not recorded is still served live when subscribed.
struct TopicTable {
    defs: Vec<(String, &'static str, String, bool)>,
}

impl TopicTable {
    fn add(&mut self, name: &str, type_name: &'static str, schema: String) -> Topic {
        self.add_maybe_recorded(name, type_name, schema, true)
    }

    fn add_maybe_recorded(
        &mut self,
        name: &str,
        type_name: &'static str,
        schema: String,
        recorded: bool,
    ) -> Topic {
        self.defs
            .push((name.to_owned(), type_name, schema, recorded));
        Topic(self.defs.len() - 1)
    }
}

/// The recording, with its channel of every topic.
struct McapSink {
    recording: Arc<Recording>,
    /// By topic; `None` for a topic not recorded.
    channels: Vec<Option<mcap_record::ChannelId>>,
    reported_error: bool,
    /// The raw-input topics, if recorded.
    raw: Option<RawTopics>,
}

/// The raw-input topics of a recording.
#[derive(Clone)]
struct RawTopics {
    packets: mcap_record::ChannelId,
    images: Vec<mcap_record::ChannelId>,
}

/// The live server, with its channel of every topic.
struct LiveSink {
    server: Server,
    channels: Vec<foxglove_live::ChannelId>,
}

/// Encodes each fused frame's topics for the sinks.
pub(super) struct RosOutput {
    mcap: Option<McapSink>,
    /// The recording was configured but could not start: what it would
    /// have taken is counted as dropped.
    mcap_failed: bool,
    live: Option<LiveSink>,
    dds: Option<DdsSink>,
    /// UTC of the current fused frame's scan end: the DDS source timestamp
    /// of its messages (what a subscriber's latency is measured from).
    frame_end_utc_ns: u64,
    utc: UtcMapping,
    /// The mapping `utc` is refreshed from (host, or GPS once locked).
    clock: Arc<ExportClock>,
    time: super::gps_time::RecordedTime,
    rig: Rig,
    names: Vec<String>,
    points: Topic,
    points_colored: Topic,
    sync: Topic,
    tf_static: Topic,
    cameras: Vec<CameraTopics>,
    /// Scan time of the last camera_info and tf_static.
    static_at_ns: Option<u64>,
    velodyne: Vec<ros2_msgs::point_cloud::VelodynePoint>,
    colored: Vec<ros2_msgs::point_cloud::ColoredPoint>,
    jpeg: Vec<u8>,
    depth: Vec<f32>,
    stats: Arc<PipelineStats>,
}

/// How often camera_info and tf_static are repeated, in scan time.
const STATIC_EVERY_NS: u64 = 1_000_000_000;

impl RosOutput {
    /// The outputs `config` asks for, started, if any.
    pub fn for_pipeline(
        config: &super::PipelineConfig,
        stats: &Arc<PipelineStats>,
        clock: &Arc<ExportClock>,
    ) -> Option<RosOutput> {
        config
            .ros
            .any()
            .then(|| RosOutput::start(&config.ros, &config.rig, clock.clone(), stats.clone()))
    }

    /// Starts the configured sinks. One that cannot start is logged and
    /// left out; the pipeline runs all the same.
    pub fn start(
        config: &RosOutputConfig,
        rig: &Rig,
        clock: Arc<ExportClock>,
        stats: Arc<PipelineStats>,
    ) -> RosOutput {
        let utc = clock.mapping();
        let topics = Topics::new(&config.namespace, rig);
        let mut table = TopicTable { defs: Vec::new() };
        let cloud_schema = PointCloud2::schema();
        let points = table.add(&topics.points, PointCloud2::TYPE_NAME, cloud_schema.clone());
        let points_colored =
            table.add(&topics.points_colored, PointCloud2::TYPE_NAME, cloud_schema);
        let sync = table.add(&topics.sync, SyncStatus::TYPE_NAME, SyncStatus::schema());
        let tf_static = table.add(&topics.tf_static, TFMessage::TYPE_NAME, TFMessage::schema());
        let cameras = topics
            .cameras
            .iter()
            .map(|c| CameraTopics {
                image: table.add(
                    &c.fused_image,
                    CompressedImage::TYPE_NAME,
                    CompressedImage::schema(),
                ),
                info: table.add(&c.camera_info, CameraInfo::TYPE_NAME, CameraInfo::schema()),
                depth: table.add_maybe_recorded(
                    &c.fused_depth,
                    Image::TYPE_NAME,
                    Image::schema(),
                    config.mcap.as_ref().is_some_and(|m| m.depth),
                ),
            })
            .collect();
        let recorded = metadata(rig, &topics, utc, &clock);
        let mcap = config
            .mcap
            .as_ref()
            .and_then(|m| start_mcap(m, &table, &topics, recorded.clone()));
        let live = config.foxglove.and_then(|addr| start_live(addr, &table));
        let dds = config.ros2.as_ref().and_then(|c| {
            // Depth images are not offered over DDS: 6 × 32FC1 a scan
            // would be thousands of RTPS fragments (docs/ros2.md).
            DdsSink::start(
                c,
                table
                    .defs
                    .iter()
                    .map(|(n, t, ..)| (n.as_str(), *t, !n.ends_with("/depth"))),
            )
        });
        RosOutput {
            mcap_failed: config.mcap.is_some() && mcap.is_none(),
            mcap,
            live,
            dds,
            frame_end_utc_ns: 0,
            utc,
            time: super::gps_time::RecordedTime::new(recorded),
            clock,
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
            depth: Vec::new(),
            stats,
        }
    }

    /// The ROS 2 odometry subscription's samples, when `[ros2]
    /// odometry_topic` is set and the participant started: the motion
    /// input `[motion] input = "ros2"`.
    pub fn odometry_feed(&self) -> Option<ros2_dds::OdometryFeed> {
        self.dds.as_ref().and_then(|d| d.odometry().cloned())
    }

    /// The recorder of the raw inputs, if they are recorded: handed to the
    /// threads that see the packets and the frames.
    pub fn raw_inputs(&self) -> Option<RawInputs> {
        let mcap = self.mcap.as_ref()?;
        let topics = mcap.raw.clone()?;
        Some(RawInputs {
            recording: Some(mcap.recording.clone()),
            topics,
            names: self.names.clone(),
            utc: self.utc,
            clock: self.clock.clone(),
            stats: self.stats.clone(),
            scan: Vec::new(),
            last_azimuth: None,
        })
    }

    /// Whether some sink takes the next `topic` message now (no encoding
    /// otherwise). A recording that could not start counts the message it
    /// would have taken as dropped here, without it being encoded.
    fn wanted(&self, topic: Topic) -> bool {
        if self.mcap_failed {
            self.stats.bump(Counter::mcap_dropped);
        }
        self.mcap
            .as_ref()
            .is_some_and(|m| m.channels.get(topic.0).is_some_and(Option::is_some))
            || self.dds.as_ref().is_some_and(|d| d.takes(topic.0))
            || self.live.as_ref().is_some_and(|l| {
                l.channels
                    .get(topic.0)
                    .is_some_and(|&c| l.server.has_subscribers(c))
            })
    }

    fn send(&mut self, topic: Topic, stamp_utc_ns: u64, data: Vec<u8>) {
        if let Some(live) = &self.live {
            if let Some(&c) = live.channels.get(topic.0) {
                live.server.publish(c, stamp_utc_ns, &data);
            }
        }
        let data = match &self.dds {
            Some(dds) => {
                let keep = self.mcap.is_some();
                match dds.send(topic.0, self.frame_end_utc_ns, data, keep, &self.stats) {
                    Some(d) => d,
                    None => return,
                }
            }
            None => data,
        };
        let Some(mcap) = self.mcap.as_mut() else {
            return;
        };
        let Some(&Some(channel)) = mcap.channels.get(topic.0) else {
            return;
        };
        if mcap
            .recording
            .try_log(channel, stamp_utc_ns, stamp_utc_ns, data)
        {
            self.stats.bump(Counter::mcap_messages);
            return;
        }
        self.stats.bump(Counter::mcap_dropped);
        if !mcap.reported_error {
            if let Some(e) = mcap.recording.stats().last_error {
                // The writer thread logged the cause; say once here what it
                // means for the daemon.
                tracing::error!(
                    "MCAP recording stopped ({e}); publishing goes on, messages are counted as dropped"
                );
                mcap.reported_error = true;
            }
        }
    }

    /// Sends one fused frame: its scan, colored cloud (per camera), the
    /// chosen JPEGs as captured, and its sync decisions. `compensated`:
    /// the colored cloud is deskewed to the scan end (then stamped at the
    /// scan end, the instant its points are in; else at the scan start
    /// like the raw scan) and the sync status says so.
    pub fn on_fused<'a>(
        &mut self,
        scan: &Scan,
        compensated: bool,
        decisions: &[SyncDecision],
        clouds: impl Iterator<Item = &'a [ColoredPoint]>,
        cameras: &[CameraCtx],
    ) {
        let recording = self.mcap.as_ref().map(|m| m.recording.as_ref());
        self.utc = self.time.update(&self.clock, recording, scan.end_ns);
        let scan_utc = self.utc.utc_ns(scan.start_ns);
        self.frame_end_utc_ns = self.utc.utc_ns(scan.end_ns);
        if self
            .static_at_ns
            .is_none_or(|t| scan.start_ns.saturating_sub(t) >= STATIC_EVERY_NS)
        {
            self.static_at_ns = Some(scan.start_ns);
            if self.wanted(self.tf_static) {
                let tf = export::tf_static(&self.rig, scan_utc).to_cdr();
                self.send(self.tf_static, scan_utc, tf);
            }
            for i in 0..self.cameras.len() {
                let topic = self.cameras[i].info;
                if !self.wanted(topic) {
                    continue;
                }
                if let Some(c) = self.rig.cameras.get(i) {
                    let info = export::camera_info(c, scan_utc).to_cdr();
                    self.send(topic, scan_utc, info);
                }
            }
        }

        if self.wanted(self.points) {
            let mut buf = Vec::new();
            export::velodyne_points(&scan.points, scan.start_ns, &mut self.velodyne);
            encode_velodyne_cloud(
                &Header::new(scan_utc, LIDAR_FRAME),
                &self.velodyne,
                &mut buf,
            );
            self.send(self.points, scan_utc, buf);
        }

        if self.wanted(self.points_colored) {
            let mut colored = std::mem::take(&mut self.colored);
            colored.clear();
            for c in clouds {
                export::colored_points(c, &mut colored);
            }
            let mut buf = Vec::new();
            let stamp = if compensated {
                self.frame_end_utc_ns
            } else {
                scan_utc
            };
            encode_colored_cloud(&Header::new(stamp, LIDAR_FRAME), &colored, &mut buf);
            self.colored = colored;
            self.send(self.points_colored, stamp, buf);
        }

        for d in decisions {
            let (Some(frame), Some(ctx), Some(topic)) = (
                d.frame,
                cameras.get(d.camera),
                self.cameras.get(d.camera).map(|c| c.image),
            ) else {
                continue;
            };
            if !self.wanted(topic) {
                continue;
            }
            if ctx.ring.copy_frame(frame.seq, &mut self.jpeg).is_none() {
                // Overwritten in the ring since the decision: nothing left
                // to send as captured.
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
            self.send(topic, stamp, msg);
        }

        if self.wanted(self.sync) {
            let sync = export::sync_status(
                scan.seq,
                scan.start_ns,
                scan.end_ns,
                decisions,
                &self.names,
                scan_utc,
            )
            .compensated(compensated)
            .to_cdr();
            self.send(self.sync, scan_utc, sync);
        }
    }
}

impl RosOutput {
    /// Whether some sink takes a depth image now: the fuse stage hands
    /// the layers over ([`on_depth`](Self::on_depth)) only then.
    pub fn wants_depth(&self) -> bool {
        self.cameras.iter().any(|c| {
            let t = c.depth;
            self.mcap
                .as_ref()
                .is_some_and(|m| m.channels.get(t.0).is_some_and(Option::is_some))
                || self.live.as_ref().is_some_and(|l| {
                    l.channels
                        .get(t.0)
                        .is_some_and(|&ch| l.server.has_subscribers(ch))
                })
        })
    }

    /// Sends each camera's depth layer of a fused frame (before the frame
    /// is published: the layers live in its shared-memory sample) as a
    /// 32FC1 Image in the camera's optical frame, stamped like its fused
    /// image (the chosen frame's exposure midpoint). "No point" (0 in the
    /// layer) is NaN, the REP 118 convention for float depth. Cameras
    /// without a chosen frame send nothing.
    pub fn on_depth<'a>(
        &mut self,
        decisions: &[SyncDecision],
        layers: impl Iterator<Item = (u32, u32, Option<&'a [f32]>)>,
    ) {
        for (camera, (width, height, depth)) in layers.enumerate() {
            let (Some(depth), Some(topic)) = (depth, self.cameras.get(camera).map(|c| c.depth))
            else {
                continue;
            };
            let Some(frame) = decisions
                .iter()
                .find(|d| d.camera == camera)
                .and_then(|d| d.frame)
            else {
                continue;
            };
            if !self.wanted(topic) {
                continue;
            }
            let stamp = self.utc.utc_ns(frame.time_ns);
            let name = self.names.get(camera).cloned().unwrap_or_default();
            let mut buf = Vec::new();
            self.depth.clear();
            self.depth
                .extend(depth.iter().map(|&z| if z > 0.0 { z } else { f32::NAN }));
            encode_depth_32fc1(
                &Header::new(stamp, name),
                width,
                height,
                &self.depth,
                &mut buf,
            );
            self.send(topic, stamp, buf);
        }
    }
}

impl Drop for RosOutput {
    fn drop(&mut self) {
        if let Some(live) = self.live.take() {
            let s = live.server.stats();
            tracing::info!(
                "Foxglove live server: {} messages sent, {} replaced by newer ones for slow clients",
                s.messages_sent,
                s.messages_dropped
            );
            live.server.shutdown();
        }
        self.dds = None;
        if let Some(mcap) = self.mcap.take() {
            // The raw-input recorder may still hold the recording; the last
            // one to let go closes the file (with its summary).
            if let Ok(recording) = Arc::try_unwrap(mcap.recording) {
                log_finish(recording);
            }
        }
    }
}

fn start_mcap(
    config: &McapConfig,
    table: &TopicTable,
    topics: &Topics,
    metadata: BTreeMap<String, String>,
) -> Option<McapSink> {
    // JPEG does not compress (zstd: 96 % for +3.7 ms a frame, measured in
    // mcap-record): chunks are stored as they are.
    let mut rec = Recorder::new(config.path.clone())
        .compression(Compression::None)
        .writer_nice(super::sources::BACKGROUND_NICE);
    if let Some(b) = config.rotate_bytes {
        rec = rec.rotate_size(b);
    }
    if let Some(d) = config.rotate_after {
        rec = rec.rotate_duration(d);
    }
    let channels = table
        .defs
        .iter()
        .map(|(name, ty, schema, recorded)| recorded.then(|| rec.add_channel(name, ty, schema)))
        .collect();
    let raw = config.raw_inputs.then(|| RawTopics {
        packets: rec.add_channel(
            &topics.velodyne_packets,
            VelodyneScan::TYPE_NAME,
            &VelodyneScan::schema(),
        ),
        images: topics
            .cameras
            .iter()
            .map(|c| {
                rec.add_channel(
                    &c.raw_image,
                    CompressedImage::TYPE_NAME,
                    &CompressedImage::schema(),
                )
            })
            .collect(),
    });
    rec.add_metadata("hydraview", metadata);
    match rec.start() {
        Ok(recording) => Some(McapSink {
            recording: Arc::new(recording),
            channels,
            reported_error: false,
            raw,
        }),
        Err(e) => {
            tracing::error!(
                "MCAP recording {}: {}: not recording; publishing goes on",
                config.path,
                super::error_chain(&e)
            );
            None
        }
    }
}

fn start_live(addr: SocketAddr, table: &TopicTable) -> Option<LiveSink> {
    let server = match Server::builder().bind(addr).name("hydraview").start() {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(
                "Foxglove live server: {}: not serving; publishing goes on",
                super::error_chain(&e)
            );
            return None;
        }
    };
    tracing::info!("Foxglove live server on ws://{}", server.local_addr());
    let channels = table
        .defs
        .iter()
        .map(|(name, ty, schema, _)| {
            server.add_channel(Channel::ros2(name.clone(), *ty, schema.clone()))
        })
        .collect();
    Some(LiveSink { server, channels })
}

fn log_finish(recording: Recording) {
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

/// The most packets one `VelodyneScan` holds: a revolution of the densest
/// model (HDL-32E at 300 rpm: 3620) with margin, so that a stream whose
/// azimuth never wraps still comes out in bounded messages.
const MAX_SCAN_PACKETS: usize = 4096;

/// Records the raw inputs as they arrive: LiDAR packets grouped into one
/// `VelodyneScan` per revolution (a new one where the packets' azimuth
/// wraps), camera frames as captured. Owned by the thread that sees them
/// (the recorder thread in real time, the replay thread when fast).
pub(super) struct RawInputs {
    /// `None` once dropped.
    recording: Option<Arc<Recording>>,
    topics: RawTopics,
    names: Vec<String>,
    utc: UtcMapping,
    /// Where `utc` is refreshed from: the fuse stage may switch it to GPS
    /// (after recording the new mapping); the revolution in flight then
    /// keeps the mapping it started with.
    clock: Arc<ExportClock>,
    stats: Arc<PipelineStats>,
    /// The revolution so far: arrival (monotonic ns) and packet.
    scan: Vec<(u64, [u8; VELODYNE_PACKET_SIZE])>,
    last_azimuth: Option<u16>,
}

impl RawInputs {
    fn log(&self, channel: mcap_record::ChannelId, log_ns: u64, stamp_ns: u64, data: Vec<u8>) {
        let Some(rec) = &self.recording else {
            return;
        };
        if rec.try_log(channel, log_ns, stamp_ns, data) {
            self.stats.bump(Counter::mcap_messages);
        } else {
            self.stats.bump(Counter::mcap_dropped);
        }
    }

    /// A data packet that arrived at `arrival_ns` (monotonic). Other
    /// datagrams (position packets) are not recorded.
    pub fn packet(&mut self, arrival_ns: u64, payload: &[u8]) {
        let Ok(data) = <[u8; VELODYNE_PACKET_SIZE]>::try_from(payload) else {
            return;
        };
        // The first firing block's azimuth, hundredths of a degree.
        let azimuth = u16::from_le_bytes([data[2], data[3]]);
        let wrapped = self
            .last_azimuth
            .is_some_and(|last| u32::from(azimuth) + 18_000 < u32::from(last));
        if wrapped || self.scan.len() >= MAX_SCAN_PACKETS {
            self.flush_scan();
            self.utc = self.clock.mapping();
        }
        self.last_azimuth = Some(azimuth);
        self.scan.push((arrival_ns, data));
    }

    /// A captured frame: its exposure midpoint and arrival (monotonic ns)
    /// and its bytes as the camera delivered them.
    pub fn frame(&self, camera: usize, time_ns: u64, arrival_ns: u64, jpeg: &[u8]) {
        let Some(&channel) = self.topics.images.get(camera) else {
            return;
        };
        let utc = self.clock.mapping();
        let stamp = utc.utc_ns(time_ns);
        let msg = CompressedImage {
            header: Header::new(stamp, self.names.get(camera).cloned().unwrap_or_default()),
            format: "jpeg".into(),
            data: jpeg,
        }
        .to_cdr();
        self.log(channel, utc.utc_ns(arrival_ns), stamp, msg);
    }

    fn flush_scan(&mut self) {
        let Some(&(first, _)) = self.scan.first() else {
            return;
        };
        let stamp = self.utc.utc_ns(first);
        let packets: Vec<VelodynePacket<'_>> = self
            .scan
            .iter()
            .map(|(t, data)| VelodynePacket {
                stamp: Time::from_nanos(self.utc.utc_ns(*t)),
                data,
            })
            .collect();
        let msg = VelodyneScan {
            header: Header::new(stamp, LIDAR_FRAME),
            packets: &packets,
        }
        .to_cdr();
        self.scan.clear();
        self.log(self.topics.packets, stamp, stamp, msg);
    }
}

impl Drop for RawInputs {
    fn drop(&mut self) {
        self.flush_scan();
        if let Some(rec) = self.recording.take() {
            if let Ok(recording) = Arc::try_unwrap(rec) {
                log_finish(recording);
            }
        }
    }
}

/// The `hydraview` metadata record: enough to recover the monotonic time of
/// every stamp and to know the rig the recording was made with.
fn metadata(
    rig: &Rig,
    topics: &Topics,
    utc: UtcMapping,
    clock: &ExportClock,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    // The mapping every stamp is made with; a record written later (the
    // switch to GPS time) replaces it for the messages after it.
    m.insert(
        "realtime_minus_monotonic_ns".to_owned(),
        utc.realtime_minus_monotonic_ns.to_string(),
    );
    m.insert("time_source".to_owned(), clock.in_use().name().to_owned());
    m.insert(
        "time_source_wanted".to_owned(),
        clock.wanted().name().to_owned(),
    );
    m.insert(
        "host_realtime_minus_monotonic_ns".to_owned(),
        clock.host_mapping().realtime_minus_monotonic_ns.to_string(),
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
