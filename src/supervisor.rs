//! What the daemon tells systemd and the log, decided from the
//! pipeline's events and the time, without touching a socket or a clock
//! (sans-IO: the shell of `hydraview run` feeds it and carries out its
//! [`Action`]s).
//!
//! - READY=1 once every sensor streams, or after the ready timeout with a
//!   STATUS naming the sensors that are missing (degraded start: a vehicle
//!   with one dead camera should still publish the other five).
//! - WATCHDOG=1 only on a pipeline heartbeat whose scan count moved within
//!   the stall timeout. A hung pipeline sends no heartbeat, a dead LiDAR
//!   path sends heartbeats without new scans: both stop the pings, and
//!   systemd's `WatchdogSec=` restarts the daemon.
//! - STATUS with rates and latency on every heartbeat.
//! - A periodic summary of latency histograms and sync counters.

use std::fmt::Write as _;
use std::time::Duration;

use crate::notify::NotifyState;
use crate::pipeline::{Histogram, LatencySummary, OutputStatus, PipelineEvent, Rates};
use crate::sync::SyncStatus;

/// Something the shell must do.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Send these assignments to the notify socket.
    Notify(Vec<NotifyState>),
    /// Log a warning.
    Warn(String),
    /// Log the periodic summary.
    Summary(PeriodSummary),
}

/// The periodic summary: what happened since the previous one.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriodSummary {
    /// Length of the period.
    pub period: Duration,
    /// Fused frames published in the period.
    pub published: u64,
    /// Scan end → publish, over the period.
    pub end_to_end: LatencySummary,
    /// Per camera: name, fresh/late/missing decisions, |sync gap|.
    pub cameras: Vec<CameraSummary>,
    /// Rates of the last heartbeat.
    pub rates: Rates,
}

/// One camera's line of a [`PeriodSummary`].
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSummary {
    /// The rig's name for it.
    pub name: String,
    /// Decisions with a frame within the threshold.
    pub fresh: u64,
    /// Decisions whose nearest frame was outside the threshold.
    pub late: u64,
    /// Decisions without a frame.
    pub missing: u64,
    /// |chosen frame time − target| of fresh and late decisions.
    pub gap: LatencySummary,
}

impl std::fmt::Display for PeriodSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "last {:.0}s: {} frames published ({:.1} Hz), lidar {:.0} packets/s, scan end→publish {}",
            self.period.as_secs_f64(),
            self.published,
            self.rates.published_hz,
            self.rates.packets_hz,
            self.end_to_end
        )?;
        for (i, c) in self.cameras.iter().enumerate() {
            let hz = self.rates.cameras_hz.get(i).copied().unwrap_or(0.0);
            write!(
                f,
                "; {} {:.1} fps fresh/late/missing {}/{}/{} |gap| {}",
                c.name, hz, c.fresh, c.late, c.missing, c.gap
            )?;
        }
        Ok(())
    }
}

/// Settings of a [`Supervisor`].
#[derive(Clone, Debug)]
pub struct SupervisorConfig {
    /// Camera names, clockwise (the order of the pipeline's camera vectors).
    pub cameras: Vec<String>,
    /// Give up waiting for every sensor after this long; READY degraded.
    pub ready_timeout: Duration,
    /// No new scan for this long: stop watchdog pings.
    pub stall_timeout: Duration,
    /// Whether systemd expects watchdog pings (`WATCHDOG_USEC` set).
    pub watchdog: bool,
    /// Period of [`Action::Summary`].
    pub summary_period: Duration,
}

#[derive(Clone, Debug, Default)]
struct CameraTally {
    fresh: u64,
    late: u64,
    missing: u64,
    gap: Histogram,
}

/// The decision state. Times are durations since the daemon started.
#[derive(Debug)]
pub struct Supervisor {
    config: SupervisorConfig,
    ready: bool,
    lidar_streaming: bool,
    cameras_streaming: Vec<bool>,
    scans: u64,
    last_progress: Option<Duration>,
    stalled: bool,
    rates: Rates,
    latency: LatencySummary,
    /// The recording's counts and the time source, of the last heartbeat.
    outputs: OutputStatus,
    period_start: Duration,
    published: u64,
    end_to_end: Histogram,
    tallies: Vec<CameraTally>,
}

