//! `hydraview decode`: a capture's data packets to CSV, PLY or PCD.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use velodyne::pcap::read_udp_file_with_stats;
use velodyne::scan::{ScanAssembler, ScanConfig};
use velodyne::{Decoder, PacketInfo, Point};

use super::lidar_args::LidarArgs;

/// Arguments of `hydraview decode`.
#[derive(clap::Args)]
pub struct Args {
    /// The capture to decode (pcap or pcapng).
    pub capture: PathBuf,
    /// Output file: `.csv`, `.ply` or `.pcd` by extension, or any path
    /// (`/dev/null`, a fifo) with `--format`; stdout when absent or `-`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Output format, for a path without a known extension and for stdout
    /// (default there: CSV). Given with an extension, the two must agree.
    #[arg(long, value_enum)]
    pub format: Option<OutputFormat>,
    /// Print packet, point, scan and loss counts and the decode rate.
    #[arg(long)]
    pub stats: bool,
    #[command(flatten)]
    pub lidar: LidarArgs,
}

/// One decoded point with the bookkeeping the CSV needs.
struct Row {
    scan: u32,
    packet: u32,
    point: Point,
}

const HOUR_NS: u64 = 3_600_000_000_000;

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let format = OutputFormat::resolve(args.out.as_deref(), args.format)?;
    let config = args.lidar.decoder_config()?;
    let (datagrams, pcap_stats) = read_udp_file_with_stats(&args.capture)?;
    let payloads: Vec<&[u8]> = datagrams
        .iter()
        .filter(|d| d.payload.len() == velodyne::packet::DATA_PACKET_LEN)
        .map(|d| d.payload.as_slice())
        .collect();
    let position_packets = datagrams.iter().filter(|d| d.payload.len() == 512).count();

    // The decode stage alone is timed: packets already in memory, points
    // into one preallocated vector, stamped with device time.
    let mut decoder = Decoder::new(config);
    let mut points: Vec<Point> = Vec::with_capacity(payloads.len() * 384);
    let mut spans: Vec<(u32, usize, PacketInfo)> = Vec::with_capacity(payloads.len());
    let mut malformed = 0u64;
    let started = Instant::now();
    for (i, p) in payloads.iter().enumerate() {
        let before = points.len();
        let toh_us = p
            .get(velodyne::packet::TIMESTAMP_OFFSET..velodyne::packet::TIMESTAMP_OFFSET + 4)
            .and_then(|b| <[u8; 4]>::try_from(b).ok())
            .map_or(0, u32::from_le_bytes);
        match decoder.decode(p, u64::from(toh_us) * 1000, &mut points) {
            Ok(info) => spans.push((i as u32, points.len() - before, info)),
            Err(e) => {
                malformed += 1;
                if malformed == 1 {
                    tracing::warn!(packet = i, "skipping malformed data packet: {e}");
                }
            }
        }
    }
    let decode_s = started.elapsed().as_secs_f64();

    let rows = assign_scans(&spans, &points, args.lidar.cut_azimuth);
    let scans = rows.last().map_or(0, |r| r.scan + 1);

    match (&args.out, format) {
        (Some(path), f) if path.as_os_str() != "-" => {
            let file = File::create(path)
                .with_context(|| format!("cannot create output {}", path.display()))?;
            let mut w = BufWriter::new(file);
            f.write(&mut w, &rows)
                .and_then(|()| w.flush())
                .with_context(|| format!("writing {}", path.display()))?;
        }
        (_, f) => {
            let stdout = std::io::stdout();
            let mut w = BufWriter::new(stdout.lock());
            f.write(&mut w, &rows)
                .and_then(|()| w.flush())
                .context("writing to stdout")?;
        }
    }

    if args.stats {
        let mut assembler = ScanAssembler::new(ScanConfig {
            cut_azimuth_deg: args.lidar.cut_azimuth,
            ..ScanConfig::default()
        })?;
        let mut at = 0usize;
        for (_, n, info) in &spans {
            assembler.push(info, &points[at..at + n]);
            at += n;
        }
        assembler.flush();
        let s = assembler.stats();
        let rate = points.len() as f64 / decode_s.max(1e-9);
        eprintln!(
            "{}: {} data packets ({} malformed), {} position packets, {} other frames skipped",
            args.capture.display(),
            payloads.len(),
            malformed,
            position_packets,
            pcap_stats.skipped(),
        );
        eprintln!(
            "points {}  scans {}  lost packets {}  duplicates {}  reordered {}",
            points.len(),
            scans,
            s.lost_packets,
            s.duplicates,
            s.reordered
        );
        eprintln!(
            "decode: {:.3} ms, {:.1} M points/s",
            decode_s * 1e3,
            rate / 1e6
        );
    }
    Ok(())
}

