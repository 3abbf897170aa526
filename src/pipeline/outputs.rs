//! The pipeline's output stages and the thread that runs them for the
//! real-time shell. The stages own the publishers (a loaned sample
//! borrows its publisher, so they stay on one thread) and do the heavy
//! work the core decided: decode, fuse, send.

use crossbeam_channel::{never, select, Receiver};

use super::fuse_stage::FuseStage;
use super::messages::{CoreOutput, FuseJob, ViewJob};
use super::view_output::ViewOutput;

/// The pipeline's output stages, on the thread that owns their
/// publishers: the streaming views (when on) and the whole-scan fusion.
/// Both shells hand every [`CoreOutput`] to [`handle`](Self::handle), in
/// the core's order.
pub(super) struct Outputs<'p> {
    views: Option<ViewOutput>,
    fuse: FuseStage<'p>,
}

impl<'p> Outputs<'p> {
    /// The views (if any) beside the fuse stage.
    pub fn new(views: Option<ViewOutput>, fuse: FuseStage<'p>) -> Outputs<'p> {
        let fuse = if views.is_some() {
            fuse.beside_views()
        } else {
            fuse
        };
        Outputs { views, fuse }
    }

    /// Does what the core asked.
    pub fn handle(&mut self, output: CoreOutput) {
        match output {
            CoreOutput::View(job) => {
                if let Some(v) = self.views.as_mut() {
                    v.handle(&job, &mut self.fuse);
                }
            }
            CoreOutput::Fuse(job) => self.fuse.handle(job),
        }
    }

    /// Runs until both inputs have closed (the real-time shell): the views
    /// and the fuse jobs come through separate drop-oldest channels, so a
    /// burst of views never pushes a scan out.
    pub fn run(mut self, views: Receiver<ViewJob>, jobs: Receiver<FuseJob>) {
        let (mut views, mut jobs) = (views, jobs);
        let (mut views_open, mut jobs_open) = (true, true);
        while views_open || jobs_open {
            select! {
                recv(views) -> m => match m {
                    Ok(job) => self.handle(CoreOutput::View(job)),
                    Err(_) => (views, views_open) = (never(), false),
                },
                recv(jobs) -> m => match m {
                    Ok(job) => self.handle(CoreOutput::Fuse(job)),
                    Err(_) => (jobs, jobs_open) = (never(), false),
                },
            }
        }
    }
}
