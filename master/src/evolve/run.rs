//! A run: the GA, its evaluations, the store and the files beside it.
//!
//! Each round is asked from the GA, evaluated (in parallel, in order of
//! nothing: results are placed by candidate), told back in candidate order,
//! and committed to the store in one transaction; then `best.json` and
//! `summary.json` are rewritten. Evaluations run on worker processes over
//! gRPC (`cluster`), or on threads of this process.
//!
//! The phenotype cache: offspring whose mutations touched only dormant
//! genes develop into a robot identical to one already evaluated. Because
//! evaluation is deterministic, such offspring are answered from a cache
//! keyed by a SHA-256 of (a binary encoding of) what the simulator reads
//! (scenario, physics settings, environment, boxes, joints with their
//! controllers, panels, segments), and recorded as cache hits. Results are
//! identical with the cache on and off; only the time differs.

use crate::evolve::archive::Traits;
use crate::evolve::backend::{Backend, Done, Job, Threads};
use crate::evolve::ga::{Candidate, Ga, GaConfig};
pub use crate::store::files::StoredContext;
use crate::store::files::{BestFile, MasterSeconds, RunStatus, Summary};
use crate::store::writer::{Commit, StoreWriter};
use crate::store::{EvaluationRow, RoundSummary, RunStore};
use anyhow::{Context, Result};
use pulvinus_common::scenario::{Evaluation, Scenario, Status};
use pulvinus_common::{BodyPlan, develop};
use pulvinus_worker::PhysicsSettings;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Everything a run is a function of.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub scenario: Scenario,
    pub ga: GaConfig,
    pub seed: u64,
    pub physics: PhysicsSettings,
    /// Answer repeated phenotypes from the cache (changes speed, not results).
    pub cache: bool,
    /// How the cache is keyed (absent in runs from before there was a
    /// choice: JSON).
    #[serde(default)]
    pub cache_key: KeyEncoding,
}

/// How to run (not part of the result).
#[derive(Clone)]
pub struct Execution {
    /// Where evaluations run.
    pub backend: Arc<dyn Backend>,
    /// Draw a progress bar (on a terminal) instead of periodic log lines.
    pub progress_bar: bool,
    /// Set to stop after the current round (Ctrl-C, SIGTERM).
    pub stop: Arc<AtomicBool>,
    /// A bar shared by several runs (an experiment grid): each run adds its
    /// evaluations to it instead of drawing its own.
    pub progress: Option<crate::evolve::progress::Meter>,
    /// Added to each evaluation's number to make its task's id: runs that
    /// share one worker pool at once (a grid's concurrent cells) get
    /// distinct bases, so their tasks never share an id. A single run's
    /// tasks are its evaluation numbers (base 0).
    pub task_base: u64,
}

impl Default for Execution {
    fn default() -> Self {
        Execution {
            backend: Arc::new(Threads(
                std::thread::available_parallelism().map_or(1, |n| n.get()),
            )),
            progress_bar: std::io::stderr().is_terminal(),
            stop: Arc::new(AtomicBool::new(false)),
            progress: None,
            task_base: 0,
        }
    }
}

/// How a run keys its phenotype cache. A run keeps the encoding it began
/// with, because a resumed run rebuilds its cache from the keys stored
/// with its evaluations: runs from before the binary key (their stored
/// configuration has none) go on with the JSON one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KeyEncoding {
    /// SHA-256 of the canonical JSON: the first key.
    #[default]
    Json,
    /// SHA-256 of a binary encoding (postcard) of the same fields: about a
    /// fifth of the JSON key's cost, which was most of the master's time
    /// per result (float formatting, string escapes and hashing 5-20 KB of
    /// text per candidate).
    Binary,
}

/// A run's cache keys under its encoding. For the binary key the run's
/// context is hashed once, not once per candidate.
pub struct Keyer<'a> {
    scenario: &'a Scenario,
    physics: &'a PhysicsSettings,
    /// The binary key's hasher, fed with the context already.
    binary: Option<Sha256>,
}

