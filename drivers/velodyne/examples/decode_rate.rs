//! Decode rate on a capture, best of N passes: `cargo run --release -p
//! velodyne --example decode_rate -- CAPTURE [PASSES]`. The criterion bench
//! is the reference figure; this prints one number quickly.

use std::time::Instant;

use velodyne::pcap::read_udp_file;
use velodyne::{Decoder, DecoderConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: decode_rate CAPTURE [PASSES [--per-packet]]")?;
    let passes: usize = args.next().map_or(Ok(200), |s| s.parse())?;
    // `--per-packet`: reuse one packet's worth of output, to separate the
    // decode's arithmetic from the cost of writing a whole capture's points.
    let per_packet = args.next().is_some_and(|a| a == "--per-packet");
    let packets: Vec<Vec<u8>> = read_udp_file(&path)?
        .into_iter()
        .filter(|d| d.payload.len() == 1206)
        .map(|d| d.payload)
        .collect();
    let mut decoder = Decoder::new(DecoderConfig::default());
    let mut out = Vec::with_capacity(packets.len() * 384);
    let mut best = f64::INFINITY;
    let mut points = 0usize;
    for _ in 0..passes {
        out.clear();
        let t = Instant::now();
        for p in &packets {
            if per_packet {
                out.clear();
            }
            let _ = decoder.decode(std::hint::black_box(p), 0, &mut out);
        }
        best = best.min(t.elapsed().as_secs_f64());
        if !per_packet {
            points = out.len();
        }
    }
    if per_packet {
        points = 0;
        for p in &packets {
            out.clear();
            let _ = decoder.decode(p, 0, &mut out);
            points += out.len();
        }
    }
    println!(
        "{path}: {} packets, {} points, best {:.3} ms, {:.1} M points/s",
        packets.len(),
        points,
        best * 1e3,
        points as f64 / best / 1e6
    );
    Ok(())
}
