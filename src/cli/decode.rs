//! `hydraview decode`.

use std::path::PathBuf;

/// Arguments of `hydraview decode`.
#[derive(clap::Args)]
pub struct Args {
    /// The capture to decode (pcap or pcapng).
    pub capture: PathBuf,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("decode of {} is not written yet", args.capture.display())
}
