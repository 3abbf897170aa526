//! One module per subcommand; each has `Args` (clap) and `run`.

pub mod calib;
pub mod calib_check;
pub mod calib_extrinsics;
pub mod calib_intrinsics;
pub mod cameras;
pub mod decode;
pub mod grab;
pub mod lidar_args;
pub mod listen;
pub mod replay;
pub mod rig;
pub mod sim;
pub mod view;
