//! Replay pacing (in progress).
