//! Reading HydraView from another process: typed, validated access to the
//! fused frames, the colored points and the per-camera views, straight in
//! shared memory.
//!
//! The subscribers live in the `hydraview-wire` crate, which is all a
//! subscribing process needs to build (`hydraview_wire::subscribe`); this
//! module is their old path inside the daemon crate.

pub use hydraview_wire::subscribe::*;
