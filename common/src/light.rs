//! Light and fitness from joint angles alone: forward kinematics of the
//! body plan, the five rays of each panel tested against the robot's own
//! boxes and the environment's obstacles, scored by docs/model.md §6.
//!
//! The simulator measures the same quantities on its rapier world; this is
//! for motion that was not simulated: the angles a real robot's servos
//! report, so a hardware run gets a light-equivalent score beside the
//! simulated one, computed the same way.

use crate::body::{BodyPlan, SegmentChain};
use crate::geometry::{Obb, Pose, ray_passes_sphere};
use crate::scenario::{Evaluation, LIGHT_FROM_SECONDS, Scenario, Status, Trace, TraceStep};
use nalgebra::Point3;

/// How far behind the plane of a panel's ray origins a box must lie to be
/// left out of its rays' tests, m (the robots' coordinates are exact to
/// about 1e-16 m; a box this close is tested as before).
const BEHIND_MARGIN: f64 = 1e-9;

/// What the panels see at one pose of the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Exposure {
    pub normals: Vec<[f64; 3]>,
    pub visible_rays: Vec<u8>,
    /// Per panel, the mean over its rays of visible · max(0, cos).
    pub harvest: Vec<f64>,
}

/// Tests rays of one body plan at given angles.
pub struct LightProbe<'a> {
    plan: &'a BodyPlan,
    chain: SegmentChain,
    obstacles: Vec<Obb>,
    /// Each segment's boxes with a sphere around them: a ray that passes
    /// outside a segment's sphere is not tested against its boxes. The
    /// culling leaves every result as it was; it only skips tests that
    /// would miss.
    segments: Vec<SegmentBound>,
    /// Each box's half diagonal (the radius of its sphere).
    half_norms: Vec<f64>,
    /// What one pose's exposure works out, kept from call to call so that
    /// scoring an episode allocates nothing per control step.
    scratch: Scratch,
}

/// [`LightProbe::expose`]'s working storage.
#[derive(Default)]
struct Scratch {
    poses: Vec<Pose>,
    moves: Vec<Pose>,
    spheres: Vec<Point3<f64>>,
    /// Each box where the angles put it, valid if its stamp is this
    /// call's (boxes are moved the first time a ray comes near them).
    shapes: Vec<Obb>,
    placed: Vec<u64>,
    /// Per panel, whether each box lies wholly behind its rays' plane,
    /// valid if its stamp is this panel's.
    behind: Vec<bool>,
    judged: Vec<u64>,
    /// This call's stamp, and this panel's.
    call: u64,
    panel: u64,
}

/// A segment's boxes and a sphere around them at rest.
struct SegmentBound {
    segment: usize,
    centre: Point3<f64>,
    radius2: f64,
    /// Indices into the plan's shapes.
    shapes: Vec<usize>,
}

impl<'a> LightProbe<'a> {
    pub fn new(plan: &'a BodyPlan) -> Self {
        let mut segments = Vec::new();
        for segment in 0..plan.segments.len() {
            let shapes: Vec<usize> = (0..plan.shapes.len())
                .filter(|&i| plan.shapes[i].segment == segment)
                .collect();
            if shapes.is_empty() {
                continue;
            }
            let centre = shapes
                .iter()
                .map(|&i| plan.shapes[i].obb.pose.translation.vector)
                .sum::<nalgebra::Vector3<f64>>()
                / shapes.len() as f64;
            let radius = shapes
                .iter()
                .map(|&i| {
                    let obb = &plan.shapes[i].obb;
                    (obb.pose.translation.vector - centre).norm() + obb.half_extents.norm()
                })
                .fold(0.0, f64::max);
            segments.push(SegmentBound {
                segment,
                centre: Point3::from(centre),
                radius2: radius * radius,
                shapes,
            });
        }
        let boxes = plan.shapes.len();
        LightProbe {
            plan,
            half_norms: plan
                .shapes
                .iter()
                .map(|s| s.obb.half_extents.norm())
                .collect(),
            chain: SegmentChain::of(plan),
            obstacles: plan.environment.obstacles(),
            segments,
            scratch: Scratch {
                shapes: vec![Obb::new(Pose::identity(), nalgebra::Vector3::zeros()); boxes],
                placed: vec![0; boxes],
                behind: vec![false; boxes],
                judged: vec![0; boxes],
                ..Scratch::default()
            },
        }
    }

