//! The two drivers of the container parser: over a slice and over a stream.

use std::io::Read;
use std::ops::Range;

use super::container::{Container, Step, MAX_RECORD_LEN};
use super::frame::{self, Frame, SkipReason};
use super::{CaptureFormat, Datagram, LinkType, OwnedDatagram, PcapError, PcapStats};

/// Reads UDP datagrams from a whole capture held in memory.
///
/// Iterating yields `Ok(datagram)` for each IPv4/UDP datagram in file order,
/// counts everything else in [`PcapReader::stats`], and ends after the last
/// record or after the first `Err` (a truncated record, a corrupt block
/// length): past that point the record boundaries are lost.
#[derive(Debug)]
pub struct PcapReader<'a> {
    input: &'a [u8],
    pos: usize,
    container: Container,
    stats: PcapStats,
    done: bool,
}

impl<'a> PcapReader<'a> {
    /// Checks the file header of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Result<Self, PcapError> {
        let mut reader = PcapReader {
            input: bytes,
            pos: 0,
            container: Container::new(),
            stats: PcapStats::default(),
            done: false,
        };
        while !reader.container.started() {
            let rest = &bytes[reader.pos..];
            match reader
                .container
                .step(rest, reader.pos as u64, &mut reader.stats)?
            {
                Step::Skip { consumed } => reader.pos += consumed,
                Step::Need { bytes, what } => {
                    return Err(truncated(reader.pos as u64, what, bytes, rest.len()))
                }
                Step::Packet { .. } => unreachable!("no packet before the file header"),
            }
        }
        Ok(reader)
    }

    /// Counters of what has been read so far.
    pub fn stats(&self) -> &PcapStats {
        &self.stats
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        // `new` only returns once the header was recognised.
        self.container.format().unwrap_or(CaptureFormat::Pcapng)
    }
}

impl<'a> Iterator for PcapReader<'a> {
    type Item = Result<Datagram<'a>, PcapError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let rest = &self.input[self.pos..];
            if rest.is_empty() {
                self.done = true;
                break;
            }
            let offset = self.pos as u64;
            let step = match self.container.step(rest, offset, &mut self.stats) {
                Ok(s) => s,
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            };
            match step {
                Step::Need { bytes, what } => {
                    self.done = true;
                    return Some(Err(truncated(offset, what, bytes, rest.len())));
                }
                Step::Skip { consumed } => self.pos += consumed,
                Step::Packet {
                    consumed,
                    link,
                    ts_ns,
                    data,
                    ..
                } => {
                    self.pos += consumed;
                    if let Some(d) = classify(&mut self.stats, link, &rest[data], ts_ns, offset) {
                        return Some(Ok(d));
                    }
                }
            }
        }
        None
    }
}

impl std::iter::FusedIterator for PcapReader<'_> {}

/// Reads UDP datagrams from a capture streamed through [`Read`], holding
/// only the current record in memory.
///
/// [`PcapStream::next_datagram`] lends each payload from the internal
/// buffer (no copy); the [`Iterator`] impl yields [`OwnedDatagram`]s.
/// Same ending rules as [`PcapReader`].
#[derive(Debug)]
pub struct PcapStream<R> {
    source: R,
    buf: Vec<u8>,
    /// Unread bytes are `buf[start..end]`; `buf[start]` is at `offset` in
    /// the stream.
    start: usize,
    end: usize,
    offset: u64,
    eof: bool,
    container: Container,
    stats: PcapStats,
    done: bool,
}

/// Bytes asked of the source per read: a few records' worth.
const READ_CHUNK: usize = 64 * 1024;

