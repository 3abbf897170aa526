//! Velodyne LiDAR driver: packet formats, calibration tables, firing timing,
//! scan assembly, clock mapping from device time, UDP receiver and pcap I/O.
//!
//! The crate knows nothing of cameras or fusion. Parsers and state machines
//! are sans-IO: fed bytes and times, they return values; only the UDP
//! receiver touches a socket.

pub mod calibration;
pub mod clock;
pub mod decode;
pub mod model;
pub mod packet;
pub mod pcap;
pub mod point;
pub mod position;
pub mod replay;
pub mod scan;
pub mod stream;
pub mod udp;

pub use calibration::Calibration;
pub use decode::{DecodeError, Decoder, DecoderConfig};
pub use model::{Model, ReturnMode};
pub use packet::PacketInfo;
pub use point::{MonoNs, Point, ReturnType};
