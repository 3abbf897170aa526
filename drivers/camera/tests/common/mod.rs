//! Helpers shared by the integration tests: real JPEG frames made with `jpeg-encoder`.
#![allow(dead_code)]

use jpeg_encoder::{ColorType, Encoder};

/// A smooth, frame-dependent RGB test pattern (gradients and a moving bar), the kind of
/// content JPEG keeps well, so decoded pixels can be compared to it.
pub fn pattern(width: u32, height: u32, frame: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((width * height * 3) as usize);
    let bar = (frame * 16) % width;
    for y in 0..height {
        for x in 0..width {
            let in_bar = x >= bar && x < bar + 32;
            rgb.push((x * 255 / width.max(1)) as u8);
            rgb.push((y * 255 / height.max(1)) as u8);
            rgb.push(if in_bar { 230 } else { 40 });
        }
    }
    rgb
}

/// Encode RGB as a baseline JPEG (4:2:0 by default in jpeg-encoder).
pub fn encode_jpeg(rgb: &[u8], width: u32, height: u32, quality: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let enc = Encoder::new(&mut out, quality);
    enc.encode(rgb, width as u16, height as u16, ColorType::Rgb)
        .expect("encoding a test pattern");
    out
}

/// One JPEG frame of the pattern.
pub fn jpeg_frame(width: u32, height: u32, frame: u32) -> Vec<u8> {
    encode_jpeg(&pattern(width, height, frame), width, height, 90)
}

/// Remove every DHT (Huffman table) segment: what UVC webcams send (MJPEG relies on the
/// standard tables of JPEG Annex K, which jpeg-encoder uses by default).
pub fn strip_huffman_tables(jpeg: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(jpeg.len());
    out.extend_from_slice(&jpeg[..2]);
    let mut i = 2;
    while i + 4 <= jpeg.len() {
        assert_eq!(jpeg[i], 0xFF, "segment marker at {i}");
        let marker = jpeg[i + 1];
        let len = u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]) as usize;
        if marker == 0xDA {
            // Start of scan: the rest is entropy-coded data up to EOI.
            out.extend_from_slice(&jpeg[i..]);
            return out;
        }
        if marker != 0xC4 {
            out.extend_from_slice(&jpeg[i..i + 2 + len]);
        }
        i += 2 + len;
    }
    panic!("no SOS segment");
}

/// Mean absolute difference of two equally long byte slices.
pub fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    let sum: u64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| u64::from(x.abs_diff(y)))
        .sum();
    sum as f64 / a.len() as f64
}
