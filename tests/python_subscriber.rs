//! `examples/python_subscriber.py` (PyPI `iceoryx2==0.10.0` + NumPy) reads
//! frames this test publishes, and sees the same header and layers.
//!
//! Needs a Python with those packages: `HYDRAVIEW_PYTHON` names the
//! interpreter. CI sets it (`.ci/run` installs the packages in a venv), and
//! then a missing package fails the test. Unset, the test tries `python3`
//! and, on a machine with only the Rust toolchain, prints SKIPPED with the
//! reason and how to install them instead of failing the README's command.

mod transport_common;

use std::process::Command;
use std::time::Duration;

use hydraview::transport::FusedPublisher;
use transport_common::*;

#[test]
fn python_example_reads_header_and_layers_into_numpy() {
    let required = std::env::var("HYDRAVIEW_PYTHON").ok();
    let py = required.clone().unwrap_or_else(|| "python3".to_owned());
    let probe = Command::new(&py)
        .args(["-c", "import iceoryx2, numpy"])
        .output();
    let missing = match &probe {
        Ok(out) if out.status.success() => None,
        Ok(out) => Some(String::from_utf8_lossy(&out.stderr).into_owned()),
        Err(e) => Some(format!("cannot run `{py}`: {e}")),
    };
    if let Some(why) = missing {
        let how = format!(
            "`{py}` lacks iceoryx2/numpy: run `{py} -m pip install iceoryx2==0.10.0 numpy` \
             (or point HYDRAVIEW_PYTHON at a venv that has them)\n{why}"
        );
        assert!(
            required.is_none(),
            "HYDRAVIEW_PYTHON is set, so this must run: {how}"
        );
        println!("SKIPPED: {how}");
        return;
    }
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
