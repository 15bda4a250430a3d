//! The genome: a context-sensitive L-system over module states
//! (docs/model.md §3-4), its JSON file format, and its validation.
//!
//! State 0 is the axiom and is the base. Each state names a module type,
//! holds at most one rule per female face of that module (face, child state,
//! orientation), and, for servo states, the controller network every servo
//! grown from it runs. Unused states and rules stay in the genome as dormant
//! genes.
//!
//! Every way into a `Genome` (JSON, protobuf, hand-built) ends in
//! [`Genome::validate`], whose errors name the offending field as a path
//! (`states[3].rules[1].face`).

use crate::bounded;
use crate::catalogue::ModuleKind;
use crate::controller::{MAX_INTERNEURONS, MAX_TARGETS, Network, Target};
use serde::{Deserialize, Serialize};
use std::io;
use std::path::{Path, PathBuf};

/// Largest genome file or message we read, in bytes. Real genomes are a
/// few kilobytes; the bound only keeps hostile input from costing memory.
pub const MAX_GENOME_BYTES: u64 = 64 << 20;

/// The paper's layout: base axiom, cube, 4 servo states, 2 solar states.
pub const DEFAULT_LAYOUT: [ModuleKind; 8] = [
    ModuleKind::Base,
    ModuleKind::Cube,
    ModuleKind::Servo,
    ModuleKind::Servo,
    ModuleKind::Servo,
    ModuleKind::Servo,
    ModuleKind::Solar,
    ModuleKind::Solar,
];

/// Parses a layout (the module kind of each genome state, in order): a
/// name, `paper` ([`DEFAULT_LAYOUT`]) or `flowers` (the paper's with one
/// flower state added), or the kinds comma-separated, e.g.
/// `base,cube,servo,servo,solar,flower`. The axiom must be the base, and
/// only it; at most [`bounded::MAX_STATES`] states.
pub fn parse_layout(text: &str) -> Result<Vec<ModuleKind>, String> {
    let layout: Vec<ModuleKind> = match text.trim() {
        "paper" => DEFAULT_LAYOUT.to_vec(),
        "flowers" => DEFAULT_LAYOUT
            .iter()
            .copied()
            .chain([ModuleKind::Flower])
            .collect(),
        list => list
            .split(',')
            .map(|k| k.trim().parse::<ModuleKind>())
            .collect::<Result<_, _>>()?,
    };
    if layout.len() > bounded::MAX_STATES {
        return Err(format!(
            "{} states, more than the {} a genome may have",
            layout.len(),
            bounded::MAX_STATES
        ));
    }
    match layout.iter().position(|k| *k == ModuleKind::Base) {
        Some(0) if !layout[1..].contains(&ModuleKind::Base) => Ok(layout),
        Some(0) => Err("only the first state (the axiom) may be the base".into()),
        _ => Err("the first state (the axiom) must be the base".into()),
    }
}

/// Place a module of state `child` on female face `face` of this state's
/// module, turned `orientation` quarter turns about the face normal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    pub face: u32,
    pub child: u32,
    pub orientation: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    pub module: ModuleKind,
    /// Sorted by face, at most one per face.
    #[serde(default, deserialize_with = "bounded::rules")]
    pub rules: Vec<Rule>,
    /// The network of a servo state; absent for every other kind.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<Network>,
}