impl<'a> Keyer<'a> {
    /// [`KeyEncoding::Binary`]'s context: the scenario and physics (the
    /// same for every candidate of a run) as their JSON, length-prefixed.
    pub fn new(
        encoding: KeyEncoding,
        scenario: &'a Scenario,
        physics: &'a PhysicsSettings,
    ) -> Self {
        let binary = (encoding == KeyEncoding::Binary).then(|| {
            let context = serde_json::to_vec(&(scenario, physics)).expect("settings serialise");
            let mut hasher = Sha256::new();
            hasher.update(b"pulvinus phenotype key 2\0");
            hasher.update((context.len() as u64).to_le_bytes());
            hasher.update(&context);
            hasher
        });
        Keyer {
            scenario,
            physics,
            binary,
        }
    }

    /// The cache key of `plan`. Binary: the context, then the robot's
    /// environment, boxes, joints with their controllers, panels and
    /// segments in postcard's encoding (little-endian floats, varint
    /// lengths and tags: one byte string per value of these types).
    pub fn key(&self, plan: &BodyPlan) -> [u8; 32] {
        #[derive(Serialize)]
        struct Robot<'a> {
            environment: pulvinus_common::Environment,
            shapes: &'a [pulvinus_common::body::PlacedShape],
            joints: &'a [pulvinus_common::body::ServoJoint],
            panels: &'a [pulvinus_common::body::Panel],
            segments: &'a [pulvinus_common::body::Segment],
        }
        let Some(context) = &self.binary else {
            return phenotype_key(plan, self.scenario, self.physics);
        };
        let robot = postcard::to_allocvec(&Robot {
            environment: plan.environment,
            shapes: &plan.shapes,
            joints: &plan.joints,
            panels: &plan.panels,
            segments: &plan.segments,
        })
        .expect("body plans serialise");
        let mut hasher = context.clone();
        hasher.update(&robot);
        hasher.finalize().into()
    }
}

/// [`KeyEncoding::Binary`]'s key of one robot ([`Keyer`] for many).
pub fn binary_phenotype_key(
    plan: &BodyPlan,
    scenario: &Scenario,
    physics: &PhysicsSettings,
) -> [u8; 32] {
    Keyer::new(KeyEncoding::Binary, scenario, physics).key(plan)
}

/// The cache key of a developed robot in a scenario ([`KeyEncoding::Json`]).
pub fn phenotype_key(plan: &BodyPlan, scenario: &Scenario, physics: &PhysicsSettings) -> [u8; 32] {
    #[derive(Serialize)]
    struct Key<'a> {
        scenario: &'a Scenario,
        physics: &'a PhysicsSettings,
        environment: pulvinus_common::Environment,
        shapes: &'a [pulvinus_common::body::PlacedShape],
        joints: &'a [pulvinus_common::body::ServoJoint],
        panels: &'a [pulvinus_common::body::Panel],
        segments: &'a [pulvinus_common::body::Segment],
    }
    let key = Key {
        scenario,
        physics,
        environment: plan.environment,
        shapes: &plan.shapes,
        joints: &plan.joints,
        panels: &plan.panels,
        segments: &plan.segments,
    };
    let bytes = serde_json::to_vec(&key).expect("body plans serialise");
    Sha256::digest(&bytes).into()
}

/// One candidate's evaluation, before it is folded.
struct Evaluated {
    evaluation: Evaluation,
    plan: Option<BodyPlan>,
    key: [u8; 32],
    cache_hit: bool,
    seconds: f64,
    worker: String,
}

