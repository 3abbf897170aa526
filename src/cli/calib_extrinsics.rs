//! `hydraview calib extrinsics`: the LiDAR→camera extrinsic from board
//! corners seen by both sensors (3D–3D: Kabsch then ICP) or from corners
//! and their pixels (2D–3D: PnP); corners in the LiDAR frame can be fitted
//! from a capture and a region; or everything from a recording
//! (`--recording`: the board found in the LiDAR sweeps and in the frames,
//! see [`hydraview::calib::recording_extrinsic`]).

use std::io::BufRead as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use hydraview::calib::extrinsic::{icp, kabsch, rms_residual, IcpOptions};
use hydraview::calib::lens::Lens;
use hydraview::calib::lidar_board::{fit_board, Region, RingPoint};
use hydraview::calib::pnp::solve_pnp;
use hydraview::calib::Pose;
use hydraview::rig::{rotation_from_rpy_deg, rpy_deg_from_rotation, Rig};

/// Arguments of `hydraview calib extrinsics`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A recording (`lidar.pcap` and `cameras/<name>/`, as `hydraview grab`
    /// and `hydraview sim` write): find the board in both sensors and solve
    /// with no hand-made files. Needs `--camera` (a name, a comma-separated
    /// list, or `all`), `--board`, `--square` and `--board-size`; the rig
    /// is `--rig` or `DIR/rig.toml` (only its intrinsics are used).
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Inner corners of the checkerboard, COLSxROWS (with `--recording`).
    #[arg(long, default_value = "8x6")]
    pub board: String,
    /// Side of one square, metres (with `--recording`).
    #[arg(long)]
    pub square: Option<f64>,
    /// Board corners in the LiDAR frame: CSV with columns x, y, z.
    #[arg(long)]
    pub lidar_points: Option<PathBuf>,
    /// The same corners in the camera frame (CSV x, y, z), row for row,
    /// for the 3D–3D solution.
    #[arg(long)]
    pub camera_points: Option<PathBuf>,
    /// The corners' pixels (CSV u, v), row for row, for PnP; needs
    /// `--rig` and `--camera` for the lens.
    #[arg(long)]
    pub pixels: Option<PathBuf>,
    /// Fit the board's corners from this capture instead of `--lidar-points`.
    #[arg(long)]
    pub pcap: Option<PathBuf>,
    /// LiDAR-frame box holding the board: xmin,xmax,ymin,ymax,zmin,zmax (metres).
    #[arg(long, allow_hyphen_values = true)]
    pub region: Option<String>,
    /// Board outline, metres, WIDTHxHEIGHT (with `--recording`: the width
    /// runs along the board's columns).
    #[arg(long, default_value = "0.9x0.7")]
    pub board_size: String,
    /// With `--recording`: write `extrinsic_<camera>_<frame>.png` here for
    /// every board pose used (the frame's corners, the camera's board
    /// outline in green, the LiDAR's through the solved extrinsic in
    /// magenta).
    #[arg(long)]
    pub debug_dir: Option<PathBuf>,
    /// Write the fitted LiDAR-frame corners to this CSV.
    #[arg(long)]
    pub corners_out: Option<PathBuf>,
    /// Starting guess, Formula 14 roll,pitch,yaw in degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub rpy_deg: Option<String>,
    /// Starting guess T, metres: x,y,z.
    #[arg(long, allow_hyphen_values = true)]
    pub translation: Option<String>,
    /// Rig file: the lens for PnP, and where `--write` puts the result.
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Camera of `--rig`.
    #[arg(long)]
    pub camera: Option<String>,
    /// Write the extrinsic into `--rig`'s `--camera`.
    #[arg(long)]
    pub write: bool,
}

pub(crate) fn numbers<const N: usize>(what: &str, text: &str) -> anyhow::Result<[f64; N]> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} `{text}`: not comma-separated numbers"))?;
    <[f64; N]>::try_from(v.as_slice())
        .ok()
        .filter(|a| a.iter().all(|x| x.is_finite()))
        .with_context(|| format!("{what} `{text}`: need {N} finite numbers"))
}

