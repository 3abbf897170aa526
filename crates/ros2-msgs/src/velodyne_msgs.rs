//! velodyne_msgs: VelodynePacket and VelodyneScan (raw packets).

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::DecodeError;
use crate::message::{ros_message, CdrDecode, CdrEncode};
use crate::schema;
use crate::std_msgs::{Header, Time};

/// Bytes of one VLP-16/HDL-32 data packet (`uint8[1206]`).
pub const VELODYNE_PACKET_SIZE: usize = 1206;

/// velodyne_msgs/msg/VelodynePacket, borrowing the packet bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VelodynePacket<'a> {
    /// Arrival time of the packet.
    pub stamp: Time,
    /// The packet (a fixed array: no length in CDR).
    pub data: &'a [u8; VELODYNE_PACKET_SIZE],
}

ros_message!(
    VelodynePacket<'a>,
    "velodyne_msgs",
    "VelodynePacket",
    schema::VELODYNE_PACKET
);

impl CdrEncode for VelodynePacket<'_> {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        self.stamp.write_cdr(w);
        w.byte_array(self.data);
    }
}

/// velodyne_msgs/msg/VelodyneScan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VelodyneScan<'a> {
    /// Header.
    pub header: Header,
    /// The packets of one revolution.
    pub packets: &'a [VelodynePacket<'a>],
}

ros_message!(
    VelodyneScan<'a>,
    "velodyne_msgs",
    "VelodyneScan",
    schema::VELODYNE_SCAN
);

impl CdrEncode for VelodyneScan<'_> {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.reserve(self.packets.len() * (VELODYNE_PACKET_SIZE + 12));
        self.header.write_cdr(w);
        w.seq_len(self.packets.len());
        for p in self.packets {
            p.write_cdr(w);
        }
    }
}
/// Decodes a `VelodyneScan` message, calling `packet` with each packet's
/// stamp and bytes in order (borrowed from the message); returns the header.
pub fn decode_scan(
    message: &[u8],
    mut packet: impl FnMut(Time, &[u8; VELODYNE_PACKET_SIZE]),
) -> Result<Header, DecodeError> {
    let mut r = CdrReader::new(message)?;
    let header = Header::read_cdr(&mut r)?;
    let n = r.seq_len(8 + VELODYNE_PACKET_SIZE)?;
    for _ in 0..n {
        let stamp = Time::read_cdr(&mut r)?;
        let bytes = r.fixed_bytes(VELODYNE_PACKET_SIZE)?;
        let data: &[u8; VELODYNE_PACKET_SIZE] =
            bytes.try_into().map_err(|_| DecodeError::Truncated {
                offset: r.position(),
                needed: VELODYNE_PACKET_SIZE,
                available: bytes.len(),
            })?;
        packet(stamp, data);
    }
    Ok(header)
}
