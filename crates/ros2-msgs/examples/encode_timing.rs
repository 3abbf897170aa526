//! Times the encoding of a 30 000-point cloud in both layouts (the figure
//! quoted in the crate doc). Run: `cargo run --release -p ros2-msgs --example encode_timing`.

use std::time::Instant;

use ros2_msgs::point_cloud::{
    encode_colored_cloud, encode_velodyne_cloud, ColoredPoint, VelodynePoint,
};
use ros2_msgs::std_msgs::Header;

const POINTS: usize = 30_000;
const RUNS: usize = 200;

fn time_it(name: &str, mut encode: impl FnMut(&mut Vec<u8>)) {
    let mut buf = Vec::new();
    encode(&mut buf); // warm-up, and the size
    let bytes = buf.len();
    let mut samples = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        // A fresh buffer each run: the allocation is part of the cost.
        let mut buf = Vec::new();
        let start = Instant::now();
        encode(&mut buf);
        samples.push(start.elapsed());
        std::hint::black_box(&buf);
    }
    samples.sort();
    println!(
        "{name}: {POINTS} points, {bytes} bytes: median {:?}, min {:?}, p95 {:?} ({RUNS} runs, fresh buffer each)",
        samples[RUNS / 2],
        samples[0],
        samples[RUNS * 95 / 100],
    );
}

fn main() {
    let header = Header::new(1_700_000_000_123_456_789, "velodyne");
    let velodyne: Vec<VelodynePoint> = (0..POINTS)
        .map(|i| VelodynePoint {
            x: i as f32 * 0.01,
            y: -(i as f32) * 0.02,
            z: 1.5,
            intensity: (i % 256) as f32,
            ring: (i % 16) as u16,
            time: i as f32 * 3.3e-6,
        })
        .collect();
    let colored: Vec<ColoredPoint> = (0..POINTS)
        .map(|i| ColoredPoint {
            x: i as f32 * 0.01,
            y: -(i as f32) * 0.02,
            z: 1.5,
            intensity: (i % 256) as f32,
            r: i as u8,
            g: (i >> 8) as u8,
            b: 7,
            camera: (i % 6) as u8,
        })
        .collect();
    time_it("velodyne layout", |buf| {
        encode_velodyne_cloud(&header, &velodyne, buf)
    });
    time_it("colored layout", |buf| {
        encode_colored_cloud(&header, &colored, buf)
    });
}
