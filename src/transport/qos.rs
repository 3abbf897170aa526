//! Quality of service of a publish-subscribe service, and the shared
//! memory it costs.
//!
//! iceoryx2 preallocates every sample a publisher could ever need:
//! `max_subscribers × (buffer + borrowed) + history + loans`. With frames
//! of 15 MB that product is the daemon's memory bill, so the defaults are
//! the smallest that still give every subscriber the newest frame: one
//! buffered sample (safe overflow replaces it with a newer one), one held
//! by the application, no history, one loan in the publisher.

/// Limits of one service. Fixed when the service is created; a subscriber
/// opening it later gets what the creator chose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Subscribers that may be connected at once.
    pub max_subscribers: usize,
    /// Samples queued per subscriber; with safe overflow the oldest is
    /// replaced when a new one comes, so 1 means "always the newest".
    pub subscriber_buffer: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_borrowed: usize,
    /// Samples replayed to a subscriber that connects late.
    pub history: usize,
    /// Samples the publisher may have loaned at once.
    pub max_loans: usize,
    /// Nodes (processes) that may open the service.
    pub max_nodes: usize,
}

impl Qos {
    /// Defaults for the large `fused` and per-camera view services.
    pub const FRAMES: Qos = Qos {
        max_subscribers: 4,
        subscriber_buffer: 1,
        subscriber_borrowed: 1,
        history: 0,
        max_loans: 1,
        max_nodes: 8,
    };

    /// Defaults for `points` (2 MiB samples): room for more readers, each
    /// still given only the newest cloud.
    pub const POINTS: Qos = Qos {
        max_subscribers: 8,
        subscriber_buffer: 1,
        subscriber_borrowed: 1,
        history: 0,
        max_loans: 1,
        max_nodes: 16,
    };

    /// Samples preallocated per publisher (iceoryx2's worst case, with
    /// zero counts raised to the 1 iceoryx2 enforces).
    pub fn samples(&self) -> usize {
        self.max_subscribers.max(1)
            * (self.subscriber_buffer.max(1) + self.subscriber_borrowed.max(1))
            + self.history
            + self.max_loans.max(1)
    }

    /// Shared memory one publisher of this QoS maps, bytes: samples ×
    /// chunk, where a chunk is iceoryx2's header and the user header
    /// padded to the 64-byte payload alignment, then the payload padded
    /// likewise. An estimate from above within a page per segment.
    pub fn shared_memory_bytes(&self, payload_bytes: usize, user_header_bytes: usize) -> u64 {
        let align = |v: usize| v.div_ceil(64) * 64;
        // iceoryx2's own publish-subscribe header is under 64 bytes.
        let chunk = align(64 + user_header_bytes) + align(payload_bytes);
        self.samples() as u64 * chunk as u64
    }
}

impl Default for Qos {
    fn default() -> Self {
        Qos::FRAMES
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_count_follows_iceoryx2s_formula() {
        assert_eq!(Qos::FRAMES.samples(), 4 * (1 + 1) + 1);
        let q = Qos {
            max_subscribers: 3,
            subscriber_buffer: 2,
            subscriber_borrowed: 0,
            history: 2,
            max_loans: 2,
            max_nodes: 4,
        };
        assert_eq!(q.samples(), 3 * 3 + 2 + 2);
    }

    #[test]
    fn memory_grows_with_payload() {
        let small = Qos::FRAMES.shared_memory_bytes(1, 2704);
        let big = Qos::FRAMES.shared_memory_bytes(1 << 20, 2704);
        assert_eq!(big - small, 9 * ((1 << 20) - 64));
    }
}
