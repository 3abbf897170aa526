//! The stream's product-id check, on the real VLP-16 capture
//! (`../shared/data/velodyne/vlp16_strongest.pcap`) with some packets'
//! product-id byte rewritten: a pinned model decodes them all the same and
//! counts those naming another known model, and only those.

use velodyne::packet::PRODUCT_ID_OFFSET;
use velodyne::stream::{LidarStream, ProductMismatch, StreamConfig, StreamStats};
use velodyne::{DecoderConfig, Model, PacketInfo, Point};

const VLP16: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/vlp16_strongest.pcap"
);

/// The capture's data packets with their capture times.
fn packets() -> Vec<(u64, Vec<u8>)> {
    let datagrams = velodyne::pcap::read_udp_file(VLP16).unwrap_or_else(|e| {
        panic!("reference capture {VLP16} is missing or bad ({e}); see /work/shared/data/README.md")
    });
    let packets: Vec<(u64, Vec<u8>)> = datagrams
        .into_iter()
        .filter(|d| d.payload.len() == 1206)
        .map(|d| (d.ts_ns.expect("pcap records are timed"), d.payload))
        .collect();
    assert_eq!(packets.len(), 84, "the capture's data packets");
    assert!(packets.iter().all(|p| p.1[PRODUCT_ID_OFFSET] == 0x22));
    packets
}

/// Every `step`-th packet (from the 3rd) gets product id `id`; their
/// indices.
fn relabel(packets: &mut [(u64, Vec<u8>)], step: usize, id: u8) -> Vec<usize> {
    let picks: Vec<usize> = (2..packets.len()).step_by(step).collect();
    for &i in &picks {
        packets[i].1[PRODUCT_ID_OFFSET] = id;
    }
    picks
}

struct Run {
    infos: Vec<PacketInfo>,
    points: Vec<Point>,
    stats: StreamStats,
    last: Option<ProductMismatch>,
}

/// Streams `packets` (arriving at their capture times) with `model`
/// pinned, or read from each packet when `None`; every packet must be
/// accepted.
fn run(packets: &[(u64, Vec<u8>)], model: Option<Model>) -> Run {
    let mut stream = LidarStream::new(StreamConfig {
        decoder: DecoderConfig {
            model,
            ..DecoderConfig::default()
        },
        ..StreamConfig::default()
    })
    .unwrap();
    let mut infos = Vec::new();
    for (i, (ts, payload)) in packets.iter().enumerate() {
        match stream.push(payload, *ts) {
            Ok(info) => infos.push(info),
            Err(e) => panic!(
                "packet {i} (product 0x{:02X}): {e}",
                payload[PRODUCT_ID_OFFSET]
            ),
        }
    }
    stream.flush();
    let mut points = Vec::new();
    while let Some(scan) = stream.poll_scan() {
        points.extend_from_slice(&scan.points);
    }
    Run {
        infos,
        points,
        stats: *stream.stats(),
        last: stream.last_product_mismatch(),
    }
}

#[test]
fn pinned_model_decodes_a_contradicting_product_id_and_counts_it() {
    let clean = packets();
    let reference = run(&clean, Some(Model::Vlp16));
    assert_eq!(reference.stats.product_mismatch, 0, "{:?}", reference.stats);
    assert_eq!(reference.last, None);
    assert!(!reference.points.is_empty());

    let mut relabelled = clean.clone();
    let picks = relabel(&mut relabelled, 7, Model::Vlp32c.product_id());
    assert_eq!(picks.len(), 12);
    let r = run(&relabelled, Some(Model::Vlp16));
    assert_eq!(r.stats.decoded, 84, "{:?}", r.stats);
    assert_eq!(r.stats.malformed, 0, "{:?}", r.stats);
    assert_eq!(
        r.stats.product_mismatch,
        picks.len() as u64,
        "{:?}",
        r.stats
    );
    // Pinned, the id changes nothing but the count: same points, same scans.
    assert_eq!(r.stats.points, reference.stats.points);
    assert_eq!(
        r.points, reference.points,
        "points differ from the clean run"
    );
    for (i, info) in r.infos.iter().enumerate() {
        assert_eq!(info.model, Model::Vlp16, "packet {i}");
        let relabelled = picks.contains(&i);
        assert_eq!(
            info.product_mismatch(),
            relabelled.then_some(Model::Vlp32c),
            "packet {i}"
        );
        assert_eq!(info.product_id, if relabelled { 0x28 } else { 0x22 });
    }
    assert_eq!(
        r.last,
        Some(ProductMismatch {
            product_id: 0x28,
            reported: Model::Vlp32c,
            configured: Model::Vlp16,
        })
    );
}

#[test]
fn pinned_model_does_not_count_ids_naming_no_model() {
    let clean = packets();
    let reference = run(&clean, Some(Model::Vlp16));
    let mut blank = clean.clone();
    let zeros = relabel(&mut blank, 5, 0x00);
    // Other packets of the same run get an unlisted id.
    let unlisted: Vec<usize> = (3..blank.len()).step_by(5).collect();
    for &i in &unlisted {
        blank[i].1[PRODUCT_ID_OFFSET] = 0x7E;
    }
    assert!(!zeros.is_empty() && !unlisted.is_empty());
    let r = run(&blank, Some(Model::Vlp16));
    assert_eq!(r.stats.decoded, 84, "{:?}", r.stats);
    assert_eq!(
        (
            r.stats.product_mismatch,
            r.stats.unknown_product,
            r.stats.malformed
        ),
        (0, 0, 0),
        "{:?}",
        r.stats
    );
    assert_eq!(r.last, None);
    assert_eq!(r.points, reference.points);
    assert!(r.infos.iter().all(|i| i.product_mismatch().is_none()));
}

#[test]
fn a_model_sharing_the_id_is_no_mismatch() {
    // The Puck LITE sends the VLP-16's id.
    let r = run(&packets(), Some(Model::PuckLite));
    assert_eq!(r.stats.decoded, 84, "{:?}", r.stats);
    assert_eq!(r.stats.product_mismatch, 0, "{:?}", r.stats);
    assert!(r.infos.iter().all(|i| i.model == Model::PuckLite));
}

#[test]
fn pinning_the_wrong_model_counts_every_packet() {
    // The rig says VLP-32C, the sensor is the capture's VLP-16.
    let r = run(&packets(), Some(Model::Vlp32c));
    assert_eq!(r.stats.decoded, 84, "{:?}", r.stats);
    assert_eq!(r.stats.product_mismatch, 84, "{:?}", r.stats);
    assert_eq!(
        r.last,
        Some(ProductMismatch {
            product_id: 0x22,
            reported: Model::Vlp16,
            configured: Model::Vlp32c,
        })
    );
}

#[test]
fn auto_model_decodes_each_packet_as_its_id_and_counts_no_mismatch() {
    let mut relabelled = packets();
    let picks = relabel(&mut relabelled, 7, Model::Vlp32c.product_id());
    let r = run(&relabelled, None);
    assert_eq!(r.stats.decoded, 84, "{:?}", r.stats);
    assert_eq!(r.stats.product_mismatch, 0, "{:?}", r.stats);
    assert_eq!(r.last, None);
    for (i, info) in r.infos.iter().enumerate() {
        let want = if picks.contains(&i) {
            Model::Vlp32c
        } else {
            Model::Vlp16
        };
        assert_eq!(info.model, want, "packet {i}");
        assert_eq!(info.product_mismatch(), None, "packet {i}");
    }
}