impl<R: Read> PcapStream<R> {
    /// Reads and checks the file header from `source`.
    pub fn new(source: R) -> Result<Self, PcapError> {
        let mut s = PcapStream {
            source,
            buf: Vec::new(),
            start: 0,
            end: 0,
            offset: 0,
            eof: false,
            container: Container::new(),
            stats: PcapStats::default(),
            done: false,
        };
        while !s.container.started() {
            let step = s
                .container
                .step(&s.buf[s.start..s.end], s.offset, &mut s.stats)?;
            match step {
                Step::Skip { consumed } => s.advance(consumed),
                Step::Need { bytes, what } => {
                    s.fill(bytes)?;
                    if s.end - s.start < bytes {
                        return Err(truncated(s.offset, what, bytes, s.end - s.start));
                    }
                }
                Step::Packet { .. } => unreachable!("no packet before the file header"),
            }
        }
        Ok(s)
    }

    /// Counters of what has been read so far.
    pub fn stats(&self) -> &PcapStats {
        &self.stats
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        self.container.format().unwrap_or(CaptureFormat::Pcapng)
    }

    /// The next datagram, borrowing its payload until the next call.
    pub fn next_datagram(&mut self) -> Option<Result<Datagram<'_>, PcapError>> {
        match self.next_udp() {
            None => None,
            Some(Err(e)) => Some(Err(e)),
            Some(Ok(found)) => Some(Ok(Datagram {
                payload: &self.buf[found.payload],
                ts_ns: found.ts_ns,
                src: found.src,
                dst: found.dst,
                offset: found.offset,
            })),
        }
    }

    /// Finds the next datagram and returns where its payload sits in
    /// `buf` (the borrow checker will not let a loop return a borrow of
    /// `buf` while it also refills it).
    fn next_udp(&mut self) -> Option<Result<Found, PcapError>> {
        while !self.done {
            if self.start == self.end {
                if let Err(e) = self.fill(1) {
                    self.done = true;
                    return Some(Err(e));
                }
                if self.start == self.end {
                    self.done = true;
                    break;
                }
            }
            let offset = self.offset;
            let step =
                match self
                    .container
                    .step(&self.buf[self.start..self.end], offset, &mut self.stats)
                {
                    Ok(s) => s,
                    Err(e) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                };
            match step {
                Step::Need { bytes, what } => {
                    if let Err(e) = self.fill(bytes) {
                        self.done = true;
                        return Some(Err(e));
                    }
                    let available = self.end - self.start;
                    if available < bytes {
                        self.done = true;
                        return Some(Err(truncated(offset, what, bytes, available)));
                    }
                }
                Step::Skip { consumed } => self.advance(consumed),
                Step::Packet {
                    consumed,
                    link,
                    ts_ns,
                    data,
                    ..
                } => {
                    let base = self.start;
                    let frame = &self.buf[base + data.start..base + data.end];
                    let found =
                        classify(&mut self.stats, link, frame, ts_ns, offset).map(|d| Found {
                            payload: subslice_range(&self.buf, d.payload),
                            ts_ns: d.ts_ns,
                            src: d.src,
                            dst: d.dst,
                            offset,
                        });
                    self.advance(consumed);
                    if let Some(f) = found {
                        return Some(Ok(f));
                    }
                }
            }
        }
        None
    }

    fn advance(&mut self, n: usize) {
        self.start += n;
        self.offset += n as u64;
    }

    /// Reads until at least `n` unread bytes are buffered or the source
    /// ends.
    fn fill(&mut self, n: usize) -> Result<(), PcapError> {
        // The container never asks for more than one maximal record.
        debug_assert!(n <= MAX_RECORD_LEN as usize + 64);
        if self.buf.len() - self.start < n {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        while self.end - self.start < n && !self.eof {
            if self.end == self.buf.len() {
                // Grow by doubling as bytes actually arrive, not to the
                // length a record header claims: a corrupt or truncated
                // header asking for 16 MB must not cost 16 MB (found by
                // fuzzing: every tiny bad capture zeroed 16 MB).
                let grown = (self.buf.len() * 2).max(READ_CHUNK).min(n.max(READ_CHUNK));
                self.buf.resize(grown, 0);
            }
            match self.source.read(&mut self.buf[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.end += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(PcapError::Read {
                        offset: self.offset + (self.end - self.start) as u64,
                        source,
                    })
                }
            }
        }
        Ok(())
    }
}

