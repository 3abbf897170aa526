//! From what a bench run saw to its [`Figures`]: the pipeline's published
//! frames (fed one by one, with a process sample taken at the moments
//! the window needs), then the subscribers' output lines and the
//! pipeline's summary at the end. Reads no clock and no file itself: the
//! caller takes the samples ([`ProcessSample::now`]) and collects the
//! lines.

use std::collections::HashMap;

use crate::pipeline::{PublishedFrame, Summary};
use crate::sync::SyncStatus;

use super::figures::{Figures, Gaps};
use super::process::{percentile, CpuSample, ProcError, ThreadTimes};

/// Thread names of the replay's pcap sender (the stand-in for the sensor).
pub const SOURCE_THREADS: [&str; 1] = ["hv-pcap-replay"];
/// Thread names of the recorder (`mcap-record` writer, `hv-record` raw
/// inputs); the encoding on the fuse thread is in the process figure only.
pub const RECORDER_THREADS: [&str; 2] = ["mcap-record", "hv-record"];

/// CPU of the process and of its threads at one moment.
#[derive(Clone, Debug)]
pub struct ProcessSample {
    /// The whole process.
    pub cpu: CpuSample,
    /// Per thread.
    pub threads: ThreadTimes,
}

impl ProcessSample {
    /// This process now.
    pub fn now() -> Result<ProcessSample, ProcError> {
        Ok(ProcessSample {
            cpu: CpuSample::now()?,
            threads: ThreadTimes::now(),
        })
    }
}

/// Why a run gave no figures.
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// The run ended before the warm-up did.
    #[error("only {published} frames published: fewer than the warm-up of {warmup}")]
    ShortRun {
        /// Frames published.
        published: usize,
        /// The warm-up asked for.
        warmup: usize,
    },
    /// The subscriber received fewer measured frames than asked for.
    #[error(
        "the subscriber received {received} measured frames, fewer than the {wanted} scans asked for ({published} published)"
    )]
    TooFewReceived {
        /// Measured frames received.
        received: usize,
        /// Scans asked for.
        wanted: usize,
        /// Frames published.
        published: usize,
    },
    /// A process sample could not be taken.
    #[error("sampling the process")]
    Process(#[from] ProcError),
}

/// What the run produced besides the published frames.
#[derive(Debug)]
pub struct RunOutput<'a> {
    /// The pipeline's summary.
    pub summary: &'a Summary,
    /// Lines of the fused-frame subscriber (`hydraview view`).
    pub frame_lines: &'a [String],
    /// Lines of the view subscriber (empty without views).
    pub view_lines: &'a [String],
    /// (VmHWM, VmRSS) at the end, MB.
    pub memory_mb: (f64, f64),
    /// VmHWM was reset before the pipeline started.
    pub hwm_reset: bool,
    /// Size of the MCAP file at the end, if one was recorded.
    pub mcap_bytes: Option<u64>,
}

/// How often the window's end is sampled: reading `/proc/self/task/*`
/// for every published frame was ~0.5 % of a core in the bench's own
/// thread, counted as the daemon's CPU. The window then ends at most this
/// long before the last frame (CPU and wall time are read together, so
/// the figure is not biased, only its window a little shorter).
pub const SAMPLE_EVERY_NS: u64 = 1_000_000_000;

/// The accumulator of one run.
#[derive(Debug)]
pub struct Measurement {
    label: String,
    image_size: (u32, u32),
    warmup: usize,
    scans: usize,
    published: usize,
    window: Option<ProcessSample>,
    last: Option<ProcessSample>,
    /// `published_ns` of the frame the last sample was taken at.
    last_sampled_ns: u64,
    first_measured_seq: Option<u64>,
    publish_ms: Vec<f64>,
    /// Scan seq → ns from scan end to every camera decided.
    waited_ns: HashMap<u64, u64>,
    fused_gap_ms: Vec<f64>,
    fused_late: usize,
}

impl Measurement {
    /// A run named `label` at `image_size`, measuring `scans` scans after
    /// `warmup` published frames.
    pub fn new(label: String, image_size: (u32, u32), warmup: usize, scans: usize) -> Self {
        Measurement {
            label,
            image_size,
            warmup,
            scans,
            published: 0,
            window: None,
            last: None,
            last_sampled_ns: 0,
            first_measured_seq: None,
            publish_ms: Vec::new(),
            waited_ns: HashMap::new(),
            fused_gap_ms: Vec::new(),
            fused_late: 0,
        }
    }

