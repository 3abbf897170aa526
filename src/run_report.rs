//! The reports of a replayed run that `hydraview demo` writes into
//! `demo-out/`: the sync decisions as CSV, the sync-gap series for the
//! plot, and the latencies (daemon stages and the subscriber) as text and
//! CSV. Pure: they build the text; the caller writes the files.

use std::fmt::Write as _;

use crate::bench::measure::parse_frame_line;
use crate::pipeline::{Histogram, LatencySummary, PublishedFrame, Summary};
use crate::plot::sync_gaps::Series;
use crate::rig::Rig;

/// Header of [`sync_csv`].
pub const SYNC_CSV_HEADER: &str =
    "scan_seq,camera,name,target_ns,frame_seq,frame_time_ns,recording_frame_ns,gap_ms,threshold_ms,status";

/// One row per scan and camera: target, chosen frame (pipeline clock and,
/// with the replay's `clock` `(origin_ns, start_ns)`, the recording's),
/// gap, threshold and status.
pub fn sync_csv(rig: &Rig, frames: &[PublishedFrame], clock: Option<(u64, u64)>) -> String {
    let mut s = format!("{SYNC_CSV_HEADER}\n");
    for f in frames {
        for d in &f.decisions {
            let name = rig.cameras.get(d.camera).map_or("?", |c| c.name.as_str());
            let (seq, t, rec) = match d.frame {
                Some(fr) => {
                    let rec = clock.map_or(String::new(), |(origin, start)| {
                        (i128::from(fr.time_ns) - i128::from(start) + i128::from(origin))
                            .to_string()
                    });
                    (fr.seq.to_string(), fr.time_ns.to_string(), rec)
                }
                None => (String::new(), String::new(), String::new()),
            };
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{:.3},{:.3},{}",
                f.scan_seq,
                d.camera,
                name,
                d.target_ns,
                seq,
                t,
                rec,
                d.gap_ns as f64 / 1e6,
                d.threshold_ns as f64 / 1e6,
                d.status.name()
            );
        }
    }
    s
}

/// Per camera, its sync gaps over the published frames (ms, frames
/// without a chosen image left out) and its mean threshold: the series of
/// the sync-gap plot.
pub fn gap_series(rig: &Rig, frames: &[PublishedFrame]) -> Vec<Series> {
    rig.cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let ds: Vec<_> = frames
                .iter()
                .enumerate()
                .filter_map(|(i, f)| f.decisions.iter().find(|d| d.camera == c).map(|d| (i, d)))
                .collect();
            let thr = ds.iter().map(|(_, d)| d.threshold_ns as f64).sum::<f64>()
                / ds.len().max(1) as f64
                / 1e6;
            Series {
                name: cam.name.clone(),
                points: ds
                    .iter()
                    .filter(|(_, d)| d.frame.is_some())
                    .map(|(i, d)| (*i as f64, d.gap_ns as f64 / 1e6))
                    .collect(),
                threshold_ms: thr,
            }
        })
        .collect()
}

/// The subscriber's end-to-end latency over its `hydraview view` lines.
pub fn subscriber_latency(lines: &[String]) -> LatencySummary {
    let mut h = Histogram::default();
    for (_, ms) in lines.iter().filter_map(|l| parse_frame_line(l)) {
        h.record((ms * 1e6) as u64);
    }
    h.summary()
}

/// The latencies and counters as text (`latency.txt`, and the demo's
/// output).
pub fn latency_text(summary: &Summary, subscriber: &LatencySummary) -> String {
    let mut s = String::from("latency (daemon stages, from the scan's last point):\n");
    for (stage, l) in &summary.stages {
        let _ = writeln!(s, "  {:<16} {l}", stage.name());
    }
    let _ = writeln!(s, "  {:<16} {subscriber}", "subscriber");
    let c = summary.counters;
    let _ = writeln!(
        s,
        "counters: packets {} scans {} published {} fresh {} late {} missing {} dropped (scans {}, jobs {}, frames {}) decode errors {}",
        c.packets, c.scans, c.published, c.fresh, c.late, c.missing, c.scans_dropped,
        c.jobs_dropped, c.frames_dropped, c.decode_errors
    );
    let _ = writeln!(
        s,
        "shared memory of the publishers: {:.1} MB",
        summary.shared_memory_bytes as f64 / 1e6
    );
    s
}

/// The latencies as CSV (`latency.csv`): one row per daemon stage, then
/// the subscriber.
pub fn latency_csv(summary: &Summary, subscriber: &LatencySummary) -> String {
    let mut s = String::from("stage,count,p50_ms,p99_ms,max_ms\n");
    let rows = summary
        .stages
        .iter()
        .map(|(st, l)| (st.name(), l))
        .chain(std::iter::once(("subscriber", subscriber)));
    for (name, l) in rows {
        let _ = writeln!(
            s,
            "{name},{},{:.3},{:.3},{:.3}",
            l.count,
            l.p50_ns as f64 / 1e6,
            l.p99_ns as f64 / 1e6,
            l.max_ns as f64 / 1e6
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sync::{FrameStamp, SyncDecision, SyncStatus};

    fn rig() -> Rig {
        Rig::from_toml_str(include_str!("../config/rig.toml")).unwrap()
    }

    #[test]
    fn sync_rows_name_the_camera_and_the_recording_time() {
        let frame = PublishedFrame {
            scan_seq: 7,
            scan_start_ns: 0,
            scan_end_ns: 0,
            decided_ns: 0,
            decisions: vec![
                SyncDecision {
                    camera: 0,
                    status: SyncStatus::Fresh,
                    frame: Some(FrameStamp {
                        seq: 3,
                        time_ns: 1_500,
                    }),
                    target_ns: 1_000,
                    gap_ns: 500,
                    threshold_ns: 2_000_000,
                },
                SyncDecision {
                    camera: 1,
                    status: SyncStatus::Missing,
                    frame: None,
                    target_ns: 1_100,
                    gap_ns: 0,
                    threshold_ns: 2_000_000,
                },
            ],
            published_ns: 0,
            subscribers: 1,
            cloud_points: 0,
        };
        let rig = rig();
        let csv = sync_csv(&rig, std::slice::from_ref(&frame), Some((10_000, 1_000)));
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows[0], SYNC_CSV_HEADER);
        let name0 = &rig.cameras[0].name;
        assert_eq!(
            rows[1],
            format!("7,0,{name0},1000,3,1500,10500,0.001,2.000,fresh")
        );
        assert!(rows[2].ends_with(",,,,0.000,2.000,missing"), "{}", rows[2]);
        let series = gap_series(&rig, &[frame]);
        assert_eq!(series.len(), rig.cameras.len());
        assert_eq!(series[0].points, [(0.0, 0.0005)]);
        assert!(series[1].points.is_empty());
    }

    #[test]
    fn the_subscriber_row_comes_from_the_view_lines() {
        let lines = [
            "seq=1 scan=4 latency_ms=2.000".to_owned(),
            "subscribed".to_owned(),
        ];
        let sub = subscriber_latency(&lines);
        assert_eq!(sub.count, 1);
        let csv = latency_csv(&Summary::default(), &sub);
        let last = csv.lines().last().unwrap();
        assert!(last.starts_with("subscriber,1,2.0"), "{last}");
        assert!(latency_text(&Summary::default(), &sub).contains("subscriber"));
    }
}
