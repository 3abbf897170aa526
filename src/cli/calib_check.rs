//! `hydraview calib check`: draws a capture's LiDAR points into recorded
//! frames through the rig's calibration, for a person to judge, and prints
//! the edge-alignment score (LiDAR depth edges on image edges).
//!
//! Each frame gets the sweep of its camera's ROI nearest its exposure time
//! (see [`hydraview::calib::check`]), so the scene and the vehicle may move.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use hydraview::calib::board::GrayImage;
use hydraview::calib::check::{check_frame, scans_of_capture, SweepTimeline};
use hydraview::overlay::{draw_points, write_png, DotStyle, RgbImage};
use hydraview::projection::CameraModel;
use hydraview::rig::Rig;
use hydraview::roi::{Roi, DEFAULT_DEPTH_M};
use velodyne::scan::Scan;

/// Arguments of `hydraview calib check`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The rig file with the calibration to check.
    #[arg(long)]
    pub rig: PathBuf,
    /// A frame recording: one camera's directory (with frames.csv, see
    /// `hydraview grab`), or a directory holding one per camera name,
    /// directly or under `cameras/` (as `hydraview sim` writes).
    #[arg(long)]
    pub recording: PathBuf,
    /// The rig camera the frames are from (default: the first).
    #[arg(long)]
    pub camera: Option<String>,
    /// Velodyne capture taken together with the frames, its capture times
    /// on the frames' CLOCK_MONOTONIC (default: RECORDING/lidar.pcap).
    #[arg(long)]
    pub pcap: Option<PathBuf>,
    /// Frame indices to check, comma-separated; `all`; or `synced`, the
    /// frame nearest each sweep of the camera's ROI (what fusion would pair).
    #[arg(long, default_value = "0")]
    pub frames: String,
    /// Directory for the PNGs.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Range jump that makes a depth edge, metres.
    #[arg(long, default_value_t = 0.5)]
    pub jump: f64,
    /// How far LiDAR point times lag the true firing (packet stamp to
    /// capture, about one packet interval plus the link latency),
    /// milliseconds.
    #[arg(long, default_value_t = 0.0)]
    pub lidar_delay_ms: f64,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig)?;
    let cam = match &args.camera {
        Some(name) => rig.camera(name).with_context(|| {
            format!(
                "{}: no camera `{name}` (the rig has {})",
                args.rig.display(),
                camera_names(&rig)
            )
        })?,
        None => rig
            .cameras
            .first()
            .with_context(|| format!("{}: the rig has no camera", args.rig.display()))?,
    };
    if !(args.lidar_delay_ms.is_finite() && args.lidar_delay_ms >= 0.0) {
        anyhow::bail!("--lidar-delay-ms {}: need a time >= 0", args.lidar_delay_ms);
    }
    let delay_ns = (args.lidar_delay_ms * 1e6).round() as u64;
    let model = CameraModel::new(cam);
    let rec_dir = recording_dir(&args.recording, &cam.name)?;
    let recording = camera::recording::Recording::open(&rec_dir)
        .with_context(|| format!("camera `{}` recording", cam.name))?;
    if (recording.width, recording.height) != (cam.width, cam.height) {
        anyhow::bail!(
            "recording {} is {}×{} but camera `{}` is {}×{}",
            rec_dir.display(),
            recording.width,
            recording.height,
            cam.name,
            cam.width,
            cam.height
        );
    }
    let pcap = args
        .pcap
        .clone()
        .unwrap_or_else(|| args.recording.join("lidar.pcap"));
    let scans = read_scans(&pcap, &rig)?;
    let timeline = SweepTimeline::new(&scans, rig.lidar.rpm);
    let roi = Roi::of_camera(cam, DEFAULT_DEPTH_M);
    let crossings = timeline.crossings(&rig.lidar, &roi);
    println!(
        "{}: {} scans, {} points; camera `{}` ROI {:.1}°..{:.1}°, {} sweeps of it",
        pcap.display(),
        scans.len(),
        timeline.points().len(),
        cam.name,
        roi.min_deg,
        roi.max_deg,
        crossings.len()
    );
    let indices = if args.frames.trim().eq_ignore_ascii_case("synced") {
        let times: Vec<u64> = recording.frames.iter().map(|f| f.meta.time_ns).collect();
        synced_frames(&crossings, &times, delay_ns)
    } else {
        frame_indices(&args.frames, recording.frames.len())?
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut bytes = Vec::new();
    let mut rgb = vec![0u8; cam.width as usize * cam.height as usize * 3];
    let mut scores = Vec::new();
    // A frame further than one revolution from every sweep has no LiDAR
    // data of its own: the capture does not cover it.
    let max_gap_ns = hydraview::toi::cycle_ns(rig.lidar.rpm) as u64;
    for i in indices {
        let frame = recording.read_frame(i, &mut bytes)?;
        let frame_ns = frame.meta.time_ns;
        let choice = timeline
            .nearest(&crossings, frame_ns, delay_ns)
            .filter(|c| c.gap_ns.unsigned_abs() <= max_gap_ns);
        let Some(choice) = choice else {
            println!(
                "frame {i} at {frame_ns} ns: no sweep of `{}` within {} ms in {}",
                cam.name,
                max_gap_ns / 1_000_000,
                pcap.display()
            );
            continue;
        };
        camera::decode::decode_frame_into(
            recording.format,
            recording.width,
            recording.height,
            &bytes,
            &mut rgb,
        )
        .with_context(|| format!("decoding {}", frame.path.display()))?;
        let gray = GrayImage::from_rgb(cam.width, cam.height, &rgb);
        let check = check_frame(
            &model,
            &gray,
            timeline.sweep_points(&choice.crossing),
            args.jump,
        );
        let mut image = RgbImage::from_raw(cam.width, cam.height, rgb.clone())?;
        draw_points(
            &mut image,
            check.projected.iter().copied(),
            &DotStyle::default(),
        );
        let path = args.out.join(format!("check_{}_{i:06}.png", cam.name));
        write_png(&path, &image)?;
        let sweep = format!(
            "sweep {:+.2} ms{}, {} points, {} depth edges",
            choice.gap_ns as f64 / 1e6,
            if choice.crossing.measured {
                ""
            } else {
                " (nominal)"
            },
            check.projected.len(),
            check.edge_pixels.len()
        );
        match check.score {
            Some(s) => {
                scores.push(s);
                println!(
                    "frame {i}: {sweep}, edge-alignment score {s:.3} (1 = chance) -> {}",
                    path.display()
                );
            }
            None => println!(
                "frame {i}: {sweep}, no depth edge falls in the image -> {}",
                path.display()
            ),
        }
    }
    if scores.is_empty() {
        anyhow::bail!(
            "no frame of camera `{}` could be scored (no LiDAR sweep near it or no depth edge in view)",
            cam.name
        );
    }
    let mean = scores.iter().sum::<f64>() / scores.len() as f64;
    println!(
        "camera `{}`: mean edge-alignment score {mean:.3} over {} frames",
        cam.name,
        scores.len()
    );
    Ok(())
}

