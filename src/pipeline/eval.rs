//! `hydraview eval`: how true the fused view is on a simulated drive,
//! measured against the simulation's ground truth, with motion
//! compensation off, with the true motion as input, and with the
//! LiDAR-only estimate.
//!
//! The recording is run through the real [`PipelineCore`] as fast as it
//! goes, one thread merging the capture's packets, the recordings' frame
//! stamps and (for the true-motion column) `truth/motion.csv` by their
//! recorded times, as the fast replay does; every fused frame's points are
//! moved with the job's ego motion by the same
//! [`compensate_into`](crate::fusion::compensate_into) the fusion uses and
//! projected into each camera's chosen frame. Each projected point is then
//! judged against what the simulator knows:
//!
//! - **on surface**: the pixel the point lands on shows the surface the
//!   point hit, judged only away from edges (every pixel within
//!   [`EvalOptions::edge_px`] shows one surface) — what the camera truly
//!   saw at the frame's true exposure midpoint, by ray casting from the
//!   rig's true pose then;
//! - **reprojection error**: the distance in pixels between where the
//!   point landed and where its true world position (the rig's true pose
//!   at the firing, plus the object's own motion to the exposure) projects
//!   from the rig's true pose at the exposure midpoint.
//!
//! Points are matched to their truth by their decoded coordinates: the
//! evaluator decodes the capture itself with the truth's firing times, so
//! the pipeline's point and the evaluator's carry the same f32 bits.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use velodyne::packet::{BLOCK_LEN, DATA_PACKET_LEN};
use velodyne::{Decoder, DecoderConfig, Point};

use super::core::PipelineCore;
use super::messages::{CoreOutput, FuseJob};
use super::stats::PipelineStats;
use super::{Compensation, PipelineConfig, ReplayRate};
use crate::fusion::{compensate_into, AzimuthFilter, SectorIndex};
use crate::projection::CameraModel;
use crate::rig::Rig;
use crate::roi::{Roi, DEFAULT_DEPTH_M};
use crate::sim::camera::CameraRenderer;
use crate::sim::raycast::Frozen;
use crate::sim::scene::{Scene, FIRST_OBJECT};
use crate::sim::trajectory::RigPath;
use crate::sim::truth::{Truth, HITS_PER_PACKET};
use crate::sync::FrameStamp;

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file of the recording is missing or malformed.
    #[error("{path}: {reason}")]
    Recording {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The pipeline refused the recording's rig.
    #[error("pipeline: {0}")]
    Pipeline(#[from] super::PipelineError),
}

fn bad(path: &Path, reason: impl fmt::Display) -> EvalError {
    EvalError::Recording {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// One column of the evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalMode {
    /// No compensation.
    Off,
    /// Compensation with the simulation's true motion as the input.
    TrueMotion,
    /// Compensation with the LiDAR-only estimate.
    Estimated,
}

impl EvalMode {
    /// All three, in report order.
    pub const ALL: [EvalMode; 3] = [EvalMode::Off, EvalMode::TrueMotion, EvalMode::Estimated];

    /// The column's name.
    pub fn name(self) -> &'static str {
        match self {
            EvalMode::Off => "off",
            EvalMode::TrueMotion => "true motion",
            EvalMode::Estimated => "estimated",
        }
    }
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// The columns.
    pub modes: Vec<EvalMode>,
    /// Judge every n-th projected point (1: all); the rest are skipped,
    /// to keep a debug-build test fast.
    pub point_stride: usize,
    /// A point is judged only where every pixel within this many pixels
    /// shows the same surface.
    pub edge_px: u32,
    /// Leave out the first scans (the clock mapping settling).
    pub skip_scans: usize,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            modes: EvalMode::ALL.to_vec(),
            point_stride: 1,
            edge_px: 2,
            skip_scans: 2,
        }
    }
}

