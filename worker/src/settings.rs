//! The physics tunables in one `Copy` struct, with the defaults chosen by
//! measurement against a 1 ms reference (`cargo bench -p pulvinus-worker
//! --bench accuracy`; figures in the README and the doc below).

use serde::{Deserialize, Serialize};

/// How the simulator steps rapier inside each control period.
///
/// Defaults (see [`PhysicsSettings::default`] for the measurements behind
/// them): multibody joints, physics every 10 ms (5 substeps of a 50 ms
/// control step), 1 solver iteration, a force-based position motor of
/// stiffness 20 N·m/rad and damping 0.5 N·m·s/rad capped at 1.5 N·m, the
/// setpoint slewed at the servo's 5.236 rad/s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSettings {
    /// Physics step, s. The control period must be a whole multiple of it
    /// (it is rounded to the nearest whole number of substeps).
    pub physics_dt: f64,
    /// rapier's `num_solver_iterations`.
    pub solver_iterations: usize,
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
            physics_dt: 0.010,
            solver_iterations: 1,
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

    /// Physics steps per control period.
    pub fn substeps(&self, control_period: f64) -> u32 {
        ((control_period / self.physics_dt).round() as u32).max(1)
    }
}
