//! HydraView: a synchronized 360° view of one spinning LiDAR and six cameras.
//!
//! The pure core (rig model, ROI/TOI, synchronization, projection,
//! fusion) is the `hydraview-core` crate, calibration `hydraview-calib`,
//! the simulator `hydraview-sim` and the pictures `hydraview-overlay`, all
//! re-exported here under their module names; this library holds what the
//! daemon composes around them (pipeline shells, transport, config,
//! notify, the supervisor of `hydraview run`, exports).
//! See docs/architecture.md.

pub mod bench;
pub mod config;
pub mod demo_fixture;
pub mod export;
pub mod faults;
pub mod latency_capture;
pub mod notify;
pub mod pipeline;
pub mod plot;
pub mod run_report;
pub mod subscribe;
pub mod supervisor;
pub mod transport;

pub use camera;
pub use hydraview_calib as calib;
pub use hydraview_core::{fusion, projection, rectify, rig, roi, sync, toi};
pub use hydraview_overlay as overlay;
pub use hydraview_sim as sim;
pub use velodyne;
