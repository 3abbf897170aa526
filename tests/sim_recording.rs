//! The simulator's recording, end to end on a short, small one: the driver
//! decodes its pcap back to the simulated points, the camera recordings open
//! with the camera driver's reader, the same seed gives the same bytes, and
//! the `hydraview sim` command writes it all.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hydraview::rig::Rig;
use hydraview::sim::lidar::{LidarSim, NO_RETURN};
use hydraview::sim::scene::Scene;
use hydraview::sim::truth::Truth;
use hydraview::sim::{generate, scale_images, SimOptions};
use velodyne::pcap::read_udp_file;
use velodyne::position::{PositionPacket, POSITION_PORT};
use velodyne::{Calibration, Decoder, DecoderConfig, Model};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hv-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small_rig() -> Rig {
    let mut rig = Rig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/rig.toml"
    )))
    .unwrap();
    scale_images(&mut rig, 0.1).unwrap();
    rig
}

fn options(seed: u64) -> SimOptions {
    SimOptions {
        seed,
        duration_s: 0.4,
        ..SimOptions::default()
    }
}

/// Every file under `dir` with its bytes, by relative path.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn decoder_reads_the_pcap_back_to_the_simulated_points_within_the_resolution() {
    let scene = Scene::default_hall();
    let rig = small_rig();
    let opts = options(11);
    let out = temp_dir("decode");
    let summary = generate(&scene, &rig, &opts, &out).unwrap();
    assert!(summary.data_packets > 250, "{summary:?}");

    // The same sensor, same seed: the points it simulated.
    let mut sim = LidarSim::new(&scene, &opts.lidar, opts.host_start_ns, opts.seed);
    let datagrams = read_udp_file(out.join("lidar.pcap")).unwrap();
    let mut decoder = Decoder::new(DecoderConfig {
        model: Some(Model::Vlp16),
        ..DecoderConfig::default()
    });
    let res = Calibration::default_for(Model::Vlp16).distance_resolution_m;
    let (mut compared, mut worst, mut positions) = (0usize, 0.0f64, 0);
    let mut arrivals = Vec::new();
    for d in &datagrams {
        if d.dst.port() == POSITION_PORT {
            let p = PositionPacket::parse(&d.payload).unwrap();
            assert!(p.nmea.is_some());
            positions += 1;
            continue;
        }
        let mut truth = Vec::new();
        let packet = sim.next_packet(Some(&mut truth));
        assert_eq!(packet.payload, d.payload, "packet {}", packet.index);
        arrivals.push(d.ts_ns.unwrap());
        let mut points = Vec::new();
        decoder
            .decode(&d.payload, packet.first_firing_ns, &mut points)
            .unwrap();
        let kept: Vec<_> = truth.iter().filter(|p| p.surface != NO_RETURN).collect();
        assert_eq!(points.len(), kept.len());
        for (p, t) in points.iter().zip(kept) {
            let e = ((f64::from(p.x) - t.xyz[0]).powi(2)
                + (f64::from(p.y) - t.xyz[1]).powi(2)
                + (f64::from(p.z) - t.xyz[2]).powi(2))
            .sqrt();
            worst = worst.max(e);
            // The firing time the decoder derives from the µs stamp is the
            // true one to within the stamp's resolution.
            assert!(
                p.time_ns.abs_diff(t.time_ns) <= 1_000,
                "{} vs {}",
                p.time_ns,
                t.time_ns
            );
            compared += 1;
        }
    }
    assert_eq!(arrivals.len() as u64, summary.data_packets);
    assert_eq!(positions, summary.position_packets);
    assert!(arrivals.windows(2).all(|w| w[0] < w[1]), "capture order");
    assert!(compared > 90_000, "{compared} points");
    assert!(worst <= res, "worst {worst} m over the {res} m resolution");
    eprintln!("decode: {compared} points, worst {:.3} mm", worst * 1e3);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_the_recordings_open() {
    let scene = Scene::default_hall();
    let rig = small_rig();
    let (a, b, c) = (temp_dir("seed-a"), temp_dir("seed-b"), temp_dir("seed-c"));
    generate(&scene, &rig, &options(5), &a).unwrap();
    generate(&scene, &rig, &options(5), &b).unwrap();
    generate(&scene, &rig, &options(6), &c).unwrap();
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (path, bytes) in &ta {
        assert!(
            tb[path] == *bytes,
            "{} differs between runs",
            path.display()
        );
    }
    let pcap = PathBuf::from("lidar.pcap");
    assert_ne!(ta[&pcap], tc[&pcap], "another seed, another recording");

    // The true rig reads back; every camera's recording opens and matches
    // the truth frame for frame.
    let true_rig = Rig::load(&a.join("rig.toml")).unwrap();
    assert_eq!(true_rig.lidar.model.to_string(), "VLP-16");
    let truth = Truth::load(&a.join("truth")).unwrap();
    for (i, cam) in true_rig.cameras.iter().enumerate() {
        let rec = camera::Recording::open(a.join("cameras").join(&cam.name)).unwrap();
        assert_eq!((rec.width, rec.height), (cam.width, cam.height));
        let written: Vec<_> = truth
            .frames
            .iter()
            .filter(|f| f.camera == i && !f.event.dropped)
            .collect();
        assert_eq!(rec.frames.len(), written.len());
        let mut bytes = Vec::new();
        for (k, (f, t)) in rec.frames.iter().zip(&written).enumerate() {
            assert_eq!(f.meta.seq, t.event.seq);
            assert_eq!(f.meta.time_ns, t.event.recorded_ns);
            assert!(f.meta.time_ns.abs_diff(t.event.mid_ns) <= 1_000);
            rec.read_frame(k, &mut bytes).unwrap();
            let mut rgb = vec![0u8; (cam.width * cam.height * 3) as usize];
            camera::decode_mjpeg_into(&bytes, &mut rgb).unwrap();
        }
        // Sequence gaps are what the recording calls dropped frames.
        for w in rec.frames.windows(2) {
            let gap = w[1].meta.seq - w[0].meta.seq - 1;
            assert_eq!(u64::from(w[1].meta.dropped_before), gap);
        }
    }
    assert!(!truth.sweeps.is_empty());
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn sim_command_writes_a_recording_and_rejects_bad_input() {
    let out = temp_dir("cli");
    let bin = env!("CARGO_BIN_EXE_hydraview");
    let run = std::process::Command::new(bin)
        .args([
            "sim",
            "--duration",
            "0.3",
            "--image-scale",
            "0.1",
            "--seed",
            "3",
        ])
        .args(["--model", "HDL-32E", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("data") && stdout.contains("frames"),
        "{stdout}"
    );
    let truth = Truth::load(&out.join("truth")).unwrap();
    assert_eq!(truth.info.model, "HDL-32E");
    assert!(out.join("cameras/front/frames.csv").is_file());

    let bad_scene = out.join("bad.toml");
    std::fs::write(&bad_scene, "name = \"x\"\n").unwrap();
    let run = std::process::Command::new(bin)
        .args(["sim", "--out"])
        .arg(out.join("never"))
        .arg("--scene")
        .arg(&bad_scene)
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("bad.toml"), "{err}");
    let run = std::process::Command::new(bin)
        .args(["sim", "--duration", "0", "--out"])
        .arg(out.join("never"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("duration"));
    let _ = std::fs::remove_dir_all(&out);
}
