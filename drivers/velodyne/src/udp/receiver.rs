//! The batched UDP receiver: `recvmmsg`, kernel receive timestamps, the
//! kernel drop counter and a source-address filter.

use std::io;
use std::mem::{size_of, MaybeUninit};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, RawFd};
use std::time::Duration;

use socket2::{Domain, Protocol, Socket, Type};

use super::host_clock::{monotonic_ns, timespec_ns, RealtimeOffset};
use super::UdpError;
use crate::point::MonoNs;

/// Default receive buffer asked of the kernel: about 6,900 data packets,
/// over half a second of a VLP-16 in dual-return mode.
pub const DEFAULT_RECV_BUFFER: usize = 8 << 20;
/// Default datagrams per `recvmmsg` call.
pub const DEFAULT_BATCH: usize = 32;
/// Default slot size: the largest payload accepted. Velodyne packets are
/// 1206 and 512 bytes; anything bigger is not from the sensor.
pub const DEFAULT_MAX_DATAGRAM: usize = 2048;
/// How often the realtime−monotonic offset is re-measured.
const OFFSET_REFRESH_NS: u64 = 1_000_000_000;
/// Room for an `SCM_TIMESTAMPNS` and an `SO_RXQ_OVFL` message, with slack
/// for anything else the kernel adds.
const CONTROL_LEN: usize = 128;

/// Builds a [`Receiver`]; every option has a default except the address.
#[derive(Clone, Debug)]
pub struct ReceiverBuilder {
    bind: Option<SocketAddr>,
    recv_buffer: usize,
    batch: usize,
    max_datagram: usize,
    source_filter: Option<IpAddr>,
    nonblocking: bool,
    read_timeout: Option<Duration>,
    reuse_address: bool,
}

impl Default for ReceiverBuilder {
    fn default() -> Self {
        ReceiverBuilder {
            bind: None,
            recv_buffer: DEFAULT_RECV_BUFFER,
            batch: DEFAULT_BATCH,
            max_datagram: DEFAULT_MAX_DATAGRAM,
            source_filter: None,
            nonblocking: false,
            read_timeout: None,
            reuse_address: false,
        }
    }
}

impl ReceiverBuilder {
    /// The local address to bind, e.g. `0.0.0.0:2368` (the sensor sends to
    /// broadcast by default) or `127.0.0.1:0` in tests.
    pub fn bind(mut self, addr: SocketAddr) -> Self {
        self.bind = Some(addr);
        self
    }

    /// `SO_RCVBUF` to ask for, bytes (default 8 MiB). If `rmem_max` caps
    /// it and the process has `CAP_NET_ADMIN`, `SO_RCVBUFFORCE` is tried;
    /// [`Receiver::recv_buffer`] reports what the kernel granted.
    pub fn recv_buffer(mut self, bytes: usize) -> Self {
        self.recv_buffer = bytes;
        self
    }

    /// Datagrams fetched per `recvmmsg` call (default 32, 1..=1024).
    pub fn batch(mut self, n: usize) -> Self {
        self.batch = n;
        self
    }

    /// Largest payload kept (default 2048 bytes, 1..=65535); longer
    /// datagrams are counted as truncated and dropped.
    pub fn max_datagram(mut self, bytes: usize) -> Self {
        self.max_datagram = bytes;
        self
    }

    /// Accept datagrams only from this address; others are dropped and
    /// counted as `foreign`.
    pub fn source_filter(mut self, source: Option<IpAddr>) -> Self {
        self.source_filter = source;
        self
    }

    /// Nonblocking mode: [`Receiver::recv_batch`] returns an empty batch
    /// when nothing is queued (for use under `AsyncFd` / epoll).
    pub fn nonblocking(mut self, nonblocking: bool) -> Self {
        self.nonblocking = nonblocking;
        self
    }

    /// In blocking mode, give up waiting after this long and return an
    /// empty batch (`None`, the default, waits forever).
    pub fn read_timeout(mut self, timeout: Option<Duration>) -> Self {
        self.read_timeout = timeout;
        self
    }

