//! The evaluator: a body plan, its controllers and a scenario in; light,
//! energy, angular movement, fitness (and on request a full trace) out.
//!
//! Each control step k (t = k·dt) first measures (joint angles, panel
//! normals, rays toward the light), then steps the controllers and sets the
//! new joint targets, then advances the physics by one control period in
//! substeps. Light counts from t = 0.2 s: for a 5 s episode at 50 ms that is
//! steps 4-99, so an unoccluded panel facing the light earns
//! (1 − 0.2/5)·cos = 0.96·cos.
//!
//! Failures never panic and never hang: the step count is bounded by the
//! settings' budget; a panic inside rapier (it has one on NaN) is caught and
//! reported; a quarantined (non-finite) body, a speed beyond the bounds or a
//! non-finite angle ends the run as `unstable`; an overloaded connection as
//! `broken`. Each scores 0.

use crate::settings::{Engine, PhysicsSettings};
use crate::world::{ColliderLayout, MultibodyLayout, RobotWorld, point3};
use nalgebra::{Point3, Quaternion, UnitQuaternion};
use pulvinus_common::BodyPlan;
use pulvinus_common::controller::Controller;
use pulvinus_common::light::Scorer;
use pulvinus_common::scenario::{Evaluation, Scenario, Status, Trace, TraceStep};
use rapier3d::prelude::*;
use std::time::{Duration, Instant};

/// A connection loaded past this force (N) ...
pub const BREAK_FORCE: f32 = 80_000.0;
/// ... or this torque (N·m) ...
pub const BREAK_TORQUE: f32 = 10_000.0;
/// ... for this many consecutive physics steps breaks (docs/model.md §1).
pub const BREAK_STEPS: u32 = 100;

/// What to produce besides the evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// Record a full per-step trace.
    pub trace: bool,
    /// Keep the hinges' angles after every physics step
    /// ([`Outcome::step_angles`]).
    pub every_step: bool,
}

impl RunOptions {
    /// With the full per-step trace.
    pub fn traced() -> RunOptions {
        RunOptions {
            trace: true,
            ..RunOptions::default()
        }
    }
}

/// Where the time of one evaluation went.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timing {
    pub build: Duration,
    pub physics: Duration,
    pub rays: Duration,
    pub control: Duration,
    pub total: Duration,
    pub physics_steps: u64,
    pub rays_cast: u64,
}

impl std::ops::AddAssign for Timing {
    fn add_assign(&mut self, o: Timing) {
        self.build += o.build;
        self.physics += o.physics;
        self.rays += o.rays;
        self.control += o.control;
        self.total += o.total;
        self.physics_steps += o.physics_steps;
        self.rays_cast += o.rays_cast;
    }
}

/// An evaluation with its optional trace and its timing.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub evaluation: Evaluation,
    pub trace: Option<Trace>,
    pub timing: Timing,
    /// Largest hinge gap seen at a control step, m (0 for multibody joints
    /// up to round-off); for the accuracy study.
    pub max_joint_gap: f32,
    /// Physics steps after which some contact pair (robot and floor,
    /// obstacle or itself) touched; counted only with a trace. A robot with
    /// none touches nothing but its base, and contact-free references
    /// (MuJoCo without contacts, the Lagrangian chain) then apply.
    pub contact_steps: u64,
    /// The hinges' angles after every physics step, rad; empty unless
    /// [`RunOptions::every_step`].
    pub step_angles: Vec<Vec<f64>>,
}

/// Evaluates a body plan in a scenario with the given physics.
pub fn evaluate(plan: &BodyPlan, scenario: &Scenario, settings: &PhysicsSettings) -> Evaluation {
    run(plan, scenario, settings, RunOptions::default()).evaluation
}

/// Evaluates, with a trace if asked, containing any panic of the engine.
pub fn run(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    options: RunOptions,
) -> Outcome {
    run_built(plan, scenario, settings, options, Construction::default())
}

/// How the world is built and stepped. Every choice gives the same motion
/// (to round-off, which only chaotic robots amplify); the defaults cost
/// rapier less work, the others are kept to test that.
#[derive(Clone, Copy, Debug)]
struct Construction {
    layout: MultibodyLayout,
    colliders: ColliderLayout,
    /// Give rapier a servo's ±90° limit constraint only for the steps in
    /// which it can act (see `RobotWorld::arm_limit`; with one solver
    /// iteration only).
    limits_only_near: bool,
}