    /// The panels' normals and visible rays with the joints at `angles`
    /// and the light at `light`.
    pub fn expose(&mut self, angles: &[f64], light: &Point3<f64>) -> Exposure {
        let plan = self.plan;
        let scratch = &mut self.scratch;
        self.chain.poses_into(angles, &mut scratch.poses);
        self.chain
            .displacements_into(&scratch.poses, &mut scratch.moves);
        let moves = &scratch.moves;
        scratch.spheres.clear();
        scratch
            .spheres
            .extend(self.segments.iter().map(|s| moves[s.segment] * s.centre));
        // The robot's boxes where `angles` put them, each moved the first
        // time a ray comes near it (most never are): the same boxes as
        // `BodyPlan::shapes_at`.
        scratch.call += 1;
        let call = scratch.call;
        let mut exposure = Exposure {
            normals: Vec::with_capacity(plan.panels.len()),
            visible_rays: Vec::with_capacity(plan.panels.len()),
            harvest: Vec::with_capacity(plan.panels.len()),
        };
        for panel in &plan.panels {
            let moved = moves[panel.segment];
            let normal = moved * panel.normal;
            let (mut visible, mut sum) = (0u8, 0.0);
            // A ray that counts leaves its origin towards the panel's side
            // (cos > 0), so it never comes nearer this plane than its
            // origin: a box wholly behind it (the panel's own box and
            // plate, the bracket below it) cannot block any of its rays,
            // and is not tested (most of a ray's tests were such boxes).
            // The margin is far above rounding, so no result changes
            // (`tests::culling_changes_no_ray`).
            let origins = panel.ray_origins.map(|o| moved * o);
            let plane = origins
                .iter()
                .map(|o| normal.dot(&o.coords))
                .fold(f64::INFINITY, f64::min)
                - BEHIND_MARGIN;
            // Whether each box lies wholly behind that plane is worked
            // out the first time one of this panel's rays comes near it.
            scratch.panel += 1;
            let panel_stamp = scratch.panel;
            for from in origins {
                let to_light = light - from;
                let distance = to_light.norm();
                if distance <= 0.0 {
                    continue;
                }
                let direction = to_light / distance;
                let cos = normal.dot(&direction);
                if cos <= 0.0 {
                    continue;
                }
                let hits = |b: &Obb| {
                    b.ray_may_hit(&from, &direction, distance)
                        && b.ray_hit(&from, &direction, distance).is_some()
                };
                let blocked = self
                    .segments
                    .iter()
                    .zip(&scratch.spheres)
                    .any(|(s, centre)| {
                        ray_passes_sphere(&from, &direction, distance, centre, s.radius2)
                            && s.shapes.iter().any(|&i| {
                                if scratch.placed[i] != call {
                                    let shape = &plan.shapes[i];
                                    scratch.shapes[i] =
                                        shape.obb.transformed(&moves[shape.segment]);
                                    scratch.placed[i] = call;
                                }
                                let obb = &scratch.shapes[i];
                                if scratch.judged[i] != panel_stamp {
                                    // The box's centre, then its sphere, settle
                                    // most boxes without turning the normal
                                    // into the box's frame.
                                    let centre = normal.dot(&obb.pose.translation.vector);
                                    scratch.behind[i] = if centre >= plane {
                                        false
                                    } else if centre + self.half_norms[i] < plane {
                                        true
                                    } else {
                                        obb.reach_along(&normal) < plane
                                    };
                                    scratch.judged[i] = panel_stamp;
                                }
                                !scratch.behind[i] && hits(obb)
                            })
                    })
                    || self.obstacles.iter().any(hits);
                if !blocked {
                    visible += 1;
                    sum += cos;
                }
            }
            exposure.normals.push([normal.x, normal.y, normal.z]);
            exposure.visible_rays.push(visible);
            exposure.harvest.push(sum / panel.ray_origins.len() as f64);
        }
        exposure
    }
}

