//! What the dashboard shows, read where the master already writes it: each
//! run directory's `summary.json` (rewritten every round), its `run.db`
//! (the rounds' best and mean fitness, opened read-only) and its
//! `best.json`; and, for a run on a cluster, the scheduler's workers. A
//! directory is read afresh on every poll, so the same code serves a run
//! in this process, one another master is writing, and finished ones.

use crate::cluster::Scheduler;
use crate::cluster::scheduler::WorkerStatus;
use crate::export::animate;
use crate::store::RunStore;
use crate::store::files::{BestFile, Summary};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Where the dashboard reads from.
pub struct Sources {
    /// Run directories, or directories holding runs (an experiment's
    /// grid), searched anew on every poll as cells appear.
    roots: Vec<PathBuf>,
    /// The live run's scheduler, when it evaluates on workers.
    scheduler: Option<Scheduler>,
    /// The animation page of each run's best robot, by run directory, with
    /// the evaluation it shows.
    robots: Mutex<HashMap<PathBuf, (u64, Arc<String>)>>,
}

/// One run, as the dashboard's table lists it.
#[derive(Debug, Serialize)]
pub struct RunRow {
    /// Its directory relative to the root it was found under: how the
    /// page asks for it.
    pub name: String,
    /// running, complete, stopped, or starting (no summary yet).
    pub status: String,
    pub evaluations: u64,
    pub budget: u64,
    pub rounds: u64,
    pub best_fitness: Option<f64>,
    pub best_evaluation: Option<u64>,
    /// This process's rate (the master's that writes the run).
    pub evaluations_per_second: f64,
    /// Seconds left at that rate, while it runs.
    pub eta_seconds: Option<f64>,
    pub evaluators: String,
    pub environment: String,
    pub energy_cost: f64,
    /// Why the run could not be read, if it could not.
    pub error: Option<String>,
}

/// Evaluations per worker name, over the runs' stores.
#[derive(Debug, Serialize)]
pub struct StoredWorker {
    pub name: String,
    pub evaluations: u64,
}

/// Everything the page shows but the curves and the robot.
#[derive(Debug, Serialize)]
pub struct Status {
    pub runs: Vec<RunRow>,
    /// The workers of this process's run, if it has any.
    pub workers: Option<Vec<WorkerStatus>>,
    /// Otherwise who made the stored evaluations.
    pub stored_workers: Vec<StoredWorker>,
}

/// A run's fitness curve from some point on: per committed round, the
/// evaluations done and the population's best and mean fitness.
#[derive(Debug, Serialize)]
pub struct Curve {
    pub budget: u64,
    pub points: Vec<(u64, f64, f64)>,
}

/// The status line of a run directory that has no summary yet.
const STARTING: &str = "starting";

impl Sources {
    pub fn new(roots: Vec<PathBuf>, scheduler: Option<Scheduler>) -> Self {
        Sources {
            roots,
            scheduler,
            robots: Mutex::new(HashMap::new()),
        }
    }

    /// The run directories under the roots, each with its name.
    fn runs(&self) -> Vec<(String, PathBuf)> {
        let mut out = vec![];
        for root in &self.roots {
            let mut found = vec![];
            // A root that does not exist yet (a run about to start) holds none.
            if crate::analysis::load::find_runs(root, 3, &mut found).is_err() {
                continue;
            }
            for dir in found {
                let name = match dir.strip_prefix(root) {
                    Ok(rel) if !rel.as_os_str().is_empty() => rel.display().to_string(),
                    _ => root.file_name().map_or_else(
                        || root.display().to_string(),
                        |n| n.to_string_lossy().into(),
                    ),
                };
                out.push((name, dir));
            }
        }
        out
    }

