//! Process figures for the bench, read from `/proc` (no `unsafe` outside
//! the drivers and the transport, so no `getrusage` call): CPU time of the
//! whole process and per thread, resident memory, and percentiles.

/// A `/proc/self` file that could not be read or understood.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// The file could not be read.
    #[error("reading {path}")]
    Read {
        /// The file.
        path: &'static str,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// The file lacks the field (not Linux, or a kernel of another format).
    #[error("{path}: no {field}")]
    Field {
        /// The file.
        path: &'static str,
        /// The field looked for.
        field: &'static str,
    },
}

fn read(path: &'static str) -> Result<String, ProcError> {
    std::fs::read_to_string(path).map_err(|source| ProcError::Read { path, source })
}

/// Linux exports CPU times in `/proc` in USER_HZ ticks, fixed at 100 on
/// every architecture regardless of the kernel's HZ.
const USER_HZ_NS: u64 = 10_000_000;

/// CPU time of the process (all threads, exited ones included) at a moment.
#[derive(Clone, Copy, Debug)]
pub struct CpuSample {
    /// utime + stime, ns.
    pub cpu_ns: u64,
    /// CLOCK_MONOTONIC, ns.
    pub wall_ns: u64,
}

impl CpuSample {
    /// The process's CPU time now.
    pub fn now() -> Result<CpuSample, ProcError> {
        const STAT: &str = "/proc/self/stat";
        let cpu_ns = stat_cpu_ns(&read(STAT)?).ok_or(ProcError::Field {
            path: STAT,
            field: "utime and stime",
        })?;
        Ok(CpuSample {
            cpu_ns,
            wall_ns: crate::transport::monotonic_now_ns(),
        })
    }
}

/// utime + stime of a `/proc/*/stat` line, ns. The command name (field 2)
/// may hold spaces and parentheses, so fields are counted after its last `)`.
pub fn stat_cpu_ns(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    // After the name: state is field 3, utime 14, stime 15.
    let mut f = rest.split_whitespace().skip(11);
    let utime: u64 = f.next()?.parse().ok()?;
    let stime: u64 = f.next()?.parse().ok()?;
    Some((utime + stime) * USER_HZ_NS)
}

/// The nice value (field 19) of a `/proc/*/stat` line.
pub fn stat_nice(stat: &str) -> Option<i32> {
    let rest = &stat[stat.rfind(')')? + 1..];
    // After the name: state is field 3, nice 19.
    rest.split_whitespace().nth(16)?.parse().ok()
}

/// The command name of a `/proc/*/stat` line.
pub fn stat_name(stat: &str) -> Option<&str> {
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    stat.get(open + 1..close)
}

/// CPU time per live thread, by name.
#[derive(Clone, Debug, Default)]
pub struct ThreadTimes {
    threads: Vec<(String, u64)>,
}

impl ThreadTimes {
    /// The live threads now; a thread that ends while being read is skipped.
    pub fn now() -> ThreadTimes {
        let mut threads = Vec::new();
        if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
            for entry in dir.flatten() {
                let Ok(text) = std::fs::read_to_string(entry.path().join("stat")) else {
                    continue;
                };
                if let (Some(name), Some(ns)) = (stat_name(&text), stat_cpu_ns(&text)) {
                    threads.push((name.to_owned(), ns));
                }
            }
        }
        ThreadTimes { threads }
    }

    /// Times given as `(thread name, CPU ns)`, as [`now`](Self::now) reads
    /// them (for figures computed from a record, and tests).
    pub fn from_threads(threads: Vec<(String, u64)>) -> ThreadTimes {
        ThreadTimes { threads }
    }

    /// CPU time per thread name (threads of one name summed), by name.
    pub fn by_name(&self) -> std::collections::BTreeMap<&str, u64> {
        let mut out = std::collections::BTreeMap::new();
        for (n, ns) in &self.threads {
            *out.entry(n.as_str()).or_insert(0) += ns;
        }
        out
    }

    /// Summed CPU time of the threads whose name is in `names`.
    pub fn cpu_ns_named(&self, names: &[&str]) -> u64 {
        self.threads
            .iter()
            .filter(|(n, _)| names.contains(&n.as_str()))
            .map(|(_, ns)| ns)
            .sum()
    }
}

