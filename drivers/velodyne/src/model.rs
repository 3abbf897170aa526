//! Sensor models, return modes and each model's firing timing.

use std::fmt;
use std::str::FromStr;

/// A Velodyne sensor model whose data packets this driver decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Model {
    /// VLP-16 (Puck), 16 lasers, ±15°.
    Vlp16,
    /// Puck LITE: VLP-16 layout and timing; reports the VLP-16's product id,
    /// so it is only chosen by configuration.
    PuckLite,
    /// Puck Hi-Res: 16 lasers, ±10°.
    PuckHiRes,
    /// VLP-32C (Ultra Puck), 32 lasers fired in pairs.
    Vlp32c,
    /// HDL-32E, 32 lasers fired one at a time.
    Hdl32e,
}

impl Model {
    /// All models, in the order they are listed to users.
    pub const ALL: [Model; 5] = [
        Model::Vlp16,
        Model::PuckLite,
        Model::PuckHiRes,
        Model::Vlp32c,
        Model::Hdl32e,
    ];

    /// The model a data packet's product-id byte (offset 1205) names.
    /// The Puck LITE shares the VLP-16's id and is never returned.
    pub fn from_product_id(id: u8) -> Option<Model> {
        match id {
            0x21 => Some(Model::Hdl32e),
            0x22 => Some(Model::Vlp16),
            0x24 => Some(Model::PuckHiRes),
            0x28 => Some(Model::Vlp32c),
            _ => None,
        }
    }

    /// The product-id byte this model writes into its data packets.
    pub fn product_id(self) -> u8 {
        match self {
            Model::Hdl32e => 0x21,
            Model::Vlp16 | Model::PuckLite => 0x22,
            Model::PuckHiRes => 0x24,
            Model::Vlp32c => 0x28,
        }
    }

    /// Number of lasers.
    pub fn lasers(self) -> usize {
        match self {
            Model::Vlp16 | Model::PuckLite | Model::PuckHiRes => 16,
            Model::Vlp32c | Model::Hdl32e => 32,
        }
    }

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Model::Vlp16 => "VLP-16",
            Model::PuckLite => "Puck-LITE",
            Model::PuckHiRes => "Puck-Hi-Res",
            Model::Vlp32c => "VLP-32C",
            Model::Hdl32e => "HDL-32E",
        }
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error of parsing a model name.
#[derive(Debug, thiserror::Error)]
#[error("unknown LiDAR model {given:?}; expected one of VLP-16, Puck-LITE, Puck-Hi-Res, VLP-32C, HDL-32E")]
pub struct UnknownModel {
    /// What was given.
    pub given: String,
}

impl FromStr for Model {
    type Err = UnknownModel;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let norm: String = s
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        match norm.as_str() {
            "vlp16" | "puck" => Ok(Model::Vlp16),
            "pucklite" | "vlp16lite" => Ok(Model::PuckLite),
            "puckhires" | "vlp16hires" => Ok(Model::PuckHiRes),
            "vlp32c" | "ultrapuck" => Ok(Model::Vlp32c),
            "hdl32e" | "hdl32" => Ok(Model::Hdl32e),
            _ => Err(UnknownModel {
                given: s.to_string(),
            }),
        }
    }
}

/// The return mode byte (offset 1204) of a data packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ReturnMode {
    /// 0x37: each block is the strongest return.
    Strongest,
    /// 0x38: each block is the last return.
    Last,
    /// 0x39: blocks come in pairs (last, then strongest) of one firing.
    Dual,
}

impl ReturnMode {
    /// The mode a return-mode byte names.
    pub fn from_byte(b: u8) -> Option<ReturnMode> {
        match b {
            0x37 => Some(ReturnMode::Strongest),
            0x38 => Some(ReturnMode::Last),
            0x39 => Some(ReturnMode::Dual),
            _ => None,
        }
    }

    /// The byte written into packets.
    pub fn byte(self) -> u8 {
        match self {
            ReturnMode::Strongest => 0x37,
            ReturnMode::Last => 0x38,
            ReturnMode::Dual => 0x39,
        }
    }
}

/// Firing timing of a model, from the timing tables of the Velodyne manuals.
///
/// A block's firings sit on a grid of equal time slots; each channel of the
/// block fires in one slot. The VLP-16 packs two firing sequences of 16
/// lasers into a block (24 slots of 2.304 µs each: 16 firings and 8 idle);
/// the VLP-32C fires its lasers in pairs; the HDL-32E fires one laser per
/// 1.152 µs slot, 40 slots (32 firings and recharge) per block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timing {
    /// Length of one slot, nanoseconds.
    pub slot_ns: u32,
    /// Slots per block.
    pub slots_per_block: u32,
    /// Slot of each of the 32 channels of a block.
    pub channel_slot: [u8; 32],
}

