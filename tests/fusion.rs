//! Fusion into caller-provided memory: layout, z-buffer, ROI filter, layers,
//! colored cloud, and the overlay pictures made from them.

use hydraview::fusion::{
    fuse_camera, fuse_camera_with, AzimuthFilter, CloudOut, ColoredPoint, DepthClear, ElementType,
    FuseError, FuseOptions, FusedBuffer, FusedLayout, LayerDesc, LayerKind, LayoutError,
    LAYER_ALIGN,
};
use hydraview::overlay::{self, DotStyle, RgbImage};
use hydraview::projection::CameraModel;
use hydraview::rig::{Camera, PixelFormat};
use hydraview::roi::Roi;
use hydraview::velodyne::Point;

const ALL_LAYERS: [LayerKind; 5] = [
    LayerKind::Rgb,
    LayerKind::Depth,
    LayerKind::Intensity,
    LayerKind::Ring,
    LayerKind::TimeOffset,
];

/// A 640×480 pinhole camera looking along LiDAR azimuth `yaw_deg`
/// (counter-clockwise), 90° horizontal field of view.
fn camera(name: &str, yaw_deg: f64) -> Camera {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    Camera {
        name: name.into(),
        device: String::new(),
        width: 640,
        height: 480,
        format: PixelFormat::Mjpg,
        fps: 30.0,
        fx: 320.0,
        fy: 320.0,
        cx: 319.5,
        cy: 239.5,
        distortion: [0.0; 5],
        // Rows: camera x (right), y (down), z (forward) in the LiDAR frame.
        rotation: [[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]],
        translation: [0.0, 0.0, 0.0],
        latency_ms: 0.0,
        exposure_ms: 10.0,
        exposure_auto: false,
        gain: None,
        rectify: false,
    }
}

fn point(x: f32, y: f32, z: f32, intensity: u8, ring: u8, time_ns: u64) -> Point {
    Point {
        x,
        y,
        z,
        distance: (x * x + y * y + z * z).sqrt(),
        intensity,
        ring,
        time_ns,
        ..Point::default()
    }
}

/// A deterministic VLP-16-like scan: 16 rings −15..15°, `step` degrees of
/// azimuth, ranges 2–30 m varying with azimuth and ring.
fn scan(step_deg: f32) -> Vec<Point> {
    let mut out = Vec::new();
    let mut az = 0.0f32;
    let mut n = 0u64;
    while az < 360.0 {
        for ring in 0..16u8 {
            let el = (-15.0 + 2.0 * ring as f32).to_radians();
            let r = 2.0 + 28.0 * (0.5 + 0.5 * (az.to_radians() * 3.0 + ring as f32).sin());
            let a = az.to_radians();
            out.push(point(
                r * el.cos() * a.cos(),
                r * el.cos() * a.sin(),
                r * el.sin(),
                (n % 251) as u8,
                ring,
                1_000_000_000 + n * 1_000,
            ));
            n += 1;
        }
        az += step_deg;
    }
    out
}

fn front_setup() -> (CameraModel, Roi, FusedLayout) {
    let cam = camera("front", 0.0);
    let model = CameraModel::new(&cam);
    let roi = Roi::of_camera(&cam, 10.0);
    let layout = FusedLayout::new(&[(640, 480)], &ALL_LAYERS).unwrap();
    (model, roi, layout)
}

