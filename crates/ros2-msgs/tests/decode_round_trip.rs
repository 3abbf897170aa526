//! The decoders a replay needs (raw packets, compressed images) read back
//! what the encoders wrote, and fail with an error, never a panic, on every
//! truncation. (The encoders themselves are checked against rosbags.)

use ros2_msgs::sensor_msgs::CompressedImage;
use ros2_msgs::std_msgs::{Header, Time};
use ros2_msgs::velodyne_msgs::{decode_scan, VelodynePacket, VelodyneScan, VELODYNE_PACKET_SIZE};
use ros2_msgs::CdrEncode;

#[test]
fn a_velodyne_scan_decodes_to_its_packets_and_stamps() {
    let datas: Vec<[u8; VELODYNE_PACKET_SIZE]> = (0..3u8)
        .map(|k| [k.wrapping_mul(31); VELODYNE_PACKET_SIZE])
        .collect();
    let packets: Vec<VelodynePacket<'_>> = datas
        .iter()
        .enumerate()
        .map(|(i, d)| VelodynePacket {
            stamp: Time::from_nanos(1_000_000_000 + i as u64 * 1_327_000),
            data: d,
        })
        .collect();
    let cdr = VelodyneScan {
        header: Header::new(1_000_000_000, "lidar"),
        packets: &packets,
    }
    .to_cdr();
    let mut got = Vec::new();
    let header = decode_scan(&cdr, |t, d| got.push((t.as_nanos(), d[0]))).expect("decodes");
    assert_eq!(header.frame_id, "lidar");
    assert_eq!(
        got,
        vec![(1_000_000_000, 0), (1_001_327_000, 31), (1_002_654_000, 62)]
    );
    for cut in 0..cdr.len() {
        assert!(decode_scan(&cdr[..cut], |_, _| {}).is_err(), "cut at {cut}");
    }
}

#[test]
fn a_compressed_image_decodes_borrowing_its_bytes() {
    let jpeg = [0xFFu8, 0xD8, 1, 2, 3, 0xFF, 0xD9];
    let cdr = CompressedImage {
        header: Header::new(5_000_000_123, "front"),
        format: "jpeg".into(),
        data: &jpeg,
    }
    .to_cdr();
    let img = CompressedImage::decode(&cdr).expect("decodes");
    assert_eq!(img.header.stamp.as_nanos(), 5_000_000_123);
    assert_eq!(img.header.frame_id, "front");
    assert_eq!(img.format, "jpeg");
    assert_eq!(img.data, &jpeg);
    for cut in 0..cdr.len() {
        assert!(
            CompressedImage::decode(&cdr[..cut]).is_err(),
            "cut at {cut}"
        );
    }
}
