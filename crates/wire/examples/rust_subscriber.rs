//! Subscribe to HydraView's fused frames from Rust: no copy, typed layers,
//! and only the `hydraview-wire` crate to build (iceoryx2, bytemuck,
//! thiserror), not the daemon.
//!
//! ```sh
//! cargo run --release -p hydraview-wire --example rust_subscriber -- [prefix] [frames]
//! ```
//!
//! Prints, per frame, each camera's status and how many of its pixels got
//! a LiDAR point, with the nearest depth.

use std::time::Duration;

use hydraview_wire::FusedSubscriber;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "hydraview".to_owned());
    let frames: u64 = match args.next() {
        Some(n) => n.parse()?,
        None => 10,
    };

    let sub = FusedSubscriber::builder()
        .prefix(&prefix)
        .open_timeout(Duration::from_secs(10))
        .create()?;

    for _ in 0..frames {
        // Sleeps on the service's event until the daemon sends.
        let Some(frame) = sub.wait(Duration::from_secs(5))? else {
            eprintln!("no frame within 5 s");
            break;
        };
        let h = frame.header();
        print!(
            "scan {:>6}  latency {:>6.2} ms ",
            h.scan_seq,
            frame.latency_ns() as f64 / 1e6
        );
        for (i, cam) in frame.cameras().iter().enumerate() {
            // Slices straight into shared memory, checked against the header.
            let layers = frame.layers(i)?;
            let hits = layers
                .depth
                .map_or(0, |d| d.iter().filter(|&&z| z > 0.0).count());
            let nearest = layers
                .depth
                .and_then(|d| d.iter().copied().filter(|&z| z > 0.0).reduce(f32::min));
            print!(
                " | cam{i} {:?} {:+.1} ms {hits} px nearest {:.1} m",
                cam.sync_status(),
                cam.gap_ns as f64 / 1e6,
                nearest.unwrap_or(0.0)
            );
        }
        println!();
        // Dropping `frame` here hands the sample back before the next one.
    }
    Ok(())
}
