//! LiDAR options shared by the commands that decode packets.

use std::path::PathBuf;

use anyhow::Context;
use velodyne::{Calibration, DecoderConfig, Model};

/// How to decode the sensor's packets.
#[derive(clap::Args, Debug, Clone)]
pub struct LidarArgs {
    /// Sensor model: auto (from each packet's product id), VLP-16,
    /// Puck-LITE, Puck-Hi-Res, VLP-32C or HDL-32E.
    #[arg(long, default_value = "auto")]
    pub model: String,
    /// Per-unit calibration in the ROS velodyne_pointcloud YAML format.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Points nearer than this are dropped, metres.
    #[arg(long, default_value_t = 0.1)]
    pub min_range: f64,
    /// Points farther than this are dropped, metres.
    #[arg(long, default_value_t = 200.0)]
    pub max_range: f64,
    /// LiDAR-frame azimuth atan2(y, x) where a scan ends, degrees.
    #[arg(long, default_value_t = 180.0, allow_negative_numbers = true)]
    pub cut_azimuth: f32,
}

impl LidarArgs {
    /// The decoder configuration these options describe.
    pub fn decoder_config(&self) -> anyhow::Result<DecoderConfig> {
        let model = if self.model.eq_ignore_ascii_case("auto") {
            None
        } else {
            Some(self.model.parse::<Model>().context("--model")?)
        };
        let calibration = match &self.calibration {
            Some(path) => Some(Calibration::load_yaml(path)?),
            None => None,
        };
        if !(self.min_range >= 0.0 && self.min_range < self.max_range) {
            anyhow::bail!(
                "--min-range {} and --max-range {}: need 0 <= min < max",
                self.min_range,
                self.max_range
            );
        }
        Ok(DecoderConfig {
            model,
            calibration,
            min_range_m: self.min_range,
            max_range_m: self.max_range,
        })
    }
}