/// The figures of one camera (or all).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Figures {
    /// Points judged (projected, away from edges).
    pub judged: u64,
    /// Of those, on the surface they hit.
    pub on_surface: u64,
    /// Projected points left out near an edge.
    pub near_edges: u64,
    /// Reprojection errors of the judged points, px (sorted after
    /// [`finish`](Self::finish)).
    pub errors_px: Vec<f32>,
}

impl Figures {
    /// Share of judged points on their surface, 0..=1 (0 when none).
    pub fn share(&self) -> f64 {
        if self.judged == 0 {
            0.0
        } else {
            self.on_surface as f64 / self.judged as f64
        }
    }

    /// A quantile of the reprojection error, px (`None` without points).
    pub fn error_quantile(&self, q: f64) -> Option<f32> {
        if self.errors_px.is_empty() {
            return None;
        }
        let i = ((self.errors_px.len() - 1) as f64 * q).round() as usize;
        self.errors_px.get(i).copied()
    }

    fn add(&mut self, other: &Figures) {
        self.judged += other.judged;
        self.on_surface += other.on_surface;
        self.near_edges += other.near_edges;
        self.errors_px.extend_from_slice(&other.errors_px);
    }

    fn finish(&mut self) {
        self.errors_px.sort_by(f32::total_cmp);
    }
}

/// One column's outcome.
#[derive(Clone, Debug)]
pub enum ModeOutcome {
    /// Measured: per camera in rig order, and all cameras.
    Measured {
        /// Per camera.
        cameras: Vec<Figures>,
        /// All cameras.
        overall: Figures,
        /// Fused frames evaluated.
        scans: u64,
        /// Of those, compensated (the job carried motion).
        compensated: u64,
        /// Scans the LiDAR odometry gave a sample for (the estimated
        /// column; 0 in the others).
        estimates: u64,
        /// Of those, registrations degenerate along a direction (the
        /// estimate kept its prediction there; estimated column).
        degenerate: u64,
    },
    /// Not measured, and why.
    NotAvailable(String),
}

/// The whole evaluation.
#[derive(Clone, Debug)]
pub struct EvalReport {
    /// The recording.
    pub dir: PathBuf,
    /// Camera names, rig order.
    pub cameras: Vec<String>,
    /// Per column.
    pub modes: Vec<(EvalMode, ModeOutcome)>,
}

