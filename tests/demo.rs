//! End to end: `hydraview demo` replays the fixture over loopback UDP and
//! the camera replay source through the whole pipeline and publishes on
//! iceoryx2; `hydraview view` in another process (spawned by the demo)
//! receives the frames. Here every received frame is checked against what
//! the synchronizer chose (`sync.csv`): statuses and gaps agree, and each
//! camera's RGB layer is exactly the fixture JPEG the synchronizer picked,
//! decoded in this test.

mod python_common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hydraview::rig::Rig;
use hydraview::subscribe::layer_checksum;

fn fixture() -> PathBuf {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo"));
    assert!(
        dir.join("rig.toml").is_file() && dir.join("lidar.pcap").is_file(),
        "missing fixture {}: generate it with `hydraview sim --out fixtures/demo --duration 3 \
         --seed 1 --image-scale 0.5`",
        dir.display()
    );
    dir
}

struct Row {
    status: String,
    recording_frame_ns: Option<u64>,
    gap_ms: f64,
}

fn read_sync_csv(path: &Path) -> HashMap<(u64, usize), Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (scan, cam, rec, gap, status) = (
        col("scan_seq"),
        col("camera"),
        col("recording_frame_ns"),
        col("gap_ms"),
        col("status"),
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[scan].parse().unwrap(), f[cam].parse().unwrap()),
                Row {
                    status: f[status].to_owned(),
                    recording_frame_ns: f[rec].parse().ok(),
                    gap_ms: f[gap].parse().unwrap(),
                },
            )
        })
        .collect()
}

/// `scan`, per-camera (status letter, gap ms) and `cam:layer → checksum` of
/// one viewer line.
struct ViewLine {
    scan: u64,
    cams: Vec<(char, Option<f64>)>,
    sums: HashMap<String, u64>,
}

fn parse_view_line(l: &str) -> ViewLine {
    let field = |k: &str| {
        l.split_whitespace()
            .find_map(|w| w.strip_prefix(k))
            .unwrap_or_else(|| panic!("no {k} in {l}"))
    };
    let cams = field("cams=")
        .split(',')
        .map(|c| {
            let mut it = c.splitn(2, ':');
            let s = it.next().unwrap().chars().next().unwrap();
            (s, it.next().map(|g| g.parse::<f64>().unwrap()))
        })
        .collect();
    let sums = field("sums=")
        .split(',')
        .map(|kv| {
            let (k, v) = kv.split_once('=').unwrap();
            (k.to_owned(), u64::from_str_radix(v, 16).unwrap())
        })
        .collect();
    ViewLine {
        scan: field("scan=").parse().unwrap(),
        cams,
        sums,
    }
}

