//! ROS `velodyne_pointcloud` calibration YAML: `Calibration::from_yaml_str`,
//! and every calibration it accepts driving a decoder over a real packet (the
//! per-laser constants feed float → integer conversions in the tables).
#![no_main]

use libfuzzer_sys::fuzz_target;
use velodyne::{Calibration, Decoder, DecoderConfig};

/// The first data packet of the checked-in VLP-16 sample capture.
fn vlp16_packet() -> &'static [u8] {
    static CAPTURE: &[u8] = include_bytes!("../../fixtures/vlp16_sample.pcap");
    static PACKET: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    PACKET.get_or_init(|| {
        velodyne::pcap::PcapReader::new(CAPTURE)
            .ok()
            .and_then(|mut r| r.find_map(|d| d.ok().map(|d| d.payload.to_vec())))
            .filter(|p| p.len() == velodyne::packet::DATA_PACKET_LEN)
            .unwrap_or_else(|| panic!("fixtures/vlp16_sample.pcap has no data packet"))
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cal) = Calibration::from_yaml_str(text, "<fuzz>") else {
        return;
    };
    assert!(cal.lasers.len() == 16 || cal.lasers.len() == 32);
    // What the writer emits must read back (angles pass through radians, so
    // only the shape is compared exactly).
    let again = Calibration::from_yaml_str(&cal.to_yaml_string(), "<round trip>")
        .unwrap_or_else(|e| panic!("written calibration does not read back: {e}"));
    assert_eq!(again.lasers.len(), cal.lasers.len());
    if cal.lasers.len() == 16 {
        let mut decoder = Decoder::new(DecoderConfig {
            calibration: Some(cal),
            ..DecoderConfig::default()
        });
        let mut out = Vec::new();
        decoder
            .decode(vlp16_packet(), 0, &mut out)
            .unwrap_or_else(|e| {
                panic!("a valid 16-laser calibration failed on a VLP-16 packet: {e}")
            });
        assert!(out.len() <= 384);
        for p in &out {
            assert!(
                p.azimuth_deg >= 0.0 && p.azimuth_deg < 360.0,
                "azimuth {}",
                p.azimuth_deg
            );
        }
    }
});
