//! The commands on one genome: `genome random`, `develop` and
//! `evaluate`, and what every command that reads a genome shares: the
//! conditions it develops under, read from a run's best.json or the flags.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::text::count;
use pulvinus_common::{Caps, Environment, Genome, SeededRng, Variation, develop};
use pulvinus_worker::{PhysicsSettings, RunOptions};
use rand::SeedableRng;
use std::io::Write;
use std::path::PathBuf;

use crate::store::files::StoredContext;

/// The conditions a genome develops under.
#[derive(Args, Debug, Clone)]
pub struct Conditions {
    /// Environment: stationary, constrained, blocked or moving. Obstacles
    /// block placement, so the same genome can grow differently. Default:
    /// a run's best.json's own, else moving.
    #[arg(long)]
    pub env: Option<Environment>,
    /// Most solar modules a robot may use (the paper runs 1, 2 and 5; the
    /// lab has 5). Default: a run's best.json's own caps, else 5.
    #[arg(long)]
    pub max_solar: Option<u32>,
}

impl Conditions {
    /// The flags over the defaults (moving, 5 panels): for new robots.
    pub fn fresh(&self) -> Result<(Environment, Caps)> {
        let caps = Caps::with_max_solar(self.max_solar.unwrap_or(5)).context("--max-solar")?;
        Ok((self.env.unwrap_or_default(), caps))
    }

    /// The conditions to rebuild the genome at `path` under: a run's
    /// best.json carries its run's, which the flags override with a note; a
    /// bare genome takes the flags over the defaults, and says so.
    pub fn for_genome(
        &self,
        path: &std::path::Path,
        stored: Option<&StoredContext>,
    ) -> Result<(Environment, Caps)> {
        let Some(stored) = stored else {
            if self.env.is_none() || self.max_solar.is_none() {
                let (env, caps) = self.fresh()?;
                eprintln!(
                    "note: {} is a bare genome: developing it in the {env} environment with up to {} (--env and --max-solar choose)",
                    path.display(),
                    count(caps.solar as u64, "panel")
                );
            }
            return self.fresh();
        };
        let run = &stored.scenario;
        let env = match self.env {
            Some(e) if e != run.environment => {
                eprintln!(
                    "note: --env {e} overrides the {} environment of the run {} comes from",
                    run.environment,
                    path.display()
                );
                e
            }
            _ => run.environment,
        };
        let caps = match self.max_solar {
            Some(k) if k != run.caps.solar => {
                eprintln!(
                    "note: --max-solar {k} overrides the run's {}",
                    count(run.caps.solar as u64, "panel")
                );
                Caps::with_max_solar(k).context("--max-solar")?
            }
            _ => run.caps,
        };
        Ok((env, caps))
    }
}

/// A robot in one line: its modules by kind, servos and panels.
pub fn summary(plan: &pulvinus_common::BodyPlan) -> String {
    let kinds: Vec<String> = plan
        .counts
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| format!("{n} {k}"))
        .collect();
    format!(
        "{} ({}), {}, {} in the {} environment",
        count(plan.modules.len() as u64, "module"),
        kinds.join(", "),
        count(plan.servo_count() as u64, "servo"),
        count(plan.panels.len() as u64, "panel"),
        plan.environment
    )
}

/// A genome file, or a run's best.json with the run's context (scenario
/// and physics) beside its genome; the file is named on error.
pub fn load_genome(path: &std::path::Path) -> Result<(Genome, Option<StoredContext>)> {
    let text = pulvinus_common::read_text_bounded(path, pulvinus_common::genome::MAX_GENOME_BYTES)
        .with_context(|| format!("loading {}", path.display()))?;
    let genome =
        Genome::from_json_or_best(&text).with_context(|| format!("loading {}", path.display()))?;
    Ok((genome, StoredContext::of(&text)))
}

/// `load_genome`, developed under the conditions `for_genome` resolves.
pub fn load_and_develop(
    path: &std::path::Path,
    conditions: &Conditions,
) -> Result<pulvinus_common::BodyPlan> {
    let (genome, stored) = load_genome(path)?;
    let (env, caps) = conditions.for_genome(path, stored.as_ref())?;
    Ok(develop(&genome, env, &caps)?)
}

