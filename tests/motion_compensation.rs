//! Motion compensation (#17) on simulated recordings made here: a standing
//! rig's fused layers are the same with compensation on as off (shared
//! memory, the real fast replay), and on a slow drive down the street the
//! true motion puts clearly more points on their own surface than no
//! compensation, and the LiDAR-only estimate within 2 points of the true
//! motion (`hydraview eval`'s library, judged against the truth).

mod drive_common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use hydraview::pipeline::eval::{evaluate, EvalMode, EvalOptions};
use hydraview::pipeline::{self, Compensation, PipelineConfig, ReplayRate};
use hydraview::rig::Rig;
use hydraview::sim::scene::Scene;
use hydraview::subscribe::FusedSubscriber;
use hydraview_wire::header::flags;

use drive_common::{simulate, street};

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hv-motion-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Per scan: every camera's depth layer, and its intensity, ring and time
/// where a point landed; plus the header flags.
type Layers = BTreeMap<u64, (u32, Vec<Vec<u8>>)>;

/// Runs the fast replay of `dir` and keeps the fused frames a subscriber
/// saw (it may miss some: safe overflow).
fn fused_layers(dir: &Path, compensation: Compensation, tag: &str) -> (Layers, u64) {
    let rig = Rig::load(&dir.join("rig.toml")).unwrap();
    let mut config = PipelineConfig::replay(rig, dir, ReplayRate::AsFastAsPossible);
    let prefix = format!("hv-motion-{}-{tag}", std::process::id());
    config.prefix = prefix.clone();
    config.stream_views = false;
    config.compensation = compensation;
    config.motion_replay = Some(dir.join("truth/motion.csv"));
    // A subscriber buffer holding the whole short recording.
    config.fused_qos.subscriber_buffer = 32;
    let stop = Arc::new(AtomicBool::new(false));
    let done = stop.clone();
    let sub = std::thread::spawn(move || {
        let sub = FusedSubscriber::builder()
            .prefix(&prefix)
            .open_timeout(Duration::from_secs(60))
            .handle_signals(false)
            .create()
            .expect("fused service");
        let mut out = Layers::new();
        let mut idle = 0;
        while idle < 10 {
            match sub.wait(Duration::from_millis(200)).expect("receive") {
                Some(frame) => {
                    idle = 0;
                    let mut cams = Vec::new();
                    for c in 0..frame.cameras().len() {
                        let l = frame.layers(c).expect("layers");
                        let depth = l.depth.expect("depth");
                        let mut bytes: Vec<u8> =
                            depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                        for (i, d) in depth.iter().enumerate() {
                            if *d != 0.0 {
                                bytes.push(l.intensity.map_or(0, |x| x[i]));
                                bytes.push(l.ring.map_or(0, |x| x[i]));
                                let t = l.time_offset_us.map_or(0, |x| x[i]);
                                bytes.extend_from_slice(&t.to_le_bytes());
                            }
                        }
                        bytes.extend_from_slice(l.rgb.expect("rgb"));
                        cams.push(bytes);
                    }
                    out.insert(frame.header().scan_seq, (frame.header().flags, cams));
                }
                None if done.load(Ordering::Relaxed) => idle += 1,
                None => {}
            }
        }
        out
    });
    let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None)
        .expect("fast replay");
    stop.store(true, Ordering::Relaxed);
    let layers = sub.join().expect("subscriber");
    (layers, summary.counters.jobs_compensated)
}

