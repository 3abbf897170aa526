//! `examples/python_subscriber.py` (PyPI `iceoryx2==0.10.0` + NumPy) reads
//! frames this test publishes, and sees the same header and layers.
//!
//! Needs a Python with those packages: `HYDRAVIEW_PYTHON` names the
//! interpreter (default `python3`). Without them the test fails and says
//! how to install them; it never passes silently.

mod transport_common;

use std::process::Command;
use std::time::Duration;

use hydraview::transport::FusedPublisher;
use transport_common::*;

fn python() -> String {
    std::env::var("HYDRAVIEW_PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

#[test]
fn python_example_reads_header_and_layers_into_numpy() {
    let py = python();
    let probe = Command::new(&py)
        .args(["-c", "import iceoryx2, numpy"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run `{py}` ({e}); set HYDRAVIEW_PYTHON"));
    assert!(
        probe.status.success(),
        "`{py}` lacks iceoryx2/numpy: run `{py} -m pip install iceoryx2==0.10.0 numpy` \
         (or point HYDRAVIEW_PYTHON at a venv that has them)\n{}",
        String::from_utf8_lossy(&probe.stderr)
    );
    let prefix = prefix("python");
    let publisher = FusedPublisher::builder()
        .prefix(&prefix)
        .cameras(&layout())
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
