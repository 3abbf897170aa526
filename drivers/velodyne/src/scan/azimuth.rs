//! Azimuth conventions: encoder azimuth, LiDAR-frame azimuth, phase past the
//! cut, and sectors.
//!
//! The encoder azimuth of a Velodyne grows clockwise seen from above; the
//! rig file, the ROI and `cut_azimuth_deg` use the LiDAR-frame azimuth
//! `atan2(y, x)`, which grows counter-clockwise. The two are negatives of
//! each other, so the sweep moves through *decreasing* frame azimuth. Every
//! decision here is taken on a point's own encoder azimuth
//! ([`Point::azimuth_deg`](crate::Point::azimuth_deg)) converted by negation,
//! which is exact for the geometry and avoids an `atan2` per point.
//!
//! Inside the assembler a point is placed on an unwrapped sweep axis `u`
//! (degrees swept since an arbitrary origin): `u = 360·revolution + phase`,
//! where `phase` is the encoder angle travelled since the cut, in `[0, 360)`.

/// Frame azimuth (counter-clockwise, `(-180, 180]`) of an encoder azimuth
/// (clockwise, any value; normally `[0, 360)`).
pub fn encoder_to_frame_deg(encoder_deg: f64) -> f64 {
    let f = (-encoder_deg).rem_euclid(360.0);
    if f > 180.0 {
        f - 360.0
    } else {
        f
    }
}

/// Encoder azimuth in `[0, 360)` of a frame azimuth.
pub fn frame_to_encoder_deg(frame_deg: f64) -> f64 {
    norm360(-frame_deg)
}

/// `a` reduced to `[0, 360)`. `rem_euclid` can round up to exactly 360 for
/// tiny negative inputs; fold that back to 0 so the range holds.
pub(crate) fn norm360(a: f64) -> f64 {
    // Fast paths for the usual case, an angle at most one turn off.
    if (0.0..360.0).contains(&a) {
        return a;
    }
    if (-360.0..0.0).contains(&a) && a + 360.0 < 360.0 {
        return a + 360.0;
    }
    let r = a.rem_euclid(360.0);
    if r >= 360.0 {
        0.0
    } else {
        r
    }
}

/// Error of describing a sector.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SectorError {
    /// A bound is NaN or infinite.
    #[error("sector bound {field} = {value} is not a finite angle")]
    NotFinite {
        /// `min_deg` or `max_deg`.
        field: &'static str,
        /// The value given.
        value: f32,
    },
    /// `min_deg` and `max_deg` name the same direction: the sector is empty.
    #[error("sector [{min_deg}°, {max_deg}°] is empty (both bounds name the same direction)")]
    Empty {
        /// The lower bound given.
        min_deg: f32,
        /// The upper bound given.
        max_deg: f32,
    },
    /// No sector was registered under this id.
    #[error("no sector registered as {0:?}")]
    UnknownSector(super::SectorId),
    /// The assembler has not yet seen a whole sweep of the sector since it
    /// started or since the device clock last jumped.
    #[error("sector [{min_deg}°, {max_deg}°] has not been swept completely yet")]
    NotSwept {
        /// The sector's lower bound.
        min_deg: f32,
        /// The sector's upper bound.
        max_deg: f32,
    },
    /// The sweep's points have already left the rolling history.
    #[error("sweep of revolution {revolution} has left the point history")]
    Evicted {
        /// The revolution asked for.
        revolution: i64,
    },
}

/// A frame-azimuth interval `[min, max]`, counter-clockwise from `min` to
/// `max`, possibly across ±180° (`[150, -150]` is the 60° around the rear).
///
/// The sweep enters it at `max` and leaves it at `min`. Membership is
/// half-open on the sweep axis: a point exactly at `max` is inside, a point
/// exactly at `min` belongs to whatever follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectorSpan {
    min_deg: f32,
    max_deg: f32,
    /// Encoder azimuth where the sweep enters (`-max`), `[0, 360)`.
    enter_encoder_deg: f64,
    /// Angular width, `(0, 360)`.
    width_deg: f64,
}

