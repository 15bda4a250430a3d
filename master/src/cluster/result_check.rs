//! A worker's answer checked against the task it was given, before the run
//! believes it: the wire decoder already refuses non-finite numbers and
//! ragged traces; here the parts must also fit the task (trace lengths, the
//! fitness formula, the light a robot with that many panels can harvest,
//! the movement its trace adds up to, a status that agrees with them).
//!
//! A worker that fails these checks is either broken or lying; either way
//! the scheduler drops it and gives the task to another worker.

use pulvinus_common::BodyPlan;
use pulvinus_common::proto::v1 as wire;
use pulvinus_common::scenario::{Evaluation, Scenario, Trace};

/// Relative tolerance for sums a worker computes in f64 and we recompute
/// (in a different order): far above rounding, far below any real change.
const ROUNDING: f64 = 1e-9;

/// What the task lets an answer be: worked out from the task itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expected {
    steps: usize,
    scenario: Scenario,
    /// The robot's servos and panels.
    body: (usize, usize),
}

impl Expected {
    /// Works out what an answer may be for the robot `plan` under
    /// `scenario` (the master developed it already, to hand it out).
    pub fn of(plan: &BodyPlan, scenario: &Scenario) -> Expected {
        Expected {
            steps: scenario.steps(),
            scenario: *scenario,
            body: (plan.joints.len(), plan.panels.len()),
        }
    }
}

/// A worker's result as the scheduler takes it, decoded at the edge: the
/// task it answers, the answer (or why it does not decode), the seconds.
#[derive(Clone, Debug)]
pub struct Reply {
    pub task_id: u64,
    pub answer: Result<(Evaluation, Option<Trace>), String>,
    /// Wall time the worker says it spent (0 if it said nonsense).
    pub seconds: f64,
}

/// Decodes a result message; a part that does not decode (no evaluation,
/// a non-finite number, a ragged trace) makes the answer an error saying so.
pub fn decode(result: &wire::TaskResult) -> Reply {
    let answer = (|| {
        let evaluation = result
            .evaluation
            .as_ref()
            .ok_or_else(|| "no evaluation".to_string())
            .and_then(|e| Evaluation::try_from(e).map_err(|e| e.to_string()))?;
        let trace = result
            .trace
            .as_ref()
            .map(Trace::try_from)
            .transpose()
            .map_err(|e| format!("trace: {e}"))?;
        Ok((evaluation, trace))
    })();
    Reply {
        task_id: result.task_id,
        answer,
        seconds: if result.seconds.is_finite() {
            result.seconds.max(0.0)
        } else {
            0.0
        },
    }
}

/// Checks a decoded answer against `expected`; the error says what is
/// wrong in one line.
pub fn check(
    expected: &Expected,
    evaluation: &Evaluation,
    trace: Option<&Trace>,
) -> Result<(), String> {
    check_parts(expected, evaluation)?;
    if let Some(trace) = trace {
        check_trace(expected, evaluation, trace)?;
    }
    Ok(())
}

/// A number for a message: 1e300 as "1e300", not 301 digits.
fn show(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() <= ROUNDING * (1.0 + a.abs().max(b.abs()))
}

fn check_parts(expected: &Expected, e: &Evaluation) -> Result<(), String> {
    let steps = expected.steps;
    let trace = e.movement_trace.len();
    let (_, panels) = expected.body;
    if e.status.is_ok() {
        if trace != steps {
            return Err(format!(
                "the movement trace has {trace} steps; the scenario has {steps}"
            ));
        }
    } else {
        if trace > steps {
            return Err(format!(
                "the movement trace has {trace} steps, more than the scenario's {steps}"
            ));
        }
        if e.fitness != 0.0 {
            return Err(format!(
                "status {} with fitness {}: a failed evaluation scores 0",
                e.status.name(),
                show(e.fitness)
            ));
        }
        if e.status.reason().is_none_or(str::is_empty) {
            return Err(format!("status {} without a reason", e.status.name()));
        }
    }
    if !(0.0..=panels as f64 * (1.0 + ROUNDING)).contains(&e.light) {
        return Err(format!(
            "light {} outside 0 to {panels}, the robot's panel count",
            show(e.light)
        ));
    }
    if e.energy < 0.0 {
        return Err(format!("energy {} is negative", show(e.energy)));
    }
    if let Some(i) = e
        .movement_trace
        .iter()
        .position(|&m| !(0.0..=std::f64::consts::PI * (1.0 + ROUNDING)).contains(&m))
    {
        return Err(format!(
            "movement_trace[{i}] = {} is not an angle between 0 and π",
            show(e.movement_trace[i])
        ));
    }
    let moved: f64 = e.movement_trace.iter().sum();
    if e.angular_movement < 0.0 || !near(e.angular_movement, moved) {
        return Err(format!(
            "angular movement {} but its trace adds up to {}",
            show(e.angular_movement),
            show(moved)
        ));
    }
    if e.status.is_ok() {
        let s = &expected.scenario;
        let fitness = e.light - s.energy_cost * e.energy / s.episode_seconds;
        if !near(e.fitness, fitness) {
            return Err(format!(
                "fitness {} but light − c·energy/T = {}",
                show(e.fitness),
                show(fitness)
            ));
        }
    }
    Ok(())
}

