//! The capture container, classic pcap or pcapng, parsed sans-IO.
//!
//! [`Container::step`] is handed the unread bytes and says either how many
//! bytes it needs before it can go on, or how many it consumed and which
//! packet (if any) they held. The slice reader and the streaming reader are
//! two thin drivers around it, so both read exactly the same way.

use std::ops::Range;

use super::{CaptureFormat, LinkType, PcapError, PcapStats};

/// Largest record or block accepted. A length field beyond this is garbage;
/// refusing it keeps the streaming reader from allocating gigabytes.
pub(crate) const MAX_RECORD_LEN: u32 = 16 << 20;

const CLASSIC_HEADER_LEN: usize = 24;
const CLASSIC_RECORD_HEADER_LEN: usize = 16;

const NG_SHB: u32 = 0x0A0D_0D0A;
const NG_IDB: u32 = 0x0000_0001;
const NG_OPB: u32 = 0x0000_0002;
const NG_SPB: u32 = 0x0000_0003;
const NG_EPB: u32 = 0x0000_0006;
const NG_BYTE_ORDER_MAGIC: u32 = 0x1A2B_3C4D;
const NG_OPT_ENDOFOPT: u16 = 0;
const NG_OPT_IF_TSRESOL: u16 = 9;
const NG_OPT_IF_TSOFFSET: u16 = 14;

