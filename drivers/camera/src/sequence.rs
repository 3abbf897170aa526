//! Dropped-frame accounting from V4L2 buffer sequence numbers.
//!
//! The driver counts every frame it captured, delivered or not, in a `u32` that wraps. A gap
//! between consecutive dequeued buffers is the number of frames lost (the queue was full or
//! the driver discarded them). A jump backwards (beyond half the range) is a stream restart,
//! not 4 billion drops.

/// What one sequence number says relative to the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqStep {
    /// The first frame of a stream.
    First,
    /// The next frame, after `dropped` lost ones (0 = none lost).
    Next {
        /// Frames missing between the previous buffer and this one.
        dropped: u32,
    },
    /// The same number again or an older one: the driver restarted its count.
    Restart,
}

/// Follows one stream's sequence numbers, extends them to 64 bits and counts drops.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    last: Option<u32>,
    /// Extended (never wrapping) number of the last frame.
    extended: u64,
    dropped_total: u64,
    restarts: u64,
}

impl SequenceTracker {
    /// A tracker before the first frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// Account one dequeued buffer's sequence number.
    pub fn observe(&mut self, seq: u32) -> SeqStep {
        let Some(last) = self.last else {
            self.last = Some(seq);
            self.extended = u64::from(seq);
            return SeqStep::First;
        };
        self.last = Some(seq);
        let diff = seq.wrapping_sub(last);
        if diff == 0 || diff > u32::MAX / 2 {
            // Keep the extended count increasing so that ring readers never see it go back.
            self.extended += 1;
            self.restarts += 1;
            return SeqStep::Restart;
        }
        let dropped = diff - 1;
        self.extended += u64::from(diff);
        self.dropped_total += u64::from(dropped);
        SeqStep::Next { dropped }
    }

    /// The last frame's sequence number, extended past `u32` wraparound.
    pub fn extended(&self) -> u64 {
        self.extended
    }

    /// Frames dropped since the tracker was made.
    pub fn dropped_total(&self) -> u64 {
        self.dropped_total
    }

    /// Restarts seen (sequence went backwards).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
}

/// Extended-number bookkeeping across streams: [`SequenceTracker::observe`] resets the
/// extended count to the raw value on `First`, so a reopened stream must be offset. This
/// wrapper keeps the numbers a ring reader sees strictly increasing across reopens.
#[derive(Debug, Clone, Default)]
pub struct StreamSequence {
    tracker: SequenceTracker,
    base: u64,
    started: bool,
}

impl StreamSequence {
    /// Before the first stream.
    pub fn new() -> Self {
        Self::default()
    }

    /// Observe a raw sequence number; returns the step and the frame's extended number.
    pub fn observe(&mut self, seq: u32) -> (SeqStep, u64) {
        let before = self.tracker.extended;
        let step = self.tracker.observe(seq);
        if step == SeqStep::First {
            if self.started {
                self.base = before + 1;
            }
            self.tracker.extended = 0;
            self.started = true;
        }
        (step, self.base + self.tracker.extended)
    }

    /// The device was reopened: its numbering restarts.
    pub fn new_stream(&mut self) {
        self.tracker.last = None;
    }

    /// Frames dropped over all streams.
    pub fn dropped_total(&self) -> u64 {
        self.tracker.dropped_total
    }

    /// Restarts inside a stream (sequence went backwards without a reopen).
    pub fn restarts(&self) -> u64 {
        self.tracker.restarts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_gaps() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(10), SeqStep::First);
        assert_eq!(t.observe(11), SeqStep::Next { dropped: 0 });
        assert_eq!(t.observe(14), SeqStep::Next { dropped: 2 });
        assert_eq!(t.observe(15), SeqStep::Next { dropped: 0 });
        assert_eq!(t.dropped_total(), 2);
        assert_eq!(t.extended(), 15);
    }

    #[test]
    fn wraps_around_u32() {
        let mut t = SequenceTracker::new();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), SeqStep::Next { dropped: 0 });
        assert_eq!(t.observe(0), SeqStep::Next { dropped: 0 });
        assert_eq!(t.observe(3), SeqStep::Next { dropped: 2 });
        assert_eq!(t.dropped_total(), 2);
        assert_eq!(t.extended(), u64::from(u32::MAX) + 4);
        // A gap that spans the wrap.
        let mut t = SequenceTracker::new();
        t.observe(u32::MAX - 2);
        assert_eq!(t.observe(1), SeqStep::Next { dropped: 3 });
    }

    #[test]
    fn backwards_is_restart_not_billions_of_drops() {
        let mut t = SequenceTracker::new();
        t.observe(500);
        assert_eq!(t.observe(0), SeqStep::Restart);
        assert_eq!(t.observe(0), SeqStep::Restart);
        assert_eq!(t.observe(1), SeqStep::Next { dropped: 0 });
        assert_eq!(t.dropped_total(), 0);
        assert_eq!(t.restarts(), 2);
        assert_eq!(t.extended(), 503, "extended numbering never goes back");
    }

    #[test]
    fn stream_sequence_increases_across_reopen() {
        let mut s = StreamSequence::new();
        assert_eq!(s.observe(7), (SeqStep::First, 0));
        assert_eq!(s.observe(8), (SeqStep::Next { dropped: 0 }, 1));
        assert_eq!(s.observe(10), (SeqStep::Next { dropped: 1 }, 3));
        s.new_stream();
        assert_eq!(s.observe(0), (SeqStep::First, 4));
        assert_eq!(s.observe(1), (SeqStep::Next { dropped: 0 }, 5));
        assert_eq!(s.dropped_total(), 1);
    }
}
