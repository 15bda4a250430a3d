//! The physics tunables in one `Copy` struct, with the defaults chosen by
//! measurement against independent references (MuJoCo at 0.1 ms and a
//! Lagrangian model; `cargo bench -p pulvinus-worker --bench accuracy`;
//! figures in docs/physics.md and the doc below).

use serde::{Deserialize, Serialize};

/// Which dynamics steps the robot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// rapier3d's multibody solver, with rapier's soft contacts: the engine
    /// of runs made before the core, kept for studies and as a reference.
    Rapier,
    /// The articulated core (`articulated.rs`): reduced coordinates, the
    /// servo solved implicitly in substeps, MuJoCo's soft contacts in
    /// joint space. The default: the most accurate against MuJoCo and the
    /// fastest (docs/physics.md).
    #[default]
    Core,
}

impl Engine {
    pub fn is_rapier(&self) -> bool {
        *self == Engine::Rapier
    }

    /// The engine of a stored configuration that names none: one written
    /// before the engine could be chosen, when every run was on rapier.
    pub fn unnamed() -> Engine {
        Engine::Rapier
    }

    pub fn name(self) -> &'static str {
        match self {
            Engine::Rapier => "rapier",
            Engine::Core => "core",
        }
    }
}

/// How the simulator steps the robot inside each control period (on the
/// articulated core by default, or rapier), and the servo model's gains.
///
/// **The default engine**, the articulated core at 5 ms steps with two
/// 2.5 ms servo substeps, against MuJoCo at 0.1 ms on the same 297 robots
/// (2026-12-22, `cargo bench -p pulvinus-worker --bench accuracy`), servo
/// RMS in degrees: touch nothing p95 / max 0.048 / 0.32, not chaotic
/// median / p95 0.003 / 0.12, chaotic 0.074 / 2.26, the saturated arm
/// 1.84 / 0.000, ρ light 0.9999, 2.64 ms per evaluation where rapier's
/// 5 ms step took 13.2 in the same run (docs/physics.md; `sub=5`, five
/// substeps, is closer still and costs about a third more). The table
/// below chose rapier's settings, which `engine=rapier` runs:
///
/// **The servo model** (docs/model.md): torque
/// τ = clamp(k·(s − θ) + d·(ṡ − θ̇), ±1.5 N·m) with k = [`stiffness`],
/// d = [`damping`], the setpoint s slewed at 5.236 rad/s. Nothing else acts
/// on a joint: rapier's own default multibody joint damping is set to 0
/// (`world.rs`), and the motor is aimed at the setpoint (`sim.rs`).
///
/// The defaults against MuJoCo at 0.1 ms, on 297 random robots at the
/// paper's caps in random environments (194 touch nothing but their base,
/// 68 are chaotic), servo RMS in degrees, on 2026-12-15:
///
/// | physics step / iterations | touch nothing: p95 / max | not chaotic: median / p95 | saturated arm vs Lagrangian: first 0.6 s / at rest | ρ light | ms per evaluation |
/// |---|---|---|---|---|---|
/// | **5 ms / 1** | **0.21 / 1.19** | **0.015 / 0.70** | **7.09 / 0.32** | 0.9997 | 11.6 |
/// | 5 ms / 2 | 0.14 / 0.55 | 0.061 / 0.40 | 5.63 / 0.10 | 0.9967 | 16.7 |
/// | 2.5 ms / 1 | 0.10 / 0.36 | 0.008 / 0.41 | 3.96 / 0.10 | 0.9997 | 20.8 |
/// | 1 ms / 1 | 0.04 / 0.32 | 0.004 / 0.35 | 1.73 / 0.018 | 0.9996 | 47.6 |
///
/// So: multibody joints (no drift by construction), physics every 5 ms
/// (10 substeps of the 50 ms control step, as V-REP ran the paper's), one
/// solver iteration. Freely moving robots are within a fraction of a degree
/// of MuJoCo and fitness ranks agree with it; a servo thrown past its
/// torque cap (the two-servo arm of `tests/simulation/references.rs`) is off by
/// several degrees for a few tenths of a second, the error of a
/// first-order step, which only 1 ms steps bring under 2°. Friction is
/// 0.5, a plausible value for printed plastic on a table. `length_unit`
/// 0.1 m scales rapier's contact tolerances to robots 5-30 cm across (its
/// default assumes 1 m bodies).
///
/// [`stiffness`]: PhysicsSettings::stiffness
/// [`damping`]: PhysicsSettings::damping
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
    /// Natural frequency of rapier's soft contacts, Hz (rapier's default is
    /// 30; at 30 the robot's 3 mm plates and 6 mm panels sank 1.5–4 mm into
    /// each other under a stalled servo, at 100 under 1 mm).
    pub contact_frequency: f32,
    /// Friction coefficient of every contact.
    pub friction: f32,
    /// Contacts between the robot and the floor, obstacles and itself; off
    /// only for studies (segments then pass through everything).
    pub contacts: bool,
    /// The servo model's stiffness k, N·m/rad.
    pub stiffness: f32,
    /// The servo model's damping d, N·m·s/rad (on ṡ − θ̇, inside the
    /// torque cap; there is no other joint damping).
    pub damping: f32,
    /// A body faster than this (m/s) marks the run unstable.
    pub max_linear_speed: f32,
    /// A body spinning faster than this (rad/s) marks the run unstable.
    pub max_angular_speed: f32,
    /// Most physics steps one evaluation may take.
    pub step_budget: u64,
    /// The dynamics. Left out of a stored configuration when rapier, and
    /// rapier when left out, so the configurations (and phenotype cache
    /// keys) of earlier runs stay valid and resume as they ran.
    #[serde(default = "Engine::unnamed", skip_serializing_if = "Engine::is_rapier")]
    pub engine: Engine,
    /// The core's servo substeps in each physics step; 0 means one per
    /// millisecond of it (5 at 5 ms), the count of runs stored before this
    /// setting existed, which resume with it. 2 by default: with a
    /// saturated servo's angle integrated by the trapezoid, 2 substeps err
    /// less on the saturated arm than 5 did before (docs/physics.md).
    /// rapier ignores it.
    #[serde(default)]
    pub servo_substeps: u32,
}

