//! Fusion of one VLP-16-like scan into the six 640×480 views of the shipped
//! rig (JPEG decode excluded: the RGB layer is left as it is), with both
//! depth-clearing strategies and with the colored cloud; and the
//! synchronizer's per-scan work for six cameras.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use hydraview::fusion::{
    fuse_camera_with, AzimuthFilter, CloudOut, ColoredPoint, DepthClear, FuseOptions, FusedLayout,
    LayerKind,
};
use hydraview::projection::CameraModel;
use hydraview::rig::Rig;
use hydraview::roi::Roi;
use hydraview::sync::{FrameStamp, SyncConfig, Synchronizer};
use velodyne::Point;

const LAYERS: [LayerKind; 5] = [
    LayerKind::Rgb,
    LayerKind::Depth,
    LayerKind::Intensity,
    LayerKind::Ring,
    LayerKind::TimeOffset,
];

/// 16 rings −15..15°, 0.2° azimuth step (28 800 points), ranges 2–30 m
/// from a fixed-seed generator so neighbouring points do not line up.
fn scan() -> Vec<Point> {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut pts = Vec::with_capacity(28_800);
    for col in 0..1800u32 {
        let az = (f64::from(col) * 0.2).to_radians();
        for ring in 0..16u32 {
            let el = (-15.0 + 2.0 * f64::from(ring)).to_radians();
            let range = 2.0 + 28.0 * rand();
            pts.push(Point {
                x: (range * el.cos() * az.cos()) as f32,
                y: (range * el.cos() * az.sin()) as f32,
                z: (range * el.sin()) as f32,
                distance: range as f32,
                intensity: (col % 256) as u8,
                ring: ring as u8,
                time_ns: 1_000_000_000 + u64::from(col) * 55_296 + u64::from(ring) * 2_304,
                ..Point::default()
            });
        }
    }
    pts
}

fn rig() -> Rig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml");
    match Rig::load(std::path::Path::new(path)) {
        Ok(r) => r,
        Err(e) => panic!("bench needs the shipped rig {path}: {e}"),
    }
}

/// With `HYDRAVIEW_BENCH_MIN=1`, also prints the minimum and median of 300
/// single runs: on a shared machine the minimum is the run nobody
/// preempted, closer to the real cost than criterion's mean.
fn min_median(name: &str, mut f: impl FnMut() -> usize) {
    if std::env::var_os("HYDRAVIEW_BENCH_MIN").is_none() {
        return;
    }
    let mut t: Vec<std::time::Duration> = (0..300)
        .map(|_| {
            let s = std::time::Instant::now();
            black_box(f());
            s.elapsed()
        })
        .collect();
    t.sort();
    eprintln!("{name}: min {:?}, median {:?}", t[0], t[t.len() / 2]);
}

