//! Latest-only slots, one per topic: the hand-over between the pipeline
//! (which must never wait) and the publishing thread (which may).
//!
//! Sans-IO: no locking or waking here, the publisher wraps it in a mutex
//! and a condition variable.

/// One slot per topic, each holding the newest message not yet taken.
#[derive(Debug)]
pub struct Slots<T> {
    slots: Vec<Option<T>>,
    pending: usize,
}

/// What [`Slots::put`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Put {
    /// The slot was empty.
    Stored,
    /// The slot held a message not yet taken: it is dropped for this one.
    Replaced,
    /// No such topic.
    Unknown,
}

impl<T> Slots<T> {
    /// `topics` empty slots.
    pub fn new(topics: usize) -> Slots<T> {
        Slots {
            slots: (0..topics).map(|_| None).collect(),
            pending: 0,
        }
    }

    /// Puts `value` in `topic`'s slot, dropping what was there.
    pub fn put(&mut self, topic: usize, value: T) -> Put {
        let Some(slot) = self.slots.get_mut(topic) else {
            return Put::Unknown;
        };
        if slot.replace(value).is_some() {
            Put::Replaced
        } else {
            self.pending += 1;
            Put::Stored
        }
    }

    /// Whether any slot holds a message.
    pub fn is_empty(&self) -> bool {
        self.pending == 0
    }

    /// Takes every message there is, in topic order, into `out`.
    pub fn take_all(&mut self, out: &mut Vec<(usize, T)>) {
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if let Some(v) = slot.take() {
                out.push((i, v));
            }
        }
        self.pending = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newer_message_replaces_the_one_not_taken() {
        let mut s = Slots::new(2);
        assert!(s.is_empty());
        assert_eq!(s.put(0, "a"), Put::Stored);
        assert_eq!(s.put(0, "b"), Put::Replaced);
        assert_eq!(s.put(1, "c"), Put::Stored);
        assert_eq!(s.put(2, "x"), Put::Unknown);
        assert!(!s.is_empty());
        let mut out = Vec::new();
        s.take_all(&mut out);
        assert_eq!(out, vec![(0, "b"), (1, "c")]);
        assert!(s.is_empty());
        assert_eq!(s.put(0, "d"), Put::Stored);
    }
}
