//! What an evaluation is asked and what it answers: the scenario (where,
//! how long, at what energy price, under which caps), the result with its
//! fitness parts, and the per-step trace that the simulator and the
//! hardware worker both produce, so sim and real compare line by line.

use crate::catalogue::Caps;
use crate::environment::Environment;
use serde::{Deserialize, Serialize};

/// Longest trace a message may carry (an hour at 1 ms).
pub const MAX_TRACE_STEPS: usize = 3_600_000;

/// Light counts only from this time on, so the robot can settle (docs/model.md §6).
pub const LIGHT_FROM_SECONDS: f64 = 0.2;

/// The conditions of one evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub environment: Environment,
    /// Episode length T, s.
    pub episode_seconds: f64,
    /// Control period dt, s: the controller steps and light is sampled at this rate.
    pub control_period: f64,
    /// Energy cost c: the price of each radian a servo turns.
    pub energy_cost: f64,
    pub caps: Caps,
}

impl Default for Scenario {
    /// The paper's default for the energy experiments: moving light, 5 s,
    /// 50 ms, no energy cost, the lab inventory.
    fn default() -> Self {
        Scenario {
            environment: Environment::Moving,
            episode_seconds: 5.0,
            control_period: 0.05,
            energy_cost: 0.0,
            caps: Caps::inventory(),
        }
    }
}

/// A scenario that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("{field} is {value}; {expected}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("caps: {0}")]
    Caps(#[from] crate::catalogue::CapsError),
    #[error("scenario has no environment")]
    NoEnvironment,
}

impl Scenario {
    /// Number of control steps in an episode.
    pub fn steps(&self) -> usize {
        (self.episode_seconds / self.control_period).round() as usize
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let check = |field, value: f64, ok: bool, expected| {
            if ok {
                Ok(())
            } else {
                Err(ScenarioError::OutOfRange {
                    field,
                    value,
                    expected,
                })
            }
        };
        let e = self.episode_seconds;
        check(
            "episode_seconds",
            e,
            e.is_finite() && e > 0.0 && e <= 3600.0,
            "expected 0 < T ≤ 3600 s",
        )?;
        let dt = self.control_period;
        check(
            "control_period",
            dt,
            dt.is_finite() && dt >= 0.001 && dt <= e,
            "expected 1 ms ≤ dt ≤ T",
        )?;
        let c = self.energy_cost;
        check(
            "energy_cost",
            c,
            c.is_finite() && c >= 0.0,
            "expected a finite c ≥ 0",
        )?;
        self.caps.check()?;
        Ok(())
    }
}

/// How an evaluation ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum Status {
    /// The episode ran to its end.
    Ok,
    /// A connection was overloaded for too long and broke: fitness 0.
    Broken(String),
    /// The physics went non-finite or violent: fitness 0.
    Unstable(String),
    /// The evaluation could not be run at all (bad input, a crash contained): fitness 0.
    Failed(String),
}

impl Status {
    pub fn is_ok(&self) -> bool {
        matches!(self, Status::Ok)
    }

    pub fn name(&self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Broken(_) => "broken",
            Status::Unstable(_) => "unstable",
            Status::Failed(_) => "failed",
        }
    }

    pub fn reason(&self) -> Option<&str> {
        match self {
            Status::Ok => None,
            Status::Broken(r) | Status::Unstable(r) | Status::Failed(r) => Some(r),
        }
    }
}

/// The score of one robot in one scenario, part by part (docs/model.md §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub status: Status,
    /// light − c · energy / T; 0 unless the status is ok.
    pub fitness: f64,
    /// Σ_t Σ_panels (dt/T) · mean over rays of visible · max(0, cos).
    pub light: f64,
    /// Σ_t Σ_servos |Δθ| of the measured angles, rad.
    pub energy: f64,
    /// Mean over panels of Σ_t the angle between successive panel normals, rad.
    pub angular_movement: f64,
    /// Per control step, the angle the panels turned since the previous
    /// step (mean over panels), rad: the angular-movement trace.
    pub movement_trace: Vec<f64>,
}

impl Evaluation {
    /// A failed evaluation: fitness 0 and the reason.
    pub fn failed(status: Status) -> Self {
        Evaluation {
            status,
            fitness: 0.0,
            light: 0.0,
            energy: 0.0,
            angular_movement: 0.0,
            movement_trace: vec![],
        }
    }
}