impl State {
    pub fn rule_on(&self, face: u32) -> Option<&Rule> {
        self.rules.iter().find(|r| r.face == face)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Genome {
    #[serde(deserialize_with = "bounded::states")]
    pub states: Vec<State>,
}

/// Why a genome was refused.
#[derive(Debug, thiserror::Error)]
pub enum GenomeError {
    #[error("genome is {size} bytes, more than the {limit}-byte limit")]
    TooLarge { size: u64, limit: u64 },
    #[error("genome JSON is malformed at {path} (line {line}, column {column}): {message}")]
    Json {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("invalid genome: {path}: {problem}")]
    Invalid { path: String, problem: String },
    #[error("genome protobuf does not decode: {0}")]
    Decode(#[from] prost::DecodeError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
}

fn invalid(path: impl Into<String>, problem: impl Into<String>) -> GenomeError {
    GenomeError::Invalid {
        path: path.into(),
        problem: problem.into(),
    }
}

/// Deserialises JSON text (at most [`MAX_GENOME_BYTES`]), naming the path,
/// line and column of what is wrong.
fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, GenomeError> {
    if text.len() as u64 > MAX_GENOME_BYTES {
        return Err(GenomeError::TooLarge {
            size: text.len() as u64,
            limit: MAX_GENOME_BYTES,
        });
    }
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        GenomeError::Json {
            path,
            line: inner.line(),
            column: inner.column(),
            message: inner.to_string(),
        }
    })?;
    de.end().map_err(|e| GenomeError::Json {
        path: ".".into(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    Ok(value)
}

impl Genome {
    /// The smallest robot with a flower: the base and one flower on its
    /// top site, whose network holds its output at `out` (a step neuron
    /// over the constant input, always firing), so that the petals go to
    /// π/4·(out + 1) and stay. For the tests of the flower everywhere it
    /// goes (simulators, exports, the hardware worker's refusal).
    pub fn flower_on_base(out: f64) -> Genome {
        Genome {
            states: vec![
                State {
                    module: ModuleKind::Base,
                    rules: vec![Rule {
                        face: 1,
                        child: 1,
                        orientation: 0,
                    }],
                    controller: None,
                },
                State {
                    module: ModuleKind::Flower,
                    rules: vec![],
                    controller: Some(Network::starting(crate::controller::NeuronKind::Step {
                        threshold: -1.0,
                        weight: out,
                    })),
                },
            ],
        }
    }
}

impl Genome {
    /// Parses and validates a genome from JSON text.
    pub fn from_json(text: &str) -> Result<Genome, GenomeError> {
        let genome: Genome = parse_json(text)?;
        genome.validate()?;
        Ok(genome)
    }

    /// Parses a genome file, or a run's `best.json` (an object whose
    /// `genome` field is the genome; error paths then start at `genome`).
    pub fn from_json_or_best(text: &str) -> Result<Genome, GenomeError> {
        #[derive(Deserialize)]
        struct Best {
            genome: Genome,
        }
        let wrapped = serde_json::from_str::<serde_json::Value>(text).is_ok_and(|v| {
            v.get("genome").is_some_and(|g| g.is_object()) && v.get("states").is_none()
        });
        if !wrapped {
            return Genome::from_json(text);
        }
        let best: Best = parse_json(text)?;
        best.genome.validate()?;
        Ok(best.genome)
    }

    /// Pretty JSON, the file format.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a genome always serialises")
    }

    /// Reads a genome file, or a run's `best.json`, through a bounded
    /// reader: an oversized file, a device or a FIFO is refused at
    /// [`MAX_GENOME_BYTES`].
    pub fn load(path: &Path) -> Result<Genome, GenomeError> {
        let text =
            crate::read_text_bounded(path, MAX_GENOME_BYTES).map_err(|source| GenomeError::Io {
                path: path.to_owned(),
                source,
            })?;
        Genome::from_json_or_best(&text)
    }

    /// Writes the genome as JSON, atomically: a crash leaves either the old
    /// file or the new one, never half of one.
    pub fn save(&self, path: &Path) -> Result<(), GenomeError> {
        crate::write_atomically(path, self.to_json().as_bytes()).map_err(|source| GenomeError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// The module kinds of the states, in order.
    pub fn layout(&self) -> Vec<ModuleKind> {
        self.states.iter().map(|s| s.module).collect()
    }

    /// Checks every invariant the rest of the system relies on. Long
    /// because it is the list of those checks, each with the error that
    /// names what is wrong, in the order a genome is read.
    pub fn validate(&self) -> Result<(), GenomeError> {
        if self.states.is_empty() {
            return Err(invalid(
                "states",
                "a genome needs at least the axiom (state 0, the base)",
            ));
        }
        if self.states.len() > bounded::MAX_STATES {
            return Err(invalid(
                "states",
                format!(
                    "{} states, more than the {} allowed",
                    self.states.len(),
                    bounded::MAX_STATES
                ),
            ));
        }
        for (i, state) in self.states.iter().enumerate() {
            // Paths are written out only for an error: the master validates
            // every genome it develops, and formatting them took most of the time.
            let here = || format!("states[{i}]");
            match (i, state.module) {
                (0, ModuleKind::Base) => {}
                (0, other) => {
                    return Err(invalid(
                        format!("{}.module", here()),
                        format!("the axiom must be the base, not {other}"),
                    ));
                }
                (_, ModuleKind::Base) => {
                    return Err(invalid(
                        format!("{}.module", here()),
                        "only state 0 (the axiom) may be the base",
                    ));
                }
                _ => {}
            }
            let faces = state.module.female_faces();
            if state.rules.len() > faces {
                return Err(invalid(
                    format!("{}.rules", here()),
                    format!(
                        "{} rules, but a {} has {faces} female faces",
                        state.rules.len(),
                        state.module
                    ),
                ));
            }
            let mut previous: Option<u32> = None;
            for (j, rule) in state.rules.iter().enumerate() {
                let at = || format!("{}.rules[{j}]", here());
                if rule.face as usize >= faces {
                    return Err(invalid(
                        format!("{}.face", at()),
                        format!(
                            "face {} does not exist: a {} has faces 0-{}",
                            rule.face,
                            state.module,
                            faces.saturating_sub(1)
                        ),
                    ));
                }
                if previous.is_some_and(|p| p >= rule.face) {
                    return Err(invalid(
                        format!("{}.face", at()),
                        format!(
                            "face {} repeats or is out of order: rules are sorted by face, one per face",
                            rule.face
                        ),
                    ));
                }
                previous = Some(rule.face);
                if rule.child as usize >= self.states.len() {
                    return Err(invalid(
                        format!("{}.child", at()),
                        format!(
                            "state {} does not exist: the genome has states 0-{}",
                            rule.child,
                            self.states.len() - 1
                        ),
                    ));
                }
                if rule.child == 0 {
                    return Err(invalid(
                        format!("{}.child", at()),
                        "state 0 is the axiom (the base) and cannot be placed",
                    ));
                }
                if rule.orientation > 3 {
                    return Err(invalid(
                        format!("{}.orientation", at()),
                        format!(
                            "orientation {} is outside 0-3 (quarter turns)",
                            rule.orientation
                        ),
                    ));
                }
            }
            match (state.module.has_controller(), &state.controller) {
                (true, Some(net)) => check_network(net, &|| format!("{}.controller", here()))?,
                (true, None) => {
                    return Err(invalid(
                        format!("{}.controller", here()),
                        format!("a {} state needs a controller network", state.module),
                    ));
                }
                (false, Some(_)) => {
                    return Err(invalid(
                        format!("{}.controller", here()),
                        format!(
                            "only servo and flower states carry a controller, not a {}",
                            state.module
                        ),
                    ));
                }
                (false, None) => {}
            }
        }
        Ok(())
    }
}

fn validate_targets(
    targets: &[Target],
    interneurons: usize,
    path: &dyn Fn() -> String,
) -> Result<(), GenomeError> {
    if targets.len() > MAX_TARGETS {
        return Err(invalid(
            path(),
            format!("{} connections, more than {MAX_TARGETS}", targets.len()),
        ));
    }
    for (k, t) in targets.iter().enumerate() {
        if let Target::Interneuron(j) = *t
            && j as usize >= interneurons
        {
            return Err(invalid(
                format!("{}[{k}]", path()),
                format!("interneuron {j} does not exist: the network has {interneurons}"),
            ));
        }
        // At most MAX_TARGETS (2) of them: a scan beats a set.
        if targets[..k].contains(t) {
            return Err(invalid(format!("{}[{k}]", path()), "the same target twice"));
        }
    }
    Ok(())
}

/// Checks a network's shape and parameters; `path` names it in an error.
pub fn validate_network(net: &Network, path: &str) -> Result<(), GenomeError> {
    check_network(net, &|| path.to_owned())
}

/// [`validate_network`] with the path written out only for an error.
fn check_network(net: &Network, path: &dyn Fn() -> String) -> Result<(), GenomeError> {
    let n = net.interneurons.len();
    if n > MAX_INTERNEURONS {
        return Err(invalid(
            format!("{}.interneurons", path()),
            format!("{n} interneurons, more than {MAX_INTERNEURONS}"),
        ));
    }
    validate_targets(&net.input_targets, n, &|| {
        format!("{}.input_targets", path())
    })?;
    for (i, neuron) in net.interneurons.iter().enumerate() {
        let at = || format!("{}.interneurons[{i}]", path());
        for (name, value, low, high) in neuron.kind.parameters() {
            if !value.is_finite() {
                return Err(invalid(
                    format!("{}.{name}", at()),
                    format!("{value} is not a finite number"),
                ));
            }
            if value < low || value > high {
                return Err(invalid(
                    format!("{}.{name}", at()),
                    format!("{value} is outside [{low}, {high}]"),
                ));
            }
        }
        validate_targets(&neuron.targets, n, &|| format!("{}.targets", at()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_parse_by_name_or_list() {
        assert_eq!(parse_layout("paper").unwrap(), DEFAULT_LAYOUT.to_vec());
        let flowers = parse_layout("flowers").unwrap();
        assert_eq!(flowers.len(), 9);
        assert_eq!(flowers[8], ModuleKind::Flower);
        assert_eq!(
            parse_layout("base, cube,servo,flower").unwrap(),
            vec![
                ModuleKind::Base,
                ModuleKind::Cube,
                ModuleKind::Servo,
                ModuleKind::Flower
            ]
        );
        assert!(
            parse_layout("cube,base")
                .unwrap_err()
                .contains("must be the base")
        );
        assert!(
            parse_layout("base,base")
                .unwrap_err()
                .contains("only the first")
        );
        assert!(
            parse_layout("base,petal")
                .unwrap_err()
                .contains("unknown module kind \"petal\"")
        );
        let long = vec!["base"; 65].join(",");
        assert!(
            parse_layout(&long)
                .unwrap_err()
                .contains("more than the 64")
        );
    }
    use crate::controller::NeuronKind;

    fn small() -> Genome {
        let servo_net = Network::starting(NeuronKind::Sine {
            amplitude: 0.5,
            frequency: 0.2,
            phase: 0.0,
        });
        Genome {
            states: vec![
                State {
                    module: ModuleKind::Base,
                    rules: vec![Rule {
                        face: 1,
                        child: 1,
                        orientation: 0,
                    }],
                    controller: None,
                },
                State {
                    module: ModuleKind::Servo,
                    rules: vec![Rule {
                        face: 0,
                        child: 2,
                        orientation: 1,
                    }],
                    controller: Some(servo_net),
                },
                State {
                    module: ModuleKind::Solar,
                    rules: vec![],
                    controller: None,
                },
            ],
        }
    }

    fn problem(json: &str) -> String {
        Genome::from_json(json).unwrap_err().to_string()
    }

    #[test]
    fn json_round_trip() {
        let g = small();
        assert_eq!(Genome::from_json(&g.to_json()).unwrap(), g);
    }

    #[test]
    fn a_runs_best_json_gives_its_genome_and_errors_name_the_path() {
        let g = small();
        let best = format!(
            "{{\"evaluation\": 7, \"fitness\": 1.5, \"genome\": {}, \"result\": {{}}}}",
            g.to_json()
        );
        assert_eq!(Genome::from_json_or_best(&best).unwrap(), g);
        assert_eq!(Genome::from_json_or_best(&g.to_json()).unwrap(), g);
        let broken = best.replace("\"solar\"", "\"sun\"");
        let e = Genome::from_json_or_best(&broken).unwrap_err().to_string();
        assert!(e.contains("genome.states[") && e.contains("line"), "{e}");
        let mut bad = g.clone();
        bad.states[1].rules[0].child = 9;
        let best = format!("{{\"genome\": {}}}", bad.to_json());
        let e = Genome::from_json_or_best(&best).unwrap_err().to_string();
        assert!(e.contains("state 9 does not exist"), "{e}");
    }

    #[test]
    fn state_index_past_the_end_is_named() {
        let mut g = small();
        g.states[1].rules[0].child = 9;
        let e = Genome::from_json(&g.to_json()).unwrap_err().to_string();
        assert!(
            e.contains("states[1].rules[0].child") && e.contains("state 9 does not exist"),
            "{e}"
        );
    }

    #[test]
    fn face_the_module_lacks_is_named() {
        let mut g = small();
        g.states[0].rules[0].face = 3;
        let e = Genome::from_json(&g.to_json()).unwrap_err().to_string();
        assert!(
            e.contains("states[0].rules[0].face") && e.contains("faces 0-2"),
            "{e}"
        );
    }

    #[test]
    fn orientation_outside_range_is_named() {
        let mut g = small();
        g.states[1].rules[0].orientation = 4;
        let e = Genome::from_json(&g.to_json()).unwrap_err().to_string();
        assert!(e.contains("states[1].rules[0].orientation"), "{e}");
    }

    #[test]
    fn non_finite_parameters_are_named() {
        // JSON has no NaN literal; a parser that meets one reports where.
        let text = small()
            .to_json()
            .replace("\"amplitude\": 0.5", "\"amplitude\": NaN");
        let e = problem(&text);
        assert!(
            e.contains("states[1].controller.interneurons[0].kind.sine.amplitude"),
            "{e}"
        );
        // An overflowing literal is infinite to a parser: refused with its path too.
        let text = small()
            .to_json()
            .replace("\"amplitude\": 0.5", "\"amplitude\": 1e999");
        let e = problem(&text);
        assert!(e.contains("amplitude"), "{e}");
        // And built by hand (as a protobuf conversion would), validation names it.
        let mut g = small();
        if let Some(net) = g.states[1].controller.as_mut() {
            net.interneurons[0].kind = NeuronKind::Sine {
                amplitude: f64::INFINITY,
                frequency: 0.0,
                phase: 0.0,
            };
        }
        let e = g.validate().unwrap_err().to_string();
        assert!(
            e.contains("states[1].controller.interneurons[0].amplitude") && e.contains("finite"),
            "{e}"
        );
    }

    #[test]
    fn a_million_rules_is_refused_at_the_sixth() {
        let rules = vec![r#"{"face":0,"child":1,"orientation":0}"#; 1_000_000].join(",");
        let text = format!(r#"{{"states":[{{"module":"base","rules":[{rules}]}}]}}"#);
        let started = std::time::Instant::now();
        let e = problem(&text);
        assert!(
            e.contains("states[0].rules") && e.contains("more than 5"),
            "{e}"
        );
        // Refused at the sixth element, not after reading the whole list.
        assert!(started.elapsed().as_secs() < 5);
    }

    #[test]
    fn truncated_json_is_a_clear_error() {
        let text = small().to_json();
        let e = problem(&text[..text.len() / 2]);
        assert!(e.contains("malformed") && e.contains("line"), "{e}");
    }

    #[test]
    fn duplicate_faces_and_wrong_axiom_are_refused() {
        let mut g = small();
        g.states[0].rules.push(Rule {
            face: 1,
            child: 2,
            orientation: 0,
        });
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("states[0].rules[1].face")
        );
        let mut g = small();
        g.states[0].module = ModuleKind::Cube;
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("axiom must be the base")
        );
    }

    #[test]
    fn controller_only_on_servos() {
        let mut g = small();
        g.states[2].controller = g.states[1].controller.clone();
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("states[2].controller")
        );
        let mut g = small();
        g.states[1].controller = None;
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("needs a controller")
        );
    }

    #[test]
    fn unknown_fields_and_kinds_are_named() {
        let e = problem(r#"{"states":[{"module":"widget"}]}"#);
        assert!(
            e.contains("states[0].module") && e.contains("widget"),
            "{e}"
        );
        let e = problem(r#"{"states":[{"module":"base","colour":"red"}]}"#);
        assert!(e.contains("colour"), "{e}");
    }
}
