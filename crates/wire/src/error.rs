//! Errors of the transport, each naming the service and the operation.
//! Publishers (in the daemon) and subscribers (here) share them.

/// Any iceoryx2 error, boxed: their types differ per operation and are all
/// plain enums.
type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The iceoryx2 node could not be created (permissions on
    /// `/dev/shm` or `/tmp/iceoryx2`, a bad node name).
    #[error("iceoryx2 node `{node}`: {source}")]
    Node {
        /// The node name.
        node: String,
        /// The iceoryx2 error.
        source: Cause,
    },
    /// A service name iceoryx2 rejects.
    #[error("service name `{service}`: {source}")]
    ServiceName {
        /// The name.
        service: String,
        /// The iceoryx2 error.
        source: Cause,
    },
    /// Creating or opening a service failed (e.g. it exists with other
    /// QoS or header type, or there is no publisher yet).
    #[error("service `{service}`: {op} failed: {source}")]
    Service {
        /// The service.
        service: String,
        /// `open`, `create` or `open_or_create`, and of which pattern.
        op: &'static str,
        /// The iceoryx2 error.
        source: Cause,
    },
    /// Creating a port failed (too many subscribers, out of memory).
    #[error("service `{service}`: creating the {port} failed: {source}")]
    Port {
        /// The service.
        service: String,
        /// publisher, subscriber, notifier or listener.
        port: &'static str,
        /// The iceoryx2 error.
        source: Cause,
    },
    /// A loan, send, receive, notify or wait failed.
    #[error("service `{service}`: {op} failed: {source}")]
    Io {
        /// The service.
        service: String,
        /// The operation.
        op: &'static str,
        /// The iceoryx2 error.
        source: Cause,
    },
    /// A layout the header cannot describe.
    #[error("service `{service}`: layout has {cameras} cameras × {layers} layers; the header holds at most {max_cameras} × {max_layers}")]
    LayoutTooLarge {
        /// The service.
        service: String,
        /// Cameras asked for.
        cameras: usize,
        /// Layers per camera asked for.
        layers: usize,
        /// Header camera slots.
        max_cameras: usize,
        /// Header layer slots.
        max_layers: usize,
    },
    /// A builder was asked to create without a required setting.
    #[error("{what}: `{setting}` was not set")]
    Missing {
        /// The builder.
        what: &'static str,
        /// The setting.
        setting: &'static str,
    },
    /// An index or count outside what the publisher was created for.
    #[error("service `{service}`: {what} {value} is out of range (limit {limit})")]
    OutOfRange {
        /// The service.
        service: String,
        /// What was out of range.
        what: &'static str,
        /// The value given.
        value: usize,
        /// The limit.
        limit: usize,
    },
    /// The iceoryx2 config file could not be used (unreadable, not
    /// iceoryx2's TOML, or a second, different choice in one process).
    #[error("iceoryx2 config {}: {reason}", path.display())]
    Iceoryx2Config {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// A wrong layout view of a loaned payload.
    #[error("service `{service}`: {source}")]
    Layout {
        /// The service.
        service: String,
        /// The layout error.
        source: crate::layout::LayoutError,
    },
}

impl TransportError {
    /// [`TransportError::Io`] of `op` on `service`.
    pub fn io(
        service: &str,
        op: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        TransportError::Io {
            service: service.to_owned(),
            op,
            source: Box::new(source),
        }
    }

    /// [`TransportError::Port`]: creating a `port` of `service` failed.
    pub fn port(
        service: &str,
        port: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        TransportError::Port {
            service: service.to_owned(),
            port,
            source: Box::new(source),
        }
    }

    /// [`TransportError::Service`]: `op` on `service` failed.
    pub fn service(
        service: &str,
        op: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        TransportError::Service {
            service: service.to_owned(),
            op,
            source: Box::new(source),
        }
    }
}
