//! Decode rate on the real captures: packets prepared in memory, the decoder
//! alone timed (points/s is reported as criterion's element throughput).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use velodyne::pcap::read_udp_file;
use velodyne::{Decoder, DecoderConfig};

fn packets(name: &str) -> Vec<Vec<u8>> {
    let path = format!(
        "{}/../../../shared/data/velodyne/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let datagrams =
        read_udp_file(&path).unwrap_or_else(|e| panic!("benchmark input {path} unreadable: {e}"));
    datagrams
        .into_iter()
        .filter(|d| d.payload.len() == 1206)
        .map(|d| d.payload)
        .collect()
}

fn bench(c: &mut Criterion) {
    for name in ["vlp16_strongest.pcap", "hdl32e_strongest.pcap"] {
        let pkts = packets(name);
        let mut decoder = Decoder::new(DecoderConfig::default());
        let mut out = Vec::with_capacity(pkts.len() * 384);
        for p in &pkts {
            // Packets that fail would be skipped by the daemon too.
            let _ = decoder.decode(p, 0, &mut out);
        }
        let points = out.len() as u64;
        let mut group = c.benchmark_group("decode");
        group.throughput(Throughput::Elements(points));
        group.bench_function(name, |b| {
            b.iter(|| {
                out.clear();
                for p in &pkts {
                    let _ = decoder.decode(std::hint::black_box(p), 0, &mut out);
                }
                std::hint::black_box(out.len())
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
