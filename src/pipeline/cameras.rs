//! What the output stages know of each camera: its model and ROI for the
//! fusion, and the ring its frames wait in to be decoded.

use std::sync::Arc;
use std::time::Instant;

use camera::FrameRing;

use super::stats::{PipelineStats, Stage};
use crate::projection::CameraModel;
use crate::roi::Roi;

/// Per-camera fixed inputs.
pub(super) struct CameraCtx {
    /// The model the RGB layer follows: the rig's lens, or the pinhole K′
    /// of `rectify` (projection and ROI then match the rectified image).
    pub model: CameraModel,
    pub roi: Roi,
    pub ring: Arc<FrameRing>,
    /// `rectify = true`: the remap table, and the distorted image decoded
    /// before it is remapped into the layer (one camera is decoded by one
    /// thread at a time, so the lock is never contended).
    pub rectify: Option<(crate::rectify::Rectification, std::sync::Mutex<Vec<u8>>)>,
}

impl CameraCtx {
    /// One per camera of `rig`, its frames in `rings`.
    pub fn for_rig(rig: &crate::rig::Rig, rings: &[Arc<FrameRing>]) -> Vec<CameraCtx> {
        rig.cameras
            .iter()
            .zip(rings)
            .map(|(c, ring)| {
                let rectify = c.rectify.then(|| crate::rectify::Rectification::new(c));
                let published = rectify
                    .as_ref()
                    .map_or_else(|| c.clone(), |r| r.pinhole_camera(c));
                CameraCtx {
                    model: CameraModel::new(&published),
                    roi: Roi::of_camera(&published, crate::roi::DEFAULT_DEPTH_M),
                    ring: ring.clone(),
                    rectify: rectify.map(|r| (r, std::sync::Mutex::new(Vec::new()))),
                }
            })
            .collect()
    }

    /// Decodes ring frame `seq` into `rgb` (the JPEG copied to `jpeg`
    /// first), timed in [`Stage::Decode`].
    pub fn decode(
        &self,
        seq: u64,
        jpeg: &mut Vec<u8>,
        rgb: &mut [u8],
        stats: &PipelineStats,
    ) -> Result<(), String> {
        let t0 = Instant::now();
        let r = match &self.rectify {
            None => self
                .ring
                .decode_into(seq, jpeg, rgb)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            Some((table, distorted)) => {
                // A poisoned lock only means a worker panicked mid-decode;
                // the buffer is overwritten whole anyway.
                let mut d = distorted.lock().unwrap_or_else(|p| p.into_inner());
                d.resize(rgb.len(), 0);
                self.ring
                    .decode_into(seq, jpeg, &mut d)
                    .map_err(|e| e.to_string())
                    .and_then(|_| {
                        crate::rectify::remap_rgb(table, &d, rgb).map_err(|e| e.to_string())
                    })
            }
        };
        stats.record(Stage::Decode, t0.elapsed().as_nanos() as u64);
        r
    }
}
