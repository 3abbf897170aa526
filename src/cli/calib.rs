//! `hydraview calib`: calibration helpers.

use std::io::{BufRead as _, BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use hydraview::projection::CameraModel;
use hydraview::rig::Rig;

/// Arguments of `hydraview calib`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: CalibCommand,
}

#[derive(clap::Subcommand)]
enum CalibCommand {
    /// Project LiDAR-frame points (CSV with header columns x, y, z) into
    /// every camera of a rig; writes point,camera,u,v,depth,visible.
    Project {
        /// The rig file (TOML).
        #[arg(long)]
        rig: PathBuf,
        /// Input CSV; more columns than x, y, z are allowed.
        #[arg(long)]
        points: PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
    },
    /// Camera intrinsics and distortion from checkerboard images.
    Intrinsics(super::calib_intrinsics::Args),
    /// LiDAR→camera extrinsic from board corners (3D–3D or PnP).
    Extrinsics(super::calib_extrinsics::Args),
    /// Draw LiDAR points into recorded frames; print the edge-alignment score.
    Check(super::calib_check::Args),
    /// Measure a camera's capture latency by filming `calib timecode` on
    /// this computer's screen; `--write` puts `latency_ms` into the rig.
    Latency(super::calib_latency::LatencyArgs),
    /// Show a timecode of CLOCK_MONOTONIC full screen for `calib latency`.
    Timecode(super::calib_latency::TimecodeArgs),
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        CalibCommand::Project { rig, points, out } => project(&rig, &points, &out),
        CalibCommand::Intrinsics(a) => super::calib_intrinsics::run(a),
        CalibCommand::Extrinsics(a) => match &a.recording {
            Some(dir) => super::calib_extrinsics_recording::run(dir, &a),
            None => super::calib_extrinsics::run(a),
        },
        CalibCommand::Check(a) => super::calib_check::run(a),
        CalibCommand::Latency(a) => super::calib_latency::run_latency(a),
        CalibCommand::Timecode(a) => super::calib_latency::run_timecode(a),
    }
}

fn read_points(path: &Path) -> anyhow::Result<Vec<[f64; 3]>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = lines
        .next()
        .with_context(|| {
            format!(
                "{}: empty file, expected a header with x,y,z",
                path.display()
            )
        })?
        .with_context(|| format!("cannot read {}", path.display()))?;
    let names: Vec<String> = header
        .split(',')
        .map(|s| s.trim().to_ascii_lowercase())
        .collect();
    let column = |want: &str| {
        names.iter().position(|n| n == want).with_context(|| {
            format!(
                "{}: header `{header}` has no column `{want}`",
                path.display()
            )
        })
    };
    let cols = [column("x")?, column("y")?, column("z")?];
    let mut pts = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let line =
            line.with_context(|| format!("cannot read {} line {line_no}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut p = [0.0; 3];
        for (k, &c) in cols.iter().enumerate() {
            let name = ["x", "y", "z"][k];
            let text = fields
                .get(c)
                .with_context(|| format!("{} line {line_no}: no `{name}` field", path.display()))?;
            p[k] = text
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{} line {line_no}: `{name}` = `{text}` is not a finite number",
                        path.display()
                    )
                })?;
        }
        pts.push(p);
    }
    Ok(pts)
}

fn project(rig_path: &Path, points: &Path, out: &Path) -> anyhow::Result<()> {
    let rig = Rig::load(rig_path)?;
    let pts = read_points(points)?;
    let models: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
    let file =
        std::fs::File::create(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut w = BufWriter::new(file);
    let write_err = || format!("cannot write {}", out.display());
    writeln!(w, "point,camera,u,v,depth,visible").with_context(write_err)?;
    for (i, p) in pts.iter().enumerate() {
        for (cam, model) in rig.cameras.iter().zip(&models) {
            let visible = model
                .project([p[0] as f32, p[1] as f32, p[2] as f32])
                .is_some();
            match model.project_unchecked(*p) {
                Some((u, v, z)) => writeln!(w, "{i},{},{u:.6},{v:.6},{z:.6},{visible}", cam.name),
                None => {
                    let z = hydraview::rig::extrinsic::lidar_to_camera(cam, *p)[2];
                    writeln!(w, "{i},{},,,{z:.6},false", cam.name)
                }
            }
            .with_context(write_err)?;
        }
    }
    w.flush().with_context(write_err)?;
    eprintln!(
        "projected {} points into {} cameras: {}",
        pts.len(),
        rig.cameras.len(),
        out.display()
    );
    Ok(())
}
