//! Models and return modes with no capture here, checked on packets built
//! from the byte layout of the Velodyne manuals: 12 blocks of (0xFFEE flag,
//! azimuth u16 LE in 0.01°, 32 × (distance u16 LE, reflectivity u8)), then
//! the timestamp u32 LE, the return-mode byte and the product-id byte.

use proptest::prelude::*;
use velodyne::calibration::Calibration;
use velodyne::{DecodeError, Decoder, DecoderConfig, Model, Point, ReturnMode, ReturnType};

struct Packet {
    bytes: Vec<u8>,
}

impl Packet {
    fn new(model: Model, mode: ReturnMode, toh_us: u32, azimuths: [u16; 12]) -> Packet {
        let mut bytes = vec![0u8; 1206];
        for (b, az) in azimuths.iter().enumerate() {
            bytes[b * 100] = 0xFF;
            bytes[b * 100 + 1] = 0xEE;
            bytes[b * 100 + 2..b * 100 + 4].copy_from_slice(&az.to_le_bytes());
        }
        bytes[1200..1204].copy_from_slice(&toh_us.to_le_bytes());
        bytes[1204] = mode.byte();
        bytes[1205] = model.product_id();
        Packet { bytes }
    }

    fn set(&mut self, block: usize, ch: usize, raw_distance: u16, reflectivity: u8) {
        let o = block * 100 + 4 + ch * 3;
        self.bytes[o..o + 2].copy_from_slice(&raw_distance.to_le_bytes());
        self.bytes[o + 2] = reflectivity;
    }
}

/// Block azimuths of a sensor at a constant rate: `step` hundredths per block.
fn azimuths(start: u16, step: u16) -> [u16; 12] {
    let mut a = [0u16; 12];
    for (i, v) in a.iter_mut().enumerate() {
        *v = ((u32::from(start) + i as u32 * u32::from(step)) % 36000) as u16;
    }
    a
}

/// The manual's geometry, computed independently in f64 from the model's
/// calibration and the firing's azimuth in degrees.
fn expected_xyz(cal: &Calibration, laser: usize, distance: f64, azimuth_deg: f64) -> [f64; 3] {
    let l = &cal.lasers[laser];
    let el = l.elevation_deg.to_radians();
    let a = (azimuth_deg + l.azimuth_offset_deg).to_radians();
    let xy = distance * el.cos();
    [
        xy * a.cos(),
        -xy * a.sin(),
        distance * el.sin() + l.vertical_offset_m,
    ]
}

fn decode(p: &Packet, config: DecoderConfig) -> Result<Vec<Point>, DecodeError> {
    let mut out = Vec::new();
    Decoder::new(config).decode(&p.bytes, 1_000_000, &mut out)?;
    Ok(out)
}

fn close(a: [f32; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (*x as f64 - y).abs() <= tol)
}

#[test]
fn every_model_decodes_its_geometry_and_timing() {
    for model in [Model::Vlp16, Model::PuckHiRes, Model::Vlp32c, Model::Hdl32e] {
        let cal = Calibration::default_for(model);
        let timing = model.timing();
        let step: u16 = match model {
            Model::Hdl32e => 17, // 46.08 µs per block at 600 rpm: ~0.166°
            Model::Vlp32c => 20,
            _ => 40,
        };
        let mut p = Packet::new(
            model,
            ReturnMode::Strongest,
            123_456_789,
            azimuths(35_900, step),
        );
        for b in 0..12 {
            for ch in 0..32 {
                p.set(b, ch, 5000 + (b * 32 + ch) as u16, (b * 7 + ch) as u8);
            }
        }
        let pts = decode(&p, DecoderConfig::default()).unwrap();
        assert_eq!(pts.len(), 384, "{model}: every channel has a return");
        let rings = cal.rings();
        for (i, pt) in pts.iter().enumerate() {
            let (b, ch) = (i / 32, i % 32);
            let laser = ch % model.lasers();
            let distance = (5000 + i) as f64 * cal.distance_resolution_m;
            // Firing azimuth: block azimuth plus the sweep since the block
            // started, rounded to the encoder's hundredths of a degree.
            let t = f64::from(timing.firing_offset_ns(ReturnMode::Strongest, 0, ch));
            let sweep = (f64::from(step) * t / f64::from(timing.block_ns())).round();
            let az = (35_900.0 + f64::from(step) * b as f64 + sweep) / 100.0;
            let want = expected_xyz(&cal, laser, distance, az);
            assert!(
                close([pt.x, pt.y, pt.z], want, 0.0005),
                "{model} block {b} ch {ch}: {:?} vs {want:?}",
                (pt.x, pt.y, pt.z)
            );
            assert_eq!(pt.ring, rings[laser]);
            assert_eq!(pt.laser as usize, laser);
            assert_eq!(pt.intensity, (b * 7 + ch) as u8);
            assert_eq!(pt.return_type, ReturnType::Strongest as u8);
            let firing = u64::from(timing.firing_offset_ns(ReturnMode::Strongest, b, ch));
            assert_eq!(pt.time_ns, 1_000_000 + firing, "{model} block {b} ch {ch}");
            assert!((pt.distance as f64 - distance).abs() < 1e-3);
        }
    }
}

