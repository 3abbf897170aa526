//! Replaying a capture over UDP as the sensor would send it.
//!
//! [`Pacer`] is the pure core: from each datagram's capture time, the rate
//! and the start instant it computes when the datagram is due, loop after
//! loop. [`replay_capture`] is the thin sender around it: a std
//! [`UdpSocket`] that sleeps until each datagram is due.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::packet::DATA_PACKET_LEN;
use crate::pcap::{Datagram, OwnedDatagram};
use crate::point::MonoNs;
use crate::udp::{monotonic_ns, DATA_PORT, POSITION_PORT};

/// Payload length of a position packet.
pub const POSITION_PACKET_LEN: usize = 512;

/// How fast to replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    /// Send everything as fast as the socket takes it.
    Unpaced,
    /// Capture time divided by this factor: 1.0 real time, 2.0 twice as
    /// fast, 0.5 half speed.
    Scaled(f64),
}

impl Rate {
    /// The CLI form: `0` is as fast as possible, any other positive finite
    /// number a speed factor.
    pub fn new(factor: f64) -> Result<Rate, ReplayError> {
        if factor == 0.0 {
            Ok(Rate::Unpaced)
        } else if factor.is_finite() && factor > 0.0 {
            Ok(Rate::Scaled(factor))
        } else {
            Err(ReplayError::BadRate { rate: factor })
        }
    }
}

/// How many times to go through the capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loops {
    /// This many passes (0 sends nothing).
    Count(u64),
    /// Until stopped.
    Forever,
}

/// The capture times that pacing needs: first, last and how many.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CaptureSpan {
    /// Earliest capture time, ns.
    pub first_ns: u64,
    /// Latest capture time, ns.
    pub last_ns: u64,
    /// Datagrams that have a capture time.
    pub timed: u64,
}

impl CaptureSpan {
    /// The span of the given capture times; `None` when none is known.
    pub fn of(times: impl IntoIterator<Item = Option<u64>>) -> Option<CaptureSpan> {
        times
            .into_iter()
            .flatten()
            .fold(None, |span, t| Some(CaptureSpan::extended(span, t)))
    }

    /// The span of a capture file's datagrams (`None`: none has a time).
    pub fn of_file(
        path: impl AsRef<std::path::Path>,
    ) -> Result<Option<CaptureSpan>, crate::pcap::PcapError> {
        let datagrams = crate::pcap::read_udp_file(path)?;
        Ok(CaptureSpan::of(datagrams.iter().map(|d| d.ts_ns)))
    }

    /// Last minus first capture time, ns.
    pub fn duration_ns(&self) -> u64 {
        self.last_ns - self.first_ns
    }

    /// `span` grown by one capture time `t` (a span of `t` alone when
    /// `None`), for captures read one datagram at a time.
    pub fn extended(span: Option<CaptureSpan>, t: u64) -> CaptureSpan {
        match span {
            None => CaptureSpan {
                first_ns: t,
                last_ns: t,
                timed: 1,
            },
            Some(s) => CaptureSpan {
                first_ns: s.first_ns.min(t),
                last_ns: s.last_ns.max(t),
                timed: s.timed + 1,
            },
        }
    }

    /// Mean gap between consecutive datagrams (0 for a single one).
    pub fn mean_gap_ns(&self) -> u64 {
        match self.timed {
            0 | 1 => 0,
            n => (self.last_ns - self.first_ns) / (n - 1),
        }
    }

    /// Capture time one loop takes: the span plus one mean gap, so the
    /// first datagram of the next loop follows the last one as the capture's
    /// datagrams follow each other.
    pub fn loop_period_ns(&self) -> u64 {
        (self.last_ns - self.first_ns).saturating_add(self.mean_gap_ns())
    }
}

/// When each datagram of a replay is due, sans-IO.
///
/// Due times never decrease: a datagram without a capture time, or one
/// captured before its predecessor, is due together with the previous one.
#[derive(Clone, Debug)]
pub struct Pacer {
    span: Option<CaptureSpan>,
    rate: Rate,
    start_ns: MonoNs,
    last_due: MonoNs,
}

impl Pacer {
    /// A pacer for a capture with `span`, starting at `start_ns`: the
    /// earliest datagram of loop 0 is due then.
    pub fn new(span: Option<CaptureSpan>, rate: Rate, start_ns: MonoNs) -> Pacer {
        Pacer {
            span,
            rate,
            start_ns,
            last_due: start_ns,
        }
    }

    /// A pacer for `datagrams`.
    pub fn for_datagrams(datagrams: &[OwnedDatagram], rate: Rate, start_ns: MonoNs) -> Pacer {
        Pacer::new(
            CaptureSpan::of(datagrams.iter().map(|d| d.ts_ns)),
            rate,
            start_ns,
        )
    }

