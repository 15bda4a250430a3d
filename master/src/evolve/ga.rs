//! The steady-state GA of docs/model.md §5, as ask/tell.
//!
//! [`Ga::ask`] hands out a whole batch: first the random initial
//! population, then rounds of offspring, each from a uniformly random
//! parent, crossed with a second random parent and mutated. Everything
//! random about a round (parents, offspring genomes, and the population
//! member each offspring will be compared with) is drawn when the round is
//! asked, before anything is evaluated. [`Ga::tell`] folds the results in
//! offspring order, never arrival order: an offspring replaces its drawn
//! member when its fitness is at least as high. So a run is a pure function
//! of (scenario, seed, budget), however and wherever its evaluations ran.
//!
//! With [`Strategy::MapElites`] the same interface runs MAP-Elites
//! ([`super::archive`]): the population is the archive's elites, one per
//! behaviour cell, kept in cell order ([`GaState::cells`]). The initial
//! batch is `population` random genomes (again while the archive is
//! empty), each round's offspring come from two elites drawn uniformly,
//! and [`Ga::tell_traits`] places each result, in candidate order, in the
//! cell its descriptors give, where it replaces an elite of no higher
//! fitness. So MAP-Elites runs, resumes and is stored exactly as the GA.
//!
//! With a fixed body ([`GaConfig::body`]) the search is over control
//! alone: the initial population is the body's genome and copies of it
//! whose servo networks are drawn afresh, and offspring are varied with
//! the morphology rate at 0, so every candidate keeps the body's states and
//! rules (crossover, which copies whole states, then only exchanges
//! networks) and develops into the same robot.
//!
//! Offspring are drawn one after another from one generator, so a last
//! round cut short by the budget is the start of the whole round: the
//! checkpoint keeps the population the round was drawn from
//! ([`CutRound`]), and a larger budget given later finishes that round
//! before starting the next, giving the run that had the larger budget
//! from the start, bit for bit.

use super::archive::{self, Strategy, Traits};
use pulvinus_common::{Genome, ModuleKind, SeededRng, Variation};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The GA's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaConfig {
    pub population: usize,
    /// Offspring per round.
    pub round_size: usize,
    /// Evaluations in the whole run, the initial population included.
    pub budget: u64,
    pub variation: Variation,
    pub layout: Vec<ModuleKind>,
    /// A fixed body: evolve only the servo networks of this genome (its
    /// layout is then the genome's own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body: Option<Genome>,
    /// The search: the paper's GA (the default), or MAP-Elites.
    #[serde(default, skip_serializing_if = "is_ga")]
    pub strategy: Strategy,
}

fn is_ga(strategy: &Strategy) -> bool {
    *strategy == Strategy::Ga
}

impl Default for GaConfig {
    /// The paper's: 92 individuals, rounds of 92, 46 000 evaluations.
    fn default() -> Self {
        GaConfig {
            population: 92,
            round_size: 92,
            budget: 46_000,
            variation: Variation::default(),
            layout: pulvinus_common::genome::DEFAULT_LAYOUT.to_vec(),
            body: None,
            strategy: Strategy::Ga,
        }
    }
}

/// Where a candidate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// A member of the random initial population, at this index.
    Initial { index: usize },
    /// An offspring of `parent` (crossed with `second`) that will be
    /// compared with population member `rival`.
    Offspring {
        parent: usize,
        second: usize,
        rival: usize,
    },
    /// MAP-Elites' offspring of the archive's elites `parent` and `second`
    /// (their places in cell order when the round was drawn).
    Elites { parent: usize, second: usize },
}

/// One genome to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Evaluation number, 0-based, in ask order.
    pub id: u64,
    pub round: u64,
    pub origin: Origin,
    pub genome: Genome,
}

/// A population member.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Member {
    pub genome: Genome,
    pub fitness: f64,
    /// The evaluation that scored it.
    pub evaluation: u64,
}

/// Everything needed to continue a run exactly: the checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaState {
    pub rng: SeededRng,
    pub population: Vec<Member>,
    /// Evaluations asked and told so far.
    pub evaluations: u64,
    /// Rounds completed (the initial population is round 0; a round cut
    /// short by the budget counts).
    pub rounds: u64,
    /// The last round, when the budget cut it short.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<CutRound>,
    /// MAP-Elites: the cell of each population member (the archive's
    /// elites), ascending. Empty for the GA.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cells: Vec<u32>,
}

