//! Experiment grids: groups of conditions (environment × panel cap ×
//! energy cost) × seeds, as in docs/model.md §8. Every cell is a normal run
//! directory (`OUT/<environment>-solar<K>-cost<c>/seed-<s>`), so the store,
//! `resume` and the CSV exports work as for any run. Running a grid again
//! resumes it: finished cells are left alone, a half-finished cell
//! continues from its last committed round, missing cells start. A cell
//! that two groups share (the moving light at cost 0 is in both of the
//! paper's) is run once.
//!
//! The output directory remembers its grid (`experiment.json`): running a
//! changed file into it is refused with the differences listed, so no cell
//! is ever reported complete under a budget, population, episode or rates
//! it was not run with. New cells (more seeds, another condition) are
//! added only when asked (`--add-cells`). Each cell's own stored
//! configuration is checked against the file too, before it is resumed.

use crate::evolve::archive::{DEFAULT_DESCRIPTORS, SearchKind};
use crate::evolve::ga::GaConfig;
use crate::evolve::run::{self, Execution, RunConfig};
use crate::store::files::RunStatus;
use anyhow::{Context, Result, bail};
use pulvinus_common::scenario::Scenario;
use pulvinus_common::text::count;
use pulvinus_common::{Caps, Environment, Variation};
use pulvinus_worker::PhysicsSettings;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Seeds: a count (0..n) or an explicit list.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum Seeds {
    Count(u64),
    List(Vec<u64>),
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    pub name: String,
    pub environments: Vec<Environment>,
    pub max_solar: Vec<u32>,
    #[serde(default = "zero_cost")]
    pub energy_cost: Vec<f64>,
    /// The searches each condition is run with: "ga" (the default),
    /// "map-elites", or both.
    #[serde(default = "ga_only")]
    pub strategies: Vec<SearchKind>,
    /// Whether the genomes may grow the lab's flowers: `[false, true]`
    /// runs each condition with the file's layout and with a flower state
    /// added to it. Left out: as the file's layout has it.
    #[serde(default)]
    pub flowers: Option<Vec<bool>>,
}

fn ga_only() -> Vec<SearchKind> {
    vec![SearchKind::Ga]
}

fn paper_layout() -> String {
    "paper".to_string()
}

fn default_descriptors() -> String {
    DEFAULT_DESCRIPTORS.to_string()
}

fn zero_cost() -> Vec<f64> {
    vec![0.0]
}

/// An experiment file (TOML).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Evaluations per run.
    pub evaluations: u64,
    #[serde(default = "paper_population")]
    pub population: usize,
    /// Episode length T, s.
    #[serde(default = "paper_episode")]
    pub episode: f64,
    /// The variation rates (docs/model.md §5).
    #[serde(default = "paper_morphology_rate")]
    pub morphology_rate: f64,
    #[serde(default = "paper_control_rate")]
    pub control_rate: f64,
    #[serde(default = "paper_crossover_rate")]
    pub crossover_rate: f64,
    #[serde(default = "paper_nudge")]
    pub nudge: f64,
    pub seeds: Seeds,
    /// MAP-Elites' behaviour cells, as `master run --descriptors`.
    #[serde(default = "default_descriptors")]
    pub descriptors: String,
    /// The genome layout, as `master run --layout`.
    #[serde(default = "paper_layout")]
    pub layout: String,
    #[serde(rename = "group")]
    pub groups: Vec<Group>,
}

fn paper_population() -> usize {
    92
}

fn paper_episode() -> f64 {
    Scenario::default().episode_seconds
}

fn paper_morphology_rate() -> f64 {
    Variation::default().morphology_rate
}

fn paper_control_rate() -> f64 {
    Variation::default().control_rate
}

fn paper_crossover_rate() -> f64 {
    Variation::default().crossover_rate
}

fn paper_nudge() -> f64 {
    Variation::default().nudge
}

/// One condition of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    pub environment: Environment,
    pub max_solar: u32,
    pub energy_cost: f64,
    /// The search (absent in manifests from before there was a choice:
    /// the GA).
    #[serde(default, skip_serializing_if = "SearchKind::is_ga")]
    pub search: SearchKind,
    /// Whether the genome layout has a flower state (absent in manifests
    /// from before it could: no).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub flowers: bool,
}

impl Condition {
    /// The condition a run is made under.
    pub fn of(config: &RunConfig) -> Condition {
        let scenario = &config.scenario;
        Condition {
            environment: scenario.environment,
            max_solar: scenario.caps.solar,
            energy_cost: scenario.energy_cost,
            search: SearchKind::of(&config.ga.strategy),
            flowers: config
                .ga
                .layout
                .contains(&pulvinus_common::ModuleKind::Flower),
        }
    }

    /// Its directory name in a grid (and file stem in a report):
    /// `moving-solar2-cost8`, with `-flowers` where the layout has a
    /// flower state and `-map-elites` for MAP-Elites.
    pub fn label(&self) -> String {
        let search = match self.search {
            SearchKind::Ga => "",
            SearchKind::MapElites => "-map-elites",
        };
        let flowers = if self.flowers { "-flowers" } else { "" };
        format!(
            "{}-solar{}-cost{}{flowers}{search}",
            self.environment, self.max_solar, self.energy_cost
        )
    }

