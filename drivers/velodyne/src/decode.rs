//! Data packet → points: the hot path of the driver.
//!
//! Azimuths are whole hundredths of a degree (the encoder's resolution, and
//! VeloView's), so a firing's sine and cosine come from one table look-up.

use crate::calibration::Calibration;
use crate::model::{Model, ReturnMode, Timing};
use crate::packet::{
    PacketInfo, BLOCKS, BLOCK_LEN, DATA_PACKET_LEN, PRODUCT_ID_OFFSET, RETURN_MODE_OFFSET,
    TIMESTAMP_OFFSET,
};
use crate::point::{Point, ReturnType};

/// How packets are decoded.
#[derive(Clone, Debug)]
pub struct DecoderConfig {
    /// Force a model instead of reading it from each packet's product id.
    /// Every packet is then decoded as this model, whatever its id says;
    /// [`PacketInfo::product_mismatch`] tells when the id names another.
    pub model: Option<Model>,
    /// A per-unit calibration; the model's built-in table when `None`.
    pub calibration: Option<Calibration>,
    /// Points nearer than this are dropped, metres.
    pub min_range_m: f64,
    /// Points farther than this are dropped, metres.
    pub max_range_m: f64,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            model: None,
            calibration: None,
            min_range_m: 0.1,
            max_range_m: 200.0,
        }
    }
}

/// Why a data packet was not decoded. Every variant leaves the decoder
/// ready for the next packet.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The payload is not 1206 bytes long.
    #[error("data packet is {len} bytes, expected {DATA_PACKET_LEN}")]
    Length {
        /// The payload length.
        len: usize,
    },
    /// A block does not start with the 0xFFEE flag.
    #[error("block {block} starts with 0x{flag:04X}, expected 0xFFEE")]
    BlockFlag {
        /// Block index 0..12.
        block: usize,
        /// The two bytes found, big-endian.
        flag: u16,
    },
    /// A block's azimuth is not below 36000.
    #[error("block {block} azimuth {azimuth} is not below 36000 (hundredths of a degree)")]
    Azimuth {
        /// Block index 0..12.
        block: usize,
        /// The raw value.
        azimuth: u16,
    },
    /// The product id names no supported model and none is configured.
    #[error("product id 0x{id:02X} is not a supported model; set lidar.model to decode it")]
    UnknownProduct {
        /// The product-id byte.
        id: u8,
    },
    /// The return-mode byte is not 0x37, 0x38 or 0x39.
    #[error("return mode byte 0x{byte:02X} is not strongest (0x37), last (0x38) or dual (0x39)")]
    ReturnMode {
        /// The byte.
        byte: u8,
    },
    /// The configured calibration does not fit the packet's model.
    #[error(
        "calibration has {calibration} lasers but the packet is from a {model} ({lasers} lasers)"
    )]
    CalibrationMismatch {
        /// The model of the packet.
        model: Model,
        /// Its laser count.
        lasers: usize,
        /// The calibration's laser count.
        calibration: usize,
    },
}

/// Precomputed per-channel constants, all in the units the hot loop wants.
#[derive(Clone, Copy, Default)]
struct Channel {
    cos_el: f32,
    sin_el: f32,
    vert_offset: f32,
    horiz_offset: f32,
    dist_correction: f32,
    /// Azimuth offset in whole hundredths of a degree, in `[0, 36000)`.
    offset_cdeg: u32,
    ring: u8,
    laser: u8,
    slot: u8,
    /// Raw distances kept by the range limits are `raw_lo ..= raw_lo +
    /// raw_span`, found with the decoder's own f32 arithmetic. A channel that
    /// keeps nothing has `raw_lo` above every raw value.
    raw_lo: u32,
    raw_span: u32,
}

struct Tables {
    model: Model,
    timing: Timing,
    resolution: f32,
    channels: [Channel; 32],
    /// Whether any laser has a horizontal offset (the hot loop skips those
    /// terms when none has).
    has_horizontal_offset: bool,
    /// Highest slot used by any channel, plus one.
    slots_used: usize,
}

