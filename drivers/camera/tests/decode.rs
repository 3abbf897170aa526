//! MJPEG and YUYV decoding into caller memory, against reference pixels.

mod common;

use camera::decode::{decode_frame_into, mjpeg_dimensions};
use camera::{decode_mjpeg_into, yuyv_to_rgb_into, DecodeError, PixelFormat};
use common::*;

#[test]
fn mjpeg_decodes_into_caller_buffer_close_to_source_pixels() {
    let (w, h) = (640u32, 480u32);
    let src = pattern(w, h, 3);
    let jpeg = encode_jpeg(&src, w, h, 95);
    let mut out = vec![0u8; (w * h * 3) as usize];
    let ptr = out.as_ptr();
    let dims = decode_mjpeg_into(&jpeg, &mut out).unwrap();
    assert_eq!(dims, (w, h));
    assert_eq!(out.as_ptr(), ptr, "decoded in place, no reallocation");
    let mad = mean_abs_diff(&out, &src);
    assert!(mad < 3.0, "mean abs diff {mad}");
    // Spot-check a pixel inside the bar and one outside (blue channel 230 vs 40).
    let px = |x: u32, y: u32| &out[((y * w + x) * 3) as usize..][..3];
    assert!(px(3 * 16 + 16, 240)[2] > 200, "{:?}", px(64, 240));
    assert!(px(400, 240)[2] < 70, "{:?}", px(400, 240));
}

#[test]
fn webcam_mjpeg_without_huffman_tables_decodes_identically() {
    let (w, h) = (320u32, 240u32);
    let jpeg = jpeg_frame(w, h, 1);
    let stripped = strip_huffman_tables(&jpeg);
    assert!(stripped.len() < jpeg.len(), "DHT removed");
    let mut a = vec![0u8; (w * h * 3) as usize];
    let mut b = vec![0u8; (w * h * 3) as usize];
    decode_mjpeg_into(&jpeg, &mut a).unwrap();
    decode_mjpeg_into(&stripped, &mut b).unwrap();
    assert_eq!(a, b);
}

#[test]
fn size_mismatch_and_corruption_are_errors() {
    let (w, h) = (64u32, 48u32);
    let jpeg = jpeg_frame(w, h, 0);
    let mut small = vec![0u8; (w * h * 3) as usize - 1];
    assert!(matches!(
        decode_mjpeg_into(&jpeg, &mut small),
        Err(DecodeError::OutputSize {
            need: 9216,
            got: 9215,
            ..
        })
    ));
    let mut big = vec![0u8; (w * h * 3) as usize + 3];
    assert!(matches!(
        decode_mjpeg_into(&jpeg, &mut big),
        Err(DecodeError::OutputSize { .. })
    ));
    let mut out = vec![0u8; (w * h * 3) as usize];
    // Truncated in the middle of the entropy-coded data.
    let truncated = &jpeg[..jpeg.len() * 2 / 3];
    assert!(decode_mjpeg_into(truncated, &mut out).is_err());
    // Header only.
    assert!(decode_mjpeg_into(&jpeg[..20], &mut out).is_err());
    // The stream is negotiated at 640x480 but the JPEG is 64x48.
    assert!(matches!(
        decode_frame_into(
            PixelFormat::Mjpeg,
            640,
            480,
            &jpeg,
            &mut vec![0; 640 * 480 * 3]
        ),
        Err(DecodeError::Dimensions {
            got_w: 64,
            got_h: 48,
            ..
        })
    ));
    assert_eq!(mjpeg_dimensions(&jpeg).unwrap(), (64, 48));
    // Every truncation point: an error or (rarely, at the very end) success, never a panic.
    for cut in (0..jpeg.len()).step_by(37) {
        let _ = decode_mjpeg_into(&jpeg[..cut], &mut out);
    }
}

/// BT.601 limited-range forward transform, to build YUYV from known RGB.
fn rgb_to_yuv(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    let (r, g, b) = (f64::from(r), f64::from(g), f64::from(b));
    let y = 16.0 + 0.257 * r + 0.504 * g + 0.098 * b;
    let u = 128.0 - 0.148 * r - 0.291 * g + 0.439 * b;
    let v = 128.0 + 0.439 * r - 0.368 * g - 0.071 * b;
    (y.round() as u8, u.round() as u8, v.round() as u8)
}

#[test]
fn yuyv_round_trips_known_rgb() {
    let (w, h) = (64u32, 8u32);
    // Pairs of equal pixels so 4:2:2 chroma sharing loses nothing.
    let mut rgb = Vec::new();
    let mut yuyv = Vec::new();
    for i in 0..(w * h / 2) {
        let (r, g, b) = (
            (i * 7 % 256) as u8,
            (i * 13 % 256) as u8,
            (i * 29 % 256) as u8,
        );
        let (y, u, v) = rgb_to_yuv(r, g, b);
        yuyv.extend_from_slice(&[y, u, y, v]);
        rgb.extend_from_slice(&[r, g, b, r, g, b]);
    }
    let mut out = vec![0u8; (w * h * 3) as usize];
    yuyv_to_rgb_into(&yuyv, w, h, &mut out).unwrap();
    let worst = out
        .iter()
        .zip(&rgb)
        .map(|(a, b)| a.abs_diff(*b))
        .max()
        .unwrap_or(0);
    assert!(worst <= 3, "worst channel error {worst}");
    // Through the format dispatcher, and with driver padding after the image.
    yuyv.extend_from_slice(&[0; 64]);
    let mut out2 = vec![0u8; (w * h * 3) as usize];
    decode_frame_into(PixelFormat::Yuyv, w, h, &yuyv, &mut out2).unwrap();
    assert_eq!(out, out2);
}

/// A corrupt stream the fuzzer found that makes zune-jpeg 0.4.21 panic
/// inside its post-processing: it must come back as an error.
#[test]
fn a_stream_that_panics_the_jpeg_decoder_is_an_error() {
    let bytes = include_bytes!("data/zune_jpeg_panic.jpg");
    let mut out = vec![0u8; 320 * 240 * 3];
    let r = camera::decode::decode_frame_into(
        camera::format::PixelFormat::Mjpeg,
        320,
        240,
        bytes,
        &mut out,
    );
    assert!(r.is_err(), "{r:?}");
}