#[test]
fn vlp32c_fires_in_pairs_and_applies_azimuth_offsets() {
    let mut p = Packet::new(Model::Vlp32c, ReturnMode::Strongest, 0, azimuths(1000, 20));
    p.set(0, 0, 2500, 1);
    p.set(0, 1, 2500, 1);
    let pts = decode(&p, DecoderConfig::default()).unwrap();
    assert_eq!(pts.len(), 2);
    assert_eq!(pts[0].time_ns, pts[1].time_ns, "a pair fires together");
    // Laser 0 is offset by +1.4°, laser 1 by −4.2° (VLP-32C manual).
    assert!(
        (pts[0].azimuth_deg - 11.4).abs() < 1e-3,
        "{}",
        pts[0].azimuth_deg
    );
    assert!(
        (pts[1].azimuth_deg - 5.8).abs() < 1e-3,
        "{}",
        pts[1].azimuth_deg
    );
    assert!((pts[0].distance - 10.0).abs() < 1e-5, "4 mm resolution");
}

#[test]
fn dual_return_reports_last_strongest_and_both() {
    // Dual mode: blocks 2k (last) and 2k+1 (strongest) are one firing and
    // share an azimuth.
    let az = [100, 100, 140, 140, 180, 180, 220, 220, 260, 260, 300, 300];
    let mut p = Packet::new(Model::Vlp16, ReturnMode::Dual, 0, az);
    p.set(0, 0, 3000, 10); // last
    p.set(1, 0, 2000, 90); // strongest, nearer
    p.set(0, 1, 4000, 50); // one return: same in both blocks
    p.set(1, 1, 4000, 50);
    p.set(2, 16, 4500, 20); // second sequence of the second firing pair
    p.set(3, 16, 4500, 20);
    let pts = decode(&p, DecoderConfig::default()).unwrap();
    let kinds: Vec<(u8, u8)> = pts.iter().map(|p| (p.laser, p.return_type)).collect();
    assert_eq!(kinds, vec![(0, 2), (1, 3), (0, 1), (0, 3)]);
    // Both blocks of a pair have the firing times of block 0.
    assert_eq!(pts[0].time_ns, pts[2].time_ns);
    let second_pair = &pts[3];
    let timing = Model::Vlp16.timing();
    assert_eq!(
        second_pair.time_ns,
        1_000_000 + u64::from(timing.firing_offset_ns(ReturnMode::Dual, 2, 16))
    );
    assert_eq!(
        u64::from(timing.firing_offset_ns(ReturnMode::Dual, 2, 16)),
        110_592 + 55_296
    );
}

#[test]
fn last_return_mode_marks_points_last() {
    let mut p = Packet::new(Model::Hdl32e, ReturnMode::Last, 0, azimuths(0, 17));
    p.set(5, 3, 1234, 1);
    let pts = decode(&p, DecoderConfig::default()).unwrap();
    assert_eq!(pts.len(), 1);
    assert_eq!(pts[0].return_type, ReturnType::Last as u8);
}

#[test]
fn range_limits_drop_points() {
    let mut p = Packet::new(Model::Vlp32c, ReturnMode::Strongest, 0, azimuths(0, 20));
    p.set(0, 0, 20, 1); // 0.08 m: below 0.1 m
    p.set(0, 1, 60_000, 1); // 240 m: beyond 200 m
    p.set(0, 2, 1000, 1); // 4 m: kept
    let pts = decode(&p, DecoderConfig::default()).unwrap();
    assert_eq!(pts.len(), 1);
    let narrow = DecoderConfig {
        min_range_m: 5.0,
        ..DecoderConfig::default()
    };
    assert!(decode(&p, narrow).unwrap().is_empty());
}