#[test]
fn layout_offsets_are_aligned_ordered_and_sized() {
    let sizes = [
        (640, 480),
        (641, 479),
        (320, 240),
        (640, 480),
        (17, 3),
        (640, 480),
    ];
    let layout = FusedLayout::new(&sizes, &ALL_LAYERS).unwrap();
    assert_eq!(std::mem::size_of::<LayerDesc>(), 32);
    assert_eq!(layout.cameras().len(), 6);
    assert_eq!(layout.layer_kinds(), &ALL_LAYERS);
    let mut end = 0u64;
    for (cam, &(w, h)) in layout.cameras().iter().zip(&sizes) {
        assert_eq!((cam.width, cam.height), (w, h));
        assert_eq!(cam.offset, end, "camera blocks follow each other");
        assert_eq!(cam.offset % LAYER_ALIGN, 0);
        let mut cursor = cam.offset;
        for l in &cam.layers {
            assert_eq!(l.offset % LAYER_ALIGN, 0, "{l:?}");
            assert!(
                l.offset >= cursor && l.offset - cursor < LAYER_ALIGN,
                "{l:?}"
            );
            let bpp = u64::from(l.channels) * u64::from(l.element.size());
            assert_eq!(u64::from(l.row_stride), u64::from(w) * bpp);
            assert_eq!(l.len, u64::from(w) * u64::from(h) * bpp);
            cursor = l.offset + l.len;
        }
        end = cam.offset + cam.len;
        assert!(end >= cursor && end - cursor < LAYER_ALIGN);
        assert_eq!(end % LAYER_ALIGN, 0);
    }
    assert_eq!(layout.total_size() as u64, end);
    let depth = layout.layer(2, LayerKind::Depth).unwrap();
    assert_eq!((depth.element, depth.channels), (ElementType::F32, 1));
    let rgb = layout.layer(0, LayerKind::Rgb).unwrap();
    assert_eq!(
        (rgb.element, rgb.channels, rgb.offset),
        (ElementType::U8, 3, 0)
    );
    // 640×480: RGB 921600, depth 1228800, 3× 307200 (+ i32 time ×4).
    let c0 = &layout.cameras()[0];
    assert_eq!(c0.layers[1].offset, 921_600);
    assert_eq!(c0.layers[2].offset, 921_600 + 1_228_800);
    assert_eq!(c0.len, 921_600 + 1_228_800 + 307_200 * 2 + 1_228_800);
    for k in LayerKind::ALL {
        assert_eq!(LayerKind::from_u32(k as u32), Some(k));
    }
    assert_eq!(LayerKind::from_u32(99), None);
}

#[test]
fn layout_rejects_bad_input() {
    assert_eq!(
        FusedLayout::new(&[], &ALL_LAYERS),
        Err(LayoutError::NoCameras)
    );
    assert_eq!(
        FusedLayout::new(&[(640, 0)], &ALL_LAYERS),
        Err(LayoutError::EmptyImage {
            camera: 0,
            width: 640,
            height: 0
        })
    );
    assert_eq!(
        FusedLayout::new(
            &[(8, 8)],
            &[LayerKind::Depth, LayerKind::Ring, LayerKind::Depth]
        ),
        Err(LayoutError::DuplicateLayer {
            kind: LayerKind::Depth
        })
    );
    let layout = FusedLayout::new(&[(8, 8), (8, 8)], &ALL_LAYERS).unwrap();
    let mut small = vec![0u8; layout.total_size() - 1];
    assert!(matches!(
        layout.split_mut(&mut small),
        Err(LayoutError::BufferTooSmall { .. })
    ));
    let mut buf = FusedBuffer::zeroed(layout.total_size() + 1);
    // One byte in, the f32 layers cannot start on a 4-byte address.
    let shifted = &mut buf.as_bytes_mut()[1..];
    assert!(matches!(
        layout.camera_layers_mut(shifted, 1),
        Err(LayoutError::Misaligned {
            camera: 1,
            kind: LayerKind::Depth,
            align: 4
        })
    ));
    assert!(matches!(
        layout.camera_layers_mut(buf.as_bytes_mut(), 2),
        Err(LayoutError::NoSuchCamera {
            camera: 2,
            cameras: 2
        })
    ));
}

