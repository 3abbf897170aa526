//! Batch projection throughput on a VLP-16-like scan (30 000 points, all
//! around the vehicle), into one camera and into all six of the shipped
//! rig. Throughput is counted in input points: every point is tested
//! against the camera, most are rejected (behind it or outside the image).

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use hydraview::projection::{CameraModel, Projected};
use hydraview::rig::Rig;
use velodyne::Point;

/// A VLP-16-like scan: 16 rings from −15° to +15°, 1875 firings around the
/// circle (0.192° apart, 600 rpm), ranges varying smoothly 3–40 m.
fn scan() -> Vec<Point> {
    let mut pts = Vec::with_capacity(30_000);
    for col in 0..1875u32 {
        let az = (f64::from(col) * 360.0 / 1875.0).to_radians();
        for ring in 0..16u32 {
            let el = (-15.0 + 2.0 * f64::from(ring)).to_radians();
            let range = 3.0 + 37.0 * (0.5 + 0.5 * (3.0 * az + f64::from(ring)).sin());
            pts.push(Point {
                x: (range * el.cos() * az.cos()) as f32,
                y: (range * el.cos() * az.sin()) as f32,
                z: (range * el.sin()) as f32,
                distance: range as f32,
                time_ns: u64::from(col) * 53_333 + u64::from(ring) * 2_304,
                ..Point::default()
            });
        }
    }
    pts
}

fn rig() -> Rig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");
    Rig::load(std::path::Path::new(path))
        .unwrap_or_else(|e| panic!("bench needs the shipped rig: {e}"))
}

fn bench(c: &mut Criterion) {
    let pts = scan();
    let rig = rig();
    let models: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
    let mut out: Vec<(u32, Projected)> = Vec::with_capacity(pts.len());

    let mut g = c.benchmark_group("projection");
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("project_batch_front_30k", |b| {
        b.iter(|| {
            models[0].project_batch(black_box(&pts), &mut out);
            black_box(out.len())
        })
    });
    g.bench_function("project_scalar_front_30k", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for p in black_box(&pts) {
                n += usize::from(models[0].project([p.x, p.y, p.z]).is_some());
            }
            n
        })
    });
    g.throughput(Throughput::Elements(pts.len() as u64 * models.len() as u64));
    g.bench_function("project_batch_six_cameras_30k", |b| {
        b.iter(|| {
            let mut n = 0;
            for m in &models {
                m.project_batch(black_box(&pts), &mut out);
                n += out.len();
            }
            n
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
