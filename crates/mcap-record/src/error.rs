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
    #[error("writing recording file {path} failed: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The error and its causes, e.g. `I/O error ...: No space left on device (os error 28)`.
        reason: String,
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

impl RecordError {
    /// A write error on `path`, its reason spelled out down to the OS error.
    pub(crate) fn write(path: &std::path::Path, error: mcap::McapError) -> Self {
        let mut reason = error.to_string();
        let mut cause = std::error::Error::source(&error);
        while let Some(c) = cause {
            reason.push_str(": ");
            reason.push_str(&c.to_string());
            cause = c.source();
        }
        RecordError::Write {
            path: path.to_owned(),
            reason,
            source: Arc::new(error),
        }
    }
}
