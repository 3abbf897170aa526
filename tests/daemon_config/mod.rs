//! The daemon config the `hydraview run` tests start it with: the demo
//! fixture replayed in real time as both sensors.

use std::path::{Path, PathBuf};

/// Writes `hydraview.toml` into `dir` for the fixture in `fx` (its
/// `rig.toml`, `lidar.pcap` and `cameras/`) under service `prefix`.
pub fn write_config(dir: &Path, fx: &Path, prefix: &str) -> PathBuf {
    let text = format!(
        r#"
rig = "{rig}"
[lidar_input]
source = "pcap"
path = "{pcap}"
pace = "realtime"
[camera_input]
source = "recording"
dir = "{cams}"
pace = "realtime"
[transport]
prefix = "{prefix}"
[logging]
summary_period_s = 1
[watchdog]
ready_timeout_s = 30
stall_timeout_s = 5
"#,
        rig = fx.join("rig.toml").display(),
        pcap = fx.join("lidar.pcap").display(),
        cams = fx.join("cameras").display(),
    );
    let path = dir.join("hydraview.toml");
    std::fs::write(&path, text).unwrap();
    path
}