impl<R: Read> Iterator for PcapStream<R> {
    type Item = Result<OwnedDatagram, PcapError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_datagram().map(|r| r.map(|d| d.to_owned()))
    }
}

struct Found {
    payload: Range<usize>,
    ts_ns: Option<u64>,
    src: std::net::SocketAddrV4,
    dst: std::net::SocketAddrV4,
    offset: u64,
}

/// Parses one frame, counting it in `stats`.
fn classify<'a>(
    stats: &mut PcapStats,
    link: LinkType,
    frame_bytes: &'a [u8],
    ts_ns: Option<u64>,
    offset: u64,
) -> Option<Datagram<'a>> {
    stats.frames += 1;
    match frame::parse(link, frame_bytes) {
        Frame::Udp { src, dst, payload } => {
            stats.udp += 1;
            Some(Datagram {
                ts_ns,
                src,
                dst,
                payload,
                offset,
            })
        }
        Frame::Skip(reason) => {
            let counter = match reason {
                SkipReason::UnknownLink => &mut stats.unknown_link,
                SkipReason::NonIp => &mut stats.non_ip,
                SkipReason::Ipv6 => &mut stats.ipv6,
                SkipReason::NonUdp => &mut stats.non_udp,
                SkipReason::Fragment => &mut stats.fragments,
                SkipReason::Truncated => &mut stats.truncated,
                SkipReason::Malformed => &mut stats.malformed,
            };
            *counter += 1;
            None
        }
    }
}

/// Where `inner`, a subslice of `outer`, lies inside it.
fn subslice_range(outer: &[u8], inner: &[u8]) -> Range<usize> {
    let start = inner.as_ptr() as usize - outer.as_ptr() as usize;
    start..start + inner.len()
}

fn truncated(offset: u64, what: &'static str, needed: usize, available: usize) -> PcapError {
    PcapError::Truncated {
        offset,
        what,
        needed,
        available,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A classic little-endian Ethernet pcap header, then one record header
    /// claiming `incl_len` bytes, then `have` bytes of its data.
    fn claimed_record(incl_len: u32, have: usize) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&0xA1B2_C3D4u32.to_le_bytes());
        b.extend_from_slice(&2u16.to_le_bytes());
        b.extend_from_slice(&4u16.to_le_bytes());
        b.extend_from_slice(&[0; 8]);
        b.extend_from_slice(&MAX_RECORD_LEN.to_le_bytes()); // snap length
        b.extend_from_slice(&1u32.to_le_bytes()); // Ethernet
        b.extend_from_slice(&[0; 8]); // ts
        b.extend_from_slice(&incl_len.to_le_bytes());
        b.extend_from_slice(&incl_len.to_le_bytes());
        b.extend(std::iter::repeat_n(0xAB, have));
        b
    }

    #[test]
    fn a_header_claiming_a_huge_record_costs_only_the_bytes_present() {
        let capture = claimed_record(MAX_RECORD_LEN, 10);
        let mut stream = PcapStream::new(capture.as_slice()).unwrap();
        match stream.next_datagram() {
            Some(Err(PcapError::Truncated { .. })) => {}
            other => panic!("expected a truncated record, got {other:?}"),
        }
        assert!(
            stream.buf.len() <= READ_CHUNK,
            "buffer grew to {} bytes for a 50-byte capture",
            stream.buf.len()
        );
        // The slice reader reports the same.
        let mut reader = PcapReader::new(&capture).unwrap();
        assert!(matches!(
            reader.next(),
            Some(Err(PcapError::Truncated { .. }))
        ));
    }

    #[test]
    fn records_larger_than_one_chunk_still_stream_whole() {
        // 200 kB of data in one record needs several doublings; the record
        // is not UDP, so it is counted and skipped, and the stream ends cleanly.
        let capture = claimed_record(200_000, 200_000);
        let mut stream = PcapStream::new(capture.as_slice()).unwrap();
        assert!(stream.next_datagram().is_none());
        assert_eq!(stream.stats().frames, 1);
    }
}
