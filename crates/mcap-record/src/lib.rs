//! MCAP recordings in the ROS 2 profile (profile `ros2`, schemas `ros2msg`,
//! messages `cdr`) for HydraView: a [`Recorder`] configures file naming,
//! rotation, queue, chunking and compression; [`Recorder::start`] opens the
//! first file and hands back a [`Recording`] whose [`Recording::try_log`]
//! never blocks (a full queue drops and counts), while its own thread
//! writes chunks that reach the file whole, so a killed process leaves a
//! file whose complete chunks a scanning reader still reads.
//!
//! COMPRESSION_DOC
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod error;
pub mod path_pattern;
mod recorder;

pub use error::RecordError;
pub use recorder::{ChannelId, Compression, Recorder, Recording, Stats};
