//! The capture reader and writer against the reference captures, hand-built
//! pcapng files and random input.

use std::net::SocketAddrV4;

use proptest::prelude::*;
use velodyne::pcap::{
    read_udp_file, read_udp_file_with_stats, CaptureFormat, OwnedDatagram, PcapError, PcapReader,
    PcapStats, PcapStream, PcapWriter,
};

const VLP16: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/vlp16_strongest.pcap"
);
const HDL32E: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/hdl32e_strongest.pcap"
);

fn reference(path: &str) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| {
        panic!("reference capture {path} is missing ({e}); see /work/shared/data/README.md")
    })
}

fn addr(s: &str) -> SocketAddrV4 {
    s.parse().unwrap()
}

/// Reads everything; the final error, if any, is returned beside the
/// datagrams before it.
fn read_all(bytes: &[u8]) -> (Vec<OwnedDatagram>, Option<String>, PcapStats) {
    let mut reader = match PcapReader::new(bytes) {
        Ok(r) => r,
        Err(e) => return (vec![], Some(e.to_string()), PcapStats::default()),
    };
    let mut out = vec![];
    let mut err = None;
    for item in reader.by_ref() {
        match item {
            Ok(d) => out.push(d.to_owned()),
            Err(e) => {
                assert!(err.is_none(), "an error must end the iteration");
                err = Some(e.to_string());
            }
        }
    }
    (out, err, *reader.stats())
}

/// The same through the streaming reader, fed `chunk` bytes per read.
fn stream_all(bytes: &[u8], chunk: usize) -> (Vec<OwnedDatagram>, Option<String>, PcapStats) {
    let source = Chunked { bytes, chunk };
    let mut stream = match PcapStream::new(source) {
        Ok(s) => s,
        Err(e) => return (vec![], Some(e.to_string()), PcapStats::default()),
    };
    let mut out = vec![];
    let mut err = None;
    while let Some(item) = stream.next_datagram() {
        match item {
            Ok(d) => out.push(d.to_owned()),
            Err(e) => err = Some(e.to_string()),
        }
    }
    (out, err, *stream.stats())
}

/// A reader that hands out at most `chunk` bytes per call, to exercise
/// records split across reads.
struct Chunked<'a> {
    bytes: &'a [u8],
    chunk: usize,
}

impl std::io::Read for Chunked<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.chunk.min(buf.len()).min(self.bytes.len());
        buf[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}

#[test]
fn vlp16_reference_capture() {
    let bytes = reference(VLP16);
    let reader = PcapReader::new(&bytes).unwrap();
    assert_eq!(reader.format(), CaptureFormat::PcapMicros);
    let (data, err, stats) = read_all(&bytes);
    assert_eq!(err, None);
    assert_eq!(data.len(), 84);
    assert_eq!(stats.udp, 84);
    assert_eq!(stats.frames, stats.udp + stats.skipped());
    for d in &data {
        assert_eq!(d.payload.len(), 1206);
        assert_eq!(d.dst.port(), 2368);
        // Every data packet ends with the VLP-16 product id.
        assert_eq!(d.payload[1205], 0x22);
    }
    let ts: Vec<u64> = data.iter().map(|d| d.ts_ns.unwrap()).collect();
    assert!(
        ts.windows(2).all(|w| w[0] <= w[1]),
        "capture times in order"
    );
    // A VLP-16 sends about 754 data packets per second: 84 of them span
    // roughly 110 ms.
    let span_ms = (ts[83] - ts[0]) / 1_000_000;
    assert!((90..=140).contains(&span_ms), "span {span_ms} ms");
    // Offsets point at distinct, increasing records.
    assert!(data.windows(2).all(|w| w[0].offset < w[1].offset));
}

