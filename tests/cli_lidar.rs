//! The LiDAR commands run as a user runs them: the real binary, real
//! captures, real UDP on loopback.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use velodyne::pcap::read_udp_file;
use velodyne::stream::{LidarStream, StreamConfig};
use velodyne::udp::Receiver;

const BIN: &str = env!("CARGO_BIN_EXE_hydraview");

fn capture(name: &str) -> PathBuf {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/velodyne"
    ))
    .join(name);
    assert!(
        p.exists(),
        "reference capture {} is missing; the tests need ../shared/data beside the repo",
        p.display()
    );
    p
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydraview-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

#[test]
fn decode_csv_has_the_documented_columns_and_the_reference_points() {
    let out = tmp("vlp16.csv");
    let status = Command::new(BIN)
        .args(["decode"])
        .arg(capture("vlp16_strongest.pcap"))
        .arg("--out")
        .arg(&out)
        .status()
        .expect("run hydraview");
    assert!(status.success());
    let text = std::fs::read_to_string(&out).expect("output written");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("scan,packet,x,y,z,intensity,ring,return_type,azimuth_deg,device_time_us")
    );
    let reference = std::fs::read_to_string(capture("vlp16_strongest.ref.csv")).expect("ref csv");
    let refs: Vec<Vec<f64>> = reference
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), refs.len(), "one row per reference point");
    let mut scans = std::collections::BTreeSet::new();
    for (r, e) in rows.iter().zip(&refs) {
        assert_eq!(r.len(), 10);
        assert_eq!(r[1], e[0], "packet index");
        assert_eq!(r[5], e[5], "intensity");
        assert_eq!(r[6], e[7], "ring");
        assert_eq!(r[7], e[8], "return type");
        // device time = packet timestamp + firing offset.
        assert!(
            (r[9] - (e[1] + e[6])).abs() < 0.01,
            "{} vs {}",
            r[9],
            e[1] + e[6]
        );
        assert!((0.0..360.0).contains(&r[8]));
        scans.insert(r[0] as u64);
    }
    // 84 VLP-16 packets are one revolution and a bit: the cut splits them in two.
    assert_eq!(scans.into_iter().collect::<Vec<_>>(), vec![0, 1]);
}

#[test]
fn decode_writes_ply_and_pcd_by_extension() {
    for ext in ["ply", "pcd"] {
        let out = tmp(&format!("hdl.{ext}"));
        let status = Command::new(BIN)
            .arg("decode")
            .arg(capture("hdl32e_strongest.pcap"))
            .arg("--out")
            .arg(&out)
            .status()
            .expect("run hydraview");
        assert!(status.success());
        let bytes = std::fs::read(&out).expect("output written");
        let marker: &[u8] = if ext == "ply" {
            b"end_header\n"
        } else {
            b"DATA binary\n"
        };
        let header_end = bytes
            .windows(marker.len())
            .position(|w| w == marker)
            .expect("header")
            + marker.len();
        let header = String::from_utf8_lossy(&bytes[..header_end]);
        assert!(header.contains("252057"), "{header}");
        assert_eq!(bytes.len() - header_end, 252_057 * 31, "{ext} body size");
    }
    let bad = Command::new(BIN)
        .arg("decode")
        .arg(capture("vlp16_strongest.pcap"))
        .args(["--out", "/tmp/x.xyz"])
        .output()
        .expect("run hydraview");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains(".csv, .ply or .pcd"));
}