/// Scan index of every point, in packet order: a new scan begins where the
/// sweep passes the cut azimuth, point by point, the same rule the scan
/// assembler applies to an in-order stream.
fn assign_scans(spans: &[(u32, usize, PacketInfo)], points: &[Point], cut_deg: f32) -> Vec<Row> {
    // Encoder azimuths grow clockwise, frame azimuths counter-clockwise.
    let cut_encoder = (-cut_deg).rem_euclid(360.0);
    let mut rows = Vec::with_capacity(points.len());
    let mut scan = 0u32;
    let mut last_phase: Option<f32> = None;
    let mut at = 0usize;
    for &(packet, n, _) in spans {
        for p in &points[at..at + n] {
            let phase = (p.azimuth_deg - cut_encoder).rem_euclid(360.0);
            if let Some(last) = last_phase {
                if phase + 180.0 < last {
                    scan += 1;
                }
            }
            last_phase = Some(phase);
            rows.push(Row {
                scan,
                packet,
                point: *p,
            });
        }
        at += n;
    }
    rows
}

/// What `decode` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// One row per point, the documented columns.
    Csv,
    /// PLY point cloud.
    Ply,
    /// PCD point cloud (PCL).
    Pcd,
}

impl OutputFormat {
    fn name(self) -> &'static str {
        match self {
            OutputFormat::Csv => "csv",
            OutputFormat::Ply => "ply",
            OutputFormat::Pcd => "pcd",
        }
    }

    /// The format for `--out` and `--format`: `--format` when given (it
    /// must agree with a known extension), else the extension, else CSV on
    /// stdout (`-` or no `--out`).
    fn resolve(out: Option<&Path>, format: Option<OutputFormat>) -> anyhow::Result<OutputFormat> {
        let path = out.filter(|p| p.as_os_str() != "-");
        let by_extension = path
            .and_then(|p| p.extension())
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .and_then(|e| match e.as_str() {
                "csv" => Some(OutputFormat::Csv),
                "ply" => Some(OutputFormat::Ply),
                "pcd" => Some(OutputFormat::Pcd),
                _ => None,
            });
        match (path, by_extension, format) {
            (None, _, f) => Ok(f.unwrap_or(OutputFormat::Csv)),
            (Some(p), Some(e), Some(f)) if e != f => anyhow::bail!(
                "--out {} has the extension of {} but --format is {}; drop one",
                p.display(),
                e.name(),
                f.name()
            ),
            (Some(_), Some(e), _) => Ok(e),
            (Some(_), None, Some(f)) => Ok(f),
            (Some(p), None, None) => anyhow::bail!(
                "--out {}: extension must be .csv, .ply or .pcd, or say the format with \
                 --format csv|ply|pcd",
                p.display()
            ),
        }
    }

    fn write(self, w: &mut impl Write, rows: &[Row]) -> std::io::Result<()> {
        match self {
            OutputFormat::Csv => write_csv(w, rows),
            OutputFormat::Ply => write_ply(w, rows),
            OutputFormat::Pcd => write_pcd(w, rows),
        }
    }
}

/// Firing time in µs past the top of the hour, as `µs.fff`.
fn device_time(time_ns: u64) -> (u64, u64) {
    let t = time_ns % HOUR_NS;
    (t / 1000, t % 1000)
}