impl Supervisor {
    /// A supervisor of a daemon started at time zero.
    pub fn new(config: SupervisorConfig) -> Supervisor {
        let n = config.cameras.len();
        Supervisor {
            config,
            ready: false,
            lidar_streaming: false,
            cameras_streaming: vec![false; n],
            scans: 0,
            last_progress: None,
            stalled: false,
            rates: Rates::default(),
            latency: LatencySummary::default(),
            outputs: OutputStatus::default(),
            period_start: Duration::ZERO,
            published: 0,
            end_to_end: Histogram::default(),
            tallies: vec![CameraTally::default(); n],
        }
    }

    /// Whether READY=1 has been sent.
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    /// The sensors not streaming, e.g. `["lidar", "camera rear"]`.
    pub fn missing_sensors(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.lidar_streaming {
            out.push("lidar".to_string());
        }
        for (name, on) in self.config.cameras.iter().zip(&self.cameras_streaming) {
            if !on {
                out.push(format!("camera {name}"));
            }
        }
        out
    }

    /// Handles one pipeline event at time `now`.
    pub fn on_event(&mut self, event: &PipelineEvent, now: Duration) -> Vec<Action> {
        match event {
            PipelineEvent::SensorsStreaming { lidar, cameras } => self.on_sensors(*lidar, cameras),
            PipelineEvent::Heartbeat {
                scans,
                rates,
                latency,
                outputs,
            } => {
                self.outputs = outputs.clone();
                self.on_heartbeat(*scans, rates, *latency, now)
            }
            PipelineEvent::Published(frame) => {
                self.published += 1;
                self.end_to_end
                    .record(frame.published_ns.saturating_sub(frame.scan_end_ns));
                for d in &frame.decisions {
                    let Some(t) = self.tallies.get_mut(d.camera) else {
                        continue;
                    };
                    match d.status {
                        SyncStatus::Fresh => t.fresh += 1,
                        SyncStatus::Late => t.late += 1,
                        SyncStatus::Missing => t.missing += 1,
                    }
                    if d.frame.is_some() {
                        t.gap.record(d.gap_ns.unsigned_abs());
                    }
                }
                Vec::new()
            }
            #[allow(unreachable_patterns)]
            _ => Vec::new(),
        }
    }

    /// Handles the passing of time (call it a few times a second).
    pub fn on_tick(&mut self, now: Duration) -> Vec<Action> {
        let mut out = Vec::new();
        if !self.ready && now >= self.config.ready_timeout {
            self.ready = true;
            let missing = self.missing_sensors();
            let status = format!(
                "degraded: no data after {:.0}s from {}",
                self.config.ready_timeout.as_secs_f64(),
                missing.join(", ")
            );
            out.push(Action::Warn(status.clone()));
            out.push(Action::Notify(vec![
                NotifyState::Ready,
                NotifyState::Status(status),
            ]));
        }
        if now.saturating_sub(self.period_start) >= self.config.summary_period {
            out.push(Action::Summary(self.take_summary(now)));
        }
        out
    }

    fn on_sensors(&mut self, lidar: bool, cameras: &[bool]) -> Vec<Action> {
        let was_missing = self.missing_sensors();
        self.lidar_streaming = lidar;
        for (slot, on) in self.cameras_streaming.iter_mut().zip(cameras) {
            *slot = *on;
        }
        let missing = self.missing_sensors();
        if !self.ready {
            if missing.is_empty() {
                self.ready = true;
                let status = format!("streaming: lidar and {} cameras", self.config.cameras.len());
                return vec![Action::Notify(vec![
                    NotifyState::Ready,
                    NotifyState::Status(status),
                ])];
            }
            return Vec::new();
        }
        if missing == was_missing {
            return Vec::new();
        }
        let status = if missing.is_empty() {
            "streaming: all sensors back".to_string()
        } else {
            format!("degraded: no data from {}", missing.join(", "))
        };
        vec![
            Action::Warn(status.clone()),
            Action::Notify(vec![NotifyState::Status(status)]),
        ]
    }

