//! The shared memory a publisher maps is what its `Qos` says it is, and
//! the QoS asked for is the one the service gets. It counts the `/dev/shm`
//! mappings of this process only (`/proc/self/maps`), so other processes'
//! iceoryx2 services (tests running beside it) do not count, and its tests
//! take turns (`SHM`) so that one's segments are not counted as another's.

use std::collections::HashMap;
use std::sync::Mutex;

use hydraview::fusion::{FusedLayout, LayerKind};
use hydraview::transport::{FusedPublisher, PointsPublisher, Qos, ViewPublisher};

/// Held while a test creates publishers and measures its mappings.
static SHM: Mutex<()> = Mutex::new(());

/// Bytes this process maps of each `/dev/shm` file.
fn shm_files() -> HashMap<String, u64> {
    let maps = std::fs::read_to_string("/proc/self/maps").expect("/proc/self/maps");
    let mut files: HashMap<String, u64> = HashMap::new();
    for line in maps.lines() {
        let mut fields = line.split_whitespace();
        let (Some(range), Some(path)) = (fields.next(), fields.nth(4)) else {
            continue;
        };
        if !path.starts_with("/dev/shm/") {
            continue;
        }
        let Some((start, end)) = range.split_once('-') else {
            continue;
        };
        let (Ok(start), Ok(end)) = (u64::from_str_radix(start, 16), u64::from_str_radix(end, 16))
        else {
            continue;
        };
        *files.entry(path.to_string()).or_default() += end.saturating_sub(start);
    }
    files
}

/// Runs `create` and returns what it returned and the bytes of the
/// `/dev/shm` files it mapped meanwhile.
fn grown_by<T>(create: impl FnOnce() -> T) -> (T, u64) {
    let before = shm_files();
    let made = create();
    let after = shm_files();
    let grown = after
        .iter()
        .filter(|(name, _)| !before.contains_key(*name))
        .map(|(_, len)| *len)
        .sum();
    (made, grown)
}

/// The data segment dominates; management segments add a few pages.
fn assert_close(what: &str, grown: u64, data: u64, predicted: u64) {
    println!("{what}: predicted {predicted} B, mapped {grown} B of /dev/shm");
    assert!(
        grown >= data,
        "{what}: mapped {grown} B, less than the {data} B of samples"
    );
    assert!(
        grown <= predicted + predicted / 20,
        "{what}: mapped {grown} B, more than 5 % over the stated {predicted} B"
    );
}

#[test]
fn six_vga_cameras_map_what_qos_predicts() {
    let _turn = SHM.lock().unwrap_or_else(|e| e.into_inner());
    // The shipped rig: six 640×480 cameras, RGB + depth + intensity.
    let layout = FusedLayout::new(
        &[(640, 480); 6],
        &[LayerKind::Rgb, LayerKind::Depth, LayerKind::Intensity],
    )
    .unwrap();
    let (publisher, grown) = grown_by(|| {
        FusedPublisher::builder()
            .prefix(&format!("hvtest-{}-qos", std::process::id()))
            .cameras(&layout)
            .create()
            .expect("publisher")
    });
    let predicted = publisher.shared_memory_bytes();
    assert_eq!(publisher.qos(), Qos::FRAMES);
    assert_eq!(
        predicted,
        Qos::FRAMES.shared_memory_bytes(layout.total_size(), 3328)
    );
    println!(
        "payload {} B, {} samples",
        layout.total_size(),
        Qos::FRAMES.samples()
    );
    // The f32 depth layers need a 4-aligned payload start without an
    // explicit payload alignment: the typed views check it.
    let mut sample = publisher.loan().expect("loan");
    assert_eq!(sample.payload_mut().as_ptr() as usize % 8, 0);
    assert_eq!(sample.cameras_mut().expect("typed views").len(), 6);
    drop(sample);
    assert_close(
        "fused, FRAMES",
        grown,
        layout.total_size() as u64 * Qos::FRAMES.samples() as u64,
        predicted,
    );
}

