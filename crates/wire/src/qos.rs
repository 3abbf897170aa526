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
    /// Defaults for the large `fused` service (a whole revolution of every
    /// camera's layers per sample): 4 subscribers × (1 buffered + 1 held)
    /// + 1 loan = 9 samples.
    pub const FRAMES: Qos = Qos {
        max_subscribers: 4,
        subscriber_buffer: 1,
        subscriber_borrowed: 1,
        history: 0,
        max_loans: 1,
        max_nodes: 8,
    };

    /// Defaults for each per-camera `view/<i>` service. Six of them exist,
    /// so their bill is six times a sample count; views are read by the
    /// low-latency consumers (one perception process, maybe one monitor),
    /// so 2 subscribers × (1 buffered + 1 held) + 1 loan = 5 samples, not
    /// the 9 of [`Qos::FRAMES`]: at 640×480 with every layer (13 B/pixel)
    /// that is 6 × 5 × 3.99 MB ≈ 120 MB instead of ≈ 216 MB.
    pub const VIEWS: Qos = Qos {
        max_subscribers: 2,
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

    /// This QoS with room for `n` subscribers (at least 1). The node limit
    /// keeps the headroom the preset has over its subscribers (the
    /// publisher's node and a restarted one), so that every subscriber
    /// process can still open the service.
    pub fn with_max_subscribers(self, n: usize) -> Qos {
        let n = n.max(1);
        let spare = self.max_nodes.saturating_sub(self.max_subscribers).max(2);
        Qos {
            max_subscribers: n,
            max_nodes: n + spare,
            ..self
        }
    }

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
    fn max_subscribers_sizes_samples_and_nodes() {
        let q = Qos::FRAMES.with_max_subscribers(2);
        assert_eq!(q.samples(), 2 * 2 + 1);
        // Headroom over the subscribers is kept: FRAMES has 8 nodes for 4.
        assert_eq!(q.max_nodes, 2 + 4);
        let q = Qos::POINTS.with_max_subscribers(32);
        assert_eq!(q.samples(), 32 * 2 + 1);
        assert_eq!(q.max_nodes, 32 + 8);
        // 0 would leave iceoryx2 to raise it to 1 behind our back.
        assert_eq!(Qos::VIEWS.with_max_subscribers(0).max_subscribers, 1);
        // Nothing else changes.
        let q = Qos::VIEWS.with_max_subscribers(3);
        assert_eq!(
            (
                q.subscriber_buffer,
                q.subscriber_borrowed,
                q.history,
                q.max_loans
            ),
            (1, 1, 0, 1)
        );
    }

    /// The figures docs/wire-format.md and the `Qos::VIEWS` doc state, for
    /// the six views of the shipped rig with every layer.
    #[test]
    fn view_budget_at_qvga_and_vga() {
        let view_header = std::mem::size_of::<crate::ViewHeader>();
        let bytes = |w: u32, h: u32, qos: Qos| {
            let layout =
                crate::FusedLayout::new(&[(w, h)], &crate::LayerKind::ALL).expect("layout");
            6 * qos.shared_memory_bytes(layout.total_size(), view_header)
        };
        assert_eq!(Qos::VIEWS.samples(), 5);
        let (qvga, vga) = (bytes(320, 240, Qos::VIEWS), bytes(640, 480, Qos::VIEWS));
        let (qvga_frames, vga_frames) =
            (bytes(320, 240, Qos::FRAMES), bytes(640, 480, Qos::FRAMES));
        println!(
            "six views: 320x240 {qvga} B (FRAMES {qvga_frames} B), 640x480 {vga} B (FRAMES {vga_frames} B)"
        );
        // 13 B/pixel, 5 samples, each padded to 64 B with its header chunk.
        let chunk = |w: u64, h: u64| {
            (w * h * 13).div_ceil(64) * 64 + (64 + view_header as u64).div_ceil(64) * 64
        };
        assert_eq!(vga, 6 * 5 * chunk(640, 480));
        assert_eq!(qvga, 6 * 5 * chunk(320, 240));
        assert!(
            vga < 121_000_000 && vga_frames > 215_000_000,
            "{vga} {vga_frames}"
        );
        assert!(qvga < 31_000_000, "{qvga}");
    }

    #[test]
    fn memory_grows_with_payload() {
        let small = Qos::FRAMES.shared_memory_bytes(1, 2704);
        let big = Qos::FRAMES.shared_memory_bytes(1 << 20, 2704);
        assert_eq!(big - small, 9 * ((1 << 20) - 64));
    }
}
