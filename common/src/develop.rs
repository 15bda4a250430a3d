//! Development: genome → body plan, by five iterations of context-sensitive
//! rewriting from the base axiom (docs/model.md §3).
//!
//! In each iteration every module that existed before it applies its
//! state's rules, in face order, to its free faces. A child is placed only
//! if the face is free, its type's cap and the total cap allow it, none of
//! its boxes overlaps an existing module (its parent included; flush contact
//! at the joining face is not an overlap) or an obstacle, and none reaches
//! below the floor. Otherwise that rule is skipped.
//!
//! Because a phenotype only ever grows, a rule that fails once fails in
//! every later iteration too (occupied faces stay occupied, counts only
//! rise, a collision stays a collision). So each module applies its rules
//! exactly once, in the iteration after its creation: development is a
//! breadth-first growth of depth at most five, and cheap.

use crate::body::{
    BodyPlan, Panel, PlacedModule, PlacedShape, Segment, ServoJoint, SkippedRules, state_colour,
};
use crate::catalogue::{Caps, JointKind, ModuleKind, Part, orientation_pose};
use crate::environment::Environment;
use crate::genome::{Genome, GenomeError};
use crate::geometry::{CONTACT_TOLERANCE, Obb, Pose};
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;

/// Development iterations (docs/model.md §3).
pub const ITERATIONS: u32 = 5;

/// A box with a bounding sphere for a cheap first rejection.
struct Placed {
    obb: Obb,
    /// The box's axes ([`Obb::axes`]), worked out once: every test of a new
    /// module against it needs them.
    axes: [Vector3<f64>; 3],
    centre: Point3<f64>,
    radius: f64,
    /// Half the box's extent along each world axis (its bounding box).
    extent: Vector3<f64>,
}

/// How much farther apart than [`CONTACT_TOLERANCE`] two bounding boxes
/// must be for [`Placed::overlaps`] to answer without the exact test: far
/// above the exact test's round-off (~1e-17 m), far below any clearance.
const SURELY_APART: f64 = 1e-9;

impl Placed {
    fn new(obb: Obb) -> Self {
        let axes = obb.axes();
        let extent = Vector3::from_fn(|k, _| {
            let mut axis = Vector3::zeros();
            axis[k] = 1.0;
            obb.projected_radius_with_axes(&axes, &axis)
        });
        Placed {
            centre: obb.centre(),
            radius: obb.half_extents.norm(),
            extent,
            axes,
            obb,
        }
    }

    /// [`Obb::lowest_z`]: its bounding box's floor.
    fn lowest_z(&self) -> f64 {
        self.centre.z - self.extent.z
    }

    /// [`Obb::overlaps`], after two cheap tests that can only say "apart":
    /// bounding spheres, then bounding boxes. A world axis on which the
    /// bounding boxes are apart is a direction along which the boxes'
    /// penetration is below the tolerance, and the separating-axis test's
    /// 15 axes include the direction of least penetration, so the exact test
    /// would say "apart" too; [`SURELY_APART`] keeps round-off out of it.
    /// Most pairs a module is tested against are flush neighbours or far.
    fn overlaps(&self, other: &Placed) -> bool {
        let reach = self.radius + other.radius - CONTACT_TOLERANCE;
        let gap = other.centre - self.centre;
        if gap.norm_squared() >= reach * reach {
            return false;
        }
        let apart = (0..3).any(|k| {
            gap[k].abs() >= self.extent[k] + other.extent[k] - CONTACT_TOLERANCE + SURELY_APART
        });
        !apart
            && self
                .obb
                .overlaps_with_axes(&self.axes, &other.obb, &other.axes)
    }
}

/// Grows `genome` in `environment` within `caps`.
pub fn develop(
    genome: &Genome,
    environment: Environment,
    caps: &Caps,
) -> Result<BodyPlan, GenomeError> {
    genome.validate()?;
    Ok(Growth::new(genome, environment, *caps).run())
}

