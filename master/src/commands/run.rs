//! `master run` (and a bare `master`) and `master resume`: one run of
//! evolution, started or continued, its outcome said on stdout.

use super::exec::{Evaluators, ExecArgs};
use super::robot::Conditions;
use crate::evolve::archive::{SearchKind, Strategy};
use crate::evolve::{ga, run};
use crate::store;
use crate::store::files::{RunStatus, Summary};
use crate::validate;
use anyhow::{Context, Result};
use clap::Args;
use pulvinus_common::Variation;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::text::count;
use pulvinus_worker::PhysicsSettings;
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub conditions: Conditions,
    /// Energy cost c: fitness = light − c · Σ|Δθ| / T (the paper: 0, 0.1, 0.5, 2, 8).
    #[arg(long, default_value_t = 0.0)]
    pub energy_cost: f64,
    /// Seed: the run is a pure function of scenario, seed and budget.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluations in the whole run, the initial population included.
    #[arg(long, default_value_t = 46_000)]
    pub evaluations: u64,
    /// Population size (and the size of each round of offspring).
    #[arg(long, default_value_t = 92)]
    pub population: usize,
    #[command(flatten)]
    pub evolution: EvolutionArgs,
    /// The run directory (must not hold a run yet).
    #[arg(long, default_value = "runs/run")]
    pub out: PathBuf,
    /// Physics settings as key=value pairs over the measured defaults (the
    /// articulated core at 5 ms steps), e.g. "engine=rapier" (rapier's
    /// multibodies, the engine of earlier runs) or "engine=rapier,dt=1";
    /// keys: dt (ms), it, unit, hz, mu, k, d, contacts, engine (core or
    /// rapier; it, unit and hz are rapier's), sub (the core's servo
    /// substeps per step, 2 by default; 0: one per ms). Stored with the
    /// run: `resume` keeps them.
    #[arg(long, default_value = "")]
    pub physics: String,
    #[command(flatten)]
    pub exec: ExecArgs,
    /// Simulate every offspring, even repeats of an evaluated phenotype
    /// (results are identical; only slower).
    #[arg(long)]
    pub no_cache: bool,
    /// The search: `ga`, the paper's steady-state GA, or `map-elites`,
    /// which keeps the best robot of each behaviour cell (--descriptors)
    /// instead of one population; --population is then its initial random
    /// batch, and each round has as many offspring.
    #[arg(long, value_enum, default_value_t = SearchKind::Ga)]
    pub strategy: SearchKind,
    /// MAP-Elites' behaviour cells: 1 to 3 comma-separated axes, each
    /// panels[:max] (solar panels used; max: the run's cap),
    /// servos[:max], modules[:max], or movement[:bins:low:high] (the
    /// panels' angular movement over the episode, rad: still below low,
    /// then bins − 1 log-spaced bins up to high; default 11:0.001:100).
    #[arg(long, default_value = "panels,movement")]
    pub descriptors: String,
    /// The genome layout: the module kind of each L-system state. `paper`
    /// (base, cube, 4 servo states, 2 solar states), `flowers` (the
    /// paper's and one flower state: robots may then carry up to the lab's
    /// 2 flowers), or the kinds comma-separated, the base first, e.g.
    /// base,cube,servo,servo,solar,flower.
    #[arg(long, default_value = "paper")]
    pub layout: String,
    /// Evolve only the controllers of this body: a genome, or a run's
    /// best.json (a robot built from its build sheet, say). Its morphology
    /// is fixed as it develops (in a best.json's own environment and caps
    /// unless --env and --max-solar say otherwise); the initial population
    /// is the body with its own networks and with random ones, and
    /// offspring vary the servo networks alone. Stored and reported like
    /// any run; `master validate` then runs its best on the hardware. The
    /// rest of the scenario (energy cost, episode, physics) is this
    /// command's, as for any run.
    #[arg(long, value_name = "FILE")]
    pub body: Option<PathBuf>,
    /// If --out already holds a run, continue it (as `master resume`)
    /// instead of refusing: for services and job scripts that restart.
    #[arg(long)]
    pub resume_existing: bool,
    /// When the run is complete, send its best robot to a hardware worker
    /// (which joins at --listen) and store the comparison, as `master
    /// validate` does; wait at most this many seconds for one.
    #[arg(long, value_name = "SECONDS")]
    pub validate_on_hardware: Option<u64>,
}

