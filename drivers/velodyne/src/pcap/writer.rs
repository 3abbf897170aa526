//! Classic pcap writer: the daemon records raw sensor packets with it.

use std::io::Write;
use std::net::SocketAddrV4;

use super::PcapWriteError;

const ETH_HEADER_LEN: usize = 14;
const IPV4_HEADER_LEN: usize = 20;
const UDP_HEADER_LEN: usize = 8;
/// Largest UDP payload of one unfragmented IPv4 datagram.
const MAX_UDP_PAYLOAD: usize = 65_535 - IPV4_HEADER_LEN - UDP_HEADER_LEN;
const SNAPLEN: u32 = 65_535 + ETH_HEADER_LEN as u32;

/// Writes a classic pcap (nanosecond magic, little-endian, Ethernet link
/// type) of synthesized Ethernet/IPv4/UDP frames.
///
/// Frames get a correct IPv4 header checksum and UDP checksum, so Wireshark
/// shows them clean. The writer does not buffer: wrap a file in a
/// [`std::io::BufWriter`].
#[derive(Debug)]
pub struct PcapWriter<W: Write> {
    out: W,
    frame: Vec<u8>,
    records: u64,
    ip_id: u16,
    src_mac: [u8; 6],
    dst_mac: [u8; 6],
}

impl<W: Write> PcapWriter<W> {
    /// Writes the file header.
    pub fn new(mut out: W) -> Result<Self, PcapWriteError> {
        let mut header = Vec::with_capacity(24);
        header.extend_from_slice(&0xA1B2_3C4Du32.to_le_bytes());
        header.extend_from_slice(&2u16.to_le_bytes());
        header.extend_from_slice(&4u16.to_le_bytes());
        header.extend_from_slice(&0i32.to_le_bytes());
        header.extend_from_slice(&0u32.to_le_bytes());
        header.extend_from_slice(&SNAPLEN.to_le_bytes());
        header.extend_from_slice(&1u32.to_le_bytes());
        out.write_all(&header)
            .map_err(|source| PcapWriteError::Write { record: 0, source })?;
        Ok(PcapWriter {
            out,
            frame: Vec::with_capacity(2048),
            records: 0,
            ip_id: 0,
            // Velodyne's OUI as the source, broadcast as the destination:
            // what the sensor's own frames look like in a capture.
            src_mac: [0x60, 0x76, 0x88, 0x00, 0x00, 0x01],
            dst_mac: [0xFF; 6],
        })
    }

