//! Decoding never panics: truncated, mutated and random inputs give a
//! typed error (or, for mutations that keep the layout valid, a value).

mod example_values;

use proptest::prelude::*;
use ros2_msgs::nav_msgs::Odometry;
use ros2_msgs::{CdrDecode, CdrEncode, DecodeError};

#[test]
fn every_truncation_is_a_typed_error() {
    let full = example_values::odometry().to_cdr();
    assert!(Odometry::from_cdr(&full).is_ok());
    for len in 0..full.len() {
        match Odometry::from_cdr(&full[..len]) {
            Err(
                DecodeError::Truncated { .. }
                | DecodeError::LengthTooLarge { .. }
                | DecodeError::MissingNul { .. },
            ) => {}
            other => panic!("prefix of {len} bytes: {other:?}"),
        }
    }
}

#[test]
fn malformed_inputs_are_typed_errors() {
    let full = example_values::odometry().to_cdr();
    let mut big_endian = full.clone();
    big_endian[1] = 0x00;
    assert!(matches!(
        Odometry::from_cdr(&big_endian),
        Err(DecodeError::UnsupportedEncapsulation([0, 0]))
    ));
    // frame_id length field (body offset 8) forged to u32::MAX.
    let mut long = full.clone();
    long[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        Odometry::from_cdr(&long),
        Err(DecodeError::LengthTooLarge { offset: 8, .. })
    ));
    // frame_id "odom" (body 12..17) with its NUL replaced.
    let mut no_nul = full.clone();
    no_nul[4 + 16] = b'x';
    assert!(matches!(
        Odometry::from_cdr(&no_nul),
        Err(DecodeError::MissingNul { offset: 8 })
    ));
    let mut bad_utf8 = full;
    bad_utf8[4 + 12] = 0xFF;
    assert!(matches!(
        Odometry::from_cdr(&bad_utf8),
        Err(DecodeError::InvalidUtf8 { offset: 8 })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..800)) {
        let _ = Odometry::from_cdr(&bytes);
    }

    #[test]
    fn mutated_odometry_never_panics(
        edits in proptest::collection::vec((0usize..724, any::<u8>()), 1..8),
        cut in 0usize..800,
    ) {
        let mut bytes = example_values::odometry().to_cdr();
        for (at, value) in edits {
            if let Some(b) = bytes.get_mut(at) {
                *b = value;
            }
        }
        bytes.truncate(cut);
        let _ = Odometry::from_cdr(&bytes);
    }
}