struct Growth<'g> {
    genome: &'g Genome,
    caps: Caps,
    obstacles: Vec<Placed>,
    placed: Vec<Placed>,
    plan: BodyPlan,
    /// Each placed module's occupied faces, one bit a face (every kind
    /// has at most 64: a catalogue test holds it).
    occupied: Vec<u64>,
}

impl<'g> Growth<'g> {
    fn new(genome: &'g Genome, environment: Environment, caps: Caps) -> Self {
        let plan = BodyPlan {
            environment,
            modules: vec![],
            shapes: vec![],
            joints: vec![],
            panels: vec![],
            segments: vec![Segment {
                id: 0,
                parent: None,
                joint: None,
                frame: Pose::identity(),
                modules: vec![],
                mass: 0.0,
                centre_of_mass: Point3::origin(),
            }],
            counts: ModuleKind::ALL
                .into_iter()
                .map(|k| (k, 0))
                .collect::<BTreeMap<_, _>>(),
            skipped: SkippedRules::default(),
        };
        Growth {
            genome,
            caps,
            obstacles: environment
                .obstacles()
                .into_iter()
                .map(Placed::new)
                .collect(),
            placed: vec![],
            plan,
            occupied: vec![],
        }
    }

    fn total(&self) -> u32 {
        self.plan.modules.len() as u32
    }

    fn run(mut self) -> BodyPlan {
        // The axiom: the base, fixed at the world origin. It is exempt from
        // the floor test (its body is centred at z = 0, docs/model.md §1).
        let base_pose = Pose::identity();
        let base_shapes = self.shapes_of(ModuleKind::Base, &base_pose);
        self.commit(ModuleKind::Base, 0, None, 0, base_pose, base_shapes);
        let mut frontier = vec![0usize];
        for iteration in 1..=ITERATIONS {
            let mut next = Vec::new();
            for &m in &frontier {
                let state = &self.genome.states[self.plan.modules[m].state as usize];
                for rule in &state.rules {
                    if let Some(child) =
                        self.try_place(m, rule.face, rule.child, rule.orientation, iteration)
                    {
                        next.push(child);
                    }
                }
            }
            if next.is_empty() {
                break;
            }
            frontier = next;
        }
        self.finish()
    }

    /// World boxes of a module of `kind` whose frame is at `pose`.
    fn shapes_of(&self, kind: ModuleKind, pose: &Pose) -> Vec<Placed> {
        kind.spec()
            .shapes
            .iter()
            .map(|s| Placed::new(s.local.transformed(pose)))
            .collect()
    }

    fn try_place(
        &mut self,
        parent: usize,
        face: u32,
        child_state: u32,
        orientation: u32,
        depth: u32,
    ) -> Option<usize> {
        let face_bit = 1u64 << face;
        if self.occupied[parent] & face_bit != 0 {
            self.plan.skipped.occupied += 1;
            return None;
        }
        let kind = self.genome.states[child_state as usize].module;
        if self.plan.count(kind) >= self.caps.of(kind) || self.total() >= self.caps.total {
            self.plan.skipped.cap += 1;
            return None;
        }
        let parent_module = &self.plan.modules[parent];
        let face_spec = &parent_module.kind.spec().faces[face as usize];
        let pose = parent_module.pose * face_spec.frame * orientation_pose(orientation);
        let shapes = self.shapes_of(kind, &pose);
        let below_floor = shapes.iter().any(|s| s.lowest_z() < -CONTACT_TOLERANCE);
        if below_floor {
            self.plan.skipped.floor += 1;
            return None;
        }
        if shapes
            .iter()
            .any(|s| self.placed.iter().any(|other| s.overlaps(other)))
        {
            self.plan.skipped.overlap += 1;
            return None;
        }
        if shapes
            .iter()
            .any(|s| self.obstacles.iter().any(|other| s.overlaps(other)))
        {
            self.plan.skipped.obstacle += 1;
            return None;
        }
        self.occupied[parent] |= face_bit;
        let parent_segment = self.plan.segment_of(parent, face_spec.part);
        let id = self.commit(
            kind,
            child_state,
            Some((parent, face, parent_segment)),
            orientation,
            pose,
            shapes,
        );
        self.plan.modules[id].depth = depth;
        Some(id)
    }