/// One control step of a full trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceStep {
    pub step: usize,
    /// Time at which the state was measured, s.
    pub time: f64,
    pub light_position: [f64; 3],
    /// Joint targets set at this step, rad, one per servo (ID order).
    pub targets: Vec<f64>,
    /// Measured joint angles, rad.
    pub angles: Vec<f64>,
    /// Unit normal of each panel in the world.
    pub panel_normals: Vec<[f64; 3]>,
    /// Rays of each panel that reach the light (0-5).
    pub visible_rays: Vec<u8>,
}

/// A full trace: per control step, targets, angles, panel normals, rays.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    pub steps: Vec<TraceStep>,
}

impl Trace {
    /// Per servo, the RMS difference (rad) between this trace's measured
    /// angles and another's of the same robot, over the steps both have:
    /// sim against real.
    pub fn angle_rms(&self, other: &Trace) -> Vec<f64> {
        let width = |t: &Trace| t.steps.first().map_or(0, |s| s.angles.len());
        let servos = width(self).min(width(other));
        let steps = self.steps.len().min(other.steps.len());
        (0..servos)
            .map(|j| {
                let sum: f64 = (0..steps)
                    .map(|k| {
                        let a = self.steps[k].angles.get(j).copied().unwrap_or(f64::NAN);
                        let b = other.steps[k].angles.get(j).copied().unwrap_or(f64::NAN);
                        (a - b).powi(2)
                    })
                    .sum();
                if steps == 0 {
                    0.0
                } else {
                    (sum / steps as f64).sqrt()
                }
            })
            .collect()
    }

    /// The trace as CSV, one row per step, for pandas or R: `step, time,
    /// light_x..z`, then `target_<id>`, `angle_<id>` per servo and
    /// `normal_<p>_x..z`, `visible_<p>` per panel.
    pub fn to_csv(&self) -> String {
        let servos = self.steps.first().map_or(0, |s| s.angles.len());
        let panels = self.steps.first().map_or(0, |s| s.panel_normals.len());
        let mut out = String::from("step,time,light_x,light_y,light_z");
        for id in 1..=servos {
            out.push_str(&format!(",target_{id},angle_{id}"));
        }
        for p in 0..panels {
            out.push_str(&format!(
                ",normal_{p}_x,normal_{p}_y,normal_{p}_z,visible_{p}"
            ));
        }
        out.push('\n');
        for s in &self.steps {
            let [lx, ly, lz] = s.light_position;
            out.push_str(&format!("{},{},{lx},{ly},{lz}", s.step, s.time));
            for (t, a) in s.targets.iter().zip(&s.angles) {
                out.push_str(&format!(",{t},{a}"));
            }
            for (n, v) in s.panel_normals.iter().zip(&s.visible_rays) {
                out.push_str(&format!(",{},{},{},{v}", n[0], n[1], n[2]));
            }
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper_episode() {
        let s = Scenario::default();
        assert_eq!(s.steps(), 100);
        s.validate().unwrap();
    }

    #[test]
    fn bad_scenarios_are_named() {
        let s = Scenario {
            control_period: f64::NAN,
            ..Scenario::default()
        };
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("control_period")
        );
        let s = Scenario {
            energy_cost: -1.0,
            ..Scenario::default()
        };
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("energy_cost")
        );
    }

    #[test]
    fn angle_rms_is_per_servo_over_common_steps() {
        let step = |k: usize, angles: Vec<f64>| TraceStep {
            step: k,
            time: k as f64 * 0.05,
            light_position: [0.0, 0.0, 1.0],
            targets: angles.clone(),
            angles,
            panel_normals: vec![],
            visible_rays: vec![],
        };
        let a = Trace {
            steps: vec![step(0, vec![0.0, 1.0]), step(1, vec![0.0, 1.0])],
        };
        let b = Trace {
            steps: vec![
                step(0, vec![0.3, 1.0]),
                step(1, vec![-0.4, 1.0]),
                step(2, vec![9.0, 9.0]),
            ],
        };
        let rms = a.angle_rms(&b);
        assert!((rms[0] - (0.125f64).sqrt()).abs() < 1e-12);
        assert_eq!(rms[1], 0.0);
    }

    #[test]
    fn trace_csv_has_a_column_per_servo_and_panel() {
        let trace = Trace {
            steps: vec![TraceStep {
                step: 0,
                time: 0.0,
                light_position: [0.0, 0.0, 1.0],
                targets: vec![0.1, 0.2],
                angles: vec![0.0, 0.05],
                panel_normals: vec![[0.0, 0.0, 1.0]],
                visible_rays: vec![5],
            }],
        };
        let csv = trace.to_csv();
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        assert_eq!(header.split(',').count(), 5 + 4 + 4);
        assert!(header.contains("angle_2") && header.contains("visible_0"));
        assert_eq!(lines.next().unwrap().split(',').count(), 13);
    }
}
