//! `hydraview view`: subscribe to the fused frames and print one line per
//! frame; optionally write overlay PNGs and the 360° panorama.
//!
//! A line reads
//! `seq=12 scan=340 latency_ms=3.210 transport_ms=0.081 cams=F:+1.20,L:-17.00,M`
//! (per camera clockwise: Fresh/Late/Missing and the sync gap in ms), and
//! with `--checksum` ends in ` sums=<cam>:<layer>=<hex>,…` using
//! [`hydraview::subscribe::layer_checksum`], which the tests and the
//! Python example compute the same way.
//!
//! With `--camera N` it prints camera N's streaming views instead, each
//! sent as soon as the sweep has left the camera's sector:
//! `seq=40 scan=41 cam=0 F:+1.20 latency_ms=0.812 transport_ms=0.042 depth_px=1234`
//! (latency from the sector swept to receipt).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use hydraview::fusion::{CameraLayers, LayerKind};
use hydraview::overlay::{self, DotStyle, RgbImage};
use hydraview::subscribe::{
    layer_checksum, FusedFrame, FusedSubscriber, ViewFrame, ViewSubscriber,
};
use hydraview::sync::SyncStatus;
use hydraview::transport::DEFAULT_PREFIX;

/// Arguments of `hydraview view`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Service prefix: reads `<prefix>/fused`.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// Stop after this many frames (0: until Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
    /// Seconds to wait for the daemon to create the service.
    #[arg(long, default_value_t = 10.0)]
    pub wait: f64,
    /// Fail when no frame arrives for this many seconds.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    /// Write per-camera overlay PNGs (points drawn red near, green far)
    /// and the panorama into this directory.
    #[arg(long)]
    pub snapshot: Option<PathBuf>,
    /// With `--snapshot`, write every N-th frame (1: every frame).
    #[arg(long, default_value_t = 1)]
    pub snapshot_every: u64,
    /// Append per-layer checksums to every line.
    #[arg(long)]
    pub checksum: bool,
    /// Print camera N's streaming views (`<prefix>/view/<N>`, sent as soon
    /// as the sweep has left its sector) instead of the fused frames.
    #[arg(long, conflicts_with_all = ["snapshot", "checksum"])]
    pub camera: Option<usize>,
}

/// Runs the viewer.
pub fn run(args: Args) -> anyhow::Result<()> {
    let secs = |v: f64, what: &str| {
        Duration::try_from_secs_f64(v).with_context(|| format!("--{what} {v}: not a duration"))
    };
    let open_timeout = secs(args.wait, "wait")?;
    let frame_timeout = secs(args.timeout, "timeout")?;
    if args.snapshot_every == 0 {
        anyhow::bail!("--snapshot-every must be at least 1");
    }
    if let Some(camera) = args.camera {
        return run_views(&args, camera, open_timeout, frame_timeout);
    }
    if let Some(dir) = &args.snapshot {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating snapshot directory {}", dir.display()))?;
    }
    let sub = FusedSubscriber::builder()
        .prefix(&args.prefix)
        .node_name("hydraview-view")
        .open_timeout(open_timeout)
        .create()
        .with_context(|| format!("subscribing to {}/fused", args.prefix))?;
    print_each(
        args.count,
        args.timeout,
        ("frame", sub.service_name()),
        || Ok(sub.wait(frame_timeout)?),
        || sub.termination_requested(),
        |frame| describe(frame, args.checksum),
        |frame, received| match &args.snapshot {
            Some(dir) if received % args.snapshot_every == 0 => snapshot(frame, dir),
            _ => Ok(()),
        },
    )
}