    /// The due time of the datagram captured at `capture_ns`, in pass
    /// `loop_index` (from 0). Call in send order.
    pub fn due(&mut self, loop_index: u64, capture_ns: Option<u64>) -> MonoNs {
        let (Rate::Scaled(factor), Some(span), Some(t)) = (self.rate, self.span, capture_ns) else {
            return self.last_due;
        };
        let capture_offset = u128::from(loop_index) * u128::from(span.loop_period_ns())
            + u128::from(t.saturating_sub(span.first_ns));
        // f64 keeps 53 bits: exact to the nanosecond for 104 days of replay.
        let wall_offset = capture_offset as f64 / factor;
        // `as` saturates on overflow, and a factor > 0 keeps it positive.
        let due = self.start_ns.saturating_add(wall_offset as u64);
        self.last_due = self.last_due.max(due);
        self.last_due
    }
}

/// Which destination a captured datagram goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PacketKind {
    /// A data packet: port 2368 at either end, or 1206 bytes.
    Data,
    /// A position packet: port 8308 at either end, or 512 bytes.
    Position,
    /// Anything else in the capture.
    Other,
}

impl PacketKind {
    /// Classifies one captured datagram.
    pub fn of(d: &Datagram<'_>) -> PacketKind {
        let ports = [d.src.port(), d.dst.port()];
        if ports.contains(&DATA_PORT) || d.payload.len() == DATA_PACKET_LEN {
            PacketKind::Data
        } else if ports.contains(&POSITION_PORT) || d.payload.len() == POSITION_PACKET_LEN {
            PacketKind::Position
        } else {
            PacketKind::Other
        }
    }
}

/// Where the replay sends each kind; `None` drops that kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplayTargets {
    /// Destination of data packets.
    pub data: Option<SocketAddr>,
    /// Destination of position packets.
    pub position: Option<SocketAddr>,
}

impl ReplayTargets {
    /// Data packets to `to`, position packets dropped.
    pub fn data_only(to: SocketAddr) -> Self {
        ReplayTargets {
            data: Some(to),
            position: None,
        }
    }

    /// Data packets to `to`, position packets to the same host at
    /// `to.port() + 5940`, which maps the sensor's 2368 to 8308 and keeps
    /// the two apart when `to` uses another port.
    pub fn with_position(to: SocketAddr) -> Result<Self, ReplayError> {
        let offset = POSITION_PORT - DATA_PORT;
        let port = to
            .port()
            .checked_add(offset)
            .ok_or(ReplayError::PortOverflow { port: to.port() })?;
        Ok(ReplayTargets {
            data: Some(to),
            position: Some(SocketAddr::new(to.ip(), port)),
        })
    }
}

/// How to replay.
#[derive(Clone, Copy, Debug)]
pub struct ReplayOptions {
    /// Pacing.
    pub rate: Rate,
    /// Passes through the capture.
    pub loops: Loops,
    /// Destinations.
    pub targets: ReplayTargets,
    /// Local address to send from; `None` picks an ephemeral port on the
    /// unspecified address of the targets' family.
    pub bind: Option<SocketAddr>,
}

