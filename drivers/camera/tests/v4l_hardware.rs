//! The real V4L2 path, against the first streaming capture device found. On a machine
//! without one (this project's build machine has no V4L2 in its kernel) each test prints
//! that it was skipped and why, and returns.

use std::sync::Arc;
use std::time::Duration;

use camera::v4l_device::list_devices;
use camera::{
    CameraTask, CaptureSettings, Device, Exposure, FrameRing, ModeRequest, PixelFormat,
    StampConfig, V4lConfig, V4lDevice, V4lOpener,
};

/// The first capture device and a mode it offers (640x480 preferred).
fn first_camera() -> Option<(std::path::PathBuf, ModeRequest)> {
    let devices = list_devices();
    if devices.is_empty() {
        eprintln!("SKIPPED: no /dev/video* nodes (no V4L2 devices on this machine)");
        return None;
    }
    for d in devices.iter().filter(|d| d.is_capture) {
        for f in &d.caps.formats {
            let Some(format) = PixelFormat::from_fourcc(f.fourcc) else {
                continue;
            };
            let mut sizes: Vec<_> = f.sizes.iter().collect();
            sizes.sort_by_key(|s| (s.width != 640 || s.height != 480, s.width * s.height));
            for s in sizes {
                for fps in [30u32, 15, 10, 5] {
                    let m = ModeRequest {
                        format,
                        width: s.width,
                        height: s.height,
                        fps,
                    };
                    if camera::format::negotiate(&d.node, &d.caps, m).is_ok() {
                        let path = d.by_path.first().cloned().unwrap_or_else(|| d.node.clone());
                        return Some((path, m));
                    }
                }
            }
        }
    }
    eprintln!("SKIPPED: V4L2 nodes exist but none is a streaming MJPEG/YUYV capture device");
    None
}

#[test]
fn lists_devices_without_panicking() {
    let devices = list_devices();
    if devices.is_empty() {
        eprintln!("SKIPPED (listing is empty): no /dev/video* nodes on this machine");
    }
    for d in devices {
        assert!(d.node.to_string_lossy().starts_with("/dev/video"));
    }
}

#[test]
fn opens_streams_and_stamps_real_frames() {
    let Some((path, mode)) = first_camera() else {
        return;
    };
    let cfg = V4lConfig {
        path: path.clone(),
        mode,
        buffer_count: 4,
        exposure: Exposure::Auto,
        controls: Vec::new(),
    };
    let mut dev = V4lDevice::open(&cfg).expect("open a listed capture device");
    assert!(dev.buffer_count() >= 2);
    dev.start().expect("STREAMON");
    let mut core = camera::CaptureCore::new(CaptureSettings::new("hw", StampConfig::default()));
    let mut got = 0;
    let mut last_time = 0;
    while got < 10 {
        assert!(dev.wait_ready(2000).expect("poll"), "no frame within 2 s");
        let m = dev.mode();
        let raw = match dev.dequeue() {
            Ok(r) => r,
            Err(camera::DeviceError::WouldBlock { .. }) => continue,
            Err(e) => panic!("{e}"),
        };
        let now = camera::clock::monotonic_now_ns();
        if let Ok(meta) = core.on_buffer(&raw, m, now) {
            assert!(meta.time_ns <= now, "frame time after its arrival");
            assert!(meta.time_ns > last_time, "times increase");
            last_time = meta.time_ns;
            got += 1;
        }
    }
}

#[test]
fn capture_task_fills_ring_from_real_device() {
    let Some((path, mode)) = first_camera() else {
        return;
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let ring = Arc::new(FrameRing::new(8, 1 << 20));
    let opener = V4lOpener {
        config: V4lConfig {
            path,
            mode,
            buffer_count: 4,
            exposure: Exposure::Auto,
            controls: vec![],
        },
    };
    let task = CameraTask::new(
        opener,
        CaptureSettings::new("hw", StampConfig::default()),
        ring.clone(),
    );
    let r = rt.block_on(task.run(tokio::time::sleep(Duration::from_secs(2))));
    assert!(r.is_ok(), "{r:?}");
    assert!(ring.len() >= 2, "ring has {} frames after 2 s", ring.len());
}