impl Tables {
    fn new(model: Model, cal: &Calibration, min_range: f32, max_range: f32) -> Tables {
        let timing = model.timing();
        let rings = cal.rings();
        let n = cal.lasers.len();
        let mut channels = [Channel::default(); 32];
        for (ch, c) in channels.iter_mut().enumerate() {
            let laser = ch % n;
            let l = &cal.lasers[laser];
            let el = l.elevation_deg.to_radians();
            *c = Channel {
                cos_el: el.cos() as f32,
                sin_el: el.sin() as f32,
                vert_offset: l.vertical_offset_m as f32,
                horiz_offset: l.horizontal_offset_m as f32,
                dist_correction: l.distance_correction_m as f32,
                offset_cdeg: (l.azimuth_offset_deg * 100.0).round().rem_euclid(36000.0) as u32,
                ring: rings[laser],
                laser: laser as u8,
                slot: timing.channel_slot[ch],
                raw_lo: u32::MAX,
                raw_span: 0,
            };
            let resolution = cal.distance_resolution_m as f32;
            let (lo, hi) = raw_range(resolution, c.dist_correction, min_range, max_range);
            if lo <= hi {
                c.raw_lo = lo;
                c.raw_span = hi - lo;
            }
        }
        let slots_used = channels
            .iter()
            .map(|c| c.slot as usize + 1)
            .max()
            .unwrap_or(1);
        Tables {
            model,
            timing,
            resolution: cal.distance_resolution_m as f32,
            has_horizontal_offset: channels.iter().any(|c| c.horiz_offset != 0.0),
            channels,
            slots_used,
        }
    }
}

/// Decodes data packets of any supported model into points.
pub struct Decoder {
    config: DecoderConfig,
    tables: Vec<Tables>,
    trig: Box<[(f32, f32); 36000]>,
}

#[inline]
fn le16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

