//! The 512-byte position packet (UDP port 8308): the device timestamp, the
//! PPS lock status and an echo of the last NMEA sentence from the GPS.
//!
//! Layout (Velodyne VLP-16 / VLP-32C / VLS-128 manuals, "Position Packet"):
//!
//! | offset | bytes | field |
//! | --- | --- | --- |
//! | 0x00 | 187 | unused (HDL-32E: gyro, temperature, accelerometer at 14..38) |
//! | 0xBB | 11 | temperatures and ADC calibration status (later firmware) |
//! | 0xC6 | 4 | µs past the top of the hour, little endian |
//! | 0xCA | 1 | PPS status: 0 absent, 1 synchronizing, 2 locked, 3 error |
//! | 0xCB | 3 | thermal status, last shutdown and power-up temperatures |
//! | 0xCE | ≤ 128 (HDL-32E: to the end) | NMEA sentence, CR LF, then zeros |
//!
//! HDL-32E firmware of the 2012 era writes the same timestamp and sentence
//! offsets and leaves the PPS byte zero.

pub mod nmea;

use thiserror::Error;

pub use nmea::{Date, Gga, Nmea, NmeaError, Rmc, RmcStatus, UtcTime};

/// UDP payload size of a position packet.
pub const POSITION_PACKET_LEN: usize = 512;
/// Default UDP port of position packets.
pub const POSITION_PORT: u16 = 8308;
/// Offset of the top-board temperature byte (°C).
pub const TOP_BOARD_TEMP_OFFSET: usize = 0xBB;
/// Offset of the bottom-board temperature byte (°C).
pub const BOTTOM_BOARD_TEMP_OFFSET: usize = 0xBC;
/// Offset of the 4-byte little-endian timestamp (µs past the top of the hour).
pub const TIMESTAMP_OFFSET: usize = 0xC6;
/// Offset of the PPS status byte.
pub const PPS_STATUS_OFFSET: usize = 0xCA;
/// Offset of the thermal status byte (0 ok, 1 thermal shutdown).
pub const THERMAL_STATUS_OFFSET: usize = 0xCB;
/// Offset of the NMEA sentence.
pub const NMEA_OFFSET: usize = 0xCE;

/// µs in one hour: the Velodyne timestamp stays below this.
const HOUR_US: u32 = 3_600_000_000;

/// Lock state of the sensor's PPS input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum PpsStatus {
    /// No PPS detected: the device clock is free running.
    Absent = 0,
    /// PPS seen, the device clock is being steered onto it.
    Synchronizing = 1,
    /// Device clock locked to PPS.
    Locked = 2,
    /// PPS present but faulty.
    Error = 3,
}

/// Thermal and temperature bytes of later firmware (zero on older units).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Thermal {
    /// Top board temperature, °C.
    pub top_board_c: u8,
    /// Bottom board temperature, °C.
    pub bottom_board_c: u8,
    /// The unit is in thermal shutdown.
    pub shutdown: bool,
}

/// A decoded position packet.
#[derive(Clone, Debug, PartialEq)]
pub struct PositionPacket {
    /// Device timestamp when the packet was assembled: µs past the top of the hour.
    pub toh_us: u32,
    /// PPS lock status.
    pub pps: PpsStatus,
    /// Temperatures and thermal status.
    pub thermal: Thermal,
    /// The NMEA sentence without CR LF, if the GPS sent one.
    pub nmea_raw: Option<String>,
    /// The parsed sentence (present exactly when `nmea_raw` is).
    pub nmea: Option<Nmea>,
}

/// Why a position packet was rejected.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum PositionError {
    /// Payload size is not 512 bytes.
    #[error("position packet is {got} bytes, expected {POSITION_PACKET_LEN}")]
    Length {
        /// Payload size received.
        got: usize,
    },
    /// Timestamp not below one hour.
    #[error("position packet timestamp {toh_us} µs is not below one hour")]
    Timestamp {
        /// The value read at offset 0xC6.
        toh_us: u32,
    },
    /// PPS status byte outside 0..=3.
    #[error("position packet PPS status byte 0x{value:02X} at offset 0xCA is not 0..=3")]
    PpsStatus {
        /// The byte read.
        value: u8,
    },
    /// Bytes at the NMEA offset without a CR LF terminator in the field.
    #[error("position packet NMEA sentence at offset 0xCE is not terminated by CR LF")]
    NmeaUnterminated,
    /// The sentence is there but invalid.
    #[error("position packet NMEA sentence {sentence:?}: {source}")]
    Nmea {
        /// The sentence text (lossy for non-ASCII bytes).
        sentence: String,
        /// What is wrong with it.
        #[source]
        source: NmeaError,
    },
}