impl Default for Construction {
    fn default() -> Self {
        Construction {
            layout: MultibodyLayout::PerBaseBranch,
            colliders: ColliderLayout::Compound,
            limits_only_near: true,
        }
    }
}

fn run_built(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    options: RunOptions,
    construction: Construction,
) -> Outcome {
    let failed = |status| Outcome {
        evaluation: Evaluation::failed(status),
        trace: None,
        timing: Timing::default(),
        max_joint_gap: 0.0,
        contact_steps: 0,
        step_angles: Vec::new(),
    };
    if let Err(e) = scenario.validate() {
        return failed(Status::Failed(format!("invalid scenario: {e}")));
    }
    let substeps = settings.substeps(scenario.control_period) as u64;
    let steps = scenario.steps() as u64;
    if steps.saturating_mul(substeps) > settings.step_budget {
        return failed(Status::Failed(format!(
            "episode needs {} physics steps, over the budget of {}",
            steps * substeps,
            settings.step_budget
        )));
    }
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match settings.engine {
        Engine::Rapier => Episode::new(plan, scenario, settings, options, construction).run(),
        Engine::Core => core_episode(plan, scenario, settings, options),
    })) {
        Ok(outcome) => outcome,
        Err(panic) => {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            failed(Status::Unstable(format!(
                "physics engine panicked: {message}"
            )))
        }
    }
}

/// An episode on the articulated core, as an [`Outcome`].
fn core_episode(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    options: RunOptions,
) -> Outcome {
    let start = Instant::now();
    let episode = if options.every_step {
        crate::articulated::recorded_episode(plan, scenario, settings)
    } else {
        crate::articulated::episode(plan, scenario, settings)
    };
    let (evaluation, trace, contact_steps, step_angles) = match episode {
        Ok(o) => (o.evaluation, Some(o.trace), o.contact_steps, o.step_angles),
        Err(e) => (
            Evaluation::failed(Status::Failed(format!(
                "the articulated core cannot simulate this robot: {e}; use engine=rapier"
            ))),
            None,
            0,
            Vec::new(),
        ),
    };
    let total = start.elapsed();
    Outcome {
        evaluation,
        trace: trace.filter(|_| options.trace),
        timing: Timing {
            physics: total,
            total,
            physics_steps: scenario.steps() as u64
                * settings.substeps(scenario.control_period) as u64,
            ..Timing::default()
        },
        max_joint_gap: 0.0,
        contact_steps,
        step_angles,
    }
}

/// Steps the same world as [`run`] would build, the same number of times,
/// with the motors left at rest and nothing else: the bare cost of rapier's
/// `step()`, against which the benchmark sets a whole evaluation.
pub fn bare_physics(plan: &BodyPlan, scenario: &Scenario, settings: &PhysicsSettings) -> Duration {
    let substeps = settings.substeps(scenario.control_period);
    let construction = Construction::default();
    let mut robot = RobotWorld::build(
        plan,
        settings,
        scenario.control_period / substeps as f64,
        construction.layout,
        construction.colliders,
    );
    let start = Instant::now();
    for _ in 0..scenario.steps() as u64 * substeps as u64 {
        robot.world.step_with_events(&robot.hooks, &());
    }
    start.elapsed()
}