fn check_trace(expected: &Expected, e: &Evaluation, trace: &Trace) -> Result<(), String> {
    let steps = trace.steps.len();
    if steps != e.movement_trace.len() {
        return Err(format!(
            "the trace has {steps} steps and the movement trace {}",
            e.movement_trace.len()
        ));
    }
    let (servos, panels) = expected.body;
    if let Some(first) = trace.steps.first()
        && (first.angles.len() != servos || first.panel_normals.len() != panels)
    {
        return Err(format!(
            "the trace has {} servos and {} panels; the robot has {servos} and {panels}",
            first.angles.len(),
            first.panel_normals.len()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::scenario::Status;
    use pulvinus_common::{SeededRng, develop};
    use rand::SeedableRng;

    fn task() -> (Expected, Evaluation) {
        let mut rng = SeededRng::seed_from_u64(5);
        let scenario = Scenario::default();
        let plan = loop {
            let g = pulvinus_common::Variation::default()
                .random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng);
            let plan = develop(&g, scenario.environment, &scenario.caps).unwrap();
            if !plan.panels.is_empty() && !plan.joints.is_empty() {
                break plan;
            }
        };
        let steps: Vec<(Vec<f64>, Vec<f64>)> = (0..scenario.steps())
            .map(|k| {
                let a = vec![0.01 * k as f64; plan.joints.len()];
                (a.clone(), a)
            })
            .collect();
        let (evaluation, _) = pulvinus_common::light::score_motion(&plan, &scenario, &steps);
        (Expected::of(&plan, &scenario), evaluation)
    }

    /// Decodes a result message and checks it against `expected`.
    fn decode_and_check(
        expected: &Expected,
        result: &wire::TaskResult,
    ) -> Result<(Evaluation, Option<Trace>), String> {
        let (evaluation, trace) = decode(result).answer?;
        check(expected, &evaluation, trace.as_ref())?;
        Ok((evaluation, trace))
    }

    fn result(e: &Evaluation) -> wire::TaskResult {
        wire::TaskResult {
            task_id: 1,
            evaluation: Some(wire::Evaluation::from(e)),
            seconds: 0.0,
            trace: None,
        }
    }

    #[test]
    fn an_honest_answer_passes() {
        let (expected, evaluation) = task();
        let (got, _) = decode_and_check(&expected, &result(&evaluation)).unwrap();
        assert_eq!(got, evaluation);
        let failed = Evaluation::failed(Status::Broken("servo 2 overloaded".into()));
        decode_and_check(&expected, &result(&failed)).unwrap();
    }

    #[test]
    fn lies_are_named() {
        let (expected, honest) = task();
        let refuse = |e: Evaluation, says: &str| {
            let why = decode_and_check(&expected, &result(&e)).unwrap_err();
            assert!(why.contains(says), "{why:?} should say {says:?}");
        };
        refuse(
            Evaluation {
                fitness: 1e300,
                ..honest.clone()
            },
            "fitness",
        );
        for (field, says) in [(f64::INFINITY, "fitness: inf"), (f64::NAN, "fitness: NaN")] {
            let mut wire = result(&honest);
            wire.evaluation.as_mut().unwrap().fitness = field;
            let why = decode_and_check(&expected, &wire).unwrap_err();
            assert!(why.contains(says), "{why}");
        }
        refuse(
            Evaluation {
                light: 1e300,
                fitness: 1e300,
                ..honest.clone()
            },
            "panel count",
        );
        refuse(
            Evaluation {
                movement_trace: honest.movement_trace[..3].to_vec(),
                ..honest.clone()
            },
            "the scenario has 100",
        );
        refuse(
            Evaluation {
                angular_movement: honest.angular_movement + 1.0,
                ..honest.clone()
            },
            "adds up to",
        );
        refuse(
            Evaluation {
                energy: -1.0,
                ..honest.clone()
            },
            "negative",
        );
        refuse(
            Evaluation {
                status: Status::Unstable("boom".into()),
                ..honest.clone()
            },
            "scores 0",
        );
        let mut negative = honest.clone();
        negative.movement_trace[5] = -0.1;
        negative.angular_movement -= 0.1 + honest.movement_trace[5];
        refuse(negative, "between 0 and π");
    }
}
