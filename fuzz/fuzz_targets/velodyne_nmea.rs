//! NMEA sentences (the GPS echo inside position packets):
//! `nmea::parse_sentence` on any text, and the time arithmetic of what it
//! accepts.
//!
//! A random mutation almost never keeps the XOR checksum right, so when the
//! first byte's low bit is set the checksum is recomputed and the field
//! parsers behind it get fuzzed too; otherwise the text goes in as is.
#![no_main]

use libfuzzer_sys::fuzz_target;
use velodyne::position::nmea::{checksum, parse_sentence, Nmea};

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let text = String::from_utf8_lossy(rest);
    let text = if selector & 1 != 0 {
        let body = text.strip_prefix('$').unwrap_or(&text);
        let body = body.rsplit_once('*').map_or(body, |(b, _)| b);
        format!("${body}*{:02X}\r\n", checksum(body.as_bytes()))
    } else {
        text.into_owned()
    };
    if let Ok(Nmea::Rmc(rmc)) = parse_sentence(&text) {
        if let Some(t) = rmc.time {
            let s = t.seconds_past_hour();
            assert!(
                (0.0..3601.0).contains(&s),
                "{s} s past the hour from {text:?}"
            );
        }
        if let Some(d) = rmc.date {
            let _ = d.days_since_unix_epoch();
        }
        let _ = rmc.utc_top_of_hour_unix_s();
    }
});
