//! `hydraview soak`: the demo pipeline (fixture replayed in real time, in
//! a loop) with LiDAR faults injected at random from a seed, for a given
//! duration. Each loop is a fresh pipeline run on a mutated copy of the
//! capture; the command checks that every scan is accounted for in every
//! run, sums the fault counters, and samples this process's RSS so that a
//! leak across runs (threads, shared memory, buffers) shows as growth.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use hydraview::bench::process::Resident;
use hydraview::faults::{self, FaultRng, TimedPacket};
use hydraview::pipeline::{
    self, CameraSource, Counters, LidarCounters, LidarSource, PipelineConfig, ReplayRate,
    ScanLedger,
};
use hydraview::rig::Rig;

/// Arguments of `hydraview soak`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// How long to run, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// The recording to loop (default: `fixtures/demo`).
    #[arg(long)]
    pub fixture: Option<PathBuf>,
    /// Seed of the fault choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Service prefix (default `hydraview-soak-<pid>`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Allowed RSS growth from the end of the warm-up loop to the end, KiB.
    #[arg(long, default_value_t = 16 * 1024)]
    pub rss_bound_kib: u64,
}

/// Totals over every loop.
#[derive(Debug, Default)]
struct Totals {
    loops: u64,
    faults: Vec<(&'static str, u64, u64)>,
    packets: u64,
    scans: u64,
    published: u64,
    flagged: u64,
    dropped: u64,
    unaccounted_loops: u64,
    fresh: u64,
    late: u64,
    missing: u64,
    decode_errors: u64,
    lidar: LidarCounters,
}

impl Totals {
    fn fault(&mut self, name: &'static str, touched: u64) {
        match self.faults.iter_mut().find(|f| f.0 == name) {
            Some(f) => {
                f.1 += 1;
                f.2 += touched;
            }
            None => self.faults.push((name, 1, touched)),
        }
    }

