//! Publishes synthetic velodyne clouds of growing size on
//! `/hydraview/points`, loopback only (interface `lo`, no multicast, peer
//! 127.0.0.1): the probe of the largest message that still arrives.
//!
//! `cargo run --release -p ros2-dds --example publish_clouds -- DOMAIN
//! POINTS...` publishes, for each point count, 10 clouds at 5 Hz (header
//! stamp = the point count, so the subscriber can tell them apart), after
//! waiting 3 s for discovery. Read them with
//! `tests/ros2_dds/count_clouds.py --domain DOMAIN`.

use std::net::Ipv4Addr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use ros2_dds::{DdsConfig, DdsPublisher, TopicId, TopicQos, TopicSpec};
use ros2_msgs::point_cloud::{encode_velodyne_cloud, VelodynePoint};
use ros2_msgs::std_msgs::Header;

fn main() {
    let mut args = std::env::args().skip(1);
    let domain_id: u16 = args.next().and_then(|a| a.parse().ok()).unwrap_or(77);
    let sizes: Vec<usize> = args.filter_map(|a| a.parse().ok()).collect();
    let config = DdsConfig {
        domain_id,
        interface: Some("lo".into()),
        multicast: false,
        peers: vec![Ipv4Addr::LOCALHOST.into()],
        ..DdsConfig::default()
    };
    let topics = vec![TopicSpec {
        name: "/hydraview/points".into(),
        type_name: "sensor_msgs/msg/PointCloud2".into(),
        qos: TopicQos::SensorData,
    }];
    let publisher = match DdsPublisher::start(&config, topics, None) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("publish_clouds: {e}");
            std::process::exit(1);
        }
    };
    std::thread::sleep(Duration::from_secs(3));
    for &n in &sizes {
        let points: Vec<VelodynePoint> = (0..n)
            .map(|i| VelodynePoint {
                x: i as f32,
                y: 0.0,
                z: 0.0,
                intensity: 1.0,
                ring: 0,
                time: 0.0,
            })
            .collect();
        for _ in 0..10 {
            let mut buf = Vec::new();
            encode_velodyne_cloud(&Header::new(n as u64, "lidar"), &points, &mut buf);
            let now = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64);
            publisher.offer(TopicId(0), buf, Some(now));
            std::thread::sleep(Duration::from_millis(200));
        }
        eprintln!("publish_clouds: 10 × {n} points ({} bytes)", n * 24);
    }
    std::thread::sleep(Duration::from_secs(1));
    eprintln!("publish_clouds: {:?}", publisher.shutdown());
}