#[test]
fn nearer_point_wins_the_pixel_in_either_order() {
    let (model, roi, layout) = front_setup();
    // Same ray, so the same pixel: 5 m and 12 m along it.
    let dir = [1.0f32, 0.2, -0.05];
    let near = point(dir[0] * 5.0, dir[1] * 5.0, dir[2] * 5.0, 200, 3, 1_000_000);
    let far = point(
        dir[0] * 12.0,
        dir[1] * 12.0,
        dir[2] * 12.0,
        50,
        9,
        2_000_000,
    );
    let pn = model.project([near.x, near.y, near.z]).unwrap();
    let pf = model.project([far.x, far.y, far.z]).unwrap();
    assert_eq!(pn.pixel(), pf.pixel());
    let (col, row) = pn.pixel();
    let idx = row as usize * 640 + col as usize;
    for order in [[near, far], [far, near]] {
        let mut buf = layout.allocate();
        let mut views = layout.split_mut(buf.as_bytes_mut()).unwrap();
        let stats = fuse_camera(&model, &roi, &order, 0, &mut views[0]).unwrap();
        assert_eq!(stats.in_image, 2);
        assert_eq!(stats.new_pixels, 1);
        assert_eq!(stats.replaced + stats.occluded, 1);
        let v = &views[0];
        assert_eq!(v.depth.as_ref().unwrap()[idx], pn.depth);
        assert_eq!(v.intensity.as_ref().unwrap()[idx], 200);
        assert_eq!(v.ring.as_ref().unwrap()[idx], 3);
        assert_eq!(v.time_offset_us.as_ref().unwrap()[idx], 1_000);
    }
}

#[test]
fn depth_is_zero_where_no_point_fell() {
    let (model, roi, layout) = front_setup();
    let pts = scan(0.2);
    let mut buf = layout.allocate();
    // Dirty the buffer as a recycled sample would be.
    buf.as_bytes_mut().fill(0x41);
    let mut views = layout.split_mut(buf.as_bytes_mut()).unwrap();
    let stats = fuse_camera(&model, &roi, &pts, 1_000_000_000, &mut views[0]).unwrap();
    assert!(stats.new_pixels > 1_000, "{stats:?}");
    let depth = views[0].depth.as_ref().unwrap();
    let set = depth.iter().filter(|&&d| d != 0.0).count();
    assert_eq!(set, stats.new_pixels);
    // Every non-zero depth is a real projected point's Z_C.
    let mut expected = vec![0.0f32; 640 * 480];
    for p in &pts {
        if !roi.contains(f64::from(p.frame_azimuth_deg())) {
            continue;
        }
        if let Some(q) = model.project([p.x, p.y, p.z]) {
            let (c, r) = q.pixel();
            let e = &mut expected[r as usize * 640 + c as usize];
            if *e == 0.0 || q.depth < *e {
                *e = q.depth;
            }
        }
    }
    assert_eq!(*depth, expected.as_slice());
}

#[test]
fn tracked_clearing_matches_full_clearing() {
    let (model, roi, layout) = front_setup();
    let a = scan(0.2);
    // A second scan with other ranges: shift every point outwards.
    let b: Vec<Point> = scan(0.35)
        .into_iter()
        .map(|p| {
            point(
                p.x * 1.3,
                p.y * 1.3,
                p.z * 0.7,
                p.intensity,
                p.ring,
                p.time_ns,
            )
        })
        .collect();
    let mut full = layout.allocate();
    let mut tracked = layout.allocate();
    let mut written = Vec::new();
    for pts in [&a, &b, &a] {
        let mut vf = layout.split_mut(full.as_bytes_mut()).unwrap();
        let sf = fuse_camera(&model, &roi, pts, 0, &mut vf[0]).unwrap();
        let mut vt = layout.split_mut(tracked.as_bytes_mut()).unwrap();
        let opts = FuseOptions {
            clear: DepthClear::Tracked(&mut written),
            cloud: None,
        };
        let st = fuse_camera_with(&model, &roi, pts, 0, &mut vt[0], opts).unwrap();
        assert_eq!(sf.new_pixels, st.new_pixels);
        assert_eq!(written.len(), st.new_pixels);
        assert_eq!(vf[0].depth.as_deref(), vt[0].depth.as_deref());
    }
}

