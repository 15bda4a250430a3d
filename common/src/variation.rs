//! Variation operators (docs/model.md §4-5): random genomes, morphology mutation,
//! control mutation and segment crossover. Every operator takes the RNG
//! explicitly, so the same seed gives the same genome.
//!
//! What the paper and the authors' code leave open is ours, and named here:
//! - A morphology *gene* is one female-face slot of one state. Mutating it
//!   replaces it with a random value: empty with probability ½, otherwise a
//!   rule to a uniformly random non-axiom state in a random orientation.
//! - A random genome starts from random states (every slot drawn as above,
//!   every servo state given the starting network with a random interneuron)
//!   and then takes 3 passes of morphology mutation.
//! - Control mutation applies each of the four structural operators with
//!   the control rate, then visits every parameter with the same rate:
//!   redrawn uniformly or nudged by ±0.2 (50/50), kept in range.
//! - Segment crossover walks the states; at each, with the crossover rate, a
//!   run of states of uniformly random length (to the end at most) is copied
//!   from the second parent, and the walk continues after it. Only states
//!   of the same module kind are copied, so the layout never changes.

use crate::catalogue::ModuleKind;
use crate::controller::{MAX_INTERNEURONS, MAX_TARGETS, Network, Neuron, NeuronKind, Target};
use crate::genome::{Genome, Rule, State};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// The rates of the variation operators, with the paper's values as defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variation {
    /// Per morphology gene (face slot).
    pub morphology_rate: f64,
    /// Per structural operator and per parameter.
    pub control_rate: f64,
    /// Per state: chance that a crossover segment starts there.
    pub crossover_rate: f64,
    /// Size of a parameter nudge.
    pub nudge: f64,
    /// Morphology passes for a random genome.
    pub initial_passes: u32,
}

impl Default for Variation {
    fn default() -> Self {
        Variation {
            morphology_rate: 0.15,
            control_rate: 0.1,
            crossover_rate: 0.2,
            nudge: 0.2,
            initial_passes: 3,
        }
    }
}

/// Variation rates that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VariationError {
    #[error("{field} is {value}; expected a probability, 0 ≤ {field} ≤ 1")]
    NotAProbability { field: &'static str, value: f64 },
    #[error("nudge is {0}; expected 0 ≤ nudge ≤ 2 (the width of a parameter's range)")]
    Nudge(f64),
    #[error("initial_passes is {0}; expected at most {MAX_INITIAL_PASSES}")]
    Passes(u32),
}

/// Most morphology passes a random genome may take (the paper's is 3).
pub const MAX_INITIAL_PASSES: u32 = 1000;

impl Variation {
    /// The paper's operators with these rates and nudge (the initial
    /// passes as the paper's).
    pub fn with_rates(
        morphology_rate: f64,
        control_rate: f64,
        crossover_rate: f64,
        nudge: f64,
    ) -> Variation {
        Variation {
            morphology_rate,
            control_rate,
            crossover_rate,
            nudge,
            ..Variation::default()
        }
    }

    /// Checks that every rate is a probability and the nudge at most the
    /// width of a parameter's range.
    pub fn validate(&self) -> Result<(), VariationError> {
        for (field, value) in [
            ("morphology_rate", self.morphology_rate),
            ("control_rate", self.control_rate),
            ("crossover_rate", self.crossover_rate),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(VariationError::NotAProbability { field, value });
            }
        }
        if !(0.0..=2.0).contains(&self.nudge) {
            return Err(VariationError::Nudge(self.nudge));
        }
        if self.initial_passes > MAX_INITIAL_PASSES {
            return Err(VariationError::Passes(self.initial_passes));
        }
        Ok(())
    }
}

fn random_kind<R: Rng + ?Sized>(rng: &mut R) -> NeuronKind {
    if rng.random_bool(0.5) {
        NeuronKind::Sine {
            amplitude: rng.random_range(0.0..=1.0),
            frequency: rng.random_range(-1.0..=1.0),
            phase: rng.random_range(-1.0..=1.0),
        }
    } else {
        NeuronKind::Step {
            threshold: rng.random_range(-1.0..=1.0),
            weight: rng.random_range(-1.0..=1.0),
        }
    }
}

/// A kind of the other type than `kind`, with fresh parameters.
fn swapped_kind<R: Rng + ?Sized>(kind: &NeuronKind, rng: &mut R) -> NeuronKind {
    loop {
        let fresh = random_kind(rng);
        if std::mem::discriminant(&fresh) != std::mem::discriminant(kind) {
            return fresh;
        }
    }
}

/// The starting network with a random interneuron.
pub fn random_network<R: Rng + ?Sized>(rng: &mut R) -> Network {
    Network::starting(random_kind(rng))
}

impl Variation {
    /// A random slot value for a state of `states` states: None or a rule.
    fn random_slot<R: Rng + ?Sized>(face: u32, states: usize, rng: &mut R) -> Option<Rule> {
        if states < 2 || rng.random_bool(0.5) {
            return None;
        }
        Some(Rule {
            face,
            child: rng.random_range(1..states as u32),
            orientation: rng.random_range(0..4),
        })
    }