    /// Whether `f`, the next published frame, needs a process sample: it
    /// opens the window, or is the first inside it, or [`SAMPLE_EVERY_NS`]
    /// has passed since the last sample.
    pub fn wants_sample(&self, f: &PublishedFrame) -> bool {
        let n = self.published + 1;
        n == self.warmup
            || n == self.warmup + 1
            || (n > self.warmup
                && f.published_ns.saturating_sub(self.last_sampled_ns) >= SAMPLE_EVERY_NS)
    }

    /// A frame was published; `sample` is this process now, when
    /// [`wants_sample`](Self::wants_sample) said so.
    pub fn on_published(&mut self, f: &PublishedFrame, sample: Option<ProcessSample>) {
        self.published += 1;
        if sample.is_some() {
            self.last_sampled_ns = f.published_ns;
        }
        if self.published == self.warmup {
            self.window = sample;
            self.first_measured_seq = Some(f.scan_seq + 1);
            return;
        }
        if self.published > self.warmup {
            self.publish_ms
                .push(f.published_ns.saturating_sub(f.scan_end_ns) as f64 / 1e6);
            self.waited_ns
                .insert(f.scan_seq, f.decided_ns.saturating_sub(f.scan_end_ns));
            for d in &f.decisions {
                if d.frame.is_some() {
                    self.fused_gap_ms.push(d.gap_ns.unsigned_abs() as f64 / 1e6);
                }
                self.fused_late += usize::from(d.status == SyncStatus::Late);
            }
            if sample.is_some() {
                self.last = sample;
            }
        }
    }

    /// The figures of the run.
    pub fn finish(self, out: RunOutput<'_>) -> Result<Figures, MeasureError> {
        let (Some(w0), Some(w1)) = (&self.window, &self.last) else {
            return Err(MeasureError::ShortRun {
                published: self.published,
                warmup: self.warmup,
            });
        };
        let first = self.first_measured_seq.unwrap_or(0);
        let received: Vec<(u64, f64)> = out
            .frame_lines
            .iter()
            .filter_map(|l| parse_frame_line(l))
            .filter(|(scan, _)| *scan >= first)
            .collect();
        if received.len() < self.scans {
            return Err(MeasureError::TooFewReceived {
                received: received.len(),
                wanted: self.scans,
                published: self.published,
            });
        }
        let mut sub_ms: Vec<f64> = received.iter().map(|(_, ms)| *ms).collect();
        let (mut wait_ms, mut own_ms) = (Vec::new(), Vec::new());
        for (scan, ms) in &received {
            if let Some(w) = self.waited_ns.get(scan) {
                let w = *w as f64 / 1e6;
                wait_ms.push(w);
                own_ms.push(ms - w);
            }
        }
        let wall = w1.cpu.wall_ns.saturating_sub(w0.cpu.wall_ns).max(1) as f64;
        let threads_pct = |names: &[&str]| {
            let ns = w1
                .threads
                .cpu_ns_named(names)
                .saturating_sub(w0.threads.cpu_ns_named(names));
            100.0 * ns as f64 / wall
        };
        let before = w0.threads.by_name();
        let mut cpu_threads: Vec<(String, f64)> = w1
            .threads
            .by_name()
            .into_iter()
            .map(|(name, ns)| {
                let spent = ns.saturating_sub(before.get(name).copied().unwrap_or(0));
                (name.to_owned(), 100.0 * spent as f64 / wall)
            })
            .collect();
        cpu_threads.sort_by(|a, b| b.1.total_cmp(&a.1));
        let summary = out.summary;
        let mcap_mb_s = out.mcap_bytes.map_or(0.0, |bytes| {
            bytes as f64 / 1e6 / (summary.elapsed_ns.max(1) as f64 / 1e9)
        });
        // (line, latency ms) of the views swept inside the measured window.
        let measured_views: Vec<(&String, f64)> = out
            .view_lines
            .iter()
            .filter_map(|l| {
                let (swept, ms) = parse_view_line(l)?;
                (swept >= w0.cpu.wall_ns).then_some((l, ms))
            })
            .collect();
        let mut view_gap_ms: Vec<f64> = measured_views
            .iter()
            .filter(|(l, _)| !l.contains(" status=missing "))
            .filter_map(|(l, _)| view_field(l, "gap_ns="))
            .map(|g: i64| g.unsigned_abs() as f64 / 1e6)
            .collect();
        let views_late = measured_views
            .iter()
            .filter(|(l, _)| l.contains(" status=late "))
            .count();
        let mut view_ms: Vec<f64> = measured_views.iter().map(|(_, ms)| *ms).collect();
        let mut view_transport_ms: Vec<f64> = measured_views
            .iter()
            .filter_map(|(l, _)| parse_view_transport_ms(l))
            .collect();
        let mut publish_ms = self.publish_ms;
        let mut fused_gap_ms = self.fused_gap_ms;
        let fused_cameras = fused_gap_ms.len();
        Ok(Figures {
            label: self.label,
            image_size: self.image_size,
            scans_measured: sub_ms.len(),
            subscriber_p50_ms: percentile(&mut sub_ms, 50.0),
            subscriber_p99_ms: percentile(&mut sub_ms, 99.0),
            subscriber_max_ms: percentile(&mut sub_ms, 100.0),
            views_measured: view_ms.len(),
            view_p50_ms: percentile(&mut view_ms, 50.0),
            view_p99_ms: percentile(&mut view_ms, 99.0),
            view_max_ms: percentile(&mut view_ms, 100.0),
            view_transport_p50_ms: percentile(&mut view_transport_ms, 50.0),
            view_transport_p99_ms: percentile(&mut view_transport_ms, 99.0),
            views_published: summary.counters.views_published,
            publish_p50_ms: percentile(&mut publish_ms, 50.0),
            publish_p99_ms: percentile(&mut publish_ms, 99.0),
            wait_p50_ms: percentile(&mut wait_ms, 50.0),
            wait_p99_ms: percentile(&mut wait_ms, 99.0),
            own_p50_ms: percentile(&mut own_ms, 50.0),
            own_p99_ms: percentile(&mut own_ms, 99.0),
            own_max_ms: percentile(&mut own_ms, 100.0),
            stages: summary.stages.clone(),
            cpu_threads,
            cpu_pct: 100.0 * w1.cpu.cpu_ns.saturating_sub(w0.cpu.cpu_ns) as f64 / wall,
            cpu_sources_pct: threads_pct(&SOURCE_THREADS),
            cpu_recorder_pct: threads_pct(&RECORDER_THREADS),
            mcap_mb_s,
            window_s: wall / 1e9,
            vm_hwm_mb: out.memory_mb.0,
            vm_rss_mb: out.memory_mb.1,
            hwm_reset: out.hwm_reset,
            shm_mb: summary.shared_memory_bytes as f64 / 1e6,
            published: summary.counters.published,
            received: out.frame_lines.len(),
            scans_dropped: summary.counters.scans_dropped,
            jobs_dropped: summary.counters.jobs_dropped,
            decodes_shared: summary.counters.decodes_shared,
            view_decodes_shared: summary.counters.view_decodes_shared,
            view_gaps: Gaps::of(&mut view_gap_ms, views_late, view_ms.len()),
            fused_gaps: Gaps::of(&mut fused_gap_ms, self.fused_late, fused_cameras),
        })
    }
}