#[test]
fn roi_filter_removes_points_outside() {
    let (model, _, layout) = front_setup();
    // A narrower ROI than the image: ±10° around the front.
    let roi = Roi {
        min_deg: -10.0,
        max_deg: 10.0,
    };
    let inside = point(10.0, 1.0, 0.0, 1, 0, 0); // ≈ 5.7°
    let outside = point(10.0, 4.0, 0.0, 2, 0, 0); // ≈ 21.8°, still in the image
    assert!(model.project([outside.x, outside.y, outside.z]).is_some());
    let mut buf = layout.allocate();
    let mut views = layout.split_mut(buf.as_bytes_mut()).unwrap();
    let stats = fuse_camera(&model, &roi, &[inside, outside], 0, &mut views[0]).unwrap();
    assert_eq!((stats.input, stats.in_roi, stats.in_image), (2, 1, 1));
    let (c, r) = model
        .project([outside.x, outside.y, outside.z])
        .unwrap()
        .pixel();
    assert_eq!(
        views[0].depth.as_ref().unwrap()[r as usize * 640 + c as usize],
        0.0
    );

    // The fast filter agrees with Formula 8's atan2 test, wrapping ROIs too.
    let rois = [
        Roi {
            min_deg: -10.0,
            max_deg: 10.0,
        },
        Roi {
            min_deg: 150.0,
            max_deg: -150.0,
        },
        Roi {
            min_deg: 20.0,
            max_deg: 120.0,
        },
        Roi {
            min_deg: -170.0,
            max_deg: 100.0,
        },
    ];
    for roi in rois {
        let f = AzimuthFilter::new(&roi);
        for i in 0..3600 {
            let az = -180.0 + i as f64 * 0.1 + 0.05;
            let near_edge = [roi.min_deg, roi.max_deg]
                .iter()
                .any(|e| hydraview::roi::wrap_deg(az - e).abs() < 1e-3);
            if near_edge {
                continue;
            }
            let (s, c) = az.to_radians().sin_cos();
            let (x, y) = ((c * 7.0) as f32, (s * 7.0) as f32);
            assert_eq!(f.contains(x, y), roi.contains(az), "{roi:?} at {az}");
        }
    }
}

#[test]
fn six_cameras_share_one_buffer_and_points_are_filtered_per_camera() {
    let yaws = [0.0, -60.0, -120.0, 180.0, 120.0, 60.0];
    let cams: Vec<Camera> = yaws.iter().map(|&y| camera("c", y)).collect();
    let layout = FusedLayout::new(&[(640, 480); 6], &ALL_LAYERS).unwrap();
    let pts = scan(0.2);
    let mut buf = layout.allocate();
    let mut views = layout.split_mut(buf.as_bytes_mut()).unwrap();
    let mut total_in_roi = 0;
    for (cam, view) in cams.iter().zip(views.iter_mut()) {
        let model = CameraModel::new(cam);
        let roi = Roi::of_camera(cam, 10.0);
        let s = fuse_camera(&model, &roi, &pts, 0, view).unwrap();
        total_in_roi += s.in_roi;
        // Formula 8 pays: far fewer points reach the projection.
        assert!(s.in_roi * 3 < pts.len(), "{s:?}");
        assert!(s.new_pixels > 1_000);
    }
    // 90° cameras every 60° overlap, so together they see every azimuth.
    assert!(total_in_roi >= pts.len());
    drop(views);
    for cam in 0..6 {
        let v = layout.camera_layers(buf.as_bytes(), cam).unwrap();
        assert!(v.depth.unwrap().iter().any(|&d| d > 0.0), "camera {cam}");
    }
}