    fn on_heartbeat(
        &mut self,
        scans: u64,
        rates: &Rates,
        latency: LatencySummary,
        now: Duration,
    ) -> Vec<Action> {
        let moved = scans > self.scans;
        self.scans = self.scans.max(scans);
        if moved {
            self.last_progress = Some(now);
        }
        self.rates = rates.clone();
        self.latency = latency;
        let flowing = self
            .last_progress
            .is_some_and(|t| moved || now.saturating_sub(t) < self.config.stall_timeout);
        let mut out = Vec::new();
        if !flowing && !self.stalled && self.last_progress.is_some() {
            self.stalled = true;
            out.push(Action::Warn(format!(
                "no new scan for {:.1}s: watchdog pings stop",
                self.last_progress
                    .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64())
            )));
        }
        if flowing {
            self.stalled = false;
        }
        let mut states = Vec::new();
        if flowing && self.config.watchdog {
            states.push(NotifyState::Watchdog);
        }
        states.push(NotifyState::Status(self.status_line(flowing)));
        out.push(Action::Notify(states));
        out
    }

    fn status_line(&self, flowing: bool) -> String {
        let mut s = String::new();
        if !flowing {
            s.push_str("STALLED, ");
        }
        let missing = self.missing_sensors();
        if !missing.is_empty() {
            let _ = write!(s, "degraded (no {}), ", missing.join(", "));
        }
        let cams = &self.rates.cameras_hz;
        let (lo, hi) = cams.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| {
            (lo.min(r), hi.max(r))
        });
        let _ = write!(
            s,
            "{} scans, {:.1} Hz fused, lidar {:.0} pkt/s, cameras {:.1}-{:.1} fps, latency p50 {:.1} ms p99 {:.1} ms",
            self.scans,
            self.rates.published_hz,
            self.rates.packets_hz,
            if cams.is_empty() { 0.0 } else { lo },
            hi,
            self.latency.p50_ns as f64 / 1e6,
            self.latency.p99_ns as f64 / 1e6,
        );
        let outputs = self.outputs.to_string();
        if !outputs.is_empty() {
            let _ = write!(s, ", {outputs}");
        }
        s
    }

    fn take_summary(&mut self, now: Duration) -> PeriodSummary {
        let period = now.saturating_sub(self.period_start);
        self.period_start = now;
        let cameras = self
            .config
            .cameras
            .iter()
            .zip(std::mem::take(&mut self.tallies))
            .map(|(name, t)| CameraSummary {
                name: name.clone(),
                fresh: t.fresh,
                late: t.late,
                missing: t.missing,
                gap: t.gap.summary(),
            })
            .collect();
        self.tallies = vec![CameraTally::default(); self.config.cameras.len()];
        let summary = PeriodSummary {
            period,
            published: self.published,
            end_to_end: self.end_to_end.summary(),
            cameras,
            rates: self.rates.clone(),
        };
        self.published = 0;
        self.end_to_end = Histogram::default();
        summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::PublishedFrame;
    use crate::sync::{FrameStamp, SyncDecision};

    fn sup(watchdog: bool) -> Supervisor {
        Supervisor::new(SupervisorConfig {
            cameras: vec!["front".into(), "rear".into()],
            ready_timeout: Duration::from_secs(10),
            stall_timeout: Duration::from_secs(1),
            watchdog,
            summary_period: Duration::from_secs(5),
        })
    }

    fn s(secs: f64) -> Duration {
        Duration::from_secs_f64(secs)
    }

    fn sensors(lidar: bool, cameras: &[bool]) -> PipelineEvent {
        PipelineEvent::SensorsStreaming {
            lidar,
            cameras: cameras.to_vec(),
        }
    }

    fn heartbeat(scans: u64) -> PipelineEvent {
        PipelineEvent::Heartbeat {
            scans,
            rates: Rates {
                packets_hz: 754.0,
                published_hz: 10.0,
                cameras_hz: vec![30.0, 29.5],
            },
            latency: LatencySummary {
                count: scans,
                p50_ns: 4_000_000,
                p99_ns: 7_500_000,
                max_ns: 9_000_000,
            },
            outputs: OutputStatus::default(),
        }
    }

    fn notified(actions: &[Action]) -> Vec<NotifyState> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Notify(v) => Some(v.clone()),
                _ => None,
            })
            .flatten()
            .collect()
    }

    fn status_of(actions: &[Action]) -> String {
        notified(actions)
            .into_iter()
            .find_map(|n| match n {
                NotifyState::Status(s) => Some(s),
                _ => None,
            })
            .unwrap_or_default()
    }

    #[test]
    fn ready_when_every_sensor_streams() {
        let mut v = sup(true);
        assert!(notified(&v.on_event(&sensors(true, &[true, false]), s(0.5))).is_empty());
        assert!(!v.is_ready());
        let a = v.on_event(&sensors(true, &[true, true]), s(0.8));
        assert_eq!(notified(&a)[0], NotifyState::Ready);
        assert!(status_of(&a).contains("streaming"));
        assert!(v.is_ready());
        // No second READY on the timeout.
        assert!(!notified(&v.on_tick(s(11.0))).contains(&NotifyState::Ready));
    }

    #[test]
    fn ready_degraded_after_timeout_names_missing_sensors() {
        let mut v = sup(true);
        v.on_event(&sensors(true, &[true, false]), s(0.5));
        assert!(notified(&v.on_tick(s(9.9))).is_empty());
        let a = v.on_tick(s(10.0));
        assert_eq!(notified(&a)[0], NotifyState::Ready);
        let st = status_of(&a);
        assert!(
            st.contains("degraded") && st.contains("camera rear"),
            "{st}"
        );
        assert!(!st.contains("front") && !st.contains("lidar"), "{st}");
        // Losing and regaining a sensor after READY only changes STATUS.
        let a = v.on_event(&sensors(false, &[true, false]), s(12.0));
        assert!(status_of(&a).contains("lidar"));
        assert!(!notified(&a).contains(&NotifyState::Ready));
        let a = v.on_event(&sensors(true, &[true, true]), s(13.0));
        assert!(status_of(&a).contains("back"));
    }

    #[test]
    fn watchdog_pings_only_while_scans_flow() {
        let mut v = sup(true);
        // Heartbeats before any scan: status, no ping.
        let a = v.on_event(&heartbeat(0), s(1.0));
        assert!(!notified(&a).contains(&NotifyState::Watchdog));
        let a = v.on_event(&heartbeat(10), s(2.0));
        assert_eq!(notified(&a)[0], NotifyState::Watchdog);
        let st = status_of(&a);
        assert!(st.contains("10 scans") && st.contains("p99 7.5 ms"), "{st}");
        let a = v.on_event(&heartbeat(20), s(3.0));
        assert!(notified(&a).contains(&NotifyState::Watchdog));
        // Scans stop: within the stall timeout still a ping, then none.
        let a = v.on_event(&heartbeat(20), s(3.5));
        assert!(notified(&a).contains(&NotifyState::Watchdog));
        let a = v.on_event(&heartbeat(20), s(4.0));
        assert!(!notified(&a).contains(&NotifyState::Watchdog));
        assert!(status_of(&a).starts_with("STALLED"));
        assert!(a
            .iter()
            .any(|x| matches!(x, Action::Warn(w) if w.contains("watchdog"))));
        // And resume.
        let a = v.on_event(&heartbeat(21), s(5.0));
        assert!(notified(&a).contains(&NotifyState::Watchdog));
    }

    #[test]
    fn no_pings_without_a_watchdog() {
        let mut v = sup(false);
        v.on_event(&heartbeat(5), s(1.0));
        let a = v.on_event(&heartbeat(10), s(2.0));
        assert!(!notified(&a).contains(&NotifyState::Watchdog));
        assert!(status_of(&a).contains("10 scans"));
    }

    #[test]
    fn status_shows_recording_drops_and_the_time_source() {
        use crate::pipeline::{GpsState, TimeSource, TimeStatus};
        use velodyne::position::PpsStatus;
        let mut v = sup(true);
        let st = status_of(&v.on_event(&heartbeat(10), s(1.0)));
        assert!(!st.contains("recording") && !st.contains("time"), "{st}");
        let mut hb = heartbeat(20);
        if let PipelineEvent::Heartbeat { outputs, .. } = &mut hb {
            outputs.mcap_messages = 1234;
            outputs.mcap_dropped = 56;
            outputs.time = TimeStatus {
                wanted: TimeSource::Gps,
                in_use: TimeSource::Host,
                gps: Some(GpsState {
                    pps: Some(PpsStatus::Synchronizing),
                    ..GpsState::default()
                }),
            };
        }
        let st = status_of(&v.on_event(&hb, s(2.0)));
        assert!(
            st.ends_with(
                ", recording 1234 msgs, 56 dropped; time host (gps wanted, not locked: PPS synchronizing)"
            ),
            "{st}"
        );
    }

    #[test]
    fn status_says_a_stale_motion_input_and_the_estimate() {
        use crate::pipeline::{InputState, MotionInputKind, MotionStatus};
        let mut v = sup(true);
        let st = status_of(&v.on_event(&heartbeat(10), s(1.0)));
        assert!(!st.contains("motion"), "{st}");
        let mut hb = heartbeat(20);
        if let PipelineEvent::Heartbeat { outputs, .. } = &mut hb {
            outputs.motion = Some(MotionStatus {
                input: MotionInputKind::Iceoryx2,
                state: InputState::Stale(1_500_000_000),
                input_rejected: 0,
                estimating: true,
                estimates: 40,
                estimate_failures: 1,
                estimate_dropped: 2,
                estimate_degenerate: 0,
            });
        }
        let st = status_of(&v.on_event(&hb, s(2.0)));
        assert!(
            st.ends_with(
                ", motion input iceoryx2 stale 1.5 s, estimate 40 scans (1 failed, 2 skipped)"
            ),
            "{st}"
        );
    }

    fn published(seq: u64, latency_ns: u64, gaps: [Option<i64>; 2]) -> PipelineEvent {
        let decisions = gaps
            .iter()
            .enumerate()
            .map(|(camera, g)| SyncDecision {
                camera,
                status: match g {
                    Some(g) if g.abs() <= 16_000_000 => SyncStatus::Fresh,
                    Some(_) => SyncStatus::Late,
                    None => SyncStatus::Missing,
                },
                frame: g.map(|g| FrameStamp {
                    time_ns: (1_000_000_000 + g) as u64,
                    seq: 0,
                }),
                target_ns: 1_000_000_000,
                gap_ns: g.unwrap_or(0),
                threshold_ns: 16_000_000,
            })
            .collect();
        PipelineEvent::Published(PublishedFrame {
            scan_seq: seq,
            scan_start_ns: 900_000_000,
            scan_end_ns: 1_000_000_000,
            decided_ns: 1_000_000_000,
            decisions,
            published_ns: 1_000_000_000 + latency_ns,
            subscribers: 1,
            cloud_points: 100,
        })
    }

    #[test]
    fn summary_counts_the_period_and_resets() {
        let mut v = sup(true);
        v.on_event(&published(0, 4_000_000, [Some(2_000_000), None]), s(1.0));
        v.on_event(
            &published(1, 6_000_000, [Some(-3_000_000), Some(20_000_000)]),
            s(1.1),
        );
        v.on_event(&heartbeat(2), s(1.2));
        assert!(v.on_tick(s(4.9)).is_empty());
        let a = v.on_tick(s(5.0));
        let Some(Action::Summary(sum)) = a.first() else {
            panic!("{a:?}")
        };
        assert_eq!(sum.published, 2);
        assert_eq!(sum.end_to_end.count, 2);
        assert!(sum.end_to_end.max_ns >= 5_900_000 && sum.end_to_end.max_ns <= 6_100_000);
        assert_eq!(
            (
                sum.cameras[0].fresh,
                sum.cameras[0].late,
                sum.cameras[0].missing
            ),
            (2, 0, 0)
        );
        assert_eq!(
            (
                sum.cameras[1].fresh,
                sum.cameras[1].late,
                sum.cameras[1].missing
            ),
            (0, 1, 1)
        );
        assert_eq!(sum.cameras[1].gap.count, 1);
        let text = sum.to_string();
        assert!(
            text.contains("2 frames published") && text.contains("rear 29.5 fps"),
            "{text}"
        );
        let a = v.on_tick(s(10.0));
        let Some(Action::Summary(sum)) = a.iter().find(|x| matches!(x, Action::Summary(_))) else {
            panic!("{a:?}")
        };
        assert_eq!(sum.published, 0);
        assert_eq!(sum.cameras[1].missing, 0);
    }
}