/// What [`Container::step`] made of the input.
#[derive(Debug)]
pub(crate) enum Step {
    /// At least `bytes` bytes (counted from the start of the input handed
    /// in) are needed to go on; `what` names the structure being read.
    Need { bytes: usize, what: &'static str },
    /// `consumed` bytes held no packet (a header, an interface description,
    /// a statistics block, a malformed block).
    Skip { consumed: usize },
    /// `consumed` bytes held one captured frame at `data` inside the input.
    Packet {
        consumed: usize,
        link: LinkType,
        ts_ns: Option<u64>,
        data: Range<usize>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Endian {
    Little,
    Big,
}

impl Endian {
    fn u16(self, b: &[u8], at: usize) -> u16 {
        let a = [b[at], b[at + 1]];
        match self {
            Endian::Little => u16::from_le_bytes(a),
            Endian::Big => u16::from_be_bytes(a),
        }
    }

    fn u32(self, b: &[u8], at: usize) -> u32 {
        let a = [b[at], b[at + 1], b[at + 2], b[at + 3]];
        match self {
            Endian::Little => u32::from_le_bytes(a),
            Endian::Big => u32::from_be_bytes(a),
        }
    }

    fn i64(self, b: &[u8], at: usize) -> i64 {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[at..at + 8]);
        match self {
            Endian::Little => i64::from_le_bytes(a),
            Endian::Big => i64::from_be_bytes(a),
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Classic {
    endian: Endian,
    /// Multiplier from the fractional field to nanoseconds (1000 or 1).
    frac_to_ns: u64,
    link: LinkType,
}

/// One pcapng interface (IDB) of the current section.
#[derive(Clone, Copy, Debug)]
struct Interface {
    link: LinkType,
    snaplen: u32,
    /// `if_tsresol`: MSB clear → 10^-n s per tick, set → 2^-n s.
    tsresol: u8,
    /// `if_tsoffset`: seconds added to every timestamp.
    tsoffset_s: i64,
}

impl Interface {
    fn ticks_to_ns(&self, ticks: u64) -> Option<u64> {
        let exp = u32::from(self.tsresol & 0x7F);
        let ns: u128 = if self.tsresol & 0x80 == 0 {
            if exp <= 9 {
                u128::from(ticks) * 10u128.pow(9 - exp)
            } else if exp - 9 > 38 {
                0
            } else {
                u128::from(ticks) / 10u128.pow(exp - 9)
            }
        } else {
            (u128::from(ticks) * 1_000_000_000) >> exp
        };
        let total = ns as i128 + i128::from(self.tsoffset_s) * 1_000_000_000;
        u64::try_from(total).ok()
    }
}

#[derive(Debug)]
struct Section {
    endian: Endian,
    interfaces: Vec<Interface>,
}

#[derive(Debug)]
enum State {
    Start,
    Classic(Classic),
    Ng(Section),
}

/// The container state machine: which format, byte order and interfaces.
#[derive(Debug)]
pub(crate) struct Container {
    state: State,
    /// The classic file header or the first pcapng section header has
    /// been read.
    header_read: bool,
}

impl Container {
    pub(crate) fn new() -> Self {
        Container {
            state: State::Start,
            header_read: false,
        }
    }

    /// The detected format, once the file header has been read.
    pub(crate) fn format(&self) -> Option<CaptureFormat> {
        match &self.state {
            State::Start => None,
            State::Classic(c) => Some(if c.frac_to_ns == 1 {
                CaptureFormat::PcapNanos
            } else {
                CaptureFormat::PcapMicros
            }),
            State::Ng(_) => Some(CaptureFormat::Pcapng),
        }
    }

    /// Whether the file header (classic) or first section header (pcapng)
    /// has been read, so that the input may end cleanly at the next record
    /// boundary.
    pub(crate) fn started(&self) -> bool {
        self.header_read
    }

    /// Parses the structure at the start of `input`, which begins at byte
    /// `offset` of the capture (used only for error messages).
    pub(crate) fn step(
        &mut self,
        input: &[u8],
        offset: u64,
        stats: &mut PcapStats,
    ) -> Result<Step, PcapError> {
        match &self.state {
            State::Start => self.step_file_header(input),
            State::Classic(c) => {
                let c = *c;
                step_classic_record(c, input, offset)
            }
            State::Ng(_) => self.step_ng_block(input, offset, stats),
        }
    }

    fn step_file_header(&mut self, input: &[u8]) -> Result<Step, PcapError> {
        if input.len() < 4 {
            return Ok(Step::Need {
                bytes: 4,
                what: "file magic",
            });
        }
        let magic = u32::from_le_bytes([input[0], input[1], input[2], input[3]]);
        let classic = match magic {
            0xA1B2_C3D4 => Some((Endian::Little, 1000)),
            0xD4C3_B2A1 => Some((Endian::Big, 1000)),
            0xA1B2_3C4D => Some((Endian::Little, 1)),
            0x4D3C_B2A1 => Some((Endian::Big, 1)),
            _ => None,
        };
        if let Some((endian, frac_to_ns)) = classic {
            if input.len() < CLASSIC_HEADER_LEN {
                return Ok(Step::Need {
                    bytes: CLASSIC_HEADER_LEN,
                    what: "pcap file header",
                });
            }
            // The upper bits of the link-type word carry FCS information,
            // which does not change how the frame starts.
            let link = LinkType((endian.u32(input, 20) & 0xFFFF) as u16);
            self.state = State::Classic(Classic {
                endian,
                frac_to_ns,
                link,
            });
            self.header_read = true;
            return Ok(Step::Skip {
                consumed: CLASSIC_HEADER_LEN,
            });
        }
        if magic == NG_SHB {
            self.state = State::Ng(Section {
                endian: Endian::Little,
                interfaces: Vec::new(),
            });
            // The section header block itself is parsed by the block reader.
            return Ok(Step::Skip { consumed: 0 });
        }
        Err(PcapError::BadMagic { found: magic })
    }

    fn step_ng_block(
        &mut self,
        input: &[u8],
        offset: u64,
        stats: &mut PcapStats,
    ) -> Result<Step, PcapError> {
        let State::Ng(section) = &mut self.state else {
            unreachable!("step_ng_block is only called in the pcapng state");
        };
        if input.len() < 8 {
            return Ok(Step::Need {
                bytes: 8,
                what: "pcapng block header",
            });
        }
        // The SHB type reads the same in both byte orders; its body says
        // which order the rest of the section uses.
        let block_type = section.endian.u32(input, 0);
        if block_type == NG_SHB {
            if input.len() < 12 {
                return Ok(Step::Need {
                    bytes: 12,
                    what: "pcapng section header",
                });
            }
            section.endian = match u32::from_le_bytes([input[8], input[9], input[10], input[11]]) {
                NG_BYTE_ORDER_MAGIC => Endian::Little,
                m if m.swap_bytes() == NG_BYTE_ORDER_MAGIC => Endian::Big,
                m => {
                    return Err(PcapError::BadSectionHeader {
                        offset,
                        detail: format!("byte-order magic {m:#010x}"),
                    })
                }
            };
            section.interfaces.clear();
        }
        let endian = section.endian;
        let total = endian.u32(input, 4);
        let bad_len = |detail: String| PcapError::BadBlockLength {
            offset,
            block_type,
            detail,
        };
        if total < 12 || total % 4 != 0 {
            return Err(bad_len(format!(
                "total length {total} is not a multiple of 4 of at least 12"
            )));
        }
        if total > MAX_RECORD_LEN {
            return Err(bad_len(format!(
                "total length {total} exceeds the limit {MAX_RECORD_LEN}"
            )));
        }
        let total = total as usize;
        if input.len() < total {
            return Ok(Step::Need {
                bytes: total,
                what: "pcapng block",
            });
        }
        let trailer = endian.u32(input, total - 4);
        if trailer as usize != total {
            return Err(bad_len(format!(
                "leading length {total} differs from trailing length {trailer}"
            )));
        }
        let body = &input[8..total - 4];
        let skip = Step::Skip { consumed: total };
        match block_type {
            NG_SHB => {
                if body.len() < 16 {
                    return Err(bad_len(format!(
                        "section header body of {} bytes, need 16",
                        body.len()
                    )));
                }
                let major = endian.u16(body, 4);
                if major != 1 {
                    return Err(PcapError::BadSectionHeader {
                        offset,
                        detail: format!("unsupported major version {major}"),
                    });
                }
                self.header_read = true;
                Ok(skip)
            }
            NG_IDB => {
                if body.len() < 8 {
                    stats.malformed += 1;
                    return Ok(skip);
                }
                let mut iface = Interface {
                    link: LinkType(endian.u16(body, 0)),
                    snaplen: endian.u32(body, 4),
                    tsresol: 6,
                    tsoffset_s: 0,
                };
                for (code, value) in options(endian, &body[8..]) {
                    match (code, value.len()) {
                        (NG_OPT_IF_TSRESOL, 1) => iface.tsresol = value[0],
                        (NG_OPT_IF_TSOFFSET, 8) => iface.tsoffset_s = endian.i64(value, 0),
                        _ => {}
                    }
                }
                section.interfaces.push(iface);
                Ok(skip)
            }
            NG_EPB | NG_OPB => {
                if body.len() < 20 {
                    stats.malformed += 1;
                    return Ok(skip);
                }
                let iface_id = if block_type == NG_EPB {
                    endian.u32(body, 0)
                } else {
                    u32::from(endian.u16(body, 0))
                };
                let ticks = (u64::from(endian.u32(body, 4)) << 32) | u64::from(endian.u32(body, 8));
                let caplen = endian.u32(body, 12) as usize;
                let Some(iface) = section.interfaces.get(iface_id as usize) else {
                    stats.malformed += 1;
                    return Ok(skip);
                };
                if caplen > body.len() - 20 {
                    stats.malformed += 1;
                    return Ok(skip);
                }
                let start = 8 + 20;
                Ok(Step::Packet {
                    consumed: total,
                    link: iface.link,
                    ts_ns: iface.ticks_to_ns(ticks),
                    data: start..start + caplen,
                })
            }
            NG_SPB => {
                if body.len() < 4 {
                    stats.malformed += 1;
                    return Ok(skip);
                }
                let Some(iface) = section.interfaces.first() else {
                    stats.malformed += 1;
                    return Ok(skip);
                };
                let orig_len = endian.u32(body, 0);
                // The simple packet block has no captured length: it is the
                // original length cut by the snap length and the block.
                let mut caplen = (orig_len as usize).min(body.len() - 4);
                if iface.snaplen != 0 {
                    caplen = caplen.min(iface.snaplen as usize);
                }
                let start = 8 + 4;
                Ok(Step::Packet {
                    consumed: total,
                    link: iface.link,
                    ts_ns: None,
                    data: start..start + caplen,
                })
            }
            _ => {
                stats.other_blocks += 1;
                Ok(skip)
            }
        }
    }
}

fn step_classic_record(c: Classic, input: &[u8], offset: u64) -> Result<Step, PcapError> {
    if input.len() < CLASSIC_RECORD_HEADER_LEN {
        return Ok(Step::Need {
            bytes: CLASSIC_RECORD_HEADER_LEN,
            what: "pcap record header",
        });
    }
    let sec = u64::from(c.endian.u32(input, 0));
    let frac = u64::from(c.endian.u32(input, 4));
    let incl = c.endian.u32(input, 8);
    if incl > MAX_RECORD_LEN {
        return Err(PcapError::BadRecordLength {
            offset,
            length: incl,
            limit: MAX_RECORD_LEN,
        });
    }
    let total = CLASSIC_RECORD_HEADER_LEN + incl as usize;
    if input.len() < total {
        return Ok(Step::Need {
            bytes: total,
            what: "pcap record",
        });
    }
    // 32-bit seconds times 1e9 plus a 32-bit fraction times 1000 cannot
    // overflow u64.
    let ts_ns = sec * 1_000_000_000 + frac * c.frac_to_ns;
    Ok(Step::Packet {
        consumed: total,
        link: c.link,
        ts_ns: Some(ts_ns),
        data: CLASSIC_RECORD_HEADER_LEN..total,
    })
}

/// The (code, value) pairs of a pcapng option list, up to `opt_endofopt`
/// or the first option that runs past the end.
fn options(endian: Endian, mut b: &[u8]) -> impl Iterator<Item = (u16, &[u8])> {
    std::iter::from_fn(move || {
        if b.len() < 4 {
            return None;
        }
        let code = endian.u16(b, 0);
        let len = endian.u16(b, 2) as usize;
        if code == NG_OPT_ENDOFOPT || b.len() < 4 + len {
            return None;
        }
        let value = &b[4..4 + len];
        let padded = (4 + len + 3) & !3;
        b = &b[padded.min(b.len())..];
        Some((code, value))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iface(tsresol: u8, tsoffset_s: i64) -> Interface {
        Interface {
            link: LinkType::ETHERNET,
            snaplen: 0,
            tsresol,
            tsoffset_s,
        }
    }

    #[test]
    fn tsresol_decimal_and_binary() {
        assert_eq!(iface(6, 0).ticks_to_ns(1_500_000), Some(1_500_000_000));
        assert_eq!(iface(9, 0).ticks_to_ns(123), Some(123));
        assert_eq!(iface(12, 0).ticks_to_ns(5_000), Some(5));
        // 2^-10 s per tick: 1024 ticks are one second.
        assert_eq!(iface(0x80 | 10, 0).ticks_to_ns(1024), Some(1_000_000_000));
        assert_eq!(iface(0x80 | 10, 0).ticks_to_ns(1), Some(976_562));
        assert_eq!(iface(6, 100).ticks_to_ns(1), Some(100_000_001_000));
        assert_eq!(iface(6, -1).ticks_to_ns(0), None);
        assert_eq!(iface(0x7F, 0).ticks_to_ns(u64::MAX), Some(0));
    }

    #[test]
    fn options_stop_at_end_and_overrun() {
        let mut b = vec![];
        b.extend_from_slice(&9u16.to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&[9, 0, 0, 0]);
        b.extend_from_slice(&2u16.to_le_bytes());
        b.extend_from_slice(&100u16.to_le_bytes());
        let got: Vec<_> = options(Endian::Little, &b).collect();
        assert_eq!(got, vec![(9u16, &[9u8][..])]);
    }
}
