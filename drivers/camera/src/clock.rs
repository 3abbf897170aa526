//! The host's CLOCK_MONOTONIC, read only by the I/O layers (tasks, devices, CLI).

/// CLOCK_MONOTONIC now, in nanoseconds.
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux,
    // so the call cannot fail and only writes `ts`.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    // Monotonic time is non-negative.
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn advances() {
        let a = super::monotonic_now_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = super::monotonic_now_ns();
        assert!(b >= a + 2_000_000, "{a} {b}");
    }
}
