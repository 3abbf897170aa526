//! The subscriber side of one service: open it (waiting for the publisher
//! to create it), sleep on its event service, hand out samples. Typed
//! frames on top of this live in [`crate::subscribe`].

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{Node, ServiceName, ZeroCopySend};
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::node::{open_node, CleanupReport, NodeOptions};
use crate::{monotonic_now_ns, IpcService, TransportError};

/// How often a subscriber retries opening a service that does not exist
/// yet: short against a 100 ms scan period, long against the cost of an
/// open attempt (a directory scan).
const OPEN_RETRY: Duration = Duration::from_millis(20);

/// Builder of a [`RawSubscriber`].
#[derive(Clone, Debug)]
pub struct RawSubscriberBuilder {
    service: String,
    node: NodeOptions,
    open_timeout: Duration,
}

/// A subscriber of `[P]` samples with user header `H`, and the listener
/// of the service's events.
pub struct RawSubscriber<P, H>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    service: String,
    cleanup: CleanupReport,
    // Ports first: they are dropped before the services and the node.
    listener: Listener<IpcService>,
    subscriber: Subscriber<IpcService, [P], H>,
    _event: event::PortFactory<IpcService>,
    _service: publish_subscribe::PortFactory<IpcService, [P], H>,
    node: Node<IpcService>,
}

/// A received sample, still in shared memory; dropping it releases it.
pub struct RawSample<P, H>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    sample: Sample<IpcService, [P], H>,
    received_ns: u64,
}

impl RawSubscriberBuilder {
    /// A subscriber of `service` (full name, e.g. `hydraview/fused`).
    pub fn new(service: &str) -> Self {
        RawSubscriberBuilder {
            service: service.to_owned(),
            node: NodeOptions {
                name: "hydraview-subscriber".to_owned(),
                handle_signals: true,
            },
            open_timeout: Duration::ZERO,
        }
    }

    /// The iceoryx2 node name.
    pub fn node_name(mut self, name: &str) -> Self {
        self.node.name = name.to_owned();
        self
    }

    /// Whether iceoryx2 catches SIGINT/SIGTERM (default on: a viewer then
    /// stops cleanly on Ctrl-C, see [`RawSubscriber::termination_requested`]).
    pub fn handle_signals(mut self, on: bool) -> Self {
        self.node.handle_signals = on;
        self
    }

    /// How long to wait for the publisher to create the service (default
    /// 0: fail at once).
    pub fn open_timeout(mut self, timeout: Duration) -> Self {
        self.open_timeout = timeout;
        self
    }

    /// Cleans up dead nodes, opens the service and its event service, and
    /// creates the subscriber and listener.
    pub fn create<P, H>(self) -> Result<RawSubscriber<P, H>, TransportError>
    where
        P: Debug + ZeroCopySend + 'static,
        H: Debug + ZeroCopySend + 'static,
    {
        let (node, cleanup) = open_node(&self.node)?;
        let name = ServiceName::new(&self.service).map_err(|e| TransportError::ServiceName {
            service: self.service.clone(),
            source: Box::new(e),
        })?;
        let deadline = Instant::now() + self.open_timeout;
        let service = loop {
            match node
                .service_builder(&name)
                .publish_subscribe::<[P]>()
                .user_header::<H>()
                .open()
            {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => {
                    return Err(TransportError::service(
                        &self.service,
                        "publish-subscribe open",
                        e,
                    ))
                }
                Err(_) => std::thread::sleep(OPEN_RETRY),
            }
        };
        let event = loop {
            match node.service_builder(&name).event().open() {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => {
                    return Err(TransportError::service(&self.service, "event open", e))
                }
                Err(_) => std::thread::sleep(OPEN_RETRY),
            }
        };
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| TransportError::port(&self.service, "subscriber", e))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| TransportError::port(&self.service, "listener", e))?;
        Ok(RawSubscriber {
            service: self.service,
            cleanup,
            listener,
            subscriber,
            _event: event,
            _service: service,
            node,
        })
    }
}

impl<P, H> RawSubscriber<P, H>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    /// The next sample if one is queued, without blocking.
    pub fn try_receive(&self) -> Result<Option<RawSample<P, H>>, TransportError> {
        let got = self
            .subscriber
            .receive()
            .map_err(|e| TransportError::io(&self.service, "receive", e))?;
        Ok(got.map(|sample| RawSample {
            sample,
            received_ns: monotonic_now_ns(),
        }))
    }

    /// The next sample, sleeping on the event service up to `timeout`;
    /// `None` when none came (or a termination signal arrived, with
    /// signal handling on).
    pub fn wait(&self, timeout: Duration) -> Result<Option<RawSample<P, H>>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_receive()? {
                return Ok(Some(s));
            }
            let now = Instant::now();
            if now >= deadline || self.termination_requested() {
                return Ok(None);
            }
            // Events are counted, not queued per sample: one wake-up may
            // stand for several samples, and a wake-up may come from a
            // notifier's arrival; the loop re-checks the queue either way.
            self.listener
                .timed_wait(|_| {}, deadline - now)
                .map_err(|e| TransportError::io(&self.service, "event wait", e))?;
        }
    }

    /// Whether SIGINT or SIGTERM arrived (only with signal handling on).
    pub fn termination_requested(&self) -> bool {
        self.node.wait(Duration::ZERO).is_err()
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// What the cleanup at creation removed.
    pub fn cleanup_report(&self) -> CleanupReport {
        self.cleanup
    }
}

impl<P, H> RawSample<P, H>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    /// The user header.
    pub fn header(&self) -> &H {
        self.sample.user_header()
    }

    /// The payload, in shared memory.
    pub fn payload(&self) -> &[P] {
        self.sample.payload()
    }

    /// CLOCK_MONOTONIC ns when this process took the sample.
    pub fn received_ns(&self) -> u64 {
        self.received_ns
    }
}
