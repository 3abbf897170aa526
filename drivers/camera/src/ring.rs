//! A per-camera ring of the last K raw (still compressed) frames.
//!
//! The capture task pushes every frame; the synchronizer lists the stamps, picks one and
//! decodes only that one. A plain mutex is enough: a push holds it for one `memcpy` of a
//! ~60 KB JPEG (microseconds), readers for a list of K stamps or one copy. Slot buffers are
//! reused, so after the first lap a push allocates nothing unless a frame is larger than any
//! that slot held before.

use std::sync::{Mutex, MutexGuard};

use tokio::sync::watch;

use crate::decode::{decode_frame_into, DecodeError};
use crate::frame::{FrameMeta, Stamp};

struct Slot {
    meta: Option<FrameMeta>,
    bytes: Vec<u8>,
}

struct Inner {
    slots: Vec<Slot>,
    /// Index of the slot the next push overwrites (the oldest when full).
    head: usize,
    len: usize,
}

/// Why a frame could not be decoded out of the ring.
#[derive(Debug, thiserror::Error)]
pub enum RingDecodeError {
    /// The frame was overwritten (or never stored).
    #[error("frame {seq} is not in the ring (overwritten or never captured)")]
    Missing {
        /// The sequence number asked for.
        seq: u64,
    },
    /// The bytes did not decode.
    #[error("frame {seq}: {source}")]
    Decode {
        /// The frame.
        seq: u64,
        /// Why.
        source: DecodeError,
    },
}

/// The last K frames of one camera.
pub struct FrameRing {
    inner: Mutex<Inner>,
    capacity: usize,
    latest: watch::Sender<Option<Stamp>>,
}

impl std::fmt::Debug for FrameRing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameRing")
            .field("capacity", &self.capacity)
            .field("len", &self.len())
            .finish()
    }
}