#[test]
fn a_standing_rig_gives_the_same_fused_layers_with_compensation_on_and_off() {
    let dir = scratch("standing");
    simulate(&Scene::default_hall(), 0.25, &dir, 1.2, 3);
    let (off, compensated_off) = fused_layers(&dir, Compensation::Off, "off");
    let (on, compensated_on) = fused_layers(&dir, Compensation::Input, "on");
    assert_eq!(compensated_off, 0);
    assert!(compensated_on >= 5, "{compensated_on} compensated frames");
    let mut same = 0;
    for (scan, (flags_on, layers_on)) in &on {
        assert_eq!(*flags_on & flags::COMPENSATED, flags::COMPENSATED);
        if let Some((flags_off, layers_off)) = off.get(scan) {
            assert_eq!(*flags_off, 0, "scan {scan}: off is not flagged");
            assert_eq!(layers_on.len(), layers_off.len());
            for (c, (a, b)) in layers_on.iter().zip(layers_off).enumerate() {
                assert!(a == b, "scan {scan} camera {c}: the layers differ");
            }
            same += 1;
        }
    }
    println!(
        "standing rig: {same} fused frames compared ({} off, {} on received), identical",
        off.len(),
        on.len()
    );
    assert!(same >= 4, "only {same} fused frames in both runs");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 1 s street drive at `speed_mps` and `yaw_rate_radps`, quarter-size
/// images, simulated into `dir` and evaluated (every other point, judged
/// 1 px from edges: 2 px would leave out most of what a small error moves
/// across at this size).
fn quick_drive_report(
    dir: &Path,
    speed_mps: f64,
    yaw_rate_radps: f64,
    seed: u64,
) -> hydraview::pipeline::eval::EvalReport {
    simulate(&street(speed_mps, yaw_rate_radps), 0.25, dir, 1.0, seed);
    let options = EvalOptions {
        point_stride: 2,
        edge_px: 1,
        ..EvalOptions::default()
    };
    let report = evaluate(dir, &options).expect("eval");
    println!("{report}");
    report
}

#[test]
fn a_slow_drive_lands_more_points_on_their_surface_with_the_true_motion_and_the_estimate() {
    let dir = scratch("drive");
    let report = quick_drive_report(&dir, 10.0, 0.2, 5);
    let off = report.overall(EvalMode::Off).expect("off measured");
    let truth = report
        .overall(EvalMode::TrueMotion)
        .expect("true motion measured");
    assert!(
        off.judged > 3_000 && truth.judged > 3_000,
        "{} / {}",
        off.judged,
        truth.judged
    );
    let (s_off, s_true) = (off.share(), truth.share());
    let (e_off, e_true) = (
        off.error_quantile(0.5).unwrap(),
        truth.error_quantile(0.5).unwrap(),
    );
    println!(
        "10 m/s, 0.2 rad/s: on surface {:.2} % off, {:.2} % true motion; median error {e_off:.2} \
         px off, {e_true:.2} px true motion",
        s_off * 100.0,
        s_true * 100.0
    );
    assert!(s_true >= 0.99, "true motion: {:.2} %", s_true * 100.0);
    assert!(
        s_true >= s_off + 0.003,
        "true motion {:.2} % vs off {:.2} %",
        s_true * 100.0,
        s_off * 100.0
    );
    assert!(e_true * 3.0 < e_off, "median error {e_true} vs {e_off} px");
    // The LiDAR-only estimate (each scan compensated with the estimate of
    // the scans before it) within 2 points of the true motion, and also
    // clearly above no compensation.
    let estimated = report
        .overall(EvalMode::Estimated)
        .expect("estimate measured");
    let s_est = estimated.share();
    let e_est = estimated.error_quantile(0.5).unwrap();
    println!(
        "estimated: on surface {:.2} %, median error {e_est:.2} px",
        s_est * 100.0
    );
    assert!(estimated.judged > 3_000, "{}", estimated.judged);
    assert!(e_est * 3.0 < e_off, "median error {e_est} vs {e_off} px");
    assert!(
        s_est >= s_true - 0.02,
        "estimated {:.2} % vs true motion {:.2} %",
        s_est * 100.0,
        s_true * 100.0
    );
    assert!(
        s_est >= s_off + 0.003,
        "estimated {:.2} % vs off {:.2} %",
        s_est * 100.0,
        s_off * 100.0
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn at_20_mps_turning_the_estimate_corrects_the_view_nearly_as_well_as_the_true_motion() {
    // The full speed, on the street scene as it is: a corridor
    // with parked cars, bins, poles and trees. The estimator before the
    // start search (hydraview 6f5bd33) lost the along-street speed here
    // (0.6-11 m/s of 20) and its median error stayed near the
    // uncompensated one; the on-surface share did not show it.
    let dir = scratch("fast");
    let report = quick_drive_report(&dir, 20.0, 0.3, 1);
    let median = |mode| {
        let m = report.overall(mode).expect("measured");
        assert!(m.judged > 3_000, "{mode:?}: {} judged", m.judged);
        m.error_quantile(0.5).expect("median")
    };
    let (e_off, e_true, e_est) = (
        median(EvalMode::Off),
        median(EvalMode::TrueMotion),
        median(EvalMode::Estimated),
    );
    println!(
        "20 m/s, 0.3 rad/s, quarter-size images: median error {e_off:.3} px off, \
         {e_true:.3} px true motion, {e_est:.3} px estimated"
    );
    assert!(e_true < 0.05, "true motion: {e_true} px");
    assert!(
        e_est * 5.0 < e_off,
        "estimated {e_est} px vs off {e_off} px"
    );
    assert!(
        e_est < e_true + ESTIMATE_MEDIAN_MARGIN_PX,
        "estimated {e_est} px vs true motion {e_true} px"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// How far the estimate's median error may be above the true motion's at
/// 20 m/s on quarter-size images. Measured (release, seed 1): 1.237 px
/// off, 0.000 true motion, 0.016 estimated; the estimator before the
/// start search (main at 6f5bd33, `hydraview eval --stride 2 --edge-px 1`
/// on the same drive) 1.080 px, which fails both assertions.
const ESTIMATE_MEDIAN_MARGIN_PX: f32 = 0.1;
