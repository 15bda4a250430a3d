//! `master experiment`: a grid of conditions × seeds from a file.

use super::exec::{Evaluators, ExecArgs};
use crate::evolve::experiment;
use anyhow::Result;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

/// The flags of `master experiment`.
#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// The experiment file (TOML).
    pub file: PathBuf,
    /// Where the grid's run directories go.
    #[arg(long)]
    pub out: PathBuf,
    /// List the cells (one per line; the first is cell 0) and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Run only this cell (0-based, in --dry-run order); repeatable.
    /// One SLURM array task per cell uses this.
    #[arg(long)]
    pub cell: Vec<usize>,
    /// Let a changed file add cells (more seeds, new conditions) to the
    /// grid already in --out. Without it a changed file is refused; a
    /// changed budget, population, episode or rate always is.
    #[arg(long)]
    pub add_cells: bool,
    /// How many cells run at once over the one worker pool, so that a pool
    /// with more slots than a population (92) stays busy: a number, or
    /// `auto`: one cell; as soon as workers connect, as many as their
    /// slots take in rounds of a population (slots ÷ population, rounded
    /// up, plus one); then more while over half a second more than 5 % of
    /// the slots sat idle (the phenotype cache makes rounds smaller), up to
    /// twice that and one, and a cell or two more when that spares the
    /// grid a thin last wave. Each cell's run is the same whatever the
    /// number. With --threads each cell gets that many threads of its own.
    #[arg(long, default_value = "auto", value_name = "K|auto")]
    pub concurrent_cells: experiment::Concurrency,
    #[command(flatten)]
    pub exec: ExecArgs,
}

pub fn experiment(args: ExperimentArgs) -> Result<()> {
    let ExperimentArgs {
        file,
        out,
        dry_run,
        mut cell,
        add_cells,
        concurrent_cells,
        exec,
    } = args;
    cell.sort_unstable();
    cell.dedup();
    let experiment = experiment::Experiment::load(&file)?;
    let cells = experiment.cells(&out);
    if dry_run {
        let mut stdout = std::io::stdout().lock();
        for c in &cells {
            writeln!(stdout, "{}", c.dir.display())?;
        }
        eprintln!(
            "{}: {} conditions × {} seeds = {} runs of {} evaluations",
            experiment.name,
            experiment.conditions().len(),
            experiment.seeds().len(),
            cells.len(),
            experiment.evaluations
        );
        return Ok(());
    }
    // Before any worker starts.
    experiment::check_directory(&experiment, &out, add_cells)?;
    let mut evaluators = Evaluators::start(&exec)?;
    evaluators.show_dashboard(&exec, vec![out.clone()])?;
    let result = experiment::run_grid(
        &experiment,
        &out,
        &evaluators.execution,
        &cell,
        add_cells,
        concurrent_cells,
    );
    let wanted = if cell.is_empty() {
        cells.len()
    } else {
        cell.len()
    };
    evaluators.stop(result.as_ref().is_ok_and(|finished| *finished == wanted));
    let finished = result?;
    eprintln!("{finished} of {wanted} runs complete in {}", out.display());
    if finished < wanted {
        eprintln!(
            "continue with: master experiment {} --out {}",
            file.display(),
            out.display()
        );
    }
    Ok(())
}