#[test]
fn hdl32e_reference_capture_has_data_and_position_packets() {
    let (data, stats) = read_udp_file_with_stats(HDL32E).unwrap_or_else(|e| panic!("{e}"));
    let n_data = data.iter().filter(|d| d.payload.len() == 1206).count();
    let n_pos = data.iter().filter(|d| d.payload.len() == 512).count();
    assert_eq!(n_data, 876);
    assert_eq!(n_pos, 100);
    assert!(data
        .iter()
        .filter(|d| d.payload.len() == 512)
        .all(|d| d.dst.port() == 8308));
    assert_eq!(stats.udp as usize, data.len());
}

#[test]
fn stream_reader_matches_slice_reader() {
    for path in [VLP16, HDL32E] {
        let bytes = reference(path);
        let whole = read_all(&bytes);
        for chunk in [1, 7, 1500, 1 << 20] {
            assert_eq!(
                stream_all(&bytes, chunk),
                whole,
                "{path} in chunks of {chunk}"
            );
        }
        let owned: Vec<OwnedDatagram> = PcapStream::new(&bytes[..])
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(owned, whole.0);
    }
}

#[test]
fn writer_round_trip_of_reference_capture() {
    let original = read_udp_file(VLP16).unwrap_or_else(|e| panic!("{e}"));
    let mut w = PcapWriter::new(Vec::new()).unwrap();
    for d in &original {
        w.write_udp(d.ts_ns.unwrap(), d.src, d.dst, &d.payload)
            .unwrap();
    }
    assert_eq!(w.records(), 84);
    let file = w.into_inner();
    assert_eq!(
        PcapReader::new(&file).unwrap().format(),
        CaptureFormat::PcapNanos
    );
    let (back, err, stats) = read_all(&file);
    assert_eq!(err, None);
    assert_eq!(stats.frames, 84);
    assert_eq!(back.len(), original.len());
    for (a, b) in original.iter().zip(&back) {
        assert_eq!(
            (a.ts_ns, a.src, a.dst, &a.payload),
            (b.ts_ns, b.src, b.dst, &b.payload)
        );
    }
}

#[test]
fn writer_keeps_nanoseconds() {
    let mut w = PcapWriter::new(Vec::new()).unwrap();
    let ts = 1_700_000_000_123_456_789;
    w.write_udp(ts, addr("10.0.0.1:1"), addr("10.0.0.2:2"), b"")
        .unwrap();
    let (back, err, _) = read_all(&w.into_inner());
    assert_eq!(err, None);
    assert_eq!(back[0].ts_ns, Some(ts));
    assert!(back[0].payload.is_empty());
}

/// An Ethernet/IPv4/UDP frame, as the writer builds it.
fn eth_frame(src: &str, dst: &str, payload: &[u8]) -> Vec<u8> {
    let mut w = PcapWriter::new(Vec::new()).unwrap();
    w.write_udp(0, addr(src), addr(dst), payload).unwrap();
    w.into_inner()[24 + 16..].to_vec()
}

/// The same datagram with Ethernet replaced by another link header.
fn relink(frame: &[u8], header: &[u8]) -> Vec<u8> {
    let mut f = header.to_vec();
    f.extend_from_slice(&frame[14..]);
    f
}

/// Builds a classic pcap with the given magic and byte order.
fn classic(big: bool, nanos: bool, link: u32, records: &[(u32, u32, &[u8])]) -> Vec<u8> {
    let e32 = |v: u32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let e16 = |v: u16| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut f = vec![];
    f.extend_from_slice(&e32(if nanos { 0xA1B2_3C4D } else { 0xA1B2_C3D4 }));
    f.extend_from_slice(&e16(2));
    f.extend_from_slice(&e16(4));
    f.extend_from_slice(&[0; 8]);
    f.extend_from_slice(&e32(65535));
    f.extend_from_slice(&e32(link));
    for (sec, frac, data) in records {
        f.extend_from_slice(&e32(*sec));
        f.extend_from_slice(&e32(*frac));
        f.extend_from_slice(&e32(data.len() as u32));
        f.extend_from_slice(&e32(data.len() as u32));
        f.extend_from_slice(data);
    }
    f
}