fn camera_names(rig: &Rig) -> String {
    let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// The directory with `name`'s frames.csv under `dir`.
fn recording_dir(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let index = camera::recording::INDEX_FILE;
    let candidates = [
        dir.to_path_buf(),
        dir.join(name),
        dir.join("cameras").join(name),
    ];
    candidates
        .iter()
        .find(|d| d.join(index).is_file())
        .cloned()
        .with_context(|| {
            format!(
                "no recording of camera `{name}`: none of {} exists",
                candidates
                    .iter()
                    .map(|d| d.join(index).display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

/// For each sweep the frame nearest it in time, as Algorithm 1 pairs them
/// (frames earlier than the first sweep or later than the last are skipped
/// by the caller's gap check).
fn synced_frames(
    crossings: &[hydraview::calib::check::Crossing],
    frame_times: &[u64],
    delay_ns: u64,
) -> Vec<usize> {
    let mut out: Vec<usize> = crossings
        .iter()
        .filter_map(|c| {
            let target = c.lidar_ns.saturating_sub(delay_ns);
            (0..frame_times.len()).min_by_key(|&i| frame_times[i].abs_diff(target))
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

fn frame_indices(text: &str, frames: usize) -> anyhow::Result<Vec<usize>> {
    if text.trim().eq_ignore_ascii_case("all") {
        return Ok((0..frames).collect());
    }
    text.split(',')
        .map(|t| {
            let i: usize = t
                .trim()
                .parse()
                .with_context(|| format!("--frames: `{t}` is not a frame index"))?;
            if i >= frames {
                anyhow::bail!("--frames: no frame {i}, the recording has {frames}");
            }
            Ok(i)
        })
        .collect()
}

/// Every scan of the capture, the pcap's capture times taken as packet
/// arrival times.
fn read_scans(pcap: &Path, rig: &Rig) -> anyhow::Result<Vec<Scan>> {
    let datagrams = velodyne::pcap::read_udp_file(pcap)
        .with_context(|| format!("LiDAR capture {}", pcap.display()))?;
    let mut packets = Vec::with_capacity(datagrams.len());
    for (n, d) in datagrams.iter().enumerate() {
        if d.payload.len() != velodyne::packet::DATA_PACKET_LEN {
            continue;
        }
        let ts = d.ts_ns.with_context(|| {
            format!(
                "{}: datagram {n} has no capture time, cannot place it in time",
                pcap.display()
            )
        })?;
        packets.push((ts, &d.payload[..]));
    }
    let (scans, skipped) = scans_of_capture(&rig.lidar, packets)?;
    if skipped > 0 {
        eprintln!("{}: skipped {skipped} bad data packets", pcap.display());
    }
    if scans.is_empty() {
        anyhow::bail!("{}: no LiDAR data packets", pcap.display());
    }
    Ok(scans)
}
