//! Decode of one 640×480 MJPEG webcam frame into caller memory (target ≤ 1.5 ms on this
//! machine, one thread), and YUYV → RGB.
//!
//! The frame is a rendered street scene (sky, clouds, buildings with windows, asphalt,
//! lane markings, a car, sensor noise) encoded 4:2:2 at quality 85, as UVC webcams send
//! MJPEG. It is written to `$CARGO_TARGET_TMPDIR/webcam_640x480_q85_422.jpg` so that
//! libjpeg-turbo's `tjbench` can be run on the very same bytes for the ratio. Set
//! `CAMERA_BENCH_JPEG=/path/to/a.jpg` to also time a real camera frame of any size.

use criterion::{criterion_group, criterion_main, Criterion};
use jpeg_encoder::{ColorType, Encoder, SamplingFactor};

/// A deterministic hash of a lattice point, in [0, 1).
fn lattice(x: i32, y: i32, seed: u32) -> f32 {
    let mut h = (x as u32)
        .wrapping_mul(0x8da6_b343)
        .wrapping_add((y as u32).wrapping_mul(0xd816_3841))
        .wrapping_add(seed.wrapping_mul(0xcb1a_b31f));
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xffff) as f32 / 65536.0
}

/// Smooth value noise with period `cell` pixels, in [0, 1): the low-frequency variation of
/// clouds, walls and road surface, unlike per-pixel noise that no camera produces.
fn value_noise(x: f32, y: f32, cell: f32, seed: u32) -> f32 {
    let (fx, fy) = (x / cell, y / cell);
    let (ix, iy) = (fx.floor() as i32, fy.floor() as i32);
    let (tx, ty) = (fx - ix as f32, fy - iy as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let top = lattice(ix, iy, seed) * (1.0 - sx) + lattice(ix + 1, iy, seed) * sx;
    let bottom = lattice(ix, iy + 1, seed) * (1.0 - sx) + lattice(ix + 1, iy + 1, seed) * sx;
    top * (1.0 - sy) + bottom * sy
}

/// Two octaves of value noise, in [0, 1).
fn fractal(x: f32, y: f32, cell: f32, seed: u32) -> f32 {
    0.65 * value_noise(x, y, cell, seed) + 0.35 * value_noise(x, y, cell / 3.0, seed + 1)
}

/// The colour of one pixel of the scene, before sensor noise.
fn scene_pixel(x: f32, y: f32, w: f32, h: f32) -> [f32; 3] {
    let horizon = 0.45 * h;
    if y < horizon {
        // Buildings stand on the horizon: blocks of varying height with a window grid.
        let block = (x / 90.0).floor();
        let top = horizon - (60.0 + 110.0 * lattice(block as i32, 7, 3));
        if y >= top && (x % 90.0) > 4.0 {
            let tone = 90.0 + 80.0 * lattice(block as i32, 9, 4);
            let wall = tone * (0.85 + 0.3 * fractal(x, y, 24.0, 5));
            let (wx, wy) = ((x % 90.0) % 18.0, (y - top) % 22.0);
            if wx > 6.0 && wx < 14.0 && wy > 6.0 && wy < 16.0 && y < horizon - 8.0 {
                let lit = lattice((x / 18.0) as i32, (y / 22.0) as i32, 6) > 0.7;
                return if lit {
                    [230.0, 210.0, 150.0]
                } else {
                    [40.0, 50.0, 65.0]
                };
            }
            return [wall, wall * 0.95, wall * 0.9];
        }
        // Sky: a vertical gradient with soft clouds.
        let t = y / horizon;
        let cloud = (fractal(x, y * 2.0, 80.0, 1) - 0.45).max(0.0) * 2.5;
        let sky = [90.0 + 80.0 * t, 140.0 + 60.0 * t, 210.0 + 30.0 * t];
        return [
            sky[0] + (245.0 - sky[0]) * cloud.min(1.0),
            sky[1] + (245.0 - sky[1]) * cloud.min(1.0),
            sky[2] + (245.0 - sky[2]) * cloud.min(1.0),
        ];
    }
    // Road in perspective: depth grows towards the horizon.
    let depth = (y - horizon) / (h - horizon);
    let centre = w / 2.0;
    let half_road = 40.0 + 420.0 * depth;
    let dx = x - centre;
    // A car: a body, a dark window band and two wheels.
    let (car_x, car_y) = (centre - 210.0, horizon + 95.0);
    if x > car_x && x < car_x + 150.0 && y > car_y && y < car_y + 55.0 {
        let shade = 1.0 - 0.4 * (y - car_y) / 55.0;
        return if y < car_y + 20.0 && x > car_x + 25.0 && x < car_x + 125.0 {
            [50.0, 60.0, 75.0]
        } else {
            [180.0 * shade, 30.0 * shade, 35.0 * shade]
        };
    }
    for wheel_x in [car_x + 30.0, car_x + 120.0] {
        let (ddx, ddy) = (x - wheel_x, y - (car_y + 55.0));
        if ddx * ddx + ddy * ddy < 16.0 * 16.0 {
            return [25.0, 25.0, 28.0];
        }
    }
    if dx.abs() < half_road {
        // Asphalt with fine grain, a dashed centre line and solid edge lines.
        let grain = 95.0 + 35.0 * fractal(x, y, 6.0 + 10.0 * depth, 8);
        let line_w = 2.0 + 8.0 * depth;
        let dash = ((1.0 / (depth + 0.05)) * 6.0) % 2.0 < 1.0;
        let edge = (half_road - dx.abs()) < line_w * 1.5;
        if (dx.abs() < line_w && dash) || edge {
            return [225.0, 225.0, 215.0];
        }
        return [grain, grain, grain * 1.03];
    }
    // Grass verge with a coarse texture.
    let g = fractal(x, y, 5.0, 10);
    [60.0 + 40.0 * g, 110.0 + 60.0 * g, 40.0 + 30.0 * g]
}

/// Webcam-like frame: the rendered scene plus mild sensor noise, 4:2:2, quality 85.
fn webcam_jpeg(w: u32, h: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut noise: u32 = 12345;
    for y in 0..h {
        for x in 0..w {
            let px = scene_pixel(x as f32, y as f32, w as f32, h as f32);
            for c in px {
                noise = noise.wrapping_mul(1_103_515_245).wrapping_add(12345);
                // Sensor noise of a few levels, as a webcam's in daylight.
                let n = ((noise >> 16) % 7) as f32 - 3.0;
                rgb.push((c + n).clamp(0.0, 255.0) as u8);
            }
        }
    }
    let mut out = Vec::new();
    let mut enc = Encoder::new(&mut out, 85);
    enc.set_sampling_factor(SamplingFactor::R_4_2_2);
    enc.encode(&rgb, w as u16, h as u16, ColorType::Rgb)
        .expect("encode");
    out
}

/// Milliseconds on `clock` (CLOCK_THREAD_CPUTIME_ID or CLOCK_MONOTONIC).
fn clock_ms(clock: libc::clockid_t) -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec and both clock ids exist on Linux.
    let rc = unsafe { libc::clock_gettime(clock, &mut t) };
    assert_eq!(rc, 0, "clock_gettime({clock})");
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 / 1e6
}

