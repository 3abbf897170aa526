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
//! reference for other languages.
//!
//! The wire format (headers, layout, QoS, service names, node setup) and
//! the subscribers live in the `hydraview-wire` crate, one definition for
//! the daemon and every subscriber; they are re-exported here at their old
//! paths. The publishers are the daemon's and stay here. This module and
//! that crate are the only places besides the drivers with `unsafe` (the
//! shared-memory sample is handed out as bytes).
//!
//! [`ColoredPoint`]: crate::fusion::ColoredPoint

mod channel;
mod config;
mod publisher;

pub use config::{read_iceoryx2_config, use_iceoryx2_config};
pub use header::{
    CameraEntry, FusedHeader, PointsHeader, ViewHeader, WireLayer, MAX_CAMERAS, MAX_LAYERS,
    WIRE_MAGIC, WIRE_VERSION,
};
pub use hydraview_wire::header;
pub use hydraview_wire::node::{
    cleanup_stale_resources, iceoryx2_search_path, CleanupReport, Iceoryx2ConfigSource, NodeOptions,
};
pub use hydraview_wire::{
    fused_service_name, monotonic_now_ns, points_service_name, view_service_name, IpcService, Qos,
    RawSample, RawSubscriber, RawSubscriberBuilder, TransportError, DEFAULT_PREFIX,
    SAMPLE_SENT_EVENT,
};
pub use publisher::{
    FusedPublisher, FusedPublisherBuilder, FusedSample, PointsPublisher, PointsPublisherBuilder,
    PointsSample, ViewPublisher, ViewPublisherBuilder, ViewSample,
};
