//! `examples/python_subscriber.py` (PyPI `iceoryx2==0.10.0` + NumPy) reads
//! frames this test publishes, and sees the same header and layers.
//!
//! Needs a Python with those packages: `HYDRAVIEW_PYTHON` names the
//! interpreter. CI sets it (`.ci/run` installs the packages in a venv), and
//! then a missing package fails the test. Unset, the test tries `python3`
//! and, on a machine with only the Rust toolchain, prints SKIPPED with the
//! reason and how to install them instead of failing the README's command.

mod python_common;
mod transport_common;

use std::process::Command;
use std::time::Duration;

use hydraview::transport::header::{camera_model, WireCameraModel};
use hydraview::transport::FusedPublisher;
use transport_common::*;

#[test]
fn python_example_reads_header_and_layers_into_numpy() {
    let Some(py) = python_common::python_with("iceoryx2, numpy", "iceoryx2==0.10.0 numpy") else {
        return;
    };
    let prefix = prefix("python");
    // One camera distorted, one rectified: the reader must see each
    // camera's lens model and the K in use.
    let models = [
        WireCameraModel {
            model: camera_model::DISTORTED,
            fx: 452.25,
            cx: 32.5,
            distortion: [-0.3, 0.1, 0.0, 0.0, 0.0],
            ..WireCameraModel::default()
        },
        WireCameraModel {
            model: camera_model::RECTIFIED,
            fx: 373.125,
            cx: 15.25,
            ..WireCameraModel::default()
        },
    ];
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
        .camera_models(&models)
        .create()
        .expect("publisher");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/python_subscriber.py");
    let mut cmd = Command::new(&py);
    cmd.args([
        script,
        "--prefix",
        &prefix,
        "--count",
        "4",
        "--checksum",
        "--wait",
        "30",
        "--timeout",
        "30",
    ]);
    let mut peer = Peer::spawn(cmd);
    let sent = publish_until_exit(
        &publisher,
        &mut peer,
        0,
        Duration::from_millis(30),
        Duration::from_secs(90),
    );
    let lines: Vec<String> = peer.lines.try_iter().collect();
    let frames: Vec<&String> = lines.iter().filter(|l| l.starts_with("seq=")).collect();
    assert_eq!(frames.len(), 4, "python printed {lines:?}");
    for line in frames {
        assert!(
            line.contains(" models=D:452.250:32.500,R:373.125:15.250 "),
            "camera models in {line:?}"
        );
        let (seq, seen) = parse_view_line(line);
        let want = sent
            .get(&seq)
            .unwrap_or_else(|| panic!("python saw sequence {seq}, never sent"));
        assert_eq!(
            &seen, want,
            "python's frame {seq} differs from what was written"
        );
    }
}