impl Default for PhysicsSettings {
    fn default() -> Self {
        PhysicsSettings {
            physics_dt: 0.005,
            solver_iterations: 1,
            length_unit: 0.1,
            contact_frequency: 100.0,
            friction: 0.5,
            contacts: true,
            stiffness: 20.0,
            damping: 0.5,
            max_linear_speed: 20.0,
            max_angular_speed: 100.0,
            step_budget: 10_000_000,
            engine: Engine::Core,
            servo_substeps: DEFAULT_SERVO_SUBSTEPS,
        }
    }
}

/// The core's servo substeps per physics step by default (2.5 ms each at
/// the default 5 ms step).
pub const DEFAULT_SERVO_SUBSTEPS: u32 = 2;

impl PhysicsSettings {
    /// rapier's own fine setting: 1 ms steps, 4 solver iterations, the same
    /// motor. (The independent references are MuJoCo and the Lagrangian
    /// model of the tests; this one tells chaotic robots apart.)
    pub fn reference() -> Self {
        PhysicsSettings {
            physics_dt: 0.001,
            solver_iterations: 4,
            ..PhysicsSettings::rapier()
        }
    }

    /// The default settings on rapier's multibodies (the engine of runs
    /// before the core).
    pub fn rapier() -> Self {
        PhysicsSettings {
            engine: Engine::Rapier,
            ..PhysicsSettings::default()
        }
    }