fn write_csv(w: &mut impl Write, rows: &[Row]) -> std::io::Result<()> {
    writeln!(
        w,
        "scan,packet,x,y,z,intensity,ring,return_type,azimuth_deg,device_time_us"
    )?;
    for r in rows {
        let p = &r.point;
        let (us, frac) = device_time(p.time_ns);
        writeln!(
            w,
            "{},{},{:.6},{:.6},{:.6},{},{},{},{:.2},{}.{:03}",
            r.scan,
            r.packet,
            p.x,
            p.y,
            p.z,
            p.intensity,
            p.ring,
            p.return_type,
            p.azimuth_deg,
            us,
            frac
        )?;
    }
    Ok(())
}

fn write_ply(w: &mut impl Write, rows: &[Row]) -> std::io::Result<()> {
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment HydraView decode; time is µs past the top of the hour\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar intensity\nproperty uchar ring\nproperty uchar return_type\n\
         property float azimuth\nproperty double time\nproperty uint scan\nend_header\n",
        rows.len()
    )?;
    for r in rows {
        write_binary_point(w, r)?;
    }
    Ok(())
}

fn write_pcd(w: &mut impl Write, rows: &[Row]) -> std::io::Result<()> {
    write!(
        w,
        "# .PCD v0.7 - HydraView decode; time is µs past the top of the hour\n\
         VERSION 0.7\nFIELDS x y z intensity ring return_type azimuth time scan\n\
         SIZE 4 4 4 1 1 1 4 8 4\nTYPE F F F U U U F F U\nCOUNT 1 1 1 1 1 1 1 1 1\n\
         WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
        n = rows.len()
    )?;
    for r in rows {
        write_binary_point(w, r)?;
    }
    Ok(())
}

fn write_binary_point(w: &mut impl Write, r: &Row) -> std::io::Result<()> {
    let p = &r.point;
    let mut buf = [0u8; 31];
    buf[0..4].copy_from_slice(&p.x.to_le_bytes());
    buf[4..8].copy_from_slice(&p.y.to_le_bytes());
    buf[8..12].copy_from_slice(&p.z.to_le_bytes());
    buf[12] = p.intensity;
    buf[13] = p.ring;
    buf[14] = p.return_type;
    buf[15..19].copy_from_slice(&p.azimuth_deg.to_le_bytes());
    let t_us = (p.time_ns % HOUR_NS) as f64 / 1000.0;
    buf[19..27].copy_from_slice(&t_us.to_le_bytes());
    buf[27..31].copy_from_slice(&r.scan.to_le_bytes());
    w.write_all(&buf)
}

#[cfg(test)]
mod format_tests {
    use super::OutputFormat::{self, *};
    use std::path::Path;

    fn of(out: Option<&str>, f: Option<OutputFormat>) -> Result<OutputFormat, String> {
        OutputFormat::resolve(out.map(Path::new), f).map_err(|e| e.to_string())
    }

    #[test]
    fn extension_format_flag_and_stdout() {
        assert_eq!(of(None, None), Ok(Csv));
        assert_eq!(of(Some("-"), None), Ok(Csv));
        assert_eq!(of(Some("-"), Some(Ply)), Ok(Ply));
        assert_eq!(of(Some("a/b.PCD"), None), Ok(Pcd));
        assert_eq!(of(Some("a/b.ply"), Some(Ply)), Ok(Ply));
        assert_eq!(of(Some("/dev/null"), Some(Csv)), Ok(Csv));
        assert_eq!(of(Some("points.txt"), Some(Pcd)), Ok(Pcd));
        let e = of(Some("/dev/null"), None).unwrap_err();
        assert!(e.contains("/dev/null") && e.contains("--format"), "{e}");
        let e = of(Some("x.ply"), Some(Csv)).unwrap_err();
        assert!(e.contains("ply") && e.contains("csv"), "{e}");
    }
}