#[test]
fn decode_writes_to_stdout_and_takes_format_for_a_path_without_extension() {
    // `--out -`: the PLY on stdout, byte for byte what the file gets.
    let file = tmp("hdl-stdout.ply");
    let to_file = Command::new(BIN)
        .arg("decode")
        .arg(capture("hdl32e_strongest.pcap"))
        .arg("--out")
        .arg(&file)
        .status()
        .expect("run hydraview");
    assert!(to_file.success());
    let piped = Command::new(BIN)
        .arg("decode")
        .arg(capture("hdl32e_strongest.pcap"))
        .args(["--out", "-", "--format", "ply"])
        .output()
        .expect("run hydraview");
    assert!(
        piped.status.success(),
        "{}",
        String::from_utf8_lossy(&piped.stderr)
    );
    assert!(piped.stdout.starts_with(b"ply\n"));
    assert_eq!(piped.stdout, std::fs::read(&file).unwrap());

    // No extension: --format says what to write.
    let null = Command::new(BIN)
        .arg("decode")
        .arg(capture("vlp16_strongest.pcap"))
        .args(["--out", "/dev/null", "--format", "csv"])
        .output()
        .expect("run hydraview");
    assert!(
        null.status.success(),
        "{}",
        String::from_utf8_lossy(&null.stderr)
    );
    let plain = tmp("vlp16-points");
    let st = Command::new(BIN)
        .arg("decode")
        .arg(capture("vlp16_strongest.pcap"))
        .arg("--out")
        .arg(&plain)
        .args(["--format", "csv"])
        .status()
        .expect("run hydraview");
    assert!(st.success());
    let text = std::fs::read_to_string(&plain).unwrap();
    assert!(
        text.starts_with("scan,packet,x,y,z,"),
        "{}",
        &text[..80.min(text.len())]
    );

    // Without --format, a path without extension is refused, saying how.
    let refused = Command::new(BIN)
        .arg("decode")
        .arg(capture("vlp16_strongest.pcap"))
        .args(["--out", "/dev/null"])
        .output()
        .expect("run hydraview");
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("/dev/null") && err.contains("--format"),
        "{err}"
    );
    // And an extension the flag contradicts.
    let clash = Command::new(BIN)
        .arg("decode")
        .arg(capture("vlp16_strongest.pcap"))
        .args(["--out", "/tmp/x.ply", "--format", "pcd"])
        .output()
        .expect("run hydraview");
    assert!(!clash.status.success());
}

#[test]
fn decode_stats_reports_counts() {
    let out = Command::new(BIN)
        .arg("decode")
        .arg(capture("hdl32e_strongest.pcap"))
        .args([
            "--out",
            tmp("s.csv").to_str().expect("utf-8 path"),
            "--stats",
        ])
        .output()
        .expect("run hydraview");
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("876 data packets (0 malformed), 100 position packets"),
        "{err}"
    );
    assert!(err.contains("points 252057"), "{err}");
    assert!(err.contains("M points/s"), "{err}");
}

#[test]
fn decode_of_a_missing_file_names_it() {
    let out = Command::new(BIN)
        .args(["decode", "/nonexistent/capture.pcap"])
        .output()
        .expect("run hydraview");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/capture.pcap"));
}

/// Feeds packets into a fresh stream and returns (points, complete) per scan.
fn scans_of(packets: &[(Vec<u8>, u64)]) -> Vec<(usize, bool)> {
    let mut stream = LidarStream::new(StreamConfig::default()).expect("default config");
    let mut out = Vec::new();
    for (p, t) in packets {
        stream.push(p, *t).expect("real packet");
        while let Some(s) = stream.poll_scan() {
            out.push((s.points.len(), s.complete));
        }
    }
    stream.flush();
    while let Some(s) = stream.poll_scan() {
        out.push((s.points.len(), s.complete));
    }
    out
}