/// The fitness of docs/model.md §6, accumulated control step by control
/// step from what was measured, however it was: both simulators and the
/// hardware score through it, so the formula lives in one place. Per step
/// k (t = k·dt) it takes the measured joint angles, the panel normals and
/// each panel's harvest (the mean over its rays of visible · max(0, cos)):
/// light counts from t = 0.2 s, energy is Σ|Δθ| of the angles (each
/// hinge's weighted by [`crate::body::ServoJoint::energy_weight`]: 1 for
/// a servo), the angular movement is how far the panel normals turn.
pub struct Scorer {
    dt: f64,
    episode: f64,
    energy_cost: f64,
    light: f64,
    energy: f64,
    movement_per_panel: Vec<f64>,
    movement_trace: Vec<f64>,
    /// Each hinge's price per radian.
    energy_weights: Vec<f64>,
    /// The angles and normals of the step before, once there was one.
    previous: Option<(Vec<f64>, Vec<[f64; 3]>)>,
}

impl Scorer {
    /// A scorer for `plan`'s robot in `scenario`.
    pub fn new(scenario: &Scenario, plan: &crate::BodyPlan) -> Self {
        let panels = plan.panels.len();
        Scorer {
            dt: scenario.control_period,
            episode: scenario.episode_seconds,
            energy_cost: scenario.energy_cost,
            light: 0.0,
            energy: 0.0,
            movement_per_panel: vec![0.0; panels],
            movement_trace: Vec::with_capacity(scenario.steps()),
            energy_weights: plan.joints.iter().map(|j| j.energy_weight()).collect(),
            previous: None,
        }
    }

    /// Whether the light of step `k` counts (it does from t = 0.2 s).
    pub fn counts_light(&self, k: usize) -> bool {
        k as f64 * self.dt >= LIGHT_FROM_SECONDS - 1e-9
    }

    /// Adds control step `k`.
    pub fn step(&mut self, k: usize, angles: &[f64], normals: &[[f64; 3]], harvest: &[f64]) {
        if self.counts_light(k) {
            self.light += (self.dt / self.episode) * harvest.iter().sum::<f64>();
        }
        let panels = self.movement_per_panel.len();
        let mut step_movement = 0.0;
        if let Some((previous_angles, previous_normals)) = &mut self.previous {
            self.energy += angles
                .iter()
                .zip(previous_angles.iter())
                .zip(&self.energy_weights)
                .map(|((a, b), w)| (a - b).abs() * w)
                .sum::<f64>();
            for (p, (n, m)) in normals.iter().zip(previous_normals.iter()).enumerate() {
                let turned = crate::geometry::angle_between(&(*n).into(), &(*m).into());
                self.movement_per_panel[p] += turned;
                step_movement += turned;
            }
            previous_angles.clear();
            previous_angles.extend_from_slice(angles);
            previous_normals.clear();
            previous_normals.extend_from_slice(normals);
        } else {
            self.previous = Some((angles.to_vec(), normals.to_vec()));
        }
        self.movement_trace.push(if panels > 0 {
            step_movement / panels as f64
        } else {
            0.0
        });
    }

    /// The light absorbed over the steps added so far.
    pub fn light(&self) -> f64 {
        self.light
    }

    /// The energy spent over the steps added so far (Σ|Δθ|, rad).
    pub fn energy(&self) -> f64 {
        self.energy
    }

    /// The fitness of the steps added so far: light − c · energy / T.
    pub fn fitness(&self) -> f64 {
        self.light - self.energy_cost * self.energy / self.episode
    }

    /// The evaluation of the steps added, ended with `status`: a run that
    /// did not end ok keeps its parts but scores 0.
    pub fn finish(self, status: Status) -> Evaluation {
        let panels = self.movement_per_panel.len();
        let angular_movement = if panels > 0 {
            self.movement_per_panel.iter().sum::<f64>() / panels as f64
        } else {
            0.0
        };
        let fitness = if status.is_ok() { self.fitness() } else { 0.0 };
        Evaluation {
            status,
            fitness,
            light: self.light,
            energy: self.energy,
            angular_movement,
            movement_trace: self.movement_trace,
        }
    }
}

