//! Cost of registering one scan, against the decode of a scan in the same
//! run as the baseline (`decode/vlp16_scan`: the real VLP-16 capture's
//! packets, one revolution). Registered: simulated VLP-16 drives in the
//! test hall (tests/room) at 20 m/s with a 0.3 rad/s yaw rate, at full
//! density (~29k points a scan) and with every other firing column
//! (~14k: the cost must halve, linear in points), and the real HDL-32E
//! capture (~44k points, driving). Each measured call is one scan after the
//! previous ones, as in the daemon; the map's first two scans are set up
//! outside the timing.
//!
//! Times are the bench thread's CPU time (CLOCK_THREAD_CPUTIME_ID), for
//! the decode baseline too: the machine is shared with other builds, and
//! wall time there measures the load as much as the code.

#[path = "../tests/room/mod.rs"]
mod room;

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use lidar_odometry::Odometry;
use velodyne::{Decoder, DecoderConfig};

/// CPU time of this thread (CLOCK_THREAD_CPUTIME_ID).
fn cpu_now() -> Duration {
    cpu_time::ThreadTime::now().as_duration()
}

fn data(name: &str) -> String {
    format!(
        "{}/../../../shared/data/velodyne/{name}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn packets(name: &str) -> Vec<(u64, Vec<u8>)> {
    let path = data(name);
    velodyne::pcap::read_udp_file(&path)
        .unwrap_or_else(|e| panic!("benchmark input {path} unreadable: {e}"))
        .into_iter()
        .filter(|d| d.payload.len() == 1206)
        .map(|d| (d.ts_ns.unwrap_or(0), d.payload))
        .collect()
}

fn capture_scans(name: &str) -> Vec<Vec<velodyne::Point>> {
    let mut stream = velodyne::stream::LidarStream::new(Default::default())
        .unwrap_or_else(|e| panic!("stream: {e}"));
    let mut scans = Vec::new();
    for (ts, p) in packets(name) {
        let _ = stream.push(&p, ts);
        while let Some(s) = stream.poll_scan() {
            scans.push(s.points.clone());
        }
    }
    scans
}

fn drive_scans(every_other_column: bool) -> Vec<Vec<velodyne::Point>> {
    let hall = room::Room::hall(200.0, 20.0);
    let mut d = room::Drive::new(-80.0, 0.0, 20.0, 0.3, 11);
    (0..30)
        .map(|k| {
            let scan = d.scan(&hall, k);
            if every_other_column {
                scan.into_iter()
                    .filter(|p| (p.time_ns / room::COLUMN_NS) % 2 == 0)
                    .collect()
            } else {
                scan
            }
        })
        .collect()
}

/// Times `iters` registrations, cycling through `scans` (a fresh map from
/// the first two, untimed, at each cycle).
fn register_cycling(scans: &[Vec<velodyne::Point>], iters: u64) -> Duration {
    let mut total = Duration::ZERO;
    let mut odo = Odometry::builder().build();
    let mut next = scans.len();
    for _ in 0..iters {
        if next == scans.len() {
            odo.reset();
            let _ = odo.register(&scans[0]);
            let _ = odo.register(&scans[1]);
            next = 2;
        }
        let t = cpu_now();
        let r = odo.register(black_box(&scans[next]));
        total += cpu_now() - t;
        if let Err(e) = r {
            panic!("benchmark scan {next}: {e}");
        }
        next += 1;
    }
    total
}

fn bench(c: &mut Criterion) {
    // Baseline: decoding one revolution of the real VLP-16 capture.
    let vlp = packets("vlp16_strongest.pcap");
    let mut decoder = Decoder::new(DecoderConfig::default());
    let mut out = Vec::with_capacity(vlp.len() * 384);
    let revolution = &vlp[..vlp.len().min(76)];
    for (_, p) in revolution {
        let _ = decoder.decode(p, 0, &mut out);
    }
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements(out.len() as u64));
    g.bench_function("vlp16_scan", |b| {
        b.iter_custom(|iters| {
            let t = cpu_now();
            for _ in 0..iters {
                out.clear();
                for (_, p) in revolution {
                    let _ = decoder.decode(black_box(p), 0, &mut out);
                }
                black_box(out.len());
            }
            cpu_now() - t
        })
    });
    g.finish();

    let mut g = c.benchmark_group("register");
    g.sample_size(30).measurement_time(Duration::from_secs(8));
    for (name, scans) in [
        ("vlp16_sim_20mps_full", drive_scans(false)),
        ("vlp16_sim_20mps_half", drive_scans(true)),
        ("hdl32e_capture", capture_scans("hdl32e_strongest.pcap")),
    ] {
        let mean = scans.iter().map(Vec::len).sum::<usize>() / scans.len();
        g.throughput(Throughput::Elements(mean as u64));
        g.bench_function(name, |b| {
            b.iter_custom(|iters| register_cycling(&scans, iters))
        });
    }
    // The map's second scan from a standing start (no twist known): the
    // start searched for along the street, once per map.
    let scans = drive_scans(false);
    g.bench_function("vlp16_sim_20mps_start", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut odo = Odometry::builder().build();
            for _ in 0..iters {
                odo.reset();
                let _ = odo.register(&scans[0]);
                let t = cpu_now();
                let r = odo.register(black_box(&scans[1]));
                total += cpu_now() - t;
                if let Err(e) = r {
                    panic!("benchmark start: {e}");
                }
            }
            total
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