/// The episode length and the GA's variation rates (docs/model.md §5):
/// the paper's by default. An experiment file has the same keys, with `_`
/// for `-`.
#[derive(Args, Debug, Clone)]
pub struct EvolutionArgs {
    /// Episode length T, s: how long each robot is simulated and scored.
    #[arg(long, default_value_t = Scenario::default().episode_seconds)]
    pub episode: f64,
    /// Chance that each morphology gene (one face slot of one state) is
    /// redrawn in an offspring.
    #[arg(long, default_value_t = Variation::default().morphology_rate)]
    pub morphology_rate: f64,
    /// Chance of each structural operator of control mutation, and of each
    /// controller parameter's change.
    #[arg(long, default_value_t = Variation::default().control_rate)]
    pub control_rate: f64,
    /// Chance, at each state, that a segment copied from the second parent
    /// starts there.
    #[arg(long, default_value_t = Variation::default().crossover_rate)]
    pub crossover_rate: f64,
    /// Size of a parameter nudge (half of the parameter changes; the
    /// others redraw it).
    #[arg(long, default_value_t = Variation::default().nudge)]
    pub nudge: f64,
}

impl EvolutionArgs {
    pub fn variation(&self) -> Variation {
        Variation::with_rates(
            self.morphology_rate,
            self.control_rate,
            self.crossover_rate,
            self.nudge,
        )
    }
}

/// What a run is about to do, said before it starts (a bare `master` is a
/// whole paper-length run).
fn announce(config: &run::RunConfig, out: &std::path::Path, exec: &ExecArgs) -> String {
    let on = match (exec.threads, exec.local_workers()) {
        (Some(t), _) => count(t as u64, "thread"),
        (None, 0) => "remote workers only".to_string(),
        (None, w) => count(w as u64, "local worker"),
    };
    let scenario = &config.scenario;
    let v = &config.ga.variation;
    let layout = if config.ga.layout == pulvinus_common::genome::DEFAULT_LAYOUT {
        String::new()
    } else {
        let kinds: Vec<&str> = config.ga.layout.iter().map(|k| k.name()).collect();
        format!(", layout {}", kinds.join(","))
    };
    let rates = if *v == Variation::default() {
        String::new()
    } else {
        format!(
            ", rates: morphology {}, control {}, crossover {}, nudge {}",
            v.morphology_rate, v.control_rate, v.crossover_rate, v.nudge
        )
    };
    let search = match &config.ga.strategy {
        Strategy::Ga => String::new(),
        Strategy::MapElites { axes } => format!(
            " with MAP-Elites over {} cells ({})",
            crate::evolve::archive::cells(axes),
            axes.iter()
                .map(|a| a.name())
                .collect::<Vec<_>>()
                .join(" × ")
        ),
    };
    let what = if config.ga.body.is_some() {
        format!("a run{search} evolving the controllers of a fixed body")
    } else {
        format!("a run{search}")
    };
    format!(
        "starting {what} of {} (population {}, seed {}) in the {} environment, up to {}, energy cost {}, {} s episodes{layout}{rates}, on {}, into {}; Ctrl-C stops after the current round and `master resume {}` continues",
        count(config.ga.budget, "evaluation"),
        config.ga.population,
        config.seed,
        scenario.environment,
        count(scenario.caps.solar as u64, "panel"),
        scenario.energy_cost,
        scenario.episode_seconds,
        on,
        out.display(),
        out.display()
    )
}

/// The run's outcome, on stdout (the result; logs and progress go to
/// stderr), and how to continue a run that did not finish.
fn say_outcome(summary: &Summary, dir: &std::path::Path) -> Result<()> {
    writeln!(
        std::io::stdout(),
        "{}: {} of {} evaluations, best fitness {:.4} (evaluation {}), {} cache hits, {:.1} evaluations/s",
        summary.status,
        summary.evaluations,
        summary.budget,
        summary.best_fitness,
        summary.best_evaluation,
        summary.cache_hits,
        summary.evaluations_per_second
    )?;
    if summary.status != RunStatus::Complete {
        eprintln!("continue with: master resume {}", dir.display());
    }
    Ok(())
}

/// Whether a run ended complete (its workers may then leave for good).
fn is_complete(result: &Result<Summary>) -> bool {
    result
        .as_ref()
        .is_ok_and(|s| s.status == RunStatus::Complete)
}

/// The genome of `--body` and what it develops into under the run's
/// conditions, refused with its file named if it cannot be evolved.
fn fixed_body(
    path: &std::path::Path,
    conditions: &Conditions,
) -> Result<(
    pulvinus_common::Genome,
    pulvinus_common::Caps,
    pulvinus_common::Environment,
)> {
    let (genome, stored) = super::robot::load_genome(path).context("--body")?;
    let (environment, caps) = conditions.for_genome(path, stored.as_ref())?;
    let plan = pulvinus_common::develop(&genome, environment, &caps)
        .with_context(|| format!("--body {}: the genome does not develop", path.display()))?;
    anyhow::ensure!(
        !plan.joints.is_empty(),
        "--body {}: its robot has no servo in the {environment} environment, so there is no controller to evolve",
        path.display()
    );
    eprintln!(
        "evolving the controllers of the body in {}: {}",
        path.display(),
        super::robot::summary(&plan)
    );
    Ok((genome, caps, environment))
}

