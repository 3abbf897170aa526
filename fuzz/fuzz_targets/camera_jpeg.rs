//! The MJPEG decode path on corrupt frames: `decode_mjpeg_into` into a buffer
//! of the size the header claims, and `decode_frame_into` at the negotiated
//! size of the demo cameras (320×240), as the pipeline calls it.
#![no_main]

use camera::decode::{decode_frame_into, decode_mjpeg_into, mjpeg_dimensions};
use camera::format::PixelFormat;
use libfuzzer_sys::fuzz_target;

/// Largest header-claimed image decoded into a fresh buffer: beyond it the
/// fuzzer would only measure the allocator.
const MAX_PIXELS: usize = 1 << 21;

fuzz_target!(|data: &[u8]| {
    // The decoder catches zune-jpeg's own panics on corrupt streams; the
    // default (abort) hook would kill the run before that catch. A panic
    // that escapes still reaches libfuzzer-sys's catch_unwind, which aborts.
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let mut negotiated = vec![0u8; 320 * 240 * 3];
    let _ = decode_frame_into(PixelFormat::Mjpeg, 320, 240, data, &mut negotiated);

    if let Ok((w, h)) = mjpeg_dimensions(data) {
        let pixels = w as usize * h as usize;
        if pixels <= MAX_PIXELS {
            let mut out = vec![0u8; pixels * 3];
            if let Ok(dims) = decode_mjpeg_into(data, &mut out) {
                assert_eq!(dims, (w, h), "decoded size differs from the header's");
            }
            // One pixel short must be refused, never written past.
            if let Some(short) = out.get_mut(3..) {
                assert!(decode_mjpeg_into(data, short).is_err() || pixels == 0);
            }
        }
    }
});