/// `(scan, latency_ms)` of a fused-frame subscriber (`hydraview view`) line.
pub fn parse_frame_line(line: &str) -> Option<(u64, f64)> {
    let field = |k: &str| line.split_whitespace().find_map(|w| w.strip_prefix(k));
    Some((
        field("scan=")?.parse().ok()?,
        field("latency_ms=")?.parse().ok()?,
    ))
}

/// `(swept_ns, latency_ms)` of a view subscriber line.
pub fn parse_view_line(line: &str) -> Option<(u64, f64)> {
    if !line.starts_with("view ") {
        return None;
    }
    Some((
        view_field(line, "swept_ns=")?,
        view_field(line, "latency_ms=")?,
    ))
}

/// Sent → received of a view subscriber line, ms.
pub fn parse_view_transport_ms(line: &str) -> Option<f64> {
    let sent: u64 = view_field(line, "publish_ns=")?;
    let received: u64 = view_field(line, "received_ns=")?;
    Some(received.checked_sub(sent)? as f64 / 1e6)
}

/// The value after `key` (`"gap_ns="`) in a subscriber line.
fn view_field<T: std::str::FromStr>(line: &str, key: &str) -> Option<T> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key))?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subscriber_lines_parse() {
        let l = "seq=12 scan=340 latency_ms=3.210 transport_ms=0.081 cams=F:+1.20,L:-17.00,M";
        assert_eq!(parse_frame_line(l), Some((340, 3.21)));
        assert_eq!(parse_frame_line("seq=1 latency_ms=x"), None);
        let v = "view cam=0 scan=41 seq=3 status=fresh frame_ns=5 swept_ns=77 received_ns=99 latency_ms=0.812 rgb=00ff depth_px=12";
        assert_eq!(parse_view_line(v), Some((77, 0.812)));
        assert_eq!(parse_view_line("subscribed"), None);
        let t = "view cam=0 scan=41 seq=3 status=fresh frame_ns=5 swept_ns=77 publish_ns=90 received_ns=99 latency_ms=0.000";
        assert_eq!(parse_view_transport_ms(t), Some(9e-6));
        assert_eq!(parse_view_transport_ms(v), None);
    }

    fn frame(seq: u64, end: u64, decided: u64, published: u64) -> PublishedFrame {
        PublishedFrame {
            scan_seq: seq,
            scan_start_ns: end.saturating_sub(100_000_000),
            scan_end_ns: end,
            decided_ns: decided,
            decisions: Vec::new(),
            published_ns: published,
            subscribers: 1,
            cloud_points: 0,
        }
    }

    fn sample(cpu_ns: u64, wall_ns: u64) -> ProcessSample {
        // Two threads of one name share the CPU 1:1, a third takes as much.
        let threads = ["hv-a", "hv-a", "hv-b"]
            .iter()
            .zip([cpu_ns / 4, cpu_ns / 4, cpu_ns / 2])
            .map(|(n, ns)| (n.to_string(), ns))
            .collect();
        ProcessSample {
            cpu: CpuSample { cpu_ns, wall_ns },
            threads: ThreadTimes::from_threads(threads),
        }
    }

    #[test]
    fn the_window_opens_at_the_warmup_and_counts_only_after_it() {
        let mut m = Measurement::new("t".into(), (320, 240), 2, 2);
        let mut wants = Vec::new();
        // Frames 0.6 s apart: sampled at the warm-up, the next frame, then
        // once a second.
        for i in 0..6u64 {
            let t = i * 600_000_000;
            let f = frame(i, t, t + 1_000_000, t + 3_000_000);
            let want = m.wants_sample(&f);
            wants.push(want);
            m.on_published(&f, want.then(|| sample(i * 60_000_000, t)));
        }
        assert_eq!(wants, [false, true, true, false, true, false]);
        let summary = Summary::default();
        // Frame 1 opened the window: scans 2 to 5 are measured.
        let lines: Vec<String> = (0..6)
            .map(|s| format!("seq={s} scan={s} latency_ms={}", 4.0 + s as f64))
            .collect();
        let out = RunOutput {
            summary: &summary,
            frame_lines: &lines,
            view_lines: &[],
            memory_mb: (40.0, 30.0),
            hwm_reset: true,
            mcap_bytes: None,
        };
        let f = m.finish(out).unwrap();
        assert_eq!(f.scans_measured, 4);
        assert_eq!((f.subscriber_p50_ms, f.subscriber_p99_ms), (7.0, 9.0));
        // The window: frame 1 to frame 4, 180 ms of CPU over 1.8 s.
        assert!((f.cpu_pct - 10.0).abs() < 1e-9, "{}", f.cpu_pct);
        assert!((f.window_s - 1.8).abs() < 1e-9, "{}", f.window_s);
        let names: Vec<&str> = f.cpu_threads.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["hv-a", "hv-b"]);
        assert!(f
            .cpu_threads
            .iter()
            .all(|(_, pct)| (pct - 5.0).abs() < 1e-9));
        assert_eq!((f.wait_p50_ms, f.own_p50_ms), (1.0, 6.0));
        assert_eq!(f.publish_p99_ms, 3.0);
    }

    #[test]
    fn a_short_run_and_a_deaf_subscriber_are_errors() {
        let summary = Summary::default();
        let out = |lines: &'static [String]| RunOutput {
            summary: &summary,
            frame_lines: lines,
            view_lines: &[],
            memory_mb: (0.0, 0.0),
            hwm_reset: false,
            mcap_bytes: None,
        };
        let m = Measurement::new("t".into(), (320, 240), 5, 1);
        assert!(matches!(
            m.finish(out(&[])),
            Err(MeasureError::ShortRun {
                published: 0,
                warmup: 5
            })
        ));
        let mut m = Measurement::new("t".into(), (320, 240), 1, 1);
        m.on_published(&frame(0, 0, 0, 0), Some(sample(0, 0)));
        m.on_published(&frame(1, 0, 0, 0), Some(sample(0, 1)));
        assert!(!m.wants_sample(&frame(2, 0, 0, 1)));
        assert!(matches!(
            m.finish(out(&[])),
            Err(MeasureError::TooFewReceived {
                received: 0,
                wanted: 1,
                ..
            })
        ));
    }
}
