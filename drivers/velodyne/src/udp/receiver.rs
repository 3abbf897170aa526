//! The batched UDP receiver: `recvmmsg`, kernel receive timestamps, the
//! kernel drop counter and a source-address filter.

use std::io;
use std::mem::{size_of, MaybeUninit};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, RawFd};

use socket2::Socket;

use super::batch::{Batch, Meta};
use super::host_clock::{monotonic_ns, timespec_ns, RealtimeOffset};
use super::{ReceiverBuilder, UdpError};
use crate::point::MonoNs;

/// How often the realtime−monotonic offset is re-measured.
const OFFSET_REFRESH_NS: u64 = 1_000_000_000;
/// Room for an `SCM_TIMESTAMPNS` and an `SO_RXQ_OVFL` message, with slack
/// for anything else the kernel adds.
const CONTROL_LEN: usize = 128;

/// Control-message buffer, aligned for `cmsghdr`.
#[derive(Clone, Copy)]
#[repr(C, align(8))]
struct Control([u8; CONTROL_LEN]);

/// Counters since the receiver was built.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    /// `recvmmsg` calls that returned at least one datagram (accepted or
    /// not).
    pub batches: u64,
    /// Datagrams handed out.
    pub received: u64,
    /// Datagrams dropped by the source filter.
    pub foreign: u64,
    /// Datagrams the kernel dropped because the receive buffer was full
    /// (`SO_RXQ_OVFL`). The kernel reports it with the next datagram that
    /// gets queued, so drops show up one datagram late.
    pub kernel_drops: u64,
    /// Datagrams longer than the slot size, dropped.
    pub truncated: u64,
    /// Datagrams stamped from the kernel's receive timestamp.
    pub kernel_timestamps: u64,
    /// Datagrams stamped with `clock_gettime` after `recvmmsg` returned.
    pub fallback_timestamps: u64,
}

/// A bound UDP socket receiving Velodyne packets in batches.
///
/// Bind one receiver per port ([`super::DATA_PORT`],
/// [`super::POSITION_PORT`]). Buffers are allocated once, at build time;
/// receiving allocates nothing.
pub struct Receiver {
    socket: Socket,
    local_addr: SocketAddr,
    granted_recv_buffer: usize,
    nonblocking: bool,
    source_filter: Option<IpAddr>,
    slot: usize,
    buffers: Vec<u8>,
    addrs: Vec<libc::sockaddr_storage>,
    controls: Vec<Control>,
    iovecs: Vec<libc::iovec>,
    headers: Vec<libc::mmsghdr>,
    meta: Vec<Meta>,
    offset: RealtimeOffset,
    /// The latest arrival time handed out: arrivals never go back, even
    /// when a re-measured realtime offset comes out a few ns lower.
    last_arrival_ns: MonoNs,
    stats: ReceiverStats,
}

// SAFETY: the raw pointers inside `iovecs` and `headers` only ever point
// into buffers owned by this same value (`buffers`, `addrs`, `controls`,
// `iovecs`), are re-pointed before every `recvmmsg` call and are never
// dereferenced outside `&mut self` methods, so moving the receiver to
// another thread moves everything they refer to along with it.
unsafe impl Send for Receiver {}