#[test]
fn configured_model_overrides_the_product_id() {
    let mut p = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(0, 40));
    p.bytes[1205] = 0x99;
    p.set(0, 0, 1000, 1);
    let err = decode(&p, DecoderConfig::default()).unwrap_err();
    assert_eq!(err, DecodeError::UnknownProduct { id: 0x99 });
    assert!(err.to_string().contains("lidar.model"));
    let forced = DecoderConfig {
        model: Some(Model::PuckLite),
        ..DecoderConfig::default()
    };
    assert_eq!(decode(&p, forced).unwrap().len(), 1);
}

#[test]
fn malformed_packets_are_typed_errors() {
    let good = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(0, 40));
    let mut d = Decoder::new(DecoderConfig::default());
    let mut out = Vec::new();
    assert_eq!(
        d.decode(&good.bytes[..1205], 0, &mut out),
        Err(DecodeError::Length { len: 1205 })
    );
    let mut bad_flag = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(0, 40));
    bad_flag.bytes[500] = 0x00;
    assert_eq!(
        d.decode(&bad_flag.bytes, 0, &mut out),
        Err(DecodeError::BlockFlag {
            block: 5,
            flag: 0x00EE
        })
    );
    let mut bad_az = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(0, 40));
    bad_az.bytes[302..304].copy_from_slice(&36000u16.to_le_bytes());
    assert_eq!(
        d.decode(&bad_az.bytes, 0, &mut out),
        Err(DecodeError::Azimuth {
            block: 3,
            azimuth: 36000
        })
    );
    let mut bad_mode = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(0, 40));
    bad_mode.bytes[1204] = 0x40;
    assert_eq!(
        d.decode(&bad_mode.bytes, 0, &mut out),
        Err(DecodeError::ReturnMode { byte: 0x40 })
    );
    assert!(out.is_empty(), "failed packets append nothing");
    // A 16-laser calibration cannot decode a 32-laser packet.
    let mut d16 = Decoder::new(DecoderConfig {
        calibration: Some(Calibration::default_for(Model::Vlp16)),
        ..DecoderConfig::default()
    });
    let hdl = Packet::new(Model::Hdl32e, ReturnMode::Strongest, 0, azimuths(0, 17));
    assert!(matches!(
        d16.decode(&hdl.bytes, 0, &mut out),
        Err(DecodeError::CalibrationMismatch { .. })
    ));
}

#[test]
fn azimuth_wraps_past_360() {
    let mut p = Packet::new(Model::Vlp16, ReturnMode::Strongest, 0, azimuths(35_990, 40));
    p.set(0, 31, 5000, 1);
    let pts = decode(&p, DecoderConfig::default()).unwrap();
    assert!(pts[0].azimuth_deg < 1.0, "{}", pts[0].azimuth_deg);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_decode_or_fail_without_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1300)) {
        let mut d = Decoder::new(DecoderConfig::default());
        let mut out = Vec::new();
        let _ = d.decode(&bytes, 0, &mut out);
    }

    #[test]
    fn any_1206_byte_packet_with_valid_header_decodes(
        body in proptest::collection::vec(any::<u8>(), 1206),
        model in prop_oneof![Just(Model::Vlp16), Just(Model::PuckHiRes), Just(Model::Vlp32c), Just(Model::Hdl32e)],
        mode in prop_oneof![Just(ReturnMode::Strongest), Just(ReturnMode::Last), Just(ReturnMode::Dual)],
    ) {
        let mut bytes = body;
        for b in 0..12 {
            bytes[b * 100] = 0xFF;
            bytes[b * 100 + 1] = 0xEE;
            let az = u16::from_le_bytes([bytes[b * 100 + 2], bytes[b * 100 + 3]]) % 36000;
            bytes[b * 100 + 2..b * 100 + 4].copy_from_slice(&az.to_le_bytes());
        }
        bytes[1204] = mode.byte();
        bytes[1205] = model.product_id();
        let mut d = Decoder::new(DecoderConfig::default());
        let mut out = Vec::new();
        let info = d.decode(&bytes, 0, &mut out);
        prop_assert!(info.is_ok());
        prop_assert!(out.len() <= 384);
        for p in &out {
            prop_assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
            prop_assert!(p.azimuth_deg >= 0.0 && p.azimuth_deg < 360.0);
        }
    }
}
