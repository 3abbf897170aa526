//! A recording cut off without `finish()` (copy of the file mid-recording,
//! a real SIGKILL of a recording process, a torn last chunk) still gives
//! every message of its complete chunks to a reader that scans: the rust
//! `mcap` linear reader and, with `HYDRAVIEW_PYTHON`, Python's `NonSeekingReader`.

mod support;

use std::time::Duration;

use mcap_record::{Compression, Recorder};
use support::*;

/// Messages of 4 KiB in 16 KiB chunks: a chunk closes every 4-5 messages.
const CHUNK: u64 = 16 * 1024;

fn check_prefix(scan: &Scan, at_least: u64) -> u64 {
    let n = scan.per_topic.get(POINTS_TOPIC).copied().unwrap_or(0);
    assert!(
        n >= at_least,
        "only {n} messages read (error {:?})",
        scan.error
    );
    assert_eq!(
        scan.sequences[POINTS_TOPIC],
        (1..=n as u32).collect::<Vec<_>>()
    );
    n
}

#[test]
fn a_copy_before_finish_reads_all_complete_chunks() {
    let dir = scratch_dir("copy-before-finish");
    let mut rec = Recorder::new(dir.join("live.mcap").to_string_lossy())
        .chunk_size(CHUNK)
        .compression(Compression::Zstd)
        .flush_interval(None);
    let (points, _) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    let n = 50u64;
    for i in 0..n {
        assert!(recording.try_log(points, i, i, cloud(i, 165))); // ~4 KiB
    }
    wait_until(|| recording.stats().messages_written == n);
    let path = recording.stats().files[0].clone();
    let copy = dir.join("killed.mcap");
    std::fs::copy(&path, &copy).expect("copy");
    let bytes = std::fs::read(&copy).expect("read");
    // No summary, no footer: a reader must scan.
    assert!(
        mcap::Summary::read(&bytes).is_err()
            || mcap::Summary::read(&bytes).ok().flatten().is_none()
    );
    let scan = rust_scan(&copy);
    // At most the open chunk (< CHUNK + one message) is missing.
    let read = check_prefix(&scan, n - 6);
    assert!(read < n, "the open chunk cannot be in the copy yet");
    // A torn last record (kill during a chunk write): cut 100 bytes more.
    let torn = rust_scan_bytes(&bytes[..bytes.len() - 100]);
    let torn_read = check_prefix(&torn, n - 12);
    assert!(torn_read < read);

    if let Some(python) = python("Python NonSeekingReader on a truncated recording") {
        let cut = dir.join("torn.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() - 100]).expect("write torn");
        let out = python_read(&python, "scan", &[copy.clone(), cut.clone()]);
        assert_eq!(
            out[copy.to_string_lossy().as_ref()]["messages"][POINTS_TOPIC],
            read
        );
        assert_eq!(
            out[cut.to_string_lossy().as_ref()]["messages"][POINTS_TOPIC],
            torn_read
        );
    }
    let stats = recording.finish().expect("finish");
    assert_eq!(rust_scan(&stats.files[0]).per_topic[POINTS_TOPIC], n);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The child side of the SIGKILL test: records until killed.
#[test]
fn sigkill_child_records_until_killed() {
    let Ok(pattern) = std::env::var("MCAP_RECORD_SIGKILL_CHILD") else {
        return; // only as the child of sigkill_leaves_complete_chunks_readable
    };
    let mut rec = Recorder::new(pattern)
        .chunk_size(CHUNK)
        .flush_interval(Some(Duration::from_millis(20)));
    let (points, _) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    for i in 0.. {
        recording.try_log(points, i, i, cloud(i, 165));
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn sigkill_leaves_complete_chunks_readable() {
    if std::env::var("MCAP_RECORD_SIGKILL_CHILD").is_ok() {
        return;
    }
    let dir = scratch_dir("sigkill");
    let path = dir.join("killed.mcap");
    let mut child = std::process::Command::new(std::env::current_exe().expect("test binary"))
        .args([
            "--exact",
            "sigkill_child_records_until_killed",
            "--nocapture",
        ])
        .env("MCAP_RECORD_SIGKILL_CHILD", &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("spawn child");
    wait_until(|| {
        std::fs::metadata(&path)
            .map(|m| m.len() > 8 * CHUNK)
            .unwrap_or(false)
    });
    child.kill().expect("SIGKILL"); // std's kill is SIGKILL on Unix
    let _ = child.wait();
    let scan = rust_scan(&path);
    let read = check_prefix(&scan, 10);
    if let Some(python) = python("Python NonSeekingReader on a SIGKILLed recording") {
        let out = python_read(&python, "scan", std::slice::from_ref(&path));
        assert_eq!(
            out[path.to_string_lossy().as_ref()]["messages"][POINTS_TOPIC],
            read
        );
    }
    println!("SIGKILLed recording: {read} messages readable");
    let _ = std::fs::remove_dir_all(&dir);
}