impl std::fmt::Debug for Receiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Receiver")
            .field("local_addr", &self.local_addr)
            .field("granted_recv_buffer", &self.granted_recv_buffer)
            .field("batch", &self.headers.len())
            .field("slot", &self.slot)
            .field("source_filter", &self.source_filter)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Receiver {
    /// Starts building a receiver.
    pub fn builder() -> ReceiverBuilder {
        ReceiverBuilder::default()
    }

    /// Wraps a configured, bound socket and allocates the batch buffers.
    pub(super) fn from_socket(
        socket: Socket,
        local_addr: SocketAddr,
        granted_recv_buffer: usize,
        config: &ReceiverBuilder,
    ) -> Receiver {
        let n = config.batch;
        Receiver {
            socket,
            local_addr,
            granted_recv_buffer,
            nonblocking: config.nonblocking,
            source_filter: config.source_filter,
            slot: config.max_datagram,
            buffers: vec![0; n * config.max_datagram],
            // SAFETY: all-zero bytes are a valid sockaddr_storage (family
            // AF_UNSPEC), msghdr (null pointers, zero lengths) and mmsghdr.
            addrs: vec![unsafe { MaybeUninit::zeroed().assume_init() }; n],
            controls: vec![Control([0; CONTROL_LEN]); n],
            iovecs: vec![
                libc::iovec {
                    iov_base: std::ptr::null_mut(),
                    iov_len: 0,
                };
                n
            ],
            // SAFETY: as above.
            headers: vec![unsafe { MaybeUninit::zeroed().assume_init() }; n],
            meta: Vec::with_capacity(n),
            offset: RealtimeOffset::sample(),
            last_arrival_ns: 0,
            stats: ReceiverStats::default(),
        }
    }

    /// The bound address (with the actual port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// `SO_RCVBUF` as the kernel reports it after configuration. Linux
    /// doubles the requested value to account for its bookkeeping, so this
    /// is the kernel's budget, not payload bytes.
    pub fn recv_buffer(&self) -> usize {
        self.granted_recv_buffer
    }

    /// Counters since the receiver was built.
    pub fn stats(&self) -> ReceiverStats {
        self.stats
    }

    /// The realtime−monotonic offset in use for kernel timestamps.
    pub fn realtime_offset(&self) -> RealtimeOffset {
        self.offset
    }

    /// Receives up to one batch of datagrams.
    ///
    /// Blocking mode waits for the first datagram (up to the read timeout)
    /// and then takes whatever else is already queued without waiting.
    /// `EINTR` is retried, and a batch in which every datagram was dropped
    /// (foreign, oversize) is followed by another receive, so an empty
    /// batch always means the queue is empty: the timeout passed, or in
    /// nonblocking mode `EAGAIN` (the cue to clear `AsyncFd` readiness).
    pub fn recv_batch(&mut self) -> Result<Batch<'_>, UdpError> {
        self.meta.clear();
        while self.meta.is_empty() {
            let n = self.receive()?;
            if n == 0 {
                break;
            }
            let fallback_ns = monotonic_ns();
            if fallback_ns.saturating_sub(self.offset.sampled_at) >= OFFSET_REFRESH_NS {
                self.offset = RealtimeOffset::sample();
            }
            self.stats.batches += 1;
            for i in 0..n {
                self.collect(i, fallback_ns);
            }
        }
        Ok(Batch {
            buffers: &self.buffers,
            slot: self.slot,
            meta: &self.meta,
        })
    }

    /// The batch the last [`recv_batch`](Self::recv_batch) returned.
    pub fn last_batch(&self) -> Batch<'_> {
        Batch {
            buffers: &self.buffers,
            slot: self.slot,
            meta: &self.meta,
        }
    }

    /// Whether the socket is in nonblocking mode.
    pub fn is_nonblocking(&self) -> bool {
        self.nonblocking
    }

    /// Points the headers at the buffers and calls `recvmmsg`.
    fn receive(&mut self) -> Result<usize, UdpError> {
        let n = self.headers.len();
        for i in 0..n {
            self.iovecs[i] = libc::iovec {
                iov_base: self.buffers[i * self.slot..].as_mut_ptr().cast(),
                iov_len: self.slot,
            };
            let h = &mut self.headers[i];
            h.msg_len = 0;
            h.msg_hdr.msg_name = (&mut self.addrs[i] as *mut libc::sockaddr_storage).cast();
            h.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            h.msg_hdr.msg_iov = &mut self.iovecs[i];
            h.msg_hdr.msg_iovlen = 1;
            h.msg_hdr.msg_control = self.controls[i].0.as_mut_ptr().cast();
            h.msg_hdr.msg_controllen = CONTROL_LEN as _;
            h.msg_hdr.msg_flags = 0;
        }
        // Blocking: wait for one, then drain what is queued. Nonblocking
        // sockets never wait anyway.
        let flags = if self.nonblocking {
            0
        } else {
            libc::MSG_WAITFORONE
        };
        loop {
            // SAFETY: `headers` holds `n` initialised mmsghdr whose name,
            // iovec and control pointers point into `addrs`, `iovecs`,
            // `buffers` and `controls` with the lengths given; all of them
            // are owned by `self`, live across the call and are not
            // otherwise borrowed while the kernel writes to them.
            let rc = unsafe {
                libc::recvmmsg(
                    self.socket.as_raw_fd(),
                    self.headers.as_mut_ptr(),
                    n as libc::c_uint,
                    flags,
                    std::ptr::null_mut(),
                )
            };
            if rc >= 0 {
                return Ok(rc as usize);
            }
            let err = io::Error::last_os_error();
            match err.kind() {
                io::ErrorKind::Interrupted => continue,
                io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => return Ok(0),
                _ => {
                    return Err(UdpError::Recv {
                        addr: self.local_addr,
                        source: err,
                    })
                }
            }
        }
    }

    /// Reads the `i`-th message's control data and address, filters it and
    /// records it in `meta`.
    fn collect(&mut self, i: usize, fallback_ns: MonoNs) {
        let h = &self.headers[i];
        let mut kernel_realtime = None;
        // SAFETY: `h.msg_hdr` was filled in by recvmmsg: msg_control points
        // to `controls[i]` and msg_controllen is the length the kernel
        // wrote, so CMSG_FIRSTHDR / CMSG_NXTHDR stay inside that buffer.
        // Payloads are read with read_unaligned since CMSG_DATA need not be
        // aligned for the payload type.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&h.msg_hdr);
            while !c.is_null() {
                let level = (*c).cmsg_level;
                let kind = (*c).cmsg_type;
                let data = libc::CMSG_DATA(c);
                let len = (*c).cmsg_len as usize;
                let header = libc::CMSG_LEN(0) as usize;
                if level == libc::SOL_SOCKET {
                    if kind == libc::SCM_TIMESTAMPNS && len >= header + size_of::<libc::timespec>()
                    {
                        let ts: libc::timespec = std::ptr::read_unaligned(data.cast());
                        kernel_realtime = Some(timespec_ns(&ts));
                    } else if kind == libc::SO_RXQ_OVFL && len >= header + size_of::<u32>() {
                        let drops: u32 = std::ptr::read_unaligned(data.cast());
                        self.stats.kernel_drops = self.stats.kernel_drops.max(u64::from(drops));
                    }
                }
                c = libc::CMSG_NXTHDR(&h.msg_hdr, c);
            }
        }
        if h.msg_hdr.msg_flags & libc::MSG_TRUNC != 0 {
            self.stats.truncated += 1;
            return;
        }
        let Some(src) = socket_addr(&self.addrs[i]) else {
            // Not an IP peer: cannot happen on an AF_INET/AF_INET6 socket.
            return;
        };
        if let Some(want) = self.source_filter {
            if src.ip() != want {
                self.stats.foreign += 1;
                return;
            }
        }
        let kernel_mono = kernel_realtime.and_then(|r| self.offset.to_monotonic(r));
        let (arrival_ns, kernel_timestamp) = match kernel_mono {
            Some(t) => {
                self.stats.kernel_timestamps += 1;
                (t, true)
            }
            None => {
                self.stats.fallback_timestamps += 1;
                (fallback_ns, false)
            }
        };
        // The offset is re-measured every second with a few tens of ns of
        // uncertainty, and a fallback stamp is taken after the kernel's:
        // either could put a datagram before the one received ahead of it.
        let arrival_ns = arrival_ns.max(self.last_arrival_ns);
        self.last_arrival_ns = arrival_ns;
        self.stats.received += 1;
        self.meta.push(Meta {
            slot: i,
            len: h.msg_len as usize,
            src,
            arrival_ns,
            kernel_timestamp,
        });
    }
}

impl AsRawFd for Receiver {
    fn as_raw_fd(&self) -> RawFd {
        self.socket.as_raw_fd()
    }
}

impl AsFd for Receiver {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.socket.as_fd()
    }
}

/// The peer address the kernel wrote into `storage`.
fn socket_addr(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match libc::c_int::from(storage.ss_family) {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in, and
            // sockaddr_storage is sized and aligned for every sockaddr.
            let a: &libc::sockaddr_in = unsafe { &*(storage as *const _ as *const _) };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: as above, for sockaddr_in6.
            let a: &libc::sockaddr_in6 = unsafe { &*(storage as *const _ as *const _) };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                u32::from_be(a.sin6_flowinfo),
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
}
