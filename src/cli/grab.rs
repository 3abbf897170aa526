//! `hydraview grab`: save N frames of one camera as a recording (frame files + frames.csv
//! with timestamps, sequence numbers and flags), replayable by the camera replay source.

use std::path::PathBuf;

use anyhow::Context;
use camera::{
    CaptureCore, CaptureSettings, Device, DeviceError, Exposure, ModeRequest, PixelFormat,
    RecordingWriter, StampConfig, V4lConfig, V4lDevice,
};

/// Arguments of `hydraview grab`.
#[derive(clap::Args)]
pub struct Args {
    /// Device, preferably /dev/v4l/by-path/… (stable across reboots).
    #[arg(long)]
    pub device: PathBuf,
    /// Frames to save.
    #[arg(long, default_value_t = 30)]
    pub count: u64,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Pixel format: MJPG or YUYV.
    #[arg(long, default_value = "MJPG")]
    pub format: String,
    /// Width.
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Height.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Frames per second.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Manual exposure in ms (omit for auto exposure).
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    /// Driver stamp minus the instant its source flag names, ms.
    #[arg(long, default_value_t = 0.0)]
    pub latency_ms: f64,
    /// mmap buffers.
    #[arg(long, default_value_t = 4)]
    pub buffers: u32,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let format = PixelFormat::parse(&args.format)
        .with_context(|| format!("--format {}: expected MJPG or YUYV", args.format))?;
    let exposure_ns = args.exposure_ms.map(|ms| (ms * 1e6).round() as u64);
    let cfg = V4lConfig {
        path: args.device.clone(),
        mode: ModeRequest {
            format,
            width: args.width,
            height: args.height,
            fps: args.fps,
        },
        buffer_count: args.buffers,
        exposure: match exposure_ns {
            Some(exposure_ns) => Exposure::Manual { exposure_ns },
            None => Exposure::Auto,
        },
        controls: Vec::new(),
    };
    let mut dev = V4lDevice::open(&cfg)?;
    let stamp = StampConfig {
        latency_ns: (args.latency_ms * 1e6).round() as i64,
        exposure_ns: exposure_ns.unwrap_or(0),
    };
    let mut core = CaptureCore::new(CaptureSettings::new("grab", stamp));
    core.new_stream(dev.exposure_ns());
    let mut out = RecordingWriter::create(&args.out, format, args.width, args.height)?;
    dev.start()?;
    let mut bad = 0u64;
    while out.frames() < args.count {
        if !dev.wait_ready(2000)? {
            anyhow::bail!("{}: no frame within 2 s", args.device.display());
        }
        let mode = dev.mode();
        let raw = match dev.dequeue() {
            Ok(raw) => raw,
            Err(DeviceError::WouldBlock { .. }) | Err(DeviceError::Interrupted { .. }) => continue,
            Err(e) => return Err(e.into()),
        };
        let arrival = camera::clock::monotonic_now_ns();
        match core.on_buffer(&raw, mode, arrival) {
            Ok(meta) => {
                out.write(&meta, raw.bytes)?;
            }
            Err(fault) => {
                bad += 1;
                tracing::warn!("{fault}");
            }
        }
    }
    println!(
        "{} frames in {} ({} dropped, {} rejected); index {}",
        out.frames(),
        args.out.display(),
        core.dropped_total(),
        bad,
        args.out.join(camera::recording::INDEX_FILE).display()
    );
    Ok(())
}
