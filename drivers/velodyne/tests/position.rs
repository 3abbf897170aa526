//! Position packets: the real HDL-32E capture, built VLP-16 packets, NMEA
//! edge cases and fuzzing.

use proptest::prelude::*;
use velodyne::position::{
    nmea, Nmea, NmeaError, PositionError, PositionPacket, PpsStatus, RmcStatus, NMEA_OFFSET,
    POSITION_PACKET_LEN, POSITION_PORT, PPS_STATUS_OFFSET, TIMESTAMP_OFFSET,
};

const HDL32E_PCAP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/velodyne/hdl32e_strongest.pcap"
);

/// A captured UDP payload with the capture's wall-clock time.
struct Captured {
    capture_unix_s: f64,
    payload: Vec<u8>,
}

/// Minimal classic-pcap reader: Ethernet + IPv4 (no options) + UDP to `port`.
fn udp_payloads(path: &str, port: u16) -> Vec<Captured> {
    let data = std::fs::read(path).unwrap_or_else(|e| {
        panic!("reference capture {path} is missing ({e}); see shared/data/README.md")
    });
    assert!(data.len() >= 24, "{path}: shorter than a pcap header");
    let magic = u32::from_le_bytes(data[0..4].try_into().expect("4 bytes"));
    assert_eq!(magic, 0xA1B2_C3D4, "{path}: not a little-endian µs pcap");
    let u32_at = |i: usize| u32::from_le_bytes(data[i..i + 4].try_into().expect("4 bytes"));
    let mut out = Vec::new();
    let mut offset = 24;
    while offset + 16 <= data.len() {
        let (seconds, micros, included) = (u32_at(offset), u32_at(offset + 4), u32_at(offset + 8));
        let frame = &data[offset + 16..offset + 16 + included as usize];
        offset += 16 + included as usize;
        if frame.len() < 42 || frame[12..14] != [0x08, 0x00] || frame[23] != 17 {
            continue;
        }
        let destination = u16::from_be_bytes([frame[36], frame[37]]);
        if destination == port {
            out.push(Captured {
                capture_unix_s: f64::from(seconds) + f64::from(micros) * 1e-6,
                payload: frame[42..].to_vec(),
            });
        }
    }
    out
}

#[test]
fn hdl32e_capture_position_packets() {
    let packets = udp_payloads(HDL32E_PCAP, POSITION_PORT);
    assert_eq!(packets.len(), 100, "the capture holds 100 position packets");
    let mut previous_toh = None;
    let mut max_lag: f64 = 0.0;
    for (i, captured) in packets.iter().enumerate() {
        let packet = PositionPacket::parse(&captured.payload)
            .unwrap_or_else(|e| panic!("position packet {i}: {e}"));
        // 2012 HDL-32E firmware leaves the PPS byte zero.
        assert_eq!(packet.pps, PpsStatus::Absent, "packet {i}");
        let raw = packet
            .nmea_raw
            .as_deref()
            .expect("every packet echoes GPRMC");
        assert!(raw.starts_with("$GPRMC,"), "packet {i}: {raw}");
        let Some(Nmea::Rmc(rmc)) = &packet.nmea else {
            panic!("packet {i}: not parsed as RMC");
        };
        assert_eq!(rmc.status, RmcStatus::Active);
        // Near San José (37.14° N, 121.66° W) at about 29 knots.
        let (lat, lon) = (
            rmc.latitude_deg.expect("lat"),
            rmc.longitude_deg.expect("lon"),
        );
        assert!(
            (37.0..37.3).contains(&lat) && (-121.8..-121.5).contains(&lon),
            "{lat} {lon}"
        );
        assert!((20.0..40.0).contains(&rmc.speed_knots.expect("speed")));
        // GPS time reconstructed from the packet must agree with the wall clock
        // of the machine that captured it (which had its own NTP error).
        let utc_s = packet.utc_unix_ns().expect("RMC has date and time") as f64 * 1e-9;
        assert!(
            (utc_s - captured.capture_unix_s).abs() < 5.0,
            "packet {i}: GPS time {utc_s} vs capture {}",
            captured.capture_unix_s
        );
        // The sentence is the fix of a past second (1 Hz receiver), echoed
        // until the next one arrives: its time lags the stamp by 0 to 2 s.
        let rmc_past_hour = rmc.time.expect("time").seconds_past_hour();
        let lag = f64::from(packet.toh_us) * 1e-6 - rmc_past_hour;
        assert!(
            (0.0..2.0).contains(&lag),
            "packet {i}: stamp - RMC time = {lag} s"
        );
        max_lag = max_lag.max(lag);
        if let Some(prev) = previous_toh {
            assert!(packet.toh_us > prev, "packet {i}: timestamps go back");
        }
        previous_toh = Some(packet.toh_us);
    }
    println!("HDL-32E: 100 position packets, largest stamp - RMC lag {max_lag:.3} s");
}

