//! LiDAR-only ego-motion for motion compensation when no localization
//! input is there: the approach of KISS-ICP (Vizzo et al., "KISS-ICP: In
//! Defense of Point-to-Point ICP", RA-L 2023), written for HydraView.
//!
//! Each scan ([`velodyne::Point`]s ordered by firing time) is
//!
//! 1. deskewed: every point moved to the scan's end with the previous
//!    scan's twist held constant (the constant-velocity model),
//! 2. downsampled: one point per half voxel for the map, one per 1.5 voxels
//!    for the registration,
//! 3. registered: ICP (Gauss-Newton on SE(3), Geman-McClure kernel) of each
//!    scan point to its nearest map point, by their distance along the map
//!    point's surface normal where the scan gave one (point to plane, see
//!    `normals.rs` for why) and point to point elsewhere, against a local voxel map of the recent scans, from the
//!    constant-velocity prediction, with correspondences taken within an
//!    adaptive threshold (three times the RMS of the corrections the
//!    prediction needed so far); along a translation direction the
//!    matches hardly constrain (a corridor's axis) the step is held at zero
//!    and the prediction kept (Zhang et al.'s degeneracy-aware update,
//!    reported in [`RegistrationStats::degenerate`]); the map's second
//!    scan, which has no prediction, is registered from starts shifted
//!    along the sensor's forward axis too, the best fit kept (at 20 m/s
//!    the scan is two voxels from a standing start),
//! 4. added to the map (bounded points per voxel; voxels beyond the range
//!    around the pose dropped).
//!
//! The pose increment since the previous scan's end, divided by the time
//! between the two ends, is the twist, in the LiDAR frame, stamped at the
//! scan's last point ([`ego_motion::MotionSample`], origin `Estimated`).
//!
//! ```no_run
//! # fn scans() -> Vec<Vec<velodyne::Point>> { Vec::new() }
//! use lidar_odometry::{Odometry, OdometryError};
//!
//! let mut odometry = Odometry::builder().voxel_m(1.0).build();
//! for scan in scans() {
//!     match odometry.register(&scan) {
//!         Ok(sample) => println!("{} ns: {:?} m/s", sample.stamp_ns, sample.twist.linear_mps),
//!         Err(OdometryError::NoMotionYet { .. }) => {}
//!         Err(e) => eprintln!("scan skipped: {e}"),
//!     }
//! }
//! ```
//!
//! Sans-IO like the rest of the pipeline's cores: no clock (the points'
//! `time_ns` is the only time), no thread; the daemon runs it on a worker.

#![warn(missing_docs)]

mod error;
mod icp;
mod normals;
mod odometry;
mod se3;
mod threshold;
mod voxel;

pub use error::OdometryError;
pub use odometry::{Odometry, OdometryBuilder, RegistrationStats};
