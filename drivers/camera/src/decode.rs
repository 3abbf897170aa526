//! Decoding one chosen frame straight into caller memory (a loaned shared-memory sample).
//!
//! MJPEG goes through `zune-jpeg` (pure Rust, SIMD), whose `decode_into` writes the RGB
//! pixels into the given slice, so there is no intermediate image. YUYV → RGB is done by
//! hand with BT.601 limited-range integer arithmetic, the convention of UVC webcams.
//!
//! The crate stays on zune-jpeg 0.4.21: on this project's 640×480 4:2:2 frames it decodes
//! 15–20 % faster than every 0.5 release tried (0.5.0, 0.5.8, 0.5.15, 0.5.16-rc3), whose
//! Huffman decoding is slower (docs/camera.md, "Decode speed").

use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

use crate::format::PixelFormat;

/// Why a frame could not be decoded into the caller's buffer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The output slice is not width × height × 3 bytes.
    #[error("output buffer is {got} bytes, a {width}x{height} RGB image needs {need}")]
    OutputSize {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// The source is shorter than its format and size need.
    #[error("{format} source is {got} bytes, {width}x{height} needs {need}")]
    SourceSize {
        /// Source format.
        format: PixelFormat,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// YUYV packs pixel pairs; an odd width is not a YUYV image.
    #[error("YUYV width {width} is odd")]
    OddWidth {
        /// The width.
        width: u32,
    },
    /// The JPEG's own size is not the one the stream was negotiated at.
    #[error("JPEG is {got_w}x{got_h}, stream is {width}x{height}")]
    Dimensions {
        /// Negotiated width.
        width: u32,
        /// Negotiated height.
        height: u32,
        /// JPEG width.
        got_w: u32,
        /// JPEG height.
        got_h: u32,
    },
    /// The JPEG is corrupt or unsupported.
    #[error("corrupt JPEG: {0}")]
    Jpeg(String),
}

fn jpeg_options() -> DecoderOptions {
    // Strict mode turns truncated or garbled entropy data into an error instead of a
    // silently grey lower half, which is how a bad USB transfer usually looks. It costs
    // nothing measurable: it only changes what happens on a marker or bit error.
    // The SIMD paths (AVX2 IDCT and colour conversion) are on by default and chosen at run
    // time; `target-cpu=native` gained only about 2 %, so no build flag is needed.
    DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_strict_mode(true)
}

fn jpeg_error(e: impl std::fmt::Debug) -> DecodeError {
    DecodeError::Jpeg(format!("{e:?}"))
}

/// The (width, height) in a JPEG's header, without decoding the image.
pub fn mjpeg_dimensions(jpeg: &[u8]) -> Result<(u32, u32), DecodeError> {
    let mut dec = JpegDecoder::new_with_options(jpeg, jpeg_options());
    dec.decode_headers().map_err(jpeg_error)?;
    let (w, h) = dec
        .dimensions()
        .ok_or_else(|| DecodeError::Jpeg("no frame header".into()))?;
    Ok((w as u32, h as u32))
}

/// Whether a JPEG lacks Huffman tables and the `AVI1` marker that tells the decoder to use
/// the standard ones: some webcams send such frames.
fn lacks_huffman_tables(jpeg: &[u8]) -> bool {
    let mut i = 2;
    while i + 4 <= jpeg.len() {
        if jpeg[i] != 0xFF {
            return false; // malformed: let the decoder report it
        }
        let marker = jpeg[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
        match marker {
            0xC4 => return false,
            0xE0 if jpeg.get(i + 4..i + 9) == Some(b"AVI1\0") => return false,
            0xDA => return true,
            _ => {}
        }
        i += 2 + len;
    }
    false
}

/// An APP0 `AVI1` segment: makes zune-jpeg fill in the standard (Annex K) Huffman tables.
const AVI1_APP0: [u8; 16] = [
    0xFF, 0xE0, 0x00, 0x0E, b'A', b'V', b'I', b'1', 0, 0, 0, 0, 0, 0, 0, 0,
];

thread_local! {
    /// Reused input buffer for the rare frames that need the AVI1 marker inserted.
    static PATCHED: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Decode a (M)JPEG into `out`, which must be exactly width × height × 3 bytes (RGB,
/// interleaved, row-major). Returns (width, height). JPEGs without Huffman tables (the
/// usual webcam MJPEG) are decoded with the standard tables. A JPEG without its end marker
/// (a short transfer) is an error, although the decoder itself would fill the missing rows.
pub fn decode_mjpeg_into(jpeg: &[u8], out: &mut [u8]) -> Result<(u32, u32), DecodeError> {
    decode_mjpeg_checked(jpeg, None, out)
}

/// [`decode_mjpeg_into`], and when `expect` is given, a JPEG of another size is a
/// [`DecodeError::Dimensions`]. The headers are parsed once for both the check and the
/// decode.
fn decode_mjpeg_checked(
    jpeg: &[u8],
    expect: Option<(u32, u32)>,
    out: &mut [u8],
) -> Result<(u32, u32), DecodeError> {
    if !mjpeg_looks_complete(jpeg) {
        return Err(DecodeError::Jpeg(format!(
            "{} bytes without JPEG start/end markers (truncated?)",
            jpeg.len()
        )));
    }
    if lacks_huffman_tables(jpeg) {
        return PATCHED.with(|cell| {
            let mut buf = cell.borrow_mut();
            buf.clear();
            buf.extend_from_slice(&jpeg[..2]);
            buf.extend_from_slice(&AVI1_APP0);
            buf.extend_from_slice(&jpeg[2..]);
            decode_complete_jpeg(&buf, expect, out)
        });
    }
    decode_complete_jpeg(jpeg, expect, out)
}

fn decode_complete_jpeg(
    jpeg: &[u8],
    expect: Option<(u32, u32)>,
    out: &mut [u8],
) -> Result<(u32, u32), DecodeError> {
    let mut dec = JpegDecoder::new_with_options(jpeg, jpeg_options());
    dec.decode_headers().map_err(jpeg_error)?;
    let (w, h) = dec
        .dimensions()
        .ok_or_else(|| DecodeError::Jpeg("no frame header".into()))?;
    let dims = (w as u32, h as u32);
    if let Some((width, height)) = expect {
        if dims != (width, height) {
            return Err(DecodeError::Dimensions {
                width,
                height,
                got_w: dims.0,
                got_h: dims.1,
            });
        }
    }
    let need = w * h * 3;
    if out.len() != need {
        return Err(DecodeError::OutputSize {
            width: dims.0,
            height: dims.1,
            need,
            got: out.len(),
        });
    }
    // zune-jpeg 0.4.21 can panic on some corrupt streams (an out-of-range
    // slice in its post-processing, found by fuzzing): a bad camera frame
    // must be an error, not a dead decode worker.
    let decoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| dec.decode_into(out)));
    match decoded {
        Ok(result) => result.map_err(jpeg_error)?,
        Err(_) => {
            return Err(DecodeError::Jpeg(
                "the JPEG decoder failed on a corrupt stream".into(),
            ))
        }
    }
    Ok(dims)
}

#[inline]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// Convert packed YUYV 4:2:2 (`src`, at least width × height × 2 bytes) to RGB in `out`
/// (exactly width × height × 3 bytes).
pub fn yuyv_to_rgb_into(
    src: &[u8],
    width: u32,
    height: u32,
    out: &mut [u8],
) -> Result<(), DecodeError> {
    if width % 2 != 0 {
        return Err(DecodeError::OddWidth { width });
    }
    let pixels = width as usize * height as usize;
    let need_src = pixels * 2;
    if src.len() < need_src {
        return Err(DecodeError::SourceSize {
            format: PixelFormat::Yuyv,
            width,
            height,
            need: need_src,
            got: src.len(),
        });
    }
    let need = pixels * 3;
    if out.len() != need {
        return Err(DecodeError::OutputSize {
            width,
            height,
            need,
            got: out.len(),
        });
    }
    // Two pixels per 4-byte macropixel; chunks_exact lets the compiler drop bounds checks.
    for (yuyv, rgb) in src[..need_src].chunks_exact(4).zip(out.chunks_exact_mut(6)) {
        let d = i32::from(yuyv[1]) - 128;
        let e = i32::from(yuyv[3]) - 128;
        let r_off = 409 * e + 128;
        let g_off = -100 * d - 208 * e + 128;
        let b_off = 516 * d + 128;
        let c0 = 298 * (i32::from(yuyv[0]) - 16);
        let c1 = 298 * (i32::from(yuyv[2]) - 16);
        rgb[0] = clamp_u8((c0 + r_off) >> 8);
        rgb[1] = clamp_u8((c0 + g_off) >> 8);
        rgb[2] = clamp_u8((c0 + b_off) >> 8);
        rgb[3] = clamp_u8((c1 + r_off) >> 8);
        rgb[4] = clamp_u8((c1 + g_off) >> 8);
        rgb[5] = clamp_u8((c1 + b_off) >> 8);
    }
    Ok(())
}

/// Decode a frame of the negotiated `format` and size into `out` (width × height × 3 RGB).
pub fn decode_frame_into(
    format: PixelFormat,
    width: u32,
    height: u32,
    bytes: &[u8],
    out: &mut [u8],
) -> Result<(), DecodeError> {
    match format {
        PixelFormat::Yuyv => yuyv_to_rgb_into(bytes, width, height, out),
        PixelFormat::Mjpeg => decode_mjpeg_checked(bytes, Some((width, height)), out).map(|_| ()),
    }
}

/// Cheap completeness check of an MJPEG buffer without decoding it: it must start with
/// SOI and have EOI near its end. A short USB transfer
/// fails this; a decode would find it much later and only for the chosen frame.
pub fn mjpeg_looks_complete(bytes: &[u8]) -> bool {
    if bytes.len() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return false;
    }
    // FF D9 cannot occur inside entropy-coded data (a data FF is stuffed as FF 00), so an
    // EOI near the end, before any padding or trailer the camera appends, marks a
    // complete image.
    let tail = &bytes[bytes.len().saturating_sub(TRAILER_WINDOW).max(2)..];
    tail.windows(2).any(|w| w == [0xFF, 0xD9])
}

/// How far from the end of a buffer the EOI marker is looked for.
const TRAILER_WINDOW: usize = 512;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_reference_pixels() {
        // BT.601 limited range: black, white, and the saturated primaries' YUV values.
        let src = [
            16, 128, 235, 128, // black, white
            81, 90, 145, 240, // red-ish pair (Y=81 and 145 share U=90 V=240)
        ];
        let mut out = [0u8; 12];
        yuyv_to_rgb_into(&src, 4, 1, &mut out).unwrap();
        assert_eq!(&out[0..3], &[0, 0, 0]);
        assert_eq!(&out[3..6], &[255, 255, 255]);
        // Y=81,U=90,V=240 is pure red in BT.601 (255, 0, 0) within rounding.
        let red = &out[6..9];
        assert!(red[0] >= 253 && red[1] <= 2 && red[2] <= 2, "{red:?}");
    }

    #[test]
    fn yuyv_size_errors() {
        let mut out = [0u8; 12];
        assert!(matches!(
            yuyv_to_rgb_into(&[0; 7], 4, 1, &mut out),
            Err(DecodeError::SourceSize {
                need: 8,
                got: 7,
                ..
            })
        ));
        assert!(matches!(
            yuyv_to_rgb_into(&[0; 8], 4, 1, &mut out[..11]),
            Err(DecodeError::OutputSize {
                need: 12,
                got: 11,
                ..
            })
        ));
        assert!(matches!(
            yuyv_to_rgb_into(&[0; 8], 3, 1, &mut out[..9]),
            Err(DecodeError::OddWidth { width: 3 })
        ));
    }

    #[test]
    fn mjpeg_garbage_is_an_error_not_a_panic() {
        let mut out = vec![0u8; 16 * 16 * 3];
        assert!(decode_mjpeg_into(&[], &mut out).is_err());
        assert!(decode_mjpeg_into(&[0xFF, 0xD8, 0xFF], &mut out).is_err());
        assert!(decode_mjpeg_into(&[0x12; 300], &mut out).is_err());
    }

    #[test]
    fn completeness_check() {
        assert!(mjpeg_looks_complete(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9]));
        assert!(mjpeg_looks_complete(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9, 0, 0]));
        assert!(!mjpeg_looks_complete(&[0xFF, 0xD8, 1, 2, 3, 4]));
        assert!(!mjpeg_looks_complete(&[0x00, 0xD8, 1, 2, 0xFF, 0xD9]));
        assert!(!mjpeg_looks_complete(&[]));
    }
}
