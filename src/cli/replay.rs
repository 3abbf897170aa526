//! `hydraview replay`: a capture's packets sent over UDP.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use velodyne::pcap::read_udp_file;
use velodyne::replay::{replay_capture, Loops, Rate, ReplayOptions, ReplayTargets};

/// Arguments of `hydraview replay`.
#[derive(clap::Args)]
pub struct Args {
    /// The capture to send (pcap or pcapng).
    pub capture: PathBuf,
    /// Where data packets go, HOST:PORT (e.g. 127.0.0.1:2368).
    #[arg(long)]
    pub to: String,
    /// Where position packets go; by default the same host, port + 5940
    /// (8308 for 2368).
    #[arg(long)]
    pub position_to: Option<String>,
    /// Send no position packets.
    #[arg(long)]
    pub no_position: bool,
    /// Speed factor: 1 real time, 2 twice as fast, 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start over at the end, until interrupted.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Local address to send from (the sensor's address, for filters).
    #[arg(long)]
    pub bind: Option<SocketAddr>,
}

fn resolve(s: &str, flag: &str) -> anyhow::Result<SocketAddr> {
    s.to_socket_addrs()
        .with_context(|| format!("{flag} {s}: not HOST:PORT"))?
        .next()
        .with_context(|| format!("{flag} {s}: no address"))
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let to = resolve(&args.to, "--to")?;
    let targets = match (&args.position_to, args.no_position) {
        (_, true) => ReplayTargets::data_only(to),
        (Some(p), false) => ReplayTargets {
            data: Some(to),
            position: Some(resolve(p, "--position-to")?),
        },
        (None, false) => ReplayTargets::with_position(to)?,
    };
    let datagrams = read_udp_file(&args.capture)?;
    let options = ReplayOptions {
        rate: Rate::new(args.rate)?,
        loops: if args.repeat {
            Loops::Forever
        } else {
            Loops::Count(1)
        },
        targets,
        bind: args.bind,
    };
    let stop = AtomicBool::new(false);
    let stats = replay_capture(&datagrams, &options, &stop)?;
    eprintln!(
        "sent {} data and {} position packets ({} other skipped) in {:.3} s; worst lateness {:.2} ms",
        stats.data_sent,
        stats.position_sent,
        stats.skipped,
        stats.elapsed_ns as f64 / 1e9,
        stats.max_late_ns as f64 / 1e6
    );
    Ok(())
}