/// A round the budget cut short: how many of its offspring were drawn, and
/// the population it drew them from, to finish it with if the budget grows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CutRound {
    pub drawn: usize,
    pub parents: Vec<Member>,
}

/// What folding a round did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Folded {
    /// Per candidate, whether it entered the population.
    pub accepted: Vec<bool>,
}

#[derive(Debug, thiserror::Error)]
pub enum GaError {
    #[error("told {told} results for a batch of {asked}")]
    WrongCount { asked: usize, told: usize },
    #[error("result for evaluation {got} where {expected} was asked")]
    WrongOrder { expected: u64, got: u64 },
    #[error("fitness of evaluation {0} is not a finite number")]
    NotFinite(u64),
    #[error("population must be at least 1 and rounds at least 1 offspring")]
    Empty,
    #[error(transparent)]
    Variation(#[from] pulvinus_common::variation::VariationError),
    #[error("MAP-Elites' descriptors: {0}")]
    Archive(#[from] archive::ArchiveError),
    #[error("the fixed body's genome: {0}")]
    Body(#[from] pulvinus_common::genome::GenomeError),
    #[error("the fixed body's genome has no servo state, so there is no controller to evolve")]
    BodyWithoutServos,
    #[error(
        "a budget of {budget} evaluations is less than the population of {population}: the run would end before the initial population is evaluated; ask for at least {population} evaluations"
    )]
    BudgetBelowPopulation { budget: u64, population: usize },
    #[error(
        "population {population} and round size {round_size}: each may be at most {MAX_POPULATION}"
    )]
    TooLarge {
        population: usize,
        round_size: usize,
    },
}

/// Largest population or round: far beyond any study (the paper's is 92),
/// small enough that a typo cannot ask for terabytes.
pub const MAX_POPULATION: usize = 100_000;

impl GaConfig {
    /// The checks a run's GA configuration must pass, made before anything
    /// starts (workers, files): a population and rounds of at least one,
    /// at most [`MAX_POPULATION`], and a budget that covers the initial
    /// population (a smaller one would end the run before any evolution).
    pub fn validate(&self) -> Result<(), GaError> {
        if self.population == 0 || self.round_size == 0 {
            return Err(GaError::Empty);
        }
        if self.population > MAX_POPULATION || self.round_size > MAX_POPULATION {
            return Err(GaError::TooLarge {
                population: self.population,
                round_size: self.round_size,
            });
        }
        if self.budget < self.population as u64 {
            return Err(GaError::BudgetBelowPopulation {
                budget: self.budget,
                population: self.population,
            });
        }
        self.variation.validate()?;
        if let Strategy::MapElites { axes } = &self.strategy {
            archive::validate(axes)?;
        }
        if let Some(body) = &self.body {
            body.validate()?;
            if !body.states.iter().any(|s| s.controller.is_some()) {
                return Err(GaError::BodyWithoutServos);
            }
        }
        Ok(())
    }
}

/// `body` with every servo state's network drawn afresh.
fn with_random_networks<R: rand::Rng + ?Sized>(body: &Genome, rng: &mut R) -> Genome {
    let mut genome = body.clone();
    for state in &mut genome.states {
        if let Some(network) = state.controller.as_mut() {
            *network = pulvinus_common::variation::random_network(rng);
        }
    }
    genome
}

pub struct Ga {
    config: GaConfig,
    state: GaState,
    /// The batch asked and not yet told, shared with the asker (cloning its
    /// genomes each round was a tenth of the master's main thread).
    pending: Option<Arc<Vec<Candidate>>>,
}

impl Ga {
    /// A new run from `seed`.
    pub fn new(config: GaConfig, seed: u64) -> Result<Self, GaError> {
        config.validate()?;
        let state = GaState {
            rng: SeededRng::seed_from_u64(seed),
            population: vec![],
            evaluations: 0,
            rounds: 0,
            cut: None,
            cells: vec![],
        };
        Ok(Ga {
            config,
            state,
            pending: None,
        })
    }