/// Prints one line per item received until `count` (0: no end) or a
/// termination request; `after` runs once the line is out. No item for
/// `timeout_s` is an error naming `what` and the service.
fn print_each<T>(
    count: u64,
    timeout_s: f64,
    (what, service): (&str, &str),
    mut wait: impl FnMut() -> anyhow::Result<Option<T>>,
    terminated: impl Fn() -> bool,
    mut line_of: impl FnMut(&T) -> anyhow::Result<String>,
    mut after: impl FnMut(&T, u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut received = 0u64;
    while count == 0 || received < count {
        let Some(item) = wait()? else {
            if terminated() {
                break;
            }
            anyhow::bail!("no {what} on {service} for {timeout_s:.1} s ({received} received)");
        };
        let line = line_of(&item)?;
        {
            let mut out = stdout.lock();
            writeln!(out, "{line}")?;
            // One line per item must reach a pipe at once, not at exit.
            out.flush()?;
        }
        after(&item, received)?;
        received += 1;
    }
    Ok(())
}

fn status_letter(s: Option<SyncStatus>) -> char {
    match s {
        Some(SyncStatus::Fresh) => 'F',
        Some(SyncStatus::Late) => 'L',
        Some(SyncStatus::Missing) => 'M',
        None => '?',
    }
}

/// The one-line summary of a frame.
/// `--camera N`: one line per view of camera N.
fn run_views(
    args: &Args,
    camera: usize,
    open_timeout: Duration,
    view_timeout: Duration,
) -> anyhow::Result<()> {
    let sub = ViewSubscriber::builder()
        .prefix(&args.prefix)
        .node_name(&format!("hydraview-view-camera{camera}"))
        .open_timeout(open_timeout)
        .create_view(camera)
        .with_context(|| format!("subscribing to {}/view/{camera}", args.prefix))?;
    print_each(
        args.count,
        args.timeout,
        ("view", sub.service_name()),
        || Ok(sub.wait(view_timeout)?),
        || sub.termination_requested(),
        describe_view,
        |_, _| Ok(()),
    )
}

fn describe_view(view: &ViewFrame) -> anyhow::Result<String> {
    let h = view.header();
    let s = h.camera.sync_status();
    let mut line = format!(
        "seq={} scan={} cam={} {}",
        h.sequence,
        h.scan_seq,
        h.camera_index,
        status_letter(s)
    );
    if s != Some(SyncStatus::Missing) {
        write!(line, ":{:+.2}", h.camera.gap_ns as f64 / 1e6)?;
    }
    let depth_px = view
        .layers()?
        .depth
        .map_or(0, |d| d.iter().filter(|z| **z > 0.0).count());
    write!(
        line,
        " latency_ms={:.3} transport_ms={:.3} depth_px={depth_px}",
        view.latency_ns() as f64 / 1e6,
        view.transport_latency_ns() as f64 / 1e6,
    )?;
    Ok(line)
}

fn describe(frame: &FusedFrame, checksum: bool) -> anyhow::Result<String> {
    let h = frame.header();
    let mut line = format!(
        "seq={} scan={} latency_ms={:.3} transport_ms={:.3} cams=",
        h.sequence,
        h.scan_seq,
        frame.latency_ns() as f64 / 1e6,
        frame.transport_latency_ns() as f64 / 1e6,
    );
    for (i, cam) in frame.cameras().iter().enumerate() {
        if i > 0 {
            line.push(',');
        }
        let s = cam.sync_status();
        line.push(status_letter(s));
        if s != Some(SyncStatus::Missing) {
            write!(line, ":{:+.2}", cam.gap_ns as f64 / 1e6)?;
        }
    }
    if checksum {
        line.push_str(" sums=");
        let mut first = true;
        for i in 0..frame.cameras().len() {
            let layers = frame.layers(i)?;
            for (kind, bytes) in layer_bytes(&layers) {
                if !first {
                    line.push(',');
                }
                first = false;
                write!(line, "{i}:{}={:016x}", kind.name(), layer_checksum(bytes))?;
            }
        }
    }
    Ok(line)
}

/// Each present layer as bytes, in kind order.
fn layer_bytes<'a>(l: &CameraLayers<'a>) -> Vec<(LayerKind, &'a [u8])> {
    let mut v: Vec<(LayerKind, &'a [u8])> = Vec::new();
    if let Some(b) = l.rgb {
        v.push((LayerKind::Rgb, b));
    }
    if let Some(d) = l.depth {
        v.push((LayerKind::Depth, bytemuck::cast_slice(d)));
    }
    if let Some(b) = l.intensity {
        v.push((LayerKind::Intensity, b));
    }
    if let Some(b) = l.ring {
        v.push((LayerKind::Ring, b));
    }
    if let Some(t) = l.time_offset_us {
        v.push((LayerKind::TimeOffset, bytemuck::cast_slice(t)));
    }
    v
}

/// Writes `cam<i>_<seq>.png` per camera with an image, and
/// `panorama_<seq>.png` of them side by side.
fn snapshot(frame: &FusedFrame, dir: &Path) -> anyhow::Result<()> {
    let seq = frame.header().sequence;
    let style = DotStyle::default();
    let mut images = Vec::new();
    for (i, cam) in frame.cameras().iter().enumerate() {
        let layers = frame.layers(i)?;
        let Some(rgb) = layers.rgb else { continue };
        // A missing camera's RGB layer holds no image of this scan: show
        // it black so it is not mistaken for a current view.
        let data = if cam.sync_status() == Some(SyncStatus::Missing) {
            vec![0; rgb.len()]
        } else {
            rgb.to_vec()
        };
        let mut img = RgbImage::from_raw(layers.width, layers.height, data)
            .with_context(|| format!("camera {i} RGB layer"))?;
        if let Some(depth) = layers.depth {
            overlay::draw_depth_layer(&mut img, depth, &style)
                .with_context(|| format!("camera {i} depth layer"))?;
        }
        overlay::write_png(&dir.join(format!("cam{i}_{seq:06}.png")), &img)?;
        images.push(img);
    }
    if !images.is_empty() {
        let views: Vec<_> = images.iter().map(|im| im.view()).collect();
        let pano = overlay::panorama(&views, None)?;
        overlay::write_png(&dir.join(format!("panorama_{seq:06}.png")), &pano)?;
    }
    Ok(())
}
