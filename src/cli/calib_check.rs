//! `hydraview calib check`: draws a capture's LiDAR points into recorded
//! frames through the rig's calibration, for a person to judge, and prints
//! the edge-alignment score (LiDAR depth edges on image edges).

use std::path::PathBuf;

use anyhow::Context as _;

use hydraview::calib::board::GrayImage;
use hydraview::calib::edge_score::{depth_edges, edge_alignment_score, edge_map};
use hydraview::overlay::{draw_points, write_png, DotStyle, RgbImage};
use hydraview::projection::CameraModel;
use hydraview::rig::Rig;

/// Arguments of `hydraview calib check`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The rig file with the calibration to check.
    #[arg(long)]
    pub rig: PathBuf,
    /// A frame recording of one camera (see `hydraview grab`).
    #[arg(long)]
    pub recording: PathBuf,
    /// The rig camera the recording is from (default: the first).
    #[arg(long)]
    pub camera: Option<String>,
    /// Velodyne capture of the same static scene.
    #[arg(long)]
    pub pcap: PathBuf,
    /// Frame indices to draw, comma-separated (default: the first).
    #[arg(long, default_value = "0")]
    pub frames: String,
    /// Directory for the PNGs.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Range jump that makes a depth edge, metres.
    #[arg(long, default_value_t = 0.5)]
    pub jump: f64,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig)?;
    let cam = match &args.camera {
        Some(name) => rig
            .camera(name)
            .with_context(|| format!("{}: no camera `{name}`", args.rig.display()))?,
        None => rig.cameras.first().context("the rig has no camera")?,
    };
    let model = CameraModel::new(cam);
    let recording = camera::recording::Recording::open(&args.recording)?;
    if (recording.width, recording.height) != (cam.width, cam.height) {
        anyhow::bail!(
            "recording {} is {}×{} but camera `{}` is {}×{}",
            args.recording.display(),
            recording.width,
            recording.height,
            cam.name,
            cam.width,
            cam.height
        );
    }
    let datagrams = velodyne::pcap::read_udp_file(&args.pcap)?;
    let mut decoder = velodyne::Decoder::new(velodyne::DecoderConfig {
        model: None,
        calibration: None,
        min_range_m: 0.3,
        max_range_m: 100.0,
    });
    let mut pts = Vec::new();
    let mut malformed = 0usize;
    for d in datagrams
        .iter()
        .filter(|d| d.payload.len() == velodyne::packet::DATA_PACKET_LEN)
    {
        if decoder.decode(&d.payload, 0, &mut pts).is_err() {
            malformed += 1;
        }
    }
    if malformed > 0 {
        eprintln!("skipped {malformed} malformed data packets");
    }
    let rings: Vec<u8> = pts.iter().map(|p| p.ring).collect();
    let ranges: Vec<f64> = pts.iter().map(|p| f64::from(p.distance)).collect();
    let edge_idx = depth_edges(&rings, &ranges, args.jump);
    let projected: Vec<(f32, f32, f32)> = pts
        .iter()
        .filter_map(|p| model.project([p.x, p.y, p.z]))
        .map(|q| (q.u, q.v, q.depth))
        .collect();
    let edge_px: Vec<(f64, f64)> = edge_idx
        .iter()
        .filter_map(|&i| model.project([pts[i].x, pts[i].y, pts[i].z]))
        .map(|q| (f64::from(q.u), f64::from(q.v)))
        .collect();
    println!(
        "{} points, {} in camera `{}`, {} depth-edge points in view",
        pts.len(),
        projected.len(),
        cam.name,
        edge_px.len()
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut bytes = Vec::new();
    let mut rgb = vec![0u8; cam.width as usize * cam.height as usize * 3];
    for text in args.frames.split(',') {
        let i: usize = text
            .trim()
            .parse()
            .with_context(|| format!("--frames: `{text}` is not a frame index"))?;
        let frame = recording.read_frame(i, &mut bytes)?;
        camera::decode::decode_frame_into(
            recording.format,
            recording.width,
            recording.height,
            &bytes,
            &mut rgb,
        )
        .with_context(|| format!("decoding {}", frame.path.display()))?;
        let gray = GrayImage::from_rgb(cam.width, cam.height, &rgb);
        let score = edge_alignment_score(&gray, &edge_map(&gray), &edge_px);
        let mut image = RgbImage::from_raw(cam.width, cam.height, rgb.clone())?;
        draw_points(&mut image, projected.iter().copied(), &DotStyle::default());
        let path = args.out.join(format!("check_{}_{i:06}.png", cam.name));
        write_png(&path, &image)?;
        match score {
            Some(s) => println!(
                "frame {i}: edge-alignment score {s:.3} (1 = chance) -> {}",
                path.display()
            ),
            None => println!(
                "frame {i}: no depth edge falls in the image -> {}",
                path.display()
            ),
        }
    }
    Ok(())
}