pub fn run(args: RunArgs) -> Result<()> {
    let layout = pulvinus_common::genome::parse_layout(&args.layout)
        .map_err(|e| anyhow::anyhow!("--layout {}: {e}", args.layout))?;
    anyhow::ensure!(
        args.body.is_none() || args.layout == "paper",
        "--layout does not apply with --body: the body's genome has its own"
    );
    let body = match &args.body {
        Some(path) => Some(fixed_body(path, &args.conditions)?),
        None => None,
    };
    let (environment, caps) = match &body {
        Some((_, caps, environment)) => (*environment, *caps),
        None => args.conditions.fresh()?,
    };
    let mut variation = args.evolution.variation();
    if body.is_some() {
        variation.morphology_rate = 0.0;
    }
    let body = body.map(|(genome, _, _)| genome);
    let strategy = args
        .strategy
        .strategy(&args.descriptors, caps.solar)
        .map_err(|e| anyhow::anyhow!("--descriptors: {e}"))?;
    let config = run::RunConfig {
        scenario: Scenario {
            environment,
            energy_cost: args.energy_cost,
            caps,
            episode_seconds: args.evolution.episode,
            ..Scenario::default()
        },
        ga: ga::GaConfig {
            population: args.population,
            round_size: args.population,
            budget: args.evaluations,
            variation,
            layout: body
                .as_ref()
                .map_or(layout, pulvinus_common::Genome::layout),
            body,
            strategy,
        },
        seed: args.seed,
        physics: PhysicsSettings::from_spec(&args.physics)
            .map_err(|e| anyhow::anyhow!("--physics: {e}"))?,
        cache: !args.no_cache,
        cache_key: run::KeyEncoding::Binary,
    };
    // Before any worker starts.
    config
        .scenario
        .validate()
        .map_err(|e| anyhow::anyhow!("the scenario (--episode, --energy-cost): {e}"))?;
    match config.ga.validate() {
        Ok(()) => {}
        Err(e @ ga::GaError::Variation(_)) => anyhow::bail!("the GA's rates: {e}"),
        Err(e) => anyhow::bail!("--evaluations and --population: {e}"),
    }
    anyhow::ensure!(
        args.validate_on_hardware.is_none() || args.exec.listen.is_some(),
        "--validate-on-hardware needs --listen: the hardware worker joins there"
    );
    let existing = args.out.join(store::DATABASE).exists();
    // Refused before any worker starts.
    if !args.resume_existing {
        store::RunStore::refuse_existing(&args.out)?;
    }
    if !existing {
        eprintln!("{}", announce(&config, &args.out, &args.exec));
    }
    let mut evaluators = Evaluators::start(&args.exec)?;
    evaluators.show_dashboard(&args.exec, vec![args.out.clone()])?;
    let result = if args.resume_existing && existing {
        eprintln!("{} holds a run; resuming it", args.out.display());
        run::resume(&args.out, &evaluators.execution)
    } else {
        run::start(&args.out, config, &evaluators.execution)
    };
    let validation = match (
        &result,
        args.validate_on_hardware,
        evaluators.execution.backend.cluster(),
    ) {
        (Ok(summary), Some(wait), Some(cluster)) if summary.status == RunStatus::Complete => {
            Some(validate::validate_with(
                &cluster.runtime,
                &cluster.scheduler,
                &args.out,
                std::time::Duration::from_secs(wait),
            ))
        }
        _ => None,
    };
    evaluators.stop(is_complete(&result));
    say_outcome(&result?, &args.out)?;
    if let Some(validation) = validation {
        super::hardware::print_validation(&validation?)?;
    }
    Ok(())
}

/// The flags of `master resume`.
#[derive(Args, Debug)]
pub struct ResumeArgs {
    /// The run directory.
    pub dir: PathBuf,
    /// A new budget for the whole run, evaluations (at least those it
    /// has made): the continued run is then bit for bit the run that
    /// had this budget from the start. Stored with the run.
    #[arg(long)]
    pub evaluations: Option<u64>,
    #[command(flatten)]
    pub exec: ExecArgs,
}

pub fn resume(args: ResumeArgs) -> Result<()> {
    let ResumeArgs {
        dir,
        evaluations,
        exec,
    } = args;
    // Before any worker starts.
    let config = run::resumed_config(&dir, evaluations)?;
    eprintln!(
        "resuming the run in {} ({} in all)",
        dir.display(),
        count(config.ga.budget, "evaluation")
    );
    let mut evaluators = Evaluators::start(&exec)?;
    evaluators.show_dashboard(&exec, vec![dir.clone()])?;
    let result = run::resume_with_budget(&dir, &evaluators.execution, evaluations);
    evaluators.stop(is_complete(&result));
    say_outcome(&result?, &dir)?;
    Ok(())
}
