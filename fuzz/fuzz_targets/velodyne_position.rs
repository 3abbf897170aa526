//! Position packets (512 bytes, port 8308): `PositionPacket::parse` and the
//! UTC reconstruction from its NMEA sentence.
//!
//! The first byte chooses whether the rest is padded to 512 bytes, so most
//! executions reach the PPS, thermal and NMEA fields.
#![no_main]

use libfuzzer_sys::fuzz_target;
use velodyne::position::{PositionPacket, POSITION_PACKET_LEN};

const HOUR_US: u32 = 3_600_000_000;

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let mut payload = rest.to_vec();
    if selector & 1 != 0 {
        payload.resize(POSITION_PACKET_LEN, 0);
    }
    if let Ok(p) = PositionPacket::parse(&payload) {
        assert!(p.toh_us < HOUR_US, "timestamp {} past the hour", p.toh_us);
        assert_eq!(p.nmea_raw.is_some(), p.nmea.is_some());
        if let (Some(top), Some(ns)) = (p.utc_top_of_hour_unix_s(), p.utc_unix_ns()) {
            assert_eq!(ns, top * 1_000_000_000 + i64::from(p.toh_us) * 1000);
        }
    }
});
