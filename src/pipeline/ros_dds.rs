//! The ROS 2 (DDS) sink of [`super::ros_output::RosOutput`]: the same topic
//! table and the same CDR bytes as the MCAP recording and the Foxglove
//! server, published on a DDS domain by the `ros2-dds` crate (RustDDS).
//!
//! QoS as ROS 2 drivers set them: `/tf_static` and `camera_info` reliable
//! and transient local (keep last 1), so a subscriber that joins late
//! still gets them; everything else sensor data (best effort, keep last
//! 1). Each topic has a latest-only slot in front of the publishing
//! thread: a message still waiting when the next one comes is dropped
//! and counted ([`Counter::ros2_dropped`]). A participant that cannot
//! start is logged once with its cause and the pipeline goes on.

use ros2_dds::{DdsConfig, DdsPublisher, OdometryFeed, TopicId, TopicQos, TopicSpec};

use super::stats::{Counter, PipelineStats};

/// The `[ros2]` output.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Ros2Config {
    /// The DDS participant: domain, interface, multicast, peers.
    pub dds: DdsConfig,
    /// A `nav_msgs/msg/Odometry` topic to subscribe to as the ego-motion
    /// source (absolute ROS 2 name), if any.
    pub odometry_topic: Option<String>,
}

/// The DDS publisher with the writer of each topic of the table.
pub(super) struct DdsSink {
    publisher: DdsPublisher,
    /// Per table topic, its writer (None: not offered over DDS).
    topics: Vec<Option<TopicId>>,
    odometry: Option<OdometryFeed>,
}

/// Whether a topic of that name and type keeps its last message for late
/// subscribers.
fn latched(name: &str, type_name: &str) -> bool {
    name == "/tf_static" || type_name == "sensor_msgs/msg/CameraInfo"
}

impl DdsSink {
    /// Starts the participant with one writer per `(name, type, offered)`
    /// of the table that is offered; the others (depth images) are not
    /// published over DDS. Table indices are kept: topic `i` of the table
    /// is writer `topics[i]`.
    pub fn start<'a>(
        config: &Ros2Config,
        table: impl Iterator<Item = (&'a str, &'a str, bool)>,
    ) -> Option<DdsSink> {
        let mut specs: Vec<TopicSpec> = Vec::new();
        let mut topics: Vec<Option<TopicId>> = Vec::new();
        for (name, type_name, offered) in table {
            if !offered {
                topics.push(None);
                continue;
            }
            topics.push(Some(TopicId(specs.len())));
            specs.push(TopicSpec {
                name: name.to_owned(),
                type_name: type_name.to_owned(),
                qos: if latched(name, type_name) {
                    TopicQos::Latched
                } else {
                    TopicQos::SensorData
                },
            });
        }
        match DdsPublisher::start(&config.dds, specs, config.odometry_topic.as_deref()) {
            Ok(publisher) => {
                tracing::info!(
                    "ROS 2 output on DDS domain {} (node /{})",
                    config.dds.domain_id,
                    config.dds.node_name
                );
                Some(DdsSink {
                    odometry: publisher.odometry(),
                    publisher,
                    topics,
                })
            }
            Err(e) => {
                tracing::error!(
                    "ROS 2 output: {}: not publishing on DDS; the pipeline goes on",
                    super::error_chain(&e)
                );
                None
            }
        }
    }

    /// Whether table topic `topic` is published over DDS.
    pub fn takes(&self, topic: usize) -> bool {
        self.topics.get(topic).is_some_and(Option::is_some)
    }

    /// Offers table topic `topic`'s message; `keep` returns the bytes for
    /// the next sink (a copy goes to DDS), otherwise they are moved.
    pub fn send(
        &self,
        topic: usize,
        source_utc_ns: u64,
        data: Vec<u8>,
        keep: bool,
        stats: &PipelineStats,
    ) -> Option<Vec<u8>> {
        let Some(&Some(id)) = self.topics.get(topic) else {
            return Some(data);
        };
        let (offered, back) = if keep {
            (data.clone(), Some(data))
        } else {
            (data, None)
        };
        if self.publisher.offer(id, offered, Some(source_utc_ns)) {
            stats.bump(Counter::ros2_messages);
        } else {
            stats.bump(Counter::ros2_dropped);
        }
        back
    }

    /// The ego-motion samples, when `odometry_topic` was given: polled by
    /// the stage that compensates the sweep's motion.
    #[allow(dead_code)] // Its consumer is the motion-compensation issue's.
    pub fn odometry(&self) -> Option<&OdometryFeed> {
        self.odometry.as_ref()
    }
}

impl Drop for DdsSink {
    fn drop(&mut self) {
        let s = self.publisher.stats();
        tracing::info!(
            "ROS 2 output: {} messages written to DDS, {} replaced by newer ones, {} write errors",
            s.written,
            s.replaced,
            s.write_errors
        );
        if let Some(f) = &self.odometry {
            tracing::info!(
                "ROS 2 odometry: {} samples received, {} not taken in time, {} undecodable",
                f.received(),
                f.dropped(),
                f.decode_errors()
            );
        }
    }
}
