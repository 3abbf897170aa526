//! One module per subcommand; each has `Args` (clap) and `run`.

pub mod calib;
pub mod decode;
pub mod rig;