fn bench_fusion(c: &mut Criterion) {
    let rig = rig();
    let models: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
    let rois: Vec<Roi> = rig
        .cameras
        .iter()
        .map(|cam| Roi::of_camera(cam, 10.0))
        .collect();
    let sizes: Vec<(u32, u32)> = rig.cameras.iter().map(|c| (c.width, c.height)).collect();
    let layout = FusedLayout::new(&sizes, &LAYERS).expect("layout of the shipped rig");
    let pts = scan();
    let frame_time = 1_050_000_000u64;
    let mut buf = layout.allocate();
    let mut written: Vec<Vec<u32>> = vec![Vec::new(); models.len()];
    let mut cloud: Vec<ColoredPoint> = Vec::with_capacity(64_000);

    let filters: Vec<AzimuthFilter> = rois.iter().map(AzimuthFilter::new).collect();
    let per_cam: Vec<Vec<Point>> = filters
        .iter()
        .map(|f| {
            pts.iter()
                .copied()
                .filter(|p| f.contains(p.x, p.y))
                .collect()
        })
        .collect();

    let mut group = c.benchmark_group("fusion");
    let mut case = |name: &str, f: &mut dyn FnMut() -> usize| {
        min_median(name, &mut *f);
        group.bench_function(name, |b| b.iter(&mut *f));
    };
    case("six_views_fill_clear", &mut || {
        let mut views = layout.split_mut(buf.as_bytes_mut()).expect("views");
        let mut n = 0;
        for (i, v) in views.iter_mut().enumerate() {
            let opts = FuseOptions::default();
            n += fuse_camera_with(&models[i], &rois[i], black_box(&pts), frame_time, v, opts)
                .expect("fuse")
                .new_pixels;
        }
        n
    });
    // Start from a clean buffer so the tracked lists describe it.
    buf.as_bytes_mut().fill(0);
    case("six_views_tracked_clear", &mut || {
        let mut views = layout.split_mut(buf.as_bytes_mut()).expect("views");
        let mut n = 0;
        for (i, v) in views.iter_mut().enumerate() {
            let opts = FuseOptions {
                clear: DepthClear::Tracked(&mut written[i]),
                cloud: None,
            };
            n += fuse_camera_with(&models[i], &rois[i], black_box(&pts), frame_time, v, opts)
                .expect("fuse")
                .new_pixels;
        }
        n
    });
    case("six_views_tracked_clear_with_cloud", &mut || {
        cloud.clear();
        let mut views = layout.split_mut(buf.as_bytes_mut()).expect("views");
        for (i, v) in views.iter_mut().enumerate() {
            let opts = FuseOptions {
                clear: DepthClear::Tracked(&mut written[i]),
                cloud: Some(CloudOut {
                    camera: i as u8,
                    points: &mut cloud,
                }),
            };
            fuse_camera_with(&models[i], &rois[i], black_box(&pts), frame_time, v, opts)
                .expect("fuse");
        }
        cloud.len()
    });
    // What the pipeline feeds: each camera's sector of the scan, already
    // cut by the scan assembler, so the ROI test passes almost everything.
    case("six_views_tracked_clear_presectored", &mut || {
        let mut views = layout.split_mut(buf.as_bytes_mut()).expect("views");
        let mut n = 0;
        for (i, v) in views.iter_mut().enumerate() {
            let opts = FuseOptions {
                clear: DepthClear::Tracked(&mut written[i]),
                cloud: None,
            };
            n += fuse_camera_with(
                &models[i],
                &rois[i],
                black_box(&per_cam[i]),
                frame_time,
                v,
                opts,
            )
            .expect("fuse")
            .new_pixels;
        }
        n
    });
    // The parts, to see where the time goes: Formula 8 over the whole scan
    // per camera, then projection of what passes it.
    case("six_views_azimuth_filter_only", &mut || {
        let mut n = 0usize;
        for f in &filters {
            n += black_box(&pts)
                .iter()
                .filter(|p| f.contains(p.x, p.y))
                .count();
        }
        n
    });
    case("six_views_project_only", &mut || {
        let mut n = 0usize;
        for (m, cam_pts) in models.iter().zip(&per_cam) {
            n += black_box(cam_pts)
                .iter()
                .filter_map(|p| m.project([p.x, p.y, p.z]))
                .count();
        }
        n
    });
    group.finish();
}

fn bench_sync(c: &mut Criterion) {
    const MS: u64 = 1_000_000;
    let mut sync = Synchronizer::new(6, SyncConfig::default()).expect("default config");
    let period = 33_333_333u64;
    let mut t = 1_000 * MS;
    let mut seq = 0u64;
    // Warm up the threshold estimators with a full window of intervals.
    for _ in 0..310 {
        for cam in 0..6 {
            let f = FrameStamp {
                seq,
                time_ns: t + cam as u64 * 3 * MS,
            };
            sync.push_frame(cam, f).expect("frame");
        }
        seq += 1;
        t += period;
    }
    let mut scan = 0u64;
    let mut one_scan = || {
        // One revolution: three frames per camera, then the decision.
        for _ in 0..3 {
            for cam in 0..6 {
                let f = FrameStamp {
                    seq,
                    time_ns: t + cam as u64 * 3 * MS + (seq % 7) * 100_000,
                };
                sync.push_frame(cam, f).expect("frame");
            }
            seq += 1;
            t += period;
        }
        scan += 1;
        let end = t - 5 * MS;
        let targets: [u64; 6] =
            std::array::from_fn(|c| end - 100 * MS + (c as u64 * 2 + 1) * 100 * MS / 12);
        sync.begin_scan(scan, &targets).expect("targets");
        let s = sync.poll(t).expect("all six decided");
        s.decisions.len()
    };
    min_median("sync/six_cameras_per_scan", &mut one_scan);
    c.bench_function("sync/six_cameras_per_scan", |b| b.iter(&mut one_scan));
}

criterion_group!(benches, bench_fusion, bench_sync);
criterion_main!(benches);
