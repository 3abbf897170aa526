//! Cost of rectifying one 640×480 camera image (`rectify::remap_rgb`),
//! against decoding the same image's JPEG (quality 85, what a USB camera's
//! MJPG stream is near) in the same run: the decode is what the worker
//! thread does for every camera anyway, so the ratio is the extra work
//! `rectify = true` adds. Building the table (once per camera at start)
//! is measured too.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use hydraview::rectify::{remap_rgb, Rectification};
use hydraview::rig::Rig;

const W: u32 = 640;
const H: u32 = 480;

fn front_camera() -> hydraview::rig::Camera {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");
    let rig = Rig::load(std::path::Path::new(path))
        .unwrap_or_else(|e| panic!("bench needs the shipped rig: {e}"));
    let mut cam = rig.cameras[0].clone();
    assert_eq!((cam.width, cam.height), (W, H), "shipped rig is 640×480");
    cam.rectify = true;
    cam
}

/// Shading, edges and texture, so the JPEG is of a realistic size.
fn scene() -> Vec<u8> {
    let mut img = Vec::with_capacity((W * H * 3) as usize);
    for v in 0..H {
        for u in 0..W {
            let (x, y) = (f64::from(u), f64::from(v));
            let check = f64::from((u / 24 + v / 24) % 2);
            let r = 128.0 + 100.0 * (x / 37.0).sin() * (y / 53.0).cos();
            let g = 40.0 + 170.0 * check;
            let b = 128.0 + 60.0 * ((x + 2.0 * y) / 9.0).sin() + 30.0 * ((x * y) / 700.0).cos();
            img.extend([r, g, b].map(|c| c.round().clamp(0.0, 255.0) as u8));
        }
    }
    img
}

fn bench(c: &mut Criterion) {
    let cam = front_camera();
    let rgb = scene();
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 85)
        .encode(&rgb, W as u16, H as u16, jpeg_encoder::ColorType::Rgb)
        .expect("encode");
    let table = Rectification::new(&cam);
    let mut decoded = vec![0u8; rgb.len()];
    let mut out = vec![0u8; rgb.len()];

    let mut g = c.benchmark_group("rectify_640x480");
    g.throughput(Throughput::Elements(u64::from(W * H)));
    g.bench_function("jpeg_decode_baseline", |b| {
        b.iter(|| camera::decode_mjpeg_into(black_box(&jpeg), &mut decoded).expect("decode"))
    });
    g.bench_function("remap_rgb", |b| {
        b.iter(|| remap_rgb(&table, black_box(&rgb), &mut out).expect("remap"))
    });
    g.bench_function("decode_then_remap", |b| {
        b.iter(|| {
            camera::decode_mjpeg_into(black_box(&jpeg), &mut decoded).expect("decode");
            remap_rgb(&table, &decoded, &mut out).expect("remap")
        })
    });
    g.sample_size(20);
    g.bench_function("build_table", |b| {
        b.iter(|| Rectification::new(black_box(&cam)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