#[test]
fn colored_cloud_takes_the_pixel_rgb() {
    let (model, roi, layout) = front_setup();
    let pts = scan(0.2);
    let mut buf = layout.allocate();
    let mut views = layout.split_mut(buf.as_bytes_mut()).unwrap();
    // What the JPEG decoder would have written: a recognisable pattern.
    for (i, px) in views[0]
        .rgb
        .as_deref_mut()
        .unwrap()
        .chunks_exact_mut(3)
        .enumerate()
    {
        let (x, y) = (i % 640, i / 640);
        px.copy_from_slice(&[
            (x % 256) as u8,
            (y % 256) as u8,
            ((x / 256) * 16 + y / 256) as u8,
        ]);
    }
    let mut cloud: Vec<ColoredPoint> = Vec::new();
    let opts = FuseOptions {
        clear: DepthClear::AlreadyClear,
        cloud: Some(CloudOut {
            camera: 4,
            points: &mut cloud,
        }),
    };
    let stats = fuse_camera_with(&model, &roi, &pts, 0, &mut views[0], opts).unwrap();
    assert_eq!(cloud.len(), stats.in_image);
    assert!(cloud.len() > 1_000);
    for cp in &cloud {
        let (x, y) = (cp.u.round() as usize, cp.v.round() as usize);
        assert_eq!(
            [cp.r, cp.g, cp.b],
            [
                (x % 256) as u8,
                (y % 256) as u8,
                ((x / 256) * 16 + y / 256) as u8
            ]
        );
        assert_eq!(cp.camera, 4);
        let q = model.project([cp.x, cp.y, cp.z]).unwrap();
        assert_eq!((q.u, q.v, q.depth), (cp.u, cp.v, cp.depth));
    }
    assert_eq!(std::mem::size_of::<ColoredPoint>(), 32);

    let no_rgb = FusedLayout::new(&[(640, 480)], &[LayerKind::Depth]).unwrap();
    let mut b2 = no_rgb.allocate();
    let mut v2 = no_rgb.split_mut(b2.as_bytes_mut()).unwrap();
    let opts = FuseOptions {
        clear: DepthClear::Fill,
        cloud: Some(CloudOut {
            camera: 1,
            points: &mut cloud,
        }),
    };
    assert_eq!(
        fuse_camera_with(&model, &roi, &pts, 0, &mut v2[0], opts),
        Err(FuseError::NoRgbLayer { camera: 1 })
    );
}

#[test]
fn mismatched_model_and_layers_are_errors() {
    let (model, roi, _) = front_setup();
    let small = FusedLayout::new(&[(320, 240)], &ALL_LAYERS).unwrap();
    let mut buf = small.allocate();
    let mut v = small.split_mut(buf.as_bytes_mut()).unwrap();
    assert!(matches!(
        fuse_camera(&model, &roi, &[], 0, &mut v[0]),
        Err(FuseError::SizeMismatch {
            model_w: 640,
            layers_w: 320,
            ..
        })
    ));
    let no_depth =
        FusedLayout::new(&[(640, 480)], &[LayerKind::Rgb, LayerKind::Intensity]).unwrap();
    let mut buf = no_depth.allocate();
    let mut v = no_depth.split_mut(buf.as_bytes_mut()).unwrap();
    assert_eq!(
        fuse_camera(&model, &roi, &[], 0, &mut v[0]),
        Err(FuseError::NoDepthLayer)
    );
}

#[test]
fn time_offset_layer_is_relative_to_the_frame() {
    let (model, roi, layout) = front_setup();
    let frame = 5_000_000_000u64;
    let before = point(8.0, 0.0, 0.0, 1, 0, frame - 12_345_678);
    let after = point(8.0, 2.0, 0.0, 1, 0, frame + 3_000);
    let mut buf = layout.allocate();
    let mut v = layout.split_mut(buf.as_bytes_mut()).unwrap();
    fuse_camera(&model, &roi, &[before, after], frame, &mut v[0]).unwrap();
    let t = v[0].time_offset_us.as_deref().unwrap();
    let at = |p: &Point| {
        let (c, r) = model.project([p.x, p.y, p.z]).unwrap().pixel();
        t[r as usize * 640 + c as usize]
    };
    assert_eq!(at(&before), -12_345);
    assert_eq!(at(&after), 3);
    assert_eq!(hydraview::fusion::time_offset_us(0, u64::MAX), i32::MIN);
}

