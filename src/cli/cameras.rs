//! `hydraview cameras`: list V4L2 devices with their stable names and modes.

use camera::format::fourcc_str;
use camera::v4l_device::list_devices;

/// Arguments of `hydraview cameras`.
#[derive(clap::Args)]
pub struct Args {
    /// Also list nodes that are not streaming capture devices (UVC metadata nodes, …).
    #[arg(long)]
    pub all: bool,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let devices = list_devices();
    if devices.is_empty() {
        println!(
            "No V4L2 devices found (no /dev/video* nodes). Is a camera plugged in, is the \
             uvcvideo module loaded, and does this kernel have V4L2?"
        );
        return Ok(());
    }
    let mut shown = 0;
    for d in &devices {
        if !d.is_capture && !args.all {
            continue;
        }
        shown += 1;
        println!("{}  {} ({}, {})", d.node.display(), d.card, d.driver, d.bus);
        if d.by_path.is_empty() {
            println!("  by-path: (none: not a USB/PCI device, or udev is not running)");
        }
        for p in &d.by_path {
            println!("  by-path: {}", p.display());
        }
        if let Some(e) = &d.error {
            println!("  error: {e}");
        }
        if !d.is_capture {
            println!("  (not a streaming capture node)");
            continue;
        }
        for f in &d.caps.formats {
            println!("  {} ({})", fourcc_str(f.fourcc), f.description);
            for s in &f.sizes {
                println!("    {}x{} @ {}", s.width, s.height, s.intervals);
            }
        }
    }
    if shown == 0 {
        println!(
            "{} V4L2 node(s) found, none is a streaming capture device (use --all to list them).",
            devices.len()
        );
    }
    Ok(())
}