impl PositionPacket {
    /// Decodes a 512-byte position packet payload.
    pub fn parse(payload: &[u8]) -> Result<Self, PositionError> {
        if payload.len() != POSITION_PACKET_LEN {
            return Err(PositionError::Length { got: payload.len() });
        }
        let mut stamp = [0u8; 4];
        stamp.copy_from_slice(&payload[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4]);
        let toh_us = u32::from_le_bytes(stamp);
        if toh_us >= HOUR_US {
            return Err(PositionError::Timestamp { toh_us });
        }
        let pps = match payload[PPS_STATUS_OFFSET] {
            0 => PpsStatus::Absent,
            1 => PpsStatus::Synchronizing,
            2 => PpsStatus::Locked,
            3 => PpsStatus::Error,
            value => return Err(PositionError::PpsStatus { value }),
        };
        let thermal = Thermal {
            top_board_c: payload[TOP_BOARD_TEMP_OFFSET],
            bottom_board_c: payload[BOTTOM_BOARD_TEMP_OFFSET],
            shutdown: payload[THERMAL_STATUS_OFFSET] == 1,
        };
        let (nmea_raw, nmea) = match sentence_bytes(&payload[NMEA_OFFSET..])? {
            None => (None, None),
            Some(bytes) => {
                let text = String::from_utf8_lossy(bytes).into_owned();
                let parsed = nmea::parse_sentence(&text).map_err(|source| PositionError::Nmea {
                    sentence: text.clone(),
                    source,
                })?;
                (Some(text), Some(parsed))
            }
        };
        Ok(Self {
            toh_us,
            pps,
            thermal,
            nmea_raw,
            nmea,
        })
    }

    /// UTC Unix seconds of the top of the hour that `toh_us` counts from,
    /// reconstructed from the RMC date and time. `None` without an RMC
    /// sentence carrying both.
    ///
    /// The sentence was received up to a second before the packet was
    /// assembled, so near the full hour the two may lie in different hours;
    /// the hour whose minute:second is closest to the packet's wins.
    pub fn utc_top_of_hour_unix_s(&self) -> Option<i64> {
        let Some(Nmea::Rmc(rmc)) = &self.nmea else {
            return None;
        };
        let top = rmc.utc_top_of_hour_unix_s()?;
        let rmc_past_hour_s = rmc.time?.seconds_past_hour();
        let packet_past_hour_s = f64::from(self.toh_us) * 1e-6;
        let difference = packet_past_hour_s - rmc_past_hour_s;
        Some(if difference < -1800.0 {
            top + 3600
        } else if difference > 1800.0 {
            top - 3600
        } else {
            top
        })
    }

    /// UTC Unix time of this packet's own timestamp, ns, when the sensor is
    /// disciplined by the GPS whose RMC sentence it echoes.
    pub fn utc_unix_ns(&self) -> Option<i64> {
        let top = self.utc_top_of_hour_unix_s()?;
        Some(top * 1_000_000_000 + i64::from(self.toh_us) * 1000)
    }
}

/// The longest NMEA sentence (with CR LF) a VLP-16 position packet holds
/// at [`NMEA_OFFSET`]: the rest of the packet up to the 178 reserved bytes
/// is 128 bytes (NMEA itself caps sentences at 82).
pub const NMEA_FIELD_LEN: usize = 128;

/// Builds a position packet as a VLP-16 sends it: `toh_us` at 0xC6, the
/// PPS byte, `thermal`, and `sentence` (without CR LF, which is added) at
/// 0xCE. For simulators and tests that talk to the real receive path;
/// `None` when `toh_us` is not below an hour or the sentence does not fit.
pub fn encode(
    toh_us: u32,
    pps: PpsStatus,
    thermal: Thermal,
    sentence: Option<&str>,
) -> Option<[u8; POSITION_PACKET_LEN]> {
    if toh_us >= HOUR_US {
        return None;
    }
    let mut p = [0u8; POSITION_PACKET_LEN];
    p[TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4].copy_from_slice(&toh_us.to_le_bytes());
    p[PPS_STATUS_OFFSET] = pps as u8;
    p[TOP_BOARD_TEMP_OFFSET] = thermal.top_board_c;
    p[BOTTOM_BOARD_TEMP_OFFSET] = thermal.bottom_board_c;
    p[THERMAL_STATUS_OFFSET] = u8::from(thermal.shutdown);
    if let Some(text) = sentence {
        let bytes = text.as_bytes();
        if bytes.len() + 2 > NMEA_FIELD_LEN {
            return None;
        }
        p[NMEA_OFFSET..NMEA_OFFSET + bytes.len()].copy_from_slice(bytes);
        p[NMEA_OFFSET + bytes.len()..NMEA_OFFSET + bytes.len() + 2].copy_from_slice(b"\r\n");
    }
    Some(p)
}

/// The sentence bytes at the NMEA offset: `None` when the field is all zero,
/// else everything before the first CR LF.
fn sentence_bytes(field: &[u8]) -> Result<Option<&[u8]>, PositionError> {
    if field.first().is_none_or(|b| *b == 0) {
        return Ok(None);
    }
    let end = field
        .windows(2)
        .position(|pair| pair == b"\r\n")
        .ok_or(PositionError::NmeaUnterminated)?;
    Ok(Some(&field[..end]))
}
