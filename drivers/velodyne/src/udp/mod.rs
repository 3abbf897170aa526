//! UDP receiver (in progress).