    /// Sets the Ethernet addresses of the frames written from now on.
    pub fn with_macs(mut self, src: [u8; 6], dst: [u8; 6]) -> Self {
        self.src_mac = src;
        self.dst_mac = dst;
        self
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Writes one UDP datagram captured at `ts_ns` (ns since the Unix
    /// epoch) as an Ethernet/IPv4/UDP frame.
    pub fn write_udp(
        &mut self,
        ts_ns: u64,
        src: SocketAddrV4,
        dst: SocketAddrV4,
        payload: &[u8],
    ) -> Result<(), PcapWriteError> {
        if payload.len() > MAX_UDP_PAYLOAD {
            return Err(PcapWriteError::PayloadTooLarge {
                len: payload.len(),
                max: MAX_UDP_PAYLOAD,
            });
        }
        let udp_len = (UDP_HEADER_LEN + payload.len()) as u16;
        let ip_len = IPV4_HEADER_LEN as u16 + udp_len;
        let mut frame = std::mem::take(&mut self.frame);
        frame.clear();
        frame.extend_from_slice(&self.dst_mac);
        frame.extend_from_slice(&self.src_mac);
        frame.extend_from_slice(&0x0800u16.to_be_bytes());

        let ip_start = frame.len();
        frame.extend_from_slice(&[0x45, 0]);
        frame.extend_from_slice(&ip_len.to_be_bytes());
        frame.extend_from_slice(&self.ip_id.to_be_bytes());
        // Don't-fragment, as the sensor sends.
        frame.extend_from_slice(&0x4000u16.to_be_bytes());
        frame.extend_from_slice(&[64, 17, 0, 0]);
        frame.extend_from_slice(&src.ip().octets());
        frame.extend_from_slice(&dst.ip().octets());
        let ip_sum = internet_checksum(0, &frame[ip_start..]);
        frame[ip_start + 10..ip_start + 12].copy_from_slice(&ip_sum.to_be_bytes());
        self.ip_id = self.ip_id.wrapping_add(1);

        let udp_start = frame.len();
        frame.extend_from_slice(&src.port().to_be_bytes());
        frame.extend_from_slice(&dst.port().to_be_bytes());
        frame.extend_from_slice(&udp_len.to_be_bytes());
        frame.extend_from_slice(&[0, 0]);
        frame.extend_from_slice(payload);
        let mut pseudo = [0u8; 12];
        pseudo[0..4].copy_from_slice(&src.ip().octets());
        pseudo[4..8].copy_from_slice(&dst.ip().octets());
        pseudo[9] = 17;
        pseudo[10..12].copy_from_slice(&udp_len.to_be_bytes());
        let partial = sum_words(0, &pseudo);
        let mut udp_sum = internet_checksum(partial, &frame[udp_start..]);
        // Zero means "no checksum" in UDP over IPv4; a computed zero is
        // sent as its ones'-complement twin.
        if udp_sum == 0 {
            udp_sum = 0xFFFF;
        }
        frame[udp_start + 6..udp_start + 8].copy_from_slice(&udp_sum.to_be_bytes());

        let result = self.write_frame(ts_ns, &frame);
        self.frame = frame;
        result
    }

    /// Writes one Ethernet frame as it is.
    pub fn write_frame(&mut self, ts_ns: u64, frame: &[u8]) -> Result<(), PcapWriteError> {
        if frame.len() > SNAPLEN as usize {
            return Err(PcapWriteError::FrameTooLarge {
                len: frame.len(),
                snaplen: SNAPLEN,
            });
        }
        let sec = u32::try_from(ts_ns / 1_000_000_000)
            .map_err(|_| PcapWriteError::TimestampOutOfRange { ts_ns })?;
        let nsec = (ts_ns % 1_000_000_000) as u32;
        let len = frame.len() as u32;
        let mut header = [0u8; 16];
        header[0..4].copy_from_slice(&sec.to_le_bytes());
        header[4..8].copy_from_slice(&nsec.to_le_bytes());
        header[8..12].copy_from_slice(&len.to_le_bytes());
        header[12..16].copy_from_slice(&len.to_le_bytes());
        let record = self.records;
        let io = |source| PcapWriteError::Write { record, source };
        self.out.write_all(&header).map_err(io)?;
        self.out.write_all(frame).map_err(io)?;
        self.records += 1;
        Ok(())
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> Result<(), PcapWriteError> {
        let record = self.records;
        self.out
            .flush()
            .map_err(|source| PcapWriteError::Write { record, source })
    }

    /// Returns the underlying writer (not flushed).
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Adds `bytes` as big-endian 16-bit words to a ones'-complement sum
/// (carries not yet folded).
fn sum_words(mut sum: u32, bytes: &[u8]) -> u32 {
    let mut chunks = bytes.chunks_exact(2);
    for w in &mut chunks {
        sum += u32::from(u16::from_be_bytes([w[0], w[1]]));
    }
    if let [last] = chunks.remainder() {
        sum += u32::from(*last) << 8;
    }
    sum
}

/// RFC 1071 checksum of `bytes` on top of a partial sum.
fn internet_checksum(partial: u32, bytes: &[u8]) -> u16 {
    // A 64 KiB datagram sums to at most 32 Ki words of 0xFFFF: fits in u32.
    let mut sum = sum_words(partial, bytes);
    while sum > 0xFFFF {
        sum = (sum & 0xFFFF) + (sum >> 16);
    }
    !(sum as u16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc1071_example() {
        // The worked example of RFC 1071 section 3: the folded sum is
        // 0xddf2, so the checksum is its complement.
        let data = [0x00, 0x01, 0xf2, 0x03, 0xf4, 0xf5, 0xf6, 0xf7];
        assert_eq!(internet_checksum(0, &data), !0xddf2);
    }

    #[test]
    fn checksums_verify_to_zero() {
        let mut w = PcapWriter::new(Vec::new()).unwrap();
        let src: SocketAddrV4 = "192.168.1.201:2368".parse().unwrap();
        let dst: SocketAddrV4 = "255.255.255.255:2368".parse().unwrap();
        w.write_udp(1, src, dst, b"odd length payload!").unwrap();
        let file = w.into_inner();
        let frame = &file[24 + 16..];
        let ip = &frame[14..34];
        // A header including its checksum sums to 0xFFFF, i.e. checks to 0.
        assert_eq!(internet_checksum(0, ip), 0);
        let udp = &frame[34..];
        let mut pseudo = [0u8; 12];
        pseudo[0..4].copy_from_slice(&ip[12..16]);
        pseudo[4..8].copy_from_slice(&ip[16..20]);
        pseudo[9] = 17;
        pseudo[10..12].copy_from_slice(&(udp.len() as u16).to_be_bytes());
        assert_eq!(internet_checksum(sum_words(0, &pseudo), udp), 0);
    }

    #[test]
    fn refuses_oversize_and_far_future() {
        let mut w = PcapWriter::new(Vec::new()).unwrap();
        let a: SocketAddrV4 = "1.2.3.4:5".parse().unwrap();
        let big = vec![0u8; MAX_UDP_PAYLOAD + 1];
        assert!(matches!(
            w.write_udp(0, a, a, &big),
            Err(PcapWriteError::PayloadTooLarge { .. })
        ));
        assert!(matches!(
            w.write_udp(u64::MAX, a, a, b""),
            Err(PcapWriteError::TimestampOutOfRange { .. })
        ));
        assert_eq!(w.records(), 0);
        assert!(w.write_udp(0, a, a, &big[..MAX_UDP_PAYLOAD]).is_ok());
    }
}
