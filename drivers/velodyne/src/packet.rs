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
    /// The product-id byte as sent (offset 1205). It may name another model
    /// than [`model`](Self::model), or none, when the model is configured.
    pub product_id: u8,
}

impl PacketInfo {
    /// The model the packet's product id names, when that is a known model
    /// other than the one it was decoded as: a sensor that is not what the
    /// configuration pins. `None` for an id that names no known model (a
    /// unit with a blank or unlisted id is read by pinning its model, which
    /// is no contradiction) and for an id shared by the decoded model (the
    /// Puck LITE sends the VLP-16's).
    pub fn product_mismatch(&self) -> Option<Model> {
        // Ids, not models, are compared: models sharing an id agree.
        if self.product_id == self.model.product_id() {
            return None;
        }
        Model::from_product_id(self.product_id)
    }
}
