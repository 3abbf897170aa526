//! Errors of the capture reader and writer.

use std::path::PathBuf;

/// Why a capture could not be read any further.
///
/// Every variant says where in the input (byte offset from the start of the
/// file or stream) the problem was found, so a bad capture can be inspected
/// with a hex dump. Frames that are merely uninteresting (not IPv4, not UDP,
/// fragments, truncated by the snap length) are not errors: they are counted
/// in [`super::PcapStats`] and skipped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PcapError {
    /// The first four bytes match neither pcap nor pcapng.
    #[error("not a pcap or pcapng capture: magic {found:#010x} at offset 0")]
    BadMagic {
        /// The first four bytes, read little-endian.
        found: u32,
    },
    /// The input ended inside a header, record or block.
    #[error("capture truncated at offset {offset}: {what} needs {needed} bytes, {available} left")]
    Truncated {
        /// Where the incomplete structure starts.
        offset: u64,
        /// Which structure was being read.
        what: &'static str,
        /// How many bytes it needs.
        needed: usize,
        /// How many bytes were left.
        available: usize,
    },
    /// A pcapng block whose length field is impossible (not a multiple of
    /// four, shorter than its fixed fields, too large, or not equal to the
    /// trailing copy).
    #[error("pcapng block {block_type:#010x} at offset {offset} has a bad length: {detail}")]
    BadBlockLength {
        /// Where the block starts.
        offset: u64,
        /// The block type field.
        block_type: u32,
        /// What is wrong with the length.
        detail: String,
    },
    /// A classic pcap record longer than any sane snap length.
    #[error("pcap record at offset {offset} claims {length} captured bytes (limit {limit})")]
    BadRecordLength {
        /// Where the record header starts.
        offset: u64,
        /// The captured-length field.
        length: u32,
        /// The largest accepted value.
        limit: u32,
    },
    /// A pcapng section header with an unknown byte-order magic or version.
    #[error("pcapng section header at offset {offset}: {detail}")]
    BadSectionHeader {
        /// Where the section header block starts.
        offset: u64,
        /// What is wrong.
        detail: String,
    },
    /// A pcapng packet block names an interface no IDB of its section
    /// described.
    #[error("pcapng packet block at offset {offset} names interface {interface}, but the section has {known} interfaces")]
    UnknownInterface {
        /// Where the packet block starts.
        offset: u64,
        /// The interface id in the block.
        interface: u32,
        /// How many interfaces the section described.
        known: usize,
    },
    /// Reading from the underlying stream failed.
    #[error("reading capture at offset {offset}: {source}")]
    Read {
        /// How many bytes had been read successfully.
        offset: u64,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A capture file could not be opened.
    #[error("opening capture {}: {source}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Reading a capture file failed; `source` says where inside it.
    #[error("capture {}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What went wrong inside it.
        #[source]
        source: Box<PcapError>,
    },
}

/// Why a datagram could not be written to a capture.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PcapWriteError {
    /// The payload does not fit in one unfragmented IPv4/UDP datagram.
    #[error("UDP payload of {len} bytes does not fit in one IPv4 datagram (max {max})")]
    PayloadTooLarge {
        /// The payload length.
        len: usize,
        /// The largest payload accepted.
        max: usize,
    },
    /// A frame longer than the writer's snap length.
    #[error("frame of {len} bytes exceeds the snap length {snaplen}")]
    FrameTooLarge {
        /// The frame length.
        len: usize,
        /// The snap length written in the file header.
        snaplen: u32,
    },
    /// The timestamp is past what classic pcap's 32-bit seconds can hold
    /// (year 2106).
    #[error("timestamp {ts_ns} ns does not fit in a pcap record (32-bit seconds)")]
    TimestampOutOfRange {
        /// The timestamp, ns since the Unix epoch.
        ts_ns: u64,
    },
    /// The underlying writer failed.
    #[error("writing record {record} of the capture: {source}")]
    Write {
        /// Zero-based index of the record being written (0 = file header
        /// when no record had been written yet).
        record: u64,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}
