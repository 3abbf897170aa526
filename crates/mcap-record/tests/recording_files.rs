//! Real files written by the recorder, read back by the rust `mcap`
//! crate and, with `HYDRAVIEW_PYTHON`, by Python's `mcap` and `rosbags`.

mod support;

use std::collections::BTreeMap;
use std::time::Duration;

use mcap_record::{Compression, RecordError, Recorder};
use support::*;

const N: u64 = 40;

#[test]
fn two_channels_read_back_by_rust_and_python() {
    let dir = scratch_dir("two-channels");
    let mut rec = Recorder::new(dir.join("hv_%Y%m%d_%H%M%S.mcap").to_string_lossy())
        .chunk_size(64 * 1024)
        .compression(Compression::Zstd)
        .queue_capacity(4 * N as usize);
    let (points, image) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    for i in 0..N {
        assert!(recording.try_log(points, 1_000 + i * 100, 1_000 + i * 100, cloud(i, 100)));
        assert!(recording.try_log(image, 1_050 + i * 100, 1_050 + i * 100, jpeg(i, 3000)));
    }
    let stats = recording.finish().expect("finish");
    assert_eq!(stats.messages_written, 2 * N);
    assert_eq!(stats.messages_dropped, 0);
    assert_eq!(stats.files_opened, 1);
    let file = &stats.files[0];
    let name = file
        .file_name()
        .expect("name")
        .to_string_lossy()
        .into_owned();
    assert!(
        name.starts_with("hv_20") && name.ends_with(".mcap") && name.len() == 23,
        "{name}"
    );
    assert_eq!(
        std::fs::metadata(file).expect("file").len(),
        stats.bytes_written
    );

    // rust mcap: summary and messages.
    let bytes = std::fs::read(file).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    let stats_record = summary.stats.expect("statistics");
    assert_eq!(stats_record.message_count, 2 * N);
    let scan = rust_scan(file);
    assert_eq!(scan.error, None);
    assert_eq!(scan.per_topic[POINTS_TOPIC], N);
    assert_eq!(scan.per_topic[IMAGE_TOPIC], N);
    assert_eq!(
        scan.sequences[POINTS_TOPIC],
        (1..=N as u32).collect::<Vec<_>>()
    );

    let Some(python) = python("Python mcap/rosbags read of a two-channel recording") else {
        return;
    };
    let out = python_read(&python, "full", std::slice::from_ref(file));
    let f = &out[file.to_string_lossy().as_ref()];
    assert_eq!(f["error"], serde_json::Value::Null, "{f}");
    assert_eq!(f["profile"], "ros2");
    assert_eq!(f["messages"][POINTS_TOPIC], N);
    assert_eq!(f["messages"][IMAGE_TOPIC], N);
    assert_eq!(
        f["schemas"][POINTS_TOPIC],
        serde_json::json!(["sensor_msgs/msg/PointCloud2", "ros2msg", "cdr"])
    );
    assert_eq!(
        f["schemas"][IMAGE_TOPIC][0],
        "sensor_msgs/msg/CompressedImage"
    );
    assert_eq!(f["metadata"][0]["name"], "hydraview");
    assert_eq!(f["metadata"][0]["metadata"]["vehicle"], "hv-test");
    let rb = &f["rosbags"];
    assert_eq!(
        rb["topics"][POINTS_TOPIC],
        serde_json::json!(["sensor_msgs/msg/PointCloud2", N])
    );
    assert_eq!(
        rb["topics"][IMAGE_TOPIC],
        serde_json::json!(["sensor_msgs/msg/CompressedImage", N])
    );
    let c = &rb["clouds"][1];
    assert_eq!(c["frame_id"], "velodyne");
    assert_eq!(c["width"], 100);
    assert_eq!(c["point_step"], 24);
    assert_eq!(c["data_len"], 2400);
    assert_eq!(c["fields"][4], serde_json::json!(["ring", 16, 4]));
    // point 0 of cloud 1: x 0.0, y 1.0 (message index), z -1.0
    let first: Vec<u8> = c["first_bytes"]
        .as_array()
        .expect("bytes")
        .iter()
        .map(|b| b.as_u64().expect("byte") as u8)
        .collect();
    assert_eq!(&first[4..8], &1.0f32.to_le_bytes());
    assert_eq!(&first[8..12], &(-1.0f32).to_le_bytes());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rotation_by_size_gives_several_readable_files_with_metadata() {
    let dir = scratch_dir("rotation");
    // No time fields: every name collides and gets a counter.
    let mut rec = Recorder::new(dir.join("rot.mcap").to_string_lossy())
        .chunk_size(16 * 1024)
        .rotate_size(40 * 1024)
        .compression(Compression::None)
        .queue_capacity(1000);
    let (points, image) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    let mut extra = BTreeMap::new();
    extra.insert("note".to_owned(), "added while recording".to_owned());
    recording.add_metadata("late", extra);
    for i in 0..N {
        assert!(recording.try_log(points, i, i, cloud(i, 100)));
        assert!(recording.try_log(image, i, i, jpeg(i, 2000)));
    }
    let stats = recording.finish().expect("finish");
    assert!(stats.files_opened >= 3, "{stats:?}");
    assert_eq!(stats.files.len() as u64, stats.files_opened);
    assert_eq!(stats.files[0], dir.join("rot.mcap"));
    assert_eq!(stats.files[1], dir.join("rot_1.mcap"));
    let mut total = 0;
    for file in &stats.files {
        let bytes = std::fs::read(file).expect("read");
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("has summary");
        assert_eq!(summary.channels.len(), 2, "{}", file.display());
        assert_eq!(summary.metadata_indexes.len(), 2, "{}", file.display());
        let scan = rust_scan(file);
        assert_eq!(scan.error, None);
        total += scan.per_topic.values().sum::<u64>();
    }
    assert_eq!(total, 2 * N);

    if let Some(python) = python("Python read of rotated recordings") {
        let out = python_read(&python, "full", &stats.files);
        let mut total = 0;
        for file in &stats.files {
            let f = &out[file.to_string_lossy().as_ref()];
            assert_eq!(f["error"], serde_json::Value::Null, "{f}");
            let names: Vec<&str> = f["metadata"]
                .as_array()
                .expect("metadata")
                .iter()
                .map(|m| m["name"].as_str().expect("name"))
                .collect();
            assert_eq!(names, ["hydraview", "late"], "{}", file.display());
            for topic in [POINTS_TOPIC, IMAGE_TOPIC] {
                total += f["messages"][topic].as_u64().unwrap_or(0);
            }
        }
        assert_eq!(total, 2 * N);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rotation_by_duration() {
    let dir = scratch_dir("rotation-duration");
    let mut rec = Recorder::new(dir.join("t.mcap").to_string_lossy())
        .rotate_duration(Duration::from_millis(100))
        .flush_interval(Some(Duration::from_millis(20)));
    let (points, _) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    for i in 0..30 {
        assert!(recording.try_log(points, i, i, cloud(i, 10)));
        std::thread::sleep(Duration::from_millis(10));
    }
    let stats = recording.finish().expect("finish");
    assert!(stats.files_opened >= 2, "{stats:?}");
    let total: u64 = stats
        .files
        .iter()
        .map(|f| rust_scan(f).per_topic.values().sum::<u64>())
        .sum();
    assert_eq!(total, 30);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn read_only_directory_is_a_typed_create_error() {
    let dir = scratch_dir("read-only");
    let ro = dir.join("ro");
    std::fs::create_dir(&ro).expect("dir");
    let mut perms = std::fs::metadata(&ro).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o555);
    std::fs::set_permissions(&ro, perms).expect("chmod");
    // root ignores directory modes: then use sysfs, read-only even for root.
    let target = if std::fs::write(ro.join("probe"), b"x").is_ok() {
        std::path::PathBuf::from("/sys")
    } else {
        ro.clone()
    };
    let pattern = target.join("rec_%Y.mcap");
    let mut rec = Recorder::new(pattern.to_string_lossy());
    two_channels(&mut rec);
    match rec.start() {
        Err(RecordError::Create { path, source }) => {
            assert!(path.starts_with(&target), "{}", path.display());
            assert!(
                matches!(
                    source.kind(),
                    std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem
                ),
                "{source}"
            );
            let message = RecordError::Create { path, source }.to_string();
            assert!(
                message.contains("cannot create recording file"),
                "{message}"
            );
        }
        other => panic!("expected a Create error, got {other:?}"),
    }
    let mut perms = std::fs::metadata(&ro).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o755);
    let _ = std::fs::set_permissions(&ro, perms);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_full_queue_drops_and_counts_without_blocking() {
    let dir = scratch_dir("full-queue");
    let mut rec = Recorder::new(dir.join("q.mcap").to_string_lossy())
        .queue_capacity(2)
        .compression(Compression::Zstd);
    let (points, _) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    let start = std::time::Instant::now();
    let mut accepted = 0u64;
    for i in 0..2000 {
        if recording.try_log(points, i, i, cloud(i, 500)) {
            accepted += 1;
        }
    }
    let elapsed = start.elapsed();
    let stats = recording.finish().expect("finish");
    assert!(stats.messages_dropped > 0, "{stats:?}");
    assert_eq!(stats.messages_written, accepted);
    assert_eq!(stats.messages_written + stats.messages_dropped, 2000);
    assert_eq!(rust_scan(&stats.files[0]).per_topic[POINTS_TOPIC], accepted);
    println!(
        "2000 try_log calls in {elapsed:?}, {} dropped",
        stats.messages_dropped
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The nice value (field 19) of this process's threads named `name`.
fn nice_of(name: &str) -> Vec<i32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")
        .expect("task dir")
        .flatten()
    {
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        if &stat[open + 1..close] == name {
            // After the name: state is field 3, nice field 19.
            if let Some(n) = stat[close + 1..].split_whitespace().nth(16) {
                out.push(n.parse().expect("nice"));
            }
        }
    }
    out
}

#[test]
fn the_writer_thread_takes_the_nice_value_it_is_given() {
    let dir = scratch_dir("writer-nice");
    let mut rec = Recorder::new(dir.join("nice.mcap").to_string_lossy()).writer_nice(19);
    let (points, _) = two_channels(&mut rec);
    let recording = rec.start().expect("start");
    assert!(recording.try_log(points, 1_000, 1_000, cloud(0, 10)));
    // The thread sets it first thing; give it a moment to start.
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    let mut nice = nice_of("mcap-record");
    while !nice.contains(&19) && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
        nice = nice_of("mcap-record");
    }
    assert!(
        nice.contains(&19),
        "mcap-record threads' nice values: {nice:?}"
    );
    let stats = recording.finish().expect("finish");
    assert_eq!(stats.messages_written, 1);
}
