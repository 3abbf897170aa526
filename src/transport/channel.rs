//! One publish-subscribe service with its event service and the ports a
//! publisher needs: the part every HydraView publisher shares.

use std::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering};

use bytemuck::Pod;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::{
    AllocationStrategy, BackpressureStrategy, EventId, Node, ServiceName, ZeroCopySend,
};
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use hydraview_wire::node::{open_node, CleanupReport, NodeOptions};
use hydraview_wire::{IpcService, Qos, TransportError, SAMPLE_SENT_EVENT};

/// Notifiers per event service: the publisher, and room for a restarted
/// one while the dead one is being removed.
const MAX_NOTIFIERS: usize = 4;

/// A publisher of `[P]` samples with user header `H`, and its notifier.
pub(crate) struct Channel<P, H>
where
    P: Debug + ZeroCopySend + Pod + 'static,
    H: Debug + ZeroCopySend + Copy + Default + 'static,
{
    pub(crate) service_name: String,
    pub(crate) qos: Qos,
    pub(crate) max_len: usize,
    pub(crate) cleanup: CleanupReport,
    sequence: AtomicU64,
    // Field order is drop order: ports before their services, services
    // before the node that owns them.
    notifier: Notifier<IpcService>,
    publisher: Publisher<IpcService, [P], H>,
    _event: event::PortFactory<IpcService>,
    _service: publish_subscribe::PortFactory<IpcService, [P], H>,
    _node: Node<IpcService>,
}

