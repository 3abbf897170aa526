//! `hydraview bench`: the daemon's measurable figures on a replayed
//! recording, in real time (the rates the targets are stated at: 10 Hz
//! LiDAR, six 30 fps MJPEG cameras).
//!
//! - latency scan end → receipt by a subscriber in another process
//!   (`hydraview view`, spawned from this binary), six JPEG decodes and
//!   the fusion included, p50/p99 over at least `--scans` scans;
//! - CPU of this process as % of one core (getrusage) over the steady
//!   window between the `--warmup`-th published frame and the last, with
//!   the replay sources' own threads broken out (they stand in for the
//!   sensors);
//! - resident memory (VmHWM, VmRSS) and the publishers' shared memory.
//!
//! The measuring is the library's (`hydraview::bench`); this module runs
//! the processes and prints. The 3 s fixture is looped
//! (`hydraview::bench::looped`) into a temp directory until
//! it holds enough scans; `--sim WxH` first generates a recording at that
//! image size with the simulator, for the 640×480 case.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use hydraview::bench::{process, write_looped, Figures, Measurement, ProcessSample, RunOutput};
use hydraview::pipeline::{self, Compensation, PipelineConfig, PipelineEvent, ReplayRate};
use hydraview::rig::Rig;

/// Arguments of `hydraview bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording to loop (default: the repository's `fixtures/demo`).
    #[arg(long)]
    pub fixture: Option<PathBuf>,
    /// Scans to measure (after the warm-up).
    #[arg(long, default_value_t = 300)]
    pub scans: usize,
    /// Published frames ignored at the start (start-up, threshold learning).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// Generate a recording at this image size (`640x480`) with the
    /// simulator instead of using the fixture.
    #[arg(long, value_parser = parse_size)]
    pub sim: Option<(u32, u32)>,
    /// Seconds of recording to generate with `--sim` (it is looped).
    #[arg(long, default_value_t = 2.0)]
    pub sim_seconds: f64,
    /// Append the results (markdown) to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Working directory for the looped recording (default: a temp dir,
    /// removed afterwards).
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// Do not publish the per-camera streaming views.
    #[arg(long)]
    pub no_views: bool,
    /// LiDAR packets of reordering the scan and sector assembly waits for
    /// (the daemon's `pipeline.reorder_packets`; default the driver's 2).
    #[arg(long)]
    pub reorder_packets: Option<u32>,
    /// The longest a view waits, once its sector is swept, for a nearer
    /// frame (the daemon's `sync.view_max_wait_ms`; default: no bound, the
    /// nearest frame).
    #[arg(long)]
    pub view_max_wait_ms: Option<f64>,
    /// Also record the fused output as MCAP into this file (the daemon's
    /// `[record] mcap`), to measure what recording costs.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Also publish on ROS 2 over DDS in this domain (the daemon's
    /// `[ros2]`), loopback only: interface `lo`, multicast off, peer
    /// 127.0.0.1 — to measure what DDS costs, with a subscriber of your
    /// own (`tests/ros2_dds/count_clouds.py`).
    #[arg(long)]
    pub ros2_domain: Option<u16>,
    /// Motion compensation (the daemon's `[motion] compensation`: off,
    /// input, estimated): `estimated` runs the LiDAR odometry worker beside
    /// the pipeline, to measure what the estimate costs the latency.
    #[arg(long, default_value = "off", value_parser = parse_compensation)]
    pub compensation: Compensation,
    /// Internal: be the view subscriber process for this prefix and
    /// camera count (`PREFIX:N`), printing one line per view.
    #[arg(long, hide = true)]
    pub subscribe_views: Option<String>,
}

fn parse_compensation(s: &str) -> Result<Compensation, String> {
    s.parse()
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s:?}: expected WxH, e.g. 640x480"))?;
    let p = |v: &str| v.trim().parse::<u32>().map_err(|e| format!("{s:?}: {e}"));
    Ok((p(w)?, p(h)?))
}

