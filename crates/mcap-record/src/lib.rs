//! MCAP recordings in the ROS 2 profile (profile `ros2`, schemas `ros2msg`,
//! messages `cdr`) for HydraView: a [`Recorder`] configures file naming,
//! rotation, queue, chunking and compression; [`Recorder::start`] opens the
//! first file and hands back a [`Recording`] whose [`Recording::try_log`]
//! never blocks (a full queue drops and counts), while its own thread
//! writes chunks that reach the file whole, so a killed process leaves a
//! file whose complete chunks a scanning reader still reads.
//!
//! ## Compression: none by default
//!
//! MCAP compresses whole chunks, one algorithm per file, so camera and
//! LiDAR messages share it. Measured with `cargo run --release -p
//! mcap-record --example chunk_compression` (30 distinct messages each,
//! 4 MiB chunks, this project's 2-core machine; size as a share of the raw
//! messages, writer time per message):
//!
//! | data | none | lz4 | zstd |
//! | --- | --- | --- | --- |
//! | 211 kB JPEG (1280x720, q85) | 100 %, 0.8 ms | 99.8 %, 1.2 ms | 96.1 %, 4.5 ms |
//! | 720 kB PointCloud2 (30k points) | 100 %, 1.9 ms | 84.7 %, 4.6 ms | 66.1 %, 14.9 ms |
//!
//! JPEG does not compress (4 % for 3.7 ms more per frame: six cameras at
//! 30 fps would spend most of a core on it), and the cameras are most of
//! the bytes of a HydraView recording, so the default is
//! [`Compression::None`]. A LiDAR-only recording saves a third with
//! [`Compression::Zstd`] at 10 Hz for about 15 % of a core.
//!
//! ## Crash safety
//!
//! Each chunk is built in memory and written in one go when it closes (at
//! `chunk_size`, or after `flush_interval`, 1 s by default); a SIGKILL
//! leaves complete chunks plus at most one torn record, and readers that
//! scan (Python's `NonSeekingReader`, rust `mcap::MessageStream`) read
//! every complete chunk (tests/crash_truncation.rs kills a recording
//! process to check). [`Recording::finish`] (or dropping the
//! [`Recording`]) writes the summary and footer.
//!
//! ## The write path
//!
//! The MCAP writer runs in its seeking mode over an in-memory, 4096-byte
//! aligned buffer (the chunk header is rewritten there when the chunk
//! closes), which reaches the file only after a chunk closed, with
//! `O_DIRECT` where the filesystem takes it (page cache otherwise, said
//! once in the log): each message is copied once, into that buffer, and
//! the kernel's copy into the page cache — 57 % of the writer thread's
//! CPU before (BENCHMARKS.md, sessions 9 and 10) — is gone. The file is
//! `set_len` to its true length after every write, so it never ends in
//! block padding. See `aligned_file.rs` for the alignment rules.
//!
//! Measured (BENCHMARKS.md, "Recorder write path", 320x240 bench, old and
//! new interleaved): the writer thread takes 0.37–0.53 of its old CPU
//! time, the recorder's threads 0.8–1.3 % of a core instead of 1.7–2.6 %.
//! What was looked at and kept or left:
//!
//! - the mcap crate's own copy into its chunk buffer (`disable_seeking`
//!   mode) is gone with the seeking mode: the one copy left is into the
//!   aligned buffer, a third of the writer thread now;
//! - the chunk CRCs stay: two passes per uncompressed chunk (the chunk's
//!   and the crate's CRC of the written bytes, folded into the
//!   data-section CRC) are about 0.2 % of a core, and they are what lets a
//!   reader reject a chunk damaged by a power loss; off, the data-section
//!   CRC would have to go too;
//! - `hv-record` (the raw inputs' CDR encoding, ~0.2 % of a core) is
//!   unchanged: the writer takes a message as one slice, so the JPEG is
//!   copied behind its CDR header once, there.
//!
//! ```no_run
//! use std::collections::BTreeMap;
//! use mcap_record::Recorder;
//! use ros2_msgs::sensor_msgs::PointCloud2;
//! use ros2_msgs::RosMessage;
//!
//! let mut rec = Recorder::new("/data/hv_%Y%m%d_%H%M%S.mcap").rotate_size(2 << 30);
//! let points = rec.add_channel("/velodyne_points", PointCloud2::TYPE_NAME, &PointCloud2::schema());
//! rec.add_metadata("hydraview", BTreeMap::from([("vehicle".into(), "hv1".into())]));
//! let recording = rec.start()?;
//! let cdr: Vec<u8> = Vec::new(); // a PointCloud2 encoded with ros2-msgs
//! recording.try_log(points, 1_700_000_000_000_000_000, 1_700_000_000_000_000_000, cdr);
//! let stats = recording.finish()?;
//! println!("{} messages, {} dropped", stats.messages_written, stats.messages_dropped);
//! # Ok::<(), mcap_record::RecordError>(())
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod aligned_file;
mod error;
pub mod path_pattern;
mod recorder;

pub use error::RecordError;
pub use recorder::{ChannelId, Compression, Recorder, Recording, Stats, DEFAULT_WAKE_INTERVAL};