// Real time: an unoptimized build cannot decode, fuse and checksum six
// cameras at 10 Hz, so it would test the drop policy, not the pipeline.
// CI runs it with `cargo test --release --test demo`.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real-time end-to-end test: run with `cargo test --release --test demo`"
)]
fn demo_subscriber_process_gets_consistent_frames_matching_the_chosen_fixture_jpegs() {
    let fixture = fixture();
    let rig = Rig::load(&fixture.join("rig.toml")).unwrap();
    let out = std::env::temp_dir().join(format!("hv-demo-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let wall_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos()
    };
    let wall_start = wall_ns();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .arg("demo")
        .arg("--fixture")
        .arg(&fixture)
        .arg("--out")
        .arg(&out)
        .args(["--snapshot-every", "10"])
        .spawn()
        .expect("spawn hydraview demo");
    // Generous: a loaded 2-core CI machine; the demo itself takes ~4 s.
    let deadline = Instant::now() + Duration::from_secs(180);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("hydraview demo did not finish in 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "hydraview demo failed: {status}");
    let wall_end = wall_ns();

    let sync = read_sync_csv(&out.join("sync.csv"));
    let log = std::fs::read_to_string(out.join("view.log")).unwrap();
    let lines: Vec<ViewLine> = log.lines().map(parse_view_line).collect();
    assert!(
        // A slow subscriber (a debug build checksumming ~2 MB a frame) is
        // handed only the newest frame by design; it must still get some.
        lines.len() >= 5,
        "the subscriber got only {} frames of a 3 s recording",
        lines.len()
    );

    let recordings: Vec<camera::Recording> = rig
        .cameras
        .iter()
        .map(|c| camera::Recording::open(fixture.join("cameras").join(&c.name)).unwrap())
        .collect();
    let by_time: Vec<HashMap<u64, usize>> = recordings
        .iter()
        .map(|r| {
            r.frames
                .iter()
                .enumerate()
                .map(|(i, f)| (f.meta.time_ns, i))
                .collect()
        })
        .collect();

    let (mut matched, mut missing) = (0, 0);
    let mut jpeg = Vec::new();
    let mut depth_points = 0u64;
    for line in &lines {
        assert_eq!(line.cams.len(), rig.cameras.len(), "scan {}", line.scan);
        for (c, cam) in rig.cameras.iter().enumerate() {
            let row = sync
                .get(&(line.scan, c))
                .unwrap_or_else(|| panic!("scan {} camera {c} not in sync.csv", line.scan));
            let (letter, gap) = line.cams[c];
            let expected = match row.status.as_str() {
                "fresh" => 'F',
                "late" => 'L',
                "missing" => 'M',
                other => panic!("status {other}"),
            };
            assert_eq!(letter, expected, "scan {} camera {c}", line.scan);
            let pixels = (cam.width * cam.height) as usize;
            let rgb_sum = line.sums[&format!("{c}:rgb")];
            if letter == 'M' {
                missing += 1;
                assert_eq!(
                    rgb_sum,
                    layer_checksum(&vec![0; pixels * 3]),
                    "missing is black"
                );
                continue;
            }
            let gap = gap.expect("a gap for a chosen frame");
            assert!(
                (gap - row.gap_ms).abs() < 0.006,
                "gap {gap} vs {}",
                row.gap_ms
            );
            let rec_ns = row
                .recording_frame_ns
                .expect("recording time of the chosen frame");
            let &index = by_time[c]
                .get(&rec_ns)
                .unwrap_or_else(|| panic!("camera {c}: no fixture frame at {rec_ns} ns"));
            recordings[c].read_frame(index, &mut jpeg).unwrap();
            let mut rgb = vec![0u8; pixels * 3];
            camera::decode_mjpeg_into(&jpeg, &mut rgb).unwrap();
            assert_eq!(
                rgb_sum,
                layer_checksum(&rgb),
                "scan {} camera {c}: RGB layer is not fixture frame {index}",
                line.scan
            );
            if line.sums[&format!("{c}:depth")] != 0 {
                depth_points += 1;
            }
            matched += 1;
        }
    }
    assert!(
        matched >= 3 * rig.cameras.len(),
        "{matched} images matched, {missing} missing"
    );
    assert!(
        depth_points * 2 >= matched as u64,
        "depth layers mostly empty: {depth_points} of {matched}"
    );
    let snapshots: Vec<_> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("panorama_"))
        .collect();
    assert!(
        !snapshots.is_empty(),
        "no panorama written by the subscriber"
    );
    let plot = std::fs::read(out.join("sync_gaps.png")).unwrap();
    assert_eq!(&plot[1..4], b"PNG");
    let latency = std::fs::read_to_string(out.join("latency.csv")).unwrap();
    assert!(latency.lines().any(|l| l.starts_with("subscriber,")));

    // The demo's MCAP, read by the independent readers: one cloud per
    // published fused frame (the published scans are the sync.csv's).
    let mcap = out.join("hydraview.mcap");
    assert!(mcap.is_file(), "the demo wrote no {}", mcap.display());
    let published: std::collections::HashSet<u64> = sync.keys().map(|(scan, _)| *scan).collect();
    if let Some(py) = python_common::python_with("mcap, rosbags", "mcap rosbags") {
        let out = Command::new(&py)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/mcap_recording/check.py"
            ))
            .arg(&mcap)
            .arg("--rig")
            .arg(fixture.join("rig.toml"))
            .args(["--frames", &published.len().to_string()])
            .args(["--wall-start", &wall_start.to_string()])
            .args(["--wall-end", &wall_end.to_string()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "check.py on the demo's recording failed:\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        eprintln!("demo mcap: {}", String::from_utf8_lossy(&out.stdout).trim());
    }
    eprintln!(
        "demo e2e: {} frames, {matched} images matched, {missing} missing",
        lines.len()
    );
    let _ = std::fs::remove_dir_all(&out);
}
