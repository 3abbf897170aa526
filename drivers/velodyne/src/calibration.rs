//! Per-laser calibration: built-in tables matching VeloView's defaults, and
//! per-unit tables from the ROS `velodyne_pointcloud` YAML format.

use std::path::Path;

use serde::Deserialize;

use crate::model::Model;

/// Correction values of one laser.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaserCalibration {
    /// Elevation of the beam, degrees (positive up).
    pub elevation_deg: f64,
    /// Azimuth offset added to the encoder azimuth, degrees (Velodyne
    /// convention: clockwise seen from above). The ROS YAML's
    /// `rot_correction` is the negative of this, in radians.
    pub azimuth_offset_deg: f64,
    /// Vertical offset of the beam origin, metres.
    pub vertical_offset_m: f64,
    /// Horizontal offset of the beam origin, metres.
    pub horizontal_offset_m: f64,
    /// Constant added to every measured distance, metres.
    pub distance_correction_m: f64,
}

/// A sensor's calibration: one entry per laser channel in packet order.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// Per laser, in packet (firing) order.
    pub lasers: Vec<LaserCalibration>,
    /// Metres per distance count.
    pub distance_resolution_m: f64,
}

/// Error of loading a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("cannot read calibration file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The YAML did not parse.
    #[error("calibration {path}: not a velodyne_pointcloud YAML calibration: {source}")]
    Yaml {
        /// The file, or `<string>`.
        path: String,
        /// The cause.
        source: serde_yaml::Error,
    },
    /// The content is inconsistent.
    #[error("calibration {path}: {reason}")]
    Invalid {
        /// The file, or `<string>`.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

// Elevations and azimuth offsets from the Velodyne manuals (VeloView's
// default XML files hold the same numbers).
const VLP16_ELEVATION: [f64; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];
const PUCK_HI_RES_ELEVATION: [f64; 16] = [
    -10.0, 0.667, -8.667, 2.0, -7.333, 3.333, -6.0, 4.667, -4.667, 6.0, -3.333, 7.333, -2.0, 8.667,
    -0.667, 10.0,
];
// The Hi-Res envelope drawing gives the offsets in millimetres.
const PUCK_HI_RES_VERTICAL_OFFSET_MM: [f64; 16] = [
    7.4, -0.9, 6.5, -1.8, 5.5, -2.7, 4.6, -3.7, 3.7, -4.6, 2.7, -5.5, 1.8, -6.5, 0.9, -7.4,
];
const HDL32E_ELEVATION: [f64; 32] = [
    -30.67, -9.33, -29.33, -8.0, -28.0, -6.67, -26.67, -5.33, -25.33, -4.0, -24.0, -2.67, -22.67,
    -1.33, -21.33, 0.0, -20.0, 1.33, -18.67, 2.67, -17.33, 4.0, -16.0, 5.33, -14.67, 6.67, -13.33,
    8.0, -12.0, 9.33, -10.67, 10.67,
];
const HDL32E_VERTICAL_OFFSET_MM: [f64; 32] = [
    17.17, 4.76, 16.27, 4.07, 15.4, 3.38, 14.54, 2.7, 13.71, 2.02, 12.89, 1.35, 12.09, 0.67, 11.31,
    0.0, 10.54, -0.67, 9.78, -1.35, 9.04, -2.02, 8.3, -2.7, 7.58, -3.38, 6.86, -4.07, 6.15, -4.76,
    5.45, -5.45,
];
const VLP32C_ELEVATION: [f64; 32] = [
    -25.0, -1.0, -1.667, -15.639, -11.31, 0.0, -0.667, -8.843, -7.254, 0.333, -0.333, -6.148,
    -5.333, 1.333, 0.667, -4.0, -4.667, 1.667, 1.0, -3.667, -3.333, 3.333, 2.333, -2.667, -3.0,
    7.0, 4.667, -2.333, -2.0, 15.0, 10.333, -1.333,
];
const VLP32C_AZIMUTH_OFFSET: [f64; 32] = [
    1.4, -4.2, 1.4, -1.4, 1.4, -1.4, 4.2, -1.4, 1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 4.2, -1.4, 1.4,
    -4.2, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4, 1.4, -1.4, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4,
];
// Distance from the sensor axis to the point where the beams cross, for the
// models whose manuals give no vertical offset table: the offset of a beam
// is then focal × tan(−elevation), which is what the VLP-16 table rounds.
const VLP16_FOCAL_M: f64 = 0.04191;
const VLP32C_FOCAL_M: f64 = 0.0424;

impl Calibration {
    /// The built-in default table of a model.
    pub fn default_for(model: Model) -> Calibration {
        let laser = |el: f64, az: f64, voff: f64| LaserCalibration {
            elevation_deg: el,
            azimuth_offset_deg: az,
            vertical_offset_m: voff,
            horizontal_offset_m: 0.0,
            distance_correction_m: 0.0,
        };
        let focal = |el: f64, f: f64| f * (-el).to_radians().tan();
        match model {
            Model::Vlp16 | Model::PuckLite => Calibration {
                lasers: VLP16_ELEVATION
                    .iter()
                    .map(|&el| laser(el, 0.0, focal(el, VLP16_FOCAL_M)))
                    .collect(),
                distance_resolution_m: 0.002,
            },
            Model::PuckHiRes => Calibration {
                lasers: PUCK_HI_RES_ELEVATION
                    .iter()
                    .zip(PUCK_HI_RES_VERTICAL_OFFSET_MM)
                    .map(|(&el, mm)| laser(el, 0.0, mm * 1e-3))
                    .collect(),
                distance_resolution_m: 0.002,
            },
            Model::Hdl32e => Calibration {
                lasers: HDL32E_ELEVATION
                    .iter()
                    .zip(HDL32E_VERTICAL_OFFSET_MM)
                    .map(|(&el, mm)| laser(el, 0.0, mm * 1e-3))
                    .collect(),
                distance_resolution_m: 0.002,
            },
            Model::Vlp32c => Calibration {
                lasers: VLP32C_ELEVATION
                    .iter()
                    .zip(VLP32C_AZIMUTH_OFFSET)
                    .map(|(&el, az)| laser(el, az, focal(el, VLP32C_FOCAL_M)))
                    .collect(),
                distance_resolution_m: 0.004,
            },
        }
    }

    /// Ring of each laser: its rank by elevation, 0 = lowest beam. Ties keep
    /// packet order.
    pub fn rings(&self) -> Vec<u8> {
        let mut order: Vec<usize> = (0..self.lasers.len()).collect();
        order.sort_by(|&a, &b| {
            self.lasers[a]
                .elevation_deg
                .total_cmp(&self.lasers[b].elevation_deg)
                .then(a.cmp(&b))
        });
        let mut rings = vec![0u8; self.lasers.len()];
        for (rank, &laser) in order.iter().enumerate() {
            // At most 32 lasers are accepted, so the rank fits in a u8.
            rings[laser] = rank as u8;
        }
        rings
    }

    /// Loads a per-unit calibration in the ROS `velodyne_pointcloud` YAML
    /// format (angles in radians, offsets in metres).
    pub fn load_yaml(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_yaml_str(&text, &path.display().to_string())
    }

    /// Parses the ROS YAML format; `origin` names the source in errors.
    pub fn from_yaml_str(text: &str, origin: &str) -> Result<Calibration, CalibrationError> {
        let file: RosCalibration =
            serde_yaml::from_str(text).map_err(|source| CalibrationError::Yaml {
                path: origin.to_string(),
                source,
            })?;
        let invalid = |reason: String| CalibrationError::Invalid {
            path: origin.to_string(),
            reason,
        };
        let n = file.lasers.len();
        if n != 16 && n != 32 {
            return Err(invalid(format!(
                "{n} lasers listed; this driver decodes 16- and 32-laser sensors"
            )));
        }
        if let Some(declared) = file.num_lasers {
            if declared as usize != n {
                return Err(invalid(format!(
                    "num_lasers is {declared} but {n} lasers are listed"
                )));
            }
        }
        let resolution = file.distance_resolution.unwrap_or(0.002);
        if !(resolution > 0.0 && resolution < 1.0) {
            return Err(invalid(format!(
                "distance_resolution {resolution} m is not in (0, 1)"
            )));
        }
        let mut lasers: Vec<Option<LaserCalibration>> = vec![None; n];
        for (pos, l) in file.lasers.iter().enumerate() {
            let id = l.laser_id.unwrap_or(pos as u32) as usize;
            let slot = lasers
                .get_mut(id)
                .ok_or_else(|| invalid(format!("laser_id {id} out of range 0..{n}")))?;
            if slot.is_some() {
                return Err(invalid(format!("laser_id {id} listed twice")));
            }
            let values = [
                l.vert_correction,
                l.rot_correction,
                l.vert_offset_correction,
                l.horiz_offset_correction,
                l.dist_correction,
            ];
            if values.iter().any(|v| !v.is_finite()) {
                return Err(invalid(format!("laser_id {id} has a non-finite value")));
            }
            if l.vert_correction.abs() > std::f64::consts::FRAC_PI_2 {
                return Err(invalid(format!(
                    "laser_id {id}: vert_correction {} rad is beyond ±π/2 (degrees given instead of radians?)",
                    l.vert_correction
                )));
            }
            *slot = Some(LaserCalibration {
                elevation_deg: l.vert_correction.to_degrees(),
                azimuth_offset_deg: -l.rot_correction.to_degrees(),
                vertical_offset_m: l.vert_offset_correction,
                horizontal_offset_m: l.horiz_offset_correction,
                distance_correction_m: l.dist_correction,
            });
        }
        let lasers = lasers
            .into_iter()
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| invalid("laser ids are not 0..n".to_string()))?;
        Ok(Calibration {
            lasers,
            distance_resolution_m: resolution,
        })
    }

    /// Writes the calibration in the ROS `velodyne_pointcloud` YAML format.
    pub fn to_yaml_string(&self) -> String {
        let mut s = String::from("lasers:\n");
        for (i, l) in self.lasers.iter().enumerate() {
            s.push_str(&format!(
                "- {{laser_id: {i}, rot_correction: {:.10}, vert_correction: {:.10}, dist_correction: {}, dist_correction_x: 0.0, dist_correction_y: 0.0, vert_offset_correction: {}, horiz_offset_correction: {}, focal_distance: 0.0, focal_slope: 0.0}}\n",
                -l.azimuth_offset_deg.to_radians(),
                l.elevation_deg.to_radians(),
                l.distance_correction_m,
                l.vertical_offset_m,
                l.horizontal_offset_m
            ));
        }
        s.push_str(&format!(
            "num_lasers: {}\ndistance_resolution: {}\n",
            self.lasers.len(),
            self.distance_resolution_m
        ));
        s
    }
}