#[test]
fn overlay_png_round_trip_and_panorama() {
    let (model, roi, layout) = front_setup();
    let pts = scan(0.2);
    let mut buf = layout.allocate();
    let mut v = layout.split_mut(buf.as_bytes_mut()).unwrap();
    fuse_camera(&model, &roi, &pts, 0, &mut v[0]).unwrap();
    let mut img = RgbImage::new(640, 480);
    let style = DotStyle::default();
    let drawn =
        overlay::draw_depth_layer(&mut img, v[0].depth.as_deref().unwrap(), &style).unwrap();
    assert!(drawn > 1_000);
    // Something red-ish (near) and something green-ish (far) is on it.
    let px: Vec<[u8; 3]> = img
        .data()
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    assert!(px.iter().any(|p| p[0] == 255 && p[1] < 80));
    assert!(px.iter().any(|p| p[1] == 255 && p[0] < 80));

    let pano = overlay::panorama(&[img.view(), img.view(), img.view()], Some(240)).unwrap();
    assert_eq!((pano.width(), pano.height()), (960, 240));
    assert_eq!(pano.get(100, 100), img.get(200, 200));
    assert_eq!(pano.get(420, 100), img.get(200, 200));

    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("fusion_overlay");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("front.png");
    overlay::write_png(&path, &img).unwrap();
    let back = overlay::read_png(&path).unwrap();
    assert_eq!(back, img);
    let missing = dir.join("does-not-exist.png");
    assert!(matches!(
        overlay::read_png(&missing),
        Err(overlay::OverlayError::Io { .. })
    ));
    assert!(RgbImage::from_raw(2, 2, vec![0; 11]).is_err());
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The z-buffer result does not depend on the order of the points.
        #[test]
        fn depth_layer_is_order_independent(seed in any::<u64>(), n in 10usize..400) {
            let (model, roi, layout) = front_setup();
            let mut s = seed | 1;
            let mut next = move || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
            // Points crowded into a small patch so many share pixels.
            let pts: Vec<Point> = (0..n)
                .map(|i| {
                    let r = 2.0 + (next() % 2800) as f32 / 100.0;
                    let a = ((next() % 200) as f32 / 100.0 - 1.0).to_radians();
                    let e = ((next() % 200) as f32 / 100.0 - 1.0).to_radians();
                    point(r * e.cos() * a.cos(), r * e.cos() * a.sin(), r * e.sin(), i as u8, 0, 0)
                })
                .collect();
            let mut shuffled = pts.clone();
            for i in (1..shuffled.len()).rev() {
                let j = (next() % (i as u64 + 1)) as usize;
                shuffled.swap(i, j);
            }
            let mut b1 = layout.allocate();
            let mut b2 = layout.allocate();
            let mut v1 = layout.split_mut(b1.as_bytes_mut()).unwrap();
            let mut v2 = layout.split_mut(b2.as_bytes_mut()).unwrap();
            let s1 = fuse_camera(&model, &roi, &pts, 0, &mut v1[0]).unwrap();
            let s2 = fuse_camera(&model, &roi, &shuffled, 0, &mut v2[0]).unwrap();
            prop_assert_eq!(s1.new_pixels, s2.new_pixels);
            prop_assert!(s1.replaced + s1.occluded > 0 || n < 50);
            prop_assert_eq!(v1[0].depth.as_deref(), v2[0].depth.as_deref());
        }
    }
}