/// A VLP-16 style packet with the given stamp, PPS byte and sentence.
fn build(toh_us: u32, pps: u8, sentence: &str) -> Vec<u8> {
    let mut packet = vec![0u8; POSITION_PACKET_LEN];
    packet[0xBB] = 41;
    packet[0xBC] = 38;
    packet[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4].copy_from_slice(&toh_us.to_le_bytes());
    packet[PPS_STATUS_OFFSET] = pps;
    packet[NMEA_OFFSET..NMEA_OFFSET + sentence.len()].copy_from_slice(sentence.as_bytes());
    packet
}

/// Appends the correct `*HH` and CR LF to a sentence body starting with `$`.
fn with_checksum(body: &str) -> String {
    let sum = nmea::checksum(&body.as_bytes()[1..]);
    format!("{body}*{sum:02X}\r\n")
}

#[test]
fn vlp16_packet_with_gga_and_locked_pps() {
    let sentence =
        with_checksum("$GPGGA,235959.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
    let packet = PositionPacket::parse(&build(3_599_500_000, 2, &sentence)).expect("valid");
    assert_eq!(packet.toh_us, 3_599_500_000);
    assert_eq!(packet.pps, PpsStatus::Locked);
    assert_eq!(packet.thermal.top_board_c, 41);
    assert_eq!(packet.thermal.bottom_board_c, 38);
    let Some(Nmea::Gga(gga)) = packet.nmea else {
        panic!("not GGA");
    };
    assert_eq!(gga.fix_quality, Some(1));
    assert_eq!(gga.satellites, Some(8));
    assert!((gga.latitude_deg.expect("lat") - (48.0 + 7.038 / 60.0)).abs() < 1e-9);
    assert!((gga.longitude_deg.expect("lon") - (11.0 + 31.0 / 60.0)).abs() < 1e-9);
    assert_eq!(gga.altitude_m, Some(545.4));
    let time = gga.time.expect("time");
    assert_eq!(
        (time.hour, time.minute, time.second, time.nanos),
        (23, 59, 59, 500_000_000)
    );
    // No date in GGA: the top of the hour cannot be reconstructed.
    assert_eq!(
        PositionPacket::parse(&build(0, 2, &sentence))
            .expect("valid")
            .utc_top_of_hour_unix_s(),
        None
    );
}

#[test]
fn top_of_hour_across_the_rollover() {
    // RMC stamped 10:59:59.8 on 2024-02-29; the packet was assembled just after 11:00.
    let sentence = with_checksum("$GNRMC,105959.800,A,5230.000,N,01322.500,E,0.0,,290224,,,A");
    let packet = PositionPacket::parse(&build(150_000, 2, &sentence)).expect("valid");
    let ten_oclock = 1_709_200_800; // 2024-02-29T10:00:00Z
    let Some(Nmea::Rmc(rmc)) = &packet.nmea else {
        panic!("not RMC");
    };
    assert_eq!(rmc.utc_top_of_hour_unix_s(), Some(ten_oclock));
    assert_eq!(packet.utc_top_of_hour_unix_s(), Some(ten_oclock + 3600));
    assert_eq!(
        packet.utc_unix_ns(),
        Some((ten_oclock + 3600) * 1_000_000_000 + 150_000_000)
    );
    assert_eq!(rmc.course_deg, None, "empty course field");
}

#[test]
fn bad_checksum_says_expected_and_got() {
    let mut sentence =
        with_checksum("$GPRMC,220243,A,3708.5809,N,12139.7813,W,028.8,158.3,111212,013.8,E,D");
    let star = sentence.find('*').expect("has checksum");
    let good = u8::from_str_radix(&sentence[star + 1..star + 3], 16).expect("hex");
    let wrong = good ^ 0x5A;
    sentence.replace_range(star + 1..star + 3, &format!("{wrong:02X}"));
    let err = PositionPacket::parse(&build(0, 0, &sentence)).expect_err("checksum is wrong");
    match err {
        PositionError::Nmea {
            source: NmeaError::ChecksumMismatch { expected, got },
            ..
        } => assert_eq!((expected, got), (good, wrong)),
        other => panic!("unexpected error {other:?}"),
    }
}

#[test]
fn missing_sentence_is_none_and_bad_fields_are_errors() {
    let packet = PositionPacket::parse(&build(42, 0, "")).expect("valid without NMEA");
    assert_eq!((packet.nmea_raw, packet.nmea), (None, None));

    assert_eq!(
        PositionPacket::parse(&[0u8; 100]),
        Err(PositionError::Length { got: 100 })
    );
    assert_eq!(
        PositionPacket::parse(&build(42, 7, "")),
        Err(PositionError::PpsStatus { value: 7 })
    );
    assert_eq!(
        PositionPacket::parse(&build(3_600_000_000, 0, "")),
        Err(PositionError::Timestamp {
            toh_us: 3_600_000_000
        })
    );
    assert_eq!(
        PositionPacket::parse(&build(42, 0, "$GPRMC,no terminator")),
        Err(PositionError::NmeaUnterminated)
    );
    // Minutes of 61 are not a latitude.
    let bad_lat = with_checksum("$GPRMC,220243,A,3761.0000,N,12139.7813,W,0,0,111212,,");
    let err = nmea::parse_sentence(&bad_lat).expect_err("latitude minutes out of range");
    assert!(
        matches!(
            err,
            NmeaError::Field {
                field: 3,
                name: "latitude",
                ..
            }
        ),
        "{err:?}"
    );
    // 31 November does not exist.
    let bad_date = with_checksum("$GPRMC,220243,V,,,,,,,311112,,");
    assert!(matches!(
        nmea::parse_sentence(&bad_date),
        Err(NmeaError::Field {
            field: 9,
            name: "date",
            ..
        })
    ));
    // A receiver without a fix: empty fields, status V.
    let no_fix = with_checksum("$GPRMC,,V,,,,,,,,,,N");
    let Ok(Nmea::Rmc(rmc)) = nmea::parse_sentence(&no_fix) else {
        panic!("a no-fix RMC is valid");
    };
    assert_eq!(rmc.status, RmcStatus::Void);
    assert_eq!((rmc.time, rmc.date, rmc.latitude_deg), (None, None, None));
    assert_eq!(rmc.utc_top_of_hour_unix_s(), None);
    // Other sentence kinds pass by name once their checksum is right.
    let gsa = with_checksum("$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1");
    assert_eq!(
        nmea::parse_sentence(&gsa),
        Ok(Nmea::Other {
            address: "GPGSA".into()
        })
    );
}

proptest! {
    #[test]
    fn any_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = PositionPacket::parse(&bytes);
    }

    #[test]
    fn any_sentence_region_never_panics(
        region in proptest::collection::vec(any::<u8>(), 0..306),
        toh in any::<u32>(),
        pps in 0u8..5,
    ) {
        let mut packet = vec![0u8; POSITION_PACKET_LEN];
        packet[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4].copy_from_slice(&toh.to_le_bytes());
        packet[PPS_STATUS_OFFSET] = pps;
        packet[NMEA_OFFSET..NMEA_OFFSET + region.len()].copy_from_slice(&region);
        let _ = PositionPacket::parse(&packet);
    }

    #[test]
    fn nmea_like_text_never_panics(text in "\\$G[PN](RMC|GGA),[0-9.,NSEWAV*]{0,90}(\\*[0-9A-F]{2})?") {
        let _ = nmea::parse_sentence(&text);
    }

    #[test]
    fn valid_checksum_of_random_fields_is_accepted_or_field_error(
        fields in "[0-9.,NSEWAV]{0,80}",
        kind in "(RMC|GGA)",
    ) {
        let sentence = with_checksum(&format!("$GP{kind},{fields}"));
        match nmea::parse_sentence(&sentence) {
            Ok(_) | Err(NmeaError::Field { .. }) | Err(NmeaError::TooFewFields { .. }) => {}
            Err(other) => prop_assert!(false, "checksummed sentence rejected as {other:?}"),
        }
    }
}