/// Runs the bench.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(spec) = &args.subscribe_views {
        return super::bench_views::subscribe(spec);
    }
    let started = Instant::now();
    let work = args.work.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("hydraview-bench-{}", std::process::id()))
    });
    let cleanup = args.work.is_none();
    let result = bench(&args, &work);
    if cleanup {
        let _ = std::fs::remove_dir_all(&work);
    }
    let figures = result?;
    let table = figures.to_markdown();
    println!("{table}");
    if let Some(path) = &args.report {
        let cmd: Vec<String> = std::env::args().collect();
        let uptime = Command::new("uptime")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
            .unwrap_or_else(|e| format!("(uptime: {e})"));
        let text = format!(
            "\n## {}\n\nCommand: `{}` ({:.0} s)\n\n`uptime` before the summary: {uptime}\n\n{table}\n",
            figures.label,
            cmd.join(" "),
            started.elapsed().as_secs_f64()
        );
        use std::io::Write as _;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        f.write_all(text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Generates `seconds` of recording at `width`×`height` into `out`.
fn generate(out: &Path, (width, height): (u32, u32), seconds: f64) -> anyhow::Result<()> {
    use hydraview::sim::{generate, scale_images, scene::Scene, SimOptions};
    let mut rig =
        Rig::from_toml_str(include_str!("../../config/rig.toml")).context("built-in rig")?;
    let base = rig
        .cameras
        .first()
        .map(|c| c.width)
        .context("built-in rig has no camera")?;
    scale_images(&mut rig, f64::from(width) / f64::from(base))?;
    if rig
        .cameras
        .iter()
        .any(|c| (c.width, c.height) != (width, height))
    {
        anyhow::bail!(
            "--sim {width}x{height}: the built-in rig scales to {}x{}",
            rig.cameras[0].width,
            rig.cameras[0].height
        );
    }
    let opts = SimOptions {
        seed: 1,
        duration_s: seconds,
        ..SimOptions::default()
    };
    let t = Instant::now();
    generate(&Scene::default_hall(), &rig, &opts, out)
        .with_context(|| format!("simulating into {}", out.display()))?;
    eprintln!(
        "bench: generated {seconds} s at {width}x{height} in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn bench(args: &Args, work: &Path) -> anyhow::Result<Figures> {
    let source = match args.sim {
        Some(size) => {
            let dir = work.join("sim");
            generate(&dir, size, args.sim_seconds)?;
            dir
        }
        None => hydraview::demo_fixture::locate(args.fixture.as_deref())?,
    };
    let rig_path = source.join("rig.toml");
    let rig = Rig::load(&rig_path).with_context(|| format!("loading {}", rig_path.display()))?;
    let rev_s = 60.0 / rig.lidar.rpm.max(1.0);
    let span_s = recording_seconds(&source.join("lidar.pcap"))?;
    // Margin for scans a loaded machine loses (dropped, unsynchronized).
    let needed = (args.scans + args.warmup) as f64 * 1.4 * rev_s;
    let copies = (needed / span_s).ceil().max(1.0) as u32;
    let looped_dir = work.join("looped");
    let looped = write_looped(&source, &looped_dir, &rig, copies)?;
    eprintln!(
        "bench: {} copies of {} ({} packets, {} frames), {:.0} s of replay",
        looped.copies,
        source.display(),
        looped.packets,
        looped.frames,
        f64::from(copies) * looped.period_ns as f64 / 1e9
    );

    let prefix = format!("hydraview-bench-{}", std::process::id());
    let mut config = PipelineConfig::replay(rig.clone(), &looped_dir, ReplayRate::RealTime);
    config.prefix = prefix.clone();
    config.heartbeat = Duration::from_millis(500);
    config.lidar_delay_ns = super::demo::lidar_delay_ns(&source);
    config.stream_views = !args.no_views;
    config.compensation = args.compensation;
    if let Some(ms) = args.view_max_wait_ms {
        config.sync.max_wait_after_sweep = Some(
            hydraview::sync::SyncConfig::wait_after_sweep_from_ms(ms)
                .with_context(|| format!("--view-max-wait-ms {ms}"))?,
        );
    }
    if let Some(n) = args.reorder_packets {
        config.reorder_packets = n;
    }
    if let Some(path) = &args.mcap {
        config.ros.mcap = Some(hydraview::pipeline::McapConfig::new(
            path.to_string_lossy().into_owned(),
        ));
    }
    if let Some(domain_id) = args.ros2_domain {
        config.ros.ros2 = Some(hydraview::pipeline::Ros2Config {
            dds: ros2_dds::DdsConfig {
                domain_id,
                interface: Some("lo".into()),
                multicast: false,
                peers: vec![std::net::Ipv4Addr::LOCALHOST.into()],
                ..ros2_dds::DdsConfig::default()
            },
            odometry_topic: None,
        });
    }
    let label = label(args, &rig);
    let image_size = rig.cameras.first().map_or((0, 0), |c| (c.width, c.height));
    let mut measurement = Measurement::new(label, image_size, args.warmup, args.scans);
    // The peak memory measured is the pipeline's, not the set-up's (the
    // recording generated or looped above).
    let hwm_reset = process::reset_peak_rss();
    let mut viewer = collect(spawn_viewer(&prefix)?)?;
    let mut view_sub = if args.no_views {
        None
    } else {
        Some(collect(spawn_view_subscriber(&prefix, rig.cameras.len())?)?)
    };

    let (tx, rx) = crossbeam_channel::bounded(1024);
    let stop = Arc::new(AtomicBool::new(false));
    let pipeline = std::thread::Builder::new()
        .name("hv-bench-pipeline".to_owned())
        .spawn(move || pipeline::run_blocking(config, stop, Some(tx)))
        .context("starting the pipeline thread")?;
    for ev in rx.iter() {
        if let PipelineEvent::Published(f) = ev {
            let sample = if measurement.wants_sample(&f) {
                Some(ProcessSample::now()?)
            } else {
                None
            };
            measurement.on_published(&f, sample);
        }
    }
    let memory_mb = process::memory_mb()?;
    let summary = match pipeline.join() {
        Ok(r) => r.context("pipeline")?,
        Err(_) => anyhow::bail!("the pipeline thread panicked"),
    };
    let frame_lines = finish_viewer(&mut viewer)?;
    let view_lines = match view_sub.as_mut() {
        Some(child) => finish_viewer(child)?,
        None => Vec::new(),
    };
    let mcap_bytes = args
        .mcap
        .as_ref()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()));
    Ok(measurement.finish(RunOutput {
        summary: &summary,
        frame_lines: &frame_lines,
        view_lines: &view_lines,
        memory_mb,
        hwm_reset,
        mcap_bytes,
    })?)
}

/// What the run is, for the report's heading.
fn label(args: &Args, rig: &Rig) -> String {
    let source = match args.sim {
        Some((w, h)) => format!(
            "{w}x{h}, {} cameras, generated {} s looped",
            rig.cameras.len(),
            args.sim_seconds
        ),
        None => {
            let (w, h) = rig.cameras.first().map_or((0, 0), |c| (c.width, c.height));
            format!("{w}x{h}, {} cameras, fixture looped", rig.cameras.len())
        }
    };
    format!(
        "{source}, compensation {}, LiDAR reorder window {} packets, {}",
        args.compensation.name(),
        args.reorder_packets
            .unwrap_or(velodyne::scan::ScanConfig::default().reorder_window),
        match args.view_max_wait_ms {
            None => "views wait for the nearest frame".to_owned(),
            Some(ms) => format!("views wait at most {ms} ms after the sweep"),
        }
    )
}

fn recording_seconds(pcap: &Path) -> anyhow::Result<f64> {
    let span = velodyne::replay::CaptureSpan::of_file(pcap)
        .with_context(|| format!("reading {}", pcap.display()))?
        .with_context(|| format!("{}: no timed packets", pcap.display()))?;
    Ok((span.duration_ns() as f64 / 1e9).max(0.1))
}

fn spawn_viewer(prefix: &str) -> anyhow::Result<Child> {
    super::demo::view_command(prefix)?
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the subscriber process (hydraview view)")
}

fn spawn_view_subscriber(prefix: &str, cameras: usize) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("locating the hydraview binary")?;
    Command::new(exe)
        .args(["bench", "--subscribe-views", &format!("{prefix}:{cameras}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the view subscriber process")
}

/// A subscriber process whose stdout is read from the start, so a full
/// pipe never blocks it (that would delay its receipts).
struct Collected {
    child: Child,
    lines: crossbeam_channel::Receiver<String>,
}

fn collect(mut child: Child) -> anyhow::Result<Collected> {
    let rx = super::demo::stdout_lines(&mut child, "subscriber stdout")?;
    Ok(Collected { child, lines: rx })
}

/// The lines so far, plus what comes until a second of quiet after the
/// pipeline ended; then the subscriber is stopped (it would wait on).
fn finish_viewer(c: &mut Collected) -> anyhow::Result<Vec<String>> {
    let mut lines: Vec<String> = c.lines.try_iter().collect();
    while let Ok(l) = c.lines.recv_timeout(Duration::from_secs(1)) {
        lines.push(l);
    }
    let _ = c.child.kill();
    let _ = c.child.wait();
    lines.extend(c.lines.try_iter());
    Ok(lines)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert!(parse_size("640").is_err());
    }
}
