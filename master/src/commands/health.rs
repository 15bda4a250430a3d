//! `master health`: whether a master is serving.

use anyhow::Result;
use clap::Args;
use std::io::Write;

/// The flags of `master health`.
#[derive(Args, Debug)]
pub struct HealthArgs {
    /// The master's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub url: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 5)]
    pub timeout_seconds: u64,
}

/// Exits 0 (and prints `serving`) if the master answers as serving.
pub fn health(args: HealthArgs) -> Result<()> {
    let HealthArgs {
        url,
        timeout_seconds,
    } = args;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(crate::cluster::health::check(
        &url,
        std::time::Duration::from_secs(timeout_seconds),
    ))?;
    writeln!(std::io::stdout(), "serving")?;
    Ok(())
}
