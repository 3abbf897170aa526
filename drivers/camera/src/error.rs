//! Errors of the device seam, classified by what the capture loop should do about them.

use std::io;
use std::path::PathBuf;

/// An error from a [`crate::Device`] call, already sorted into the cases the capture loop
/// treats differently. `op` names the V4L2 call (`"VIDIOC_DQBUF"`, `"open"`, …).
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// No buffer is ready yet (EAGAIN on a non-blocking fd): wait for readiness and retry.
    #[error("{op}: no buffer ready (EAGAIN)")]
    WouldBlock {
        /// The call that returned EAGAIN.
        op: &'static str,
    },
    /// A signal interrupted the call (EINTR): retry at once.
    #[error("{op}: interrupted (EINTR)")]
    Interrupted {
        /// The call that was interrupted.
        op: &'static str,
    },
    /// The device is gone (ENODEV, ENXIO, ENOENT on reopen): unplugged; reopen with backoff.
    #[error("{op} on {device}: device gone ({error})")]
    Gone {
        /// The call that failed.
        op: &'static str,
        /// Device path.
        device: PathBuf,
        /// The OS error (shown in the message, so not chained as a source).
        error: io::Error,
    },
    /// An I/O error from the driver (EIO, EPIPE, …): the stream is broken; reopen with backoff.
    #[error("{op} on {device}: I/O error ({error})")]
    Io {
        /// The call that failed.
        op: &'static str,
        /// Device path.
        device: PathBuf,
        /// The OS error (shown in the message, so not chained as a source).
        error: io::Error,
    },
    /// A replayed recording has no more frames.
    #[error("{device}: end of recording")]
    EndOfStream {
        /// The recording directory.
        device: PathBuf,
    },
}

impl DeviceError {
    /// Sort an OS error from `op` on `device` into the case the capture loop acts on.
    pub fn from_io(op: &'static str, device: &std::path::Path, source: io::Error) -> Self {
        match source.raw_os_error() {
            Some(libc::EAGAIN) => DeviceError::WouldBlock { op },
            Some(libc::EINTR) => DeviceError::Interrupted { op },
            Some(libc::ENODEV) | Some(libc::ENXIO) | Some(libc::ENOENT) | Some(libc::ESHUTDOWN) => {
                DeviceError::Gone {
                    op,
                    device: device.to_path_buf(),
                    error: source,
                }
            }
            _ if source.kind() == io::ErrorKind::WouldBlock => DeviceError::WouldBlock { op },
            _ if source.kind() == io::ErrorKind::Interrupted => DeviceError::Interrupted { op },
            _ => DeviceError::Io {
                op,
                device: device.to_path_buf(),
                error: source,
            },
        }
    }

    /// What the capture loop should do about this error.
    pub fn recovery(&self) -> Recovery {
        match self {
            DeviceError::WouldBlock { .. } => Recovery::WaitReady,
            DeviceError::Interrupted { .. } => Recovery::RetryNow,
            DeviceError::Gone { .. } | DeviceError::Io { .. } => Recovery::Reopen,
            DeviceError::EndOfStream { .. } => Recovery::Finish,
        }
    }
}

/// The capture loop's response to a [`DeviceError`] or a bad frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// Wait for the fd to become readable, then call again (EAGAIN).
    WaitReady,
    /// Call again immediately (EINTR).
    RetryNow,
    /// Close the device and reopen it after a backoff delay.
    Reopen,
    /// Stop this camera's task cleanly (end of a replayed recording).
    Finish,
}

/// Why a device could not be opened and configured as asked.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The OS refused an operation while opening or configuring.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The device cannot give the requested format, size or rate.
    #[error(transparent)]
    Unsupported(#[from] crate::format::NegotiationError),
    /// The device is not a streaming video capture device.
    #[error("{device}: not a streaming video capture device (capabilities {caps})")]
    NotCapture {
        /// Device path.
        device: PathBuf,
        /// What it reported.
        caps: String,
    },
    /// The driver accepted a format but set a different one.
    #[error("{device}: asked for {asked}, driver set {got}")]
    Adjusted {
        /// Device path.
        device: PathBuf,
        /// What the config asked.
        asked: String,
        /// What the driver answered.
        got: String,
    },
    /// A control (exposure, …) could not be set.
    #[error("{device}: control {control}: {source}")]
    Control {
        /// Device path.
        device: PathBuf,
        /// Control name.
        control: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// A recording could not be opened for replay.
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
}

impl OpenError {
    /// What the supervisor should do: reopen later when the device may come back, or give up
    /// because the configuration itself is wrong.
    pub fn is_transient(&self) -> bool {
        match self {
            OpenError::Device(e) => e.recovery() != Recovery::Finish,
            OpenError::Recording(_) => false,
            OpenError::Unsupported(_)
            | OpenError::NotCapture { .. }
            | OpenError::Adjusted { .. }
            | OpenError::Control { .. } => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn err(code: i32) -> DeviceError {
        DeviceError::from_io(
            "VIDIOC_DQBUF",
            Path::new("/dev/video0"),
            io::Error::from_raw_os_error(code),
        )
    }

    #[test]
    fn errno_classification() {
        assert_eq!(err(libc::EAGAIN).recovery(), Recovery::WaitReady);
        assert_eq!(err(libc::EINTR).recovery(), Recovery::RetryNow);
        assert!(matches!(err(libc::ENODEV), DeviceError::Gone { .. }));
        assert_eq!(err(libc::ENODEV).recovery(), Recovery::Reopen);
        assert!(matches!(err(libc::EIO), DeviceError::Io { .. }));
        assert_eq!(err(libc::EIO).recovery(), Recovery::Reopen);
        assert_eq!(err(libc::EPIPE).recovery(), Recovery::Reopen);
        let msg = err(libc::ENODEV).to_string();
        assert!(
            msg.contains("/dev/video0") && msg.contains("VIDIOC_DQBUF"),
            "{msg}"
        );
    }

    #[test]
    fn open_errors_transient_only_when_device_may_return() {
        assert!(OpenError::Device(err(libc::ENODEV)).is_transient());
        let bad = OpenError::NotCapture {
            device: "/dev/video9".into(),
            caps: "metadata".into(),
        };
        assert!(!bad.is_transient());
    }
}
