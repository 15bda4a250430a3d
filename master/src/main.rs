//! `master`: the pulvinus command line. It runs evolution (the GA, the
//! run store, the worker service and local workers), experiment grids and
//! their reports, sends robots to the hardware worker, and turns genomes
//! into body plans, single evaluations, pictures, URDF and build sheets.
//! The commands live in the library ([`pulvinus_master::commands`]); this
//! is their entry point.

use clap::Parser;
use pulvinus_master::commands::{Cli, dispatch};

/// mimalloc, not glibc's malloc: the master's main loop, its store thread
/// and its gRPC threads allocate and free each round's genomes, plans,
/// messages and traces, and glibc's arenas made a fifth of the main
/// thread's time (frees, consolidation, lock waits between threads).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pulvinus_worker::cli::init_logging();
    pulvinus_worker::cli::exit_code(dispatch(Cli::parse()))
}