/// Scores a motion given as joint targets and measured angles per control
/// step (step k at t = k·dt) through the [`Scorer`], the panels' exposure
/// found by forward kinematics and exact ray tests ([`LightProbe`]).
/// Returns the evaluation and the trace.
pub fn score_motion(
    plan: &BodyPlan,
    scenario: &Scenario,
    steps: &[(Vec<f64>, Vec<f64>)],
) -> (Evaluation, Trace) {
    let mut probe = LightProbe::new(plan);
    let mut scorer = Scorer::new(scenario, plan);
    let mut trace = Trace::default();
    for (k, (targets, angles)) in steps.iter().enumerate() {
        let t = k as f64 * scenario.control_period;
        let lamp = scenario
            .environment
            .light_position(t, scenario.episode_seconds);
        let exposure = probe.expose(angles, &lamp);
        scorer.step(k, angles, &exposure.normals, &exposure.harvest);
        trace.steps.push(TraceStep {
            step: k,
            time: t,
            light_position: [lamp.x, lamp.y, lamp.z],
            targets: targets.clone(),
            angles: angles.clone(),
            panel_normals: exposure.normals,
            visible_rays: exposure.visible_rays,
        });
    }
    (scorer.finish(Status::Ok), trace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalogue::Caps;
    use crate::catalogue::ModuleKind;
    use crate::controller::{Network, NeuronKind};
    use crate::environment::Environment;
    use crate::genome::{Genome, Rule, State};

    /// The base, a servo on its flat site swinging a solar panel.
    fn plan_of(environment: Environment) -> BodyPlan {
        let rule = |face, child| Rule {
            face,
            child,
            orientation: 0,
        };
        let sine = Network::starting(NeuronKind::Sine {
            amplitude: 0.8,
            frequency: 0.4,
            phase: 0.0,
        });
        let genome = Genome {
            states: vec![
                State {
                    module: ModuleKind::Base,
                    rules: vec![rule(1, 1)],
                    controller: None,
                },
                State {
                    module: ModuleKind::Servo,
                    rules: vec![rule(0, 2)],
                    controller: Some(sine),
                },
                State {
                    module: ModuleKind::Solar,
                    rules: vec![],
                    controller: None,
                },
            ],
        };
        let plan = crate::develop(&genome, environment, &Caps::inventory()).unwrap();
        assert_eq!((plan.servo_count(), plan.panels.len()), (1, 1));
        plan
    }

    /// The panels' exposure with every ray tested against every box and
    /// obstacle: what `LightProbe::expose` must give, its culling aside.
    fn exposure_tested_against_everything(
        plan: &BodyPlan,
        angles: &[f64],
        light: &Point3<f64>,
    ) -> (Vec<u8>, Vec<f64>) {
        let boxes: Vec<Obb> = plan
            .shapes_at(angles)
            .into_iter()
            .chain(plan.environment.obstacles())
            .collect();
        let poses = plan.segment_poses(angles);
        let (mut visible_rays, mut harvest) = (Vec::new(), Vec::new());
        for panel in &plan.panels {
            let moved = plan.displacement(&poses, panel.segment);
            let normal = moved * panel.normal;
            let (mut visible, mut sum) = (0u8, 0.0);
            for origin in &panel.ray_origins {
                let from = moved * origin;
                let distance = (light - from).norm();
                let direction = (light - from) / distance;
                let cos = normal.dot(&direction);
                if distance <= 0.0 || cos <= 0.0 {
                    continue;
                }
                if !boxes
                    .iter()
                    .any(|b| b.ray_hit(&from, &direction, distance).is_some())
                {
                    visible += 1;
                    sum += cos;
                }
            }
            visible_rays.push(visible);
            harvest.push(sum / panel.ray_origins.len() as f64);
        }
        (visible_rays, harvest)
    }

    /// The culling (a ray is tested against a segment's boxes only if it
    /// passes its sphere, and against a box only if it passes the box's)
    /// changes no ray: on random robots in every environment, at random
    /// angles and light positions, the exposure is the one of every ray
    /// tested against every box, bit for bit, with many rays blocked.
    #[test]
    fn culling_changes_no_ray() {
        use crate::genome::DEFAULT_LAYOUT;
        use crate::variation::Variation;
        use rand::{RngExt, SeedableRng};
        let mut rng = crate::SeededRng::seed_from_u64(7);
        let (mut rays, mut blocked) = (0, 0);
        for i in 0..400 {
            let environment = Environment::ALL[i % Environment::ALL.len()];
            let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
            let Ok(plan) = crate::develop(&genome, environment, &Caps::inventory()) else {
                continue;
            };
            if plan.panels.is_empty() {
                continue;
            }
            let mut probe = LightProbe::new(&plan);
            for _ in 0..5 {
                let angles: Vec<f64> = (0..plan.joints.len())
                    .map(|_| rng.random_range(-1.5..1.5))
                    .collect();
                let light = Point3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.05..1.5),
                );
                let exposure = probe.expose(&angles, &light);
                let (visible, harvest) = exposure_tested_against_everything(&plan, &angles, &light);
                assert_eq!(exposure.visible_rays, visible, "robot {i}");
                assert_eq!(exposure.harvest, harvest, "robot {i}");
                for (panel, &v) in plan.panels.iter().zip(&visible) {
                    rays += panel.ray_origins.len();
                    blocked += panel.ray_origins.len() - v as usize;
                }
            }
        }
        assert!(
            rays > 2000 && blocked > rays / 10,
            "{blocked} of {rays} rays blocked or facing away"
        );
    }

    #[test]
    fn still_robot_scores_its_rest_pose_every_counted_step() {
        let plan = plan_of(Environment::Stationary);
        let n = plan.servo_count();
        let scenario = Scenario {
            environment: Environment::Stationary,
            ..Scenario::default()
        };
        let steps: Vec<_> = (0..scenario.steps())
            .map(|_| (vec![0.0; n], vec![0.0; n]))
            .collect();
        let (evaluation, trace) = score_motion(&plan, &scenario, &steps);
        let mut probe = LightProbe::new(&plan);
        let rest = probe.expose(&vec![0.0; n], &Point3::new(0.0, 0.0, 1.0));
        let per_step: f64 = rest.harvest.iter().sum();
        let expected = per_step * 0.05 / 5.0 * 96.0;
        assert!((evaluation.light - expected).abs() < 1e-9);
        assert_eq!(evaluation.energy, 0.0);
        assert_eq!(evaluation.angular_movement, 0.0);
        assert_eq!(trace.steps.len(), 100);
        assert_eq!(trace.steps[50].visible_rays, rest.visible_rays);
    }

    #[test]
    fn energy_and_normals_follow_the_angles() {
        let plan = plan_of(Environment::Moving);
        let n = plan.servo_count();
        assert!(n > 0, "the default layout has servos");
        let scenario = Scenario {
            energy_cost: 0.5,
            ..Scenario::default()
        };
        let steps: Vec<_> = (0..scenario.steps())
            .map(|k| {
                let a = vec![0.3 * libm::sin(k as f64 * 0.2); n];
                (a.clone(), a)
            })
            .collect();
        let (evaluation, trace) = score_motion(&plan, &scenario, &steps);
        let energy: f64 = steps
            .windows(2)
            .map(|w| (w[1].1[0] - w[0].1[0]).abs() * n as f64)
            .sum();
        assert!((evaluation.energy - energy).abs() < 1e-9);
        assert!((evaluation.fitness - (evaluation.light - 0.5 * energy / 5.0)).abs() < 1e-12);
        for step in &trace.steps {
            let fk = plan.panel_normals(&step.angles);
            for (a, b) in fk.iter().zip(&step.panel_normals) {
                assert!((a - nalgebra::Vector3::from(*b)).norm() < 1e-12);
            }
        }
    }

    /// Measured motion that creeps (a panel turned by a single hinge 1e-5
    /// rad, ~0.0006°, a step): every step's turn counts, exactly. The panel
    /// turns with its servo's angle, so its movement is Σ|Δθ|.
    #[test]
    fn creeping_motion_moves_exactly_as_far_as_its_hinge() {
        let plan = plan_of(Environment::Stationary);
        let scenario = Scenario {
            environment: Environment::Stationary,
            ..Scenario::default()
        };
        let steps: Vec<_> = (0..scenario.steps())
            .map(|k| (vec![0.0], vec![1e-5 * k as f64]))
            .collect();
        let (evaluation, _) = score_motion(&plan, &scenario, &steps);
        let hinge: f64 = 1e-5 * (scenario.steps() - 1) as f64;
        assert!(
            (evaluation.angular_movement - hinge).abs() <= 1e-9 * hinge,
            "{} against {hinge}",
            evaluation.angular_movement
        );
        assert!(evaluation.movement_trace[1..].iter().all(|&x| x > 0.0));
    }
}
