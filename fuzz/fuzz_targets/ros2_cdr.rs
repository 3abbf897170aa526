//! The ROS 2 CDR decoders that read outside input (an MCAP recording to
//! replay, a DDS odometry topic): `CompressedImage::decode`, `decode_scan`
//! and `Odometry::from_cdr` on any bytes (the first byte picks which).
//!
//! Besides no panic and no allocation beyond the input's size (sequence
//! lengths are checked against what is left): whatever decodes re-encodes
//! to a message that decodes to the same re-encoding (a fixed point after
//! one round, which holds for NaN payloads too, where `==` would not).
#![no_main]

use libfuzzer_sys::fuzz_target;
use ros2_msgs::nav_msgs::Odometry;
use ros2_msgs::sensor_msgs::CompressedImage;
use ros2_msgs::velodyne_msgs::{decode_scan, VelodynePacket, VelodyneScan};
use ros2_msgs::{CdrDecode, CdrEncode};

fn scan_bytes(message: &[u8]) -> Option<Vec<u8>> {
    let mut packets: Vec<(ros2_msgs::std_msgs::Time, [u8; 1206])> = Vec::new();
    let header = decode_scan(message, |stamp, data| packets.push((stamp, *data))).ok()?;
    let refs: Vec<VelodynePacket<'_>> = packets
        .iter()
        .map(|(stamp, data)| VelodynePacket {
            stamp: *stamp,
            data,
        })
        .collect();
    Some(
        VelodyneScan {
            header,
            packets: &refs,
        }
        .to_cdr(),
    )
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, message)) = data.split_first() else {
        return;
    };
    match selector % 3 {
        0 => {
            if let Ok(image) = CompressedImage::decode(message) {
                let once = image.to_cdr();
                let again = CompressedImage::decode(&once).expect("own encoding decodes");
                assert_eq!(again.to_cdr(), once);
                assert!(image.data.len() <= message.len());
            }
        }
        1 => {
            if let Some(once) = scan_bytes(message) {
                let again = scan_bytes(&once).expect("own encoding decodes");
                assert_eq!(again, once);
            }
        }
        _ => {
            if let Ok(odometry) = Odometry::from_cdr(message) {
                let once = odometry.to_cdr();
                let again = Odometry::from_cdr(&once).expect("own encoding decodes");
                assert_eq!(again.to_cdr(), once);
            }
        }
    }
});
