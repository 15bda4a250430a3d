//! `worker`: a simulation worker. It dials the master, takes tasks, runs
//! them in the rapier3d simulator and returns the evaluations.

use anyhow::Result;
use clap::Parser;
use pulvinus_worker::client::{ConnectArgs, Simulator, serve};
use std::sync::Arc;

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
    /// Tasks to run at once (one per core is the usual choice).
    #[arg(long, default_value_t = 1)]
    slots: u32,
    /// Tasks to hold ready beyond the slots, so an evaluation thread never
    /// waits on the network between tasks (the master stops handing these
    /// out near the end of a round, where they could hold up the round).
    #[arg(long, default_value_t = 1)]
    prefetch: u32,
    #[command(flatten)]
    connect: ConnectArgs,
}

fn main() -> std::process::ExitCode {
    pulvinus_worker::cli::init_logging();
    let args = Args::parse();
    pulvinus_worker::cli::exit_code(run(args))
}

fn run(args: Args) -> Result<()> {
    anyhow::ensure!(args.slots >= 1, "--slots must be at least 1");
    anyhow::ensure!(args.prefetch <= 64, "--prefetch must be at most 64");
    let mut options = args.connect.options(args.master, args.slots, "")?;
    options.prefetch = args.prefetch;
    // The network side is one thread; evaluations run on their own threads.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(serve(options, Arc::new(Simulator)))
}
