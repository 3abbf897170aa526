//! Live UDP input: a batched receiver for the sensor's data and position
//! ports, stamping each datagram with its CLOCK_MONOTONIC arrival time.
//!
//! Linux only (`recvmmsg`, `SO_TIMESTAMPNS`, `SO_RXQ_OVFL`). The receiver is
//! a plain file descriptor: block on it in a thread, or (feature `tokio`)
//! await it as an [`AsyncReceiver`].

#[cfg(feature = "tokio")]
mod async_receiver;
mod batch;
mod builder;
mod host_clock;
mod receiver;

use std::net::SocketAddr;

#[cfg(feature = "tokio")]
pub use async_receiver::AsyncReceiver;
pub use batch::{Batch, OwnedReceived, Received};
pub use builder::{ReceiverBuilder, DEFAULT_BATCH, DEFAULT_MAX_DATAGRAM, DEFAULT_RECV_BUFFER};
pub use host_clock::{monotonic_ns, realtime_ns, RealtimeOffset};
pub use receiver::{Receiver, ReceiverStats};

/// The port data packets (1206 bytes) are sent to.
pub const DATA_PORT: u16 = 2368;
/// The port position packets (512 bytes) are sent to.
pub const POSITION_PORT: u16 = 8308;

/// Why a receiver could not be built or could not receive.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UdpError {
    /// A builder option is out of range.
    #[error("UDP receiver{}: {detail}", .addr.map(|a| format!(" on {a}")).unwrap_or_default())]
    Config {
        /// The bind address, when one was given.
        addr: Option<SocketAddr>,
        /// What is wrong.
        detail: String,
    },
    /// A socket set-up step failed.
    #[error("UDP receiver on {addr}: {step} failed: {source}")]
    Setup {
        /// The bind address.
        addr: SocketAddr,
        /// The failing step ("bind", "set SO_RCVBUF", ...).
        step: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// `recvmmsg` failed with something other than a timeout or `EINTR`.
    #[error("UDP receiver on {addr}: recvmmsg failed: {source}")]
    Recv {
        /// The bound address.
        addr: SocketAddr,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}