    fn add(&mut self, c: &Counters, l: &LidarCounters) {
        let ledger = ScanLedger::of(c);
        self.loops += 1;
        self.packets += c.packets;
        self.scans += ledger.assembled;
        self.published += ledger.published;
        self.flagged += ledger.flagged;
        self.dropped += ledger.dropped;
        if ledger.unaccounted() != 0 {
            self.unaccounted_loops += 1;
        }
        self.fresh += c.fresh;
        self.late += c.late;
        self.missing += c.missing;
        self.decode_errors += c.decode_errors;
        self.lidar += l;
    }
}

/// One to three faults, at random, applied and counted.
fn random_faults(packets: &mut Vec<TimedPacket>, rng: &mut FaultRng, totals: &mut Totals) {
    for (name, touched) in faults::apply_random(packets, rng) {
        totals.fault(name, touched);
    }
}

/// Runs the soak.
pub fn run(args: Args) -> anyhow::Result<()> {
    let fixture = hydraview::demo_fixture::locate(args.fixture.as_deref())?;
    let rig_path = fixture.join("rig.toml");
    let rig = Rig::load(&rig_path).with_context(|| format!("loading {}", rig_path.display()))?;
    let pcap = fixture.join("lidar.pcap");
    let clean =
        faults::read_data_packets(&pcap).with_context(|| format!("reading {}", pcap.display()))?;
    anyhow::ensure!(!clean.is_empty(), "{}: no data packets", pcap.display());
    let prefix = args
        .prefix
        .unwrap_or_else(|| format!("hydraview-soak-{}", std::process::id()));
    let work = std::env::temp_dir().join(format!("hydraview-soak-{}", std::process::id()));
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let mutated = work.join("lidar.pcap");

    let duration = Duration::from_secs_f64(args.duration.max(0.0));
    let started = Instant::now();
    let mut rng = FaultRng::new(args.seed);
    let mut totals = Totals::default();
    let rss_start = Resident::now()?.total;
    let mut samples: Vec<(f64, Resident)> = vec![(0.0, Resident::now()?)];
    let mut warm: Option<u64> = None;
    let mut next_sample = 60.0_f64.min(args.duration / 2.0);
    println!(
        "soak: {} for {:.0} s, seed {}, RSS at start {rss_start} KiB",
        fixture.display(),
        args.duration,
        args.seed
    );

    while started.elapsed() < duration || totals.loops == 0 {
        let mut packets = clean.clone();
        random_faults(&mut packets, &mut rng, &mut totals);
        faults::write_pcap(&mutated, &packets)
            .with_context(|| format!("writing {}", mutated.display()))?;
        let mut config = PipelineConfig::new(
            rig.clone(),
            LidarSource::Pcap {
                path: mutated.clone(),
                rate: ReplayRate::RealTime,
            },
            CameraSource::Recording {
                dir: fixture.join("cameras"),
                rate: ReplayRate::RealTime,
            },
        );
        config.prefix = prefix.clone();
        let summary = pipeline::run_blocking(config, Arc::new(AtomicBool::new(false)), None)
            .with_context(|| format!("soak loop {}", totals.loops + 1))?;
        totals.add(&summary.counters, &summary.lidar);
        let now = Resident::now()?;
        let t = started.elapsed().as_secs_f64();
        if warm.is_none() {
            // The first loop maps the shared memory and grows the pools;
            // growth is measured from here.
            warm = Some(now.total);
            samples.push((t, now));
        } else if t >= next_sample {
            samples.push((t, now));
            next_sample += 60.0;
        }
    }
    let end = Resident::now()?;
    let rss_end = end.total;
    let elapsed = started.elapsed().as_secs_f64();
    samples.push((elapsed, end));
    let _ = std::fs::remove_dir_all(&work);

    print_report(&totals, &samples, elapsed);
    let warm = warm.unwrap_or(rss_start);
    let growth = rss_end.saturating_sub(warm);
    println!(
        "RSS after warm-up {warm} KiB, at end {rss_end} KiB: growth {growth} KiB (bound {} KiB)",
        args.rss_bound_kib
    );
    anyhow::ensure!(
        totals.unaccounted_loops == 0,
        "{} of {} loops lost scans without counting them",
        totals.unaccounted_loops,
        totals.loops
    );
    anyhow::ensure!(
        growth <= args.rss_bound_kib,
        "RSS grew {growth} KiB, more than the bound of {} KiB",
        args.rss_bound_kib
    );
    println!("soak: OK");
    Ok(())
}

fn print_report(t: &Totals, rss: &[(f64, Resident)], elapsed: f64) {
    println!(
        "soak: {} loops in {elapsed:.0} s; faults injected (kind: loops, packets touched):",
        t.loops
    );
    for (name, loops, touched) in &t.faults {
        println!("  {name:<17} {loops:>5} {touched:>9}");
    }
    println!(
        "packets {}; scans {} = published {} + flagged {} + dropped {}; loops with unaccounted scans {}",
        t.packets, t.scans, t.published, t.flagged, t.dropped, t.unaccounted_loops
    );
    println!(
        "decisions fresh {} late {} missing {}; decode errors {}",
        t.fresh, t.late, t.missing, t.decode_errors
    );
    let l = &t.lidar;
    println!(
        "lidar: malformed {} (unknown product {}), product contradicting the rig's model {}, \
         bad timestamp {}, lost {}, duplicates {}, reordered {}, late {}, assembler resets {}, \
         clock resets {}, incomplete scans {}, kernel drops {}",
        l.malformed,
        l.unknown_product,
        l.product_mismatch,
        l.bad_timestamp,
        l.lost_packets,
        l.duplicates,
        l.reordered,
        l.late,
        l.assembler_resets,
        l.clock_resets,
        l.incomplete_scans,
        l.kernel_drops
    );
    println!("memory (s: RSS, anon, shmem KiB; threads):");
    for (s, r) in rss {
        println!(
            "  {s:>6.0}: {:>8} {:>8} {:>8} {:>4}",
            r.total, r.anon, r.shmem, r.threads
        );
    }
}