    /// A run continued from a checkpoint (under a larger budget, say: a
    /// round the old one cut short is finished first).
    pub fn resume(config: GaConfig, state: GaState) -> Self {
        Ga {
            config,
            state,
            pending: None,
        }
    }

    pub fn state(&self) -> &GaState {
        &self.state
    }

    pub fn is_done(&self) -> bool {
        self.state.evaluations >= self.config.budget
    }

    /// Whether a checkpoint `state` of a run with `config` ends in a round
    /// cut short that it kept no record of (one written before cut rounds
    /// were kept): such a run, given a larger budget, would start a fresh
    /// round where the run planned with that budget finishes the cut one.
    pub fn cut_unrecorded(config: &GaConfig, state: &GaState) -> bool {
        let offspring = state.evaluations.saturating_sub(config.population as u64);
        state.cut.is_none()
            && state.evaluations > config.population as u64
            && !offspring.is_multiple_of(config.round_size as u64)
    }

    /// The next batch: the initial population, then one round of offspring
    /// (the last one cut to the budget; the rest of a cut round first, when
    /// the budget has grown since). Empty when the budget is spent. Asking
    /// again before telling returns the same batch.
    pub fn ask(&mut self) -> Arc<Vec<Candidate>> {
        if let Some(p) = &self.pending {
            return Arc::clone(p);
        }
        let remaining = self.config.budget.saturating_sub(self.state.evaluations) as usize;
        if remaining == 0 {
            return Arc::default();
        }
        let round = self.state.rounds;
        let first = self.state.evaluations;
        let rng = &mut self.state.rng;
        let body = self.config.body.as_ref();
        // A fixed body's morphology never changes.
        let v = &Variation {
            morphology_rate: if body.is_some() {
                0.0
            } else {
                self.config.variation.morphology_rate
            },
            ..self.config.variation
        };
        let batch: Vec<Candidate> = if self.state.population.is_empty() {
            (0..self.config.population.min(remaining))
                .map(|index| Candidate {
                    id: first + index as u64,
                    round,
                    origin: Origin::Initial { index },
                    genome: match body {
                        // The body's own controller first, as built.
                        Some(body) if index == 0 => body.clone(),
                        Some(body) => with_random_networks(body, rng),
                        None => v.random_genome(&self.config.layout, rng),
                    },
                })
                .collect()
        } else {
            // A cut round's rest is drawn from the population it began with.
            let (parents, drawn, round) = match &self.state.cut {
                Some(cut) => (&cut.parents, cut.drawn, round.saturating_sub(1)),
                None => (&self.state.population, 0, round),
            };
            let n = parents.len();
            let elites = self.config.strategy != Strategy::Ga;
            (0..self.config.round_size.saturating_sub(drawn).min(remaining))
                .map(|k| {
                    let parent = rng.random_range(0..n);
                    let second = rng.random_range(0..n);
                    let genome = v.offspring(&parents[parent].genome, &parents[second].genome, rng);
                    let origin = if elites {
                        Origin::Elites { parent, second }
                    } else {
                        Origin::Offspring {
                            parent,
                            second,
                            rival: rng.random_range(0..n),
                        }
                    };
                    Candidate {
                        id: first + k as u64,
                        round,
                        origin,
                        genome,
                    }
                })
                .collect()
        };
        let batch = Arc::new(batch);
        self.pending = Some(Arc::clone(&batch));
        batch
    }

    /// Folds the fitness of every candidate of the asked batch, in order
    /// (for MAP-Elites, without descriptors nothing enters the archive:
    /// [`Ga::tell_traits`]).
    pub fn tell(&mut self, results: &[(u64, f64)]) -> Result<Folded, GaError> {
        let with: Vec<(u64, f64, Option<Traits>)> =
            results.iter().map(|&(id, f)| (id, f, None)).collect();
        self.tell_traits(&with)
    }