/// Evaluates a batch: develops every candidate, answers repeats from the
/// cache (the first occurrence in batch order is simulated), simulates the
/// rest on the backend, and returns results in candidate order. Each job
/// is handed to the backend as soon as its candidate is developed and
/// keyed ([`Backend::start`]), so workers begin on the first while the
/// master develops the rest.
fn evaluate_batch(
    batch: &[Candidate],
    config: &RunConfig,
    cache: &mut HashMap<[u8; 32], Evaluation>,
    backend: &dyn Backend,
    task_base: u64,
) -> Vec<Evaluated> {
    let mut plans: Vec<Result<BodyPlan, String>> = Vec::with_capacity(batch.len());
    let mut keys: Vec<[u8; 32]> = Vec::with_capacity(batch.len());
    // Which candidates must be simulated: those that developed, are not in
    // the cache (when there is one) and, with a cache, are the first of
    // their key in the batch (the others are answered from it).
    let mut to_simulate = Vec::new();
    let mut first_of_key: HashMap<[u8; 32], usize> = HashMap::new();
    let keyer = Keyer::new(config.cache_key, &config.scenario, &config.physics);
    for (i, c) in batch.iter().enumerate() {
        let plan = develop(
            &c.genome,
            config.scenario.environment,
            &config.scenario.caps,
        )
        .map_err(|e| e.to_string());
        let key: [u8; 32] = match &plan {
            Ok(plan) => keyer.key(plan),
            Err(e) => Sha256::digest(e.as_bytes()).into(),
        };
        if let Ok(plan) = &plan {
            let repeat =
                config.cache && (cache.contains_key(&key) || first_of_key.contains_key(&key));
            if !repeat {
                if config.cache {
                    first_of_key.insert(key, i);
                }
                to_simulate.push(i);
                backend.start(
                    config,
                    &Job {
                        id: task_base + c.id,
                        genome: &c.genome,
                        plan,
                    },
                );
            }
        }
        plans.push(plan);
        keys.push(key);
    }
    let jobs: Vec<Job<'_>> = to_simulate
        .iter()
        .filter_map(|&i| {
            let plan = plans[i].as_ref().ok()?;
            Some(Job {
                id: task_base + batch[i].id,
                genome: &batch[i].genome,
                plan,
            })
        })
        .collect();
    let mut simulated: Vec<Option<Done>> = vec![None; batch.len()];
    for (&i, done) in to_simulate.iter().zip(backend.evaluate(config, &jobs)) {
        simulated[i] = Some(done);
    }
    let mut out = Vec::with_capacity(batch.len());
    for (i, plan) in plans.into_iter().enumerate() {
        let key = keys[i];
        let (evaluation, cache_hit, seconds, worker) = match (&plan, simulated[i].take()) {
            (Err(e), _) => (
                Evaluation::failed(Status::Failed(format!("genome does not develop: {e}"))),
                false,
                0.0,
                "master".to_string(),
            ),
            (Ok(_), Some(done)) => {
                if config.cache {
                    cache.insert(key, done.evaluation.clone());
                }
                (done.evaluation, false, done.seconds, done.worker)
            }
            (Ok(_), None) => (
                cache
                    .get(&key)
                    .cloned()
                    .expect("cached or simulated earlier in the batch"),
                true,
                0.0,
                "cache".to_string(),
            ),
        };
        out.push(Evaluated {
            evaluation,
            plan: plan.ok(),
            key,
            cache_hit,
            seconds,
            worker,
        });
    }
    out
}

/// Starts a new run in `dir`.
pub fn start(dir: &Path, config: RunConfig, execution: &Execution) -> Result<Summary> {
    config.scenario.validate().context("scenario")?;
    let ga = Ga::new(config.ga.clone(), config.seed)?;
    let _lock = crate::store::RunLock::acquire(dir)?;
    let store = RunStore::create(dir, &serde_json::to_string_pretty(&config)?)?;
    tracing::info!(dir = %dir.display(), seed = config.seed, budget = config.ga.budget, "run started");
    drive(dir, store, ga, config, HashMap::new(), execution)
}

/// The configuration a run in `dir` was started with.
pub fn stored_config(dir: &Path) -> Result<RunConfig> {
    parse_config(&RunStore::open(dir)?)
}

/// The configuration stored in a run's store: the one reader of it.
pub fn parse_config(store: &RunStore) -> Result<RunConfig> {
    serde_json::from_str(&store.config_json()?)
        .context("the run's stored configuration does not parse")
}

/// Continues the run in `dir` from its last committed round.
pub fn resume(dir: &Path, execution: &Execution) -> Result<Summary> {
    resume_with_budget(dir, execution, None)
}

