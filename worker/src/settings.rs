//! The physics tunables in one `Copy` struct, with the defaults chosen by
//! measurement against a 1 ms reference (`cargo bench -p pulvinus-worker
//! --bench accuracy`; figures in the README and the doc below).

use serde::{Deserialize, Serialize};

/// How the simulator steps rapier inside each control period.
///
/// The defaults were chosen with `cargo bench -p pulvinus-worker --bench
/// accuracy`, against the same scenarios at 1 ms and 4 solver iterations
/// (random robots at the paper's caps, random environments, their own
/// controllers; 300 robots, 1176 servos, 234 well-posed, on 2026-12-14):
///
/// | physics step / iterations | servo RMS p95 / max, well-posed robots | hinge gap max | ms per evaluation |
/// |---|---|---|---|
/// | 10 ms / 1 | 0.73° / 2.41° | 0 | 5.1 |
/// | 6.25 ms / 1 | 0.47° / 0.86° | 0 | 7.4 |
/// | **5 ms / 1** | **0.37° / 0.81°** | **0** | **9.0** |
/// | 5 ms / 2 | 0.24° / 0.59° | 0 | 14.2 |
///
/// (rapier's "iterations" are substeps of its soft-step solver; more of
/// them inside one 10 or 25 ms step are cheaper than shorter steps but,
/// on 60 robots less accurate: 10 ms / 2 reaches 1.1° max, 25 ms / 5 1.3°.)
/// 6.25 ms also meets the 1° bound, with a third more energy error (p95
/// 9.6 % against 7.0 %); 5 ms is what V-REP ran in the paper.
///
/// So: multibody joints (no drift by construction), physics every 5 ms
/// (10 substeps of the 50 ms control step, as V-REP ran the paper's), one
/// solver iteration, a force-based position motor of stiffness 20 N·m/rad
/// and damping 0.5 N·m·s/rad capped at 1.5 N·m, its setpoint slewed at the
/// servo's 5.236 rad/s. About a quarter of random robots are *not*
/// well-posed: a stalled servo pressing a module into the floor, or a heavy
/// arm at the torque limit that can fall either way. On those even the
/// 1 ms references at 4 and 16 iterations disagree (by up to 68°), so no
/// setting can match them; friction is the main driver (0 → ~1° p95), so
/// it is set to 0.5, a plausible value for printed plastic on a table, not
/// tuned for accuracy. `length_unit` 0.1 m scales rapier's contact
/// tolerances to robots 5-30 cm across (its default assumes 1 m bodies).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSettings {
    /// Physics step, s. The control period must be a whole multiple of it
    /// (it is rounded to the nearest whole number of substeps).
    pub physics_dt: f64,
    /// rapier's `num_solver_iterations`.
    pub solver_iterations: usize,
    /// rapier's `length_unit`: the scale its contact tolerances (allowed
    /// penetration, prediction distance) are multiples of, m.
    pub length_unit: f32,
    /// Natural frequency of rapier's soft contacts, Hz (its default is 30).
    pub contact_frequency: f32,
    /// Friction coefficient of every contact.
    pub friction: f32,
    /// Contacts between the robot and the floor, obstacles and itself; off
    /// only for studies (segments then pass through everything).
    pub contacts: bool,
    /// Motor stiffness, N·m/rad.
    pub stiffness: f32,
    /// Motor damping, N·m·s/rad.
    pub damping: f32,
    /// A body faster than this (m/s) marks the run unstable.
    pub max_linear_speed: f32,
    /// A body spinning faster than this (rad/s) marks the run unstable.
    pub max_angular_speed: f32,
    /// Most physics steps one evaluation may take.
    pub step_budget: u64,
}

impl Default for PhysicsSettings {
    fn default() -> Self {
        PhysicsSettings {
            physics_dt: 0.005,
            solver_iterations: 1,
            length_unit: 0.1,
            contact_frequency: 30.0,
            friction: 0.5,
            contacts: true,
            stiffness: 20.0,
            damping: 0.5,
            max_linear_speed: 20.0,
            max_angular_speed: 100.0,
            step_budget: 10_000_000,
        }
    }
}

impl PhysicsSettings {
    /// The fine reference the defaults are measured against: 1 ms steps,
    /// 4 solver iterations, the same motor.
    pub fn reference() -> Self {
        PhysicsSettings {
            physics_dt: 0.001,
            solver_iterations: 4,
            ..PhysicsSettings::default()
        }
    }

    /// Parses `key=value` pairs separated by commas, over the defaults:
    /// `dt` (ms), `it` (solver iterations), `unit` (length unit, m), `hz`
    /// (contact frequency), `mu` (friction), `k`, `d` (motor gains),
    /// `contacts` (0 or 1). For studies and benches.
    pub fn from_spec(spec: &str) -> Result<Self, String> {
        let mut s = PhysicsSettings::default();
        for pair in spec.split(',').filter(|p| !p.is_empty()) {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| format!("{pair:?} is not key=value"))?;
            let number: f64 = value
                .parse()
                .map_err(|_| format!("{key}: {value:?} is not a number"))?;
            match key {
                "dt" => s.physics_dt = number / 1000.0,
                "it" => s.solver_iterations = number as usize,
                "unit" => s.length_unit = number as f32,
                "hz" => s.contact_frequency = number as f32,
                "mu" => s.friction = number as f32,
                "k" => s.stiffness = number as f32,
                "d" => s.damping = number as f32,
                "contacts" => s.contacts = number != 0.0,
                _ => return Err(format!("unknown physics setting {key:?}")),
            }
        }
        Ok(s)
    }

    /// Physics steps per control period.
    pub fn substeps(&self, control_period: f64) -> u32 {
        ((control_period / self.physics_dt).round() as u32).max(1)
    }
}
