//! The command line: one module per group of subcommands, each with its
//! flags (clap) and the one function that carries it out over the
//! library's rooms. `src/main.rs` parses, sets up logging and calls
//! [`dispatch`].
//! - [`run`]: `run` (and a bare `master`), `resume`;
//! - [`experiment`][mod@experiment]: `experiment`; [`report`][mod@report]: `report`;
//! - [`robot`]: `genome random`, `develop`, `evaluate`, and the conditions
//!   every command that reads a genome shares;
//! - [`export`]: `render`, `animate`, `export-urdf`, `export-mjcf`,
//!   `build-sheet`;
//! - [`hardware`]: `validate`; [`health`][mod@health]: `health`;
//! - [`serve`][mod@serve]: `serve` (the dashboard of finished runs);
//! - [`exec`]: where evaluations run (the flags and what they start).

// The flags' docs are their --help, where <placeholders> are the convention.
#![allow(rustdoc::invalid_html_tags)]

pub mod exec;
pub mod experiment;
pub mod export;
pub mod hardware;
pub mod health;
pub mod report;
pub mod robot;
pub mod run;
pub mod serve;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "master",
    version,
    about = "pulvinus: evolve plant-like modular robots that harvest light",
    long_about = "pulvinus evolves sessile, plant-like modular robots (a fixed base, a cube, \
                  servos and solar panels) grown from an L-system genome, and scores them by the \
                  light their panels absorb in a rapier3d simulation, minus the energy their \
                  servos spend.\n\n\
                  Set RUST_LOG (e.g. RUST_LOG=debug) for more log output on stderr."
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no command, `master` runs evolution with these flags (see `master run --help`).
    #[command(flatten)]
    pub run: run::RunArgs,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run evolution: the steady-state GA of the paper, its evaluations in
    /// the simulator, every evaluation stored in DIR/run.db.
    ///
    /// With no flags: the paper's moving-light scenario, energy cost 0, up to
    /// 5 panels, population 92, 46 000 evaluations, seed 0, on every core.
    /// DIR gets run.db (SQLite: every evaluation, each round's population,
    /// the checkpoint), evaluations.csv (for pandas or R), best.json (the best
    /// genome, its body plan and its result) and summary.json. Ctrl-C or
    /// SIGTERM stops after the current round; `master resume DIR` continues
    /// exactly where it stopped.
    Run(run::RunArgs),
    /// Run (or continue) a grid of conditions × seeds from an experiment file.
    ///
    /// Each cell is a normal run directory under OUT
    /// (<environment>-solar<K>-cost<c>/seed-<s>); running the same file again
    /// skips finished cells and resumes a half-finished one. The repository
    /// ships deploy/experiments/paper.toml (the paper's 288 runs) and
    /// quick.toml (the same shape, small enough for a laptop).
    Experiment(experiment::ExperimentArgs),
    /// Continue a stopped or killed run from its last committed round.
    ///
    /// The continued run is bit for bit the run that would have happened
    /// without the interruption, whatever the workers.
    Resume(run::ResumeArgs),
    /// Run a finished run's best robot on the real robot and compare it
    /// with the simulation.
    ///
    /// Serves one hardware task at --listen and waits for a hardware worker
    /// (`hardware-worker --master URL --port /dev/ttyACM0 --token …`) to
    /// join and run it. The measured trace, the simulated one and
    /// validation.json (both results and, per servo, the RMS difference
    /// between simulated and measured angle) go to DIR/validation/<n>/.
    Validate(hardware::ValidateArgs),
    /// Ask a master whether it is serving (the gRPC health check); exit 0
    /// if it is. For container health checks and scripts.
    Health(health::HealthArgs),
    /// Write a report of experiments or runs: index.html (self-contained),
    /// figures as SVG and PNG, tables as CSV.
    ///
    /// Reads every run directory under the given directories (an
    /// experiment's output, or single runs), groups them by condition over
    /// seeds and draws best-fitness curves (mean and min–max band), box
    /// plots of the final best robots' angular movement per energy cost and
    /// panel cap, the paper's Mann–Whitney U tests beside its p-values, and
    /// a picture of each condition's final best robot.
    Report(report::ReportArgs),
    /// Serve the dashboard of finished runs and experiments in a browser.
    ///
    /// One page, on 127.0.0.1:8080 by default: every run under the given
    /// directories (status, evaluations, best fitness, rate, time left),
    /// the chosen run's best and mean fitness curves, who made its
    /// evaluations, and its best robot animated. Runs that another master
    /// is writing update live, as `master run --dashboard` does for its
    /// own.
    Serve(serve::ServeArgs),
    /// Draw a robot in 3D: SVG or PNG, by the output's extension.
    ///
    /// A fixed camera from the front right and above; modules in their genome
    /// state's colour, solar panels dark blue with cells, the environment's
    /// obstacles translucent grey, the light as a yellow sun (at the frame's
    /// edge, in its direction, when it is outside the picture).
    Render(export::RenderArgs),
    /// Play a robot's episode: a self-contained HTML page (3D, play and
    /// pause, a time slider, orbit and zoom, the light absorbed and the
    /// energy spent so far) or a GIF, by the output's extension.
    ///
    /// The episode is simulated (under a run's best.json's scenario and
    /// physics, or the defaults), and every box is placed at every control
    /// step from the measured joint angles.
    Animate(export::AnimateArgs),
    /// Write a robot as URDF (links with masses and inertias, box visuals and
    /// collisions, revolute joints with the servo limits and a flower's
    /// petals 0-90°, petals 1-4 mimicking petal 0, the base fixed to the
    /// world), for ROS tools, PyBullet or MuJoCo.
    ExportUrdf(export::ExportUrdfArgs),
    /// Write a robot as MJCF for MuJoCo, with the simulator's physics: one
    /// body per rigid segment with its boxes and masses, a hinge per servo
    /// (±90°, no joint damping) and per flower petal (0-90°), the servo
    /// model as a general actuator (force 20·ctrl − 20·q − 0.5·q̇ within
    /// ±1.5 N·m, a petal's scaled to its torque share: feed it
    /// ctrl = s + (d/k)·ṡ for a setpoint s), the floor, the environment's
    /// obstacles and the simulator's contact filter. The project's MuJoCo
    /// reference runs exactly this file (see docs/physics.md).
    ExportMjcf(export::ExportMjcfArgs),
    /// Write a build sheet (Markdown): the bill of modules against the lab
    /// inventory, servo IDs, and assembly steps in order; with --out, a
    /// picture of the robot (SVG) is written beside it and shown.
    BuildSheet(export::BuildSheetArgs),
    /// Create genomes.
    #[command(subcommand)]
    Genome(robot::GenomeCommand),
    /// Develop a genome into its body plan and print it as JSON.
    ///
    /// The body plan lists every module (kind, state, parent, face,
    /// orientation, world pose, colour), the servo joints, the solar panels
    /// with their ray origins, the rigid segments, the count of each kind
    /// and why rules were skipped.
    Develop(robot::DevelopArgs),
    /// Evaluate one genome in the simulator and print the result as JSON.
    ///
    /// The result holds the fitness and its parts (light, energy, angular
    /// movement), the status (ok, or why the run was scored 0) and the
    /// angular-movement trace. With --trace, the full per-step trace (joint
    /// targets and measured angles, panel normals, visible rays, light
    /// position) is written as CSV.
    Evaluate(robot::EvaluateArgs),
}

/// Carries out the command (a bare `master` is `master run` with its flags).
pub fn dispatch(cli: Cli) -> Result<()> {
    match cli.command.unwrap_or(Command::Run(cli.run)) {
        Command::Run(args) => run::run(args),
        Command::Experiment(args) => experiment::experiment(args),
        Command::Resume(args) => run::resume(args),
        Command::Validate(args) => hardware::validate(args),
        Command::Health(args) => health::health(args),
        Command::Report(args) => report::report(args),
        Command::Serve(args) => serve::serve(args),
        Command::Render(args) => export::render(args),
        Command::Animate(args) => export::animate(args),
        Command::ExportUrdf(args) => export::export_urdf(args),
        Command::ExportMjcf(args) => export::export_mjcf(args),
        Command::BuildSheet(args) => export::build_sheet(args),
        Command::Genome(command) => robot::genome(command),
        Command::Develop(args) => robot::develop_genome(args),
        Command::Evaluate(args) => robot::evaluate(args),
    }
}
