//! Ten copies of a real capture played back to back, as `mergecap` or a
//! looped recording produces them: device time steps back at every seam.
//! The assembler must treat each seam as a new stretch, keep every copy's
//! scans, and hold no more history than one copy needs (before the fix the
//! history grew without bound and each late point was inserted one by one:
//! ten VLP-16 copies took 38.5 s to assemble against 0.09 s for one).

use velodyne::scan::{ScanAssembler, ScanConfig};
use velodyne::{Decoder, DecoderConfig, PacketInfo, Point};

fn capture(name: &str) -> Vec<Vec<u8>> {
    let path = format!(
        "{}/../../../shared/data/velodyne/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let datagrams = velodyne::pcap::read_udp_file(&path).unwrap_or_else(|e| {
        panic!("reference capture {path} is missing or bad ({e}); see ../shared/data/README.md")
    });
    datagrams
        .into_iter()
        .filter(|d| d.payload.len() == velodyne::packet::DATA_PACKET_LEN)
        .map(|d| d.payload)
        .collect()
}

/// What the assembler made of `copies` copies of `packets`, stamped with
/// device time as `hydraview decode --stats` does.
struct Run {
    scans: u64,
    points_in_scans: u64,
    resets: u64,
    steps_back: u64,
    late: u64,
    max_history: usize,
    packets: u64,
}

fn run(packets: &[Vec<u8>], copies: usize) -> Run {
    let mut decoder = Decoder::new(DecoderConfig::default());
    let mut assembler = ScanAssembler::new(ScanConfig::default()).expect("default config");
    assembler.register_sector(-30.0, 30.0).expect("sector");
    let mut points: Vec<Point> = Vec::new();
    let (mut scans, mut points_in_scans, mut max_history) = (0u64, 0u64, 0usize);
    let mut drain = |a: &mut ScanAssembler| {
        while let Some(s) = a.poll_scan() {
            scans += 1;
            points_in_scans += s.points.len() as u64;
            a.recycle(s);
        }
        while a.poll_sector_swept().is_some() {}
    };
    for _ in 0..copies {
        for p in packets {
            points.clear();
            let toh = u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]);
            let info: PacketInfo = decoder
                .decode(p, u64::from(toh) * 1000, &mut points)
                .expect("the reference captures decode");
            assembler.push(&info, &points);
            max_history = max_history.max(assembler.history_len());
            drain(&mut assembler);
        }
    }
    assembler.flush();
    drain(&mut assembler);
    let s = *assembler.stats();
    Run {
        scans,
        points_in_scans,
        resets: s.resets,
        steps_back: s.steps_back,
        late: s.late,
        max_history,
        packets: s.packets,
    }
}

fn check(name: &str) {
    let packets = capture(name);
    let one = run(&packets, 1);
    let ten = run(&packets, 10);
    println!(
        "{name}: one copy {} scans, {} points, history ≤ {}; ten copies {} scans, {} points, \
         history ≤ {}, {} resets ({} back), {} late packets",
        one.scans,
        one.points_in_scans,
        one.max_history,
        ten.scans,
        ten.points_in_scans,
        ten.max_history,
        ten.resets,
        ten.steps_back,
        ten.late
    );
    assert_eq!(ten.packets, 10 * one.packets);
    assert_eq!(one.steps_back, 0, "{name}: one copy has no seam");
    assert_eq!(ten.steps_back, 9, "{name}: every seam is a step back");
    assert_eq!(ten.resets, 9, "{name}: and nothing else is a reset");
    // Each seam costs at most the packets that confirm the step back.
    let per_packet = one.points_in_scans / one.packets;
    assert!(
        ten.points_in_scans + 9 * 8 * per_packet >= 10 * one.points_in_scans,
        "{name}: points lost beyond the seams: {} of {}",
        10 * one.points_in_scans - ten.points_in_scans,
        10 * one.points_in_scans
    );
    assert!(ten.late <= 9 * 8, "{name}: {} late packets", ten.late);
    assert!(
        ten.scans >= 10 * one.scans,
        "{name}: {} scans from ten copies, {} from one",
        ten.scans,
        one.scans
    );
    // The history holds a revolution and a half of sweep, whatever the
    // timestamps do: it may not grow with the number of copies.
    assert!(
        ten.max_history <= one.max_history + one.max_history / 2,
        "{name}: history grew to {} points (one copy: {})",
        ten.max_history,
        one.max_history
    );
}

#[test]
fn ten_vlp16_copies_back_to_back() {
    check("vlp16_strongest.pcap");
}

#[test]
fn ten_hdl32e_copies_back_to_back() {
    check("hdl32e_strongest.pcap");
}