    /// Adds a module, its shapes, panels, and (for a servo) its joint and
    /// segment. Long because a module's parts are placed together, from
    /// the one pose worked out for it, so they cannot disagree.
    fn commit(
        &mut self,
        kind: ModuleKind,
        state: u32,
        parent: Option<(usize, u32, usize)>,
        orientation: u32,
        pose: Pose,
        shapes: Vec<Placed>,
    ) -> usize {
        let id = self.plan.modules.len();
        let spec = kind.spec();
        let segment = parent.map_or(0, |(_, _, s)| s);
        let mut bracket_segment = None;
        let mut servo_id = None;
        let mut petal_segments = Vec::new();
        for joint_spec in &spec.joints {
            let child_segment = self.plan.segments.len();
            let joint_index = self.plan.joints.len();
            let anchor = pose * joint_spec.anchor;
            let axis = (pose.rotation * joint_spec.axis).normalize();
            // The hinge frame: x along the hinge axis (a servo's module
            // rotation already has it there).
            let rotation = match joint_spec.rotation {
                None => pose.rotation,
                Some(r) => pose.rotation * r,
            };
            let frame = Pose::from_parts(nalgebra::Translation3::from(anchor.coords), rotation);
            self.plan.segments.push(Segment {
                id: child_segment,
                parent: Some(segment),
                joint: Some(joint_index),
                frame,
                modules: vec![],
                mass: 0.0,
                centre_of_mass: Point3::origin(),
            });
            let controller = self.genome.states[state as usize]
                .controller
                .clone()
                .expect("validated: servo and flower states carry a controller");
            let on_bus = match joint_spec.kind {
                JointKind::Servo => {
                    let id = self.plan.servo_count() as u32 + 1;
                    bracket_segment = Some(child_segment);
                    servo_id = Some(id);
                    id
                }
                JointKind::Petal(_) => {
                    petal_segments.push(child_segment);
                    0
                }
            };
            self.plan.joints.push(ServoJoint {
                module: id,
                kind: joint_spec.kind,
                servo_id: on_bus,
                state,
                parent_segment: segment,
                child_segment,
                anchor,
                axis,
                lower_limit: joint_spec.lower_limit,
                upper_limit: joint_spec.upper_limit,
                max_torque: joint_spec.max_torque,
                max_speed: joint_spec.max_speed,
                controller,
            });
        }
        let segment_for = |part: Part| match part {
            Part::Bracket => bracket_segment.unwrap_or(segment),
            Part::Fixed => segment,
            Part::Petal(i) => petal_segments[i as usize],
        };
        for (shape_spec, placed) in spec.shapes.iter().zip(&shapes) {
            self.plan.shapes.push(PlacedShape {
                module: id,
                name: shape_spec.name.to_owned(),
                segment: segment_for(shape_spec.part),
                obb: placed.obb,
                mass: shape_spec.mass,
                is_panel: shape_spec.is_panel,
            });
        }
        for panel in &spec.panels {
            let frame = pose * panel.frame;
            self.plan.panels.push(Panel {
                module: id,
                segment: segment_for(panel.part),
                centre: Point3::from(frame.translation.vector),
                normal: frame.rotation * nalgebra::Vector3::z(),
                ray_origins: panel.ray_origins.map(|p| pose * p),
            });
        }
        self.plan.segments[segment].modules.push(id);
        self.occupied.push(0);
        let (parent_id, parent_face) = parent.map_or((None, None), |(p, f, _)| (Some(p), Some(f)));
        self.plan.modules.push(PlacedModule {
            id,
            kind,
            state,
            parent: parent_id,
            parent_face,
            orientation,
            depth: 0,
            pose,
            colour: state_colour(state),
            segment,
            bracket_segment,
            servo_id,
            petal_segments,
        });
        *self.plan.counts.entry(kind).or_insert(0) += 1;
        self.placed.extend(shapes);
        id
    }

