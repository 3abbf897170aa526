//! MCAP recorder (work in progress).
