//! Rig files: `Rig::from_toml_str` on any text, and the documented round
//! trip: a rig it accepts, written with `to_toml_string`, reads back equal.
#![no_main]

use hydraview::rig::Rig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(rig) = Rig::from_toml_str(text) else {
        return;
    };
    let written = rig.to_toml_string();
    let again = Rig::from_toml_str(&written)
        .unwrap_or_else(|e| panic!("written rig does not read back: {e}\n{written}"));
    assert_eq!(again, rig, "rig changed through to_toml_string:\n{written}");
});
