//! The daemon configuration file: `DaemonConfig::from_toml_str` on any text.
//! It is parsed as if it were `config/hydraview.toml`, so a config naming a
//! rig file by relative path reads the repository's real rigs.
#![no_main]

use std::path::Path;

use hydraview::config::DaemonConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/hydraview.toml"
    ));
    let _ = DaemonConfig::from_toml_str(text, path);
});
