//! Interoperability with an independent client: tests/ws_client.py on the
//! Python `websockets` package, run by the interpreter in
//! `HYDRAVIEW_PYTHON`. Skipped (with a `SKIPPED:` line) when that is unset
//! or lacks `websockets`.

use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use foxglove_live::{Channel, Server};

/// The payload published on channel `tag` at `log_time_ns`.
fn payload(tag: u8, log_time_ns: u64) -> Vec<u8> {
    let mut p = vec![b'h', b'v', tag];
    p.extend_from_slice(&log_time_ns.to_le_bytes());
    p.extend((0..53u8).map(|i| i.wrapping_mul(tag)));
    p
}

fn python() -> Option<String> {
    let Ok(python) = std::env::var("HYDRAVIEW_PYTHON") else {
        println!(
            "SKIPPED: HYDRAVIEW_PYTHON is not set; set it to a Python with websockets \
             (pip install websockets) to run the Python client test"
        );
        return None;
    };
    let ok = Command::new(&python)
        .args(["-c", "import websockets"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        println!(
            "SKIPPED: `{python} -c 'import websockets'` failed; pip install websockets \
             into the interpreter named by HYDRAVIEW_PYTHON"
        );
        return None;
    }
    Some(python)
}

#[test]
fn python_websockets_client_receives_published_messages() {
    let Some(python) = python() else {
        return;
    };
    let server = Arc::new(
        Server::builder()
            .bind("127.0.0.1:0".parse().unwrap())
            .name("hydraview-py")
            .start()
            .unwrap(),
    );
    let schema = "uint8[] data\n";
    let a = server.add_channel(Channel::ros2(
        "/hv/a",
        "sensor_msgs/msg/PointCloud2",
        schema,
    ));
    let b = server.add_channel(Channel::ros2(
        "/hv/b",
        "sensor_msgs/msg/PointCloud2",
        schema,
    ));
    let running = Arc::new(AtomicBool::new(true));
    let publisher = {
        let (server, running) = (Arc::clone(&server), Arc::clone(&running));
        std::thread::spawn(move || {
            let mut t = 1_700_000_000_000_000_000u64;
            while running.load(Ordering::Relaxed) {
                t += 10_000_000;
                server.publish(a, t, &payload(b'a', t));
                server.publish(b, t, &payload(b'b', t));
                std::thread::sleep(Duration::from_millis(10));
            }
        })
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/ws_client.py");
    let url = format!("ws://{}", server.local_addr());
    let output = Command::new(&python)
        .args([script, &url, "/hv/b"])
        .output()
        .expect("run ws_client.py");
    running.store(false, Ordering::Relaxed);
    publisher.join().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "ws_client.py failed: {}\nstdout: {stdout}\nstderr: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    println!("ws_client.py: {stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("JSON line");
    assert_eq!(v["server_name"], "hydraview-py");
    assert_eq!(v["topics"], serde_json::json!(["/hv/a", "/hv/b"]));
    assert_eq!(v["channel"]["id"], b.get());
    assert_eq!(v["channel"]["encoding"], "cdr");
    assert_eq!(v["channel"]["schemaName"], "sensor_msgs/msg/PointCloud2");
    assert_eq!(v["channel"]["schemaEncoding"], "ros2msg");
    assert_eq!(v["subscription_id"], 42);
    let log_time = v["log_time_ns"].as_u64().expect("log time");
    let expected = payload(b'b', log_time);
    assert_eq!(v["payload_len"], expected.len());
    let head: Vec<u8> = v["payload_head"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    assert_eq!(head, &expected[..16]);
    let hex: String = expected.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        v["payload_hex"], hex,
        "payload differs from what was published"
    );
}
