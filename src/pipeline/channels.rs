//! Bounded channels between the pipeline's threads, with one drop policy.
//!
//! Policy: **a full channel drops its oldest message to make room for the
//! newest, and counts the drop.** A sender never blocks, so the LiDAR
//! receive thread can never be held up by a slow synchronizer or fusion
//! stage, and what does get through is always the freshest data (an old
//! scan is worth less than a new one). The one exception is an unpaced
//! replay, where there is no sensor to fall behind and every message
//! matters: there the channel is built with [`Overflow::Block`].

use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::stats::{Counter, PipelineStats};

/// What a full channel does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overflow {
    /// Drop the oldest queued message and count it (live and real-time).
    DropOldest,
    /// Wait for room (unpaced replay only).
    Block,
}

/// The sending side of a pipeline channel.
pub struct DropSender<T> {
    tx: Sender<T>,
    /// Kept to pop the oldest message when full (`None` when blocking, so
    /// that the channel closes when the real receiver goes).
    rx: Option<Receiver<T>>,
    overflow: Overflow,
    stats: Arc<PipelineStats>,
    counter: Counter,
}

impl<T> Clone for DropSender<T> {
    fn clone(&self) -> Self {
        DropSender {
            tx: self.tx.clone(),
            rx: self.rx.clone(),
            overflow: self.overflow,
            stats: self.stats.clone(),
            counter: self.counter,
        }
    }
}

/// A channel of `capacity` messages whose drops are counted in `counter`.
pub fn bounded<T>(
    capacity: usize,
    overflow: Overflow,
    stats: Arc<PipelineStats>,
    counter: Counter,
) -> (DropSender<T>, Receiver<T>) {
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    (
        DropSender {
            tx,
            rx: (overflow == Overflow::DropOldest).then(|| rx.clone()),
            overflow,
            stats,
            counter,
        },
        rx,
    )
}

/// The receiving side is gone: the pipeline is stopping.
#[derive(Debug, PartialEq, Eq)]
pub struct Closed;

impl<T> DropSender<T> {
    /// Sends `msg` by the channel's policy; `Err(Closed)` once every
    /// receiver is gone.
    pub fn send(&self, msg: T) -> Result<(), Closed> {
        if self.overflow == Overflow::Block {
            return self.tx.send(msg).map_err(|_| Closed);
        }
        let mut msg = msg;
        loop {
            match self.tx.try_send(msg) {
                Ok(()) => return Ok(()),
                Err(TrySendError::Disconnected(_)) => return Err(Closed),
                Err(TrySendError::Full(m)) => {
                    // Another sender or the receiver may empty the queue in
                    // between; either way one old message goes and is counted.
                    if self.rx.as_ref().is_some_and(|rx| rx.try_recv().is_ok()) {
                        self.stats.bump(self.counter);
                    }
                    msg = m;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_channel_drops_the_oldest_and_counts() {
        let stats = Arc::new(PipelineStats::new(0));
        let (tx, rx) = bounded(
            2,
            Overflow::DropOldest,
            stats.clone(),
            Counter::scans_dropped,
        );
        for i in 0..5 {
            tx.send(i).unwrap();
        }
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), vec![3, 4]);
        assert_eq!(stats.counters().scans_dropped, 3);
    }

    #[test]
    fn blocking_channel_closes_with_its_receiver() {
        let stats = Arc::new(PipelineStats::new(0));
        let (tx, rx) = bounded::<u8>(1, Overflow::Block, stats, Counter::jobs_dropped);
        tx.send(1).unwrap();
        assert_eq!(rx.recv(), Ok(1));
        drop(rx);
        assert_eq!(tx.send(2), Err(Closed));
    }
}