#[derive(Deserialize)]
struct RosCalibration {
    lasers: Vec<RosLaser>,
    num_lasers: Option<u32>,
    distance_resolution: Option<f64>,
}

#[derive(Deserialize)]
struct RosLaser {
    laser_id: Option<u32>,
    #[serde(default)]
    rot_correction: f64,
    vert_correction: f64,
    #[serde(default)]
    dist_correction: f64,
    #[serde(default)]
    vert_offset_correction: f64,
    #[serde(default)]
    horiz_offset_correction: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_order_by_elevation() {
        let rings = Calibration::default_for(Model::Vlp16).rings();
        assert_eq!(&rings[..4], &[0, 8, 1, 9]);
        assert_eq!(rings[15], 15);
        let hdl = Calibration::default_for(Model::Hdl32e).rings();
        assert_eq!(hdl[0], 0);
        assert_eq!(hdl[1], 16);
        assert_eq!(hdl[31], 31);
    }

    #[test]
    fn vlp16_vertical_offsets_match_the_manual() {
        let c = Calibration::default_for(Model::Vlp16);
        assert!((c.lasers[0].vertical_offset_m - 0.0112).abs() < 0.0001);
        assert!((c.lasers[15].vertical_offset_m + 0.0112).abs() < 0.0001);
    }