/// The configuration the run in `dir` continues under: its own, with the
/// budget `budget` when given (checked: a run cannot be cut below what it
/// has evaluated, nor below its population). Reads and checks only, so
/// `master resume` calls it before any worker starts.
pub fn resumed_config(dir: &Path, budget: Option<u64>) -> Result<RunConfig> {
    if !dir.join(crate::store::DATABASE).exists() {
        // Checked first, so a mistyped path is not created by the lock.
        anyhow::bail!(
            "{} holds no run (no {})",
            dir.display(),
            crate::store::DATABASE
        );
    }
    let store = RunStore::open(dir)?;
    let mut config = parse_config(&store)?;
    if let Some(budget) = budget {
        let state = store.checkpoint()?;
        let done = state.as_ref().map_or(0, |s| s.evaluations);
        anyhow::ensure!(
            budget >= done,
            "--evaluations {budget}: the run has made {done} evaluations already"
        );
        if let Some(state) = &state
            && budget > done
            && Ga::cut_unrecorded(&config.ga, state)
        {
            anyhow::bail!(
                "--evaluations {budget}: the run's last round was cut short by its budget of {} in a version that kept no record of it, so extended it would not be the run planned with {budget} from the start; start that run afresh",
                config.ga.budget
            );
        }
        config.ga.budget = budget;
        config
            .ga
            .validate()
            .map_err(|e| anyhow::anyhow!("--evaluations {budget}: {e}"))?;
    }
    Ok(config)
}

/// Continues the run in `dir`, under the budget `budget` when given: the
/// run then is, bit for bit, the run that had that budget from the start
/// (a last round the old budget cut short is finished first).
pub fn resume_with_budget(
    dir: &Path,
    execution: &Execution,
    budget: Option<u64>,
) -> Result<Summary> {
    let config = resumed_config(dir, budget)?;
    let _lock = crate::store::RunLock::acquire(dir)?;
    let mut store = RunStore::open_to_continue(dir)?;
    if let Some(warning) = other_physics(&store)? {
        tracing::warn!(dir = %dir.display(), "{warning}");
    }
    let stored = parse_config(&store)?;
    if stored.ga.budget != config.ga.budget {
        store.set_config_json(&serde_json::to_string_pretty(&config)?)?;
        tracing::info!(
            dir = %dir.display(),
            "the run's budget is now {} evaluations (it was {})",
            config.ga.budget,
            stored.ga.budget
        );
    }
    let ga = match store.checkpoint()? {
        Some(state) => Ga::resume(config.ga.clone(), state),
        None => Ga::new(config.ga.clone(), config.seed)?,
    };
    let mut cache = HashMap::new();
    if config.cache {
        for (key, evaluation) in store.cached_evaluations()? {
            cache.entry(key).or_insert(evaluation);
        }
    }
    store.export_csv()?;
    tracing::info!(
        dir = %dir.display(),
        evaluations = ga.state().evaluations,
        budget = config.ga.budget,
        "run resumed"
    );
    drive(dir, store, ga, config, cache, execution)
}

/// Why a resumed run will not be the run it would have been, if the
/// build that made its evaluations so far computed other physics than
/// this one (its recorded fingerprint differs, or it recorded none): the
/// rest of the run is simulated differently, and the phenotype cache
/// hands back the old build's results for robots seen before. None when
/// the fingerprints agree.
pub fn other_physics(store: &RunStore) -> Result<Option<String>> {
    let ours = crate::store::physics_fingerprint_hex();
    let short = |f: &str| f.chars().take(12).collect::<String>();
    Ok(match store.physics_fingerprint()? {
        Some(theirs) if theirs == ours => None,
        Some(theirs) => Some(format!(
            "this run's evaluations so far were made by a pulvinus build whose physics fingerprint is {}; this build's is {}: its simulator computes other bits, so the rest of the run is simulated differently and will not match the run uninterrupted (cached robots keep the old results); resume with the build that began the run to keep it exact",
            short(&theirs),
            short(&ours)
        )),
        None => Some(format!(
            "this run was made before runs recorded their physics fingerprint, so it may have been simulated by a build whose physics differ from this one's ({}); if so, the rest of the run will not match the run uninterrupted",
            short(&ours)
        )),
    })
}

struct Progress {
    bar: Option<crate::evolve::progress::Meter>,
    shared: Option<crate::evolve::progress::Meter>,
    shown: u64,
    last_log: Instant,
}