impl Decoder {
    /// A decoder with `config`. Tables are built lazily per model seen.
    pub fn new(config: DecoderConfig) -> Decoder {
        Decoder {
            config,
            tables: Vec::new(),
            trig: trig_table(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DecoderConfig {
        &self.config
    }

    /// Reads the header fields of a data packet without decoding its points.
    pub fn peek(&self, packet: &[u8]) -> Result<PacketInfo, DecodeError> {
        if packet.len() != DATA_PACKET_LEN {
            return Err(DecodeError::Length { len: packet.len() });
        }
        let id = packet[PRODUCT_ID_OFFSET];
        let model = match self.config.model {
            Some(m) => m,
            None => Model::from_product_id(id).ok_or(DecodeError::UnknownProduct { id })?,
        };
        let byte = packet[RETURN_MODE_OFFSET];
        let return_mode = ReturnMode::from_byte(byte).ok_or(DecodeError::ReturnMode { byte })?;
        let toh_us = u32::from_le_bytes([
            packet[TIMESTAMP_OFFSET],
            packet[TIMESTAMP_OFFSET + 1],
            packet[TIMESTAMP_OFFSET + 2],
            packet[TIMESTAMP_OFFSET + 3],
        ]);
        for block in 0..BLOCKS {
            let at = block * BLOCK_LEN;
            if packet[at] != 0xFF || packet[at + 1] != 0xEE {
                return Err(DecodeError::BlockFlag {
                    block,
                    flag: u16::from_be_bytes([packet[at], packet[at + 1]]),
                });
            }
            let azimuth = le16(packet, at + 2);
            if azimuth >= 36000 {
                return Err(DecodeError::Azimuth { block, azimuth });
            }
        }
        Ok(PacketInfo {
            toh_us,
            model,
            return_mode,
            first_azimuth_cdeg: le16(packet, 2),
            last_azimuth_cdeg: le16(packet, (BLOCKS - 1) * BLOCK_LEN + 2),
            product_id: id,
        })
    }

    fn tables_for(&mut self, model: Model) -> Result<usize, DecodeError> {
        if let Some(i) = self.tables.iter().position(|t| t.model == model) {
            return Ok(i);
        }
        let cal = match &self.config.calibration {
            Some(c) if c.lasers.len() == model.lasers() => c.clone(),
            Some(c) => {
                return Err(DecodeError::CalibrationMismatch {
                    model,
                    lasers: model.lasers(),
                    calibration: c.lasers.len(),
                })
            }
            None => Calibration::default_for(model),
        };
        self.tables.push(Tables::new(
            model,
            &cal,
            self.config.min_range_m as f32,
            self.config.max_range_m as f32,
        ));
        Ok(self.tables.len() - 1)
    }

    /// Decodes one data packet, appending its points to `out`.
    ///
    /// `stamp_ns` is the time of the packet's timestamp on whatever clock the
    /// caller works in (device ns past the hour, or mapped monotonic ns);
    /// each point's `time_ns` is `stamp_ns` plus its firing offset. On error
    /// nothing is appended.
    pub fn decode(
        &mut self,
        packet: &[u8],
        stamp_ns: u64,
        out: &mut Vec<Point>,
    ) -> Result<PacketInfo, DecodeError> {
        let info = self.peek(packet)?;
        let Ok(packet) = <&[u8; DATA_PACKET_LEN]>::try_from(packet) else {
            return Err(DecodeError::Length { len: packet.len() });
        };
        let ti = self.tables_for(info.model)?;
        let t = &self.tables[ti];
        out.reserve(BLOCKS * 32);

        let mode = info.return_mode;
        let pair = mode == ReturnMode::Dual;
        let block_ns = u64::from(t.timing.block_ns());
        let slot_ns = u64::from(t.timing.slot_ns);
        // Rotation rate from the packet's own azimuth span: one rate per
        // packet, so a firing's azimuth never depends on the next packet.
        let last = if pair { BLOCKS - 2 } else { BLOCKS - 1 };
        let first_az = u64::from(le16(packet, 2));
        let last_az = u64::from(le16(packet, last * BLOCK_LEN + 2));
        let span = (last_az + 36000 - first_az) % 36000;
        let sequences = if pair { last / 2 } else { last } as u64;
        // Interpolated offset of each slot in whole hundredths of a degree,
        // rounded half up in exact integer arithmetic (the resolution of
        // the encoder and of VeloView's tables).
        let mut slot_offset = [0u32; 48];
        let denom = 2 * sequences.max(1) * block_ns;
        for (slot, off) in slot_offset.iter_mut().take(t.slots_used).enumerate() {
            *off = ((2 * span * slot as u64 * slot_ns + denom / 2) / denom) as u32;
        }
        // Per channel, for this packet: azimuth offset from the block's
        // azimuth (sweep + laser offset, folded into [0, 36000)) and firing
        // offset.
        let mut chan = PacketChannels {
            az: [0; 32],
            ns: [0; 32],
        };
        for (ch, k) in t.channels.iter().enumerate() {
            chan.az[ch] = (slot_offset[k.slot as usize % 48] + k.offset_cdeg) % 36000;
            chan.ns[ch] = u64::from(k.slot) * slot_ns;
        }
        let return_type = match mode {
            ReturnMode::Last => ReturnType::Last,
            _ => ReturnType::Strongest,
        } as u8;
        let start_len = out.len();
        let spare = &mut out.spare_capacity_mut()[..BLOCKS * 32];
        let job = Job {
            t,
            trig: &self.trig,
            packet,
            stamp_ns,
            chan: &chan,
            return_type,
        };
        // Specialized copies: most sensors have no horizontal offsets and run
        // single-return, and the hot loop is shorter without those terms.
        let n = match (pair, t.has_horizontal_offset) {
            (false, false) => job.fill::<false, false>(spare),
            (false, true) => job.fill::<false, true>(spare),
            (true, false) => job.fill::<true, false>(spare),
            (true, true) => job.fill::<true, true>(spare),
        };
        // SAFETY: `reserve(384)` above made room for 384 more points, and
        // `fill` initialized the first `n` (at most 384) slots past the old
        // length: it writes slot n before n grows.
        unsafe { out.set_len(start_len + n) };
        Ok(info)
    }
}

/// Per-packet channel constants.
struct PacketChannels {
    /// Azimuth offset from the block's azimuth, hundredths, in `[0, 36000)`.
    az: [u32; 32],
    /// Firing offset from the block's start, ns.
    ns: [u64; 32],
}

/// Everything the block loop of one packet reads.
struct Job<'a> {
    t: &'a Tables,
    trig: &'a [(f32, f32); 36000],
    packet: &'a [u8; DATA_PACKET_LEN],
    stamp_ns: u64,
    chan: &'a PacketChannels,
    return_type: u8,
}

impl Job<'_> {
    /// Writes the packet's kept points to the front of `spare` (384 slots)
    /// and returns how many. Every channel is computed and written; the
    /// count advances only for kept points, which keeps the loop free of
    /// unpredictable branches.
    #[inline(always)]
    fn fill<const DUAL: bool, const HORIZ: bool>(
        &self,
        spare: &mut [std::mem::MaybeUninit<Point>],
    ) -> usize {
        let Job {
            t,
            trig,
            packet,
            stamp_ns,
            chan,
            return_type,
        } = *self;
        let block_ns = u64::from(t.timing.block_ns());
        // Points written so far; n <= block * 32 + ch < 384 <= spare.len().
        let mut n = 0usize;
        let last_slot = spare.len().saturating_sub(1);
        for block in 0..BLOCKS {
            let at = block * BLOCK_LEN;
            let az = u32::from(le16(packet, at + 2));
            let sequence = if DUAL { block / 2 } else { block };
            let base_ns = stamp_ns + sequence as u64 * block_ns;
            let Ok(data) = <&[u8; 96]>::try_from(&packet[at + 4..at + BLOCK_LEN]) else {
                continue; // unreachable: the slice is 96 bytes
            };
            for ch in 0..32 {
                let k = &t.channels[ch];
                let raw = u16::from_le_bytes([data[ch * 3], data[ch * 3 + 1]]);
                let distance = f32::from(raw) * t.resolution + k.dist_correction;
                // One unsigned compare: raw in [raw_lo, raw_lo + raw_span].
                let mut keep = u32::from(raw).wrapping_sub(k.raw_lo) <= k.raw_span;
                let rt = if DUAL {
                    match dual_return(packet, block, ch) {
                        Some(rt) => rt as u8,
                        None => {
                            keep = false;
                            0
                        }
                    }
                } else {
                    return_type
                };
                // Both terms are below 36000: one conditional subtraction wraps.
                let mut az_cdeg = az + chan.az[ch];
                if az_cdeg >= 36000 {
                    az_cdeg -= 36000;
                }
                let (ca, sa) = trig[(az_cdeg as usize).min(35_999)];
                let xy = distance * k.cos_el;
                // Velodyne frame (y forward, x right) turned into ROS (x
                // forward, y left).
                let (xv, yv) = if HORIZ {
                    (xy * sa - k.horiz_offset * ca, xy * ca + k.horiz_offset * sa)
                } else {
                    (xy * sa, xy * ca)
                };
                // The vertical offset moves the beam origin up the axis: the
                // manuals add it to z alone (ROS's rawdata also tilts it into
                // the horizontal distance, a few mm apart).
                let z = distance * k.sin_el + k.vert_offset;
                spare[n.min(last_slot)].write(Point {
                    x: yv,
                    y: -xv,
                    z,
                    distance,
                    azimuth_deg: az_cdeg as f32 * 0.01,
                    intensity: data[ch * 3 + 2],
                    ring: k.ring,
                    return_type: rt,
                    laser: k.laser,
                    time_ns: base_ns + chan.ns[ch],
                });
                n += usize::from(keep);
            }
        }
        n
    }
}

/// Return type of channel `ch` of `block` in dual mode: even blocks hold the
/// last return, odd blocks the strongest; a return present in both blocks is
/// reported once, from the even block, as both.
#[inline]
fn dual_return(packet: &[u8], block: usize, ch: usize) -> Option<ReturnType> {
    let even = block % 2 == 0;
    let at = block * BLOCK_LEN + 4 + ch * 3;
    let other = if even { at + BLOCK_LEN } else { at - BLOCK_LEN };
    let same = packet[at..at + 3] == packet[other..other + 3];
    match (even, same) {
        (true, true) => Some(ReturnType::Both),
        (true, false) => Some(ReturnType::Last),
        (false, true) => None,
        (false, false) => Some(ReturnType::Strongest),
    }
}

/// Cosine and sine of every azimuth in hundredths of a degree.
fn trig_table() -> Box<[(f32, f32); 36000]> {
    let mut table = Box::new([(0.0f32, 0.0f32); 36000]);
    for (i, cs) in table.iter_mut().enumerate() {
        let (s, c) = (i as f64 * 0.01).to_radians().sin_cos();
        *cs = (c as f32, s as f32);
    }
    table
}

/// The raw distances `1..=65535` whose distance `raw × resolution +
/// correction` (in the decoder's f32 arithmetic) lies in `[min, max]`, as an
/// inclusive range; `lo > hi` when there is none. Raw 0 means no return.
fn raw_range(resolution: f32, correction: f32, min: f32, max: f32) -> (u32, u32) {
    let kept = |raw: u32| {
        let d = raw as f32 * resolution + correction;
        d >= min && d <= max
    };
    let estimate = |m: f32| (((m - correction) / resolution).round()).clamp(1.0, 65535.0) as u32;
    // The closed form is within a step or two of the truth; settle it exactly.
    let mut lo = estimate(min);
    while lo > 1 && kept(lo - 1) {
        lo -= 1;
    }
    while lo <= 65535 && !kept(lo) && (lo as f32 * resolution + correction) < min {
        lo += 1;
    }
    let mut hi = estimate(max);
    while hi < 65535 && kept(hi + 1) {
        hi += 1;
    }
    while hi >= 1 && !kept(hi) && (hi as f32 * resolution + correction) > max {
        hi -= 1;
    }
    if lo > 65535 || hi < 1 || !kept(lo) || !kept(hi) {
        return (1, 0);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::raw_range;

    /// The closed form settles on exactly what a per-value check keeps.
    #[test]
    fn raw_range_matches_brute_force() {
        for &(res, corr, min, max) in &[
            (0.002f32, 0.0f32, 0.1f32, 200.0f32),
            (0.004, 0.0, 0.1, 200.0),
            (0.002, 0.013, 0.1, 50.0),
            (0.002, -0.02, 0.0, 1000.0),
            (0.002, 0.0, 150.0, 140.0),
            (0.002, 0.0, 500.0, 600.0),
        ] {
            let kept: Vec<u32> = (1..=65535u32)
                .filter(|&r| {
                    let d = r as f32 * res + corr;
                    d >= min && d <= max
                })
                .collect();
            let (lo, hi) = raw_range(res, corr, min, max);
            match (kept.first(), kept.last()) {
                (Some(&a), Some(&b)) => {
                    assert_eq!((lo, hi), (a, b), "{res} {corr} {min} {max}");
                    assert_eq!(kept.len() as u32, b - a + 1);
                }
                _ => assert!(lo > hi, "{res} {corr} {min} {max}: nothing kept"),
            }
        }
    }
}
