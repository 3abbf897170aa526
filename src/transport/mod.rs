//! The iceoryx2 0.10 transport: zero-copy publish-subscribe of fused
//! frames, colored points and per-camera views, each with an event service
//! of the same name so subscribers sleep until a sample is there.
//!
//! Services (the prefix is configurable, `hydraview` by default):
//!
//! | service | user header | payload |
//! | --- | --- | --- |
//! | `<prefix>/fused` | [`FusedHeader`] | `[u8]`: the cameras' layers |
//! | `<prefix>/points` | [`PointsHeader`] | `[ColoredPoint]` |
//! | `<prefix>/view/<i>` | [`ViewHeader`] | `[u8]`: camera `i`'s layers |
//!
//! Publishers write in place: [`FusedPublisher::loan`] hands out a sample
//! whose payload the caller decodes and fuses into, then `send` stamps the
//! sequence and time and wakes the listeners. `docs/wire-format.md` is the
//! reference for other languages. This is the only module besides the
//! drivers with `unsafe` (the shared-memory sample is handed out as bytes).
//!
//! [`ColoredPoint`]: crate::fusion::ColoredPoint

mod channel;
mod cleanup;
mod error;
pub mod header;
mod publisher;
mod qos;
mod subscriber;

pub use cleanup::{
    cleanup_stale_resources, iceoryx2_search_path, read_iceoryx2_config, use_iceoryx2_config,
    CleanupReport, Iceoryx2ConfigSource, NodeOptions,
};
pub use error::TransportError;
pub use header::{
    CameraEntry, FusedHeader, PointsHeader, ViewHeader, WireLayer, MAX_CAMERAS, MAX_LAYERS,
    WIRE_MAGIC, WIRE_VERSION,
};
pub use publisher::{
    FusedPublisher, FusedPublisherBuilder, FusedSample, PointsPublisher, PointsPublisherBuilder,
    PointsSample, ViewPublisher, ViewPublisherBuilder, ViewSample,
};
pub use qos::Qos;
pub use subscriber::{RawSample, RawSubscriber, RawSubscriberBuilder};

/// The iceoryx2 service flavour every HydraView port uses: inter-process,
/// with ports that may move between threads (the pipeline's workers).
pub type IpcService = iceoryx2::service::ipc_threadsafe::Service;

/// Service prefix used when none is configured.
pub const DEFAULT_PREFIX: &str = "hydraview";

/// Event id a publisher notifies after every sent sample.
pub const SAMPLE_SENT_EVENT: usize = 1;

/// `<prefix>/fused`.
pub fn fused_service_name(prefix: &str) -> String {
    format!("{prefix}/fused")
}

/// `<prefix>/points`.
pub fn points_service_name(prefix: &str) -> String {
    format!("{prefix}/points")
}

/// `<prefix>/view/<camera>`.
pub fn view_service_name(prefix: &str, camera: usize) -> String {
    format!("{prefix}/view/{camera}")
}

/// CLOCK_MONOTONIC now, ns: the transport stamps `publish_ns` itself so
/// every subscriber measures latency against the same instant.
pub fn monotonic_now_ns() -> u64 {
    camera::clock::monotonic_now_ns()
}