/// Reads the named columns of a CSV with a header line.
pub fn read_columns<const N: usize>(
    path: &Path,
    names: [&str; N],
) -> anyhow::Result<Vec<[f64; N]>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = lines
        .next()
        .with_context(|| format!("{}: empty, expected a header", path.display()))?
        .with_context(|| format!("cannot read {}", path.display()))?;
    let cols: Vec<String> = header
        .split(',')
        .map(|s| s.trim().to_ascii_lowercase())
        .collect();
    let mut idx = [0usize; N];
    for (k, name) in names.iter().enumerate() {
        idx[k] = cols.iter().position(|c| c == name).with_context(|| {
            format!(
                "{}: header `{header}` has no column `{name}`",
                path.display()
            )
        })?;
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let line =
            line.with_context(|| format!("cannot read {} line {line_no}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut row = [0.0; N];
        for k in 0..N {
            let text = fields.get(idx[k]).copied().unwrap_or("");
            row[k] = text
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{} line {line_no}: `{}` = `{text}` is not a finite number",
                        path.display(),
                        names[k]
                    )
                })?;
        }
        out.push(row);
    }
    Ok(out)
}

/// Every point of a capture (all revolutions: the board stands still).
fn read_capture(path: &Path) -> anyhow::Result<Vec<RingPoint>> {
    let datagrams = velodyne::pcap::read_udp_file(path)?;
    let mut decoder = velodyne::Decoder::new(velodyne::DecoderConfig {
        model: None,
        calibration: None,
        min_range_m: 0.3,
        max_range_m: 100.0,
    });
    let mut pts = Vec::new();
    for d in datagrams
        .iter()
        .filter(|d| d.payload.len() == velodyne::packet::DATA_PACKET_LEN)
    {
        // Malformed packets are skipped: a few lost returns do not move a plane.
        let _ = decoder.decode(&d.payload, 0, &mut pts);
    }
    Ok(pts
        .iter()
        .map(|p| RingPoint {
            xyz: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
            ring: p.ring,
        })
        .collect())
}

pub(crate) fn board_size(text: &str) -> anyhow::Result<[f64; 2]> {
    let (a, b) = text
        .split_once(['x', 'X'])
        .with_context(|| format!("--board-size `{text}`: expected WxH"))?;
    let size = [
        numbers::<1>("--board-size", a)?[0],
        numbers::<1>("--board-size", b)?[0],
    ];
    if size.iter().any(|&s| s <= 0.0) {
        anyhow::bail!("--board-size `{text}`: sides must be positive");
    }
    Ok(size)
}

