//! Measures chunk compression (none, zstd, lz4) on camera JPEGs and on
//! LiDAR point clouds: file size and the writer's CPU time per message.
//! The figures in the crate doc come from
//! `cargo run --release -p mcap-record --example chunk_compression`.

use std::time::Instant;

use mcap_record::{Compression, Recorder};
use ros2_msgs::point_cloud::{encode_velodyne_cloud, VelodynePoint};
use ros2_msgs::sensor_msgs::{CompressedImage, PointCloud2};
use ros2_msgs::std_msgs::Header;
use ros2_msgs::{CdrEncode, RosMessage};

/// A 1280x720 camera-like frame (gradients, edges, sensor noise), JPEG quality 85.
fn jpeg_frame(seed: u32) -> Vec<u8> {
    let (w, h) = (1280u16, 720u16);
    let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
    let mut state = seed.wrapping_mul(2_654_435_761) | 1;
    for y in 0..h as u32 {
        for x in 0..w as u32 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let noise = (state % 24) as i32 - 12;
            let block = if (x / 80 + y / 60 + seed) % 3 == 0 {
                60
            } else {
                0
            };
            let base = [
                (x * 255 / 1280) as i32,
                (y * 255 / 720) as i32,
                ((x + y) % 256) as i32,
            ];
            for c in base {
                rgb.push((c + block + noise).clamp(0, 255) as u8);
            }
        }
    }
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 85)
        .encode(&rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .expect("jpeg");
    out
}

/// A VLP-16-like revolution: 16 rings x 1875 azimuths, smooth ranges with noise.
fn cloud(seed: u32) -> Vec<VelodynePoint> {
    let mut points = Vec::with_capacity(30_000);
    let mut state = seed.wrapping_mul(2_654_435_761) | 1;
    for a in 0..1875 {
        let azimuth = a as f32 / 1875.0 * std::f32::consts::TAU;
        for ring in 0..16u16 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let elevation = (-15.0 + 2.0 * ring as f32).to_radians();
            let range = 8.0 + 4.0 * (azimuth * 3.0).sin() + (state % 100) as f32 * 0.002;
            points.push(VelodynePoint {
                x: range * elevation.cos() * azimuth.cos(),
                y: range * elevation.cos() * azimuth.sin(),
                z: range * elevation.sin(),
                intensity: (state % 64) as f32,
                ring,
                time: a as f32 * 5.33e-5,
            });
        }
    }
    points
}

fn run(label: &str, compression: Compression, type_name: &str, schema: &str, messages: &[Vec<u8>]) {
    let dir = std::env::temp_dir().join(format!("mcap-record-compression-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let mut rec = Recorder::new(dir.join("m.mcap").to_string_lossy()).compression(compression);
    let ch = rec.add_channel("/t", type_name, schema);
    let rounds = 1; // every message distinct: repeats would flatter zstd
    let recording = rec.start().expect("start");
    let start = Instant::now();
    for _ in 0..rounds {
        for (i, m) in messages.iter().enumerate() {
            while !recording.try_log(ch, i as u64, i as u64, m.clone()) {
                std::thread::yield_now();
            }
        }
    }
    let stats = recording.finish().expect("finish");
    let elapsed = start.elapsed();
    let raw: usize = messages.iter().map(Vec::len).sum::<usize>() * rounds;
    let n = messages.len() * rounds;
    println!(
        "{label:<12} {compression:<5?}: {:>5.1}% of {:.1} MB raw, {:>6.2} ms/message written ({n} messages)",
        stats.bytes_written as f64 * 100.0 / raw as f64,
        raw as f64 / 1e6,
        elapsed.as_secs_f64() * 1e3 / n as f64,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn main() {
    let jpegs: Vec<Vec<u8>> = (0..30)
        .map(|i| {
            let data = jpeg_frame(i);
            CompressedImage {
                header: Header::new(1_700_000_000_000_000_000, "camera"),
                format: "jpeg".into(),
                data: &data,
            }
            .to_cdr()
        })
        .collect();
    let clouds: Vec<Vec<u8>> = (0..30)
        .map(|i| {
            let mut buf = Vec::new();
            encode_velodyne_cloud(&Header::new(0, "velodyne"), &cloud(i), &mut buf);
            buf
        })
        .collect();
    println!(
        "JPEG frame {} kB, cloud {} kB",
        jpegs[0].len() / 1000,
        clouds[0].len() / 1000
    );
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        run(
            "JPEG",
            c,
            CompressedImage::TYPE_NAME,
            &CompressedImage::schema(),
            &jpegs,
        );
    }
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        run(
            "PointCloud2",
            c,
            PointCloud2::TYPE_NAME,
            &PointCloud2::schema(),
            &clouds,
        );
    }
}