/// Min and median per-decode thread-CPU and wall time over `n` decodes, printed in the
/// same form as the libjpeg-turbo harness in BENCHMARKS.md. On a shared 2-core machine the
/// wall time is mostly other people's load; the thread CPU time is the decoder's own cost,
/// so the ratio against libjpeg-turbo is taken on that.
fn cpu_time_summary(name: &str, jpeg: &[u8], out: &mut [u8], n: usize) {
    let mut cpu = Vec::with_capacity(n);
    let mut wall = Vec::with_capacity(n);
    for i in 0..n + 20 {
        let (c0, w0) = (
            clock_ms(libc::CLOCK_THREAD_CPUTIME_ID),
            clock_ms(libc::CLOCK_MONOTONIC),
        );
        camera::decode_mjpeg_into(std::hint::black_box(jpeg), out).expect("decode");
        // The first 20 decodes warm caches and the thread-local buffers.
        if i >= 20 {
            cpu.push(clock_ms(libc::CLOCK_THREAD_CPUTIME_ID) - c0);
            wall.push(clock_ms(libc::CLOCK_MONOTONIC) - w0);
        }
    }
    cpu.sort_by(f64::total_cmp);
    wall.sort_by(f64::total_cmp);
    eprintln!(
        "zune-jpeg {name} {} bytes: cpu min {:.3} ms median {:.3} ms | wall min {:.3} ms median {:.3} ms (n={n})",
        jpeg.len(),
        cpu[0],
        cpu[n / 2],
        wall[0],
        wall[n / 2]
    );
}

fn bench(c: &mut Criterion) {
    let (w, h) = (640u32, 480u32);
    let jpeg = webcam_jpeg(w, h);
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("webcam_640x480_q85_422.jpg");
    std::fs::write(&path, &jpeg).expect("write bench JPEG");
    eprintln!(
        "640x480 4:2:2 q85 bench JPEG: {} bytes, written to {}",
        jpeg.len(),
        path.display()
    );
    let mut out = vec![0u8; (w * h * 3) as usize];
    cpu_time_summary("webcam_640x480_q85_422", &jpeg, &mut out, 500);
    c.bench_function("mjpeg_640x480_decode_into", |b| {
        b.iter(|| camera::decode_mjpeg_into(std::hint::black_box(&jpeg), &mut out).expect("decode"))
    });
    if let Some(file) = std::env::var_os("CAMERA_BENCH_JPEG") {
        let real = std::fs::read(&file).expect("read CAMERA_BENCH_JPEG");
        let (rw, rh) = camera::decode::mjpeg_dimensions(&real).expect("CAMERA_BENCH_JPEG header");
        eprintln!(
            "CAMERA_BENCH_JPEG {}: {rw}x{rh}, {} bytes",
            std::path::Path::new(&file).display(),
            real.len()
        );
        let mut real_out = vec![0u8; rw as usize * rh as usize * 3];
        cpu_time_summary("CAMERA_BENCH_JPEG", &real, &mut real_out, 500);
        c.bench_function("mjpeg_file_decode_into", |b| {
            b.iter(|| {
                camera::decode_mjpeg_into(std::hint::black_box(&real), &mut real_out)
                    .expect("decode")
            })
        });
    }
    let yuyv: Vec<u8> = (0..w * h * 2).map(|i| (i * 7 % 251) as u8).collect();
    c.bench_function("yuyv_640x480_to_rgb_into", |b| {
        b.iter(|| {
            camera::yuyv_to_rgb_into(std::hint::black_box(&yuyv), w, h, &mut out).expect("convert")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