/// A rapier episode in its stages, like rapier's own pipeline: each control
/// step k [`measure`](Episode::measure)s the robot, casts its panels' rays
/// toward the light ([`expose`](Episode::expose)), scores what was measured
/// (the shared [`Scorer`]), steps the controllers
/// ([`control`](Episode::control)) and advances the physics one control
/// period in substeps, watching for instability and overload
/// ([`advance`](Episode::advance)).
struct Episode<'a> {
    plan: &'a BodyPlan,
    scenario: &'a Scenario,
    settings: &'a PhysicsSettings,
    options: RunOptions,
    limits_only_near: bool,
    robot: RobotWorld,
    controllers: Vec<Controller>,
    timing: Timing,
    gravity: Vector,
    subtrees: Vec<Vec<usize>>,
    forces: Vec<Vector>,
    centres: Vec<Vector>,
    /// Physics substeps per control step, and their length h, s.
    substeps: u32,
    h: f32,
    /// Per servo: the furthest its setpoint moves in one substep.
    max_step: Vec<f32>,
    /// Per servo: the servo model's setpoint, chasing the target at most
    /// `max_step` a substep.
    setpoints: Vec<f32>,
    /// The segments' velocities before and after the last substep.
    previous_velocities: Vec<(Vector, Vector)>,
    velocities: Vec<(Vector, Vector)>,
    /// Per connection (servos, then the base), consecutive overloaded steps.
    overload: Vec<u32>,
    max_gap: f32,
    contact_steps: u64,
    step_angles: Vec<Vec<f64>>,
}

/// What one control step measures of the robot.
struct Measurement {
    /// Joint angles, rad, as the servos would report them.
    angles: Vec<f64>,
    /// Each segment's pose.
    poses: Vec<Pose>,
    /// Each panel's normal, for its rays.
    normals: Vec<Vector>,
    /// The same normals in f64, for the angular movement and the trace.
    normals_f64: Vec<[f64; 3]>,
}

impl<'a> Episode<'a> {
    fn new(
        plan: &'a BodyPlan,
        scenario: &'a Scenario,
        settings: &'a PhysicsSettings,
        options: RunOptions,
        construction: Construction,
    ) -> Self {
        let start = Instant::now();
        let substeps = settings.substeps(scenario.control_period);
        let physics_dt = scenario.control_period / substeps as f64;
        let robot = RobotWorld::build(
            plan,
            settings,
            physics_dt,
            construction.layout,
            construction.colliders,
        );
        let controllers = plan
            .joints
            .iter()
            .map(|j| Controller::new(&j.controller, scenario.control_period))
            .collect();
        let timing = Timing {
            build: start.elapsed(),
            ..Timing::default()
        };
        let gravity = robot.world.gravity;
        let n = plan.segments.len();
        let h = physics_dt as f32;
        let servos = plan.joints.len();
        let mut episode = Episode {
            plan,
            scenario,
            settings,
            options,
            // With more solver iterations rapier rebuilds the limit
            // constraint inside the step, from positions the step has
            // already moved: there a limit may act that was out of reach at
            // the start, so it stays on.
            limits_only_near: construction.limits_only_near && settings.solver_iterations == 1,
            robot,
            controllers,
            timing,
            gravity,
            subtrees: subtrees(plan),
            forces: vec![Vector::ZERO; n],
            centres: vec![Vector::ZERO; n],
            substeps,
            h,
            max_step: plan.joints.iter().map(|j| j.max_speed as f32 * h).collect(),
            setpoints: vec![0.0; servos],
            previous_velocities: Vec::new(),
            velocities: Vec::new(),
            overload: vec![0; servos + 1],
            max_gap: 0.0,
            contact_steps: 0,
            step_angles: Vec::new(),
        };
        let mut at_rest = Vec::new();
        episode.read_velocities(&mut at_rest);
        episode.previous_velocities = at_rest;
        episode
    }

    fn run(mut self) -> Outcome {
        let start = Instant::now();
        let scenario = self.scenario;
        let steps = scenario.steps();
        let servos = self.plan.joints.len();
        let mut scorer = Scorer::new(scenario, self.plan);
        let mut targets = vec![0.0f32; servos];
        let mut trace = self.options.trace.then(|| Trace {
            steps: Vec::with_capacity(steps),
        });
        let mut status = Status::Ok;
        for k in 0..steps {
            let t = k as f64 * scenario.control_period;
            let measured = match self.measure(t) {
                Ok(m) => m,
                Err(why) => {
                    status = why;
                    break;
                }
            };
            let light_position = scenario
                .environment
                .light_position(t, scenario.episode_seconds);
            let cast = scorer.counts_light(k) || trace.is_some();
            let (visible_rays, harvest) = self.expose(&measured, &light_position, cast);
            scorer.step(k, &measured.angles, &measured.normals_f64, &harvest);
            self.control(&mut targets);
            if let Some(trace) = trace.as_mut() {
                trace.steps.push(TraceStep {
                    step: k,
                    time: t,
                    light_position: [light_position.x, light_position.y, light_position.z],
                    targets: targets.iter().map(|&x| x as f64).collect(),
                    angles: measured.angles,
                    panel_normals: measured.normals_f64,
                    visible_rays,
                });
            }
            if let Err(why) = self.advance(t, &targets, trace.is_some()) {
                status = why;
                break;
            }
        }
        self.timing.total = self.timing.build + start.elapsed();
        Outcome {
            evaluation: scorer.finish(status),
            trace,
            timing: self.timing,
            max_joint_gap: self.max_gap,
            contact_steps: self.contact_steps,
            step_angles: self.step_angles,
        }
    }