    /// Folds every candidate of the asked batch, in order: its fitness,
    /// and (for MAP-Elites) its descriptors' traits, None for an
    /// evaluation with no behaviour to place.
    pub fn tell_traits(
        &mut self,
        results: &[(u64, f64, Option<Traits>)],
    ) -> Result<Folded, GaError> {
        let batch = self.pending.as_ref().map_or(&[][..], |p| &p[..]);
        if results.len() != batch.len() {
            return Err(GaError::WrongCount {
                asked: batch.len(),
                told: results.len(),
            });
        }
        for (c, &(id, fitness, _)) in batch.iter().zip(results) {
            if c.id != id {
                return Err(GaError::WrongOrder {
                    expected: c.id,
                    got: id,
                });
            }
            if !fitness.is_finite() {
                return Err(GaError::NotFinite(id));
            }
        }
        let batch = self.pending.take().unwrap_or_default();
        let offspring =
            matches!(batch.first(), Some(c) if !matches!(c.origin, Origin::Initial { .. }));
        // What the round's offspring were drawn from, kept if the budget
        // cuts this round short.
        let (cut, counts_as_round) = match self.state.cut.take() {
            Some(mut cut) => {
                cut.drawn += batch.len();
                ((cut.drawn < self.config.round_size).then_some(cut), false)
            }
            None if offspring && batch.len() < self.config.round_size => (
                Some(CutRound {
                    drawn: batch.len(),
                    parents: self.state.population.clone(),
                }),
                true,
            ),
            None => (None, true),
        };
        let mut accepted = Vec::with_capacity(batch.len());
        for (c, &(_, fitness, traits)) in batch.iter().zip(results) {
            // Only a member that enters the population takes a copy of its genome.
            let member = || Member {
                genome: c.genome.clone(),
                fitness,
                evaluation: c.id,
            };
            if let Strategy::MapElites { axes } = &self.config.strategy {
                let cell = traits.map(|t| archive::cell(axes, &t));
                accepted.push(cell.is_some_and(|cell| self.place(cell, fitness, member)));
                self.state.evaluations += 1;
                continue;
            }
            match c.origin {
                Origin::Initial { .. } => {
                    self.state.population.push(member());
                    accepted.push(true);
                }
                Origin::Offspring { rival, .. } => {
                    let wins = fitness >= self.state.population[rival].fitness;
                    if wins {
                        self.state.population[rival] = member();
                    }
                    accepted.push(wins);
                }
                Origin::Elites { .. } => unreachable!("MAP-Elites' offspring are placed above"),
            }
            self.state.evaluations += 1;
        }
        if counts_as_round {
            self.state.rounds += 1;
        }
        self.state.cut = cut;
        Ok(Folded { accepted })
    }