impl Progress {
    /// Progress of a run `done` of whose `budget` evaluations were made
    /// before (they move the bar but count for no rate).
    fn new(execution: &Execution, done: u64, budget: u64) -> Self {
        let bar = execution.progress_bar.then(|| {
            let bar = crate::evolve::progress::Meter::new(budget, "evaluations");
            bar.carry(done);
            bar
        });
        let shared = execution.progress.clone();
        if let Some(shared) = &shared {
            shared.carry(done);
        }
        Progress {
            bar,
            shared,
            shown: done,
            last_log: Instant::now(),
        }
    }

    fn update(&mut self, done: u64, budget: u64, best: f64, rate: f64, evaluators: &str) {
        let message = format!("best fitness {best:.4}, {evaluators}");
        if let Some(shared) = &self.shared {
            shared.advance(done.saturating_sub(self.shown));
            self.shown = done;
            return;
        }
        match &self.bar {
            Some(bar) => {
                bar.advance(done.saturating_sub(self.shown));
                self.shown = done;
                bar.set_message(message);
            }
            None if self.last_log.elapsed().as_secs() >= 10 || done >= budget => {
                let eta = if rate > 0.0 {
                    (budget - done) as f64 / rate
                } else {
                    f64::NAN
                };
                tracing::info!(
                    "{done}/{budget} evaluations, {message}, {rate:.1} evaluations/s, ETA {eta:.0} s"
                );
                self.last_log = Instant::now();
            }
            None => {}
        }
    }

    /// Ends the bar: where it is if the run was stopped.
    fn finish(&self, stopped: bool) {
        if let Some(bar) = &self.bar {
            bar.end(stopped);
        }
    }
}

/// Runs rounds until the budget is spent or a stop is asked: each round
/// asked of the GA, evaluated, told back in candidate order, then handed to
/// the store's thread, which commits it and rewrites best.json and
/// summary.json while the next round is evaluated. Long because a round
/// is that sequence, and its order is the run's crash safety.
fn drive(
    dir: &Path,
    store: RunStore,
    mut ga: Ga,
    config: RunConfig,
    mut cache: HashMap<[u8; 32], Evaluation>,
    execution: &Execution,
) -> Result<Summary> {
    let started = Instant::now();
    let dir: PathBuf = dir.to_owned();
    // What earlier processes of this run spent and achieved, so a resumed
    // run's summary gives the whole run's wall time (a process killed
    // between summaries loses only the time since its last round).
    let earlier = Summary::read(&dir).ok();
    let earlier_seconds = earlier.as_ref().map_or(0.0, |s| s.wall_seconds);
    let (_, stored_hits) = store.counts()?;
    let mut cache_hits = stored_hits;
    let done_at_start = ga.state().evaluations;
    let mut progress = Progress::new(execution, done_at_start, config.ga.budget);
    let mut best: Option<(u64, f64)> = store.best()?;
    let mut status = RunStatus::Complete;
    let mut writer = StoreWriter::spawn(store, dir.clone())?;
    let mut clock = MasterSeconds::default();
    let mut lap = Instant::now();
    let mut split = |into: &mut f64| {
        let now = Instant::now();
        *into += (now - lap).as_secs_f64();
        lap = now;
    };
    while !ga.is_done() {
        if execution.stop.load(Ordering::SeqCst) {
            status = RunStatus::Stopped;
            break;
        }
        split(&mut clock.files);
        let batch = ga.ask();
        split(&mut clock.ask);
        let results = evaluate_batch(
            &batch,
            &config,
            &mut cache,
            execution.backend.as_ref(),
            execution.task_base,
        );
        split(&mut clock.evaluate);
        let told: Vec<(u64, f64, Option<Traits>)> = batch
            .iter()
            .zip(&results)
            .map(|(c, r)| (c.id, r.evaluation.fitness, traits(r)))
            .collect();
        let folded = ga.tell_traits(&told)?;
        let mut rows = Vec::with_capacity(batch.len());
        let mut new_best = None;
        for ((c, r), accepted) in batch.iter().zip(&results).zip(&folded.accepted) {
            cache_hits += r.cache_hit as u64;
            if best.is_none_or(|(_, f)| r.evaluation.fitness > f) {
                best = Some((c.id, r.evaluation.fitness));
                new_best = Some((c, r));
            }
            rows.push(evaluation_row(c, r, *accepted));
        }
        let summary = round_summary(&ga, batch[0].round);
        let best_file = new_best.and_then(|(c, r)| {
            r.plan.as_ref().map(|plan| BestFile {
                evaluation: c.id,
                fitness: r.evaluation.fitness,
                genome: c.genome.clone(),
                result: r.evaluation.clone(),
                body_plan: plan.clone(),
                scenario: Some(config.scenario),
                physics: Some(config.physics),
            })
        });
        split(&mut clock.tell);
        let elapsed = started.elapsed().as_secs_f64();
        let rate = (ga.state().evaluations - done_at_start) as f64 / elapsed.max(1e-9);
        let timing = Timing {
            wall_seconds: earlier_seconds + elapsed,
            rate,
            master: clock,
        };
        progress.update(
            ga.state().evaluations,
            config.ga.budget,
            summary.best_fitness,
            rate,
            &execution.backend.describe(),
        );
        let running = summary_of(
            &ga,
            &config,
            best,
            cache_hits,
            timing,
            RunStatus::Running,
            execution,
        );
        split(&mut clock.files);
        // Written on the store's thread while the next round is evaluated.
        writer.commit(Commit {
            rows,
            batch: Arc::clone(&batch),
            round: summary,
            state: crate::store::StoredState::slim(ga.state()),
            best: best_file,
            summary: running,
        })?;
        split(&mut clock.store);
    }
    clock.store_thread = writer.finish()?;
    split(&mut clock.store);
    split(&mut clock.files);
    progress.finish(status == RunStatus::Stopped);
    let elapsed = started.elapsed().as_secs_f64();
    let evaluated = ga.state().evaluations - done_at_start;
    // A process that found the run complete keeps the rate and clock of
    // the one that evaluated.
    let kept = earlier.filter(|_| evaluated == 0);
    let timing = Timing {
        wall_seconds: earlier_seconds + elapsed,
        rate: kept
            .as_ref()
            .map_or(evaluated as f64 / elapsed.max(1e-9), |s| {
                s.evaluations_per_second
            }),
        master: kept.as_ref().map_or(clock, |s| s.master_seconds),
    };
    let summary = summary_of(&ga, &config, best, cache_hits, timing, status, execution);
    summary.write(&dir)?;
    tracing::info!(
        %status,
        evaluations = summary.evaluations,
        best_fitness = summary.best_fitness,
        cache_hits,
        seconds = format!("{elapsed:.1}"),
        "run {status}"
    );
    Ok(summary)
}

