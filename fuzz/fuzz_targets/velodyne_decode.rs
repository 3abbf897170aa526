//! Data packets → points: `Decoder::peek` and `Decoder::decode` on any bytes.
//!
//! The first input byte picks the decoder (product id from the packet, or a
//! forced model) and whether the rest is padded to the 1206-byte packet
//! length, so most executions get past the length check into the block loop
//! and its `unsafe` `set_len`, which AddressSanitizer watches.
#![no_main]

use std::sync::{Mutex, OnceLock};

use libfuzzer_sys::fuzz_target;
use velodyne::packet::DATA_PACKET_LEN;
use velodyne::{Decoder, DecoderConfig, Model, Point};

/// One decoder per choice, built once: the trigonometry table costs more
/// than a decode, and decoders are meant to be reused packet after packet.
fn decoders() -> &'static Mutex<Vec<Decoder>> {
    static DECODERS: OnceLock<Mutex<Vec<Decoder>>> = OnceLock::new();
    DECODERS.get_or_init(|| {
        let mut all = vec![Decoder::new(DecoderConfig::default())];
        for model in Model::ALL {
            all.push(Decoder::new(DecoderConfig {
                model: Some(model),
                ..DecoderConfig::default()
            }));
        }
        // A calibration that fits no 32-laser packet: exercises the mismatch error.
        all.push(Decoder::new(DecoderConfig {
            calibration: Some(velodyne::Calibration::default_for(Model::Vlp16)),
            ..DecoderConfig::default()
        }));
        Mutex::new(all)
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let mut packet = rest.to_vec();
    if selector & 0x80 != 0 {
        packet.resize(DATA_PACKET_LEN, 0);
    }
    let mut all = decoders().lock().unwrap_or_else(|e| e.into_inner());
    let n = all.len();
    let decoder = &mut all[usize::from(selector & 0x7F) % n];
    let stamp_ns = u64::from(selector) << 40;

    let peeked = decoder.peek(&packet);
    // Points already in the buffer must survive, and an error appends nothing.
    let mut out = vec![Point::default(); 3];
    let before = out.clone();
    match decoder.decode(&packet, stamp_ns, &mut out) {
        Ok(info) => {
            assert_eq!(
                peeked.as_ref().ok(),
                Some(&info),
                "peek and decode disagree"
            );
            assert_eq!(&out[..3], &before[..]);
            let points = &out[3..];
            assert!(
                points.len() <= 12 * 32,
                "{} points from one packet",
                points.len()
            );
            for p in points {
                assert!(
                    p.azimuth_deg >= 0.0 && p.azimuth_deg < 360.0,
                    "azimuth {}",
                    p.azimuth_deg
                );
                assert!(p.time_ns >= stamp_ns, "point before its packet");
                assert!(p.distance.is_finite());
            }
        }
        Err(e) => {
            // Decode fails exactly where peek fails, or later only because
            // the configured calibration does not fit the packet's model.
            match &peeked {
                Err(p) => assert_eq!(p, &e, "peek and decode report different errors"),
                Ok(_) => assert!(
                    matches!(e, velodyne::DecodeError::CalibrationMismatch { .. }),
                    "peek passed but decode failed: {e}"
                ),
            }
            assert_eq!(out, before, "decode appended points and then failed: {e}");
        }
    }
});