impl Timing {
    /// Duration of one block, nanoseconds.
    pub fn block_ns(&self) -> u32 {
        self.slot_ns * self.slots_per_block
    }

    /// Device-time interval between two data packets in `mode`, nanoseconds.
    pub fn packet_interval_ns(&self, mode: ReturnMode) -> u32 {
        let blocks = match mode {
            ReturnMode::Dual => 6,
            ReturnMode::Strongest | ReturnMode::Last => 12,
        };
        self.block_ns() * blocks
    }

    /// Firing offset of `channel` in `block` from the packet timestamp, ns.
    /// In dual mode the two blocks of a pair are the same firings.
    pub fn firing_offset_ns(&self, mode: ReturnMode, block: usize, channel: usize) -> u32 {
        let sequence = match mode {
            ReturnMode::Dual => block / 2,
            ReturnMode::Strongest | ReturnMode::Last => block,
        };
        sequence as u32 * self.block_ns()
            + u32::from(self.channel_slot[channel & 31]) * self.slot_ns
    }
}

const fn slots_identity() -> [u8; 32] {
    let mut s = [0u8; 32];
    let mut i = 0;
    while i < 32 {
        s[i] = i as u8;
        i += 1;
    }
    s
}

const fn slots_vlp16() -> [u8; 32] {
    let mut s = [0u8; 32];
    let mut i = 0;
    while i < 32 {
        s[i] = if i < 16 { i as u8 } else { (24 + i - 16) as u8 };
        i += 1;
    }
    s
}

const fn slots_pairs() -> [u8; 32] {
    let mut s = [0u8; 32];
    let mut i = 0;
    while i < 32 {
        s[i] = (i / 2) as u8;
        i += 1;
    }
    s
}

impl Model {
    /// The model's firing timing.
    pub fn timing(self) -> Timing {
        match self {
            Model::Vlp16 | Model::PuckLite | Model::PuckHiRes => Timing {
                slot_ns: 2304,
                slots_per_block: 48,
                channel_slot: slots_vlp16(),
            },
            Model::Vlp32c => Timing {
                slot_ns: 2304,
                slots_per_block: 24,
                channel_slot: slots_pairs(),
            },
            Model::Hdl32e => Timing {
                slot_ns: 1152,
                slots_per_block: 40,
                channel_slot: slots_identity(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_tables_match_the_manuals() {
        let vlp = Model::Vlp16.timing();
        assert_eq!(vlp.block_ns(), 110_592);
        assert_eq!(vlp.packet_interval_ns(ReturnMode::Strongest), 1_327_104);
        assert_eq!(vlp.firing_offset_ns(ReturnMode::Strongest, 0, 1), 2304);
        assert_eq!(vlp.firing_offset_ns(ReturnMode::Strongest, 0, 16), 55_296);
        assert_eq!(vlp.firing_offset_ns(ReturnMode::Strongest, 1, 0), 110_592);
        assert_eq!(vlp.firing_offset_ns(ReturnMode::Dual, 1, 0), 0);
        assert_eq!(
            vlp.firing_offset_ns(ReturnMode::Dual, 2, 15),
            110_592 + 15 * 2304
        );
        let hdl = Model::Hdl32e.timing();
        assert_eq!(hdl.block_ns(), 46_080);
        assert_eq!(hdl.packet_interval_ns(ReturnMode::Strongest), 552_960);
        assert_eq!(
            hdl.firing_offset_ns(ReturnMode::Strongest, 0, 31),
            31 * 1152
        );
        let v32 = Model::Vlp32c.timing();
        assert_eq!(v32.block_ns(), 55_296);
        assert_eq!(v32.firing_offset_ns(ReturnMode::Strongest, 0, 3), 2304);
        assert_eq!(
            v32.firing_offset_ns(ReturnMode::Dual, 3, 31),
            55_296 + 15 * 2304
        );
    }

    #[test]
    fn names_parse_back() {
        for m in Model::ALL {
            assert_eq!(m.name().parse::<Model>().unwrap(), m);
            if m != Model::PuckLite {
                assert_eq!(Model::from_product_id(m.product_id()), Some(m));
            }
        }
        assert!("HDL-64E".parse::<Model>().is_err());
    }
}