/// What MAP-Elites' descriptors read of an evaluation: None unless it
/// developed and ended `ok`.
fn traits(r: &Evaluated) -> Option<Traits> {
    let plan = r.plan.as_ref()?;
    r.evaluation.status.is_ok().then_some(Traits {
        panels: plan.panels.len(),
        servos: plan.servo_count(),
        modules: plan.modules.len(),
        movement: r.evaluation.angular_movement,
    })
}

/// The store's row of a candidate's evaluation.
fn evaluation_row(c: &Candidate, r: &Evaluated, accepted: bool) -> EvaluationRow {
    let (modules, servos, panels) = r.plan.as_ref().map_or((0, 0, 0), |p| {
        (
            p.modules.len() as u32,
            p.servo_count() as u32,
            p.panels.len() as u32,
        )
    });
    EvaluationRow {
        id: c.id,
        round: c.round,
        origin: c.origin,
        accepted,
        evaluation: r.evaluation.clone(),
        modules,
        servos,
        panels,
        // Written on the store's thread, from the commit's batch.
        genome_json: String::new(),
        phenotype: r.key,
        cache_hit: r.cache_hit,
        worker: r.worker.clone(),
        seconds: r.seconds,
    }
}

/// The population's best and mean fitness after `round`.
fn round_summary(ga: &Ga, round: u64) -> RoundSummary {
    let fitness: Vec<f64> = ga.state().population.iter().map(|m| m.fitness).collect();
    RoundSummary {
        round,
        evaluations: ga.state().evaluations,
        best_fitness: fitness.iter().copied().fold(f64::MIN, f64::max),
        mean_fitness: fitness.iter().sum::<f64>() / fitness.len() as f64,
    }
}

/// A summary's clock: the whole run's wall time so far, and the rate of
/// the process that evaluated.
#[derive(Clone, Copy)]
struct Timing {
    wall_seconds: f64,
    rate: f64,
    master: MasterSeconds,
}

