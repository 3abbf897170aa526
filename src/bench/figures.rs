//! What one bench run measured, and its markdown table with the targets
//! beside each figure (the targets of issue 13 item 9, defined once here).

use super::process::percentile;

/// Scan end → subscriber p99 target, ms.
pub const TARGET_SCAN_TO_SUBSCRIBER_P99_MS: f64 = 6.0;
/// Sector swept → view at the subscriber p99 target, ms.
pub const TARGET_VIEW_P99_MS: f64 = 4.0;
/// Resident memory target, MB.
pub const TARGET_VM_HWM_MB: f64 = 150.0;

/// CPU target without the replay sender, % of one core, for this image
/// size: 8 % up to 320×240, 12 % above (the 640×480 case).
pub fn target_cpu_pct((width, height): (u32, u32)) -> f64 {
    if u64::from(width) * u64::from(height) <= 320 * 240 {
        8.0
    } else {
        12.0
    }
}

/// What one bench run measured.
#[derive(Debug, Clone)]
pub struct Figures {
    /// What was run: image size, cameras, source, settings.
    pub label: String,
    /// Image size of the cameras, `(width, height)` (the CPU target
    /// depends on it).
    pub image_size: (u32, u32),
    /// Scans whose fused frame the subscriber received in the window.
    pub scans_measured: usize,
    /// Scan end → subscriber receipt, p50, ms.
    pub subscriber_p50_ms: f64,
    /// … p99, ms.
    pub subscriber_p99_ms: f64,
    /// … max, ms.
    pub subscriber_max_ms: f64,
    /// Views received in the window.
    pub views_measured: usize,
    /// Sector swept → view at the subscriber, p50, ms.
    pub view_p50_ms: f64,
    /// … p99, ms.
    pub view_p99_ms: f64,
    /// … max, ms.
    pub view_max_ms: f64,
    /// View sample sent → received at the subscriber, p50/p99 ms.
    pub view_transport_p50_ms: f64,
    /// … p99, ms.
    pub view_transport_p99_ms: f64,
    /// Views the daemon published over the whole run.
    pub views_published: u64,
    /// Scan end → published (daemon side), p50, ms.
    pub publish_p50_ms: f64,
    /// … p99, ms.
    pub publish_p99_ms: f64,
    /// Scan end → every camera decided (waiting for frames), p50/p99 ms.
    pub wait_p50_ms: f64,
    /// … p99, ms.
    pub wait_p99_ms: f64,
    /// Every camera decided → subscriber receipt (the daemon's own part:
    /// decode, fusion, send, wake-up), p50/p99/max ms.
    pub own_p50_ms: f64,
    /// … p99, ms.
    pub own_p99_ms: f64,
    /// … max, ms.
    pub own_max_ms: f64,
    /// The pipeline's per-stage histograms over the whole run.
    pub stages: Vec<(crate::pipeline::Stage, crate::pipeline::LatencySummary)>,
    /// CPU per thread name over the window, % of one core, largest first
    /// (threads that ended inside the window are missing).
    pub cpu_threads: Vec<(String, f64)>,
    /// CPU of the whole process over the window, % of one core.
    pub cpu_pct: f64,
    /// … of which the pcap replay sender (the stand-in for the sensor).
    pub cpu_sources_pct: f64,
    /// CPU of the recording's own threads (`mcap-record` writer,
    /// `hv-record` raw inputs); the encoding on the fuse thread is in the
    /// whole-process figure only.
    pub cpu_recorder_pct: f64,
    /// The MCAP file's size at the end over the whole run, MB/s (0 without
    /// `--mcap`).
    pub mcap_mb_s: f64,
    /// Length of the measured window, s.
    pub window_s: f64,
    /// Peak resident memory, MB.
    pub vm_hwm_mb: f64,
    /// Resident memory at the end, MB.
    pub vm_rss_mb: f64,
    /// VmHWM was reset after the set-up, before the pipeline started.
    pub hwm_reset: bool,
    /// Shared memory of the publishers, MB.
    pub shm_mb: f64,
    /// Fused frames published over the whole run.
    pub published: u64,
    /// Lines the fused-frame subscriber printed.
    pub received: usize,
    /// Scans the pipeline dropped.
    pub scans_dropped: u64,
    /// Fusion jobs the pipeline dropped.
    pub jobs_dropped: u64,
    /// Fused-frame images taken from the views' decodes.
    pub decodes_shared: u64,
    /// Views whose image was copied from the fused frame's decode.
    pub view_decodes_shared: u64,
    /// Sync gaps of the measured views.
    pub view_gaps: Gaps,
    /// Sync gaps of the fused frames' cameras.
    pub fused_gaps: Gaps,
}

