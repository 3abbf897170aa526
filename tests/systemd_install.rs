//! systemd/install.sh into a temporary DESTDIR with the real binary: the
//! unit's `IPAddressAllow=` follows `lidar_input.sensor` (open, with a
//! warning, when none is set), the sysctl.d drop-in raises
//! `net.core.rmem_max` to `lidar_input.recv_buffer_bytes`, and the
//! generated unit keeps its `systemd-analyze security` exposure ≤ 1.5
//! (when systemd-analyze is installed; systemd/check.sh runs it in CI).

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hv-install-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("etc/hydraview")).unwrap();
    dir
}

/// The shipped config with `[lidar_input]` lines replaced.
fn config_with(dest: &Path, sensor: Option<&str>, recv: Option<u64>) {
    let shipped = std::fs::read_to_string(Path::new(ROOT).join("config/hydraview.toml")).unwrap();
    let mut out = String::new();
    for line in shipped.lines() {
        if line.starts_with("sensor =") {
            if let Some(s) = sensor {
                out.push_str(&format!("sensor = \"{s}\"\n"));
            }
        } else if line.starts_with("recv_buffer_bytes =") {
            if let Some(r) = recv {
                out.push_str(&format!("recv_buffer_bytes = {r}\n"));
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    std::fs::write(dest.join("etc/hydraview/hydraview.toml"), out).unwrap();
    std::fs::copy(
        Path::new(ROOT).join("config/rig.toml"),
        dest.join("etc/hydraview/rig.toml"),
    )
    .unwrap();
}

struct Installed {
    unit: String,
    sysctl: String,
    stderr: String,
    unit_path: PathBuf,
}

fn install(dest: &Path) -> Installed {
    let out = Command::new("sh")
        .arg(Path::new(ROOT).join("systemd/install.sh"))
        .arg(env!("CARGO_BIN_EXE_hydraview"))
        .env("DESTDIR", dest)
        .output()
        .expect("run install.sh");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "install.sh failed: {stderr}{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let unit_path = dest.join("etc/systemd/system/hydraview.service");
    Installed {
        unit: std::fs::read_to_string(&unit_path).unwrap(),
        sysctl: std::fs::read_to_string(dest.join("etc/sysctl.d/60-hydraview.conf")).unwrap(),
        stderr,
        unit_path,
    }
}

fn allow_lines(unit: &str) -> Vec<&str> {
    unit.lines()
        .filter(|l| l.starts_with("IPAddressAllow="))
        .collect()
}

/// The exposure score of `unit`, or `None` without systemd-analyze.
fn exposure(unit: &Path) -> Option<f64> {
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes"])
        .arg(unit)
        .output()
        .ok()?;
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let tail = text.split("Overall exposure level for ").nth(1)?;
    let score = tail.split(": ").nth(1)?.split_whitespace().next()?;
    score.parse().ok()
}

fn check_exposure(unit: &Path) {
    match exposure(unit) {
        Some(s) => assert!(s <= 1.5, "{}: exposure {s} > 1.5", unit.display()),
        None => println!("SKIPPED: exposure score: systemd-analyze is not installed"),
    }
}

#[test]
fn the_unit_allows_the_configured_sensor_and_the_sysctl_its_buffer() {
    let dest = scratch("sensor");
    config_with(&dest, Some("10.20.30.40"), Some(12_582_912));
    let got = install(&dest);
    assert_eq!(
        allow_lines(&got.unit),
        ["IPAddressAllow=localhost 10.20.30.40"]
    );
    assert!(got.unit.contains("\nIPAddressDeny=any\n"), "{}", got.unit);
    assert!(
        got.sysctl
            .lines()
            .any(|l| l == "net.core.rmem_max = 12582912"),
        "{}",
        got.sysctl
    );
    assert!(!got.stderr.contains("warning"), "{}", got.stderr);
    check_exposure(&got.unit_path);

    // Re-run after the operator moved the sensor: the unit follows, the
    // edited config is kept.
    config_with(&dest, Some("172.16.0.9"), None);
    let again = install(&dest);
    assert_eq!(
        allow_lines(&again.unit),
        ["IPAddressAllow=localhost 172.16.0.9"]
    );
    // recv_buffer_bytes left out: the daemon's default (8 MiB).
    assert!(
        again
            .sysctl
            .lines()
            .any(|l| l == "net.core.rmem_max = 8388608"),
        "{}",
        again.sysctl
    );
    let _ = std::fs::remove_dir_all(&dest);
}

#[test]
fn no_sensor_leaves_the_unit_open_with_a_warning() {
    let dest = scratch("open");
    config_with(&dest, None, Some(4_194_304));
    let got = install(&dest);
    assert_eq!(allow_lines(&got.unit), ["IPAddressAllow=any"]);
    assert!(
        got.stderr
            .contains("warning: lidar_input.sensor is not set"),
        "{}",
        got.stderr
    );
    assert!(got.sysctl.contains("net.core.rmem_max = 4194304"));
    check_exposure(&got.unit_path);
    let _ = std::fs::remove_dir_all(&dest);
}

#[test]
fn a_config_that_does_not_load_stops_the_install() {
    let dest = scratch("bad");
    config_with(&dest, Some("not-an-address"), None);
    let out = Command::new("sh")
        .arg(Path::new(ROOT).join("systemd/install.sh"))
        .arg(env!("CARGO_BIN_EXE_hydraview"))
        .env("DESTDIR", &dest)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("lidar_input.sensor"), "{err}");
    assert!(!dest.join("etc/systemd/system/hydraview.service").exists());
    let _ = std::fs::remove_dir_all(&dest);
}