/// Runs the command on single pictures (`--recording` is
/// `calib_extrinsics_recording`'s, chosen by the `calib` dispatcher).
pub fn run(args: Args) -> anyhow::Result<()> {
    let rig = args.rig.as_deref().map(Rig::load).transpose()?;
    let camera = match (&rig, &args.camera) {
        (Some(r), Some(name)) => Some(
            r.camera(name)
                .with_context(|| format!("the rig has no camera `{name}`"))?
                .clone(),
        ),
        (None, Some(_)) => anyhow::bail!("--camera needs --rig"),
        _ => None,
    };
    let guess = match (&args.rpy_deg, &args.translation) {
        (Some(r), t) => {
            let rpy = numbers::<3>("--rpy-deg", r)?;
            let t = t
                .as_deref()
                .map(|t| numbers::<3>("--translation", t))
                .transpose()?;
            Some(Pose::from_rig(
                &rotation_from_rpy_deg(rpy),
                t.unwrap_or([0.0; 3]),
            ))
        }
        (None, Some(_)) => anyhow::bail!("--translation needs --rpy-deg"),
        (None, None) => None,
    };

    let lidar: Vec<[f64; 3]> = match (&args.lidar_points, &args.pcap) {
        (Some(p), None) => read_columns(p, ["x", "y", "z"])?,
        (None, Some(pcap)) => {
            let region = Region::parse(args.region.as_deref().context("--pcap needs --region")?)?;
            let [w, h] = board_size(&args.board_size)?;
            let pts = read_capture(pcap)?;
            let fit = fit_board(&pts, &region, w, h, 0.03)
                .with_context(|| format!("fitting the board in {}", pcap.display()))?;
            println!(
                "board plane: {} points, RMS {:.1} mm; edges: {} points, RMS {:.1} mm",
                fit.inliers,
                fit.plane_rms_m * 1e3,
                fit.edge_points,
                fit.edge_rms_m * 1e3
            );
            let mut csv = String::from("x,y,z\n");
            for c in &fit.corners {
                println!("corner {:.4} {:.4} {:.4}", c[0], c[1], c[2]);
                csv.push_str(&format!("{},{},{}\n", c[0], c[1], c[2]));
            }
            if let Some(out) = &args.corners_out {
                std::fs::write(out, csv)
                    .with_context(|| format!("cannot write {}", out.display()))?;
                println!("wrote {}", out.display());
            }
            fit.corners.to_vec()
        }
        (Some(_), Some(_)) => anyhow::bail!("give --lidar-points or --pcap, not both"),
        (None, None) => anyhow::bail!("need --lidar-points CSV or --pcap with --region"),
    };

    let pose = match (&args.camera_points, &args.pixels) {
        (Some(cam_path), None) => {
            let cam = read_columns(cam_path, ["x", "y", "z"])?;
            // With a guess, ICP needs no row-for-row pairing; without one,
            // the rows are the pairs.
            let start = match guess {
                Some(g) => g,
                None => {
                    if cam.len() != lidar.len() {
                        anyhow::bail!(
                            "{} LiDAR points but {} camera points; pass --rpy-deg to pair them by ICP",
                            lidar.len(),
                            cam.len()
                        );
                    }
                    let k = kabsch(&lidar, &cam)?;
                    println!("Kabsch RMS {:.2} mm", rms_residual(&k, &lidar, &cam) * 1e3);
                    k
                }
            };
            let r = icp(&lidar, &cam, &start, &IcpOptions::default())?;
            println!(
                "ICP: {} pairs, RMS {:.2} mm, {} iterations",
                r.matched,
                r.rms_m * 1e3,
                r.iterations
            );
            r.pose
        }
        (None, Some(px_path)) => {
            let cam = camera
                .as_ref()
                .context("PnP needs --rig and --camera for the lens")?;
            let px = read_columns(px_path, ["u", "v"])?;
            let r = solve_pnp(
                &lidar,
                &px,
                &Lens::of_camera(cam),
                cam.width,
                cam.height,
                guess.as_ref(),
            )?;
            println!("PnP: RMS {:.3} px", r.rms_px);
            r.pose
        }
        (Some(_), Some(_)) => anyhow::bail!("give --camera-points or --pixels, not both"),
        (None, None) => {
            if args.pcap.is_some() {
                return Ok(());
            }
            anyhow::bail!("need --camera-points (3D–3D) or --pixels (PnP)")
        }
    };
    let rows = pose.rotation_rows();
    let t = pose.translation;
    println!("rotation = {rows:?}");
    println!("rpy_deg = {:?}", rpy_deg_from_rotation(&rows));
    println!("translation = [{}, {}, {}]", t.x, t.y, t.z);
    if args.write {
        let (Some(mut rig), Some(path), Some(name)) =
            (rig, args.rig.as_ref(), args.camera.as_ref())
        else {
            anyhow::bail!("--write needs --rig and --camera");
        };
        let Some(cam) = rig.cameras.iter_mut().find(|c| &c.name == name) else {
            anyhow::bail!("the rig has no camera `{name}`");
        };
        cam.rotation = rows;
        cam.translation = [t.x, t.y, t.z];
        let text = rig.to_toml_string();
        Rig::from_toml_str(&text).context("the updated rig does not validate")?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
        println!("updated camera `{name}` in {}", path.display());
    }
    Ok(())
}
