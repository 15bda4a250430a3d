//! What a report reads: every run directory under the given ones, each
//! from its store (configuration, every fitness), its best.json and its
//! summary.json; and the runs grouped by condition over seeds.

use crate::evolve::archive::{self, Axis, SearchKind, Strategy};
use crate::evolve::experiment::Condition;
use crate::store::files::{BestFile, RunStatus, Summary};
use crate::store::{DATABASE, RunStore};
use anyhow::{Context, Result};
use pulvinus_common::{Environment, Genome};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the report reads of one run.
pub(super) struct RunData {
    pub dir: PathBuf,
    pub condition: Condition,
    pub seed: u64,
    pub budget: u64,
    /// (evaluations done, best fitness so far), one point per evaluation.
    pub best_so_far: Vec<(u64, f64)>,
    pub final_fitness: f64,
    pub movement: f64,
    pub genome: Genome,
    pub complete: bool,
    /// Its settings but the seed, under the experiment file's keys: runs
    /// pooled over seeds must agree on them.
    pub settings: Vec<(&'static str, String)>,
    /// The behaviour grid its evaluations are placed in: MAP-Elites' own,
    /// or for a GA run the default one at its panel cap.
    pub axes: Vec<Axis>,
    /// Its archive: the best fitness any `ok` evaluation reached in each
    /// cell of `axes` (for MAP-Elites, its final archive).
    pub archive: BTreeMap<u32, f64>,
}

/// The run directories under `dir`, at most `depth` levels down, in name order.
pub fn find_runs(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    if dir.join(DATABASE).exists() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    if depth == 0 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for e in entries {
        find_runs(&e, depth - 1, out)?;
    }
    Ok(())
}

/// What the report needs of the run in `dir`, from its store (the
/// configuration and every fitness), its best.json and its summary.json.
fn load_run(dir: &Path) -> Result<RunData> {
    let store = RunStore::open(dir)?;
    let config = crate::evolve::run::parse_config(&store)?;
    let mut settings = crate::evolve::experiment::run_settings(&config);
    settings.retain(|(key, _)| *key != "seed");
    settings.push(("physics", format!("{:?}", config.physics)));
    let mut best = f64::NEG_INFINITY;
    let best_so_far = store
        .fitnesses()?
        .into_iter()
        .map(|(evaluation, fitness)| {
            best = best.max(fitness);
            (evaluation + 1, best)
        })
        .collect();
    let axes = match &config.ga.strategy {
        Strategy::MapElites { axes } => axes.clone(),
        Strategy::Ga => archive::default_axes(config.scenario.caps.solar),
    };
    let mut cells = BTreeMap::new();
    for (fitness, traits) in store.behaviours()? {
        let best = cells
            .entry(archive::cell(&axes, &traits))
            .or_insert(fitness);
        *best = best.max(fitness);
    }
    let best_file = BestFile::read(dir)?;
    // A run killed before its first summary counts as unfinished.
    let complete = Summary::read(dir).is_ok_and(|s| s.status == RunStatus::Complete);
    Ok(RunData {
        dir: dir.to_path_buf(),
        condition: Condition::of(&config),
        seed: config.seed,
        budget: config.ga.budget,
        best_so_far,
        final_fitness: best_file.fitness,
        movement: best_file.result.angular_movement,
        genome: best_file.genome,
        complete,
        settings,
        axes,
        archive: cells,
    })
}

/// Best fitness after `at` evaluations.
pub(super) fn best_at(run: &RunData, at: u64) -> Option<f64> {
    let i = run.best_so_far.partition_point(|(e, _)| *e <= at);
    (i > 0).then(|| run.best_so_far[i - 1].1)
}

/// Every run under `dirs` (up to three levels down: an experiment's
/// `<condition>/seed-<s>` cells, or run directories themselves).
pub(super) fn load_all(dirs: &[PathBuf]) -> Result<Vec<RunData>> {
    let mut paths = vec![];
    for d in dirs {
        find_runs(d, 3, &mut paths)?;
    }
    anyhow::ensure!(
        !paths.is_empty(),
        "no run directories (with a run.db) under {}",
        dirs.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    paths
        .iter()
        .map(|p| load_run(p).with_context(|| format!("reading the run in {}", p.display())))
        .collect()
}

/// A condition's place in a report ([`Condition::order`]).
type ConditionOrder = (usize, u32, u64, bool, u8);

/// The runs by condition, each condition's seeds in order, with the panel
/// caps and (moving-light) energy costs they span.
pub(super) struct Grid<'r> {
    pub by_condition: BTreeMap<ConditionOrder, (Condition, Vec<&'r RunData>)>,
    pub caps: Vec<u32>,
    pub costs: Vec<f64>,
}

impl<'r> Grid<'r> {
    /// The runs grouped; runs of one condition that differ in any other
    /// setting (budget, population, episode, rates, physics) are refused,
    /// naming what differs, rather than pooled as seeds of one condition.
    pub fn of(runs: &'r [RunData]) -> Result<Self> {
        let mut by_condition: BTreeMap<_, (Condition, Vec<&RunData>)> = BTreeMap::new();
        for r in runs {
            by_condition
                .entry(r.condition.order())
                .or_insert((r.condition, vec![]))
                .1
                .push(r);
        }
        for (c, rs) in by_condition.values_mut() {
            rs.sort_by_key(|r| r.seed);
            let first = rs[0];
            for r in rs.iter().skip(1) {
                let differ: Vec<String> = first
                    .settings
                    .iter()
                    .zip(&r.settings)
                    .filter(|(a, b)| a != b)
                    .map(|((key, a), (_, b))| format!("{key} {a} against {b}"))
                    .collect();
                anyhow::ensure!(
                    differ.is_empty(),
                    "{} and {} are both {} but differ in {}: they are not seeds of one condition; report them separately",
                    first.dir.display(),
                    r.dir.display(),
                    c.describe(),
                    differ.join(", ")
                );
            }
        }
        let mut caps: Vec<u32> = runs.iter().map(|r| r.condition.max_solar).collect();
        caps.sort_unstable();
        caps.dedup();
        let mut costs: Vec<f64> = runs
            .iter()
            .filter(|r| r.condition.environment == Environment::Moving)
            .map(|r| r.condition.energy_cost)
            .collect();
        costs.sort_by(f64::total_cmp);
        costs.dedup();
        Ok(Grid {
            by_condition,
            caps,
            costs,
        })
    }

    /// The GA's runs of one condition, if there are any (the paper's
    /// comparisons are between them).
    pub fn find(
        &self,
        environment: Environment,
        max_solar: u32,
        cost: f64,
    ) -> Option<&[&'r RunData]> {
        self.find_search(environment, max_solar, cost, SearchKind::Ga)
    }

    /// The runs of one condition under one search (the paper's layout,
    /// without flowers), if there are any.
    pub fn find_search(
        &self,
        environment: Environment,
        max_solar: u32,
        cost: f64,
        search: SearchKind,
    ) -> Option<&[&'r RunData]> {
        self.find_like(&Condition {
            environment,
            max_solar,
            energy_cost: cost,
            search,
            flowers: false,
        })
    }

    /// The runs of exactly `condition`, if there are any.
    pub fn find_like(&self, condition: &Condition) -> Option<&[&'r RunData]> {
        self.by_condition
            .values()
            .find(|(c, _)| c == condition)
            .map(|(_, rs)| rs.as_slice())
    }

    /// Each condition with its runs, in report order.
    pub fn conditions(&self) -> impl Iterator<Item = &(Condition, Vec<&'r RunData>)> {
        self.by_condition.values()
    }
}
