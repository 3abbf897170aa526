//! Serves a counter topic for manual checks with Foxglove or Lichtblick:
//!
//! ```text
//! cargo run -p foxglove-live --example publish_demo [ADDR]
//! ```
//!
//! then open a Foxglove WebSocket connection to `ws://127.0.0.1:8765` (or
//! ADDR) and plot `/counter.data` or watch `/counter` in a Raw Messages panel.
//! Stats are printed every 5 s; Ctrl-C stops it.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use foxglove_live::{Channel, Server};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let addr = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "127.0.0.1:8765".into())
        .parse()?;
    let server = Server::builder()
        .bind(addr)
        .name("hydraview publish_demo")
        .start()?;
    let counter = server.add_channel(Channel::ros2(
        "/counter",
        "std_msgs/msg/UInt32",
        "uint32 data\n",
    ));
    println!("serving /counter on ws://{}", server.local_addr());
    let mut last_stats = Instant::now();
    for n in 0u32.. {
        if server.has_subscribers(counter) {
            // CDR: little-endian encapsulation header, then the u32.
            let mut cdr = vec![0x00, 0x01, 0x00, 0x00];
            cdr.extend_from_slice(&n.to_le_bytes());
            let now = SystemTime::now().duration_since(UNIX_EPOCH)?.as_nanos() as u64;
            server.publish(counter, now, &cdr);
        }
        if last_stats.elapsed() >= Duration::from_secs(5) {
            println!("{:?}", server.stats());
            last_stats = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}