#[test]
fn replay_over_loopback_delivers_every_packet_and_the_same_scans() {
    let file = read_udp_file(capture("hdl32e_strongest.pcap")).expect("capture");
    let data: Vec<_> = file.iter().filter(|d| d.payload.len() == 1206).collect();
    let mut receiver = Receiver::builder()
        .bind("127.0.0.1:0".parse::<SocketAddr>().expect("addr"))
        .recv_buffer(32 << 20)
        .read_timeout(Some(Duration::from_millis(100)))
        .build()
        .expect("bind loopback");
    let to = receiver.local_addr();
    let mut child = Command::new(BIN)
        .arg("replay")
        .arg(capture("hdl32e_strongest.pcap"))
        .args(["--to", &to.to_string(), "--rate", "4", "--no-position"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("run hydraview replay");
    let mut got: Vec<(Vec<u8>, u64)> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < data.len() && Instant::now() < deadline {
        let batch = receiver.recv_batch().expect("receive");
        for d in batch.iter() {
            got.push((d.payload.to_vec(), d.arrival_ns));
        }
    }
    let status = child.wait().expect("replay exits");
    assert!(status.success());
    assert_eq!(got.len(), data.len(), "every data packet arrives");
    for (i, ((g, _), d)) in got.iter().zip(&data).enumerate() {
        assert_eq!(g, &d.payload, "packet {i} byte-identical and in order");
    }
    assert_eq!(receiver.stats().kernel_drops, 0);
    // The same scans as reading the file (arrival = capture time there).
    let from_file: Vec<(Vec<u8>, u64)> = data
        .iter()
        .map(|d| (d.payload.clone(), d.ts_ns.unwrap_or(0)))
        .collect();
    let a = scans_of(&from_file);
    let b = scans_of(&got);
    assert!(a.len() >= 6, "about six revolutions: {a:?}");
    assert_eq!(a, b);
}

/// `hydraview listen` (with `extra` arguments) on a free port while the
/// HDL-32E capture is replayed to it: its scan lines and its stderr.
fn listen_to_the_hdl32e_capture(extra: &[&str]) -> (Vec<String>, String) {
    let (lines, errors) = listen_with_position(extra, false);
    // The GPS line (no position packets here: "silent") aside.
    let scans = lines
        .into_iter()
        .filter(|l| !l.starts_with("gps:"))
        .collect();
    (scans, errors)
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("free port")
        .port()
}

/// `listen` on free data and position ports while the capture is
/// replayed to them (its position packets too if `position`).
fn listen_with_position(extra: &[&str], position: bool) -> (Vec<String>, String) {
    // Find free ports, then hand them to `listen`.
    let port = free_udp_port();
    let position_port = free_udp_port();
    let mut listen = Command::new(BIN)
        .args(["listen", "--bind", "127.0.0.1", "--port", &port.to_string()])
        .args(["--position-port", &position_port.to_string()])
        .args(["--scans", "3", "--idle-timeout", "20"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run hydraview listen");
    let stdout = listen.stdout.take().expect("stdout");
    let mut stderr = listen.stderr.take().expect("stderr");
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut text).ok();
        text
    });
    let mut reader = BufReader::new(stdout);
    let mut header = String::new();
    reader.read_line(&mut header).expect("header line");
    assert!(header.starts_with("scan  points"), "{header}");
    let position_to = format!("127.0.0.1:{position_port}");
    let replay = Command::new(BIN)
        .arg("replay")
        .arg(capture("hdl32e_strongest.pcap"))
        .args(["--to", &format!("127.0.0.1:{port}"), "--rate", "2"])
        .args(
            if position {
                ["--position-to", position_to.as_str()]
            } else {
                ["--no-position", ""]
            }
            .iter()
            .filter(|a| !a.is_empty()),
        )
        .status()
        .expect("run hydraview replay");
    assert!(replay.success());
    let lines: Vec<String> = reader.lines().map_while(Result::ok).collect();
    let status = listen.wait().expect("listen exits");
    let errors = errors.join().expect("stderr reader");
    assert!(status.success(), "listen exits after 3 scans: {errors}");
    (lines, errors)
}

#[test]
fn listen_prints_a_line_per_scan_of_a_replayed_capture() {
    let (lines, errors) = listen_to_the_hdl32e_capture(&[]);
    assert_eq!(lines.len(), 3, "{lines:?}");
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        let points: usize = f[1].parse().expect("points column");
        assert!(
            points > 30_000,
            "an HDL-32E revolution has ~40k points: {l}"
        );
        assert_eq!(f[3], "0", "no loss on loopback: {l}");
    }
    assert!(!errors.contains("product"), "{errors}");
}

/// A pinned model the packets contradict is decoded as pinned, and said
/// once on stderr.
#[test]
fn listen_warns_once_when_the_packets_contradict_the_pinned_model() {
    let (lines, errors) = listen_to_the_hdl32e_capture(&["--model", "VLP-32C"]);
    assert_eq!(lines.len(), 3, "{lines:?}");
    let warnings: Vec<&str> = errors
        .lines()
        .filter(|l| l.contains("(HDL-32E) but --model is VLP-32C"))
        .collect();
    assert_eq!(warnings.len(), 1, "{errors}");
}

/// The HDL-32E capture's position packets (PPS absent, RMC with date and
/// time) reach `listen` over loopback UDP: its GPS line names the PPS state
/// and the NMEA time of the capture (2012-era drive, RMC date in the file).
#[test]
fn listen_shows_the_pps_state_and_nmea_time_of_the_position_packets() {
    let (lines, errors) = listen_with_position(&[], true);
    let gps: Vec<&String> = lines.iter().filter(|l| l.starts_with("gps:")).collect();
    assert!(
        gps.iter()
            .any(|l| l.starts_with("gps: PPS absent, NMEA 20")),
        "{gps:?}\n{errors}"
    );
    assert!(!errors.contains("position packet"), "{errors}");
    assert_eq!(lines.len() - gps.len(), 3, "{lines:?}");
}
