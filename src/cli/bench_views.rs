//! The view subscriber process of `hydraview bench` (and of the views
//! test): one thread per camera waits on `<prefix>/view/<i>` and prints a
//! line per view, so the parent measures sector-swept → receipt in another
//! process and can check every view against the recording:
//!
//! `view cam=0 scan=41 seq=3 status=fresh frame_ns=… gap_ns=… swept_ns=… received_ns=… latency_ms=0.812 rgb=<hex> depth_px=1234`
//!
//! Ends when no view has come for a few seconds on any camera.

use std::io::Write as _;
use std::time::Duration;

use anyhow::Context;
use hydraview::subscribe::{layer_checksum, ViewSubscriber};

/// How long a camera waits for its next view before the process ends.
const QUIET: Duration = Duration::from_secs(4);

/// `PREFIX:N` → subscribe to N cameras' views under PREFIX.
pub fn subscribe(spec: &str) -> anyhow::Result<()> {
    let (prefix, n) = spec
        .rsplit_once(':')
        .with_context(|| format!("--subscribe-views {spec:?}: expected PREFIX:CAMERAS"))?;
    let n: usize = n
        .parse()
        .with_context(|| format!("--subscribe-views {spec:?}: camera count"))?;
    let subs: Vec<ViewSubscriber> = (0..n)
        .map(|c| {
            ViewSubscriber::builder()
                .prefix(prefix)
                .node_name(&format!("hydraview-bench-views-{}-{c}", std::process::id()))
                .open_timeout(Duration::from_secs(20))
                .create_view(c)
                .with_context(|| format!("subscribing to {prefix}/view/{c}"))
        })
        .collect::<anyhow::Result<_>>()?;
    // Every service exists: the daemon is up.
    println!("subscribed");
    std::io::stdout().flush().context("stdout")?;
    std::thread::scope(|s| {
        let handles: Vec<_> = subs
            .iter()
            .enumerate()
            .map(|(c, sub)| s.spawn(move || camera_loop(c, sub)))
            .collect();
        for h in handles {
            match h.join() {
                Ok(r) => r?,
                Err(_) => anyhow::bail!("a view subscriber thread panicked"),
            }
        }
        Ok(())
    })
}

fn camera_loop(camera: usize, sub: &ViewSubscriber) -> anyhow::Result<()> {
    while let Some(view) = sub
        .wait(QUIET)
        .with_context(|| format!("camera {camera} view"))?
    {
        let h = *view.header();
        let layers = view
            .layers()
            .with_context(|| format!("camera {camera} view {}: layers", h.sequence))?;
        let rgb = layers.rgb.map_or(0, layer_checksum);
        let depth_px = layers
            .depth
            .map_or(0, |d| d.iter().filter(|z| **z > 0.0).count());
        let status = match h.camera.sync_status() {
            Some(s) => s.name(),
            None => anyhow::bail!(
                "camera {camera} view {}: status {}",
                h.sequence,
                h.camera.status
            ),
        };
        let line = format!(
            "view cam={camera} scan={} seq={} status={status} frame_ns={} gap_ns={} swept_ns={} publish_ns={} received_ns={} latency_ms={:.3} rgb={rgb:016x} depth_px={depth_px}\n",
            h.scan_seq,
            h.sequence,
            h.camera.frame_time_ns,
            h.camera.gap_ns,
            h.swept_ns,
            h.publish_ns,
            h.swept_ns + view.latency_ns(),
            view.latency_ns() as f64 / 1e6,
        );
        // One write per line so the cameras' lines never interleave.
        std::io::stdout()
            .lock()
            .write_all(line.as_bytes())
            .context("stdout")?;
    }
    Ok(())
}