#[test]
fn classic_magics_and_byte_orders() {
    let frame = eth_frame("192.168.1.201:2368", "255.255.255.255:2368", b"hello");
    for big in [false, true] {
        for nanos in [false, true] {
            let file = classic(big, nanos, 1, &[(10, 500, &frame)]);
            let (d, err, _) = read_all(&file);
            assert_eq!(err, None, "big {big} nanos {nanos}");
            let want = if nanos {
                10_000_000_500
            } else {
                10_000_500_000
            };
            assert_eq!(d[0].ts_ns, Some(want), "big {big} nanos {nanos}");
            assert_eq!(d[0].payload, b"hello");
            assert_eq!(d[0].src, addr("192.168.1.201:2368"));
        }
    }
}

#[test]
fn classic_other_link_types() {
    let eth = eth_frame("10.1.1.1:7", "10.1.1.2:2368", b"pay");
    let ip = &eth[14..];
    let sll = relink(
        &eth,
        &[0, 0, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0, 0x08, 0x00],
    );
    let mut sll2 = vec![0x08, 0x00, 0, 0];
    sll2.extend_from_slice(&[0; 16]);
    let sll2 = relink(&eth, &sll2);
    let null = relink(&eth, &2u32.to_le_bytes());
    for (link, frame) in [
        (101, ip.to_vec()),
        (228, ip.to_vec()),
        (113, sll),
        (276, sll2),
        (0, null),
    ] {
        let file = classic(false, false, link, &[(1, 0, &frame)]);
        let (d, err, stats) = read_all(&file);
        assert_eq!(err, None, "link {link}");
        assert_eq!(d.len(), 1, "link {link}: {stats:?}");
        assert_eq!(d[0].payload, b"pay", "link {link}");
        assert_eq!(d[0].dst, addr("10.1.1.2:2368"));
    }
    let file = classic(false, false, 147, &[(1, 0, &eth)]);
    let (d, err, stats) = read_all(&file);
    assert_eq!((d.len(), err, stats.unknown_link), (0, None, 1));
}

#[test]
fn skipped_frames_are_counted() {
    let good = eth_frame("10.0.0.1:2368", "10.0.0.255:2368", b"ok");
    let mut tcp = good.clone();
    tcp[14 + 9] = 6;
    let mut frag = good.clone();
    frag[14 + 6] = 0x20; // more fragments
    let mut later_frag = good.clone();
    later_frag[14 + 6..14 + 8].copy_from_slice(&0x0001u16.to_be_bytes());
    let mut arp = good.clone();
    arp[12..14].copy_from_slice(&0x0806u16.to_be_bytes());
    let mut v6 = good.clone();
    v6[12..14].copy_from_slice(&0x86DDu16.to_be_bytes());
    let cut = &good[..good.len() - 1];
    let records: Vec<(u32, u32, &[u8])> = vec![
        (1, 0, &good),
        (1, 1, &tcp),
        (1, 2, &frag),
        (1, 3, &later_frag),
        (1, 4, &arp),
        (1, 5, &v6),
        (1, 6, cut),
        (1, 7, &good),
    ];
    let (d, err, stats) = read_all(&classic(false, false, 1, &records));
    assert_eq!(err, None);
    assert_eq!(d.len(), 2);
    assert_eq!(
        stats,
        PcapStats {
            frames: 8,
            udp: 2,
            non_udp: 1,
            non_ip: 1,
            ipv6: 1,
            fragments: 2,
            truncated: 1,
            ..PcapStats::default()
        }
    );
    assert_eq!(stats.skipped(), 6);
}

