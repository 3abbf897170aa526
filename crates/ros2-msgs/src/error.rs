//! Decoding errors.

/// Why a CDR message could not be decoded. Offsets count from the byte
/// after the 4-byte encapsulation header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The input ends before a value.
    #[error("truncated CDR at body offset {offset}: {needed} bytes needed, {available} left")]
    Truncated {
        /// Where the value starts.
        offset: usize,
        /// Bytes the value needs.
        needed: usize,
        /// Bytes left in the input.
        available: usize,
    },
    /// The encapsulation header is not plain CDR little-endian (`00 01`).
    #[error("unsupported CDR encapsulation {0:02x?} (only CDR_LE 00 01 is read)")]
    UnsupportedEncapsulation([u8; 2]),
    /// A sequence or string length larger than the rest of the input.
    #[error("sequence length {len} at body offset {offset} exceeds the {available} bytes left")]
    LengthTooLarge {
        /// Where the length field starts.
        offset: usize,
        /// The length read.
        len: usize,
        /// Bytes left in the input after the length field.
        available: usize,
    },
    /// A string whose last byte is not NUL (or whose length is 0).
    #[error("string at body offset {offset} is not NUL-terminated")]
    MissingNul {
        /// Where the string's length field starts.
        offset: usize,
    },
    /// A string that is not UTF-8.
    #[error("string at body offset {offset} is not UTF-8")]
    InvalidUtf8 {
        /// Where the string's length field starts.
        offset: usize,
    },
    /// A `bool` byte other than 0 or 1.
    #[error("bool at body offset {offset} has value {value} (0 or 1 expected)")]
    InvalidBool {
        /// Where the byte is.
        offset: usize,
        /// The byte read.
        value: u8,
    },
}