impl Figures {
    /// The figures as a markdown table with the targets beside them.
    pub fn to_markdown(&self) -> String {
        table(self)
    }
}

fn table(f: &Figures) -> String {
    let row =
        |name: &str, value: String, target: &str| format!("| {name} | {value} | {target} |\n");
    let mut s = format!(
        "### {}\n\n| figure | measured | target |\n| --- | --- | --- |\n",
        f.label
    );
    s += &row(
        "scan end → subscriber (other process), p50 / p99 / max",
        format!(
            "{:.2} / {:.2} / {:.2} ms over {} scans",
            f.subscriber_p50_ms, f.subscriber_p99_ms, f.subscriber_max_ms, f.scans_measured
        ),
        &format!("p99 ≤ {TARGET_SCAN_TO_SUBSCRIBER_P99_MS} ms (paper: 40 ms per cycle)"),
    );
    s += &row(
        "… of which scan end → last camera decided (waiting for frames to arrive), p50 / p99",
        format!("{:.2} / {:.2} ms", f.wait_p50_ms, f.wait_p99_ms),
        "",
    );
    s += &row(
        "… and last camera decided → subscriber (decode, fusion, send: the daemon's own), p50 / p99 / max",
        format!(
            "{:.2} / {:.2} / {:.2} ms",
            f.own_p50_ms, f.own_p99_ms, f.own_max_ms
        ),
        "",
    );
    s += &row(
        "sector swept → camera view at a subscriber (other process), p50 / p99 / max",
        if f.views_measured == 0 {
            format!("none received ({} published)", f.views_published)
        } else {
            format!(
                "{:.2} / {:.2} / {:.2} ms over {} views ({} published)",
                f.view_p50_ms, f.view_p99_ms, f.view_max_ms, f.views_measured, f.views_published
            )
        },
        &format!("p99 ≤ {TARGET_VIEW_P99_MS} ms"),
    );
    let stage = |want: crate::pipeline::Stage| {
        f.stages
            .iter()
            .find(|(s, _)| *s == want)
            .map_or("n/a".to_string(), |(_, l)| {
                format!(
                    "{:.2} / {:.2} ms",
                    l.p50_ns as f64 / 1e6,
                    l.p99_ns as f64 / 1e6
                )
            })
    };
    s += &row(
        "… of which sector swept → view decided (waiting for the frame; whole run), p50 / p99",
        stage(crate::pipeline::Stage::ViewWait),
        "",
    );
    s += &row(
        "… view decided → sent (decode, fusion, send: the daemon's own; whole run), p50 / p99",
        stage(crate::pipeline::Stage::ViewPublish),
        "",
    );
    s += &row(
        "… view sent → received by the subscriber, p50 / p99",
        format!(
            "{:.3} / {:.3} ms",
            f.view_transport_p50_ms, f.view_transport_p99_ms
        ),
        "",
    );
    s += &row(
        "sync gap |chosen frame − target| of the views, p50 / p99 (late)",
        f.view_gaps.cell(),
        "",
    );
    s += &row(
        "sync gap of the fused frames' cameras, p50 / p99 (late)",
        f.fused_gaps.cell(),
        "",
    );
    s += &row(
        "scan end → published (daemon side), p50 / p99",
        format!("{:.2} / {:.2} ms", f.publish_p50_ms, f.publish_p99_ms),
        "",
    );
    s += &row(
        "CPU, whole process, % of one core",
        format!(
            "{:.1} % over {:.1} s (of which {:.1} % the pcap replay sender)",
            f.cpu_pct, f.window_s, f.cpu_sources_pct
        ),
        "",
    );
    if !f.cpu_threads.is_empty() {
        let parts: Vec<String> = f
            .cpu_threads
            .iter()
            .filter(|(_, pct)| *pct >= 0.05)
            .map(|(name, pct)| format!("{name} {pct:.1}"))
            .collect();
        s += &row("… per thread, %", parts.join(", "), "");
    }
    s += &row(
        "CPU without the pcap replay sender",
        format!("{:.1} %", f.cpu_pct - f.cpu_sources_pct),
        &format!(
            "≤ {} % at {}×{}",
            target_cpu_pct(f.image_size),
            f.image_size.0,
            f.image_size.1
        ),
    );
    if f.mcap_mb_s > 0.0 {
        s += &row(
            "CPU of the recorder threads (mcap-record, hv-record) / MCAP written",
            format!("{:.1} % / {:.1} MB/s", f.cpu_recorder_pct, f.mcap_mb_s),
            "",
        );
    }
    s += &row(
        if f.hwm_reset {
            "resident memory VmHWM (since the pipeline started) / VmRSS"
        } else {
            "resident memory VmHWM (set-up included: clear_refs refused) / VmRSS"
        },
        format!("{:.1} / {:.1} MB", f.vm_hwm_mb, f.vm_rss_mb),
        &format!("≤ {TARGET_VM_HWM_MB} MB"),
    );
    s += &row(
        "publishers' shared memory",
        format!("{:.1} MB", f.shm_mb),
        "bounded",
    );
    for (stage, l) in &f.stages {
        s += &row(
            &format!(
                "daemon stage `{}`, p50 / p99 / max (whole run)",
                stage.name()
            ),
            format!(
                "{:.2} / {:.2} / {:.2} ms (n = {})",
                l.p50_ns as f64 / 1e6,
                l.p99_ns as f64 / 1e6,
                l.max_ns as f64 / 1e6,
                l.count
            ),
            "",
        );
    }
    s += &row(
        "published / received / scans dropped / jobs dropped",
        format!(
            "{} / {} / {} / {}",
            f.published, f.received, f.scans_dropped, f.jobs_dropped
        ),
        "",
    );
    s += &row(
        "fused-frame images decoded once, for their view (of six per frame)",
        per_frame(f.decodes_shared, f.published),
        "",
    );
    s += &row(
        "views whose image was copied from the fused frame's decode (sector after the cut)",
        per_frame(f.view_decodes_shared, f.published),
        "",
    );
    s
}

/// |chosen frame − target| over some decisions: p50/p99 ms, and how many
/// of them were `late`.
#[derive(Debug, Clone, Copy)]
pub struct Gaps {
    /// p50, ms.
    pub p50_ms: f64,
    /// p99, ms.
    pub p99_ms: f64,
    /// Decisions judged late.
    pub late: usize,
    /// Decisions counted.
    pub of: usize,
}
impl Gaps {
    /// Percentiles of `gaps_ms` (sorted in place).
    pub fn of(gaps_ms: &mut [f64], late: usize, of: usize) -> Gaps {
        Gaps {
            p50_ms: percentile(gaps_ms, 50.0),
            p99_ms: percentile(gaps_ms, 99.0),
            late,
            of,
        }
    }

    fn cell(&self) -> String {
        format!(
            "{:.2} / {:.2} ms ({} of {} late)",
            self.p50_ms, self.p99_ms, self.late, self.of
        )
    }
}

/// `n` and its rate per published frame.
fn per_frame(n: u64, published: u64) -> String {
    format!("{n} ({:.2} per frame)", n as f64 / published.max(1) as f64)
}
