//! What one receive hands out: borrowed datagrams with their arrival times.

use std::net::SocketAddr;

use crate::point::MonoNs;

/// Per-datagram bookkeeping of the last batch.
#[derive(Clone, Copy, Debug)]
pub(super) struct Meta {
    pub(super) slot: usize,
    pub(super) len: usize,
    pub(super) src: SocketAddr,
    pub(super) arrival_ns: MonoNs,
    pub(super) kernel_timestamp: bool,
}

/// One received datagram, borrowing the receiver's buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received<'a> {
    /// The UDP payload.
    pub payload: &'a [u8],
    /// Who sent it.
    pub src: SocketAddr,
    /// Arrival time on CLOCK_MONOTONIC, ns; never earlier than the
    /// previous datagram's of the same receiver.
    pub arrival_ns: MonoNs,
    /// Whether `arrival_ns` is the kernel's receive timestamp (true) or a
    /// clock read after `recvmmsg` returned (false: later, by up to the
    /// time the datagram waited in the queue).
    pub kernel_timestamp: bool,
}

impl Received<'_> {
    /// Copies the payload out, to send the datagram to another thread.
    pub fn to_owned(&self) -> OwnedReceived {
        OwnedReceived {
            payload: self.payload.to_vec(),
            src: self.src,
            arrival_ns: self.arrival_ns,
            kernel_timestamp: self.kernel_timestamp,
        }
    }
}

/// A [`Received`] owning its payload.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OwnedReceived {
    /// See [`Received::payload`].
    pub payload: Vec<u8>,
    /// See [`Received::src`].
    pub src: SocketAddr,
    /// See [`Received::arrival_ns`].
    pub arrival_ns: MonoNs,
    /// See [`Received::kernel_timestamp`].
    pub kernel_timestamp: bool,
}

/// The datagrams of one `recvmmsg` call that passed the filters, in
/// arrival order; valid until the next receive.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    pub(super) buffers: &'a [u8],
    pub(super) slot: usize,
    pub(super) meta: &'a [Meta],
}

impl<'a> Batch<'a> {
    /// Number of datagrams.
    pub fn len(&self) -> usize {
        self.meta.len()
    }

    /// Whether nothing was received (timeout, or nothing queued in
    /// nonblocking mode, or everything was filtered).
    pub fn is_empty(&self) -> bool {
        self.meta.is_empty()
    }

    /// The `i`-th datagram.
    pub fn get(&self, i: usize) -> Option<Received<'a>> {
        let m = self.meta.get(i)?;
        let start = m.slot * self.slot;
        Some(Received {
            payload: &self.buffers[start..start + m.len],
            src: m.src,
            arrival_ns: m.arrival_ns,
            kernel_timestamp: m.kernel_timestamp,
        })
    }

    /// The datagrams in arrival order.
    pub fn iter(&self) -> impl Iterator<Item = Received<'a>> + '_ {
        (0..self.len()).filter_map(|i| self.get(i))
    }
}
