//! LiDAR fault injection for tests and the soak command: takes a capture's
//! data packets and mutates them the way a real network and sensor do
//! (loss, reordering, duplicates, a wrong product id, device time stepping
//! back, the top-of-hour rollover, a sensor reboot), reporting exactly how
//! many packets each fault touched so a test can check that the pipeline
//! counted every one.
//!
//! Pure: packets in, packets out, randomness from a seeded [`FaultRng`].

#![warn(missing_docs)]

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::Path;

use velodyne::packet::{DATA_PACKET_LEN, PRODUCT_ID_OFFSET, TIMESTAMP_OFFSET};
use velodyne::pcap::{PcapWriteError, PcapWriter};

/// Microseconds in an hour: the device clock wraps there.
pub const HOUR_US: u32 = 3_600_000_000;

/// One data packet and its capture time.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TimedPacket {
    /// Capture time, ns.
    pub ts_ns: u64,
    /// UDP payload.
    pub payload: Vec<u8>,
}

/// A small, seeded generator (xorshift64*): reproducible faults without a
/// dependency.
#[derive(Clone, Debug)]
pub struct FaultRng(u64);

impl FaultRng {
    /// A generator from `seed` (0 is remapped: xorshift has no zero state).
    pub fn new(seed: u64) -> FaultRng {
        FaultRng((seed ^ 0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[0, n)` (0 when `n` is 0).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            0
        } else {
            self.next_u64() % n
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    /// `len` random bytes.
    pub fn bytes(&mut self, len: usize) -> Vec<u8> {
        (0..len).map(|_| self.next_u64() as u8).collect()
    }
}

/// One kind of fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// Each packet is dropped with this probability.
    Loss(f64),
    /// This many random adjacent pairs are swapped.
    Reorder(usize),
    /// This many random packets are sent twice in a row.
    Duplicate(usize),
    /// This many random packets get an unknown product id.
    WrongProduct(usize),
    /// From packet `at` on, the device time is `by_us` earlier (the sensor
    /// clock stepped back; capture times go on).
    TimeBackwards {
        /// First packet affected.
        at: usize,
        /// Step, µs.
        by_us: u32,
    },
    /// The device time is shifted so that the top of the hour falls in
    /// the middle of the capture.
    HourRollover,
    /// At packet `at` the sensor goes silent for `gap_ns` and comes back
    /// with its device clock restarted near zero.
    Reboot {
        /// First packet after the reboot.
        at: usize,
        /// Silence, ns.
        gap_ns: u64,
    },
}

/// The device time of a data packet.
pub fn toh_us(payload: &[u8]) -> Option<u32> {
    let b = payload.get(TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// Sets the device time of a data packet (no-op on a short one).
pub fn set_toh_us(payload: &mut [u8], us: u32) {
    if let Some(b) = payload.get_mut(TIMESTAMP_OFFSET..TIMESTAMP_OFFSET + 4) {
        b.copy_from_slice(&us.to_le_bytes());
    }
}

fn shift_toh(p: &mut TimedPacket, delta_us: i64) {
    if let Some(t) = toh_us(&p.payload) {
        let shifted = (i64::from(t) + delta_us).rem_euclid(i64::from(HOUR_US)) as u32;
        set_toh_us(&mut p.payload, shifted);
    }
}

/// Applies one to three faults chosen at random to `packets` (each
/// chosen for the capture as the previous ones left it); returns each
/// fault's name, as the soak reports it, and the packets it touched.
pub fn apply_random(
    packets: &mut Vec<TimedPacket>,
    rng: &mut FaultRng,
) -> Vec<(&'static str, u64)> {
    (0..1 + rng.below(3))
        .map(|_| {
            let (name, fault) = random_fault(packets.len(), rng);
            (name, apply(packets, fault, rng))
        })
        .collect()
}

/// One fault chosen at random for a capture of `packets` packets.
fn random_fault(packets: usize, rng: &mut FaultRng) -> (&'static str, Fault) {
    let n = packets as u64;
    match rng.below(7) {
        0 => ("loss 20%", Fault::Loss(0.2)),
        1 => ("reorder", Fault::Reorder(1 + rng.below(40) as usize)),
        2 => ("duplicate", Fault::Duplicate(1 + rng.below(40) as usize)),
        3 => (
            "wrong product id",
            Fault::WrongProduct(1 + rng.below(40) as usize),
        ),
        4 => (
            "time backwards",
            Fault::TimeBackwards {
                at: rng.below(n) as usize,
                by_us: 1_000 + rng.below(2_000_000) as u32,
            },
        ),
        5 => ("hour rollover", Fault::HourRollover),
        _ => (
            "sensor reboot",
            Fault::Reboot {
                at: rng.below(n) as usize,
                gap_ns: 100_000_000 + rng.below(900_000_000),
            },
        ),
    }
}

/// Applies `fault` to `packets`; returns how many packets it touched
/// (dropped, swapped pairs, duplicated, relabelled, or time-shifted).
pub fn apply(packets: &mut Vec<TimedPacket>, fault: Fault, rng: &mut FaultRng) -> u64 {
    match fault {
        Fault::Loss(p) => {
            let before = packets.len();
            packets.retain(|_| !rng.chance(p));
            (before - packets.len()) as u64
        }
        Fault::Reorder(n) => {
            let picks = distinct_picks(packets.len().saturating_sub(1), n, 3, rng);
            for &i in &picks {
                // Payloads swap, capture times stay: the later packet
                // simply arrives first.
                let (a, b) = packets.split_at_mut(i + 1);
                std::mem::swap(&mut a[i].payload, &mut b[0].payload);
            }
            picks.len() as u64
        }
        Fault::Duplicate(n) => {
            let mut picks = distinct_picks(packets.len(), n, 2, rng);
            picks.sort_unstable_by(|a, b| b.cmp(a));
            for &i in &picks {
                let mut copy = packets[i].clone();
                copy.ts_ns += 1_000;
                packets.insert(i + 1, copy);
            }
            picks.len() as u64
        }
        Fault::WrongProduct(n) => {
            let picks = distinct_picks(packets.len(), n, 1, rng);
            for &i in &picks {
                if let Some(b) = packets[i].payload.get_mut(PRODUCT_ID_OFFSET) {
                    *b = 0x7E;
                }
            }
            picks.len() as u64
        }
        Fault::TimeBackwards { at, by_us } => {
            let mut n = 0;
            for p in packets.iter_mut().skip(at) {
                shift_toh(p, -i64::from(by_us));
                n += 1;
            }
            n
        }
        Fault::HourRollover => {
            let Some(mid) = packets
                .get(packets.len() / 2)
                .and_then(|p| toh_us(&p.payload))
            else {
                return 0;
            };
            let delta = i64::from(HOUR_US) - i64::from(mid);
            for p in packets.iter_mut() {
                shift_toh(p, delta);
            }
            packets.len() as u64
        }
        Fault::Reboot { at, gap_ns } => {
            let Some(first) = packets.get(at).and_then(|p| toh_us(&p.payload)) else {
                return 0;
            };
            // Back after the silence with the clock restarted: 1 ms in.
            let delta = 1_000 - i64::from(first);
            let mut n = 0;
            for p in packets.iter_mut().skip(at) {
                p.ts_ns += gap_ns;
                shift_toh(p, delta);
                n += 1;
            }
            n
        }
    }
}

/// Up to `n` distinct indices in `[0, len)`, at least `spacing` apart so
/// that two faults never touch the same packet (which would make the
/// expected counts ambiguous).
fn distinct_picks(len: usize, n: usize, spacing: usize, rng: &mut FaultRng) -> Vec<usize> {
    let mut picks: Vec<usize> = Vec::with_capacity(n);
    let mut tries = 0;
    while picks.len() < n && tries < n * 50 + 100 {
        tries += 1;
        let i = rng.below(len as u64) as usize;
        if picks.iter().all(|&p| p.abs_diff(i) >= spacing) {
            picks.push(i);
        }
    }
    picks.sort_unstable();
    picks
}

/// The data packets (1206-byte payloads with a capture time) of a capture.
pub fn read_data_packets(path: &Path) -> Result<Vec<TimedPacket>, velodyne::pcap::PcapError> {
    Ok(velodyne::pcap::read_udp_file(path)?
        .into_iter()
        .filter(|d| d.payload.len() == DATA_PACKET_LEN)
        .filter_map(|d| {
            d.ts_ns.map(|ts_ns| TimedPacket {
                ts_ns,
                payload: d.payload,
            })
        })
        .collect())
}

/// Writes `packets` as a pcap from the sensor's factory address to port 2368.
pub fn write_pcap(path: &Path, packets: &[TimedPacket]) -> Result<(), PcapWriteError> {
    let file = std::fs::File::create(path)
        .map_err(|source| PcapWriteError::Write { record: 0, source })?;
    let mut w = PcapWriter::new(std::io::BufWriter::new(file))?;
    let src = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 201), 2368);
    let dst = SocketAddrV4::new(Ipv4Addr::new(255, 255, 255, 255), 2368);
    for p in packets {
        w.write_udp(p.ts_ns, src, dst, &p.payload)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packets(n: usize) -> Vec<TimedPacket> {
        (0..n)
            .map(|i| {
                let mut payload = vec![0u8; DATA_PACKET_LEN];
                set_toh_us(&mut payload, 1_000_000 + i as u32 * 1_327);
                TimedPacket {
                    ts_ns: i as u64 * 1_327_000,
                    payload,
                }
            })
            .collect()
    }

    #[test]
    fn random_faults_are_one_to_three_and_reproducible() {
        let (mut a, mut b) = (packets(500), packets(500));
        let (mut ra, mut rb) = (FaultRng::new(7), FaultRng::new(7));
        let mut counts = std::collections::BTreeSet::new();
        for _ in 0..40 {
            let fa = apply_random(&mut a, &mut ra);
            assert_eq!(fa, apply_random(&mut b, &mut rb), "same seed, same faults");
            assert!((1..=3).contains(&fa.len()), "{fa:?}");
            counts.insert(fa.len());
        }
        assert_eq!(a, b);
        assert_eq!(
            counts.len(),
            3,
            "every count drawn in 40 rounds: {counts:?}"
        );
    }

    #[test]
    fn counts_match_what_was_done() {
        let mut rng = FaultRng::new(7);
        let mut p = packets(1000);
        let lost = apply(&mut p, Fault::Loss(0.2), &mut rng);
        assert_eq!(p.len() as u64, 1000 - lost);
        assert!((150..250).contains(&lost), "lost {lost}");
        let dup = apply(&mut p, Fault::Duplicate(10), &mut rng);
        assert_eq!(dup, 10);
        assert_eq!(p.len() as u64, 1000 - lost + 10);
        let before: Vec<u32> = p.iter().filter_map(|q| toh_us(&q.payload)).collect();
        let swaps = apply(&mut p, Fault::Reorder(5), &mut rng);
        let after: Vec<u32> = p.iter().filter_map(|q| toh_us(&q.payload)).collect();
        let moved = before.iter().zip(&after).filter(|(a, b)| a != b).count();
        assert_eq!(moved as u64, swaps * 2);
    }

    #[test]
    fn rollover_lands_mid_capture_and_reboot_restarts_the_clock() {
        let mut rng = FaultRng::new(1);
        let mut p = packets(100);
        apply(&mut p, Fault::HourRollover, &mut rng);
        assert_eq!(toh_us(&p[50].payload), Some(0));
        assert!(toh_us(&p[49].payload).is_some_and(|t| t > HOUR_US - 2_000));
        let mut p = packets(100);
        let ts40 = p[40].ts_ns;
        apply(
            &mut p,
            Fault::Reboot {
                at: 40,
                gap_ns: 2_000_000_000,
            },
            &mut rng,
        );
        assert_eq!(toh_us(&p[40].payload), Some(1_000));
        assert_eq!(p[40].ts_ns, ts40 + 2_000_000_000);
    }
}