impl EvalReport {
    /// The figures of a measured column.
    pub fn overall(&self, mode: EvalMode) -> Option<&Figures> {
        self.modes.iter().find_map(|(m, o)| match o {
            ModeOutcome::Measured { overall, .. } if *m == mode => Some(overall),
            _ => None,
        })
    }
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "eval {}", self.dir.display())?;
        writeln!(
            f,
            "on surface = share of projected points (away from edges) whose pixel shows the \
             surface they hit; error = reprojection error, px (median / p95)"
        )?;
        for (mode, outcome) in &self.modes {
            match outcome {
                ModeOutcome::NotAvailable(why) => {
                    writeln!(f, "\n[{}] {why}", mode.name())?;
                }
                ModeOutcome::Measured {
                    cameras,
                    overall,
                    scans,
                    compensated,
                    estimates,
                    degenerate,
                } => {
                    write!(
                        f,
                        "\n[{}] {scans} fused frames, {compensated} compensated",
                        mode.name()
                    )?;
                    if *mode == EvalMode::Estimated {
                        write!(
                            f,
                            " ({estimates} scans registered by the LiDAR odometry, {degenerate} \
                             degenerate)"
                        )?;
                    }
                    writeln!(f)?;
                    writeln!(
                        f,
                        "{:<14} {:>9} {:>10} {:>8} {:>8} {:>9}",
                        "camera", "judged", "on surface", "median", "p95", "near edge"
                    )?;
                    let rows = self
                        .cameras
                        .iter()
                        .map(String::as_str)
                        .zip(cameras)
                        .chain(std::iter::once(("overall", overall)));
                    for (name, fig) in rows {
                        let q = |p| {
                            fig.error_quantile(p)
                                .map_or("-".into(), |e| format!("{e:.3}"))
                        };
                        writeln!(
                            f,
                            "{:<14} {:>9} {:>9.2}% {:>8} {:>8} {:>9}",
                            name,
                            fig.judged,
                            fig.share() * 100.0,
                            q(0.5),
                            q(0.95),
                            fig.near_edges
                        )?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// What the truth says of one decoded point.
#[derive(Clone, Copy, Debug)]
struct Label {
    surface: u16,
    fire_ns: u64,
}

/// Marks a coordinate key two points share (left out).
const AMBIGUOUS: u16 = u16::MAX;
/// A pixel not cast yet.
const UNCAST: u16 = u16::MAX - 1;
/// A pixel that shows nothing.
const NOTHING: u16 = u16::MAX - 2;

type Key = (u32, u32, u32);

fn key(p: &Point) -> Key {
    (p.x.to_bits(), p.y.to_bits(), p.z.to_bits())
}

/// The recording, loaded once for every column.
struct Drive {
    rig: Rig,
    scene: Scene,
    path: RigPath,
    truth: Truth,
    packets: Vec<(u64, Vec<u8>)>,
    /// Per camera, (recorded time, true exposure midpoint) by recording index.
    frames: Vec<Vec<(u64, u64)>>,
    labels: HashMap<Key, Label>,
}

impl Drive {
    fn load(dir: &Path) -> Result<Drive, EvalError> {
        let p = dir.join("rig.toml");
        let rig = Rig::load(&p).map_err(|e| bad(&p, e))?;
        let p = dir.join("scene.toml");
        let scene = Scene::load(&p).map_err(|e| bad(&p, e))?;
        let p = dir.join("truth");
        let truth = Truth::load(&p).map_err(|e| bad(&p, e))?;
        let p = dir.join("lidar.pcap");
        let packets: Vec<(u64, Vec<u8>)> = velodyne::pcap::read_udp_file(&p)
            .map_err(|e| bad(&p, e))?
            .into_iter()
            .filter(|d| d.payload.len() == DATA_PACKET_LEN)
            .filter_map(|d| Some((d.ts_ns?, d.payload.to_vec())))
            .collect();
        if packets.len() != truth.packets.len() {
            return Err(bad(
                &p,
                format!(
                    "{} data packets but the truth lists {}",
                    packets.len(),
                    truth.packets.len()
                ),
            ));
        }
        let model = rig
            .lidar
            .model
            .pinned()
            .ok_or_else(|| bad(&dir.join("rig.toml"), "the LiDAR model is not pinned"))?;
        if truth.info.return_mode == "dual" {
            return Err(bad(
                &dir.join("truth"),
                "dual return recordings are not evaluated",
            ));
        }
        let mut dec = Decoder::new(DecoderConfig {
            model: Some(model),
            ..DecoderConfig::default()
        });
        let mut labels: HashMap<Key, Label> = HashMap::new();
        let mut pts = Vec::new();
        for (i, (_, payload)) in packets.iter().enumerate() {
            let (Some(tp), Some(hits)) = (truth.packets.get(i), truth.packet_hits(i)) else {
                continue;
            };
            pts.clear();
            if dec.decode(payload, tp.first_firing_ns, &mut pts).is_err() {
                continue;
            }
            // The decoder keeps, in block and channel order, exactly the
            // channels with a non-zero distance.
            let kept = (0..HITS_PER_PACKET).filter(|&k| {
                let at = (k / 32) * BLOCK_LEN + 4 + (k % 32) * 3;
                payload.get(at..at + 2).is_some_and(|d| d != [0, 0])
            });
            for (p, k) in pts.iter().zip(kept) {
                let label = Label {
                    surface: hits[k],
                    fire_ns: p.time_ns,
                };
                labels
                    .entry(key(p))
                    .and_modify(|l| l.surface = AMBIGUOUS)
                    .or_insert(label);
            }
        }
        let mut frames = Vec::with_capacity(rig.cameras.len());
        for (c, cam) in rig.cameras.iter().enumerate() {
            let p = dir.join("cameras").join(&cam.name);
            let rec = camera::Recording::open(&p).map_err(|e| bad(&p, e))?;
            let mids: HashMap<u64, u64> = truth
                .frames
                .iter()
                .filter(|f| f.camera == c && !f.event.dropped)
                .map(|f| (f.event.seq, f.event.mid_ns))
                .collect();
            frames.push(
                rec.frames
                    .iter()
                    .map(|f| {
                        let t = f.meta.time_ns;
                        (t, mids.get(&f.meta.seq).copied().unwrap_or(t))
                    })
                    .collect(),
            );
        }
        Ok(Drive {
            path: scene.rig_path(),
            rig,
            scene,
            truth,
            packets,
            frames,
            labels,
        })
    }

    fn t_s(&self, ns: u64) -> f64 {
        (ns as f64 - self.truth.info.host_start_ns as f64) * 1e-9
    }
}

/// Evaluates the simulated drive in `dir` (a `hydraview sim` output).
pub fn evaluate(dir: &Path, options: &EvalOptions) -> Result<EvalReport, EvalError> {
    let drive = Drive::load(dir)?;
    let mut modes = Vec::new();
    for &mode in &options.modes {
        let outcome = match mode {
            EvalMode::TrueMotion if drive.truth.motion.is_empty() => ModeOutcome::NotAvailable(
                "the recording has no truth/motion.csv (made before the rig could move)".into(),
            ),
            _ => run_mode(&drive, dir, mode, options)?,
        };
        modes.push((mode, outcome));
    }
    Ok(EvalReport {
        dir: dir.to_path_buf(),
        cameras: drive.rig.cameras.iter().map(|c| c.name.clone()).collect(),
        modes,
    })
}

/// One input of the merged replay.
enum Input {
    Packet(usize),
    Frame(usize, usize),
    Motion(usize),
}

fn run_mode(
    drive: &Drive,
    dir: &Path,
    mode: EvalMode,
    options: &EvalOptions,
) -> Result<ModeOutcome, EvalError> {
    let mut config = PipelineConfig::replay(drive.rig.clone(), dir, ReplayRate::AsFastAsPossible);
    config.stream_views = false;
    config.lidar_delay_ns = drive.truth.info.packet_interval_ns + drive.truth.info.latency_ns;
    config.compensation = match mode {
        EvalMode::Off => Compensation::Off,
        EvalMode::TrueMotion => Compensation::Input,
        EvalMode::Estimated => Compensation::Estimated,
    };
    let cams = drive.rig.cameras.len();
    let stats = Arc::new(PipelineStats::new(cams));
    let mut core = PipelineCore::new(&config, stats)?;
    // Every input by its recorded time, as the fast replay merges them.
    let mut inputs: Vec<(u64, Input)> = drive
        .packets
        .iter()
        .enumerate()
        .map(|(i, p)| (p.0, Input::Packet(i)))
        .collect();
    for (c, frames) in drive.frames.iter().enumerate() {
        inputs.extend(
            frames
                .iter()
                .enumerate()
                .map(|(i, f)| (f.0, Input::Frame(c, i))),
        );
    }
    if mode == EvalMode::TrueMotion {
        inputs.extend(
            drive
                .truth
                .motion
                .iter()
                .enumerate()
                .map(|(i, m)| (m.t_ns, Input::Motion(i))),
        );
    }
    inputs.sort_by_key(|i| i.0);
    let mut judge = Judge::new(drive, options);
    // The estimated column: the LiDAR odometry registers each fused
    // frame's scan as it comes out of the core, as the daemon's
    // `hv-odometry` worker does, and its sample goes back into the core
    // before any later input, so that the next scans are compensated with
    // the estimate of the scans before them (never their own). Run
    // inline, it is deterministic: the daemon's worker may skip a scan
    // when it falls behind, this never does.
    let mut odometry =
        (mode == EvalMode::Estimated).then(|| lidar_odometry::Odometry::builder().build());
    let mut drain = |core: &mut PipelineCore, judge: &mut Judge<'_>| {
        while let Some(out) = core.poll_output() {
            let sample = match (&out, odometry.as_mut()) {
                (CoreOutput::Fuse(job), Some(o)) => o
                    .register(&job.scan.points)
                    .ok()
                    .map(|s| (s, o.stats().degenerate > 0)),
                _ => None,
            };
            judge.output(out);
            if let Some((s, degenerate)) = sample {
                judge.estimates += 1;
                judge.degenerate += u64::from(degenerate);
                core.on_ego_motion(s);
            }
        }
    };
    for (t, input) in inputs {
        core.handle_timeout(t);
        drain(&mut core, &mut judge);
        match input {
            Input::Packet(i) => core.on_packet(&drive.packets[i].1, t),
            Input::Frame(c, i) => core.on_frame(
                c,
                FrameStamp {
                    seq: i as u64,
                    time_ns: t,
                },
            ),
            Input::Motion(i) => core.on_ego_motion(drive.truth.motion[i].sample()),
        }
    }
    core.finish();
    drain(&mut core, &mut judge);
    Ok(judge.finish())
}

/// Judges every fused frame against the truth.
struct Judge<'d> {
    drive: &'d Drive,
    options: &'d EvalOptions,
    models: Vec<CameraModel>,
    rois: Vec<Roi>,
    renderers: Vec<CameraRenderer>,
    figures: Vec<Figures>,
    scans: u64,
    compensated: u64,
    /// Scans the LiDAR odometry gave a sample for (estimated column).
    estimates: u64,
    /// Of those, degenerate along a direction.
    degenerate: u64,
    seen: usize,
    counter: usize,
    pixels: Vec<u16>,
    original: Vec<Point>,
    moved: Vec<Point>,
}

impl<'d> Judge<'d> {
    fn new(drive: &'d Drive, options: &'d EvalOptions) -> Judge<'d> {
        let cams = &drive.rig.cameras;
        Judge {
            drive,
            options,
            models: cams.iter().map(CameraModel::new).collect(),
            rois: cams
                .iter()
                .map(|c| Roi::of_camera(c, DEFAULT_DEPTH_M))
                .collect(),
            renderers: cams.iter().map(CameraRenderer::new).collect(),
            figures: vec![Figures::default(); cams.len()],
            scans: 0,
            compensated: 0,
            estimates: 0,
            degenerate: 0,
            seen: 0,
            counter: 0,
            pixels: Vec::new(),
            original: Vec::new(),
            moved: Vec::new(),
        }
    }

    fn output(&mut self, out: CoreOutput) {
        let CoreOutput::Fuse(job) = out else { return };
        self.seen += 1;
        if self.seen <= self.options.skip_scans {
            return;
        }
        self.scans += 1;
        self.compensated += u64::from(job.motion.is_some());
        let index = SectorIndex::of_points(&job.scan.points);
        for d in &job.decisions {
            let Some(frame) = d.frame else { continue };
            self.camera(&job, &index, d.camera, frame.seq as usize, frame.time_ns);
        }
    }

    fn camera(&mut self, job: &FuseJob, index: &SectorIndex, c: usize, rec: usize, time_ns: u64) {
        let drive = self.drive;
        let (Some(model), Some(roi), Some(renderer)) =
            (self.models.get(c), self.rois.get(c), self.renderers.get(c))
        else {
            return;
        };
        let Some(&(_, mid_ns)) = drive.frames.get(c).and_then(|f| f.get(rec)) else {
            return;
        };
        // The points of the camera's sector, as measured and as moved.
        self.original.clear();
        for r in index.ranges(roi) {
            if let Some(part) = job.scan.points.get(r) {
                self.original.extend_from_slice(part);
            }
        }
        self.moved.clear();
        match &job.motion {
            Some(m) => {
                compensate_into(
                    &self.original,
                    &m.track,
                    m.target_ns(time_ns),
                    &mut self.moved,
                );
            }
            None => self.moved.extend_from_slice(&self.original),
        }
        let t_mid = drive.t_s(mid_ns);
        let frozen = Frozen::at(&drive.scene, t_mid);
        let pose_mid = drive.path.state(t_mid);
        let (w, h) = (renderer.width(), renderer.height());
        self.pixels.clear();
        self.pixels.resize((w * h) as usize, UNCAST);
        let filter = AzimuthFilter::new(roi);
        let r = i64::from(self.options.edge_px);
        let stride = self.options.point_stride.max(1);
        let mut fig = Figures::default();
        for (orig, p) in self.original.iter().zip(&self.moved) {
            if !filter.contains(p.x, p.y) {
                continue;
            }
            let Some(q) = model.project([p.x, p.y, p.z]) else {
                continue;
            };
            self.counter += 1;
            if self.counter % stride != 0 {
                continue;
            }
            let Some(label) = drive.labels.get(&key(orig)).copied() else {
                continue;
            };
            if label.surface == AMBIGUOUS {
                continue;
            }
            let (u, v) = q.pixel();
            let mut shows = |x: i64, y: i64| -> u16 {
                if x < 0 || y < 0 || x >= i64::from(w) || y >= i64::from(h) {
                    return NOTHING;
                }
                let at = (y as u32 * w + x as u32) as usize;
                if self.pixels[at] == UNCAST {
                    self.pixels[at] = renderer
                        .cast_pixel(&frozen, &pose_mid, x as u32, y as u32)
                        .map_or(NOTHING, |hit| hit.surface);
                }
                self.pixels[at]
            };
            let centre = shows(i64::from(u), i64::from(v));
            let uniform = centre != NOTHING
                && (-r..=r).all(|dv| {
                    (-r..=r).all(|du| shows(i64::from(u) + du, i64::from(v) + dv) == centre)
                });
            if !uniform {
                fig.near_edges += 1;
                continue;
            }
            fig.judged += 1;
            fig.on_surface += u64::from(centre == label.surface);
            // Where the point truly is in the frame: its world position at
            // the firing, plus its object's own motion to the exposure.
            let t_fire = drive.t_s(label.fire_ns);
            let mut world = drive.path.state(t_fire).to_world([
                f64::from(orig.x),
                f64::from(orig.y),
                f64::from(orig.z),
            ]);
            if let Some(m) = label
                .surface
                .checked_sub(FIRST_OBJECT)
                .and_then(|i| drive.scene.objects.get(usize::from(i)))
                .and_then(|o| o.motion.as_ref())
            {
                let (a, b) = (m.offset_at(t_fire), m.offset_at(t_mid));
                for k in 0..3 {
                    world[k] += b[k] - a[k];
                }
            }
            let l = pose_mid.to_lidar(world);
            if let Some(t) = model.project([l[0] as f32, l[1] as f32, l[2] as f32]) {
                fig.errors_px.push((q.u - t.u).hypot(q.v - t.v));
            }
        }
        if let Some(f) = self.figures.get_mut(c) {
            f.add(&fig);
        }
    }

    fn finish(mut self) -> ModeOutcome {
        let mut overall = Figures::default();
        for f in &mut self.figures {
            f.finish();
            overall.add(f);
        }
        overall.finish();
        ModeOutcome::Measured {
            cameras: self.figures,
            overall,
            scans: self.scans,
            compensated: self.compensated,
            estimates: self.estimates,
            degenerate: self.degenerate,
        }
    }
}
