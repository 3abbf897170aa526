//! Socket set-up of the receiver: every option, the step that can fail.

use std::io;
use std::mem::size_of;
use std::net::{IpAddr, SocketAddr};
use std::os::fd::AsRawFd;
use std::time::Duration;

use socket2::{Domain, Protocol, Socket, Type};

use super::{Receiver, UdpError};

/// Default receive buffer asked of the kernel. Linux books 2–4 KiB per
/// queued 1206-byte packet (depending on the NIC driver) against twice
/// this, so it holds some 4,000–8,000 data packets: seconds of a VLP-16
/// even in dual-return mode (1,508 packets/s), ample for a stalled reader
/// to catch up.
pub const DEFAULT_RECV_BUFFER: usize = 8 << 20;
/// Default datagrams per `recvmmsg` call.
pub const DEFAULT_BATCH: usize = 32;
/// Default slot size: the largest payload accepted. Velodyne packets are
/// 1206 and 512 bytes; anything bigger is not from the sensor.
pub const DEFAULT_MAX_DATAGRAM: usize = 2048;

/// Builds a [`Receiver`]; every option has a default except the address.
#[derive(Clone, Debug)]
pub struct ReceiverBuilder {
    pub(super) bind: Option<SocketAddr>,
    pub(super) recv_buffer: usize,
    pub(super) batch: usize,
    pub(super) max_datagram: usize,
    pub(super) source_filter: Option<IpAddr>,
    pub(super) nonblocking: bool,
    pub(super) read_timeout: Option<Duration>,
    pub(super) reuse_address: bool,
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

        Ok(Receiver::from_socket(socket, local_addr, granted, &self))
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