    /// A random genome of the given layout (state 0 must be the base).
    pub fn random_genome<R: Rng + ?Sized>(&self, layout: &[ModuleKind], rng: &mut R) -> Genome {
        let n = layout.len();
        let states = layout
            .iter()
            .map(|&module| State {
                module,
                rules: (0..module.female_faces() as u32)
                    .filter_map(|f| Self::random_slot(f, n, rng))
                    .collect(),
                controller: module.has_controller().then(|| random_network(rng)),
            })
            .collect();
        let mut genome = Genome { states };
        for _ in 0..self.initial_passes {
            self.mutate_morphology(&mut genome, rng);
        }
        genome
    }

    /// Redraws each face slot with the morphology rate.
    pub fn mutate_morphology<R: Rng + ?Sized>(&self, genome: &mut Genome, rng: &mut R) {
        let n = genome.states.len();
        for state in &mut genome.states {
            for face in 0..state.module.female_faces() as u32 {
                if !rng.random_bool(self.morphology_rate) {
                    continue;
                }
                state.rules.retain(|r| r.face != face);
                if let Some(rule) = Self::random_slot(face, n, rng) {
                    let at = state.rules.partition_point(|r| r.face < face);
                    state.rules.insert(at, rule);
                }
            }
        }
    }

    /// Applies control mutation to every servo state's network.
    pub fn mutate_control<R: Rng + ?Sized>(&self, genome: &mut Genome, rng: &mut R) {
        for state in &mut genome.states {
            if let Some(net) = state.controller.as_mut() {
                self.mutate_network(net, rng);
            }
        }
    }

    fn mutate_network<R: Rng + ?Sized>(&self, net: &mut Network, rng: &mut R) {
        let p = self.control_rate;
        if rng.random_bool(p) {
            change_connectivity(net, rng);
        }
        if rng.random_bool(p) {
            add_neuron(net, rng);
        }
        if rng.random_bool(p) {
            remove_neuron(net, rng);
        }
        if rng.random_bool(p) && !net.interneurons.is_empty() {
            let i = rng.random_range(0..net.interneurons.len());
            net.interneurons[i].kind = swapped_kind(&net.interneurons[i].kind, rng);
        }
        for neuron in &mut net.interneurons {
            for k in 0..neuron.kind.parameter_count() {
                if !rng.random_bool(p) {
                    continue;
                }
                let redraw = rng.random_bool(0.5);
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let fresh = rng.random_range(0.0..=1.0);
                if let Some((value, low, high)) = neuron.kind.parameter_mut(k) {
                    *value = if redraw {
                        low + fresh * (high - low)
                    } else {
                        (*value + sign * self.nudge).clamp(low, high)
                    };
                }
            }
        }
    }

    /// Segment crossover: copies runs of whole states from `other` into `child`.
    pub fn crossover<R: Rng + ?Sized>(&self, child: &mut Genome, other: &Genome, rng: &mut R) {
        let n = child.states.len().min(other.states.len());
        let mut i = 0;
        while i < n {
            if rng.random_bool(self.crossover_rate) {
                let len = rng.random_range(1..=n - i);
                for j in i..i + len {
                    if child.states[j].module == other.states[j].module {
                        child.states[j] = other.states[j].clone();
                    }
                }
                i += len;
            } else {
                i += 1;
            }
        }
    }

    /// One offspring: a copy of `parent`, crossed with `second`, then mutated.
    pub fn offspring<R: Rng + ?Sized>(
        &self,
        parent: &Genome,
        second: &Genome,
        rng: &mut R,
    ) -> Genome {
        let mut child = parent.clone();
        self.crossover(&mut child, second, rng);
        self.mutate_morphology(&mut child, rng);
        self.mutate_control(&mut child, rng);
        child
    }
}

/// Every target a connection could have that `current` does not yet hold.
fn free_targets(net: &Network, current: &[Target]) -> Vec<Target> {
    (0..net.interneurons.len() as u32)
        .map(Target::Interneuron)
        .chain(std::iter::once(Target::Output))
        .filter(|t| !current.contains(t))
        .collect()
}

/// The outgoing list of neuron `i` (0 = input, k = interneuron k − 1).
fn targets_of(net: &mut Network, i: usize) -> &mut Vec<Target> {
    if i == 0 {
        &mut net.input_targets
    } else {
        &mut net.interneurons[i - 1].targets
    }
}

fn change_connectivity<R: Rng + ?Sized>(net: &mut Network, rng: &mut R) {
    let neuron = rng.random_range(0..=net.interneurons.len());
    let current = targets_of(net, neuron).clone();
    let free = free_targets(net, &current);
    let targets = targets_of(net, neuron);
    // add, remove, or retarget one connection
    match rng.random_range(0..3) {
        0 if targets.len() < MAX_TARGETS && !free.is_empty() => {
            let t = free[rng.random_range(0..free.len())];
            targets.push(t);
        }
        1 if !targets.is_empty() => {
            let k = rng.random_range(0..targets.len());
            targets.remove(k);
        }
        _ if !targets.is_empty() && !free.is_empty() => {
            let k = rng.random_range(0..targets.len());
            targets[k] = free[rng.random_range(0..free.len())];
        }
        _ => {}
    }
}

