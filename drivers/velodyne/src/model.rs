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
            _ => Err(UnknownModel { given: s.to_string() }),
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
