//! The JSON files beside `run.db`, typed, each with its one writer and
//! its readers: `summary.json` ([`Summary`], rewritten after every round,
//! with the run's [`RunStatus`]) and `best.json` ([`BestFile`], rewritten
//! whenever the best fitness rises). docs/data.md describes both.

use anyhow::{Context, Result};
use pulvinus_common::scenario::{Evaluation, Scenario};
use pulvinus_common::{BodyPlan, Genome};
use pulvinus_worker::PhysicsSettings;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file name of a run's summary.
pub const SUMMARY: &str = "summary.json";
/// The file name of a run's best robot.
pub const BEST: &str = "best.json";
/// Largest summary.json or best.json read (a 17-module robot's best.json
/// is about 20 KB).
const MAX_FILE_BYTES: u64 = 16 << 20;

/// Writes `value` as pretty JSON to `path`, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    Ok(pulvinus_common::write_file(path, text.as_bytes())?)
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Evaluating (or killed while it was: `master resume` continues it).
    Running,
    /// Its whole budget is evaluated.
    Complete,
    /// Stopped on request after a whole round (`master resume` continues it).
    Stopped,
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RunStatus::Running => "running",
            RunStatus::Complete => "complete",
            RunStatus::Stopped => "stopped",
        })
    }
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub status: RunStatus,
    pub evaluations: u64,
    pub budget: u64,
    pub rounds: u64,
    pub best_fitness: f64,
    pub best_evaluation: u64,
    pub cache_hits: u64,
    /// Wall time of the whole run, summed over the processes that ran it
    /// (a killed process counts up to its last committed round).
    pub wall_seconds: f64,
    /// Evaluations per second of the last process that evaluated any.
    pub evaluations_per_second: f64,
    /// Where that process's time went, round by round (absent in
    /// summaries written before it was kept).
    #[serde(default)]
    pub master_seconds: MasterSeconds,
    pub seed: u64,
    /// Where evaluations ran, e.g. "2 workers".
    pub evaluators: String,
    pub scenario: Scenario,
    pub ga: crate::evolve::ga::GaConfig,
    /// The physics settings every evaluation ran with (the engine among them).
    /// A summary from before they were written comes from a rapier run.
    #[serde(default = "PhysicsSettings::rapier")]
    pub physics: PhysicsSettings,
}

/// The master's wall time in one process of a run, by what it was doing,
/// summed over rounds: what bounds the results/s one master can take in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MasterSeconds {
    /// Making each round's offspring (`ask`).
    pub ask: f64,
    /// Waiting for the round's evaluations: phenotype keys, the cache,
    /// sending tasks and taking in results (`evaluate`).
    pub evaluate: f64,
    /// Folding results into the population (`tell`) and building the rows.
    pub tell: f64,
    /// Waiting for the store's thread to take the round (it writes the
    /// round before meanwhile), and for it to finish at the end.
    pub store: f64,
    /// What the store's thread spent writing: packing, the transaction,
    /// the CSV rows, best.json and summary.json (overlapping the rest).
    #[serde(default)]
    pub store_thread: f64,
    /// The progress line and the summary's making.
    pub files: f64,
}

impl Summary {
    /// The summary of the run in `dir`.
    pub fn read(dir: &Path) -> Result<Summary> {
        let path = dir.join(SUMMARY);
        let text = pulvinus_common::read_text_bounded(&path, MAX_FILE_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} does not parse", path.display()))
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json(&dir.join(SUMMARY), self)
    }
}

/// `best.json`: the run's best robot so far, and what it was developed and
/// scored under, so commands that read it rebuild the same robot.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BestFile {
    /// Its evaluation number in the run.
    pub evaluation: u64,
    pub fitness: f64,
    pub genome: Genome,
    pub result: Evaluation,
    pub body_plan: BodyPlan,
    /// Absent in files from before it was written.
    #[serde(default)]
    pub scenario: Option<Scenario>,
    /// Absent in files from before it was written (a file that has a
    /// scenario but no physics comes from a rapier run).
    #[serde(default)]
    pub physics: Option<PhysicsSettings>,
}

impl BestFile {
    /// The best robot of the run in `dir`, its genome checked.
    pub fn read(dir: &Path) -> Result<BestFile> {
        let path = dir.join(BEST);
        let text =
            pulvinus_common::read_text_bounded(&path, MAX_FILE_BYTES).with_context(|| {
                format!(
                    "reading {}: is {} a run directory with at least one round?",
                    path.display(),
                    dir.display()
                )
            })?;
        let best: BestFile = serde_json::from_str(&text)
            .with_context(|| format!("{} does not parse", path.display()))?;
        best.genome
            .validate()
            .with_context(|| format!("{}: genome", path.display()))?;
        Ok(best)
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json(&dir.join(BEST), self)
    }

    /// The run context it carries, if it is from a version that wrote one.
    pub fn context(&self) -> Option<StoredContext> {
        self.scenario.map(|scenario| StoredContext {
            scenario,
            physics: self.physics.unwrap_or_else(PhysicsSettings::rapier),
        })
    }
}

/// The run context a `best.json` carries (files from before it did have
/// none: commands then fall back to the defaults, and say so).
#[derive(Clone, Debug, Deserialize)]
pub struct StoredContext {
    pub scenario: Scenario,
    /// A best.json from before its physics was written comes from a run
    /// on rapier, the only engine then.
    #[serde(default = "PhysicsSettings::rapier")]
    pub physics: PhysicsSettings,
}

impl StoredContext {
    /// The context in a genome file's text, if it is a `best.json` that has one.
    pub fn of(text: &str) -> Option<StoredContext> {
        serde_json::from_str(text).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A best.json or summary.json written before the physics was stored
    /// came from a rapier run, and is read back as one, not as the default.
    #[test]
    fn files_without_physics_are_from_rapier_runs() {
        let scenario = serde_json::to_value(Scenario::default()).unwrap();
        let old = serde_json::json!({ "scenario": scenario, "fitness": 0.5 }).to_string();
        let context = StoredContext::of(&old).expect("a context");
        assert_eq!(context.physics, PhysicsSettings::rapier());
        assert_ne!(context.physics, PhysicsSettings::default());
        let with = serde_json::json!({
            "scenario": scenario,
            "physics": PhysicsSettings::default(),
        })
        .to_string();
        assert_eq!(
            StoredContext::of(&with).unwrap().physics,
            PhysicsSettings::default()
        );
    }

    #[test]
    fn statuses_read_and_write_as_their_names() {
        for status in [RunStatus::Running, RunStatus::Complete, RunStatus::Stopped] {
            let json = serde_json::to_string(&status).unwrap();
            assert_eq!(json, format!("\"{status}\""));
            assert_eq!(serde_json::from_str::<RunStatus>(&json).unwrap(), status);
        }
        assert!(serde_json::from_str::<RunStatus>("\"done\"").is_err());
    }
}
