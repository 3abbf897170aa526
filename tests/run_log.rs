//! What `hydraview run` logs on a host with no cameras and a quiet LiDAR
//! socket, in a short real run: the receive buffer it got against the one
//! it asked for, and each missing camera once, not once per retry.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Asked for: not the default, so the line must come from this config.
const ASKED: usize = 3_145_728;

/// How long the daemon runs: its cameras retry 6 to 7 times each (100 ms
/// doubling), which logged 6 to 7 warnings per camera before.
const RUN: Duration = Duration::from_secs(4);

#[test]
fn run_logs_its_receive_buffer_and_each_missing_camera_once() {
    let dir = std::env::temp_dir().join(format!("hv-run-log-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A free loopback port.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let rig = PathBuf::from(ROOT).join("config/rig.toml");
    let config = dir.join("hydraview.toml");
    std::fs::write(
        &config,
        format!(
            "rig = {rig:?}\n[lidar_input]\nsource = \"udp\"\nbind = \"127.0.0.1\"\nport = {port}\n\
             sensor = \"127.0.0.1\"\nrecv_buffer_bytes = {ASKED}\n[camera_input]\nsource = \"v4l2\"\n\
             [transport]\nprefix = \"hv-run-log-{}\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let log = dir.join("stderr.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&config)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("spawn hydraview run");
    let start = Instant::now();
    while start.elapsed() < RUN {
        std::thread::sleep(Duration::from_millis(100));
    }
    // SIGTERM through kill(1), as systemd stops it.
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.wait();
    let text = std::fs::read_to_string(&log).unwrap();

    let line = text
        .lines()
        .find(|l| l.contains("receive buffer") && l.contains(&format!("asked for {ASKED}")))
        .unwrap_or_else(|| panic!("no receive-buffer line:\n{text}"));
    let granted: usize = line
        .split("receive buffer ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no granted size in: {line}"));
    assert!(granted > 0, "{line}");
    if granted < ASKED {
        assert!(
            line.contains("WARN") && line.contains("net.core.rmem_max"),
            "{line}"
        );
    } else {
        assert!(line.contains("INFO"), "{line}");
    }

    for camera in [
        "front",
        "front_right",
        "rear_right",
        "rear",
        "rear_left",
        "front_left",
    ] {
        let field = format!("camera={camera}");
        let warnings: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("WARN") && l.trim_end().ends_with(&field))
            .collect();
        assert_eq!(warnings.len(), 1, "camera {camera}: {warnings:#?}\n{text}");
        assert!(warnings[0].contains("gone: open on"), "{}", warnings[0]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
