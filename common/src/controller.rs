//! The servo controller of docs/model.md §4: one input neuron driven with 1.0,
//! up to six sinusoidal or binary-step interneurons, one output neuron.
//!
//! Connections are not weighted: "once a neuron gets activated, all the
//! neurons connected to the activated neuron receive the same output"
//! (paper §2.4.1). We read that literally ([ours] where the paper is
//! silent):
//! - the input neuron is always active and sends 1.0;
//! - an interneuron is active when at least one of its sources is active;
//!   a sinusoidal one then sends clamp(A·sin(2.5·f·t + φ·π), −1, 1); a step
//!   one sums what its active sources send and, when that sum exceeds its
//!   threshold, is active and sends its output weight;
//! - the output neuron sums what its active sources send and clamps to [−1, 1]
//!   (0 when nothing reaches it).
//!
//! Neurons update in order: input, interneurons by index, output. A source
//! with a higher index than its target (a recurrent link) is read as it was
//! at the previous step. t is k·dt at step k.

use serde::{Deserialize, Serialize};

/// Most interneurons a network may hold.
pub const MAX_INTERNEURONS: usize = 6;
/// Most outgoing connections of one neuron.
pub const MAX_TARGETS: usize = 2;
/// The sinusoid's frequency scale: ω = 2.5·f rad/s.
pub const FREQUENCY_SCALE: f64 = 2.5;

/// Where a connection leads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    Interneuron(u32),
    Output,
}

/// An interneuron's behaviour and parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum NeuronKind {
    /// amplitude ∈ [0, 1], frequency ∈ [−1, 1], phase ∈ [−1, 1].
    Sine {
        amplitude: f64,
        frequency: f64,
        phase: f64,
    },
    /// threshold ∈ [−1, 1], weight ∈ [−1, 1].
    Step { threshold: f64, weight: f64 },
}

impl NeuronKind {
    /// The parameters with their names and ranges, for validation and mutation
    /// (an iterator over a fixed array: validation runs on every genome the
    /// master develops, so it allocates nothing).
    pub fn parameters(&self) -> impl Iterator<Item = (&'static str, f64, f64, f64)> {
        let all = match *self {
            NeuronKind::Sine {
                amplitude,
                frequency,
                phase,
            } => [
                Some(("amplitude", amplitude, 0.0, 1.0)),
                Some(("frequency", frequency, -1.0, 1.0)),
                Some(("phase", phase, -1.0, 1.0)),
            ],
            NeuronKind::Step { threshold, weight } => [
                Some(("threshold", threshold, -1.0, 1.0)),
                Some(("weight", weight, -1.0, 1.0)),
                None,
            ],
        };
        all.into_iter().flatten()
    }

    /// Mutable access to parameter `i` with its range.
    pub fn parameter_mut(&mut self, i: usize) -> Option<(&mut f64, f64, f64)> {
        match self {
            NeuronKind::Sine {
                amplitude,
                frequency,
                phase,
            } => match i {
                0 => Some((amplitude, 0.0, 1.0)),
                1 => Some((frequency, -1.0, 1.0)),
                2 => Some((phase, -1.0, 1.0)),
                _ => None,
            },
            NeuronKind::Step { threshold, weight } => match i {
                0 => Some((threshold, -1.0, 1.0)),
                1 => Some((weight, -1.0, 1.0)),
                _ => None,
            },
        }
    }

