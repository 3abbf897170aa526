//! Recording errors.

use std::path::PathBuf;
use std::sync::Arc;

/// Why a recording could not start or stopped. Cloneable (sources are
/// shared) so that [`crate::Stats`] can hold the last one.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RecordError {
    /// A recording file could not be created (read-only or missing
    /// directory, permissions).
    #[error("cannot create recording file {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: Arc<std::io::Error>,
    },
    /// Writing to a recording file failed (disk full, I/O error).
    #[error("writing recording file {path} failed: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The MCAP writer's error (wrapping the OS error).
        #[source]
        source: Arc<mcap::McapError>,
    },
    /// The writer thread could not be started.
    #[error("cannot start the recorder thread: {0}")]
    Spawn(#[source] Arc<std::io::Error>),
    /// The writer thread panicked.
    #[error("the recorder thread panicked")]
    WriterPanicked,
}