    /// Parses `key=value` pairs separated by commas, over the defaults:
    /// `dt` (ms), `it` (solver iterations), `unit` (length unit, m), `hz`
    /// (contact frequency), `mu` (friction), `k`, `d` (motor gains),
    /// `contacts` (0 or 1), `engine` (`rapier` or `core`), `sub` (the
    /// core's servo substeps per step; 0: one per ms). For studies and
    /// benches.
    pub fn from_spec(spec: &str) -> Result<Self, String> {
        let mut s = PhysicsSettings::default();
        for pair in spec.split(',').filter(|p| !p.is_empty()) {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| format!("{pair:?} is not key=value"))?;
            if key == "engine" {
                s.engine = match value {
                    "rapier" => Engine::Rapier,
                    "core" => Engine::Core,
                    _ => return Err(format!("engine: {value:?} is not rapier or core")),
                };
                continue;
            }
            let number: f64 = value
                .parse()
                .map_err(|_| format!("{key}: {value:?} is not a number"))?;
            let whole = |number: f64| {
                if number.fract() == 0.0 && (0.0..=1e9).contains(&number) {
                    Ok(number as usize)
                } else {
                    Err(format!("{key}: {value:?} is not a whole number"))
                }
            };
            match key {
                "dt" => s.physics_dt = number / 1000.0,
                "it" => s.solver_iterations = whole(number)?,
                "unit" => s.length_unit = number as f32,
                "hz" => s.contact_frequency = number as f32,
                "mu" => s.friction = number as f32,
                "k" => s.stiffness = number as f32,
                "d" => s.damping = number as f32,
                "contacts" => s.contacts = number != 0.0,
                "sub" => {
                    s.servo_substeps = u32::try_from(whole(number)?)
                        .map_err(|_| format!("sub: {value:?} is too large"))?
                }
                _ => {
                    return Err(format!(
                        "unknown physics setting {key:?} (known: dt, it, unit, hz, mu, k, d, contacts, engine, sub)"
                    ));
                }
            }
        }
        s.validate()?;
        Ok(s)
    }

    /// Checks every setting, naming the first out of range: the same checks
    /// for `--physics` on the command line and for settings off the wire.
    pub fn validate(&self) -> Result<(), String> {
        let dt = self.physics_dt;
        if !(dt.is_finite() && (1e-5..=0.05).contains(&dt)) {
            return Err(format!(
                "physics.physics_dt is {dt} s; expected 0.01 ms to 50 ms"
            ));
        }
        let positive = [
            ("length_unit", self.length_unit as f64),
            ("contact_frequency", self.contact_frequency as f64),
            ("max_linear_speed", self.max_linear_speed as f64),
            ("max_angular_speed", self.max_angular_speed as f64),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "physics.{name} is {v}; it must be a positive number"
                ));
            }
        }
        for (name, v) in [
            ("friction", self.friction),
            ("stiffness", self.stiffness),
            ("damping", self.damping),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("physics.{name} is {v}; it must be a number ≥ 0"));
            }
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(format!(
                "physics.solver_iterations is {}; expected 1-64",
                self.solver_iterations
            ));
        }
        if self.servo_substeps > 1000 {
            return Err(format!(
                "physics.servo_substeps is {}; expected 0 (one per ms) to 1000",
                self.servo_substeps
            ));
        }
        if self.step_budget == 0 {
            return Err("physics.step_budget is 0; it must be at least 1".into());
        }
        Ok(())
    }

    /// Servo substeps of the core in one physics step: `servo_substeps`,
    /// or one per millisecond when it is 0.
    pub fn core_substeps(&self) -> usize {
        if self.servo_substeps > 0 {
            return self.servo_substeps as usize;
        }
        ((self.physics_dt / 0.001).round() as usize).max(1)
    }

    /// Physics steps per control period.
    pub fn substeps(&self, control_period: f64) -> u32 {
        ((control_period / self.physics_dt).round() as u32).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_and_the_reference_are_valid() {
        PhysicsSettings::default().validate().unwrap();
        PhysicsSettings::reference().validate().unwrap();
        assert_eq!(
            PhysicsSettings::from_spec("dt=1,it=2").unwrap(),
            PhysicsSettings {
                physics_dt: 0.001,
                solver_iterations: 2,
                ..PhysicsSettings::default()
            }
        );
        assert_eq!(PhysicsSettings::default().engine, Engine::Core);
        assert_eq!(PhysicsSettings::default().core_substeps(), 2);
        let five = PhysicsSettings::from_spec("sub=5").unwrap();
        assert_eq!(five.core_substeps(), 5);
        // 0, what configurations stored before the setting carry: one per ms.
        let legacy = PhysicsSettings::from_spec("sub=0,dt=10").unwrap();
        assert_eq!(legacy.core_substeps(), 10);
        assert_eq!(
            PhysicsSettings::from_spec("engine=rapier").unwrap(),
            PhysicsSettings::rapier()
        );
        assert_eq!(PhysicsSettings::reference().engine, Engine::Rapier);
    }

    /// A run stored before the engine existed keeps its configuration and
    /// its phenotype cache keys (which hash the serialised settings), and
    /// resumes on rapier, as it ran; the default (the core) is named.
    #[test]
    fn rapier_settings_serialise_as_before_the_engine_existed() {
        let json = serde_json::to_string(&PhysicsSettings::rapier()).unwrap();
        assert!(!json.contains("engine"), "{json}");
        let back: PhysicsSettings = serde_json::from_str(&json).unwrap();
        assert_eq!(back, PhysicsSettings::rapier());
        let core = PhysicsSettings::default();
        let json = serde_json::to_string(&core).unwrap();
        assert!(json.contains(r#""engine":"core""#), "{json}");
        assert_eq!(
            serde_json::from_str::<PhysicsSettings>(&json).unwrap(),
            core
        );
        // A configuration stored before the substeps were a setting keeps
        // the one per ms it ran with.
        let mut old: serde_json::Value = serde_json::from_str(&json).unwrap();
        old.as_object_mut()
            .unwrap()
            .remove("servo_substeps")
            .unwrap();
        let old: PhysicsSettings = serde_json::from_value(old).unwrap();
        assert_eq!((old.servo_substeps, old.core_substeps()), (0, 5));
    }

    /// Found by review: `--physics dt=-1`, `dt=nan`, `it=0` were accepted
    /// and `it=100000000` ran for ever; the wire decoder refused them.
    #[test]
    fn a_spec_goes_through_the_same_checks_as_the_wire() {
        for (spec, says) in [
            ("dt=-1", "physics_dt"),
            ("dt=nan", "physics_dt"),
            ("dt=0", "physics_dt"),
            ("dt=1e9", "physics_dt"),
            ("it=0", "solver_iterations"),
            ("it=100000000", "solver_iterations"),
            ("it=2.5", "whole number"),
            ("mu=-0.5", "friction"),
            ("k=inf", "stiffness"),
            ("unit=0", "length_unit"),
            ("warp=9", "unknown physics setting"),
            ("engine=mujoco", "not rapier or core"),
            ("sub=1.5", "whole number"),
            ("sub=2000", "servo_substeps"),
            ("dt", "not key=value"),
        ] {
            let e = PhysicsSettings::from_spec(spec).unwrap_err();
            assert!(e.contains(says), "{spec}: {e}");
        }
    }
}