    fn finish(mut self) -> BodyPlan {
        for seg in &mut self.plan.segments {
            let mut mass = 0.0;
            let mut moment = nalgebra::Vector3::zeros();
            for s in self.plan.shapes.iter().filter(|s| s.segment == seg.id) {
                mass += s.mass;
                moment += s.obb.centre().coords * s.mass;
            }
            seg.mass = mass;
            seg.centre_of_mass = if mass > 0.0 {
                Point3::from(moment / mass)
            } else {
                Point3::from(seg.frame.translation.vector)
            };
        }
        self.plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Network, NeuronKind};
    use crate::genome::{Rule, State};
    use nalgebra::Vector3;

    fn net() -> Network {
        Network::starting(NeuronKind::Sine {
            amplitude: 1.0,
            frequency: 0.5,
            phase: 0.0,
        })
    }

    fn state(module: ModuleKind, rules: &[(u32, u32, u32)]) -> State {
        State {
            module,
            rules: rules
                .iter()
                .map(|&(face, child, orientation)| Rule {
                    face,
                    child,
                    orientation,
                })
                .collect(),
            controller: (module == ModuleKind::Servo).then(net),
        }
    }

    fn grow(states: Vec<State>, env: Environment) -> BodyPlan {
        develop(&Genome { states }, env, &Caps::inventory()).unwrap()
    }

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    /// The bounding tests in front of the exact one change no answer: on
    /// every pair of boxes of 300 random robots, and on the same pairs
    /// nudged by up to ±2 mm and turned by up to ±3° (flush, touching and
    /// just-overlapping pairs all among them), `Placed::overlaps` says what
    /// the exact separating-axis test says.
    #[test]
    fn the_bounding_tests_agree_with_the_exact_one() {
        use crate::genome::DEFAULT_LAYOUT;
        use crate::variation::Variation;
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut pairs, mut overlapping) = (0u64, 0u64);
        for _ in 0..300 {
            let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
            let plan = develop(&genome, Environment::Moving, &Caps::inventory()).unwrap();
            let boxes: Vec<Obb> = plan.shapes.iter().map(|s| s.obb).collect();
            for (i, a) in boxes.iter().enumerate() {
                for b in &boxes[i + 1..] {
                    let nudged = {
                        let shift = Vector3::from_fn(|_, _| rng.random_range(-0.002..0.002));
                        let axis = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                        let turn = rng.random_range(-3.0..3.0f64).to_radians();
                        Obb::new(
                            crate::geometry::pose(shift.into(), axis, turn) * b.pose,
                            b.half_extents,
                        )
                    };
                    for b in [*b, nudged] {
                        let (pa, pb) = (Placed::new(*a), Placed::new(b));
                        let reach = pa.radius + pb.radius - CONTACT_TOLERANCE;
                        let exact = (pb.centre - pa.centre).norm_squared() < reach * reach
                            && a.overlaps(&b);
                        assert_eq!(pa.overlaps(&pb), exact, "{a:?} and {b:?}");
                        pairs += 1;
                        overlapping += exact as u64;
                    }
                }
            }
        }
        assert!(
            pairs > 100_000 && overlapping > 1_000,
            "{pairs} pairs, {overlapping} overlapping"
        );
    }

    #[test]
    fn cube_on_each_base_site() {
        let s = 0.5f64.sqrt();
        // Site 1 is flat at (0, 0, 0.055): the cube frame is the site.
        let plan = grow(
            vec![
                state(ModuleKind::Base, &[(1, 1, 0)]),
                state(ModuleKind::Cube, &[]),
            ],
            Environment::Stationary,
        );
        let cube = &plan.modules[1];
        assert!(close(
            cube.pose.translation.vector,
            Vector3::new(0.0, 0.0, 0.055)
        ));
        assert!(close(cube.pose.rotation * Vector3::z(), Vector3::z()));
        // The cube's centre is half a cube above the site.
        assert!(close(
            plan.shapes
                .iter()
                .find(|s| s.module == 1)
                .unwrap()
                .obb
                .centre()
                .coords,
            Vector3::new(0.0, 0.0, 0.0825)
        ));
        // Site 2 at (0.045, 0, 0.035), tilted +45° about y: the cube's up axis is (s, 0, s)
        // and its centre 0.0275 further along it.
        let plan = grow(
            vec![
                state(ModuleKind::Base, &[(2, 1, 0)]),
                state(ModuleKind::Cube, &[]),
            ],
            Environment::Stationary,
        );
        let cube = &plan.modules[1];
        assert!(close(
            cube.pose.rotation * Vector3::z(),
            Vector3::new(s, 0.0, s)
        ));
        assert!(close(
            cube.pose.rotation * Vector3::x(),
            Vector3::new(s, 0.0, -s)
        ));
        let centre = plan
            .shapes
            .iter()
            .find(|s| s.module == 1)
            .unwrap()
            .obb
            .centre();
        assert!(close(
            centre.coords,
            Vector3::new(0.045 + 0.0275 * s, 0.0, 0.035 + 0.0275 * s)
        ));
        // Site 0 mirrors it.
        let plan = grow(
            vec![
                state(ModuleKind::Base, &[(0, 1, 0)]),
                state(ModuleKind::Cube, &[]),
            ],
            Environment::Stationary,
        );
        assert!(close(
            plan.modules[1].pose.rotation * Vector3::z(),
            Vector3::new(-s, 0.0, s)
        ));
        assert!(close(
            plan.modules[1].pose.translation.vector,
            Vector3::new(-0.045, 0.0, 0.035)
        ));
    }

    #[test]
    fn orientations_turn_about_the_face_normal() {
        // A servo on site 1 in orientation k has its hinge axis (module x) turned k·90° about z.
        let expected = [Vector3::x(), Vector3::y(), -Vector3::x(), -Vector3::y()];
        for (k, axis) in expected.iter().enumerate() {
            let plan = grow(
                vec![
                    state(ModuleKind::Base, &[(1, 1, k as u32)]),
                    state(ModuleKind::Servo, &[]),
                ],
                Environment::Stationary,
            );
            let joint = &plan.joints[0];
            assert!(
                close(joint.axis, *axis),
                "orientation {k}: {:?}",
                joint.axis
            );
            assert!(close(
                joint.anchor.coords,
                Vector3::new(0.0, 0.0, 0.055 + 0.045)
            ));
            assert_eq!(joint.servo_id, 1);
        }
    }

    #[test]
    fn module_on_each_cube_face() {
        // Cube on site 1 (bottom at z = 0.055); servo on each cube face, orientation 0.
        // Face (index, expected module origin, expected module z, expected module x).
        let c = 0.055 + 0.0275;
        let cases = [
            (0, Vector3::new(0.0, 0.0, 0.11), Vector3::z(), Vector3::x()),
            (1, Vector3::new(0.0, 0.0275, c), Vector3::y(), Vector3::z()),
            (
                2,
                Vector3::new(0.0, -0.0275, c),
                -Vector3::y(),
                Vector3::z(),
            ),
            (3, Vector3::new(0.0275, 0.0, c), Vector3::x(), Vector3::z()),
            (
                4,
                Vector3::new(-0.0275, 0.0, c),
                -Vector3::x(),
                Vector3::z(),
            ),
        ];
        for (face, origin, up, x) in cases {
            let plan = grow(
                vec![
                    state(ModuleKind::Base, &[(1, 1, 0)]),
                    state(ModuleKind::Cube, &[(face, 2, 0)]),
                    state(ModuleKind::Servo, &[]),
                ],
                Environment::Stationary,
            );
            assert_eq!(plan.modules.len(), 3, "face {face}");
            let servo = &plan.modules[2];
            assert!(close(servo.pose.translation.vector, origin), "face {face}");
            assert!(close(servo.pose.rotation * Vector3::z(), up), "face {face}");
            assert!(close(servo.pose.rotation * Vector3::x(), x), "face {face}");
            // Orientation 1 turns module x a quarter turn about the face normal.
            let plan = grow(
                vec![
                    state(ModuleKind::Base, &[(1, 1, 0)]),
                    state(ModuleKind::Cube, &[(face, 2, 1)]),
                    state(ModuleKind::Servo, &[]),
                ],
                Environment::Stationary,
            );
            assert!(
                close(plan.modules[2].pose.rotation * Vector3::x(), up.cross(&x)),
                "face {face} orientation 1"
            );
        }
    }

    #[test]
    fn module_on_each_servo_face() {
        // Servo on site 1, axis along world x; its top face at 0.055 + 0.080, its
        // side faces on the axis at x = ∓0.0205.
        let h = 0.055 + 0.045;
        let cases = [
            (0, Vector3::new(0.0, 0.0, 0.055 + 0.080), Vector3::z()),
            (1, Vector3::new(-0.0205, 0.0, h), -Vector3::x()),
            (2, Vector3::new(0.0205, 0.0, h), Vector3::x()),
        ];
        for (face, origin, up) in cases {
            let plan = grow(
                vec![
                    state(ModuleKind::Base, &[(1, 1, 0)]),
                    state(ModuleKind::Servo, &[(face, 2, 0)]),
                    state(ModuleKind::Cube, &[]),
                ],
                Environment::Stationary,
            );
            assert_eq!(plan.modules.len(), 3, "face {face}");
            let cube = &plan.modules[2];
            assert!(close(cube.pose.translation.vector, origin), "face {face}");
            assert!(close(cube.pose.rotation * Vector3::z(), up), "face {face}");
            // The cube rides the bracket: it is in the servo's segment.
            assert_eq!(cube.segment, plan.joints[0].child_segment);
        }
    }

    #[test]
    fn caps_limit_development() {
        // A servo chain that would grow 5 servos deep, under a servo cap of 3.
        let states = vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Servo, &[(0, 1, 1)]),
        ];
        let caps = Caps {
            servo: 3,
            ..Caps::inventory()
        };
        let plan = develop(
            &Genome {
                states: states.clone(),
            },
            Environment::Stationary,
            &caps,
        )
        .unwrap();
        assert_eq!(plan.count(ModuleKind::Servo), 3);
        assert_eq!(plan.skipped.cap, 1);
        assert_eq!(
            plan.joints.iter().map(|j| j.servo_id).collect::<Vec<_>>(),
            vec![1, 2, 3]
        );
        // Without the cap, the five iterations stop it at depth 5.
        let plan = develop(
            &Genome {
                states: states.clone(),
            },
            Environment::Stationary,
            &Caps::inventory(),
        )
        .unwrap();
        assert_eq!(plan.count(ModuleKind::Servo), 5);
        // The total cap binds as well.
        let caps = Caps {
            total: 3,
            ..Caps::inventory()
        };
        let plan = develop(&Genome { states }, Environment::Stationary, &caps).unwrap();
        assert_eq!(plan.modules.len(), 3);
    }

    #[test]
    fn solar_cap_binds() {
        // Cube with solar on four sides and top: 5 panels wanted, cap 2.
        let states = vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Cube, &[(0, 2, 0), (1, 2, 0), (2, 2, 0)]),
            state(ModuleKind::Solar, &[]),
        ];
        let caps = Caps::with_max_solar(1).unwrap();
        let plan = develop(&Genome { states }, Environment::Stationary, &caps).unwrap();
        assert_eq!(plan.count(ModuleKind::Solar), 1);
        assert_eq!(plan.panels.len(), 1);
    }

    #[test]
    fn a_child_that_would_overlap_is_skipped() {
        // Cube on site 1 with solar modules on its top and its front face. The
        // top panel (141 × 124, 8 mm above the cube) overhangs the front face by
        // 43 mm, right where the front panel, standing 36-42 mm out from the cube
        // centre and spanning z 0.02-0.145, would go: the front one is skipped.
        let states = vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Cube, &[(0, 2, 0), (3, 2, 1)]),
            state(ModuleKind::Solar, &[]),
        ];
        let plan = grow(states, Environment::Stationary);
        assert_eq!(
            plan.count(ModuleKind::Solar),
            1,
            "the front panel overlaps the top one"
        );
        assert_eq!(plan.modules[2].parent_face, Some(0));
        assert_eq!(plan.skipped.overlap, 1);
    }

    #[test]
    fn a_child_below_the_floor_is_skipped() {
        // A cube on the +45° site has its front face (module +x) pointing down and
        // out, centred at z = 0.035. A solar module there, orientation 0, runs its
        // 141 mm side along the cube's up axis, tilted 45°: it would reach
        // 0.0705·sin 45° ≈ 0.05 below that centre, under the floor.
        let states = vec![
            state(ModuleKind::Base, &[(2, 1, 0)]),
            state(ModuleKind::Cube, &[(3, 2, 0)]),
            state(ModuleKind::Solar, &[]),
        ];
        let plan = grow(states, Environment::Stationary);
        assert_eq!(
            plan.count(ModuleKind::Solar),
            0,
            "the panel would sink below the floor"
        );
        assert_eq!(plan.skipped.floor, 1);
        for s in &plan.shapes {
            if s.module != 0 {
                assert!(s.obb.lowest_z() >= -CONTACT_TOLERANCE);
            }
        }
    }

    #[test]
    fn a_child_entering_an_obstacle_is_skipped() {
        // A chain of two servos on site 1 reaches z = 0.055 + 2 × 0.080 = 0.215; a
        // third would reach 0.295 plus its top plate... the blocked plate's underside
        // is at 0.295. Three servos: top at 0.295 exactly (touching), a cube on top
        // would enter the plate.
        let states = vec![
            state(ModuleKind::Base, &[(1, 2, 0)]),
            state(ModuleKind::Cube, &[]),
            state(ModuleKind::Servo, &[(0, 3, 0)]),
            state(ModuleKind::Servo, &[(0, 4, 0)]),
            state(ModuleKind::Servo, &[(0, 1, 0)]),
        ];
        let open = grow(states.clone(), Environment::Stationary);
        assert_eq!(open.count(ModuleKind::Servo), 3);
        assert_eq!(open.count(ModuleKind::Cube), 1);
        let blocked = grow(states, Environment::Blocked);
        assert_eq!(
            blocked.count(ModuleKind::Servo),
            3,
            "the third servo only touches the plate"
        );
        assert_eq!(
            blocked.count(ModuleKind::Cube),
            0,
            "the cube would enter the plate"
        );
        assert_eq!((blocked.skipped.obstacle, open.skipped.obstacle), (1, 0));
    }

    #[test]
    fn tilted_site_children_clear_the_base() {
        // A cube on each tilted site: both fit (the pedestal is narrow enough).
        let states = vec![
            state(ModuleKind::Base, &[(0, 1, 0), (2, 2, 0)]),
            state(ModuleKind::Cube, &[]),
            state(ModuleKind::Servo, &[]),
        ];
        let plan = grow(states, Environment::Stationary);
        assert_eq!(plan.modules.len(), 3);
    }

    #[test]
    fn forward_kinematics_turns_the_bracket_about_the_axis() {
        // Servo on site 1 (axis x through (0, 0, 0.1)), solar on its top face.
        let states = vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Servo, &[(0, 2, 0)]),
            state(ModuleKind::Solar, &[]),
        ];
        let plan = grow(states, Environment::Stationary);
        assert_eq!(plan.panels.len(), 1);
        assert!(close(plan.panel_normals(&[0.0])[0], Vector3::z()));
        // +90° right-handed about x turns z to −y.
        assert!(close(
            plan.panel_normals(&[std::f64::consts::FRAC_PI_2])[0],
            -Vector3::y()
        ));
        let a = 0.3f64;
        assert!(close(
            plan.panel_normals(&[a])[0],
            Vector3::new(0.0, -libm::sin(a), libm::cos(a))
        ));
        // The panel centre rides around the hinge.
        let poses = plan.segment_poses(&[std::f64::consts::FRAC_PI_2]);
        let moved = plan.displacement(&poses, plan.panels[0].segment) * plan.panels[0].centre;
        let r = plan.panels[0].centre.z - 0.1;
        assert!((moved - Point3::new(0.0, -r, 0.1)).norm() < 1e-9);
    }
}