fn add_neuron<R: Rng + ?Sized>(net: &mut Network, rng: &mut R) {
    if net.interneurons.len() >= MAX_INTERNEURONS {
        return;
    }
    let new = net.interneurons.len() as u32;
    let kind = random_kind(rng);
    // Its own outgoing link: the output or an existing interneuron.
    let out_choices = new as usize + 1;
    let pick = rng.random_range(0..out_choices);
    let target = if pick == new as usize {
        Target::Output
    } else {
        Target::Interneuron(pick as u32)
    };
    net.interneurons.push(Neuron {
        kind,
        targets: vec![target],
    });
    // An incoming link from a neuron with a free slot, if any.
    let sources: Vec<usize> = (0..=new as usize)
        .filter(|&i| {
            let t = if i == 0 {
                &net.input_targets
            } else {
                &net.interneurons[i - 1].targets
            };
            t.len() < MAX_TARGETS && !t.contains(&Target::Interneuron(new))
        })
        .collect();
    if !sources.is_empty() {
        let s = sources[rng.random_range(0..sources.len())];
        targets_of(net, s).push(Target::Interneuron(new));
    }
}

fn remove_neuron<R: Rng + ?Sized>(net: &mut Network, rng: &mut R) {
    if net.interneurons.is_empty() {
        return;
    }
    let gone = rng.random_range(0..net.interneurons.len()) as u32;
    net.interneurons.remove(gone as usize);
    let fix = |targets: &mut Vec<Target>| {
        targets.retain(|t| *t != Target::Interneuron(gone));
        for t in targets.iter_mut() {
            if let Target::Interneuron(j) = t
                && *j > gone
            {
                *j -= 1;
            }
        }
    };
    fix(&mut net.input_targets);
    for n in &mut net.interneurons {
        fix(&mut n.targets);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::genome::DEFAULT_LAYOUT;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn same_seed_same_genome() {
        let v = Variation::default();
        let a = v.random_genome(&DEFAULT_LAYOUT, &mut ChaCha8Rng::seed_from_u64(7));
        let b = v.random_genome(&DEFAULT_LAYOUT, &mut ChaCha8Rng::seed_from_u64(7));
        let c = v.random_genome(&DEFAULT_LAYOUT, &mut ChaCha8Rng::seed_from_u64(8));
        assert_eq!(a, b);
        assert_ne!(a, c);
        a.validate().unwrap();
    }

    #[test]
    fn operators_keep_genomes_valid_and_layout_fixed() {
        let v = Variation::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut pop: Vec<Genome> = (0..20)
            .map(|_| v.random_genome(&DEFAULT_LAYOUT, &mut rng))
            .collect();
        for round in 0..200 {
            let i = rng.random_range(0..pop.len());
            let j = rng.random_range(0..pop.len());
            let child = v.offspring(&pop[i], &pop[j], &mut rng);
            child
                .validate()
                .unwrap_or_else(|e| panic!("round {round}: {e}"));
            assert_eq!(child.layout(), DEFAULT_LAYOUT);
            pop[i] = child;
        }
    }

    #[test]
    fn zero_rates_change_nothing() {
        let v = Variation {
            morphology_rate: 0.0,
            control_rate: 0.0,
            crossover_rate: 0.0,
            ..Variation::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
        let b = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
        assert_eq!(v.offspring(&a, &b, &mut rng), a);
    }

    #[test]
    fn full_crossover_copies_the_second_parent() {
        let v = Variation {
            morphology_rate: 0.0,
            control_rate: 0.0,
            crossover_rate: 1.0,
            ..Variation::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let a = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
        let b = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
        assert_eq!(v.offspring(&a, &b, &mut rng), b);
    }

    #[test]
    fn remove_neuron_renumbers_targets() {
        let mut net = Network {
            input_targets: vec![Target::Interneuron(0), Target::Interneuron(2)],
            interneurons: vec![
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: 0.0,
                        weight: 1.0,
                    },
                    targets: vec![Target::Interneuron(1)],
                },
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: 0.0,
                        weight: 1.0,
                    },
                    targets: vec![Target::Output],
                },
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: 0.0,
                        weight: 1.0,
                    },
                    targets: vec![Target::Interneuron(1)],
                },
            ],
        };
        // Remove interneuron 1 by seeding until the RNG picks it.
        for seed in 0.. {
            let mut trial = net.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pick = rng.clone().random_range(0..3);
            if pick != 1 {
                continue;
            }
            remove_neuron(&mut trial, &mut rng);
            assert_eq!(
                trial.input_targets,
                vec![Target::Interneuron(0), Target::Interneuron(1)]
            );
            assert!(trial.interneurons[0].targets.is_empty());
            assert_eq!(trial.interneurons[1].targets, vec![]);
            net = trial;
            break;
        }
        crate::genome::validate_network(&net, "net").unwrap();
    }
}
