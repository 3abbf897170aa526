//! The daemon's way into the process-wide iceoryx2 config choice of the
//! wire crate (`hydraview_wire::node`): the same choice, with config files
//! read by a TOML parser that names the offending key, and the choice
//! logged.

use std::path::Path;

use hydraview_wire::node::use_iceoryx2_config_with;
use hydraview_wire::{Iceoryx2ConfigSource, TransportError};
use iceoryx2::prelude::Config;

/// Reads an iceoryx2 config file (keys left out keep iceoryx2's defaults,
/// as in `Config::from_file`), with the TOML error in the message.
pub fn read_iceoryx2_config(path: &Path) -> Result<Config, TransportError> {
    let err = |reason: String| TransportError::Iceoryx2Config {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    toml::from_str::<Config>(&text).map_err(|e| err(format!("not an iceoryx2 config: {e}")))
}

/// Chooses this process's iceoryx2 config (see
/// `hydraview_wire::use_iceoryx2_config`): the file `named` (the daemon's
/// `transport.iceoryx2_config`), or when None what iceoryx2 itself would
/// find, or its defaults; files are read by [`read_iceoryx2_config`]. Call
/// it before the first publisher or subscriber. A file in use is logged at
/// info, the defaults at debug.
pub fn use_iceoryx2_config(named: Option<&Path>) -> Result<Iceoryx2ConfigSource, TransportError> {
    let source = use_iceoryx2_config_with(named, read_iceoryx2_config)?;
    if source == Iceoryx2ConfigSource::Defaults {
        tracing::debug!("iceoryx2 config: {source}");
    } else {
        tracing::info!("iceoryx2 config: {source}");
    }
    Ok(source)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_file_names_the_key() {
        let dir = std::env::temp_dir().join(format!("hv-iox2cfg-daemon-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch dir");
        let broken = dir.join("broken.toml");
        std::fs::write(&broken, "[global]\nprefix = 7\n").expect("write");
        let msg = read_iceoryx2_config(&broken).unwrap_err().to_string();
        assert!(
            msg.contains("broken.toml") && msg.contains("prefix"),
            "{msg}"
        );
        let good = dir.join("good.toml");
        std::fs::write(&good, "[global]\nprefix = \"hvgood_\"\n").expect("write");
        let config = read_iceoryx2_config(&good).expect("good");
        assert_eq!(config.global.prefix.to_string(), "hvgood_");
        let msg = read_iceoryx2_config(&dir.join("missing.toml"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("missing.toml"), "{msg}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