    /// For people: `moving, ≤2 panels, cost 8` (`…, MAP-Elites`).
    pub fn describe(&self) -> String {
        let search = match self.search {
            SearchKind::Ga => String::new(),
            other => format!(", {}", other.describe()),
        };
        let flowers = if self.flowers { ", flowers" } else { "" };
        format!(
            "{}, ≤{}, cost {}{flowers}{search}",
            self.environment,
            pulvinus_common::text::count(self.max_solar as u64, "panel"),
            self.energy_cost
        )
    }

    /// The order reports list conditions in: environment as in
    /// [`Environment::ALL`], then panel cap, then cost, then without
    /// flowers before with, then the GA before MAP-Elites.
    pub fn order(&self) -> (usize, u32, u64, bool, u8) {
        let env = Environment::ALL
            .iter()
            .position(|e| *e == self.environment)
            .unwrap_or(0);
        (
            env,
            self.max_solar,
            (self.energy_cost * 1e6).round() as u64,
            self.flowers,
            self.search as u8,
        )
    }
}

/// How many of a grid's cells run at once over its one worker pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Concurrency {
    /// This many from the start.
    Cells(usize),
    /// As the pool's slots call for: one cell, then as many as the
    /// connected workers' slots take in rounds of a population
    /// ([`Concurrency::cells_for`]), then more while slots stay idle
    /// ([`AutoCells`]): a round's repeats are answered from the cache, so
    /// its tasks are often fewer than a population.
    Auto,
}

impl Concurrency {
    /// The cells `slots` call for, rounds of `population`: one while the
    /// slots fit in one round; past that, enough rounds to cover them and
    /// one more, so that the slots stay busy while a cell is between its
    /// rounds (telling, storing, developing the next).
    pub fn cells_for(slots: usize, population: usize) -> usize {
        let population = population.max(1);
        if slots <= population {
            1
        } else {
            slots.div_ceil(population) + 1
        }
    }

    /// The most cells automatic concurrency runs at once on `slots`:
    /// twice the rounds that cover them, and one more. Past that, idle
    /// slots come from something more cells do not mend (a master that
    /// cannot keep up), and each cell costs its population's memory.
    pub fn most_cells(slots: usize, population: usize) -> usize {
        2 * slots.div_ceil(population.max(1)) + 1
    }

    /// `cells` at once, or a few more (never past `most`) when that
    /// leaves the grid's `unfinished` cells one wave fewer: cells of one
    /// length begun together end together, so 48 cells 11 at once end
    /// with 4 alone on the pool, where 12 at once make 4 full waves.
    pub fn balanced(cells: usize, unfinished: usize, most: usize) -> usize {
        let waves = unfinished / cells.max(1);
        if waves == 0 {
            return cells;
        }
        let even = unfinished.div_ceil(waves);
        if even > cells && even <= most {
            even
        } else {
            cells
        }
    }
}

/// Automatic concurrency's choice, made from looks at the pool while the
/// grid runs: at least [`Concurrency::cells_for`] the connected slots;
/// and when the slots left idle, on average over a window of looks, are
/// more than [`AutoCells::IDLE_SHARE`] of them, enough cells more to fill
/// them a population each (at least one), up to
/// [`Concurrency::most_cells`].
#[derive(Debug, Default)]
pub struct AutoCells {
    /// Idle slots at each look since the last decision.
    idle: Vec<usize>,
}

impl AutoCells {
    /// How often the pool is looked at: often, and not a round number of
    /// milliseconds, so that the looks do not fall in step with rounds of
    /// tasks of a steady length (looks every 100 ms at a pool of 100 ms
    /// tasks saw it full between their bursts, and added no cells).
    pub const LOOK_EVERY: std::time::Duration = std::time::Duration::from_millis(7);
    /// Looks a decision to add cells is made over (about half a second).
    pub const WINDOW: usize = 70;
    /// The share of slots idle on average that calls for more cells.
    pub const IDLE_SHARE: f64 = 0.05;

    /// Cells to run after a look that found `idle` of `slots` idle with
    /// `running` cells running, rounds of `population`.
    pub fn look(&mut self, running: usize, slots: usize, idle: usize, population: usize) -> usize {
        let floor = Concurrency::cells_for(slots, population);
        if running < floor {
            self.idle.clear();
            return floor;
        }
        self.idle.push(idle.min(slots));
        if self.idle.len() < Self::WINDOW {
            return running;
        }
        let mean = self.idle.iter().sum::<usize>() as f64 / self.idle.len() as f64;
        self.idle.clear();
        let most = Concurrency::most_cells(slots, population);
        if running >= most || mean <= Self::IDLE_SHARE * slots as f64 {
            return running;
        }
        let more = ((mean / population.max(1) as f64).ceil() as usize).max(1);
        (running + more).min(most)
    }
}

impl std::str::FromStr for Concurrency {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "auto" {
            return Ok(Concurrency::Auto);
        }
        match s.parse::<usize>() {
            Ok(k) if k >= 1 => Ok(Concurrency::Cells(k)),
            _ => Err(format!(
                "{s:?}: expected a number of cells (at least 1) or auto"
            )),
        }
    }
}

/// One run of the grid.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cell {
    pub condition: Condition,
    /// The groups this cell belongs to.
    pub groups: Vec<String>,
    pub seed: u64,
    pub dir: PathBuf,
}

/// Largest experiment file: real ones are a few hundred bytes.
const MAX_FILE_BYTES: u64 = 1 << 20;
/// Most runs one grid may hold (the paper's grids have 40 and 160).
pub const MAX_CELLS: u64 = 100_000;