/// (VmHWM, VmRSS) of this process, MB.
pub fn memory_mb() -> Result<(f64, f64), ProcError> {
    const STATUS: &str = "/proc/self/status";
    let text = read(STATUS)?;
    let kb = |field: &'static str| {
        status_kb(&text, field).ok_or(ProcError::Field {
            path: STATUS,
            field,
        })
    };
    Ok((kb("VmHWM")? as f64 / 1024.0, kb("VmRSS")? as f64 / 1024.0))
}

/// Resets this process's peak resident set (`VmHWM`) to its current size
/// (Linux ≥ 4.0: `5` written to `/proc/self/clear_refs`), so a later
/// [`memory_mb`] measures what came after. False when the kernel refused.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Resident memory of this process and its threads (what a leak across
/// runs grows), from `/proc/self/status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resident {
    /// VmRSS, KiB.
    pub total: u64,
    /// RssAnon (heap, stacks), KiB.
    pub anon: u64,
    /// RssShmem (the iceoryx2 segments touched), KiB.
    pub shmem: u64,
    /// Threads alive.
    pub threads: u64,
}

impl Resident {
    /// This process now.
    pub fn now() -> Result<Resident, ProcError> {
        const STATUS: &str = "/proc/self/status";
        let text = read(STATUS)?;
        let missing = |field| ProcError::Field {
            path: STATUS,
            field,
        };
        Ok(Resident {
            total: status_kb(&text, "VmRSS").ok_or(missing("VmRSS"))?,
            anon: status_kb(&text, "RssAnon").ok_or(missing("RssAnon"))?,
            shmem: status_kb(&text, "RssShmem").ok_or(missing("RssShmem"))?,
            threads: status_value(&text, "Threads").ok_or(missing("Threads"))?,
        })
    }
}

/// A `Key:   123` line of `/proc/*/status` (a count, no unit).
pub fn status_value(status: &str, key: &str) -> Option<u64> {
    status.lines().find_map(|l| {
        let v = l.strip_prefix(key)?.strip_prefix(':')?;
        v.trim().parse().ok()
    })
}

/// A `Key:   123 kB` line of `/proc/*/status`.
pub fn status_kb(status: &str, key: &str) -> Option<u64> {
    status.lines().find_map(|l| {
        let v = l.strip_prefix(key)?.strip_prefix(':')?;
        v.trim().strip_suffix("kB")?.trim().parse().ok()
    })
}

/// Nearest-rank percentile `p` (0–100) of `values` (sorted in place);
/// NaN when empty.
pub fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * values.len() as f64).ceil() as usize;
    values[rank.clamp(1, values.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_fields_after_a_name_with_spaces() {
        let line = "1234 (hv bench) x) S 1 2 3 4 5 6 7 8 9 10 250 50 0 0 20 0";
        assert_eq!(stat_name(line), Some("hv bench) x"));
        assert_eq!(stat_cpu_ns(line), Some(300 * USER_HZ_NS));
        assert_eq!(stat_cpu_ns("garbage"), None);
        assert_eq!(stat_nice(line), Some(0));
        let niced = "7 (hv-odometry) S 1 2 3 4 5 6 7 8 9 10 250 50 0 0 39 19 1";
        assert_eq!(stat_nice(niced), Some(19));
    }

    #[test]
    fn own_process_figures_are_plausible() {
        let a = CpuSample::now().unwrap();
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        let b = CpuSample::now().unwrap();
        assert!(b.cpu_ns >= a.cpu_ns && b.wall_ns > a.wall_ns);
        let (hwm, rss) = memory_mb().unwrap();
        assert!(hwm >= rss && rss > 0.0, "VmHWM {hwm} VmRSS {rss}");
        assert!(!ThreadTimes::now().threads.is_empty());
    }

    #[test]
    fn status_and_percentiles() {
        let s = "Name:\thv\nVmHWM:\t  2048 kB\nVmRSS:\t1024 kB\n";
        assert_eq!(status_kb(s, "VmHWM"), Some(2048));
        assert_eq!(status_kb(s, "VmRSS"), Some(1024));
        assert_eq!(status_kb(s, "VmSwap"), None);
        assert_eq!(status_value("Threads:\t12\n", "Threads"), Some(12));
        let r = Resident::now().unwrap();
        assert!(r.total >= r.anon && r.threads >= 1, "{r:?}");
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(percentile(&mut v, 50.0), 50.0);
        assert_eq!(percentile(&mut v, 99.0), 99.0);
        assert_eq!(percentile(&mut v, 100.0), 100.0);
        assert!(percentile(&mut [], 50.0).is_nan());
    }
}