fn summary_of(
    ga: &Ga,
    config: &RunConfig,
    best: Option<(u64, f64)>,
    cache_hits: u64,
    timing: Timing,
    status: RunStatus,
    execution: &Execution,
) -> Summary {
    Summary {
        status,
        evaluations: ga.state().evaluations,
        budget: config.ga.budget,
        rounds: ga.state().rounds,
        best_fitness: best.map_or(0.0, |b| b.1),
        best_evaluation: best.map_or(0, |b| b.0),
        cache_hits,
        wall_seconds: timing.wall_seconds,
        evaluations_per_second: timing.rate,
        master_seconds: timing.master,
        seed: config.seed,
        evaluators: execution.backend.describe(),
        scenario: config.scenario,
        ga: config.ga.clone(),
        physics: config.physics,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evolve::backend::StandIn;
    use std::sync::atomic::AtomicUsize;

    fn config(budget: u64) -> RunConfig {
        RunConfig {
            scenario: Scenario::default(),
            ga: GaConfig {
                population: 12,
                round_size: 12,
                budget,
                ..GaConfig::default()
            },
            seed: 7,
            physics: PhysicsSettings::default(),
            cache: true,
            cache_key: KeyEncoding::Binary,
        }
    }

    /// A run records the physics fingerprint of the build that made it; a
    /// resume by that build says nothing, and one whose fingerprint
    /// differs (or a run that recorded none) is told, both fingerprints
    /// named.
    #[test]
    fn a_resume_under_other_physics_is_told() {
        let dir = tempfile::tempdir().unwrap();
        let store = RunStore::create(dir.path(), "{}").unwrap();
        let ours = crate::store::physics_fingerprint_hex();
        assert_eq!(ours.len(), 64);
        assert_eq!(store.physics_fingerprint().unwrap(), Some(ours.clone()));
        assert_eq!(other_physics(&store).unwrap(), None);
        drop(store);
        let db = rusqlite::Connection::open(RunStore::path(dir.path())).unwrap();
        db.execute(
            "UPDATE meta SET value = 'ab12cd34ef56ab12cd34ef56' WHERE key = 'physics_fingerprint'",
            [],
        )
        .unwrap();
        let store = RunStore::open(dir.path()).unwrap();
        let warning = other_physics(&store).unwrap().unwrap();
        assert!(warning.contains("ab12cd34ef56"), "{warning}");
        assert!(warning.contains(&ours[..12]), "{warning}");
        drop(store);
        db.execute("DELETE FROM meta WHERE key = 'physics_fingerprint'", [])
            .unwrap();
        let store = RunStore::open(dir.path()).unwrap();
        let warning = other_physics(&store).unwrap().unwrap();
        assert!(warning.contains("before runs recorded"), "{warning}");
    }

    /// The binary key tells robots apart exactly as the JSON key does: over
    /// 3 000 offspring of a small population (many of them repeats, from
    /// dormant mutations), two robots share a binary key if and only if
    /// they share a JSON key; the scenario and physics are in it. A stored
    /// configuration without the field is a JSON-keyed run.
    #[test]
    fn the_binary_key_partitions_robots_as_the_json_key_does() {
        use pulvinus_common::{SeededRng, Variation};
        use rand::SeedableRng;
        let (scenario, physics) = (Scenario::default(), PhysicsSettings::default());
        let v = Variation::default();
        let mut rng = SeededRng::seed_from_u64(3);
        let parents: Vec<_> = (0..8)
            .map(|_| v.random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng))
            .collect();
        let mut by_json: HashMap<[u8; 32], usize> = HashMap::new();
        let mut by_binary: HashMap<[u8; 32], usize> = HashMap::new();
        let mut pairs = std::collections::HashSet::new();
        for i in 0..3000 {
            let child = v.offspring(&parents[i % 8], &parents[(i * 5 + 1) % 8], &mut rng);
            let Ok(plan) = develop(&child, scenario.environment, &scenario.caps) else {
                continue;
            };
            let json = phenotype_key(&plan, &scenario, &physics);
            let binary = binary_phenotype_key(&plan, &scenario, &physics);
            let a = *by_json.entry(json).or_insert(i);
            let b = *by_binary.entry(binary).or_insert(i);
            assert_eq!(
                a, b,
                "candidate {i}: the keys group it with different robots"
            );
            pairs.insert((json, binary));
        }
        assert_eq!(by_json.len(), by_binary.len());
        assert_eq!(pairs.len(), by_json.len());
        assert!(
            by_json.len() < 2500,
            "{} distinct of 3000: repeats tested",
            by_json.len()
        );
        let plan = develop(&parents[0], scenario.environment, &scenario.caps).unwrap();
        let costly = Scenario {
            energy_cost: 0.5,
            ..scenario
        };
        assert_ne!(
            binary_phenotype_key(&plan, &scenario, &physics),
            binary_phenotype_key(&plan, &costly, &physics)
        );
        assert_ne!(
            binary_phenotype_key(&plan, &scenario, &physics),
            binary_phenotype_key(&plan, &scenario, &PhysicsSettings::rapier())
        );
        let mut stored = serde_json::to_value(config(10)).unwrap();
        stored.as_object_mut().unwrap().remove("cache_key");
        let old: RunConfig = serde_json::from_value(stored).unwrap();
        assert_eq!(old.cache_key, KeyEncoding::Json);
    }

    fn on(backend: Arc<dyn Backend>) -> Execution {
        Execution {
            backend,
            progress_bar: false,
            ..Execution::default()
        }
    }

    /// The stand-in, which asks the run to stop after `rounds` rounds.
    struct StopsAfter {
        inner: StandIn,
        rounds: AtomicUsize,
        stop: Arc<AtomicBool>,
    }

    impl Backend for StopsAfter {
        fn evaluate(&self, config: &RunConfig, jobs: &[Job<'_>]) -> Vec<Done> {
            if self.rounds.fetch_sub(1, Ordering::SeqCst) == 1 {
                self.stop.store(true, Ordering::SeqCst);
            }
            self.inner.evaluate(config, jobs)
        }

        fn describe(&self) -> String {
            "a stand-in that stops".into()
        }
    }

    /// A run stopped after 3 rounds and resumed writes, byte for byte, the
    /// evaluations and best robot of the run never stopped; the phenotype
    /// cache answers repeats without the backend.
    #[test]
    fn a_stopped_and_resumed_run_is_the_run_never_stopped() {
        let whole = tempfile::tempdir().unwrap();
        let stand_in = Arc::new(StandIn::default());
        let summary = start(whole.path(), config(120), &on(stand_in.clone())).unwrap();
        assert_eq!(summary.status, RunStatus::Complete);
        assert_eq!(summary.evaluations, 120);
        let simulated = stand_in.evaluated.load(Ordering::SeqCst) as u64;
        assert_eq!(simulated + summary.cache_hits, 120);

        let parts = tempfile::tempdir().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = Arc::new(StopsAfter {
            inner: StandIn::default(),
            rounds: AtomicUsize::new(3),
            stop: stop.clone(),
        });
        let mut first = on(stopping);
        first.stop = stop;
        let stopped = start(parts.path(), config(120), &first).unwrap();
        assert_eq!(stopped.status, RunStatus::Stopped);
        assert_eq!(stopped.evaluations, 36);
        let resumed = resume(parts.path(), &on(Arc::new(StandIn::default()))).unwrap();
        assert_eq!(resumed.status, RunStatus::Complete);
        // The summary's clock is the whole run's: the stopped part's time
        // is kept, and a resume that finds nothing to do changes neither it
        // nor the rate.
        assert!(resumed.wall_seconds >= stopped.wall_seconds);
        let again = resume(parts.path(), &on(Arc::new(StandIn::default()))).unwrap();
        assert!(again.wall_seconds >= resumed.wall_seconds);
        assert!(again.wall_seconds < resumed.wall_seconds + 5.0);
        assert_eq!(again.evaluations_per_second, resumed.evaluations_per_second);
        for file in [crate::store::EVALUATIONS_CSV, crate::store::files::BEST] {
            assert_eq!(
                std::fs::read(whole.path().join(file)).unwrap(),
                std::fs::read(parts.path().join(file)).unwrap(),
                "{file}"
            );
        }
    }
}