/// A TOML error in one line: where, and what, without the quoted source
/// (a 10 000-deep array would be echoed whole).
fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let at = e.span().map(|span| {
        let before = &text[..span.start.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
        format!("line {line}, column {column}: ")
    });
    format!(
        "{}{}",
        at.unwrap_or_default(),
        pulvinus_common::one_line(e.message(), 200)
    )
}

impl Experiment {
    pub fn load(path: &Path) -> Result<Self> {
        let text = pulvinus_common::read_text_bounded(path, MAX_FILE_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Parses and checks an experiment's TOML text.
    pub fn parse(text: &str) -> Result<Self> {
        let experiment: Experiment = toml::from_str(text)
            .map_err(|e| anyhow::anyhow!("not a valid experiment: {}", toml_error(text, &e)))?;
        experiment.check()?;
        Ok(experiment)
    }

    fn check(&self) -> Result<()> {
        if self.groups.is_empty() {
            bail!("no [[group]] of conditions");
        }
        if self.evaluations == 0 || self.population == 0 {
            bail!("evaluations and population must be at least 1");
        }
        for g in &self.groups {
            if g.environments.is_empty()
                || g.max_solar.is_empty()
                || g.energy_cost.is_empty()
                || g.strategies.is_empty()
            {
                bail!(
                    "group {:?} has an empty list of environments, max_solar, energy_cost or strategies",
                    g.name
                );
            }
            let file_has_flowers = self.file_layout_has_flowers();
            match &g.flowers {
                Some(f) if f.is_empty() => bail!("group {:?} has an empty list of flowers", g.name),
                Some(f) if file_has_flowers && f.contains(&false) => bail!(
                    "group {:?} asks for runs without flowers, but the layout {:?} has a flower state",
                    g.name,
                    self.layout
                ),
                _ => {}
            }
            for &k in &g.max_solar {
                Caps::with_max_solar(k)
                    .with_context(|| format!("group {:?}: max_solar {k}", g.name))?;
            }
            if let Some(c) = g
                .energy_cost
                .iter()
                .find(|c| !(c.is_finite() && **c >= 0.0))
            {
                bail!(
                    "group {:?}: energy_cost {c} must be a finite number ≥ 0",
                    g.name
                );
            }
        }
        let seeds = match &self.seeds {
            Seeds::Count(n) => *n,
            Seeds::List(l) => l.len() as u64,
        };
        if seeds == 0 {
            bail!("no seeds");
        }
        // Counted before anything is allocated: `seeds = 1099511627776`
        // must be refused, not tried.
        let conditions = self.groups.iter().fold(0u64, |sum, g| {
            let product = (g.environments.len() as u64)
                .saturating_mul(g.max_solar.len() as u64)
                .saturating_mul(g.energy_cost.len() as u64)
                .saturating_mul(g.strategies.len() as u64)
                .saturating_mul(g.flowers.as_ref().map_or(1, |f| f.len() as u64));
            sum.saturating_add(product)
        });
        let cells = conditions.saturating_mul(seeds);
        if cells > MAX_CELLS {
            bail!(
                "{conditions} conditions × {seeds} seeds is {cells} runs; a grid may hold at most {MAX_CELLS}"
            );
        }
        if self.population > crate::evolve::ga::MAX_POPULATION {
            bail!(
                "population {} is more than {}",
                self.population,
                crate::evolve::ga::MAX_POPULATION
            );
        }
        Scenario {
            episode_seconds: self.episode,
            ..Scenario::default()
        }
        .validate()
        .context("episode")?;
        self.variation().validate()?;
        crate::evolve::archive::parse_axes(&self.descriptors, 5)
            .map_err(|e| anyhow::anyhow!("descriptors: {e}"))?;
        pulvinus_common::genome::parse_layout(&self.layout)
            .map_err(|e| anyhow::anyhow!("layout {:?}: {e}", self.layout))?;
        if self.evaluations < self.population as u64 {
            bail!(
                "evaluations = {} is less than population = {}: each run would end before its initial population is evaluated",
                self.evaluations,
                self.population
            );
        }
        Ok(())
    }

    /// The variation rates of every cell.
    pub fn variation(&self) -> Variation {
        Variation::with_rates(
            self.morphology_rate,
            self.control_rate,
            self.crossover_rate,
            self.nudge,
        )
    }

    pub fn seeds(&self) -> Vec<u64> {
        match &self.seeds {
            Seeds::Count(n) => (0..*n).collect(),
            Seeds::List(l) => l.clone(),
        }
    }

    fn file_layout_has_flowers(&self) -> bool {
        pulvinus_common::genome::parse_layout(&self.layout)
            .is_ok_and(|l| l.contains(&pulvinus_common::ModuleKind::Flower))
    }

    /// The distinct conditions, in file order, with the groups holding each.
    pub fn conditions(&self) -> Vec<(Condition, Vec<String>)> {
        let mut out: Vec<(Condition, Vec<String>)> = Vec::new();
        let file_flowers = [self.file_layout_has_flowers()];
        for g in &self.groups {
            let flowers = g.flowers.as_deref().unwrap_or(&file_flowers);
            for &environment in &g.environments {
                for &max_solar in &g.max_solar {
                    for &energy_cost in &g.energy_cost {
                        for &with_flowers in flowers {
                            for &search in &g.strategies {
                                let c = Condition {
                                    environment,
                                    max_solar,
                                    energy_cost,
                                    search,
                                    flowers: with_flowers,
                                };
                                match out.iter_mut().find(|(o, _)| *o == c) {
                                    Some((_, groups)) => groups.push(g.name.clone()),
                                    None => out.push((c, vec![g.name.clone()])),
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }

    /// A cell's genome layout: the file's, with a flower state added when
    /// the cell has flowers and the file's layout has none.
    fn layout(&self, condition: &Condition) -> Result<Vec<pulvinus_common::ModuleKind>> {
        let mut layout = pulvinus_common::genome::parse_layout(&self.layout)
            .map_err(|e| anyhow::anyhow!("layout {:?}: {e}", self.layout))?;
        if condition.flowers && !layout.contains(&pulvinus_common::ModuleKind::Flower) {
            layout.push(pulvinus_common::ModuleKind::Flower);
        }
        Ok(layout)
    }

    /// Every cell, with its run directory under `out`.
    pub fn cells(&self, out: &Path) -> Vec<Cell> {
        let seeds = self.seeds();
        self.conditions()
            .into_iter()
            .flat_map(|(condition, groups)| {
                let seeds = seeds.clone();
                seeds.into_iter().map(move |seed| Cell {
                    condition,
                    groups: groups.clone(),
                    seed,
                    dir: out.join(condition.label()).join(format!("seed-{seed}")),
                })
            })
            .collect()
    }

    fn config(&self, cell: &Cell, physics: PhysicsSettings) -> Result<RunConfig> {
        Ok(RunConfig {
            scenario: Scenario {
                environment: cell.condition.environment,
                energy_cost: cell.condition.energy_cost,
                caps: Caps::with_max_solar(cell.condition.max_solar)?,
                episode_seconds: self.episode,
                ..Scenario::default()
            },
            ga: GaConfig {
                population: self.population,
                round_size: self.population,
                budget: self.evaluations,
                variation: self.variation(),
                strategy: cell
                    .condition
                    .search
                    .strategy(&self.descriptors, cell.condition.max_solar)?,
                layout: self.layout(&cell.condition)?,
                ..GaConfig::default()
            },
            seed: cell.seed,
            physics,
            cache: true,
            cache_key: run::KeyEncoding::Binary,
        })
    }
}

/// The physics of a grid's cells still to start: those of its cells already
/// started, so that one grid never mixes engines (a grid begun on rapier,
/// the default before the core, goes on on rapier), else the defaults.
fn grid_physics(cells: &[Cell]) -> Result<PhysicsSettings> {
    match cells
        .iter()
        .find(|c| c.dir.join(crate::store::DATABASE).exists())
    {
        Some(started) => Ok(run::stored_config(&started.dir)
            .with_context(|| format!("reading {}", started.dir.display()))?
            .physics),
        None => Ok(PhysicsSettings::default()),
    }
}

/// `experiment.json`: what the grid is, for reports, and what a file run
/// into the same directory later is held against. (The settings' keys are
/// the experiment file's; a manifest written before the episode and rates
/// could be set has the paper's.)
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Manifest {
    name: String,
    description: String,
    evaluations: u64,
    population: usize,
    #[serde(default = "paper_episode")]
    episode: f64,
    #[serde(default = "paper_morphology_rate")]
    morphology_rate: f64,
    #[serde(default = "paper_control_rate")]
    control_rate: f64,
    #[serde(default = "paper_crossover_rate")]
    crossover_rate: f64,
    #[serde(default = "paper_nudge")]
    nudge: f64,
    #[serde(default = "default_descriptors")]
    descriptors: String,
    #[serde(default = "paper_layout")]
    layout: String,
    cells: Vec<Cell>,
}

/// Name of the grid's manifest in its output directory.
pub const MANIFEST: &str = "experiment.json";

/// Largest manifest read back: the largest grid's is a few tens of MB.
const MAX_MANIFEST_BYTES: u64 = 256 << 20;

impl Manifest {
    fn of(experiment: &Experiment, cells: &[Cell]) -> Manifest {
        Manifest {
            name: experiment.name.clone(),
            description: experiment.description.clone(),
            evaluations: experiment.evaluations,
            population: experiment.population,
            episode: experiment.episode,
            morphology_rate: experiment.morphology_rate,
            control_rate: experiment.control_rate,
            crossover_rate: experiment.crossover_rate,
            nudge: experiment.nudge,
            descriptors: experiment.descriptors.clone(),
            layout: experiment.layout.clone(),
            cells: cells.to_vec(),
        }
    }

    /// The settings every cell shares, as the file's keys and values.
    fn settings(&self) -> Vec<(&'static str, String)> {
        vec![
            ("evaluations", self.evaluations.to_string()),
            ("population", self.population.to_string()),
            ("episode", self.episode.to_string()),
            ("morphology_rate", self.morphology_rate.to_string()),
            ("control_rate", self.control_rate.to_string()),
            ("crossover_rate", self.crossover_rate.to_string()),
            ("nudge", self.nudge.to_string()),
            ("descriptors", self.descriptors.clone()),
            ("layout", self.layout.clone()),
        ]
    }

    fn load(path: &Path) -> Result<Manifest> {
        let text = pulvinus_common::read_text_bounded(path, MAX_MANIFEST_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a grid's manifest", path.display()))
    }

    /// What running `new` over a directory made from `self` would change,
    /// one line each; new cells count only when they are not to be added.
    fn differences(&self, new: &Manifest, add_cells: bool) -> Vec<String> {
        let mut out = changed(&self.settings(), &new.settings(), "the directory");
        let key = |c: &Cell| format!("{}/seed-{}", c.condition.label(), c.seed);
        let missing = |from: &[Cell], to: &[Cell]| -> Vec<String> {
            from.iter()
                .filter(|c| {
                    !to.iter()
                        .any(|d| d.condition == c.condition && d.seed == c.seed)
                })
                .map(key)
                .collect()
        };
        let cells = |list: &[String]| {
            let shown: Vec<&str> = list.iter().take(3).map(String::as_str).collect();
            let more = if list.len() > 3 { ", …" } else { "" };
            format!(
                "{} ({}{more})",
                count(list.len() as u64, "cell"),
                shown.join(", ")
            )
        };
        let removed = missing(&self.cells, &new.cells);
        if !removed.is_empty() {
            out.push(format!(
                "{} of the directory {} not in the file",
                cells(&removed),
                if removed.len() == 1 { "is" } else { "are" }
            ));
        }
        let added = missing(&new.cells, &self.cells);
        if !added.is_empty() && !add_cells {
            out.push(format!(
                "{} of the file {} new (--add-cells adds them)",
                cells(&added),
                if added.len() == 1 { "is" } else { "are" }
            ));
        }
        out
    }
}

/// The lines naming each setting whose value differs between `was` (in
/// `place`) and `now` (in the file).
fn changed(was: &[(&str, String)], now: &[(&str, String)], place: &str) -> Vec<String> {
    was.iter()
        .zip(now)
        .filter(|((_, a), (_, b))| a != b)
        .map(|((key, a), (_, b))| format!("{key}: {a} in {place}, {b} in the file"))
        .collect()
}

/// A run's settings under the experiment file's keys.
pub fn run_settings(c: &RunConfig) -> Vec<(&'static str, String)> {
    let (s, v) = (&c.scenario, &c.ga.variation);
    vec![
        ("evaluations", c.ga.budget.to_string()),
        ("population", c.ga.population.to_string()),
        ("seed", c.seed.to_string()),
        ("environment", s.environment.to_string()),
        ("max_solar", s.caps.solar.to_string()),
        ("energy_cost", s.energy_cost.to_string()),
        ("episode", s.episode_seconds.to_string()),
        ("morphology_rate", v.morphology_rate.to_string()),
        ("control_rate", v.control_rate.to_string()),
        ("crossover_rate", v.crossover_rate.to_string()),
        ("nudge", v.nudge.to_string()),
        ("strategy", format!("{:?}", c.ga.strategy)),
        (
            "layout",
            c.ga.layout
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(","),
        ),
    ]
}

/// Why a cell's stored run is not the one the file asks for, if it is not:
/// the settings that differ, one per line.
fn cell_differences(stored: &RunConfig, wanted: &RunConfig) -> Vec<String> {
    let mut out = changed(&run_settings(stored), &run_settings(wanted), "its run");
    if out.is_empty() && (stored.scenario != wanted.scenario || stored.ga != wanted.ga) {
        out.push("its stored scenario or GA settings differ from the file's".into());
    }
    out
}

/// Refuses to run `experiment` into `out` if `out` holds a grid made from
/// another file (its manifest's settings or cells differ; new cells are
/// welcome when `add_cells`), or a cell whose stored run has other
/// settings than the file gives it. Called before any worker starts.
pub fn check_directory(experiment: &Experiment, out: &Path, add_cells: bool) -> Result<()> {
    let cells = experiment.cells(out);
    let path = out.join(MANIFEST);
    if path.exists() {
        let stored = Manifest::load(&path)?;
        let changes = stored.differences(&Manifest::of(experiment, &cells), add_cells);
        if !changes.is_empty() {
            bail!(
                "{} holds the grid of another experiment file:\n  - {}\nrun this file into a new --out, or restore the file's values",
                out.display(),
                changes.join("\n  - ")
            );
        }
    }
    for cell in cells
        .iter()
        .filter(|c| c.dir.join(crate::store::DATABASE).exists())
    {
        let stored = run::stored_config(&cell.dir)
            .with_context(|| format!("reading {}", cell.dir.display()))?;
        let changes = cell_differences(&stored, &experiment.config(cell, stored.physics)?);
        if !changes.is_empty() {
            bail!(
                "{} was run with other settings than the file gives it:\n  - {}\nrun this file into a new --out",
                cell.dir.display(),
                changes.join("\n  - ")
            );
        }
    }
    Ok(())
}

/// Runs (or continues) the grid's cells, or only those at `only` (indices
/// in `--dry-run` order: one SLURM array task per cell, say). Returns how
/// many of the cells run are complete. A directory that holds another
/// grid is refused (new cells are added when `add_cells`), before anything
/// runs. `concurrent` cells run at once over the one backend (a worker
/// pool larger than a population stays busy); each cell's run is the same
/// whatever the concurrency.
pub fn run_grid(
    experiment: &Experiment,
    out: &Path,
    execution: &Execution,
    only: &[usize],
    add_cells: bool,
    concurrent: Concurrency,
) -> Result<usize> {
    let cells = experiment.cells(out);
    if let Some(&bad) = only.iter().find(|&&i| i >= cells.len()) {
        anyhow::bail!(
            "--cell {bad}: the grid has cells 0..={} (see --dry-run)",
            cells.len().saturating_sub(1)
        );
    }
    if let Concurrency::Cells(k) = concurrent {
        anyhow::ensure!(k >= 1, "--concurrent-cells must be at least 1");
    }
    check_directory(experiment, out, add_cells)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::store::files::write_json(&out.join(MANIFEST), &Manifest::of(experiment, &cells))?;
    let physics = grid_physics(&cells)?;
    let chosen: Vec<(usize, &Cell)> = cells
        .iter()
        .enumerate()
        .filter(|(i, _)| only.is_empty() || only.contains(i))
        .collect();
    let total = chosen.len() as u64 * experiment.evaluations;
    let bar = execution
        .progress_bar
        .then(|| crate::evolve::progress::Meter::new(total, "evaluations of the grid"));
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    // Each of the cell threads takes the next cell in order until none is
    // left; a cell's run is the same whatever runs beside it. Fixed: that
    // many threads from the start. Automatic: one, then more while the
    // pool's slots outnumber what the running cells fill.
    let several = !matches!(concurrent, Concurrency::Cells(1));
    std::thread::scope(|scope| {
        let work = || {
            loop {
                if execution.stop.load(Ordering::SeqCst) {
                    break;
                }
                let Some(&(i, cell)) = chosen.get(next.fetch_add(1, Ordering::SeqCst)) else {
                    break;
                };
                let inner = Execution {
                    progress_bar: false,
                    progress: bar.clone(),
                    // Cells at once on one pool: tasks numbered apart.
                    task_base: if several {
                        (i as u64 + 1) << crate::cluster::scheduler::RUN_TASK_SHIFT
                    } else {
                        0
                    },
                    ..execution.clone()
                };
                match run_cell(experiment, &cells, i, cell, physics, &inner, bar.as_ref()) {
                    Ok(true) => {
                        finished.fetch_add(1, Ordering::SeqCst);
                    }
                    Ok(false) => {}
                    Err(e) => {
                        // The others stop after their round (resumable).
                        execution.stop.store(true, Ordering::SeqCst);
                        failure
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .get_or_insert(e);
                        break;
                    }
                }
            }
        };
        let mut running = match concurrent {
            Concurrency::Cells(k) => k.min(chosen.len()).max(1),
            Concurrency::Auto => 1,
        };
        for _ in 0..running {
            scope.spawn(work);
        }
        if concurrent == Concurrency::Auto {
            let mut auto = AutoCells::default();
            while !execution.stop.load(Ordering::SeqCst)
                && next.load(Ordering::SeqCst) < chosen.len()
            {
                std::thread::sleep(AutoCells::LOOK_EVERY);
                let slots = execution.backend.slots();
                let looked = auto.look(
                    running,
                    slots,
                    execution.backend.idle_slots(),
                    experiment.population,
                );
                let unfinished = chosen.len() - next.load(Ordering::SeqCst).min(chosen.len());
                let wanted = Concurrency::balanced(
                    looked,
                    unfinished + running,
                    Concurrency::most_cells(slots, experiment.population),
                )
                .min(chosen.len());
                while running < wanted {
                    scope.spawn(work);
                    running += 1;
                    tracing::info!(
                        cells = running,
                        slots = execution.backend.slots(),
                        "running more cells at once"
                    );
                }
            }
        }
    });
    if let Some(bar) = &bar {
        bar.end(execution.stop.load(Ordering::SeqCst));
    }
    if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(finished.into_inner())
}

/// Runs (or resumes) cell `i` of the grid; whether it is complete.
fn run_cell(
    experiment: &Experiment,
    cells: &[Cell],
    i: usize,
    cell: &Cell,
    physics: PhysicsSettings,
    execution: &Execution,
    bar: Option<&crate::evolve::progress::Meter>,
) -> Result<bool> {
    let label = format!(
        "cell {}/{} {} seed {}",
        i + 1,
        cells.len(),
        cell.condition.label(),
        cell.seed
    );
    if let Some(bar) = bar {
        bar.set_message(label.clone());
    }
    let summary = if cell.dir.join(crate::store::DATABASE).exists() {
        run::resume(&cell.dir, execution).with_context(|| format!("resuming {label}"))?
    } else {
        run::start(&cell.dir, experiment.config(cell, physics)?, execution)
            .with_context(|| format!("starting {label}"))?
    };
    tracing::info!(
        "{label}: {} ({} evaluations, best fitness {:.4})",
        summary.status,
        summary.evaluations,
        summary.best_fitness
    );
    Ok(summary.status == RunStatus::Complete)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Automatic concurrency: the slots' rounds at once; then more cells
    /// only after a window of looks that found slots idle on average, as
    /// many as fill them, never past the most; a busy pool adds none.
    #[test]
    fn automatic_concurrency_adds_cells_while_slots_stay_idle() {
        let (slots, population) = (512, 92);
        let mut auto = AutoCells::default();
        assert_eq!(
            auto.look(1, slots, 400, population),
            7,
            "the rounds at once"
        );
        for _ in 1..AutoCells::WINDOW {
            assert_eq!(auto.look(7, slots, 112, population), 7, "within a window");
        }
        assert_eq!(
            auto.look(7, slots, 112, population),
            9,
            "112 idle: two more"
        );
        // A busy pool: idle only now and then, under 5 % on average.
        for i in 0..3 * AutoCells::WINDOW {
            let idle = if i % AutoCells::WINDOW == 0 { 100 } else { 0 };
            assert_eq!(auto.look(9, slots, idle, population), 9);
        }
        // A master that cannot keep up leaves slots idle however many
        // cells run: they stop at the most.
        let mut cells = 9;
        for _ in 0..20 * AutoCells::WINDOW {
            cells = auto.look(cells, slots, slots, population);
        }
        assert_eq!(cells, Concurrency::most_cells(slots, population));
        assert_eq!(cells, 13);
        // A pool of one population's slots: one cell, then a second when
        // the cache leaves a third of them idle.
        let mut auto = AutoCells::default();
        assert_eq!(auto.look(0, 92, 92, population), 1);
        let mut cells = 1;
        for _ in 0..AutoCells::WINDOW {
            cells = auto.look(cells, 92, 30, population);
        }
        assert_eq!(cells, 2);
    }

    /// A few cells more when that saves the grid a last, thin wave; never
    /// past the most, and none when the waves are even already.
    #[test]
    fn concurrency_is_balanced_over_the_grid() {
        assert_eq!(Concurrency::balanced(11, 48, 13), 12);
        assert_eq!(Concurrency::balanced(12, 48, 13), 12);
        assert_eq!(Concurrency::balanced(7, 48, 13), 8);
        assert_eq!(Concurrency::balanced(10, 48, 11), 10, "12 is past the most");
        assert_eq!(
            Concurrency::balanced(7, 5, 13),
            7,
            "fewer cells left than run"
        );
        assert_eq!(Concurrency::balanced(1, 1, 3), 1);
    }

    /// A grid begun on rapier starts its remaining cells on rapier; a new
    /// grid takes the defaults.
    #[test]
    fn a_grid_keeps_the_engine_its_cells_began_on() {
        let dir = tempfile::tempdir().unwrap();
        let e = shipped("quick.toml");
        let cells = e.cells(dir.path());
        assert_eq!(grid_physics(&cells).unwrap(), PhysicsSettings::default());
        let begun = &cells[cells.len() / 2];
        std::fs::create_dir_all(&begun.dir).unwrap();
        let old = e.config(begun, PhysicsSettings::rapier()).unwrap();
        crate::store::RunStore::create(&begun.dir, &serde_json::to_string(&old).unwrap()).unwrap();
        assert_eq!(grid_physics(&cells).unwrap(), PhysicsSettings::rapier());
    }

    fn shipped(name: &str) -> Experiment {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../deploy/experiments")
            .join(name);
        Experiment::load(&path).unwrap()
    }

    /// The files for docs/findings.md are the grids their comments say.
    #[test]
    fn the_findings_grids_have_their_stated_shapes() {
        let dir = Path::new("/nonexistent");
        let findings = shipped("findings.toml");
        assert_eq!(findings.conditions().len(), 6);
        assert_eq!(findings.cells(dir).len(), 72);
        assert_eq!(findings.evaluations, 46_000);
        let sweep = shipped("cost-sweep.toml");
        assert_eq!(sweep.conditions().len(), 20);
        assert_eq!(sweep.cells(dir).len(), 60);
        assert_eq!(sweep.evaluations, 9_200);
        let environments = shipped("environments.toml");
        assert_eq!(environments.conditions().len(), 3);
        assert_eq!(environments.cells(dir).len(), 9);
        // Its curves are drawn beside findings.toml's moving light, read
        // up to its budget, at the same population.
        assert!(environments.evaluations <= findings.evaluations);
        assert_eq!(environments.population, findings.population);
        let scale = shipped("paper-scale.toml");
        assert_eq!(scale.conditions().len(), 2);
        assert_eq!(scale.cells(dir).len(), 24);
    }

    /// beyond.toml: each condition under the GA and under MAP-Elites, the
    /// latter labelled apart and given the file's grid at its cell's cap;
    /// an unknown search or bad descriptors are named.
    #[test]
    fn the_beyond_grid_runs_both_searches() {
        let beyond = shipped("beyond.toml");
        let cells = beyond.cells(Path::new("runs"));
        assert_eq!(beyond.conditions().len(), 6);
        assert_eq!(cells.len(), 36);
        let elites: Vec<&Cell> = cells
            .iter()
            .filter(|c| c.condition.search == SearchKind::MapElites)
            .collect();
        assert_eq!(elites.len(), 12);
        assert!(
            elites[0]
                .dir
                .ends_with("moving-solar5-cost0-map-elites/seed-0")
        );
        let config = beyond
            .config(elites[0], PhysicsSettings::default())
            .unwrap();
        assert_eq!(
            config.ga.strategy,
            crate::evolve::archive::Strategy::MapElites {
                axes: crate::evolve::archive::default_axes(5)
            }
        );
        let ga = cells.iter().find(|c| c.condition.search.is_ga()).unwrap();
        assert!(ga.dir.ends_with("moving-solar5-cost0/seed-0"));
        let config = beyond.config(ga, PhysicsSettings::default()).unwrap();
        assert_eq!(
            config.ga.layout,
            pulvinus_common::genome::DEFAULT_LAYOUT.to_vec()
        );
        // The flowers group: the GA with a flower state added, labelled
        // apart; its runs without flowers are the search group's.
        let flowered: Vec<&Cell> = cells.iter().filter(|c| c.condition.flowers).collect();
        assert_eq!(flowered.len(), 12);
        assert!(
            flowered[0]
                .dir
                .ends_with("moving-solar5-cost0-flowers/seed-0")
        );
        assert_eq!(flowered[0].groups, vec!["flowers".to_string()]);
        let config = beyond
            .config(flowered[0], PhysicsSettings::default())
            .unwrap();
        assert_eq!(
            config.ga.layout.last(),
            Some(&pulvinus_common::ModuleKind::Flower)
        );
        assert_eq!(
            config.ga.layout.len(),
            pulvinus_common::genome::DEFAULT_LAYOUT.len() + 1
        );
        assert_eq!(Condition::of(&config), flowered[0].condition);
        assert_eq!(
            cells.iter().find(|c| c.dir == ga.dir).unwrap().groups,
            vec!["search".to_string(), "flowers".to_string()]
        );
        let bad = |text: &str| Experiment::parse(text).map_err(|e| format!("{e:#}"));
        let group = "[[group]]\nname='g'\nenvironments=['moving']\nmax_solar=[5]\n";
        let e = bad(&format!(
            "name='x'\nevaluations=100\nseeds=1\n{group}strategies=['novelty']\n"
        ))
        .unwrap_err();
        assert!(e.contains("unknown variant `novelty`"), "{e}");
        let e = bad(&format!(
            "name='x'\nevaluations=100\nseeds=1\ndescriptors='colour'\n{group}"
        ))
        .unwrap_err();
        assert!(e.contains("descriptors: unknown descriptor"), "{e}");
        let e = bad(&format!(
            "name='x'\nevaluations=100\nseeds=1\nlayout='flowers'\n{group}flowers=[false]\n"
        ))
        .unwrap_err();
        assert!(e.contains("asks for runs without flowers"), "{e}");
        let e = bad(&format!(
            "name='x'\nevaluations=100\nseeds=1\n{group}flowers=[]\n"
        ))
        .unwrap_err();
        assert!(e.contains("empty list of flowers"), "{e}");
    }

    #[test]
    fn the_paper_grid_has_the_papers_shape() {
        let e = shipped("paper.toml");
        // 4 environments × 3 caps, and moving × 5 costs × 3 caps, sharing moving × cost 0.
        assert_eq!(e.conditions().len(), 4 * 3 + 5 * 3 - 3);
        assert_eq!(e.cells(Path::new("x")).len(), 24 * 12);
        assert_eq!(e.evaluations, 46_000);
        assert_eq!(e.population, 92);
        let shared = e
            .conditions()
            .into_iter()
            .filter(|(_, g)| g.len() == 2)
            .count();
        assert_eq!(shared, 3);
    }

    #[test]
    fn the_quick_grid_keeps_the_shape() {
        let (q, p) = (shipped("quick.toml"), shipped("paper.toml"));
        let conditions = |e: &Experiment| {
            e.conditions()
                .into_iter()
                .map(|(c, _)| c)
                .collect::<Vec<_>>()
        };
        assert_eq!(conditions(&q), conditions(&p));
        assert!(q.evaluations < p.evaluations && q.seeds().len() < p.seeds().len());
    }

    #[test]
    fn bad_experiments_are_named() {
        let bad = |text: &str| Experiment::parse(text).map_err(|e| format!("{e:#}"));
        let e = bad("name='x'\nevaluations=10\nseeds=1\n[[group]]\nname='g'\nenvironments=['moving']\nmax_solar=[9]\n").unwrap_err();
        assert!(e.contains("max_solar 9"), "{e}");
        let e = bad("name='x'\nevaluations=10\nseeds=1\n[[group]]\nname='g'\nenvironments=['sunny']\nmax_solar=[1]\n").unwrap_err();
        assert!(e.contains("sunny"), "{e}");
        let e = bad("name='x'\nevaluations=10\nseeds=1\n").unwrap_err();
        assert!(e.contains("group"), "{e}");
        let e = bad("name='x'\nevaluations=10\nseeds=1\n[[group]]\nname='g'\nenvironments=['moving']\nmax_solar=[1]\n").unwrap_err();
        assert!(
            e.contains("evaluations = 10 is less than population = 92"),
            "{e}"
        );
    }

    /// Found by review: a huge seed count aborted with an 8 TB allocation,
    /// and a deeply nested array was echoed whole in the error.
    #[test]
    fn hostile_experiments_are_refused_in_one_line() {
        let bad = |text: &str| Experiment::parse(text).map_err(|e| format!("{e:#}"));
        let grid = "[[group]]\nname='g'\nenvironments=['moving','stationary']\nmax_solar=[1,2]\n";
        let e = bad(&format!(
            "name='x'\nevaluations=10\nseeds=1099511627776\n{grid}"
        ))
        .unwrap_err();
        assert!(e.contains("4 conditions × 1099511627776 seeds"), "{e}");
        let e = bad(&format!(
            "name='x'\nevaluations=10\nseeds=1\npopulation=10000000000\n{grid}"
        ))
        .unwrap_err();
        assert!(e.contains("population"), "{e}");
        let deep = format!("name = {}{}", "[".repeat(10_000), "]".repeat(10_000));
        let e = bad(&deep).unwrap_err();
        assert!(e.len() < 400 && !e.contains('\n'), "{} bytes: {e}", e.len());
        assert!(e.contains("line 1"), "{e}");
    }
}