#[derive(Subcommand, Debug)]
pub enum GenomeCommand {
    /// Print a random genome (the paper's 8-state layout) as JSON.
    ///
    /// The same seed always gives the same genome. A summary of what it
    /// develops into under the given conditions goes to stderr.
    Random {
        /// Seed of the random number generator.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        conditions: Conditions,
        /// Write the genome to this file instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
}

pub fn genome(command: GenomeCommand) -> Result<()> {
    let GenomeCommand::Random {
        seed,
        conditions,
        out,
    } = command;
    let (env, caps) = conditions.fresh()?;
    let mut rng = SeededRng::seed_from_u64(seed);
    let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
    let plan = develop(&genome, env, &caps)?;
    eprintln!("seed {seed}: develops into {}", summary(&plan));
    match out {
        Some(path) => genome.save(&path)?,
        None => writeln!(std::io::stdout(), "{}", genome.to_json())?,
    }
    Ok(())
}

/// The flags of `master develop`.
#[derive(Args, Debug)]
pub struct DevelopArgs {
    /// The genome file (JSON).
    pub genome: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
    /// Print a one-line summary instead of the whole body plan.
    #[arg(long)]
    pub summary: bool,
}

pub fn develop_genome(args: DevelopArgs) -> Result<()> {
    let DevelopArgs {
        genome,
        conditions,
        summary: short,
    } = args;
    let plan = load_and_develop(&genome, &conditions)?;
    if short {
        writeln!(std::io::stdout(), "{}", summary(&plan))?;
    } else {
        writeln!(
            std::io::stdout(),
            "{}",
            serde_json::to_string_pretty(&plan)?
        )?;
    }
    Ok(())
}

/// How a genome's episode runs: a run's best.json brings its own
/// settings, which these flags override; a bare genome takes the defaults.
#[derive(Args, Debug, Clone)]
pub struct EpisodeFlags {
    /// Energy cost c: fitness = light − c · Σ|Δθ| / T. Default: a run's
    /// best.json's own, else 0.
    #[arg(long)]
    pub energy_cost: Option<f64>,
    /// Episode length T in seconds. Default: a run's best.json's own, else 5.
    #[arg(long)]
    pub episode: Option<f64>,
    /// Physics settings for studies, as key=value pairs (dt in ms, it,
    /// unit, hz, mu, k, d, contacts, engine, sub), e.g. "engine=rapier,dt=1",
    /// over the measured defaults. Default: a run's best.json's own,
    /// else those defaults (the articulated core, 5 ms steps).
    #[arg(long)]
    pub physics: Option<String>,
}

impl EpisodeFlags {
    /// The scenario and physics a genome's episode runs under, in
    /// `environment` with `caps`.
    pub fn resolve(
        &self,
        stored: Option<&StoredContext>,
        environment: Environment,
        caps: Caps,
    ) -> Result<(Scenario, PhysicsSettings)> {
        let run_scenario = stored.map(|s| s.scenario);
        let scenario = Scenario {
            environment,
            episode_seconds: self
                .episode
                .or(run_scenario.map(|s| s.episode_seconds))
                .unwrap_or(5.0),
            energy_cost: self
                .energy_cost
                .or(run_scenario.map(|s| s.energy_cost))
                .unwrap_or(0.0),
            control_period: run_scenario.map_or(0.05, |s| s.control_period),
            caps,
        };
        scenario.validate()?;
        let physics = match (&self.physics, stored) {
            (Some(spec), stored) => {
                if stored.is_some() {
                    eprintln!("note: --physics {spec:?} replaces the run's physics settings");
                }
                PhysicsSettings::from_spec(spec).map_err(|e| anyhow::anyhow!("--physics: {e}"))?
            }
            (None, Some(stored)) => stored.physics,
            (None, None) => PhysicsSettings::default(),
        };
        Ok((scenario, physics))
    }
}

/// The flags of `master evaluate`.
#[derive(Args, Debug)]
pub struct EvaluateArgs {
    /// The genome file (JSON).
    pub genome: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
    #[command(flatten)]
    pub episode: EpisodeFlags,
    /// Write the full per-step trace to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub trace: Option<PathBuf>,
    /// Score this recorded motion instead of simulating one: a control
    /// sequence (CSV with `step,time` and an `angle_<joint>` column per
    /// hinge, one row per control step, as `export-mjcf --controls` and
    /// `mujoco_replay.py --motion-out` write it), scored by the same code
    /// that scores the simulator's motion.
    #[arg(long, value_name = "FILE.csv")]
    pub motion: Option<PathBuf>,
    /// Also look, at every physics step of the episode, for parts of the
    /// robot inside each other (or inside the floor or an obstacle) by a
    /// test the engines' collision detection does not use, and report the
    /// deepest ("deepest_overlap", mm, with the parts and the time).
    #[arg(long, conflicts_with = "motion")]
    pub audit: bool,
}

pub fn evaluate(args: EvaluateArgs) -> Result<()> {
    let EvaluateArgs {
        genome,
        conditions,
        episode,
        trace,
        motion,
        audit,
    } = args;
    let path = genome;
    let (genome, stored) = load_genome(&path)?;
    let (environment, caps) = conditions.for_genome(&path, stored.as_ref())?;
    let (scenario, settings) = episode.resolve(stored.as_ref(), environment, caps)?;
    let plan = develop(&genome, environment, &caps)?;
    let mut overlaps = None;
    let (evaluation, recorded, seconds) = match &motion {
        Some(file) => {
            let started = std::time::Instant::now();
            let steps = read_motion(file, &plan, &scenario)?;
            let (evaluation, recorded) =
                pulvinus_common::light::score_motion(&plan, &scenario, &steps);
            (evaluation, Some(recorded), started.elapsed())
        }
        None => {
            let outcome = pulvinus_worker::run(
                &plan,
                &scenario,
                &settings,
                RunOptions {
                    trace: trace.is_some(),
                    every_step: audit,
                },
            );
            if audit {
                let deepest = pulvinus_worker::self_collision::SelfCollision::of(&plan)
                    .deepest_overlaps(&plan, &outcome.step_angles);
                let step =
                    scenario.control_period / settings.substeps(scenario.control_period) as f64;
                let json = |o: Option<pulvinus_worker::self_collision::Overlap>| {
                    o.map_or(serde_json::json!({"depth_mm": 0.0}), |o| {
                        serde_json::json!({
                            "depth_mm": o.depth * 1000.0,
                            "parts": [o.first, o.second],
                            "time": (o.step + 1) as f64 * step,
                        })
                    })
                };
                overlaps = Some((json(deepest.parts), json(deepest.environment)));
            }
            (outcome.evaluation, outcome.trace, outcome.timing.total)
        }
    };
    if let (Some(file), Some(t)) = (&trace, &recorded) {
        pulvinus_common::write_file(file, t.to_csv().as_bytes())?;
    }
    let mut report = serde_json::json!({
        "genome": path,
        "scenario": scenario,
        "robot": summary(&plan),
        "motion": motion,
        "evaluation": evaluation,
        "seconds": seconds.as_secs_f64(),
        "trace": trace,
    });
    if let Some((parts, environment)) = overlaps {
        report["deepest_overlap"] = parts;
        report["deepest_in_environment"] = environment;
    }
    writeln!(
        std::io::stdout(),
        "{}",
        serde_json::to_string_pretty(&report)?
    )?;
    Ok(())
}

/// A recorded motion of `plan` (see `evaluate --motion`): per control step
/// the hinges' targets (0 where the file has none) and angles.
fn read_motion(
    file: &std::path::Path,
    plan: &pulvinus_common::BodyPlan,
    scenario: &Scenario,
) -> Result<Vec<(Vec<f64>, Vec<f64>)>> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    anyhow::ensure!(
        header.starts_with(&["step", "time"]),
        "{}: not a motion (its header must start with step,time)",
        file.display()
    );
    let column =
        |prefix: &str, name: &str| header.iter().position(|h| *h == format!("{prefix}_{name}"));
    let names: Vec<String> = plan
        .joints
        .iter()
        .map(pulvinus_worker::mjcf::joint_name)
        .collect();
    let angle_at: Vec<usize> = names
        .iter()
        .map(|n| {
            column("angle", n).with_context(|| {
                format!(
                    "{}: no column angle_{n}; the robot's hinges are {}",
                    file.display(),
                    names.join(", ")
                )
            })
        })
        .collect::<Result<_>>()?;
    let target_at: Vec<Option<usize>> = names.iter().map(|n| column("target", n)).collect();
    let mut steps = Vec::new();
    for (row, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        let number = |i: usize| -> Result<f64> {
            let cell = cells.get(i).copied().unwrap_or_default();
            let value: f64 = cell.trim().parse().with_context(|| {
                format!(
                    "{} row {}: {cell:?} is not a number",
                    file.display(),
                    row + 2
                )
            })?;
            anyhow::ensure!(
                value.is_finite(),
                "{} row {}: {value} is not finite",
                file.display(),
                row + 2
            );
            Ok(value)
        };
        let angles = angle_at
            .iter()
            .map(|&i| number(i))
            .collect::<Result<Vec<_>>>()?;
        let targets = target_at
            .iter()
            .map(|t| t.map_or(Ok(0.0), &number))
            .collect::<Result<Vec<_>>>()?;
        steps.push((targets, angles));
    }
    anyhow::ensure!(
        steps.len() == scenario.steps(),
        "{}: {} control steps; the scenario has {} ({} s of {} s steps)",
        file.display(),
        steps.len(),
        scenario.steps(),
        scenario.episode_seconds,
        scenario.control_period
    );
    Ok(steps)
}
