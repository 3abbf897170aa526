//! HydraView: a synchronized 360° view of one spinning LiDAR and six cameras.
//!
//! The library holds the pure core (rig model, ROI/TOI, synchronization,
//! projection, fusion) and the pieces the binary composes. See
//! `../shared/DESIGN.md` for the architecture.

pub mod calib;
pub mod config;
pub mod export;
pub mod faults;
pub mod fusion;
pub mod notify;
pub mod overlay;
pub mod pipeline;
pub mod plot;
pub mod projection;
pub mod rectify;
pub mod rig;
pub mod roi;
pub mod sim;
pub mod subscribe;
pub mod sync;
pub mod toi;
pub mod transport;

pub use camera;
pub use velodyne;