impl<P, H> Channel<P, H>
where
    P: Debug + ZeroCopySend + Pod + 'static,
    H: Debug + ZeroCopySend + Copy + Default + 'static,
{
    /// Opens (or creates) `service_name` with `qos` and a publisher whose
    /// samples hold exactly `max_len` elements, statically allocated.
    pub(crate) fn open(
        node: &NodeOptions,
        service_name: String,
        qos: Qos,
        max_len: usize,
    ) -> Result<Self, TransportError> {
        let opts = node;
        let (node, cleanup) = open_node(opts)?;
        log_cleanup(&opts.name, cleanup);
        let sname = ServiceName::new(&service_name).map_err(|e| TransportError::ServiceName {
            service: service_name.clone(),
            source: Box::new(e),
        })?;
        let service = node
            .service_builder(&sname)
            .publish_subscribe::<[P]>()
            .user_header::<H>()
            // No `payload_alignment`: iceoryx2 0.10 pads every *element* of
            // a slice to it, so 64 on a `[u8]` would map 64× the frame.
            // The payload follows iceoryx2's header and our 8-aligned user
            // header, so it starts 8-aligned, enough for the f32/i32 layers
            // (checked on every loan by the layout's typed views).
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(qos.max_subscribers)
            .subscriber_max_buffer_size(qos.subscriber_buffer)
            .subscriber_max_borrowed_samples(qos.subscriber_borrowed)
            .history_size(qos.history)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| {
                TransportError::service(&service_name, "publish-subscribe open_or_create", e)
            })?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            // The exact size, never grown: a frame that does not fit is a
            // bug in the caller, not a reason to map more memory.
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(qos.max_loans.max(1))
            // Only matters without safe overflow; never wait on a reader.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| TransportError::port(&service_name, "publisher", e))?;
        let event = node
            .service_builder(&sname)
            .event()
            .max_notifiers(MAX_NOTIFIERS)
            .max_listeners(qos.max_subscribers + MAX_NOTIFIERS)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::service(&service_name, "event open_or_create", e))?;
        let notifier = event
            .notifier_builder()
            .default_event_id(EventId::new(SAMPLE_SENT_EVENT))
            .create()
            .map_err(|e| TransportError::port(&service_name, "notifier", e))?;
        Ok(Channel {
            service_name,
            qos,
            max_len,
            cleanup,
            sequence: AtomicU64::new(0),
            notifier,
            publisher,
            _event: event,
            _service: service,
            _node: node,
        })
    }

    /// Loans a sample of `len` elements whose header is `header`. The
    /// payload holds whatever an earlier sample left there.
    pub(crate) fn loan(
        &self,
        len: usize,
        header: H,
    ) -> Result<SampleMut<IpcService, [P], H>, TransportError> {
        if len > self.max_len {
            return Err(TransportError::OutOfRange {
                service: self.service_name.clone(),
                what: "sample length",
                value: len,
                limit: self.max_len,
            });
        }
        let mut uninit = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| TransportError::io(&self.service_name, "loan", e))?;
        *uninit.user_header_mut() = header;
        // SAFETY: the payload lives in a POSIX shared-memory object, which
        // the kernel zero-fills when it is created; afterwards it is only
        // ever written with whole `P` values (by us or earlier samples).
        // `P: Pod` has no invalid bit patterns and no padding, so every
        // element is an initialized `P` — possibly an old one, which the
        // sample types document (callers overwrite what they publish).
        // Zeroing 15 MB per frame instead would cost more than the fusion.
        Ok(unsafe { uninit.assume_init() })
    }

    /// The next sequence number; called once per sent sample.
    pub(crate) fn next_sequence(&self) -> u64 {
        self.sequence.fetch_add(1, Ordering::Relaxed)
    }

    /// Stamps the header's sequence number and send time, then
    /// [`send`](Self::send)s.
    pub(crate) fn send_stamped(
        &self,
        mut sample: SampleMut<IpcService, [P], H>,
    ) -> Result<usize, TransportError>
    where
        H: Stamped,
    {
        sample
            .user_header_mut()
            .stamp(self.next_sequence(), hydraview_wire::monotonic_now_ns());
        self.send(sample)
    }

    /// Sends a sample and wakes the listeners; returns the subscribers
    /// that received it.
    pub(crate) fn send(
        &self,
        sample: SampleMut<IpcService, [P], H>,
    ) -> Result<usize, TransportError> {
        let reached = sample
            .send()
            .map_err(|e| TransportError::io(&self.service_name, "send", e))?;
        self.notifier
            .notify()
            .map_err(|e| TransportError::io(&self.service_name, "notify", e))?;
        Ok(reached)
    }

    /// Shared memory the publisher's samples take, bytes (estimate, see
    /// [`Qos::shared_memory_bytes`]).
    pub(crate) fn shared_memory_bytes(&self) -> u64 {
        self.qos.shared_memory_bytes(
            self.max_len * std::mem::size_of::<P>(),
            std::mem::size_of::<H>(),
        )
    }
}

/// Says what the cleanup before creating node `node` removed, if anything
/// (the wire crate, which does the cleanup, logs nothing).
pub(crate) fn log_cleanup(node: &str, report: CleanupReport) {
    if report.removed > 0 || report.failed > 0 {
        tracing::info!(
            node = %node,
            removed = report.removed,
            failed = report.failed,
            "removed stale iceoryx2 resources of dead processes"
        );
    }
    if report.failed > 0 {
        tracing::warn!(
            node = %node,
            failed = report.failed,
            "could not remove dead iceoryx2 nodes (another user's, or an error iceoryx2 did not explain)"
        );
    }
}

/// A user header that carries a sequence number and its send time.
pub(crate) trait Stamped {
    /// Sets both just before the send.
    fn stamp(&mut self, sequence: u64, publish_ns: u64);
}

macro_rules! impl_stamped {
    ($($header:ty),*) => {$(
        impl Stamped for $header {
            fn stamp(&mut self, sequence: u64, publish_ns: u64) {
                self.sequence = sequence;
                self.publish_ns = publish_ns;
            }
        }
    )*};
}

impl_stamped!(
    hydraview_wire::FusedHeader,
    hydraview_wire::PointsHeader,
    hydraview_wire::ViewHeader
);
