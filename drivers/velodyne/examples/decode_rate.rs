//! Decode rate on a capture, best of N passes: `cargo run --release -p
//! velodyne --example decode_rate -- CAPTURE [PASSES]`. The criterion bench
//! is the reference figure; this prints one number quickly.

use std::time::Instant;

use velodyne::pcap::read_udp_file;
use velodyne::{Decoder, DecoderConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: decode_rate CAPTURE [PASSES]")?;
    let passes: usize = args.next().map_or(Ok(200), |s| s.parse())?;
    let packets: Vec<Vec<u8>> = read_udp_file(&path)?
        .into_iter()
        .filter(|d| d.payload.len() == 1206)
        .map(|d| d.payload)
        .collect();
    let mut decoder = Decoder::new(DecoderConfig::default());
    let mut out = Vec::with_capacity(packets.len() * 384);
    let mut best = f64::INFINITY;
    for _ in 0..passes {
        out.clear();
        let t = Instant::now();
        for p in &packets {
            let _ = decoder.decode(std::hint::black_box(p), 0, &mut out);
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "{path}: {} packets, {} points, best {:.3} ms, {:.1} M points/s",
        packets.len(),
        out.len(),
        best * 1e3,
        out.len() as f64 / best / 1e6
    );
    Ok(())
}