/// `transport.max_subscribers` ends up as `Qos::with_max_subscribers` on
/// the builders: the service is opened with it and the mapped memory
/// shrinks or grows with it.
#[test]
fn max_subscribers_sizes_what_is_mapped() {
    let _turn = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let layout = FusedLayout::new(&[(320, 240); 6], &LayerKind::ALL).unwrap();
    let prefix = format!("hvtest-{}-qos-subs", std::process::id());
    let mut mapped = Vec::new();
    for n in [1, 2, 6] {
        let qos = Qos::FRAMES.with_max_subscribers(n);
        let (publisher, grown) = grown_by(|| {
            FusedPublisher::builder()
                .prefix(&format!("{prefix}-{n}"))
                .cameras(&layout)
                .qos(qos)
                .create()
                .expect("publisher")
        });
        assert_eq!(publisher.qos(), qos);
        assert_eq!(publisher.qos().max_subscribers, n);
        let predicted = publisher.shared_memory_bytes();
        assert_eq!(
            predicted,
            qos.shared_memory_bytes(layout.total_size(), 3328)
        );
        assert_close(
            &format!("fused, {n} subscribers"),
            grown,
            layout.total_size() as u64 * qos.samples() as u64,
            predicted,
        );
        mapped.push(grown);
    }
    // 3, 5 and 13 samples: each extra subscriber costs two frames.
    assert!(mapped[0] < mapped[1] && mapped[1] < mapped[2], "{mapped:?}");

    let qos = Qos::POINTS.with_max_subscribers(2);
    let (points, grown) = grown_by(|| {
        PointsPublisher::builder()
            .prefix(&prefix)
            .qos(qos)
            .create()
            .expect("points publisher")
    });
    assert_eq!(points.qos(), qos);
    assert_close(
        "points, 2 subscribers",
        grown,
        points.max_points() as u64 * 32 * qos.samples() as u64,
        points.shared_memory_bytes(),
    );
}

/// A view publisher defaults to the smaller `Qos::VIEWS` budget.
#[test]
fn views_default_to_the_view_budget() {
    let _turn = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let layout = FusedLayout::new(&[(640, 480); 6], &LayerKind::ALL).unwrap();
    let (view, grown) = grown_by(|| {
        ViewPublisher::builder()
            .prefix(&format!("hvtest-{}-qos-view", std::process::id()))
            .camera(&layout, 2)
            .create()
            .expect("view publisher")
    });
    assert_eq!(view.qos(), Qos::VIEWS);
    let payload = view.layout().total_size();
    assert_eq!(payload, 640 * 480 * 13);
    assert_close(
        "view 2, VIEWS",
        grown,
        payload as u64 * Qos::VIEWS.samples() as u64,
        view.shared_memory_bytes(),
    );
    // Six of these are what the views cost the daemon.
    println!(
        "six 640x480 views: {} B with VIEWS, {} B with FRAMES",
        6 * view.shared_memory_bytes(),
        6 * Qos::FRAMES.shared_memory_bytes(
            payload,
            std::mem::size_of::<hydraview::transport::ViewHeader>()
        )
    );
}

/// A HydraView process creates its iceoryx2 nodes with an explicit config,
/// so iceoryx2 no longer warns at start that it found no config file; its
/// other output stays. `hydraview view` with nothing to subscribe to makes
/// a node and then fails: the quickest process that does.
#[test]
fn no_config_file_warning_at_start() {
    let _turn = SHM.lock().unwrap_or_else(|e| e.into_inner());
    // Nowhere iceoryx2 would find a file, but /etc (the machine's).
    let dir = std::env::temp_dir().join(format!("hv-qos-noconfig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hydraview"))
        .args(["view", "--wait", "0", "--prefix"])
        .arg(format!("hvtest-{}-noservice", std::process::id()))
        .current_dir(&dir)
        .env("HOME", &dir)
        .env("RUST_LOG", "info")
        .output()
        .expect("running hydraview view");
    let _ = std::fs::remove_dir_all(&dir);
    // iceoryx2's console logger writes to stderr; stdout is read too so
    // that a logger on the other stream cannot hide the warning.
    let stderr = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    println!("{stderr}");
    // It did get as far as iceoryx2: the service is missing, not the node.
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("noservice"), "{stderr}");
    assert!(!stderr.contains("No config file was loaded"), "{stderr}");
    assert!(!stderr.contains("global_config"), "{stderr}");
}