    /// MAP-Elites: puts the member of `fitness` in `cell` if the cell is
    /// empty or its elite's fitness is no higher; whether it went in.
    fn place(&mut self, cell: u32, fitness: f64, member: impl FnOnce() -> Member) -> bool {
        let state = &mut self.state;
        match state.cells.binary_search(&cell) {
            Ok(i) if fitness >= state.population[i].fitness => {
                state.population[i] = member();
                true
            }
            Ok(_) => false,
            Err(i) => {
                state.cells.insert(i, cell);
                state.population.insert(i, member());
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fitness that rewards more rules: cheap, deterministic, non-trivial.
    fn toy_fitness(g: &Genome) -> f64 {
        g.states.iter().map(|s| s.rules.len()).sum::<usize>() as f64
    }

    /// Runs `ga` to its budget on the toy fitness, adding what it told to `all`.
    fn finish(ga: &mut Ga, all: &mut Vec<(u64, f64)>) {
        while !ga.is_done() {
            let batch = ga.ask();
            let results: Vec<(u64, f64)> = batch
                .iter()
                .map(|c| (c.id, toy_fitness(&c.genome)))
                .collect();
            ga.tell(&results).unwrap();
            all.extend(results);
        }
    }

    fn run(seed: u64, config: GaConfig) -> (Vec<(u64, f64)>, GaState) {
        let mut ga = Ga::new(config, seed).unwrap();
        let mut all = vec![];
        finish(&mut ga, &mut all);
        (all, ga.state().clone())
    }

    fn small() -> GaConfig {
        GaConfig {
            population: 10,
            round_size: 7,
            budget: 200,
            ..GaConfig::default()
        }
    }

    #[test]
    fn budget_is_spent_exactly() {
        let (all, state) = run(1, small());
        assert_eq!(all.len(), 200);
        assert_eq!(state.evaluations, 200);
        // 10 initial, then 27 rounds of 7 (189) and a last round of 1.
        assert_eq!(state.rounds, 1 + 27 + 1);
        assert_eq!(
            all.iter().map(|r| r.0).collect::<Vec<_>>(),
            (0..200).collect::<Vec<_>>()
        );
    }

    /// With a fixed body, every candidate of a whole run (initial and
    /// offspring, through crossover and mutation) keeps the body's states
    /// and rules, so it develops into the body itself; the first is the
    /// body as given, and the networks do vary. A body without servos is
    /// refused.
    #[test]
    fn a_fixed_body_stays_fixed_while_its_networks_evolve() {
        use pulvinus_common::catalogue::Caps;
        use pulvinus_common::{Environment, develop};
        let caps = Caps::inventory();
        let mut rng = SeededRng::seed_from_u64(21);
        let v = Variation::default();
        let (body, plan) = (0..)
            .map(|_| v.random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng))
            .map(|g| {
                let plan = develop(&g, Environment::Moving, &caps).unwrap();
                (g, plan)
            })
            .find(|(_, plan)| plan.joints.len() >= 2)
            .unwrap();
        let config = GaConfig {
            body: Some(body.clone()),
            layout: body.layout(),
            ..small()
        };
        let mut ga = Ga::new(config, 4).unwrap();
        let mut networks = std::collections::HashSet::new();
        let mut candidates = 0;
        while !ga.is_done() {
            let batch = ga.ask();
            if candidates == 0 {
                assert_eq!(batch[0].genome, body, "the body's own controller first");
            }
            let mut results = vec![];
            for c in batch.iter() {
                for (mine, given) in c.genome.states.iter().zip(&body.states) {
                    assert_eq!((mine.module, &mine.rules), (given.module, &given.rules));
                }
                let grown = develop(&c.genome, Environment::Moving, &caps).unwrap();
                assert_eq!(grown.shapes, plan.shapes, "candidate {}", c.id);
                assert_eq!(grown.segments, plan.segments, "candidate {}", c.id);
                let nets: Vec<_> = grown.joints.iter().map(|j| &j.controller).collect();
                networks.insert(serde_json::to_string(&nets).unwrap());
                // Any fitness that depends on the networks.
                let fitness = serde_json::to_string(&c.genome).unwrap().len() as f64;
                results.push((c.id, fitness));
                candidates += 1;
            }
            ga.tell(&results).unwrap();
        }
        assert_eq!(candidates, 200);
        assert!(
            networks.len() > 150,
            "{} distinct controllers",
            networks.len()
        );

        let mut servoless = body.clone();
        for state in &mut servoless.states {
            state.controller = None;
            if state.module == ModuleKind::Servo {
                state.module = ModuleKind::Cube;
            }
        }
        let refused = GaConfig {
            body: Some(servoless),
            ..small()
        };
        assert!(matches!(
            refused.validate(),
            Err(GaError::BodyWithoutServos)
        ));
    }

    #[test]
    fn same_seed_same_run() {
        assert_eq!(run(5, small()), run(5, small()));
        assert_ne!(run(5, small()).0, run(6, small()).0);
    }

    #[test]
    fn selection_never_loses_the_best() {
        let (_, state) = run(3, small());
        let best_initial = {
            let mut ga = Ga::new(small(), 3).unwrap();
            ga.ask()
                .iter()
                .map(|c| toy_fitness(&c.genome))
                .fold(f64::MIN, f64::max)
        };
        // Steady state with ≥ replacement: the population's best never drops.
        let best = state
            .population
            .iter()
            .map(|m| m.fitness)
            .fold(f64::MIN, f64::max);
        assert!(best >= best_initial);
    }

    #[test]
    fn resuming_from_a_checkpoint_changes_nothing() {
        let (whole, _) = run(9, small());
        let mut ga = Ga::new(small(), 9).unwrap();
        let mut first = vec![];
        for _ in 0..5 {
            let batch = ga.ask();
            let r: Vec<_> = batch
                .iter()
                .map(|c| (c.id, toy_fitness(&c.genome)))
                .collect();
            ga.tell(&r).unwrap();
            first.extend(r);
        }
        // Serialise the checkpoint as a store would, and continue from it.
        let text = serde_json::to_string(ga.state()).unwrap();
        let mut resumed = Ga::resume(small(), serde_json::from_str(&text).unwrap());
        finish(&mut resumed, &mut first);
        assert_eq!(first, whole);
    }

    /// A run whose budget is raised after it ended (mid-round, at a round's
    /// end, twice over) continues into the run that had the larger budget
    /// from the start: the same evaluations, the same final state.
    #[test]
    fn a_larger_budget_given_later_gives_the_run_that_had_it_from_the_start() {
        let with = |budget| GaConfig { budget, ..small() };
        // 10 initial, then rounds of 7: a budget of 45 ends the 5th round,
        // 50 cuts the 6th after 5 offspring, 59 ends the 7th, 60 cuts the
        // 8th after 1, 12 to 17 cut the first one offspring apart, and 200
        // cuts the 28th after 1.
        for steps in [
            vec![45, 200],
            vec![45, 50, 59, 200],
            vec![59, 60, 200],
            vec![12, 13, 14, 15, 16, 17, 200],
        ] {
            let (whole, whole_state) = run(4, with(200));
            let mut ga = Ga::new(with(steps[0]), 4).unwrap();
            let mut all = vec![];
            for &budget in &steps {
                let text = serde_json::to_string(ga.state()).unwrap();
                ga = Ga::resume(with(budget), serde_json::from_str(&text).unwrap());
                finish(&mut ga, &mut all);
                assert_eq!(ga.state().evaluations, budget);
            }
            assert_eq!(all, whole, "{steps:?}");
            assert_eq!(ga.state(), &whole_state, "{steps:?}");
        }
    }

    /// A checkpoint that ends in a cut round without its record (as one
    /// written before the record was kept) is told apart from one that
    /// ends on a whole round or keeps its record.
    #[test]
    fn a_cut_round_without_its_record_is_recognised() {
        let cut_at = |budget| {
            let mut ga = Ga::new(GaConfig { budget, ..small() }, 2).unwrap();
            finish(&mut ga, &mut vec![]);
            ga.state().clone()
        };
        let (whole, cut) = (cut_at(45), cut_at(50));
        assert!(!Ga::cut_unrecorded(&small(), &whole));
        assert!(!Ga::cut_unrecorded(&small(), &cut));
        let old = GaState { cut: None, ..cut };
        assert!(Ga::cut_unrecorded(&small(), &old));
    }

    /// Toy descriptors for MAP-Elites: panels from the rule count, and a
    /// movement from the genome's length; a genome whose rule count is a
    /// multiple of 7 "fails" (no traits).
    fn toy_traits(g: &Genome) -> Option<Traits> {
        let rules: usize = g.states.iter().map(|s| s.rules.len()).sum();
        let length = serde_json::to_string(g).unwrap().len();
        (!rules.is_multiple_of(7)).then_some(Traits {
            panels: rules % 6,
            servos: 0,
            modules: 1,
            movement: (length % 1000) as f64 / 100.0,
        })
    }

    fn elites() -> GaConfig {
        GaConfig {
            strategy: Strategy::MapElites {
                axes: archive::default_axes(5),
            },
            ..small()
        }
    }

    /// A batch's results on the toy fitness and traits.
    fn toy_told(batch: &[Candidate]) -> Vec<(u64, f64, Option<Traits>)> {
        batch
            .iter()
            .map(|c| {
                let fitness = (serde_json::to_string(&c.genome).unwrap().len() % 97) as f64;
                (c.id, fitness, toy_traits(&c.genome))
            })
            .collect()
    }

    /// Runs `ga` to its budget on the toy fitness and traits.
    fn finish_elites(ga: &mut Ga, all: &mut Vec<(u64, f64, Option<Traits>)>) {
        while !ga.is_done() {
            let results = toy_told(&ga.ask());
            ga.tell_traits(&results).unwrap();
            all.extend(results);
        }
    }

    /// MAP-Elites' archive, checked against every result told over a whole
    /// run: one elite per cell reached, in cell order, each the fittest of
    /// its cell (the latest of equals), and nothing for a result without
    /// traits; offspring name two elites and no rival; the same seed gives
    /// the same run, and a run resumed from its serialised checkpoint
    /// mid-run (and under a larger budget) is the run made in one go.
    #[test]
    fn map_elites_keeps_the_fittest_of_every_cell_and_resumes_exactly() {
        let mut ga = Ga::new(elites(), 6).unwrap();
        let mut all = vec![];
        let mut origins = vec![];
        while !ga.is_done() {
            let batch = ga.ask();
            origins.extend(batch.iter().map(|c| c.origin));
            let results = toy_told(&batch);
            ga.tell_traits(&results).unwrap();
            all.extend(results);
        }
        let axes = archive::default_axes(5);
        let mut expected: std::collections::BTreeMap<u32, (f64, u64)> = Default::default();
        for &(id, fitness, traits) in &all {
            if let Some(t) = traits {
                let cell = archive::cell(&axes, &t);
                let e = expected.entry(cell).or_insert((fitness, id));
                if fitness >= e.0 {
                    *e = (fitness, id);
                }
            }
        }
        let state = ga.state();
        assert!(expected.len() > 10, "{} cells", expected.len());
        assert_eq!(state.cells, expected.keys().copied().collect::<Vec<_>>());
        for (m, (fitness, id)) in state.population.iter().zip(expected.values()) {
            assert_eq!((m.fitness, m.evaluation), (*fitness, *id));
        }
        assert!(
            all.iter().any(|r| r.2.is_none()),
            "some results had no traits"
        );
        assert!(
            origins[10..]
                .iter()
                .all(|o| matches!(o, Origin::Elites { .. }))
        );

        let whole = {
            let mut ga = Ga::new(elites(), 6).unwrap();
            let mut a = vec![];
            finish_elites(&mut ga, &mut a);
            (a, ga.state().clone())
        };
        assert_eq!(whole.0, all);
        let with = |budget| GaConfig { budget, ..elites() };
        let mut ga = Ga::new(with(50), 6).unwrap();
        let mut resumed = vec![];
        finish_elites(&mut ga, &mut resumed);
        let text = serde_json::to_string(ga.state()).unwrap();
        let mut ga = Ga::resume(with(200), serde_json::from_str(&text).unwrap());
        finish_elites(&mut ga, &mut resumed);
        assert_eq!(resumed, whole.0);
        assert_eq!(ga.state(), &whole.1);
    }

    /// While no result has had traits the archive is empty, and MAP-Elites
    /// draws random genomes again rather than offspring of nothing.
    #[test]
    fn an_empty_archive_is_seeded_again() {
        let mut ga = Ga::new(elites(), 2).unwrap();
        for _ in 0..3 {
            let batch = ga.ask();
            assert_eq!(batch.len(), 10);
            assert!(
                batch
                    .iter()
                    .all(|c| matches!(c.origin, Origin::Initial { .. }))
            );
            let none: Vec<_> = batch.iter().map(|c| (c.id, 1.0, None)).collect();
            ga.tell_traits(&none).unwrap();
        }
        assert!(ga.state().population.is_empty());
        let batch = ga.ask();
        let some: Vec<_> = batch
            .iter()
            .map(|c| {
                (
                    c.id,
                    1.0,
                    toy_traits(&c.genome).or(Some(Traits {
                        panels: 0,
                        servos: 0,
                        modules: 1,
                        movement: 0.0,
                    })),
                )
            })
            .collect();
        ga.tell_traits(&some).unwrap();
        assert!(!ga.state().population.is_empty());
        assert!(
            ga.ask()
                .iter()
                .all(|c| matches!(c.origin, Origin::Elites { .. }))
        );
    }

    #[test]
    fn tell_checks_what_it_is_told() {
        let mut ga = Ga::new(small(), 1).unwrap();
        let batch = ga.ask();
        assert!(matches!(ga.tell(&[]), Err(GaError::WrongCount { .. })));
        let mut r: Vec<_> = batch.iter().map(|c| (c.id, 1.0)).collect();
        r.swap(0, 1);
        assert!(matches!(ga.tell(&r), Err(GaError::WrongOrder { .. })));
        r.swap(0, 1);
        r[3].1 = f64::NAN;
        assert!(matches!(ga.tell(&r), Err(GaError::NotFinite(3))));
        r[3].1 = 1.0;
        ga.tell(&r).unwrap();
    }
}
