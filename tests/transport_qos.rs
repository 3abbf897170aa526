//! The shared memory a fused publisher maps is what `Qos` says it is.
//! Alone in its test binary: it measures `/dev/shm` before and after.

use std::collections::HashMap;

use hydraview::fusion::{FusedLayout, LayerKind};
use hydraview::transport::{FusedPublisher, Qos};

fn shm_files() -> HashMap<String, u64> {
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm must exist for iceoryx2")
        .filter_map(Result::ok)
        .filter_map(|e| Some((e.file_name().into_string().ok()?, e.metadata().ok()?.len())))
        .collect()
}

#[test]
fn six_vga_cameras_map_what_qos_predicts() {
    // The shipped rig: six 640×480 cameras, RGB + depth + intensity.
    let layout = FusedLayout::new(
        &[(640, 480); 6],
        &[LayerKind::Rgb, LayerKind::Depth, LayerKind::Intensity],
    )
    .unwrap();
    let before = shm_files();
    let publisher = FusedPublisher::builder()
        .prefix(&format!("hvtest-{}-qos", std::process::id()))
        .cameras(&layout)
        .create()
        .expect("publisher");
    let after = shm_files();
    let grown: u64 = after
        .iter()
        .filter(|(name, _)| !before.contains_key(*name))
        .map(|(_, len)| *len)
        .sum();
    for (name, len) in after.iter().filter(|(n, _)| !before.contains_key(*n)) {
        println!("new {name} {len}");
    }
    let predicted = publisher.shared_memory_bytes();
    assert_eq!(
        predicted,
        Qos::FRAMES.shared_memory_bytes(layout.total_size(), 2688)
    );
    println!(
        "payload {} B, {} samples, predicted {predicted} B, /dev/shm grew {grown} B",
        layout.total_size(),
        Qos::FRAMES.samples()
    );
    // The f32 depth layers need a 4-aligned payload start without an
    // explicit payload alignment: the typed views check it.
    let mut sample = publisher.loan().expect("loan");
    assert_eq!(sample.payload_mut().as_ptr() as usize % 8, 0);
    assert_eq!(sample.cameras_mut().expect("typed views").len(), 6);
    drop(sample);
    // The data segment dominates; management segments add a few pages.
    assert!(grown >= layout.total_size() as u64 * Qos::FRAMES.samples() as u64);
    assert!(
        grown <= predicted + predicted / 20,
        "mapped {grown} B, more than 5 % over the stated {predicted} B"
    );
}