    #[test]
    fn yaml_round_trip() {
        for model in Model::ALL {
            let c = Calibration::default_for(model);
            let back = Calibration::from_yaml_str(&c.to_yaml_string(), "test").unwrap();
            assert_eq!(back.lasers.len(), c.lasers.len());
            for (a, b) in back.lasers.iter().zip(&c.lasers) {
                assert!((a.elevation_deg - b.elevation_deg).abs() < 1e-7);
                assert!((a.azimuth_offset_deg - b.azimuth_offset_deg).abs() < 1e-7);
                assert!((a.vertical_offset_m - b.vertical_offset_m).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn yaml_errors_say_what_is_wrong() {
        let err = Calibration::from_yaml_str("lasers: []\n", "x.yaml").unwrap_err();
        assert!(err.to_string().contains("0 lasers"), "{err}");
        let mut text = Calibration::default_for(Model::Vlp16).to_yaml_string();
        text = text.replace("laser_id: 3,", "laser_id: 2,");
        let err = Calibration::from_yaml_str(&text, "x.yaml").unwrap_err();
        assert!(err.to_string().contains("listed twice"), "{err}");
        let err = Calibration::from_yaml_str("lasers: 7", "x.yaml").unwrap_err();
        assert!(err.to_string().contains("x.yaml"), "{err}");
    }
}