    /// Measures the robot at time `t`: its joint angles, segment poses and
    /// panel normals. A non-finite angle is `unstable`.
    fn measure(&mut self, t: f64) -> Result<Measurement, Status> {
        let servos = self.plan.joints.len();
        let angles: Vec<f32> = (0..servos).map(|j| self.robot.angle(j)).collect();
        if let Some(j) = angles.iter().position(|a| !a.is_finite()) {
            return Err(Status::Unstable(format!(
                "servo {} angle is not finite at t = {t:.2} s",
                j + 1
            )));
        }
        for j in 0..servos {
            self.max_gap = self.max_gap.max(self.robot.joint_gap(j));
        }
        let poses: Vec<Pose> = (0..self.robot.bodies.len())
            .map(|s| self.robot.body_pose(s))
            .collect();
        let normals = self
            .robot
            .panels
            .iter()
            .map(|p| poses[p.segment].rotation * p.normal)
            .collect();
        let normals_f64 = self
            .robot
            .panels
            .iter()
            .map(|p| {
                let n = rotation_f64(&poses[p.segment]) * p.normal_f64;
                [n.x, n.y, n.z]
            })
            .collect();
        Ok(Measurement {
            angles: angles.iter().map(|&a| a as f64).collect(),
            poses,
            normals,
            normals_f64,
        })
    }

    /// Casts each panel's rays toward the light at `light_position` (when
    /// `cast`; otherwise nothing is seen): per panel, the rays that reach
    /// it and its harvest, the mean over its rays of visible · cos.
    fn expose(
        &mut self,
        measured: &Measurement,
        light_position: &Point3<f64>,
        cast: bool,
    ) -> (Vec<u8>, Vec<f64>) {
        let panels = self.robot.panels.len();
        let mut visible_rays = vec![0u8; panels];
        let mut harvest = vec![0.0f64; panels];
        if !cast {
            return (visible_rays, harvest);
        }
        let ray_start = Instant::now();
        let lamp = point3(light_position);
        let pipeline = self
            .robot
            .world
            .query_pipeline_with_filter(QueryFilter::default().exclude_collider(self.robot.floor));
        for (p, panel) in self.robot.panels.iter().enumerate() {
            let pose = &measured.poses[panel.segment];
            let normal = measured.normals[p];
            let mut sum = 0.0f64;
            for origin in &panel.ray_origins {
                let from = pose.transform_point(*origin);
                let to_light = lamp - from;
                let distance = to_light.length();
                let direction = to_light / distance;
                let cos = normal.dot(direction);
                if cos <= 0.0 || distance <= 0.0 {
                    continue;
                }
                self.timing.rays_cast += 1;
                if pipeline
                    .cast_ray(&Ray::new(from, direction), distance, true)
                    .is_none()
                {
                    visible_rays[p] += 1;
                    sum += cos as f64;
                }
            }
            harvest[p] = sum / panel.ray_origins.len() as f64;
        }
        self.timing.rays += ray_start.elapsed();
        (visible_rays, harvest)
    }

    /// Steps every servo's controller: the new joint targets.
    fn control(&mut self, targets: &mut [f32]) {
        let control_start = Instant::now();
        for (j, c) in self.controllers.iter_mut().enumerate() {
            targets[j] = self.plan.joints[j].target_angle(c.step()) as f32;
        }
        self.timing.control += control_start.elapsed();
    }