    pub fn parameter_count(&self) -> usize {
        match self {
            NeuronKind::Sine { .. } => 3,
            NeuronKind::Step { .. } => 2,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Neuron {
    pub kind: NeuronKind,
    #[serde(default, deserialize_with = "crate::bounded::targets")]
    pub targets: Vec<Target>,
}

/// A network definition, as stored in a servo state of the genome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Network {
    #[serde(default, deserialize_with = "crate::bounded::targets")]
    pub input_targets: Vec<Target>,
    #[serde(default, deserialize_with = "crate::bounded::interneurons")]
    pub interneurons: Vec<Neuron>,
}

impl Network {
    /// The starting topology: input → one interneuron → output.
    pub fn starting(kind: NeuronKind) -> Self {
        Network {
            input_targets: vec![Target::Interneuron(0)],
            interneurons: vec![Neuron {
                kind,
                targets: vec![Target::Output],
            }],
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Source {
    Input,
    Interneuron(usize),
}

/// A running copy of a network: each servo module runs its own.
#[derive(Clone, Debug)]
pub struct Controller {
    kinds: Vec<NeuronKind>,
    /// For each interneuron, where its input comes from.
    sources: Vec<Vec<Source>>,
    output_sources: Vec<Source>,
    /// Last value each interneuron sent; None when it was not active.
    values: Vec<Option<f64>>,
    step_index: u64,
    dt: f64,
}

impl Controller {
    /// Prepares `network` to be stepped every `dt` seconds. The network must
    /// have been validated (targets in range).
    pub fn new(network: &Network, dt: f64) -> Self {
        let n = network.interneurons.len();
        let mut sources = vec![Vec::new(); n];
        let mut output_sources = Vec::new();
        let mut connect = |from: Source, to: &Target| match *to {
            Target::Interneuron(j) if (j as usize) < n => sources[j as usize].push(from),
            Target::Interneuron(_) => {}
            Target::Output => output_sources.push(from),
        };
        for t in &network.input_targets {
            connect(Source::Input, t);
        }
        for (i, neuron) in network.interneurons.iter().enumerate() {
            for t in &neuron.targets {
                connect(Source::Interneuron(i), t);
            }
        }
        Controller {
            kinds: network.interneurons.iter().map(|n| n.kind).collect(),
            sources,
            output_sources,
            values: vec![None; n],
            step_index: 0,
            dt,
        }
    }

    fn value(values: &[Option<f64>], source: Source) -> Option<f64> {
        match source {
            Source::Input => Some(1.0),
            Source::Interneuron(j) => values[j],
        }
    }

    /// Advances one control period and returns the output in [−1, 1].
    pub fn step(&mut self) -> f64 {
        let t = self.step_index as f64 * self.dt;
        for i in 0..self.kinds.len() {
            let mut active = false;
            let mut sum = 0.0;
            for &s in &self.sources[i] {
                if let Some(v) = Self::value(&self.values, s) {
                    active = true;
                    sum += v;
                }
            }
            self.values[i] = match self.kinds[i] {
                _ if !active => None,
                NeuronKind::Sine {
                    amplitude,
                    frequency,
                    phase,
                } => Some(
                    (amplitude
                        * libm::sin(
                            FREQUENCY_SCALE * frequency * t + phase * std::f64::consts::PI,
                        ))
                    .clamp(-1.0, 1.0),
                ),
                NeuronKind::Step { threshold, weight } => (sum > threshold).then_some(weight),
            };
        }
        let out: f64 = self
            .output_sources
            .iter()
            .filter_map(|&s| Self::value(&self.values, s))
            .sum();
        self.step_index += 1;
        out.clamp(-1.0, 1.0)
    }

    /// The servo target for an output: 0.5·π·out rad (±90°).
    pub fn target_angle(output: f64) -> f64 {
        0.5 * std::f64::consts::PI * output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sine(amplitude: f64, frequency: f64, phase: f64) -> NeuronKind {
        NeuronKind::Sine {
            amplitude,
            frequency,
            phase,
        }
    }

    #[test]
    fn sinusoidal_neuron_over_several_steps() {
        // A = 0.8, f = 0.4 -> ω = 1 rad/s, φ = 0.5 -> phase π/2: out = 0.8·cos(t).
        let mut c = Controller::new(&Network::starting(sine(0.8, 0.4, 0.5)), 0.05);
        let expected = [
            0.8,
            0.8 * libm::cos(0.05),
            0.8 * libm::cos(0.10),
            0.8 * libm::cos(0.15),
        ];
        for want in expected {
            assert!((c.step() - want).abs() < 1e-12);
        }
        // Step 40: t = 2.0 s.
        for _ in 4..40 {
            c.step();
        }
        assert!((c.step() - 0.8 * libm::cos(2.0)).abs() < 1e-12);
    }

    #[test]
    fn sinusoid_is_clamped() {
        let mut c = Controller::new(&Network::starting(sine(1.0, 0.0, 0.5)), 0.05);
        assert!((c.step() - 1.0).abs() < 1e-12);
        assert!((Controller::target_angle(1.0) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn step_neuron_fires_above_its_threshold() {
        // Input (1.0) -> step(threshold 0.5, weight -0.7) -> output.
        let net = Network::starting(NeuronKind::Step {
            threshold: 0.5,
            weight: -0.7,
        });
        let mut c = Controller::new(&net, 0.05);
        for _ in 0..3 {
            assert!((c.step() + 0.7).abs() < 1e-12);
        }
        // Threshold above the input: never fires, output 0.
        let net = Network::starting(NeuronKind::Step {
            threshold: 1.0,
            weight: -0.7,
        });
        let mut c = Controller::new(&net, 0.05);
        assert_eq!(c.step(), 0.0);
    }

    #[test]
    fn step_neuron_gated_by_a_sinusoid() {
        // input -> sine0 (A=1, f=0.4 -> ω=1, φ=0: sin t) -> step1 (threshold 0.1, weight 0.6) -> output
        // and sine0 -> output as well. Output = sin t + (sin t > 0.1 ? 0.6 : 0), clamped.
        let net = Network {
            input_targets: vec![Target::Interneuron(0)],
            interneurons: vec![
                Neuron {
                    kind: sine(1.0, 0.4, 0.0),
                    targets: vec![Target::Interneuron(1), Target::Output],
                },
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: 0.1,
                        weight: 0.6,
                    },
                    targets: vec![Target::Output],
                },
            ],
        };
        let mut c = Controller::new(&net, 0.05);
        for k in 0..60 {
            let s = libm::sin(0.05 * k as f64);
            let want = (s + if s > 0.1 { 0.6 } else { 0.0 }).clamp(-1.0, 1.0);
            assert!((c.step() - want).abs() < 1e-12, "step {k}");
        }
    }

    #[test]
    fn recurrent_link_reads_the_previous_step() {
        // input -> step0 (threshold 0.5, weight 0.3) -> output; step1 (threshold -1, weight 0.2)
        // is fed by step0 only and feeds step0 back (recurrent), and the output.
        // Step 0: step0 input = 1 (step1 not active yet) -> sends 0.3; step1 gets 0.3 > -1 -> 0.2.
        // Output = 0.3 + 0.2 = 0.5. Step 1: step0 input = 1 + 0.2 = 1.2 -> 0.3; same output.
        let net = Network {
            input_targets: vec![Target::Interneuron(0)],
            interneurons: vec![
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: 0.5,
                        weight: 0.3,
                    },
                    targets: vec![Target::Output, Target::Interneuron(1)],
                },
                Neuron {
                    kind: NeuronKind::Step {
                        threshold: -1.0,
                        weight: 0.2,
                    },
                    targets: vec![Target::Interneuron(0), Target::Output],
                },
            ],
        };
        let mut c = Controller::new(&net, 0.05);
        assert!((c.step() - 0.5).abs() < 1e-12);
        assert!((c.step() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn unreached_neurons_stay_silent() {
        // A sine neuron nobody feeds never activates; the output stays 0.
        let net = Network {
            input_targets: vec![],
            interneurons: vec![Neuron {
                kind: sine(1.0, 1.0, 0.5),
                targets: vec![Target::Output],
            }],
        };
        let mut c = Controller::new(&net, 0.05);
        assert_eq!(c.step(), 0.0);
    }
}
