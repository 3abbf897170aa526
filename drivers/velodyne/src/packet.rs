//! Byte layout of the 1206-byte data packet, shared by every model.

use crate::model::{Model, ReturnMode};

/// UDP payload size of a data packet.
pub const DATA_PACKET_LEN: usize = 1206;
/// Number of data blocks in a packet.
pub const BLOCKS: usize = 12;
/// Bytes per data block: flag (2), azimuth (2), 32 × (distance 2, reflectivity 1).
pub const BLOCK_LEN: usize = 100;
/// Offset of the 4-byte little-endian timestamp (µs past the top of the hour).
pub const TIMESTAMP_OFFSET: usize = 1200;
/// Offset of the return-mode byte.
pub const RETURN_MODE_OFFSET: usize = 1204;
/// Offset of the product-id byte.
pub const PRODUCT_ID_OFFSET: usize = 1205;
/// Flag that opens every block (bytes 0xFF 0xEE on the wire).
pub const BLOCK_FLAG: u16 = 0xEEFF;

/// What a data packet says about itself, besides its points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PacketInfo {
    /// Device timestamp: microseconds past the top of the hour.
    pub toh_us: u32,
    /// The model the packet was decoded as.
    pub model: Model,
    /// Return mode from the packet.
    pub return_mode: ReturnMode,
    /// Azimuth of the first block, hundredths of a degree in `[0, 36000)`.
    pub first_azimuth_cdeg: u16,
    /// Azimuth of the last block, hundredths of a degree in `[0, 36000)`.
    pub last_azimuth_cdeg: u16,
}