    /// Advances the physics one control period from `t` toward `targets`,
    /// in substeps: each moves the servos' setpoints (the servo model),
    /// steps the world and watches it. A body gone non-finite or too fast
    /// is `unstable`, an overloaded connection `broken`. With `count_contacts`
    /// the substeps with a contact are counted.
    fn advance(&mut self, t: f64, targets: &[f32], count_contacts: bool) -> Result<(), Status> {
        let physics_start = Instant::now();
        let h = self.h;
        let result = (|| {
            for _ in 0..self.substeps {
                for (j, &target) in targets.iter().enumerate() {
                    let setpoint = self.setpoints[j];
                    let next =
                        setpoint + (target - setpoint).clamp(-self.max_step[j], self.max_step[j]);
                    let velocity = (next - setpoint) / h;
                    // rapier's force-based motor is implicit: it pulls the
                    // end-of-step angle toward position + h·velocity. So it
                    // is handed the setpoint at the start of the step, and
                    // aims at `next`, where the setpoint is at the step's end
                    // (handed `next`, it ran one step, ~1.5° at full speed,
                    // ahead of the servo model).
                    self.robot.set_motor(j, setpoint, velocity, self.settings);
                    self.setpoints[j] = next;
                    if self.limits_only_near {
                        self.robot.arm_limit(j, velocity, h);
                    }
                }
                self.robot.world.step_with_events(&self.robot.hooks, &());
                self.robot.resync_multibody_poses();
                self.timing.physics_steps += 1;
                if self.options.every_step {
                    let angles = (0..targets.len()).map(|j| f64::from(self.robot.angle(j)));
                    self.step_angles.push(angles.collect());
                }
                if count_contacts
                    && self
                        .robot
                        .world
                        .contact_pairs()
                        .any(|pair| self.robot.touching(pair))
                {
                    self.contact_steps += 1;
                }
                if !self.robot.world.quarantine().is_empty() {
                    return Err(Status::Unstable(format!(
                        "a body went non-finite at t = {t:.2} s"
                    )));
                }
                if let Some(problem) = self.speed_problem() {
                    return Err(Status::Unstable(format!("{problem} at t = {t:.2} s")));
                }
                let mut velocities = std::mem::take(&mut self.velocities);
                self.read_velocities(&mut velocities);
                let previous = std::mem::take(&mut self.previous_velocities);
                let broken = self.watch_connections(&previous, &velocities, h);
                self.previous_velocities = velocities;
                self.velocities = previous;
                if let Some(broken) = broken {
                    return Err(Status::Broken(format!("{broken} at t = {t:.2} s")));
                }
            }
            Ok(())
        })();
        self.timing.physics += physics_start.elapsed();
        result
    }

    fn read_velocities(&self, out: &mut Vec<(Vector, Vector)>) {
        out.clear();
        out.extend(self.robot.bodies.iter().map(|&b| {
            let body = &self.robot.world.bodies[b];
            (body.linvel(), body.angvel())
        }));
    }

    fn speed_problem(&self) -> Option<String> {
        for (s, &b) in self.robot.bodies.iter().enumerate().skip(1) {
            let body = &self.robot.world.bodies[b];
            let (v, w) = (body.linvel().length(), body.angvel().length());
            if !(v.is_finite() && w.is_finite()) {
                return Some(format!("segment {s} has a non-finite velocity"));
            }
            if v > self.settings.max_linear_speed {
                return Some(format!("segment {s} moved at {v:.1} m/s"));
            }
            if w > self.settings.max_angular_speed {
                return Some(format!("segment {s} spun at {w:.1} rad/s"));
            }
        }
        None
    }

