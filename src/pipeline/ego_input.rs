//! The real-time shell's ego-motion inputs: the localization process's
//! samples (`<prefix>/ego_motion` over iceoryx2, or ROS 2 odometry) and
//! the LiDAR-only estimate's (the `hv-odometry` worker), polled by the core
//! task without waiting and handed to
//! [`PipelineCore::on_ego_motion`](super::core::PipelineCore::on_ego_motion).
//!
//! The input's freshness is judged here, on CLOCK_MONOTONIC: *missing*
//! before its first sample, *fresh* while its newest sample is at most
//! `[motion] stale_after_ms` old, *stale* after that. Each change is logged
//! once (with a reminder a minute while it stays stale, `sensor-log`), and
//! the heartbeat's STATUS line shows it ([`MotionStatus`]). What the fused
//! view is compensated with while the input is stale (the estimate, under
//! `compensation = "input"`) is the core's choice.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use ego_motion::{MotionOrigin, MotionSample, Twist};
use hydraview_wire::{EgoMotion, EgoMotionSubscriber};
use ros2_dds::OdometryFeed;

use super::core::PipelineCore;
use super::motion_status::{InputState, MotionSlot};

/// The localization input, as the core task reads it.
pub(super) enum InputSource {
    Iceoryx2(EgoMotionSubscriber),
    Ros2(OdometryFeed),
}

/// The core task's side of ego motion: the input (if any) and the
/// estimator's samples (if it runs).
pub(super) struct EgoInputs {
    source: Option<InputSource>,
    estimates: Option<crossbeam_channel::Receiver<MotionSample>>,
    slot: Arc<MotionSlot>,
    log: sensor_log::SensorLog,
    /// A refused sample was logged (later ones are only counted).
    reported_bad: bool,
    /// Receive errors were logged.
    reported_receive: bool,
}

/// A receive error or a refused sample: what to log once.
fn check(sample: &EgoMotion) -> Result<MotionSample, &'static str> {
    sample.check()?;
    Ok(MotionSample {
        stamp_ns: sample.stamp_ns,
        twist: Twist {
            linear_mps: sample.linear_mps.into(),
            angular_radps: sample.angular_radps.into(),
        },
        covariance: sample.covariance().copied(),
        origin: MotionOrigin::Input,
    })
}

impl EgoInputs {
    pub fn new(
        source: Option<InputSource>,
        estimates: Option<crossbeam_channel::Receiver<MotionSample>>,
        slot: Arc<MotionSlot>,
    ) -> EgoInputs {
        EgoInputs {
            source,
            estimates,
            slot,
            log: sensor_log::SensorLog::default(),
            reported_bad: false,
            reported_receive: false,
        }
    }

    /// Hands everything that came since the last call to `core`, and logs a
    /// change of the input's state. Never waits.
    pub fn poll(&mut self, now_ns: u64, core: &mut PipelineCore) {
        if let Some(rx) = &self.estimates {
            while let Ok(s) = rx.try_recv() {
                core.on_ego_motion(s);
            }
        }
        let Some(source) = &self.source else {
            return;
        };
        let mut newest = None::<u64>;
        let mut take = |s: MotionSample, core: &mut PipelineCore| {
            newest = Some(newest.map_or(s.stamp_ns, |n| n.max(s.stamp_ns)));
            core.on_ego_motion(s);
        };
        match source {
            InputSource::Iceoryx2(sub) => loop {
                match sub.try_recv() {
                    Ok(Some(raw)) => match check(&raw) {
                        Ok(s) => take(s, core),
                        Err(why) => {
                            self.slot.input_rejected.fetch_add(1, Ordering::Relaxed);
                            if !self.reported_bad {
                                self.reported_bad = true;
                                tracing::warn!(
                                    "ego motion {}: sample {} refused ({why}); further ones are counted",
                                    sub.service_name(),
                                    raw.sequence
                                );
                            }
                        }
                    },
                    Ok(None) => break,
                    Err(e) => {
                        if !self.reported_receive {
                            self.reported_receive = true;
                            tracing::warn!("ego motion: {e}");
                        }
                        break;
                    }
                }
            },
            InputSource::Ros2(feed) => {
                let utc_minus_mono = utc_minus_monotonic_ns(now_ns);
                for o in feed.drain() {
                    match o.to_motion_sample(utc_minus_mono) {
                        Some(s) => take(s, core),
                        None => {
                            self.slot.input_rejected.fetch_add(1, Ordering::Relaxed);
                            if !self.reported_bad {
                                self.reported_bad = true;
                                tracing::warn!(
                                    "ego motion: ROS 2 odometry sample at {} ns UTC refused (not finite or before the host's boot); further ones are counted",
                                    o.stamp_utc_ns
                                );
                            }
                        }
                    }
                }
            }
        }
        if let Some(t) = newest {
            self.slot.newest_ns.fetch_max(t, Ordering::Relaxed);
        }
        let state = self.slot.state(now_ns);
        let (condition, reason) = match state {
            InputState::Fresh(_) => (sensor_log::Condition::Up, String::new()),
            InputState::Missing => (sensor_log::Condition::Gone, "no sample yet".to_string()),
            InputState::Stale(age) => (
                sensor_log::Condition::Gone,
                format!(
                    "no sample for {:.1} s (stale after {} ms)",
                    age as f64 / 1e9,
                    self.slot.stale_after_ns / 1_000_000
                ),
            ),
        };
        if let Some(line) = self
            .log
            .observe(condition, &reason, Duration::from_nanos(now_ns))
        {
            let fallback = if condition == sensor_log::Condition::Up {
                ""
            } else if self.estimates.is_some() {
                "; compensating with the LiDAR-only estimate"
            } else {
                ""
            };
            let name = self.slot.input.name();
            match condition {
                sensor_log::Condition::Up => tracing::info!("ego motion input {name}: {line}"),
                _ => tracing::warn!("ego motion input {name}: {line}{fallback}"),
            }
        }
    }
}

/// UTC − CLOCK_MONOTONIC now, ns: maps a ROS stamp (UTC) onto the host's
/// monotonic clock. Read with the system clock, so an NTP step moves it.
fn utc_minus_monotonic_ns(now_mono_ns: u64) -> i64 {
    let utc = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64);
    utc - now_mono_ns as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refused_samples_say_why() {
        let good = EgoMotion::new(7, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]);
        let s = check(&good).unwrap();
        assert_eq!(s.stamp_ns, 7);
        assert_eq!(s.twist.angular_radps.z, 0.3);
        assert_eq!(s.origin, MotionOrigin::Input);
        let mut bad = good;
        bad.linear_mps[0] = f64::NAN;
        assert!(check(&bad).is_err());
    }
}
