//! Typed errors of the server.

use std::net::SocketAddr;

/// Errors from starting or running a [`Server`](crate::Server).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The listening socket could not be bound (port in use, no permission,
    /// address not local).
    #[error("cannot bind the Foxglove WebSocket server to {addr}: {source}")]
    Bind {
        /// The address that was asked for.
        addr: SocketAddr,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The server's own tokio runtime or its thread could not be created.
    #[error("cannot start the Foxglove WebSocket server runtime: {0}")]
    Runtime(#[source] std::io::Error),
}