#[test]
fn truncated_final_record_is_an_error_with_offset() {
    let bytes = reference(VLP16);
    let cut = &bytes[..bytes.len() - 100];
    let (d, err, _) = read_all(cut);
    assert_eq!(d.len(), 83);
    let err = err.expect("a truncated record must be reported");
    // The last record header starts 16 + 1248 bytes before the end.
    let offset = bytes.len() - 16 - 1248;
    assert!(err.contains(&format!("offset {offset}")), "{err}");
    assert!(err.contains("pcap record"), "{err}");
    let mut reader = PcapReader::new(cut).unwrap();
    let last = reader.by_ref().last().unwrap();
    assert!(matches!(last, Err(PcapError::Truncated { offset: o, .. }) if o == offset as u64));
    assert!(reader.next().is_none(), "fused after the error");
    // The stream reader agrees.
    assert_eq!(stream_all(cut, 4096).1.as_deref(), Some(err.as_str()));
}

#[test]
fn bad_headers_are_errors() {
    assert!(matches!(
        PcapReader::new(b""),
        Err(PcapError::Truncated { .. })
    ));
    assert!(matches!(
        PcapReader::new(b"GIF89a......................"),
        Err(PcapError::BadMagic { found: 0x3846_4947 })
    ));
    let header_only = classic(false, false, 1, &[]);
    assert!(matches!(
        PcapReader::new(&header_only[..20]),
        Err(PcapError::Truncated {
            what: "pcap file header",
            ..
        })
    ));
    let (d, err, _) = read_all(&header_only);
    assert_eq!((d.len(), err), (0, None), "an empty capture is fine");
    let mut huge = classic(false, false, 1, &[(0, 0, b"x")]);
    huge[24 + 8..24 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
    let (_, err, _) = read_all(&huge);
    assert!(err.unwrap().contains("claims 4294967295"));
}

#[test]
fn file_errors_name_the_path() {
    let missing = "/nonexistent/capture.pcap";
    let e = read_udp_file(missing).unwrap_err();
    assert!(matches!(e, PcapError::Open { .. }));
    assert!(e.to_string().contains(missing), "{e}");

    let bytes = reference(VLP16);
    let path = std::env::temp_dir().join(format!("velodyne-truncated-{}.pcap", std::process::id()));
    std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
    let e = read_udp_file(&path).unwrap_err();
    std::fs::remove_file(&path).ok();
    let msg = e.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(msg.contains("truncated at offset"), "{msg}");
}

/// Builds pcapng files block by block.
struct Ng {
    out: Vec<u8>,
    big: bool,
}

impl Ng {
    fn new() -> Self {
        Ng {
            out: vec![],
            big: false,
        }
    }
    fn u16(&self, v: u16) -> [u8; 2] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }
    fn u32(&self, v: u32) -> [u8; 4] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }
    fn block(&mut self, ty: u32, body: &[u8]) {
        let padded = body.len().div_ceil(4) * 4;
        let total = (12 + padded) as u32;
        let (t, l) = (self.u32(ty), self.u32(total));
        self.out.extend_from_slice(&t);
        self.out.extend_from_slice(&l);
        self.out.extend_from_slice(body);
        self.out.resize(self.out.len() + padded - body.len(), 0);
        self.out.extend_from_slice(&l);
    }
    fn options(&self, opts: &[(u16, &[u8])]) -> Vec<u8> {
        let mut b = vec![];
        for (code, value) in opts {
            b.extend_from_slice(&self.u16(*code));
            b.extend_from_slice(&self.u16(value.len() as u16));
            b.extend_from_slice(value);
            b.resize(b.len().div_ceil(4) * 4, 0);
        }
        b.extend_from_slice(&[0; 4]);
        b
    }
    fn shb(&mut self, big: bool) {
        self.big = big;
        let mut body = self.u32(0x1A2B_3C4D).to_vec();
        body.extend_from_slice(&self.u16(1));
        body.extend_from_slice(&self.u16(0));
        body.extend_from_slice(&[0xFF; 8]);
        self.block(0x0A0D_0D0A, &body);
    }
    fn idb(&mut self, link: u16, snaplen: u32, opts: &[(u16, &[u8])]) {
        let mut body = self.u16(link).to_vec();
        body.extend_from_slice(&[0, 0]);
        body.extend_from_slice(&self.u32(snaplen));
        body.extend(self.options(opts));
        self.block(1, &body);
    }
    fn epb(&mut self, iface: u32, ticks: u64, frame: &[u8]) {
        let mut body = self.u32(iface).to_vec();
        body.extend_from_slice(&self.u32((ticks >> 32) as u32));
        body.extend_from_slice(&self.u32(ticks as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(frame);
        body.resize(body.len().div_ceil(4) * 4, 0);
        body.extend(self.options(&[(1, b"a comment")]));
        self.block(6, &body);
    }
    fn opb(&mut self, iface: u16, ticks: u64, frame: &[u8]) {
        let mut body = self.u16(iface).to_vec();
        body.extend_from_slice(&self.u16(0));
        body.extend_from_slice(&self.u32((ticks >> 32) as u32));
        body.extend_from_slice(&self.u32(ticks as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(&self.u32(frame.len() as u32));
        body.extend_from_slice(frame);
        self.block(2, &body);
    }
    fn spb(&mut self, frame: &[u8]) {
        let mut body = self.u32(frame.len() as u32).to_vec();
        body.extend_from_slice(frame);
        self.block(3, &body);
    }
}

#[test]
fn pcapng_sections_interfaces_and_blocks() {
    let f1 = eth_frame("192.168.1.201:2368", "255.255.255.255:2368", b"first");
    let f2 = eth_frame("192.168.1.201:8308", "255.255.255.255:8308", b"second!");
    let mut qinq = f1[..12].to_vec();
    qinq.extend_from_slice(&[0x88, 0xA8, 0, 1, 0x81, 0x00, 0, 2]);
    qinq.extend_from_slice(&f1[12..]);
    let mut sll2 = vec![0x08, 0x00, 0, 0];
    sll2.extend_from_slice(&[0; 16]);
    let sll2 = relink(&f2, &sll2);
    let mut v6 = f1.clone();
    v6[12..14].copy_from_slice(&0x86DDu16.to_be_bytes());

    let mut ng = Ng::new();
    // Section 1, little-endian: Ethernet at the default µs resolution and
    // SLL2 at ns with a one-hour offset.
    ng.shb(false);
    ng.idb(1, 65535, &[(2, b"eth0")]);
    ng.idb(276, 0, &[(9, &[9]), (14, &3600u64.to_le_bytes())]);
    ng.epb(0, 1_000_000, &f1);
    ng.epb(1, 42, &sll2);
    ng.block(4, &[0; 8]); // name resolution block: skipped
    ng.block(0x0BAD_0001, b"custom!!"); // unknown: skipped
    ng.epb(0, 2_000_000, &v6);
    ng.epb(5, 0, &f1); // no interface 5: malformed
    ng.spb(&f2);
    // Section 2, big-endian, interfaces start over: 2^-10 s ticks.
    ng.shb(true);
    ng.idb(1, 0, &[(9, &[0x80 | 10])]);
    ng.epb(0, 2048, &qinq);
    ng.opb(0, 1024, &f2);
    let file = ng.out;

    assert_eq!(
        PcapReader::new(&file).unwrap().format(),
        CaptureFormat::Pcapng
    );
    let (d, err, stats) = read_all(&file);
    assert_eq!(err, None);
    let got: Vec<(Option<u64>, u16, &[u8])> = d
        .iter()
        .map(|d| (d.ts_ns, d.src.port(), &d.payload[..]))
        .collect();
    assert_eq!(
        got,
        vec![
            (Some(1_000_000_000), 2368, &b"first"[..]),
            (Some(3_600_000_000_042), 8308, &b"second!"[..]),
            (None, 8308, &b"second!"[..]),
            (Some(2_000_000_000), 2368, &b"first"[..]),
            (Some(1_000_000_000), 8308, &b"second!"[..]),
        ]
    );
    assert_eq!(stats.frames, 6);
    assert_eq!(stats.ipv6, 1);
    assert_eq!(stats.malformed, 1);
    assert_eq!(stats.other_blocks, 2);
    for chunk in [1, 13, 4096] {
        assert_eq!(stream_all(&file, chunk), (d.clone(), None, stats));
    }
}

#[test]
fn pcapng_errors() {
    let mut ng = Ng::new();
    ng.shb(false);
    ng.idb(1, 0, &[]);
    let frame = eth_frame("1.1.1.1:1", "2.2.2.2:2", b"x");
    ng.epb(0, 1, &frame);
    let good = ng.out.clone();

    let mut bad_trailer = good.clone();
    let n = bad_trailer.len();
    bad_trailer[n - 4] ^= 4;
    let (d, err, _) = read_all(&bad_trailer);
    assert!(d.is_empty());
    let err = err.unwrap();
    assert!(err.contains("differs from trailing length"), "{err}");

    let mut odd_len = good.clone();
    // SHB: 28 bytes; IDB: 12 + 8 + an empty option list (4).
    let epb_at = 28 + 24;
    odd_len[epb_at + 4] = 0x41;
    let (_, err, _) = read_all(&odd_len);
    assert!(err
        .unwrap()
        .contains(&format!("block 0x00000006 at offset {epb_at}")));

    let mut bom = good.clone();
    bom[8..12].copy_from_slice(&[1, 2, 3, 4]);
    assert!(matches!(
        PcapReader::new(&bom),
        Err(PcapError::BadSectionHeader { offset: 0, .. })
    ));
    assert!(matches!(
        PcapReader::new(&good[..10]),
        Err(PcapError::Truncated {
            what: "pcapng section header",
            ..
        })
    ));

    let cut = &good[..good.len() - 3];
    let (_, err, _) = read_all(cut);
    assert!(err
        .unwrap()
        .contains(&format!("offset {epb_at}: pcapng block")));
}

fn valid_capture() -> Vec<u8> {
    let mut w = PcapWriter::new(Vec::new()).unwrap();
    for i in 0..4u8 {
        let payload = vec![i; 40 + usize::from(i)];
        w.write_udp(
            u64::from(i) * 1000,
            addr("10.0.0.1:2368"),
            addr("10.0.0.2:2368"),
            &payload,
        )
        .unwrap();
    }
    w.into_inner()
}

fn valid_pcapng() -> Vec<u8> {
    let mut ng = Ng::new();
    ng.shb(false);
    ng.idb(1, 0, &[(9, &[9])]);
    ng.epb(0, 5, &eth_frame("10.0.0.1:2368", "10.0.0.2:2368", b"abc"));
    ng.spb(&eth_frame("10.0.0.1:8308", "10.0.0.2:8308", b"position"));
    ng.out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let slice = read_all(&bytes);
        prop_assert_eq!(stream_all(&bytes, 5), slice);
    }

    #[test]
    fn arbitrary_bytes_after_a_magic_never_panic(
        magic in prop_oneof![
            Just(0xA1B2_C3D4u32.to_le_bytes()), Just(0xA1B2_C3D4u32.to_be_bytes()),
            Just(0xA1B2_3C4Du32.to_le_bytes()), Just(0x0A0D_0D0Au32.to_le_bytes())
        ],
        rest in proptest::collection::vec(any::<u8>(), 0..512),
    ) {
        let mut bytes = magic.to_vec();
        bytes.extend(rest);
        let slice = read_all(&bytes);
        prop_assert_eq!(stream_all(&bytes, 3), slice);
    }

    #[test]
    fn mutated_captures_never_panic(
        ng in any::<bool>(),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
    ) {
        let mut bytes = if ng { valid_pcapng() } else { valid_capture() };
        for (at, v) in edits {
            let n = bytes.len();
            bytes[at % n] = v;
        }
        let keep = cut % (bytes.len() + 1);
        bytes.truncate(keep);
        let slice = read_all(&bytes);
        prop_assert!(slice.0.len() <= 4);
        prop_assert_eq!(stream_all(&bytes, 11), slice);
    }
}