impl SectorSpan {
    /// The sector from `min_deg` counter-clockwise to `max_deg`.
    pub fn new(min_deg: f32, max_deg: f32) -> Result<Self, SectorError> {
        if !min_deg.is_finite() {
            return Err(SectorError::NotFinite {
                field: "min_deg",
                value: min_deg,
            });
        }
        if !max_deg.is_finite() {
            return Err(SectorError::NotFinite {
                field: "max_deg",
                value: max_deg,
            });
        }
        let width_deg = norm360(f64::from(max_deg) - f64::from(min_deg));
        if width_deg == 0.0 {
            return Err(SectorError::Empty { min_deg, max_deg });
        }
        Ok(SectorSpan {
            min_deg,
            max_deg,
            enter_encoder_deg: frame_to_encoder_deg(f64::from(max_deg)),
            width_deg,
        })
    }

    /// Lower bound (where the sweep leaves), frame degrees, as given.
    pub fn min_deg(&self) -> f32 {
        self.min_deg
    }

    /// Upper bound (where the sweep enters), frame degrees, as given.
    pub fn max_deg(&self) -> f32 {
        self.max_deg
    }

    /// Angular width in degrees, `(0, 360)`.
    pub fn width_deg(&self) -> f64 {
        self.width_deg
    }

    /// Whether an encoder azimuth lies in the sector.
    pub fn contains_encoder_deg(&self, encoder_deg: f64) -> bool {
        norm360(encoder_deg - self.enter_encoder_deg) < self.width_deg
    }

    /// Phase (encoder angle past the cut) at which the sweep enters the
    /// sector, `[0, 360)`.
    pub(crate) fn enter_phase_deg(&self, cut_encoder_deg: f64) -> f64 {
        norm360(self.enter_encoder_deg - cut_encoder_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_is_the_negated_encoder_angle() {
        assert_eq!(encoder_to_frame_deg(0.0), 0.0);
        assert_eq!(encoder_to_frame_deg(90.0), -90.0);
        assert_eq!(encoder_to_frame_deg(270.0), 90.0);
        assert_eq!(encoder_to_frame_deg(180.0), 180.0);
        assert_eq!(frame_to_encoder_deg(-90.0), 90.0);
        assert_eq!(frame_to_encoder_deg(180.0), 180.0);
        assert_eq!(frame_to_encoder_deg(-180.0), 180.0);
        for e in [0.1, 45.0, 179.9, 180.1, 359.9] {
            let back = frame_to_encoder_deg(encoder_to_frame_deg(e));
            assert!((back - e).abs() < 1e-9, "{e} -> {back}");
        }
        assert!(norm360(-1e-20) < 360.0);
    }

    #[test]
    fn rear_sector_wraps_across_180() {
        let s = SectorSpan::new(150.0, -150.0).unwrap();
        assert!((s.width_deg() - 60.0).abs() < 1e-9);
        // frame 180 = encoder 180, frame 160 = encoder 200, frame -160 = encoder 160
        assert!(s.contains_encoder_deg(180.0));
        assert!(s.contains_encoder_deg(200.0));
        assert!(s.contains_encoder_deg(160.0));
        assert!(!s.contains_encoder_deg(0.0));
        assert!(!s.contains_encoder_deg(215.0));
        assert!(!s.contains_encoder_deg(145.0));
        // The sweep enters at frame -150 (encoder 150).
        assert!((s.enter_phase_deg(0.0) - 150.0).abs() < 1e-9);
    }

    #[test]
    fn bad_bounds_are_typed_errors() {
        assert!(matches!(
            SectorSpan::new(f32::NAN, 3.0),
            Err(SectorError::NotFinite {
                field: "min_deg",
                ..
            })
        ));
        assert!(matches!(
            SectorSpan::new(-180.0, 180.0),
            Err(SectorError::Empty { .. })
        ));
    }
}