    /// The directory of the run called `name`, if there is one (only
    /// names the search found are answered, so no path escapes the roots).
    fn find(&self, name: &str) -> Option<PathBuf> {
        self.runs()
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, dir)| dir)
    }

    pub fn status(&self) -> Status {
        let runs = self.runs();
        let mut by_worker: HashMap<String, u64> = HashMap::new();
        let rows = runs
            .iter()
            .map(|(name, dir)| {
                if self.scheduler.is_none()
                    && let Ok(counts) =
                        RunStore::open_read_only(dir).and_then(|s| s.evaluations_by_worker())
                {
                    for (worker, n) in counts {
                        *by_worker.entry(worker).or_default() += n;
                    }
                }
                run_row(name, dir)
            })
            .collect();
        let mut stored_workers: Vec<StoredWorker> = by_worker
            .into_iter()
            .map(|(name, evaluations)| StoredWorker { name, evaluations })
            .collect();
        stored_workers.sort_by(|a, b| b.evaluations.cmp(&a.evaluations).then(a.name.cmp(&b.name)));
        Status {
            runs: rows,
            workers: self.scheduler.as_ref().map(Scheduler::roster),
            stored_workers,
        }
    }

    /// The curve of run `name` after `after` evaluations.
    pub fn curve(&self, name: &str, after: u64) -> Result<Option<Curve>> {
        let Some(dir) = self.find(name) else {
            return Ok(None);
        };
        let store = RunStore::open_read_only(&dir)?;
        let config = crate::evolve::run::parse_config(&store)?;
        let points = store
            .rounds_after(after)?
            .into_iter()
            .map(|r| (r.evaluations, r.best_fitness, r.mean_fitness))
            .collect();
        Ok(Some(Curve {
            budget: config.ga.budget,
            points,
        }))
    }

    /// The animation page of run `name`'s best robot so far (simulated
    /// once per new best), or None if there is no such run or no best yet.
    pub fn robot(&self, name: &str) -> Result<Option<Arc<String>>> {
        let Some(dir) = self.find(name) else {
            return Ok(None);
        };
        if !dir.join(crate::store::files::BEST).exists() {
            return Ok(None);
        }
        let best = BestFile::read(&dir)?;
        if let Some((evaluation, page)) = self.lock_robots().get(&dir)
            && *evaluation == best.evaluation
        {
            return Ok(Some(page.clone()));
        }
        let context = best.context().context(
            "this best.json predates stored scenarios; animate it with `master animate`",
        )?;
        let title = format!(
            "{name}: evaluation {}, fitness {:.4}",
            best.evaluation, best.fitness
        );
        let recording =
            animate::record(&best.body_plan, &context.scenario, &context.physics, &title)?;
        let page = Arc::new(animate::html(&recording)?);
        self.lock_robots()
            .insert(dir, (best.evaluation, page.clone()));
        Ok(Some(page))
    }

    fn lock_robots(&self) -> std::sync::MutexGuard<'_, HashMap<PathBuf, (u64, Arc<String>)>> {
        self.robots
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The table row of the run in `dir`.
fn run_row(name: &str, dir: &Path) -> RunRow {
    let mut row = RunRow {
        name: name.to_owned(),
        status: STARTING.into(),
        evaluations: 0,
        budget: 0,
        rounds: 0,
        best_fitness: None,
        best_evaluation: None,
        evaluations_per_second: 0.0,
        eta_seconds: None,
        evaluators: String::new(),
        environment: String::new(),
        energy_cost: 0.0,
        error: None,
    };
    if !dir.join(crate::store::files::SUMMARY).exists() {
        return row;
    }
    match Summary::read(dir) {
        Ok(s) => {
            let running = s.status == crate::store::files::RunStatus::Running;
            row.status = s.status.to_string();
            row.evaluations = s.evaluations;
            row.budget = s.budget;
            row.rounds = s.rounds;
            row.best_fitness = Some(s.best_fitness);
            row.best_evaluation = Some(s.best_evaluation);
            row.evaluations_per_second = s.evaluations_per_second;
            row.eta_seconds = running
                .then(|| {
                    crate::evolve::progress::eta(s.evaluations, s.budget, s.evaluations_per_second)
                })
                .flatten();
            row.evaluators = s.evaluators;
            row.environment = s.scenario.environment.to_string();
            row.energy_cost = s.scenario.energy_cost;
        }
        Err(e) => row.error = Some(format!("{e:#}")),
    }
    row
}