    /// The load each connection carries, from the momentum change of what
    /// hangs on it: the force on a servo's hinge is Σ m(a − g) over its
    /// subtree, the torque the moment of those forces about the hinge. The
    /// last counter is the base connection, carrying the whole robot.
    fn watch_connections(
        &mut self,
        before: &[(Vector, Vector)],
        after: &[(Vector, Vector)],
        h: f32,
    ) -> Option<String> {
        let overload = &mut self.overload;
        let n = self.robot.bodies.len();
        for s in 1..n {
            let body = &self.robot.world.bodies[self.robot.bodies[s]];
            let acceleration = (after[s].0 - before[s].0) / h;
            self.forces[s] = body.mass() * (acceleration - self.gravity);
            self.centres[s] = body.center_of_mass();
        }
        for (j, joint) in self.robot.joints.iter().enumerate() {
            let anchor = self
                .robot
                .body_pose(joint.parent_segment)
                .transform_point(joint.anchor_in_parent);
            let mut force = Vector::ZERO;
            let mut torque = Vector::ZERO;
            for &s in &self.subtrees[joint.child_segment] {
                force += self.forces[s];
                torque += (self.centres[s] - anchor).cross(self.forces[s]);
            }
            let over = force.length() > BREAK_FORCE || torque.length() > BREAK_TORQUE;
            overload[j] = if over { overload[j] + 1 } else { 0 };
            if overload[j] >= BREAK_STEPS {
                return Some(format!(
                    "servo {} connection overloaded for {BREAK_STEPS} steps",
                    j + 1
                ));
            }
        }
        let base_force: Vector = self.forces[1..].iter().copied().sum();
        let last = overload.len() - 1;
        overload[last] = if base_force.length() > BREAK_FORCE {
            overload[last] + 1
        } else {
            0
        };
        if overload[last] >= BREAK_STEPS {
            return Some("base connection overloaded".into());
        }
        None
    }
}

/// A body's rotation in f64 (each f32 component exactly), renormalised.
fn rotation_f64(pose: &Pose) -> UnitQuaternion<f64> {
    let q = pose.rotation;
    UnitQuaternion::from_quaternion(Quaternion::new(
        q.w as f64, q.x as f64, q.y as f64, q.z as f64,
    ))
}