/// What a replay sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Data packets sent, over all loops.
    pub data_sent: u64,
    /// Position packets sent.
    pub position_sent: u64,
    /// Datagrams not sent because their kind has no destination (other
    /// traffic, or position packets without a position target).
    pub skipped: u64,
    /// Passes completed.
    pub loops_completed: u64,
    /// Monotonic time from the start to the last send, ns.
    pub elapsed_ns: u64,
    /// Worst lateness of a send against its due time, ns: how well the
    /// pacing kept up.
    pub max_late_ns: u64,
}

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The rate is negative, NaN or infinite.
    #[error("replay rate {rate} is not 0 (as fast as possible) or a positive speed factor")]
    BadRate {
        /// The rate given.
        rate: f64,
    },
    /// The data port is too high to derive the position port from.
    #[error("data port {port} + 5940 does not fit a UDP port for position packets")]
    PortOverflow {
        /// The data port.
        port: u16,
    },
    /// The sending socket could not be set up.
    #[error("replay socket on {addr}: {step} failed: {source}")]
    Socket {
        /// The local address.
        addr: SocketAddr,
        /// "bind" or "enable SO_BROADCAST".
        step: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A send failed.
    #[error("sending datagram {index} (capture offset {offset}) to {to}: {source}")]
    Send {
        /// The destination.
        to: SocketAddr,
        /// Index of the datagram in the capture.
        index: usize,
        /// Byte offset of its record in the capture.
        offset: u64,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Longest single sleep, so a stop request is noticed within this.
const MAX_SLEEP: Duration = Duration::from_millis(50);

/// Sends `datagrams` to the targets, paced by their capture times, until
/// the loops are done or `stop` is set. Reads the monotonic clock and
/// sleeps; everything about timing is decided by [`Pacer`].
pub fn replay_capture(
    datagrams: &[OwnedDatagram],
    options: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<ReplayStats, ReplayError> {
    let socket = bind_socket(options)?;
    let start = monotonic_ns();
    let mut pacer = Pacer::for_datagrams(datagrams, options.rate, start);
    let mut stats = ReplayStats::default();
    let mut pass = 0u64;
    while !datagrams.is_empty() && !stop.load(Ordering::Relaxed) {
        if let Loops::Count(n) = options.loops {
            if pass >= n {
                break;
            }
        }
        for (index, d) in datagrams.iter().enumerate() {
            if stop.load(Ordering::Relaxed) {
                stats.elapsed_ns = monotonic_ns() - start;
                return Ok(stats);
            }
            let kind = PacketKind::of(&d.as_datagram());
            let target = match kind {
                PacketKind::Data => options.targets.data,
                PacketKind::Position => options.targets.position,
                PacketKind::Other => None,
            };
            let Some(to) = target else {
                stats.skipped += 1;
                continue;
            };
            let due = pacer.due(pass, d.ts_ns);
            if !sleep_until(due, stop) {
                break;
            }
            socket
                .send_to(&d.payload, to)
                .map_err(|source| ReplayError::Send {
                    to,
                    index,
                    offset: d.offset,
                    source,
                })?;
            stats.max_late_ns = stats.max_late_ns.max(monotonic_ns().saturating_sub(due));
            match kind {
                PacketKind::Data => stats.data_sent += 1,
                PacketKind::Position => stats.position_sent += 1,
                PacketKind::Other => {}
            }
        }
        if !stop.load(Ordering::Relaxed) {
            stats.loops_completed += 1;
        }
        pass += 1;
    }
    stats.elapsed_ns = monotonic_ns() - start;
    Ok(stats)
}

fn bind_socket(options: &ReplayOptions) -> Result<UdpSocket, ReplayError> {
    let v6 = options
        .targets
        .data
        .or(options.targets.position)
        .is_some_and(|a| a.is_ipv6());
    let unspecified = if v6 {
        IpAddr::V6(Ipv6Addr::UNSPECIFIED)
    } else {
        IpAddr::V4(Ipv4Addr::UNSPECIFIED)
    };
    let addr = options.bind.unwrap_or(SocketAddr::new(unspecified, 0));
    let socket = UdpSocket::bind(addr).map_err(|source| ReplayError::Socket {
        addr,
        step: "bind",
        source,
    })?;
    if !v6 {
        // The sensor sends to 255.255.255.255 by default; allow replaying
        // the same way.
        socket
            .set_broadcast(true)
            .map_err(|source| ReplayError::Socket {
                addr,
                step: "enable SO_BROADCAST",
                source,
            })?;
    }
    Ok(socket)
}

/// Sleeps until monotonic time `due`; false if stopped meanwhile.
fn sleep_until(due: MonoNs, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = monotonic_ns();
        if now >= due {
            return true;
        }
        std::thread::sleep(Duration::from_nanos(due - now).min(MAX_SLEEP));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_span_of_a_capture_file() {
        let path = std::env::temp_dir().join(format!("hv-span-{}.pcap", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut w = crate::pcap::PcapWriter::new(std::io::BufWriter::new(file)).unwrap();
        let (a, b) = (
            "10.0.0.1:2368".parse().unwrap(),
            "10.0.0.2:2368".parse().unwrap(),
        );
        for t in [5 * MS, 2 * MS, 9 * MS] {
            w.write_udp(t, a, b, b"x").unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let got = CaptureSpan::of_file(&path).unwrap().unwrap();
        assert_eq!((got.first_ns, got.last_ns, got.timed), (2 * MS, 9 * MS, 3));
        assert_eq!(got.duration_ns(), 7 * MS);
        let _ = std::fs::remove_file(&path);
        assert!(
            CaptureSpan::of_file(&path).is_err(),
            "a missing file is an error"
        );
    }

    fn span(times: &[u64]) -> Option<CaptureSpan> {
        CaptureSpan::of(times.iter().map(|&t| Some(t)))
    }

    #[test]
    fn real_time_keeps_gaps_and_scaling_divides_them() {
        let times = [10 * MS, 11 * MS, 14 * MS];
        let mut p = Pacer::new(span(&times), Rate::Scaled(1.0), 1_000);
        let due: Vec<_> = times.iter().map(|&t| p.due(0, Some(t))).collect();
        assert_eq!(due, vec![1_000, 1_000 + MS, 1_000 + 4 * MS]);
        let mut p = Pacer::new(span(&times), Rate::Scaled(2.0), 0);
        let due: Vec<_> = times.iter().map(|&t| p.due(0, Some(t))).collect();
        assert_eq!(due, vec![0, MS / 2, 2 * MS]);
    }

    #[test]
    fn unpaced_is_all_due_at_start() {
        let times = [0, 5 * MS, 9 * MS];
        let mut p = Pacer::new(span(&times), Rate::Unpaced, 77);
        for l in 0..3 {
            for &t in &times {
                assert_eq!(p.due(l, Some(t)), 77);
            }
        }
    }

    #[test]
    fn loops_continue_one_mean_gap_after_the_last() {
        // Span 4 ms over 3 datagrams: mean gap 2 ms, loop period 6 ms.
        let times = [0, MS, 4 * MS];
        let s = span(&times).unwrap();
        assert_eq!((s.mean_gap_ns(), s.loop_period_ns()), (2 * MS, 6 * MS));
        let mut p = Pacer::new(Some(s), Rate::Scaled(1.0), 0);
        let mut due = vec![];
        for l in 0..3 {
            for &t in &times {
                due.push(p.due(l, Some(t)) / MS);
            }
        }
        assert_eq!(due, vec![0, 1, 4, 6, 7, 10, 12, 13, 16]);
    }

    #[test]
    fn missing_and_backward_times_follow_the_previous() {
        let mut p = Pacer::new(span(&[5 * MS, 8 * MS]), Rate::Scaled(1.0), 0);
        assert_eq!(p.due(0, None), 0);
        assert_eq!(p.due(0, Some(8 * MS)), 3 * MS);
        assert_eq!(p.due(0, None), 3 * MS);
        assert_eq!(p.due(0, Some(5 * MS)), 3 * MS);
        let mut p = Pacer::new(None, Rate::Scaled(1.0), 9);
        assert_eq!(p.due(4, None), 9);
        assert_eq!(CaptureSpan::of([None, None]), None);
    }

    #[test]
    fn extreme_values_saturate() {
        let s = span(&[0, u64::MAX]).unwrap();
        let mut p = Pacer::new(Some(s), Rate::Scaled(1e-9), 1);
        assert_eq!(p.due(u64::MAX, Some(u64::MAX)), u64::MAX);
    }

    #[test]
    fn rate_parsing() {
        assert_eq!(Rate::new(0.0).unwrap(), Rate::Unpaced);
        assert_eq!(Rate::new(2.5).unwrap(), Rate::Scaled(2.5));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(Rate::new(bad), Err(ReplayError::BadRate { .. })));
        }
    }

    #[test]
    fn targets_and_kinds() {
        let t = ReplayTargets::with_position("127.0.0.1:2368".parse().unwrap()).unwrap();
        assert_eq!(t.position, Some("127.0.0.1:8308".parse().unwrap()));
        let t = ReplayTargets::with_position("10.0.0.1:40000".parse().unwrap()).unwrap();
        assert_eq!(t.position, Some("10.0.0.1:45940".parse().unwrap()));
        assert!(matches!(
            ReplayTargets::with_position("10.0.0.1:65000".parse().unwrap()),
            Err(ReplayError::PortOverflow { port: 65000 })
        ));
        let d = |src: &str, dst: &str, len: usize| OwnedDatagram {
            ts_ns: None,
            src: src.parse().unwrap(),
            dst: dst.parse().unwrap(),
            payload: vec![0; len],
            offset: 0,
        };
        let kind = |o: OwnedDatagram| PacketKind::of(&o.as_datagram());
        assert_eq!(kind(d("1.1.1.1:2368", "2.2.2.2:9", 10)), PacketKind::Data);
        assert_eq!(kind(d("1.1.1.1:9", "2.2.2.2:2368", 10)), PacketKind::Data);
        assert_eq!(kind(d("1.1.1.1:9", "2.2.2.2:9", 1206)), PacketKind::Data);
        assert_eq!(
            kind(d("1.1.1.1:8308", "2.2.2.2:9", 10)),
            PacketKind::Position
        );
        assert_eq!(kind(d("1.1.1.1:9", "2.2.2.2:9", 512)), PacketKind::Position);
        assert_eq!(kind(d("1.1.1.1:53", "2.2.2.2:53", 100)), PacketKind::Other);
    }
}
