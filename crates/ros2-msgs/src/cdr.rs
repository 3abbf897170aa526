//! A minimal CDR (XCDR1, little-endian) writer and reader.
//!
//! Alignment is relative to the first byte after the 4-byte encapsulation
//! header (`00 01 00 00`), as in DDS and rosbag2: every primitive of size
//! `n` starts at an offset that is a multiple of `n` (8-byte types included,
//! which XCDR1 aligns to 8). Strings are a `u32` length counting the
//! terminating NUL, the bytes, then the NUL; sequences are a `u32` element
//! count then the elements; fixed arrays have no count.

use crate::error::DecodeError;

/// The encapsulation header of plain CDR, little-endian (`CDR_LE`), options 0.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends CDR-encoded values to a byte vector.
///
/// [`CdrWriter::new`] writes the encapsulation header; alignment counts
/// from the byte after it, so the writer may append to a buffer that
/// already holds other bytes.
#[derive(Debug)]
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
    origin: usize,
}

impl<'a> CdrWriter<'a> {
    /// Starts a CDR message at the end of `buf`, writing the 4-byte header.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        let origin = buf.len();
        Self { buf, origin }
    }

    /// Bytes written since the header (the CDR body offset of the next byte).
    pub fn position(&self) -> usize {
        self.buf.len() - self.origin
    }

    /// Reserves room for `additional` more bytes.
    pub fn reserve(&mut self, additional: usize) {
        self.buf.reserve(additional);
    }

    /// Pads with zeros until the body offset is a multiple of `n`.
    #[inline]
    pub fn align(&mut self, n: usize) {
        let rem = self.position() % n;
        if rem != 0 {
            self.buf.resize(self.buf.len() + (n - rem), 0);
        }
    }

    /// Writes a `uint8`/`byte`/`char`.
    #[inline]
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes a `bool` as one byte, 0 or 1.
    #[inline]
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes an aligned `uint16`.
    #[inline]
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `uint32`.
    #[inline]
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `int32`.
    #[inline]
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `uint64` (8-byte alignment, XCDR1).
    #[inline]
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `float32`.
    #[inline]
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `float64` (8-byte alignment, XCDR1).
    #[inline]
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a sequence length (`u32`). Lengths above `u32::MAX` are a
    /// caller bug: ROS 2 cannot represent them; they are saturated.
    #[inline]
    pub fn seq_len(&mut self, len: usize) {
        self.u32(u32::try_from(len).unwrap_or(u32::MAX));
    }

    /// Writes a `string`: length including the NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.seq_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `uint8[]` sequence: count then bytes.
    pub fn bytes(&mut self, data: &[u8]) {
        self.seq_len(data.len());
        self.buf.extend_from_slice(data);
    }

    /// Writes a fixed-size `uint8[N]` array: bytes only, no count.
    pub fn byte_array(&mut self, data: &[u8]) {
        self.buf.extend_from_slice(data);
    }

    /// Writes a `float64[]` sequence: count then aligned values.
    pub fn f64_seq(&mut self, values: &[f64]) {
        self.seq_len(values.len());
        self.f64_array(values);
    }

    /// Writes a fixed-size `float64[N]` array: values only, no count.
    pub fn f64_array(&mut self, values: &[f64]) {
        if values.is_empty() {
            return;
        }
        self.align(8);
        for v in values {
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
    }

    /// Appends `len` zero bytes (body offset not aligned) and returns them
    /// for the caller to fill: how point data goes straight into the buffer.
    pub fn raw_zeroed(&mut self, len: usize) -> &mut [u8] {
        let start = self.buf.len();
        self.buf.resize(start + len, 0);
        &mut self.buf[start..]
    }
}

/// Reads CDR-encoded values from a byte slice, with typed errors and no
/// panics on any input.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the 4-byte encapsulation header (CDR little-endian) and
    /// positions the reader at the body.
    pub fn new(message: &'a [u8]) -> Result<Self, DecodeError> {
        let Some((header, body)) = message.split_first_chunk::<4>() else {
            return Err(DecodeError::Truncated {
                offset: 0,
                needed: 4,
                available: message.len(),
            });
        };
        // The options bytes (2 and 3) may hold padding counts: ignored.
        if header[0] != 0x00 || header[1] != 0x01 {
            return Err(DecodeError::UnsupportedEncapsulation([
                header[0], header[1],
            ]));
        }
        Ok(Self { body, pos: 0 })
    }

    /// The body offset of the next byte.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.body.len().saturating_sub(self.pos)
    }

    fn align(&mut self, n: usize) -> Result<(), DecodeError> {
        let rem = self.pos % n;
        if rem != 0 {
            self.take(n - rem)?;
        }
        Ok(())
    }

    fn take(&mut self, len: usize) -> Result<&'a [u8], DecodeError> {
        let available = self.remaining();
        if len > available {
            return Err(DecodeError::Truncated {
                offset: self.pos,
                needed: len,
                available,
            });
        }
        let start = self.pos;
        self.pos += len;
        Ok(&self.body[start..start + len])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        self.align(N)?;
        let bytes = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Reads a fixed-size `uint8[len]` array (no length prefix).
    pub fn fixed_bytes(&mut self, len: usize) -> Result<&'a [u8], DecodeError> {
        self.take(len)
    }

    /// Reads a `uint8`.
    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take(1)?[0])
    }

    /// Reads a `bool`; any byte other than 0 or 1 is an error.
    pub fn bool(&mut self) -> Result<bool, DecodeError> {
        let offset = self.pos;
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(DecodeError::InvalidBool { offset, value }),
        }
    }

    /// Reads an aligned `uint16`.
    pub fn u16(&mut self) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    /// Reads an aligned `uint32`.
    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// Reads an aligned `int32`.
    pub fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// Reads an aligned `float32`.
    pub fn f32(&mut self) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.array()?))
    }

    /// Reads an aligned `float64`.
    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// Reads a sequence length and checks that `len * elem_size` bytes can
    /// still follow, so a forged length never allocates.
    pub fn seq_len(&mut self, elem_size: usize) -> Result<usize, DecodeError> {
        let offset = self.pos;
        let len = self.u32()? as usize;
        let bytes = len.checked_mul(elem_size.max(1));
        match bytes {
            Some(b) if b <= self.remaining() => Ok(len),
            _ => Err(DecodeError::LengthTooLarge {
                offset,
                len,
                available: self.remaining(),
            }),
        }
    }

    /// Reads a `string` (length with NUL, bytes, NUL) as UTF-8.
    pub fn string(&mut self) -> Result<String, DecodeError> {
        let offset = self.pos;
        let len = self.seq_len(1)?;
        let bytes = self.take(len)?;
        let Some((&0, text)) = bytes.split_last() else {
            return Err(DecodeError::MissingNul { offset });
        };
        std::str::from_utf8(text)
            .map(str::to_owned)
            .map_err(|_| DecodeError::InvalidUtf8 { offset })
    }

    /// Reads a `uint8[]` sequence, borrowed from the input.
    pub fn bytes(&mut self) -> Result<&'a [u8], DecodeError> {
        let len = self.seq_len(1)?;
        self.take(len)
    }

    /// Reads a fixed-size `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], DecodeError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }
}