/// For each segment, the segments of its subtree (itself included).
fn subtrees(plan: &BodyPlan) -> Vec<Vec<usize>> {
    let n = plan.segments.len();
    let mut out: Vec<Vec<usize>> = (0..n).map(|s| vec![s]).collect();
    for s in (1..n).rev() {
        if let Some(p) = plan.segments[s].parent {
            let below = out[s].clone();
            out[p].extend(below);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::catalogue::Caps;
    use pulvinus_common::genome::DEFAULT_LAYOUT;
    use pulvinus_common::{Environment, SeededRng, Variation, develop};
    use rand::SeedableRng;

    /// Random robots with servos at the paper's caps, cycling through the
    /// four environments, each in its scenario (energy cost 0.1).
    fn random_robots(seed: u64) -> impl Iterator<Item = (BodyPlan, Scenario)> {
        let v = Variation::default();
        let mut rng = SeededRng::seed_from_u64(seed);
        let environments = [
            Environment::Stationary,
            Environment::Constrained,
            Environment::Blocked,
            Environment::Moving,
        ];
        (0..).filter_map(move |i| {
            let environment = environments[i % 4];
            let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
            let plan = develop(&g, environment, &Caps::inventory()).unwrap();
            let scenario = Scenario {
                environment,
                energy_cost: 0.1,
                ..Scenario::default()
            };
            (!plan.joints.is_empty()).then_some((plan, scenario))
        })
    }

    /// The same robot evaluated as built by default and by `other`, with traces.
    fn both_ways(plan: &BodyPlan, scenario: &Scenario, other: Construction) -> (Outcome, Outcome) {
        let settings = PhysicsSettings::rapier();
        let options = RunOptions::traced();
        (
            run_built(plan, scenario, &settings, options, Construction::default()),
            run_built(plan, scenario, &settings, options, other),
        )
    }

    /// Limits handed to rapier only near them give the same bits as limits
    /// always on, on robots that drive their servos into the limits.
    #[test]
    fn limits_only_near_them_change_no_bit() {
        let always_on = Construction {
            limits_only_near: false,
            ..Construction::default()
        };
        let (mut robots, mut at_limit) = (0, 0);
        for (plan, scenario) in random_robots(11) {
            let (near, always) = both_ways(&plan, &scenario, always_on);
            robots += 1;
            assert_eq!(near.evaluation, always.evaluation, "robot {robots}");
            assert_eq!(near.trace, always.trace, "robot {robots}");
            let limit = plan.joints[0].upper_limit;
            if near.trace.unwrap().steps.iter().any(|step| {
                step.angles
                    .iter()
                    .any(|a| a.abs() > limit - 0.5f64.to_radians())
            }) {
                at_limit += 1;
            }
            if at_limit == 6 {
                return;
            }
            // Most random servos lag their targets (the motor's back-EMF
            // takes torque as they speed up), and few reach ±90°.
            assert!(
                robots < 600,
                "only {at_limit} of {robots} robots reached a limit"
            );
        }
    }

    /// Largest difference of any servo angle at any control step, rad.
    fn largest_angle_difference(a: &Outcome, b: &Outcome) -> f64 {
        let (a, b) = (a.trace.as_ref().unwrap(), b.trace.as_ref().unwrap());
        assert_eq!(a.steps.len(), b.steps.len());
        a.steps
            .iter()
            .zip(&b.steps)
            .flat_map(|(x, y)| x.angles.iter().zip(&y.angles).map(|(p, q)| (p - q).abs()))
            .fold(0.0, f64::max)
    }

    /// Whether two ways of building the same robot gave the same motion
    /// (every angle within 0.01°). If not, the robot must be chaotic: its
    /// two fine references (4 and 16 solver iterations, as in the accuracy
    /// bench) disagree by more than 0.1° and by more than a tenth of the
    /// difference found, so the difference is the robot's, not the build's.
    fn alike_or_chaotic(plan: &BodyPlan, scenario: &Scenario, a: &Outcome, b: &Outcome) -> bool {
        assert_eq!(a.evaluation.status, b.evaluation.status);
        let difference = largest_angle_difference(a, b);
        if difference < 0.01f64.to_radians() {
            return true;
        }
        let reference = |solver_iterations| {
            let settings = PhysicsSettings {
                solver_iterations,
                ..PhysicsSettings::reference()
            };
            let options = RunOptions::traced();
            run_built(plan, scenario, &settings, options, Construction::default())
        };
        let spread = largest_angle_difference(&reference(4), &reference(16));
        assert!(
            spread > 0.1f64.to_radians() && spread > difference / 10.0,
            "built two ways the robot moves {difference} rad apart, its references only {spread}"
        );
        false
    }

    /// A segment's boxes as two compound colliders touch the floor, the
    /// obstacles and the other segments as the same boxes as separate
    /// colliders do: the same motion to round-off, except on chaotic robots,
    /// where the order in which the solver meets the contacts shows, as any
    /// other change would. (On these robots only chaotic ones press two
    /// boxes of a segment on the floor at once, so this does not see rapier's
    /// contact clustering, which `build` turns off; the accuracy bench does:
    /// 10 ms steps reach 4.70° with it, 2.41° without.)
    #[test]
    fn compound_colliders_touch_like_separate_boxes() {
        let per_box = Construction {
            colliders: ColliderLayout::PerBox,
            ..Construction::default()
        };
        let alike = random_robots(13)
            .take(24)
            .filter(|(plan, scenario)| {
                let (compound, boxes) = both_ways(plan, scenario, per_box);
                alike_or_chaotic(plan, scenario, &compound, &boxes)
            })
            .count();
        assert!(alike >= 18, "only {alike} of 24 robots alike");
    }

    /// One multibody per base branch moves the robot as one multibody for
    /// the whole tree does (the branches' mass matrix is block-diagonal
    /// either way), on robots with two or more branches off the base.
    #[test]
    fn base_branches_as_separate_multibodies_move_the_same() {
        let single = Construction {
            layout: MultibodyLayout::Single,
            ..Construction::default()
        };
        let alike = random_robots(7)
            .filter(|(plan, _)| plan.joints.iter().filter(|j| j.parent_segment == 0).count() >= 2)
            .take(12)
            .filter(|(plan, scenario)| {
                let (split, single) = both_ways(plan, scenario, single);
                alike_or_chaotic(plan, scenario, &split, &single)
            })
            .count();
        // The rest are chaotic (`alike_or_chaotic` holds them to it): with
        // every part colliding, a third of random robots press parts of
        // their own together somewhere in their episode.
        assert!(alike >= 7, "only {alike} of 12 robots alike");
    }
}