impl FrameRing {
    /// A ring of `capacity` frames (at least 1), each slot preallocated to `frame_bytes`
    /// (a generous JPEG size, or width × height × 2 for YUYV).
    pub fn new(capacity: usize, frame_bytes: usize) -> Self {
        let capacity = capacity.max(1);
        let slots = (0..capacity)
            .map(|_| Slot {
                meta: None,
                bytes: Vec::with_capacity(frame_bytes),
            })
            .collect();
        Self {
            inner: Mutex::new(Inner {
                slots,
                head: 0,
                len: 0,
            }),
            capacity,
            latest: watch::channel(None).0,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock cannot leave a slot half-valid in a way that matters
        // (meta is written after the bytes), so a poisoned lock is still usable.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// K.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.lock().len
    }

    /// No frame yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Store a frame, overwriting the oldest when full.
    pub fn push(&self, meta: FrameMeta, bytes: &[u8]) {
        {
            let mut inner = self.lock();
            let head = inner.head;
            let slot = &mut inner.slots[head];
            slot.meta = None;
            slot.bytes.clear();
            slot.bytes.extend_from_slice(bytes);
            slot.meta = Some(FrameMeta {
                len: bytes.len(),
                ..meta
            });
            inner.head = (head + 1) % self.capacity;
            inner.len = (inner.len + 1).min(self.capacity);
        }
        self.latest.send_replace(Some(Stamp {
            seq: meta.seq,
            time_ns: meta.time_ns,
        }));
    }

    /// Drop every frame (e.g. the camera was reopened with another mode).
    pub fn clear(&self) {
        let mut inner = self.lock();
        for s in &mut inner.slots {
            s.meta = None;
        }
        inner.len = 0;
    }

    /// Replace `out`'s contents with the stamps held, oldest first (no allocation when `out`
    /// has room for K).
    pub fn stamps_into(&self, out: &mut Vec<Stamp>) {
        out.clear();
        let inner = self.lock();
        let start = (inner.head + self.capacity - inner.len) % self.capacity;
        for i in 0..inner.len {
            if let Some(m) = &inner.slots[(start + i) % self.capacity].meta {
                out.push(Stamp {
                    seq: m.seq,
                    time_ns: m.time_ns,
                });
            }
        }
    }

    /// The newest frame's metadata.
    pub fn latest(&self) -> Option<FrameMeta> {
        let inner = self.lock();
        if inner.len == 0 {
            return None;
        }
        inner.slots[(inner.head + self.capacity - 1) % self.capacity].meta
    }

    /// A receiver that changes whenever a frame is pushed (for "wait for the next image").
    pub fn subscribe(&self) -> watch::Receiver<Option<Stamp>> {
        self.latest.subscribe()
    }

    /// Run `f` on frame `seq`'s metadata and bytes while the ring is locked. Keep `f` short:
    /// the capture task waits for the lock.
    pub fn with_frame<R>(&self, seq: u64, f: impl FnOnce(&FrameMeta, &[u8]) -> R) -> Option<R> {
        let inner = self.lock();
        inner
            .slots
            .iter()
            .find_map(|s| s.meta.as_ref().filter(|m| m.seq == seq).map(|m| (m, s)))
            .map(|(m, s)| f(m, &s.bytes))
    }

    /// Copy frame `seq`'s bytes into `out` (reusing its allocation).
    pub fn copy_frame(&self, seq: u64, out: &mut Vec<u8>) -> Option<FrameMeta> {
        self.with_frame(seq, |m, bytes| {
            out.clear();
            out.extend_from_slice(bytes);
            *m
        })
    }

    /// Decode frame `seq` into `rgb` (width × height × 3), e.g. a loaned shared-memory
    /// sample. The compressed bytes are copied into `scratch` first so that the ~1 ms decode
    /// does not hold the lock the capture task needs.
    pub fn decode_into(
        &self,
        seq: u64,
        scratch: &mut Vec<u8>,
        rgb: &mut [u8],
    ) -> Result<FrameMeta, RingDecodeError> {
        let meta = self
            .copy_frame(seq, scratch)
            .ok_or(RingDecodeError::Missing { seq })?;
        decode_frame_into(meta.format, meta.width, meta.height, scratch, rgb)
            .map_err(|source| RingDecodeError::Decode { seq, source })?;
        Ok(meta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::PixelFormat;
    use crate::timestamp::TimeBasis;

    fn meta(seq: u64) -> FrameMeta {
        FrameMeta {
            seq,
            driver_seq: seq as u32,
            time_ns: 1_000 + seq * 33_333_333,
            basis: TimeBasis::Monotonic,
            driver_ts_ns: 0,
            flags: 0,
            arrival_ns: 0,
            dropped_before: 0,
            format: PixelFormat::Yuyv,
            width: 2,
            height: 1,
            len: 0,
        }
    }

    #[test]
    fn keeps_last_k_oldest_first() {
        let ring = FrameRing::new(3, 16);
        let mut stamps = Vec::with_capacity(3);
        ring.stamps_into(&mut stamps);
        assert!(stamps.is_empty() && ring.latest().is_none());
        for seq in 0..5u64 {
            ring.push(meta(seq), &[seq as u8; 4]);
        }
        ring.stamps_into(&mut stamps);
        let seqs: Vec<u64> = stamps.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, vec![2, 3, 4]);
        assert_eq!(stamps[0].time_ns, 1_000 + 2 * 33_333_333);
        assert_eq!(ring.latest().map(|m| m.seq), Some(4));
        assert_eq!(ring.len(), 3);
        let mut out = Vec::new();
        assert_eq!(ring.copy_frame(3, &mut out).map(|m| m.len), Some(4));
        assert_eq!(out, vec![3u8; 4]);
        assert!(ring.copy_frame(1, &mut out).is_none(), "overwritten");
        ring.clear();
        assert!(ring.is_empty());
    }

    #[test]
    fn steady_state_push_reuses_slot_buffers() {
        let ring = FrameRing::new(2, 64);
        let ptrs = |r: &FrameRing| -> Vec<*const u8> {
            r.lock().slots.iter().map(|s| s.bytes.as_ptr()).collect()
        };
        let before = ptrs(&ring);
        for seq in 0..50u64 {
            ring.push(meta(seq), &vec![7u8; 10 + (seq as usize % 50)]);
        }
        assert_eq!(
            ptrs(&ring),
            before,
            "no reallocation for frames within capacity"
        );
    }

    #[test]
    fn decode_from_ring_into_caller_memory() {
        let ring = FrameRing::new(2, 16);
        // One YUYV macropixel: two grey pixels (Y=128, U=V=128).
        ring.push(meta(9), &[128, 128, 128, 128]);
        let mut scratch = Vec::new();
        let mut rgb = [0u8; 6];
        let m = ring.decode_into(9, &mut scratch, &mut rgb).unwrap();
        assert_eq!(m.seq, 9);
        assert!(rgb.iter().all(|&v| (128..=131).contains(&v)), "{rgb:?}");
        assert!(matches!(
            ring.decode_into(8, &mut scratch, &mut rgb),
            Err(RingDecodeError::Missing { seq: 8 })
        ));
        let mut small = [0u8; 5];
        assert!(matches!(
            ring.decode_into(9, &mut scratch, &mut small),
            Err(RingDecodeError::Decode { .. })
        ));
    }

    #[test]
    fn subscribers_see_pushes() {
        let ring = FrameRing::new(2, 16);
        let mut rx = ring.subscribe();
        assert!(rx.borrow_and_update().is_none());
        ring.push(meta(1), &[0; 4]);
        assert!(rx.has_changed().unwrap_or(false));
        assert_eq!(rx.borrow_and_update().map(|s| s.seq), Some(1));
    }
}
