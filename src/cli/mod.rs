//! One module per subcommand; each has `Args` (clap) and `run`.

pub mod bench;
pub mod bench_views;
pub mod calib;
pub mod calib_check;
pub mod calib_extrinsics;
pub mod calib_extrinsics_recording;
pub mod calib_intrinsics;
pub mod calib_latency;
pub mod cameras;
pub mod decode;
pub mod demo;
pub mod eval;
pub mod grab;
pub mod lidar_args;
pub mod listen;
pub mod replay;
pub mod rig;
pub mod run;
pub mod sim;
pub mod soak;
pub mod view;
