//! A live server of the Foxglove WebSocket protocol (subprotocol
//! `foxglove.websocket.v1`, the one Foxglove and Lichtblick connect with),
//! so the daemon's topics can be watched live at `ws://127.0.0.1:8765`.
//!
//! Our own small server on tokio and `tokio-tungstenite`, not the `foxglove`
//! SDK crate: measured, the SDK refused clients that offer
//! `foxglove.websocket.v1`, and grew to 601 MB RSS with one stalled client.
//!
//! ## Protocol subset
//! * Handshake: clients must offer `foxglove.websocket.v1` in
//!   `Sec-WebSocket-Protocol` (it is echoed back); others get HTTP 400.
//! * Server → client: `serverInfo` (no capabilities), `advertise` (all
//!   channels on connect, new ones as added), `unadvertise`, `status`
//!   (level 2 for errors such as malformed JSON or an unknown channel), and
//!   binary `messageData` (opcode 0x01, u32 subscription id, u64 log time in
//!   ns, payload; little-endian).
//! * Client → server: `subscribe`, `unsubscribe`; other ops are ignored
//!   (logged at debug level).
//!
//! ## Publishing never blocks
//! [`Server::publish`] is meant for the daemon's plain pipeline threads: it
//! never awaits or touches a socket. With no subscriber on the channel it
//! costs one uncontended read lock and an atomic load (no copy). Otherwise
//! the payload is copied once into a shared buffer and queued per
//! (client, subscription), latest-only by default: a slow client gets the
//! newest message of each channel, the replaced ones are counted in
//! [`Stats::messages_dropped`]. So a stalled client holds at most
//! `queue_per_subscription` messages per subscription plus the one frame
//! being written, and slows no one else. A client that lets JSON messages
//! pile up (more than [`ServerBuilder::max_control_queue`]) is disconnected.
//!
//! Measured on this project's 2-core machine (`cargo test -p foxglove-live
//! -- --nocapture`): a publish with no subscriber costs 180 ns in a debug
//! build, 36 ns in release (1 MiB payload, not copied). With one stalled
//! and one reading client, 200 messages of 1 MiB every 2 ms spent 35-185 ms
//! in `publish` in all (the worst single call 3-10 ms, on a shared
//! machine), the reading client got the newest one, and RSS grew by 2-3 MiB.
//!
//! The server runs on a one-thread tokio runtime of its own, started by
//! [`ServerBuilder::start`] and stopped by [`Server::shutdown`] or drop.
//!
//! ```no_run
//! use foxglove_live::{Channel, Server};
//!
//! let server = Server::builder()
//!     .bind("127.0.0.1:8765".parse().unwrap())
//!     .name("hydraview")
//!     .queue_per_subscription(1)
//!     .start()?;
//! let points = server.add_channel(Channel::ros2(
//!     "/velodyne_points",
//!     "sensor_msgs/msg/PointCloud2",
//!     "# ros2msg schema text",
//! ));
//! let cdr: Vec<u8> = vec![0, 1, 0, 0]; // a CDR-encoded message
//! if server.has_subscribers(points) {
//!     server.publish(points, 1_700_000_000_000_000_000, &cdr);
//! }
//! println!("{:?}", server.stats());
//! server.shutdown();
//! # Ok::<(), foxglove_live::Error>(())
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod connection;
mod error;
pub mod protocol;
mod server;

pub use bytes::Bytes;
pub use error::Error;
pub use server::{Channel, ChannelId, Server, ServerBuilder, Stats};
