//! `worker`: a simulation worker. It dials the master, takes tasks, runs
//! them in the rapier3d simulator and returns the evaluations.

use anyhow::Result;
use clap::Parser;
use pulvinus_worker::client::{Simulator, WorkerOptions, serve};
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "worker",
    version,
    about = "pulvinus simulation worker: evaluates robots for a master",
    long_about = "Dials the master, holds one stream, simulates the tasks it is sent and returns \
                  their evaluations. Started by `master --workers N` on one machine, or by hand, \
                  SLURM or systemd on others. Set RUST_LOG for more log output."
)]
struct Args {
    /// The master's URL, e.g. http://10.0.0.5:50051.
    #[arg(long)]
    master: String,
    /// The master's shared token.
    #[arg(
        long,
        env = "PULVINUS_TOKEN",
        default_value = "",
        hide_env_values = true
    )]
    token: String,
    /// Tasks to run at once (one per core is the usual choice).
    #[arg(long, default_value_t = 1)]
    slots: u32,
    /// A name for the master's logs and store (default: host and process id).
    #[arg(long)]
    name: Option<String>,
    /// Keep trying to reach the master for this many seconds before giving up.
    #[arg(long, default_value_t = 60)]
    retry_seconds: u64,
    /// Verify a TLS master with this CA certificate (PEM); use an https:// URL.
    #[arg(long)]
    tls_ca: Option<std::path::PathBuf>,
    /// The name on the master's certificate, if not the URL's host.
    #[arg(long)]
    tls_domain: Option<String>,
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.slots >= 1, "--slots must be at least 1");
    anyhow::ensure!(
        !args.master.starts_with("https://") || args.tls_ca.is_some(),
        "an https:// master needs --tls-ca: the CA certificate that signed the master's"
    );
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".into());
    let options = WorkerOptions {
        master: args.master,
        token: args.token,
        slots: args.slots,
        name: args
            .name
            .unwrap_or_else(|| format!("{host}:{}", std::process::id())),
        retry_for: Duration::from_secs(args.retry_seconds),
        tls_ca: args
            .tls_ca
            .as_ref()
            .map(|p| std::fs::read(p).map_err(|e| anyhow::anyhow!("reading {}: {e}", p.display())))
            .transpose()?,
        tls_domain: args.tls_domain,
    };
    // The network side is one thread; evaluations run on their own threads.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(serve(options, Arc::new(Simulator)))
}
