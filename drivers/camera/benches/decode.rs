//! Decode of one 640×480 MJPEG webcam frame into caller memory (reference: libjpeg-turbo
//! 1.28 ms on this machine, one thread; target ≤ 1.5 ms), and YUYV → RGB.

use criterion::{criterion_group, criterion_main, Criterion};
use jpeg_encoder::{ColorType, Encoder, SamplingFactor};

/// Webcam-like content: gradients, texture and edges, 4:2:2 like UVC MJPEG, quality 80.
fn webcam_jpeg(w: u32, h: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut noise: u32 = 12345;
    for y in 0..h {
        for x in 0..w {
            noise = noise.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let n = ((noise >> 16) & 15) as u8;
            let edge = if (x / 40 + y / 40) % 2 == 0 { 60 } else { 0 };
            rgb.push(((x * 200 / w) as u8).wrapping_add(n).wrapping_add(edge));
            rgb.push(((y * 200 / h) as u8).wrapping_add(n));
            rgb.push((((x + y) * 100 / (w + h)) as u8).wrapping_add(edge));
        }
    }
    let mut out = Vec::new();
    let mut enc = Encoder::new(&mut out, 80);
    enc.set_sampling_factor(SamplingFactor::R_4_2_2);
    enc.encode(&rgb, w as u16, h as u16, ColorType::Rgb)
        .expect("encode");
    out
}

fn bench(c: &mut Criterion) {
    let (w, h) = (640u32, 480u32);
    let jpeg = webcam_jpeg(w, h);
    eprintln!("640x480 test JPEG: {} bytes", jpeg.len());
    let mut out = vec![0u8; (w * h * 3) as usize];
    c.bench_function("mjpeg_640x480_decode_into", |b| {
        b.iter(|| camera::decode_mjpeg_into(std::hint::black_box(&jpeg), &mut out).expect("decode"))
    });
    let yuyv: Vec<u8> = (0..w * h * 2).map(|i| (i * 7 % 251) as u8).collect();
    c.bench_function("yuyv_640x480_to_rgb_into", |b| {
        b.iter(|| {
            camera::yuyv_to_rgb_into(std::hint::black_box(&yuyv), w, h, &mut out).expect("convert")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
