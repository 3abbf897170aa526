//! The receiver as a tokio input: waits for the socket to be readable
//! (epoll through tokio's `AsyncFd`), then drains what is queued with one
//! `recvmmsg`, exactly as the blocking receiver does.

use tokio::io::unix::AsyncFd;

use super::{Batch, Receiver, UdpError};

/// A nonblocking [`Receiver`] registered with the tokio reactor.
pub struct AsyncReceiver {
    fd: AsyncFd<Receiver>,
}

impl std::fmt::Debug for AsyncReceiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AsyncReceiver")
            .field("receiver", self.fd.get_ref())
            .finish()
    }
}

impl AsyncReceiver {
    /// Registers `receiver`, which must have been built
    /// [`nonblocking`](super::ReceiverBuilder::nonblocking), with the
    /// current tokio runtime.
    pub fn new(receiver: Receiver) -> Result<AsyncReceiver, UdpError> {
        let addr = receiver.local_addr();
        if !receiver.is_nonblocking() {
            return Err(UdpError::Config {
                addr: Some(addr),
                detail: "an async receiver needs a nonblocking socket".to_owned(),
            });
        }
        // SAFETY: the receiver owns its socket's file descriptor and never
        // closes or replaces it while it lives; the `AsyncFd` owns the
        // receiver, so the descriptor stays valid and registered for as
        // long as the registration exists, and is deregistered before the
        // receiver (and its socket) is dropped.
        let fd = unsafe { AsyncFd::register(receiver) }.map_err(|e| UdpError::Setup {
            addr,
            step: "register with the tokio reactor",
            source: e.into_parts().1,
        })?;
        Ok(AsyncReceiver { fd })
    }

    /// Waits until datagrams are queued and receives them: never an empty
    /// batch. Cancel-safe: nothing is received until the socket is
    /// readable, and nothing is awaited after.
    pub async fn recv_batch(&mut self) -> Result<Batch<'_>, UdpError> {
        let addr = self.fd.get_ref().local_addr();
        loop {
            let mut guard = self
                .fd
                .readable_mut()
                .await
                .map_err(|source| UdpError::Recv { addr, source })?;
            if guard.get_inner_mut().recv_batch()?.is_empty() {
                // EAGAIN: the readiness was stale.
                guard.clear_ready();
                continue;
            }
            break;
        }
        Ok(self.fd.get_ref().last_batch())
    }

    /// The receiver, for its address and counters.
    pub fn get_ref(&self) -> &Receiver {
        self.fd.get_ref()
    }
}
