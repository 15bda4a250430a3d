//! `master serve`: the dashboard of finished runs and experiments (or of
//! runs another master is writing), until Ctrl-C.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// The flags of `master serve`.
#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Run directories, or directories holding runs (an experiment's
    /// --out); runs that appear under them later are shown too.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to serve the page. Anything but a loopback address needs
    /// --token (open it as http://HOST:PORT/?token=…).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: std::net::SocketAddr,
    /// The secret a browser must present off loopback.
    #[arg(long, env = "PULVINUS_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

pub fn serve(args: ServeArgs) -> Result<()> {
    crate::dashboard::check_listen(args.listen, args.token.as_deref())?;
    for dir in &args.dirs {
        anyhow::ensure!(dir.is_dir(), "{}: no such directory", dir.display());
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let sources = crate::dashboard::Sources::new(args.dirs.clone(), None);
    let dashboard =
        crate::dashboard::Dashboard::start(runtime.handle(), args.listen, args.token, sources)?;
    let runs = sources_count(&args.dirs);
    eprintln!(
        "dashboard at {} ({} under {}); Ctrl-C stops",
        dashboard.url(),
        pulvinus_common::text::count(runs as u64, "run"),
        args.dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    runtime.block_on(stopped()).context("waiting for Ctrl-C")?;
    dashboard.stop();
    Ok(())
}

/// The runs under `dirs` now.
fn sources_count(dirs: &[PathBuf]) -> usize {
    let mut found = vec![];
    for d in dirs {
        let _ = crate::analysis::load::find_runs(d, 3, &mut found);
    }
    found.len()
}

/// Until Ctrl-C or SIGTERM.
async fn stopped() -> std::io::Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r,
        _ = term.recv() => Ok(()),
    }
}