    /// `SO_REUSEADDR`, to share the port with another listener such as a
    /// capture tool (default off).
    pub fn reuse_address(mut self, reuse: bool) -> Self {
        self.reuse_address = reuse;
        self
    }

    /// Creates, configures and binds the socket.
    pub fn build(self) -> Result<Receiver, UdpError> {
        let Some(addr) = self.bind else {
            return Err(UdpError::Config {
                addr: None,
                detail: "no bind address given".into(),
            });
        };
        let config_err = |detail: String| UdpError::Config {
            addr: Some(addr),
            detail,
        };
        if !(1..=1024).contains(&self.batch) {
            return Err(config_err(format!("batch {} not in 1..=1024", self.batch)));
        }
        if !(1..=65_535).contains(&self.max_datagram) {
            return Err(config_err(format!(
                "max datagram {} not in 1..=65535",
                self.max_datagram
            )));
        }
        let step =
            |step: &'static str| move |source: io::Error| UdpError::Setup { addr, step, source };

        let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))
            .map_err(step("create socket"))?;
        if self.reuse_address {
            socket
                .set_reuse_address(true)
                .map_err(step("set SO_REUSEADDR"))?;
        }
        socket
            .set_recv_buffer_size(self.recv_buffer)
            .map_err(step("set SO_RCVBUF"))?;
        let mut granted = socket.recv_buffer_size().map_err(step("read SO_RCVBUF"))?;
        // Linux grants twice the request (the other half pays for its
        // bookkeeping), capped at twice net.core.rmem_max. Privileged
        // processes may exceed the cap; failure (EPERM) just leaves the
        // capped size.
        if granted < self.recv_buffer.saturating_mul(2) {
            let _ = set_int_option(&socket, libc::SO_RCVBUFFORCE, clamp_int(self.recv_buffer));
            granted = socket.recv_buffer_size().map_err(step("read SO_RCVBUF"))?;
        }
        set_int_option(&socket, libc::SO_TIMESTAMPNS, 1).map_err(step("enable SO_TIMESTAMPNS"))?;
        set_int_option(&socket, libc::SO_RXQ_OVFL, 1).map_err(step("enable SO_RXQ_OVFL"))?;
        socket
            .set_nonblocking(self.nonblocking)
            .map_err(step("set O_NONBLOCK"))?;
        if !self.nonblocking {
            socket
                .set_read_timeout(self.read_timeout)
                .map_err(step("set SO_RCVTIMEO"))?;
        }
        socket.bind(&addr.into()).map_err(step("bind"))?;
        let local_addr = socket
            .local_addr()
            .map_err(step("read local address"))?
            .as_socket()
            .unwrap_or(addr);

        let n = self.batch;
        Ok(Receiver {
            socket,
            local_addr,
            granted_recv_buffer: granted,
            nonblocking: self.nonblocking,
            source_filter: self.source_filter,
            slot: self.max_datagram,
            buffers: vec![0; n * self.max_datagram],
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
            stats: ReceiverStats::default(),
        })
    }
}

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

/// Per-datagram bookkeeping of the last batch.
#[derive(Clone, Copy, Debug)]
struct Meta {
    slot: usize,
    len: usize,
    src: SocketAddr,
    arrival_ns: MonoNs,
    kernel_timestamp: bool,
}

/// One received datagram, borrowing the receiver's buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received<'a> {
    /// The UDP payload.
    pub payload: &'a [u8],
    /// Who sent it.
    pub src: SocketAddr,
    /// Arrival time on CLOCK_MONOTONIC, ns.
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
    buffers: &'a [u8],
    slot: usize,
    meta: &'a [Meta],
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

fn set_int_option(socket: &Socket, name: libc::c_int, value: libc::c_int) -> io::Result<()> {
    // SAFETY: the option value is a live c_int and its exact size is
    // passed; the fd is owned by `socket` for the duration of the call.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            name,
            (&value as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

fn clamp_int(v: usize) -> libc::c_int {
    libc::c_int::try_from(v).unwrap_or(libc::c_int::MAX)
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
