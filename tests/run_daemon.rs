//! `hydraview run` as systemd runs it: the fixture recording replayed as
//! the LiDAR and camera sources, a real unix datagram socket as
//! `NOTIFY_SOCKET` (a path, then an abstract `@name`), `WATCHDOG_USEC` set.
//! READY, STATUS and WATCHDOG must arrive, and SIGTERM must stop the daemon
//! cleanly (STOPPING=1, exit 0).

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod daemon_config;
use daemon_config::write_config;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn fixture(rel: &str) -> PathBuf {
    let p = Path::new(ROOT).join("fixtures/demo").join(rel);
    assert!(
        p.exists(),
        "fixture {} is missing; regenerate it as fixtures/README.md says",
        p.display()
    );
    p
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hv-run-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Kills the daemon if the test fails half-way.
struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Collects notification datagrams until `until` holds or the deadline.
fn collect(
    rx: &UnixDatagram,
    got: &mut Vec<String>,
    deadline: Instant,
    until: impl Fn(&[String]) -> bool,
) -> bool {
    let mut buf = vec![0u8; 4096];
    while Instant::now() < deadline {
        if until(got) {
            return true;
        }
        match rx.recv(&mut buf) {
            Ok(n) => got.push(String::from_utf8_lossy(&buf[..n]).into_owned()),
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("notify socket recv: {e}"),
        }
    }
    until(got)
}

fn has(got: &[String], line: &str) -> bool {
    got.iter().any(|m| m.lines().any(|l| l == line))
}

fn statuses(got: &[String]) -> Vec<&str> {
    got.iter()
        .flat_map(|m| m.lines())
        .filter_map(|l| l.strip_prefix("STATUS="))
        .collect()
}

fn run_once(tag: &str, rx: UnixDatagram, notify_socket: &str) {
    rx.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let dir = scratch(tag);
    let config = write_config(
        &dir,
        &fixture(""),
        &format!("hv-run-test-{tag}-{}", std::process::id()),
    );
    let child = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&config)
        .env("NOTIFY_SOCKET", notify_socket)
        .env("WATCHDOG_USEC", "2000000")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr.log")).unwrap())
        .spawn()
        .expect("spawn hydraview run");
    let mut daemon = Daemon(child);
    let mut got = Vec::new();

    // Generous: a debug build on a loaded two-core CI machine.
    let deadline = Instant::now() + Duration::from_secs(60);
    let up = collect(&rx, &mut got, deadline, |g| {
        has(g, "READY=1") && has(g, "WATCHDOG=1")
    });
    if !up {
        let _ = daemon.0.kill();
        let _ = daemon.0.wait();
        let out = std::fs::read_to_string(dir.join("stderr.log")).unwrap_or_default();
        panic!("no READY=1 and WATCHDOG=1 within 60 s; got {got:?}\nstderr:\n{out}");
    }
    let ready_at = got.iter().position(|m| m.contains("READY=1")).unwrap();
    let first_ping = got.iter().position(|m| m.contains("WATCHDOG=1")).unwrap();
    assert!(
        ready_at <= first_ping,
        "watchdog ping before READY: {got:?}"
    );
    let st = statuses(&got);
    assert!(
        st.iter()
            .any(|s| s.contains("streaming: lidar and 6 cameras")),
        "no READY status naming the sensors: {st:?}"
    );
    assert!(
        st.iter()
            .any(|s| s.contains(" scans, ") && s.contains("latency p50")),
        "no STATUS with rates and latency: {st:?}"
    );

    let pid = daemon.0.id().to_string();
    let kill = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(kill.success(), "kill -TERM {pid}");
    let stopped = collect(
        &rx,
        &mut got,
        Instant::now() + Duration::from_secs(30),
        |g| has(g, "STOPPING=1") && statuses(g).contains(&"stopped"),
    );
    assert!(
        stopped,
        "no STOPPING=1 / STATUS=stopped after SIGTERM: {got:?}"
    );
    assert!(
        statuses(&got).contains(&"SIGTERM: stopping"),
        "the replay ended before SIGTERM arrived, or SIGTERM was not handled: {got:?}"
    );

    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = daemon.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "daemon still running 30 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "exit status after SIGTERM: {status:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_notifies_systemd_and_stops_on_sigterm() {
    // A socket file, as systemd passes it (/run/systemd/notify).
    let dir = scratch("sock");
    let path = dir.join("notify.sock");
    let rx = UnixDatagram::bind(&path).unwrap();
    run_once("path", rx, path.to_str().unwrap());
    let _ = std::fs::remove_dir_all(&dir);

    // An abstract socket name (`@…`), as systemd uses in containers.
    use std::os::linux::net::SocketAddrExt;
    let name = format!("hv-run-test-{}", std::process::id());
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    let rx = UnixDatagram::bind_addr(&addr).unwrap();
    run_once("abstract", rx, &format!("@{name}"));
}

#[test]
fn bad_config_fails_with_the_field_named() {
    let dir = scratch("bad");
    let config = dir.join("hydraview.toml");
    std::fs::write(
        &config,
        format!(
            "rig = \"{}\"\n[lidar_input]\nport = 0\n",
            fixture("rig.toml").display()
        ),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("lidar_input.port") && err.contains("hydraview.toml"),
        "{err}"
    );

    // --check accepts the shipped example and says what would run.
    let out = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["run", "--check", "--config"])
        .arg(Path::new(ROOT).join("config/hydraview.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("udp 0.0.0.0:2368 from 192.168.1.201"),
        "{text}"
    );
    assert!(text.contains("front_left"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
