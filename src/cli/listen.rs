//! `hydraview listen`: live packets in, one line per scan out.

use std::net::{IpAddr, SocketAddr};
use std::time::Duration;

use anyhow::Context;
use velodyne::scan::ScanConfig;
use velodyne::stream::{LidarStream, StreamConfig};
use velodyne::udp::{monotonic_ns, Receiver, DATA_PORT};

use hydraview::export::UtcMapping;
use hydraview::pipeline::gps_time::{GpsTracker, DEFAULT_POSITION_PORT, DEFAULT_STALE_AFTER};

use super::lidar_args::LidarArgs;

/// Arguments of `hydraview listen`.
#[derive(clap::Args)]
pub struct Args {
    /// UDP port of the data packets.
    #[arg(long, default_value_t = DATA_PORT)]
    pub port: u16,
    /// Local address to listen on.
    #[arg(long, default_value = "0.0.0.0")]
    pub bind: IpAddr,
    /// Accept packets only from this sensor address (others are counted
    /// as foreign and dropped).
    #[arg(long)]
    pub sensor: Option<IpAddr>,
    /// Stop after this many scans (default: run until interrupted).
    #[arg(long)]
    pub scans: Option<u64>,
    /// UDP port of the position packets (PPS lock, NMEA time); 0: not
    /// opened. A line is printed whenever the GPS state changes.
    #[arg(long, default_value_t = DEFAULT_POSITION_PORT)]
    pub position_port: u16,
    /// Give up when no packet arrives for this many seconds (0: never).
    #[arg(long, default_value_t = 0.0)]
    pub idle_timeout: f64,
    #[command(flatten)]
    pub lidar: LidarArgs,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let addr = SocketAddr::new(args.bind, args.port);
    let mut receiver = Receiver::builder()
        .bind(addr)
        .source_filter(args.sensor)
        .read_timeout(Some(Duration::from_millis(200)))
        .build()
        .with_context(|| format!("listening on {addr}"))?;
    let mut stream = LidarStream::new(StreamConfig {
        decoder: args.lidar.decoder_config()?,
        scan: ScanConfig {
            cut_azimuth_deg: args.lidar.cut_azimuth,
            ..ScanConfig::default()
        },
        ..StreamConfig::default()
    })?;
    eprintln!(
        "listening on {} (receive buffer {} bytes){}",
        receiver.local_addr(),
        receiver.recv_buffer(),
        args.sensor
            .map(|s| format!(", sensor {s} only"))
            .unwrap_or_default()
    );
    let mut gps = open_position(&args)?;
    println!("scan  points  packets  lost  dup  reord  rpm     offset_ms        unc_us  kdrop  foreign  malformed");
    let mut printed = 0u64;
    let mut last_packet_ns = monotonic_ns();
    let mut previous_end: Option<u64> = None;
    let mut warned_malformed = false;
    let mut warned_mismatch = false;
    loop {
        if let Some(g) = gps.as_mut() {
            g.poll()?;
        }
        let batch = receiver.recv_batch()?;
        let now = monotonic_ns();
        if batch.is_empty() {
            let idle = (now - last_packet_ns) as f64 / 1e9;
            if args.idle_timeout > 0.0 && idle > args.idle_timeout {
                anyhow::bail!("no data packet on {addr} for {idle:.1} s");
            }
            continue;
        }
        last_packet_ns = now;
        for d in batch.iter() {
            if let Err(e) = stream.push(d.payload, d.arrival_ns) {
                if !warned_malformed {
                    tracing::warn!(from = %d.src, "dropping data packet: {e} (counted; warned once)");
                    warned_malformed = true;
                }
            }
            if !warned_mismatch {
                if let Some(m) = stream.last_product_mismatch() {
                    tracing::warn!(
                        from = %d.src,
                        "packets report product 0x{:02X} ({}) but --model is {}: decoding as {} \
                         (warned once)",
                        m.product_id,
                        m.reported,
                        m.configured,
                        m.configured
                    );
                    warned_mismatch = true;
                }
            }
        }
        while let Some(scan) = stream.poll_scan() {
            let rpm = previous_end
                .filter(|&e| scan.end_ns > e)
                .map_or(0.0, |e| 60e9 / (scan.end_ns - e) as f64);
            previous_end = Some(scan.end_ns);
            let (offset_ms, unc_us) = stream.last_mapping().map_or((f64::NAN, f64::NAN), |m| {
                (
                    (m.mono_ns as f64 - m.device_ns as f64) / 1e6,
                    m.uncertainty_ns as f64 / 1e3,
                )
            });
            let rs = receiver.stats();
            println!(
                "{:<5} {:<7} {:<8} {:<5} {:<4} {:<6} {:<7.1} {:<16.3} {:<7.1} {:<6} {:<8} {}",
                scan.seq,
                scan.points.len(),
                scan.packets,
                scan.lost_packets,
                scan.duplicates,
                scan.reordered,
                rpm,
                offset_ms,
                unc_us,
                rs.kernel_drops,
                rs.foreign,
                stream.stats().malformed
            );
            stream.recycle(scan);
            printed += 1;
            if args.scans.is_some_and(|n| printed >= n) {
                return Ok(());
            }
        }
    }
}

/// The position socket of `listen` and its tracker.
struct PositionListener {
    receiver: Receiver,
    tracker: GpsTracker,
    /// The state line last printed.
    shown: Option<String>,
}

fn open_position(args: &Args) -> anyhow::Result<Option<PositionListener>> {
    if args.position_port == 0 {
        return Ok(None);
    }
    let addr = SocketAddr::new(args.bind, args.position_port);
    let receiver = Receiver::builder()
        .bind(addr)
        .source_filter(args.sensor)
        .recv_buffer(256 * 1024)
        .nonblocking(true)
        .build()
        .with_context(|| format!("listening for position packets on {addr}"))?;
    let offset = velodyne::udp::RealtimeOffset::sample();
    Ok(Some(PositionListener {
        receiver,
        tracker: GpsTracker::new(DEFAULT_STALE_AFTER, UtcMapping::new(offset.offset_ns)),
        shown: None,
    }))
}

impl PositionListener {
    /// Takes what arrived and prints `gps: …` when the state changed (PPS
    /// status or, while locked, the whole millisecond of the offset).
    fn poll(&mut self) -> anyhow::Result<()> {
        loop {
            let batch = self.receiver.recv_batch()?;
            if batch.is_empty() {
                break;
            }
            for d in batch.iter() {
                if let Err(e) = self.tracker.on_packet(d.payload, d.arrival_ns) {
                    tracing::warn!(from = %d.src, "position packet: {e}");
                }
            }
        }
        let state = self.tracker.state(monotonic_ns());
        let key = format!(
            "{} {:?}",
            state.pps_name(),
            state.gps_minus_host_ns.map(|o| o / 1_000_000)
        );
        if self.shown.as_deref() != Some(key.as_str()) {
            println!("gps: {state}");
            self.shown = Some(key);
        }
        Ok(())
    }
}
