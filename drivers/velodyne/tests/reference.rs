//! The decoder against velodyne-decoder 3.1.0's reference decodes of two real
//! captures (`../shared/data/velodyne/*.ref.csv`).

use std::path::PathBuf;

use velodyne::{Decoder, DecoderConfig, Point};

fn data_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/velodyne"
    ))
}

fn read(name: &str) -> Vec<u8> {
    let path = data_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "reference file {} is missing ({e}); the tests need ../shared/data beside the repo",
            path.display()
        )
    })
}

/// Data-packet payloads (1206 bytes, port 2368) of a classic pcap.
fn data_payloads(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut at = 24;
    while at + 16 <= bytes.len() {
        let incl = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()) as usize;
        let frame = &bytes[at + 16..at + 16 + incl];
        at += 16 + incl;
        let ihl = ((frame[14] & 0x0f) as usize) * 4;
        let udp = &frame[14 + ihl..];
        let dport = u16::from_be_bytes([udp[2], udp[3]]);
        if dport == 2368 && udp.len() - 8 == 1206 {
            out.push(udp[8..].to_vec());
        }
    }
    out
}

struct RefPoint {
    packet: usize,
    toh_us: u64,
    xyz: [f64; 3],
    intensity: u8,
    t_offset_us: f64,
    ring: u8,
    return_type: u8,
}

fn reference(name: &str) -> Vec<RefPoint> {
    let text = String::from_utf8(read(name)).expect("reference CSV is UTF-8");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("packet,toh_us,x,y,z,intensity,t_offset_us,ring,return_type,column")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            RefPoint {
                packet: f[0].parse().unwrap(),
                toh_us: f[1].parse().unwrap(),
                xyz: [
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                ],
                intensity: f[5].parse().unwrap(),
                t_offset_us: f[6].parse().unwrap(),
                ring: f[7].parse().unwrap(),
                return_type: f[8].parse().unwrap(),
            }
        })
        .collect()
}

fn compare(pcap: &str, csv: &str, packets_expected: usize) {
    let payloads = data_payloads(&read(pcap));
    assert_eq!(payloads.len(), packets_expected);
    let refs = reference(csv);
    let mut decoder = Decoder::new(DecoderConfig::default());
    let mut ri = 0;
    let mut worst = 0.0f64;
    let mut worst_t = 0.0f64;
    let mut off_by_one_step = 0usize;
    for (pi, p) in payloads.iter().enumerate() {
        let mut pts: Vec<Point> = Vec::new();
        let info = decoder.decode(p, 0, &mut pts).expect("real packet decodes");
        let start = ri;
        while ri < refs.len() && refs[ri].packet == pi {
            ri += 1;
        }
        let theirs = &refs[start..ri];
        assert_eq!(pts.len(), theirs.len(), "packet {pi}: point count");
        for (m, r) in pts.iter().zip(theirs) {
            assert_eq!(u64::from(info.toh_us), r.toh_us, "packet {pi} timestamp");
            let d = [
                m.x as f64 - r.xyz[0],
                m.y as f64 - r.xyz[1],
                m.z as f64 - r.xyz[2],
            ];
            let e = d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            worst = worst.max(e);
            if e > 0.001 {
                // The reference estimates the rotation rate across packets;
                // we use the packet's own span. Where the two round a
                // firing's azimuth to different hundredths of a degree, the
                // point may move by at most range × 0.01°.
                let range = (r.xyz[0].powi(2) + r.xyz[1].powi(2)).sqrt();
                let one_step = range * 0.01f64.to_radians() + 0.001;
                assert!(
                    e <= one_step,
                    "packet {pi}: xyz {:?} vs {:?}",
                    (m.x, m.y, m.z),
                    r.xyz
                );
                off_by_one_step += 1;
            }
            assert_eq!(m.intensity, r.intensity, "packet {pi} intensity");
            assert_eq!(m.ring, r.ring, "packet {pi} ring");
            assert_eq!(m.return_type, r.return_type, "packet {pi} return type");
            let dt = (m.time_ns as f64 / 1000.0 - r.t_offset_us).abs();
            worst_t = worst_t.max(dt);
            assert!(
                dt <= 0.01,
                "packet {pi}: firing time {} ns vs {} µs",
                m.time_ns,
                r.t_offset_us
            );
        }
    }
    assert_eq!(ri, refs.len(), "reference has points past the last packet");
    assert!(
        off_by_one_step * 1000 <= refs.len(),
        "{off_by_one_step} of {} points beyond 1 mm",
        refs.len()
    );
    println!(
        "{pcap}: {} points, {off_by_one_step} beyond 1 mm by one azimuth step, worst {:.6} m, worst time error {:.4} µs",
        refs.len(),
        worst,
        worst_t
    );
}

#[test]
fn vlp16_matches_reference() {
    compare("vlp16_strongest.pcap", "vlp16_strongest.ref.csv", 84);
}

#[test]
fn hdl32e_matches_reference() {
    compare("hdl32e_strongest.pcap", "hdl32e_strongest.ref.csv", 876);
}
