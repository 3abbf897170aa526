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
    pub model: CameraModel,
    pub roi: Roi,
    pub ring: Arc<FrameRing>,
}

impl CameraCtx {
    /// One per camera of `rig`, its frames in `rings`.
    pub fn for_rig(rig: &crate::rig::Rig, rings: &[Arc<FrameRing>]) -> Vec<CameraCtx> {
        rig.cameras
            .iter()
            .zip(rings)
            .map(|(c, ring)| CameraCtx {
                model: CameraModel::new(c),
                roi: Roi::of_camera(c, crate::roi::DEFAULT_DEPTH_M),
                ring: ring.clone(),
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
        let r = self
            .ring
            .decode_into(seq, jpeg, rgb)
            .map(|_| ())
            .map_err(|e| e.to_string());
        stats.record(Stage::Decode, t0.elapsed().as_nanos() as u64);
        r
    }
}
