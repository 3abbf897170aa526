//! The driver's whole receive path as one sans-IO state machine: data packet
//! and its arrival time in, scans on the host clock out.
//!
//! It composes the [`Decoder`], the [`ClockMapper`] and the
//! [`ScanAssembler`], and keeps the counters an operator needs: what was
//! received, what was malformed and why. Whoever owns the socket (the CLI's
//! `listen`, the daemon's pipeline, a replay) feeds it; it reads no clock.

use crate::clock::{ClockConfig, ClockError, ClockMapper, Mapping};
use crate::decode::{DecodeError, Decoder, DecoderConfig};
use crate::model::Model;
use crate::packet::PacketInfo;
use crate::point::{MonoNs, Point};
use crate::scan::{Scan, ScanAssembler, ScanConfig, ScanConfigError};

/// Configuration of a [`LidarStream`].
#[derive(Clone, Debug, Default)]
pub struct StreamConfig {
    /// Packet decoding.
    pub decoder: DecoderConfig,
    /// Device-to-host clock mapping.
    pub clock: ClockConfig,
    /// Scan cutting.
    pub scan: ScanConfig,
}

/// Why a packet was dropped.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The packet did not decode.
    #[error("malformed data packet: {0}")]
    Decode(#[from] DecodeError),
    /// Its timestamp could not be mapped.
    #[error("data packet timestamp: {0}")]
    Clock(#[from] ClockError),
}

/// Counters of a [`LidarStream`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Data packets fed.
    pub packets: u64,
    /// Packets decoded and assembled.
    pub decoded: u64,
    /// Packets dropped because they did not decode (any [`DecodeError`]).
    pub malformed: u64,
    /// Of those, packets of the wrong length.
    pub wrong_length: u64,
    /// Of those, packets from an unknown product or return mode.
    pub unknown_product: u64,
    /// Packets whose product id names a known model other than the one
    /// configured ([`DecoderConfig::model`]): the wrong sensor, or the wrong
    /// rig file. They are decoded as the configured model all the same, so
    /// this counts no drop (one later dropped for its timestamp is counted
    /// here too). An id naming no known model is never counted here.
    pub product_mismatch: u64,
    /// Packets whose timestamp could not be mapped.
    pub bad_timestamp: u64,
    /// Points decoded.
    pub points: u64,
}

/// A packet whose product id contradicts the configured model (see
/// [`StreamStats::product_mismatch`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProductMismatch {
    /// The product-id byte the packet carried.
    pub product_id: u8,
    /// The model that id names.
    pub reported: Model,
    /// The configured model the packet was decoded as.
    pub configured: Model,
}

/// Decoder + clock mapper + scan assembler.
pub struct LidarStream {
    decoder: Decoder,
    clock: ClockMapper,
    assembler: ScanAssembler,
    points: Vec<Point>,
    stats: StreamStats,
    last_mapping: Option<Mapping>,
    last_product_mismatch: Option<ProductMismatch>,
}

impl LidarStream {
    /// A stream with `config`.
    pub fn new(config: StreamConfig) -> Result<LidarStream, ScanConfigError> {
        Ok(LidarStream {
            decoder: Decoder::new(config.decoder),
            clock: ClockMapper::new(config.clock),
            assembler: ScanAssembler::new(config.scan)?,
            points: Vec::with_capacity(384),
            stats: StreamStats::default(),
            last_mapping: None,
            last_product_mismatch: None,
        })
    }

    /// Feeds one data packet that arrived at `arrival_ns` (host monotonic).
    /// A packet that fails is counted and dropped; the stream goes on.
    pub fn push(&mut self, packet: &[u8], arrival_ns: MonoNs) -> Result<PacketInfo, StreamError> {
        self.stats.packets += 1;
        let info = match self.decoder.peek(packet) {
            Ok(info) => info,
            Err(e) => return Err(self.count_decode_error(e)),
        };
        if let Some(reported) = info.product_mismatch() {
            self.stats.product_mismatch += 1;
            self.last_product_mismatch = Some(ProductMismatch {
                product_id: info.product_id,
                reported,
                configured: info.model,
            });
        }
        let mapping = match self.clock.observe(info.toh_us, arrival_ns) {
            Ok(m) => m,
            Err(e) => {
                self.stats.bad_timestamp += 1;
                return Err(e.into());
            }
        };
        self.points.clear();
        if let Err(e) = self
            .decoder
            .decode(packet, mapping.mono_ns, &mut self.points)
        {
            return Err(self.count_decode_error(e));
        }
        self.last_mapping = Some(mapping);
        self.stats.decoded += 1;
        self.stats.points += self.points.len() as u64;
        self.assembler.push(&info, &self.points);
        Ok(info)
    }

    fn count_decode_error(&mut self, e: DecodeError) -> StreamError {
        self.stats.malformed += 1;
        match e {
            DecodeError::Length { .. } => self.stats.wrong_length += 1,
            DecodeError::UnknownProduct { .. } | DecodeError::ReturnMode { .. } => {
                self.stats.unknown_product += 1
            }
            _ => {}
        }
        e.into()
    }

    /// The next finished scan, if any.
    pub fn poll_scan(&mut self) -> Option<Scan> {
        self.assembler.poll_scan()
    }

    /// Hands a scan's buffer back for reuse.
    pub fn recycle(&mut self, scan: Scan) {
        self.assembler.recycle(scan);
    }

    /// Ends the stream: the open scan is queued, flagged incomplete.
    pub fn flush(&mut self) {
        self.assembler.flush();
    }

    /// The scan assembler (sectors, its counters).
    pub fn assembler(&mut self) -> &mut ScanAssembler {
        &mut self.assembler
    }

    /// The clock mapper.
    pub fn clock(&self) -> &ClockMapper {
        &self.clock
    }

    /// The mapping of the newest decoded packet.
    pub fn last_mapping(&self) -> Option<&Mapping> {
        self.last_mapping.as_ref()
    }

    /// The newest packet whose product id contradicted the configured
    /// model, for a message naming both (the count is in
    /// [`StreamStats::product_mismatch`]).
    pub fn last_product_mismatch(&self) -> Option<ProductMismatch> {
        self.last_product_mismatch
    }

    /// Counters.
    pub fn stats(&self) -> &StreamStats {
        &self.stats
    }
}
