//! The loop both synchronizing stages run: poll the pure synchronizer at
//! the current time, then sleep on the stage's inputs, the camera frames
//! and (for the view stage, which also fuses the whole scans) the fuse jobs
//! until something arrives or the synchronizer's next deadline passes.

use std::time::Duration;

use crossbeam_channel::{never, select, Receiver};
use velodyne::udp::monotonic_ns;

use super::sources::FrameMsg;

/// Longest wait without a deadline: bounds how late a stop is seen.
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// A stage driven by LiDAR input (scans or swept sectors) and frames.
pub(super) trait ClockedStage {
    /// What the LiDAR thread sends this stage.
    type Input;
    /// Work from another stage, handled between decisions.
    type Job;
    /// Handles one LiDAR input at `now`.
    fn on_input(&mut self, input: Self::Input, now: u64);
    /// Handles one job.
    fn on_job(&mut self, job: Self::Job);
    /// Handles one frame stamp.
    fn on_frame(&mut self, frame: FrameMsg);
    /// Emits every decision due by `now`.
    fn poll(&mut self, now: u64);
    /// When to poll next without new input.
    fn next_deadline(&mut self) -> Option<u64>;
}

/// Runs `stage` on the clock until `inputs` and `jobs` (if any) have
/// closed; then lets the frames still queued settle what is pending and
/// decides the rest.
pub(super) fn run<S: ClockedStage>(
    mut stage: S,
    inputs: Receiver<S::Input>,
    frames: Receiver<FrameMsg>,
    jobs: Option<Receiver<S::Job>>,
) {
    let (mut inputs, mut inputs_open) = (inputs, true);
    let mut jobs_open = jobs.is_some();
    let mut jobs = jobs.unwrap_or_else(never);
    let mut frames = frames;
    while inputs_open || jobs_open {
        let now = monotonic_ns();
        stage.poll(now);
        let wait = match stage.next_deadline() {
            Some(d) => Duration::from_nanos(d.saturating_sub(now)).min(IDLE_WAIT),
            None => IDLE_WAIT,
        };
        select! {
            recv(inputs) -> m => match m {
                Ok(input) => stage.on_input(input, monotonic_ns()),
                Err(_) => {
                    inputs = never();
                    inputs_open = false;
                }
            },
            recv(jobs) -> m => match m {
                Ok(job) => stage.on_job(job),
                Err(_) => {
                    jobs = never();
                    jobs_open = false;
                }
            },
            recv(frames) -> m => match m {
                Ok(f) => stage.on_frame(f),
                Err(_) => frames = never(),
            },
            default(wait) => {}
        }
    }
    for f in frames.try_iter() {
        stage.on_frame(f);
    }
    stage.poll(u64::MAX);
}