#[test]
fn encode_round_trips_through_parse() {
    let sentence = nmea::sentence("GPRMC,105930.25,A,4807.038,N,01131.000,E,0.0,,221226,,,A");
    let thermal = velodyne::position::Thermal {
        top_board_c: 40,
        bottom_board_c: 37,
        shutdown: false,
    };
    let bytes =
        velodyne::position::encode(1_770_250_000, PpsStatus::Locked, thermal, Some(&sentence))
            .expect("fits");
    let packet = PositionPacket::parse(&bytes).expect("parses");
    assert_eq!(packet.toh_us, 1_770_250_000);
    assert_eq!(packet.pps, PpsStatus::Locked);
    assert_eq!(packet.thermal, thermal);
    assert_eq!(packet.nmea_raw.as_deref(), Some(sentence.as_str()));
    // 2026-12-22 10:00:00 UTC, plus the 29 min 30.25 s of the stamp.
    assert_eq!(packet.utc_top_of_hour_unix_s(), Some(1_797_933_600));
    assert_eq!(
        packet.utc_unix_ns(),
        Some(1_797_933_600_000_000_000 + 1_770_250_000_000)
    );
    let too_long = "$".repeat(127);
    assert!(velodyne::position::encode(0, PpsStatus::Absent, thermal, Some(&too_long)).is_none());
    assert!(velodyne::position::encode(3_600_000_000, PpsStatus::Absent, thermal, None).is_none());
}
