//! Throughput of the scan assembler on a VLP-16-like stream (24 firings ×
//! 16 lasers per packet), with four registered sectors, recycling scans.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use velodyne::scan::{ScanAssembler, ScanConfig};
use velodyne::{Model, PacketInfo, Point, ReturnMode};

fn packets(n: u64) -> Vec<(PacketInfo, Vec<Point>)> {
    (0..n)
        .map(|k| {
            let mut pts = Vec::with_capacity(384);
            for f in 0..24u64 {
                let a = ((k * 24 + f) * 200 + 100) % 360_000;
                let frame = -(a as f64 / 1000.0).to_radians();
                for l in 0..16u64 {
                    pts.push(Point {
                        x: (10.0 * frame.cos()) as f32,
                        y: (10.0 * frame.sin()) as f32,
                        azimuth_deg: (a as f64 / 1000.0) as f32,
                        ring: l as u8,
                        laser: l as u8,
                        time_ns: (k * 24 + f) * 55_296 + l * 2_304,
                        ..Point::default()
                    });
                }
            }
            let info = PacketInfo {
                toh_us: ((k * 1_327_104 / 1000) % 3_600_000_000) as u32,
                model: Model::Vlp16,
                return_mode: ReturnMode::Strongest,
                first_azimuth_cdeg: 0,
                last_azimuth_cdeg: 0,
                product_id: Model::Vlp16.product_id(),
            };
            (info, pts)
        })
        .collect()
}

/// A fresh assembler watching `sectors`, fed `stream` `copies` times
/// over (device time stepping back at each seam), draining every sweep and
/// scan; the points seen.
fn assemble(stream: &[(PacketInfo, Vec<Point>)], sectors: &[(f32, f32)], copies: usize) -> usize {
    let mut a = ScanAssembler::new(ScanConfig::default()).expect("config");
    for &(lo, hi) in sectors {
        a.register_sector(lo, hi).expect("sector");
    }
    let mut buf = Vec::new();
    let mut n = 0usize;
    for _ in 0..copies {
        for (info, pts) in stream {
            a.push(info, pts);
            while let Some(e) = a.poll_sector_swept() {
                n += a.swept_points_into(&e, &mut buf).unwrap_or(0);
            }
            while let Some(s) = a.poll_scan() {
                n += s.points.len();
                a.recycle(s);
            }
        }
    }
    n
}

fn bench(c: &mut Criterion) {
    let stream = packets(750);
    let mut g = c.benchmark_group("scan_assembler");
    g.throughput(Throughput::Elements(stream.len() as u64));
    g.bench_function("push_750_packets_10_revolutions", |b| {
        let sectors = [
            (30.0, 90.0),
            (-30.0, 30.0),
            (-100.0, -40.0),
            (150.0, -150.0),
        ];
        b.iter(|| assemble(&stream, &sectors, 1))
    });
    g.finish();

    // Device time stepping back at every seam, as in a looped or
    // concatenated recording: the cost per packet must not grow with the
    // number of copies (it did, quadratically, before the history kept one
    // stretch after another).
    let one = packets(150);
    let mut g = c.benchmark_group("scan_assembler_concatenated");
    for copies in [1usize, 10] {
        g.throughput(Throughput::Elements((one.len() * copies) as u64));
        g.bench_function(format!("push_{copies}_copies_of_150_packets"), |b| {
            b.iter(|| assemble(&one, &[(-30.0, 30.0)], copies))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
