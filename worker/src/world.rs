//! Body plan → rapier world: the one place where nalgebra (f64, `common`)
//! meets rapier's glam types (f32).
//!
//! - The base segment is a fixed body; every other rigid segment (modules
//!   joined without a servo between them) is one dynamic body carrying
//!   the segment's boxes as two compound colliders (its panels, the rest),
//!   with mass properties summed from each box and its module's mass.
//! - Each servo is a revolute joint of a multibody (reduced coordinates:
//!   no joint drift by construction; one multibody per branch off the base,
//!   see [`MultibodyLayout`]), driven by a force-based position motor
//!   capped at the servo torque, with ±90° limits.
//! - Every box collides with the floor, the obstacles and every box of
//!   another segment, panels included, except the pairs that touch by
//!   construction ([`crate::self_collision`]): collision groups let every
//!   segment meet every other, and [`SelfCollisionHooks`] drops the
//!   solver contacts of an excluded pair of boxes (a compound's parts are
//!   told apart by their sub-shape index).

use crate::self_collision::SelfCollision;
use crate::settings::PhysicsSettings;
use nalgebra::{Isometry3, Point3, Vector3};
use pulvinus_common::BodyPlan;
use pulvinus_common::body::PlacedShape;
use rapier3d::prelude::*;
use std::collections::HashMap;

pub(crate) fn vec3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub(crate) fn point3(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

pub(crate) fn pose(p: &Isometry3<f64>) -> Pose {
    let q = p.rotation.quaternion();
    Pose::from_parts(
        vec3(&p.translation.vector),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// Collision group bit of the floor and the environment's obstacles.
const ENVIRONMENT_BIT: u32 = 1 << 31;
/// Half-thickness of the floor slab, whose top is z = 0.
const FLOOR_HALF_THICKNESS: f32 = 0.05;
const FLOOR_HALF_SIZE: f32 = 5.0;

/// A solar panel as seen from its segment's body.
#[derive(Clone, Debug)]
pub(crate) struct LocalPanel {
    pub segment: usize,
    pub normal: Vector,
    /// The same normal in f64, for the angular movement.
    pub normal_f64: Vector3<f64>,
    pub ray_origins: [Vector; 5],
}

/// One servo in the world.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LocalJoint {
    pub handle: MultibodyJointHandle,
    pub parent_segment: usize,
    pub child_segment: usize,
    /// The hinge point in the parent body's frame and in the child's.
    pub anchor_in_parent: Vector,
    pub anchor_in_child: Vector,
    /// The hinge's torque share: its motor's gains are the servo model's
    /// times this (1 for a servo).
    pub gain_scale: f32,
}

/// The self-collision filter as rapier's contact-modification hook: the
/// solver contacts of a manifold between two boxes the filter keeps apart
/// are dropped.
pub(crate) struct SelfCollisionHooks {
    /// The body plan's shape behind each part of each robot collider
    /// (a compound's parts in order).
    pub shapes: HashMap<ColliderHandle, Vec<usize>>,
    pub filter: SelfCollision,
}

impl SelfCollisionHooks {
    /// Whether the manifold between part `sub1` of `collider1` and part
    /// `sub2` of `collider2` is between boxes the filter keeps apart.
    pub fn excludes(
        &self,
        collider1: ColliderHandle,
        sub1: u32,
        collider2: ColliderHandle,
        sub2: u32,
    ) -> bool {
        let shape = |c: ColliderHandle, sub: u32| {
            self.shapes
                .get(&c)
                .and_then(|parts| parts.get(sub as usize).copied())
        };
        match (shape(collider1, sub1), shape(collider2, sub2)) {
            (Some(a), Some(b)) => !self.filter.may_collide(a, b),
            _ => false,
        }
    }
}

impl PhysicsHooks for SelfCollisionHooks {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        if let ModifiableContacts::Rigid(contacts) = &mut context.contacts
            && self.excludes(
                context.collider1,
                contacts.manifold.subshape1,
                context.collider2,
                contacts.manifold.subshape2,
            )
        {
            contacts.solver_contacts.clear();
        }
    }
}

/// The simulated robot and its world.
pub(crate) struct RobotWorld {
    pub world: PhysicsWorld,
    /// The self-collision filter, to step the world with.
    pub hooks: SelfCollisionHooks,
    pub bodies: Vec<RigidBodyHandle>,
    pub joints: Vec<LocalJoint>,
    pub panels: Vec<LocalPanel>,
    pub floor: ColliderHandle,
}

/// How the servo tree is cut into rapier multibodies.
///
/// Branches that leave the fixed base do not push on each other (the base
/// takes every load), so their joint-space mass matrix is block-diagonal.
/// rapier 0.36 builds and factors each multibody's mass matrix densely
/// every step (cost ~ links · dofs² for the product, dofs³ for the LU), and
/// its motor and limit constraints are as long as the multibody has dofs;
/// one multibody per base branch, each hung on a fixed body of its own at
/// the base, gives the same motion for less (~25 % less time for the
/// benchmark's 15-module robot). Not always the same bits: the solver then
/// meets the constraints in another order, and chaotic robots amplify the
/// round-off (`sim.rs` tests how far apart the two layouts end up).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum MultibodyLayout {
    /// One multibody for the whole robot; kept to test the split against.
    #[cfg_attr(not(test), allow(dead_code))]
    Single,
    /// One multibody per branch that leaves the base segment.
    PerBaseBranch,
}

/// How a segment's boxes become colliders.
///
/// rapier recomputes the bounding box of every collider of a moving body
/// at every step and keeps each in its broad phase, so ~60 box colliders
/// on 9 bodies cost it more than ~15 compounds (whose parts' boxes are
/// fixed in the body's frame). A compound meets the floor or another
/// segment with one manifold per touching box, like separate boxes do,
/// as long as rapier's contact clustering (which would merge those into
/// at most 4 points per contact plane) is off; it is (see `build`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ColliderLayout {
    /// One cuboid collider per box; kept to test the compounds against.
    #[cfg_attr(not(test), allow(dead_code))]
    PerBox,
    /// Per segment, one compound of its panels' boxes and one of the rest.
    Compound,
}

fn segment_bit(s: usize) -> u32 {
    // Segments beyond 30 (the lab's inventory makes at most 19) would
    // share the last bit, and not collide with each other.
    1 << s.min(30)
}

/// An empty world with the settings' integration parameters.
fn new_world(settings: &PhysicsSettings, physics_dt: f64) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = physics_dt as f32;
    world.integration_parameters.num_solver_iterations = settings.solver_iterations;
    world.integration_parameters.length_unit = settings.length_unit;
    // One manifold per touching box, as separate box colliders would
    // have (see `ColliderLayout`).
    world.integration_parameters.contact_clustering = false;
    world
        .integration_parameters
        .contact_softness
        .natural_frequency = settings.contact_frequency;
    world
}

/// What segment `s`'s colliders may touch: nothing without contacts;
/// otherwise the environment and every other segment (the pairs of boxes
/// that touch by construction are dropped by [`SelfCollisionHooks`]).
fn segment_groups(s: usize, settings: &PhysicsSettings, all_segments: u32) -> InteractionGroups {
    if !settings.contacts {
        return InteractionGroups::none();
    }
    InteractionGroups::new(
        Group::from_bits_retain(segment_bit(s)),
        Group::from_bits_retain((all_segments & !segment_bit(s)) | ENVIRONMENT_BIT),
        InteractionTestMode::And,
    )
}

/// The colliders of a segment's boxes `parts` (in the segment's frame at
/// `frame`), as the layout has them, each with its mass.
fn segment_colliders(
    parts: &[&PlacedShape],
    frame: &Isometry3<f64>,
    layout: ColliderLayout,
) -> Vec<ColliderBuilder> {
    let boxes = parts.iter().map(|shape| {
        let h = &shape.obb.half_extents;
        (
            pose(&(frame.inverse() * shape.obb.pose)),
            Vector::new(h.x as f32, h.y as f32, h.z as f32),
            shape.mass as f32,
        )
    });
    match layout {
        ColliderLayout::PerBox => boxes
            .map(|(local, half, mass)| {
                let collider = ColliderBuilder::cuboid(half.x, half.y, half.z).position(local);
                if mass > 0.0 {
                    collider.mass(mass)
                } else {
                    collider.density(0.0)
                }
            })
            .collect(),
        ColliderLayout::Compound => {
            let mut mass_properties = MassProperties::default();
            let mut shapes = Vec::with_capacity(parts.len());
            for (local, half, mass) in boxes {
                // As rapier's `ColliderBuilder::mass` does: the
                // shape's unit-density properties scaled to the mass.
                let mut unit = MassProperties::from_cuboid(1.0, half);
                if mass > 0.0 {
                    unit.set_mass(mass, true);
                    mass_properties += unit.transform_by(&local);
                }
                shapes.push((local, SharedShape::cuboid(half.x, half.y, half.z)));
            }
            vec![ColliderBuilder::compound(shapes).mass_properties(mass_properties)]
        }
    }
}

/// The floor and the environment's obstacles, on a fixed ground body;
/// returns the floor's collider (light rays ignore it).
fn insert_environment(
    world: &mut PhysicsWorld,
    plan: &BodyPlan,
    settings: &PhysicsSettings,
    all_segments: u32,
) -> ColliderHandle {
    let environment_groups = InteractionGroups::new(
        Group::from_bits_retain(ENVIRONMENT_BIT),
        Group::from_bits_retain(all_segments),
        InteractionTestMode::And,
    );
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    let floor = world.insert_collider(
        ColliderBuilder::cuboid(FLOOR_HALF_SIZE, FLOOR_HALF_SIZE, FLOOR_HALF_THICKNESS)
            .translation(Vector::new(0.0, 0.0, -FLOOR_HALF_THICKNESS))
            .collision_groups(environment_groups)
            .friction(settings.friction),
        Some(ground),
    );
    for obstacle in plan.environment.obstacles() {
        let h = obstacle.half_extents;
        world.insert_collider(
            ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                .position(pose(&obstacle.pose))
                .collision_groups(environment_groups)
                .friction(settings.friction),
            Some(ground),
        );
    }
    floor
}

/// One multibody revolute joint per servo, with its ±90° limits and its
/// force-based motor, and none of rapier's default joint damping.
fn insert_servo_joints(
    world: &mut PhysicsWorld,
    plan: &BodyPlan,
    settings: &PhysicsSettings,
    bodies: &[RigidBodyHandle],
    layout: MultibodyLayout,
) -> Vec<LocalJoint> {
    let mut joints = Vec::with_capacity(plan.joints.len());
    for joint in &plan.joints {
        let parent = &plan.segments[joint.parent_segment];
        let child = &plan.segments[joint.child_segment];
        // The child's frame sits on the hinge with x along the axis.
        let frame1 = parent.frame.inverse() * child.frame;
        let data = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(pose(&frame1))
            .local_frame2(Pose::IDENTITY)
            .limits(
                JointAxis::AngX,
                [joint.lower_limit as f32, joint.upper_limit as f32],
            )
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .motor_position(
                JointAxis::AngX,
                0.0,
                settings.stiffness * joint.torque_share() as f32,
                settings.damping * joint.torque_share() as f32,
            )
            .motor_max_force(JointAxis::AngX, joint.max_torque as f32)
            // A segment meets its parent as any other: the filter keeps
            // apart only the boxes that touch by construction.
            .contacts_enabled(true)
            .build();
        let parent_body = if layout == MultibodyLayout::PerBaseBranch && joint.parent_segment == 0 {
            // This branch's own fixed root, where the base is; the
            // base's colliders stay on the base body.
            world.insert_body(RigidBodyBuilder::fixed().pose(pose(&plan.segments[0].frame)))
        } else {
            bodies[joint.parent_segment]
        };
        let handle = world
            .insert_multibody_joint(parent_body, bodies[joint.child_segment], data)
            .expect("a body plan is a tree, so every joint extends the multibody");
        joints.push(LocalJoint {
            handle,
            parent_segment: joint.parent_segment,
            child_segment: joint.child_segment,
            anchor_in_parent: point3(&(parent.frame.inverse() * joint.anchor)),
            anchor_in_child: Vector::ZERO,
            gain_scale: joint.torque_share() as f32,
        });
    }
    // rapier gives every free angular dof of a multibody a damping of
    // 0.1 N·m·s/rad when its link is added (`default_damping`); it acts
    // outside the servo's torque cap, as the motor's back-EMF does, so each
    // hinge's dof gets the back-EMF of the servo model (docs/model.md §2)
    // and every other dof none. (After every joint is in: adding a link to
    // a multibody copies the damping of the ones it merges.)
    for joint in &joints {
        if let Some((multibody, _)) = world.multibody_joints.get_mut(joint.handle) {
            multibody.damping_mut().fill(0.0);
        }
    }
    for (joint, spec) in joints.iter().zip(&plan.joints) {
        if let Some((multibody, link)) = world.multibody_joints.get_mut(joint.handle) {
            let dof = multibody.link(link).map(|l| l.assembly_id());
            if let Some(dof) = dof {
                multibody.damping_mut()[dof] = spec.back_emf() as f32;
            }
        }
    }
    joints
}

/// The panels with their normals and ray origins in their segments' frames.
fn local_panels(plan: &BodyPlan) -> Vec<LocalPanel> {
    plan.panels
        .iter()
        .map(|p| {
            let inv = plan.segments[p.segment].frame.inverse();
            LocalPanel {
                segment: p.segment,
                normal: vec3(&(inv * p.normal)),
                normal_f64: inv * p.normal,
                ray_origins: p.ray_origins.map(|o| point3(&(inv * o))),
            }
        })
        .collect()
}

impl RobotWorld {
    /// The rapier world of `plan`, in stages whose order is part of the
    /// result (rapier numbers bodies and colliders as they go in): the
    /// segments' bodies, their colliders, the floor and obstacles, the
    /// broad phase, the servo joints, the panels in their segments' frames.
    pub fn build(
        plan: &BodyPlan,
        settings: &PhysicsSettings,
        physics_dt: f64,
        layout: MultibodyLayout,
        colliders: ColliderLayout,
    ) -> RobotWorld {
        let mut world = new_world(settings, physics_dt);
        let all_segments: u32 = plan
            .segments
            .iter()
            .map(|s| segment_bit(s.id))
            .fold(0, |a, b| a | b);
        let mut bodies = Vec::with_capacity(plan.segments.len());
        for seg in &plan.segments {
            // Every body starts fixed; see the broad-phase note below.
            let builder = RigidBodyBuilder::fixed().can_sleep(false);
            bodies.push(world.insert_body(builder.pose(pose(&seg.frame))));
        }
        let filter = SelfCollision::of(plan);
        let mut shapes = HashMap::new();
        for seg in &plan.segments {
            for panels in [false, true] {
                let parts: Vec<usize> = (0..plan.shapes.len())
                    .filter(|&i| {
                        let sh = &plan.shapes[i];
                        sh.segment == seg.id && sh.is_panel == panels
                    })
                    .collect();
                if parts.is_empty() {
                    continue;
                }
                let placed: Vec<&PlacedShape> = parts.iter().map(|&i| &plan.shapes[i]).collect();
                let groups = segment_groups(seg.id, settings, all_segments);
                let per_collider: Vec<Vec<usize>> = match colliders {
                    ColliderLayout::PerBox => parts.iter().map(|&i| vec![i]).collect(),
                    ColliderLayout::Compound => vec![parts.clone()],
                };
                let touches_by_construction = |own: &[usize]| {
                    own.iter()
                        .any(|&a| filter.excluded().iter().any(|&(x, y)| x == a || y == a))
                };
                for (collider, own) in segment_colliders(&placed, &seg.frame, colliders)
                    .into_iter()
                    .zip(per_collider)
                {
                    let hooks = if touches_by_construction(&own) {
                        ActiveHooks::MODIFY_SOLVER_CONTACTS
                    } else {
                        ActiveHooks::empty()
                    };
                    let handle = world.insert_collider(
                        collider
                            .collision_groups(groups)
                            .active_hooks(hooks)
                            .friction(settings.friction),
                        Some(bodies[seg.id]),
                    );
                    shapes.insert(handle, own);
                }
            }
        }
        let floor = insert_environment(&mut world, plan, settings, all_segments);
        // Build the broad phase now, so that scene queries (light rays)
        // already see every collider at t = 0, before the first step.
        // rapier 0.36's collision pipeline consumes the bodies' change flags
        // without registering dynamic bodies with the island manager, which
        // would leave them inert; so the bodies go in fixed and turn dynamic
        // afterwards, a change the next physics step registers properly.
        world.detect_collisions(&(), &());
        for seg in plan.segments.iter().filter(|s| s.parent.is_some()) {
            world.bodies[bodies[seg.id]].set_body_type(RigidBodyType::Dynamic, true);
        }
        let joints = insert_servo_joints(&mut world, plan, settings, &bodies, layout);
        RobotWorld {
            world,
            hooks: SelfCollisionHooks { shapes, filter },
            bodies,
            joints,
            panels: local_panels(plan),
            floor,
        }
    }

    /// The same robot for collision detection only (the articulated core
    /// moves it): no joints, every segment a kinematic body, and contacts
    /// generated between kinematic and fixed bodies too.
    pub fn build_kinematic(plan: &BodyPlan, settings: &PhysicsSettings) -> RobotWorld {
        let mut robot = RobotWorld::build(
            plan,
            settings,
            settings.physics_dt,
            MultibodyLayout::PerBaseBranch,
            ColliderLayout::Compound,
        );
        for seg in plan.segments.iter().filter(|s| s.parent.is_some()) {
            let handle = robot.bodies[seg.id];
            robot
                .world
                .multibody_joints
                .remove_multibody_articulations(handle, false);
            robot.world.bodies[handle].set_body_type(RigidBodyType::KinematicPositionBased, false);
        }
        let handles: Vec<ColliderHandle> = robot.world.colliders.iter().map(|(h, _)| h).collect();
        for h in handles {
            robot.world.colliders[h].set_active_collision_types(ActiveCollisionTypes::all());
        }
        robot.joints.clear();
        robot.world.detect_collisions(&robot.hooks, &());
        robot
    }

    /// Whether a contact pair touches (a point at or below zero distance,
    /// not merely within the prediction distance) between boxes the
    /// self-collision filter lets meet.
    pub fn touching(&self, pair: &ContactPair) -> bool {
        pair.manifolds().iter().any(|m| {
            !self
                .hooks
                .excludes(pair.collider1, m.subshape1, pair.collider2, m.subshape2)
                && m.points.iter().any(|p| p.dist <= 0.0)
        })
    }

    /// Measured joint angle of servo `j`, rad.
    pub fn angle(&self, j: usize) -> f32 {
        self.world
            .multibody_joints
            .get(self.joints[j].handle)
            .and_then(|(mb, link)| mb.link(link))
            .map_or(f32::NAN, |l| l.joint().coords()[3])
    }

    /// Sets servo `j`'s motor to hold `position` while moving at `velocity`.
    pub fn set_motor(
        &mut self,
        j: usize,
        position: f32,
        velocity: f32,
        settings: &PhysicsSettings,
    ) {
        let scale = self.joints[j].gain_scale;
        if let Some((mb, link)) = self.world.multibody_joints.get_mut(self.joints[j].handle)
            && let Some(l) = mb.link_mut(link)
        {
            l.joint.data.set_motor(
                JointAxis::AngX,
                position,
                velocity,
                settings.stiffness * scale,
                settings.damping * scale,
            );
        }
    }

    /// Hands rapier servo `j`'s ±90° limit constraint only if it can act
    /// in the coming step of length `h` (its motor just set to move at
    /// `motor_velocity`).
    ///
    /// rapier 0.36 builds a limit constraint for every limited joint at every
    /// step, and each costs a solve with the multibody's mass matrix; but
    /// the constraint pushes only on a joint already past its limit at the
    /// start of the step (its impulse is clamped to 0 otherwise), and it
    /// clamps the motor's target velocity only where that would cross the
    /// limit within the step. A joint farther from both limits than
    /// h · (|joint velocity| + |motor velocity|) can do neither, so there
    /// the limit is left out: the same bits (up to the sign of a zero),
    /// less work; `sim.rs` tests it against limits that are always on.
    /// This holds for one solver iteration per step, where the constraint
    /// is built once, from the step's starting angle; with more, rapier
    /// rebuilds it mid-step, and the caller keeps the limits on.
    pub fn arm_limit(&mut self, j: usize, motor_velocity: f32, h: f32) {
        let Some((mb, id)) = self.world.multibody_joints.get_mut(self.joints[j].handle) else {
            return;
        };
        let speed = mb
            .link(id)
            .map_or(f32::INFINITY, |l| mb.joint_velocity(l)[0].abs());
        let Some(l) = mb.link_mut(id) else {
            return;
        };
        let limits = &l.joint.data.limits[JointAxis::AngX as usize];
        let (min, max) = (limits.min, limits.max);
        let angle = l.joint.coords()[3];
        // Half as much again as the step can cover, so round-off cannot matter.
        let reach = h * (speed + motor_velocity.abs()) * 1.5 + 1e-3;
        if angle > min + reach && angle < max - reach {
            l.joint.data.limit_axes.remove(JointAxesMask::ANG_X);
        } else {
            l.joint.data.limit_axes.insert(JointAxesMask::ANG_X);
        }
    }

    pub fn body_pose(&self, segment: usize) -> Pose {
        *self.world.bodies[self.bodies[segment]].position()
    }

    /// Puts every robot body back on its multibody link's pose where the two
    /// differ.
    ///
    /// A multibody link's rigid body should always sit where forward
    /// kinematics puts it, but rapier 0.36 now and then (2 of 300 random
    /// robots, for one physics step, early in the episode) leaves one link's
    /// body integrated on its own, millimetres off its hinge, until the next
    /// step's kinematics overwrites it. Rays and the next contacts would see
    /// that stray pose, so it is corrected after every step. Normally the
    /// poses are equal bit for bit and nothing is touched. (The joint angles
    /// are the multibody's own coordinates, never affected; the stray body's
    /// velocity is left as rapier has it, for that one step; the hinge gap
    /// the accuracy bench reports is measured on the corrected poses, i.e.
    /// on what rays and contacts use.)
    pub fn resync_multibody_poses(&mut self) {
        let mut moved = false;
        for &handle in &self.bodies {
            let Some(link) = self.world.multibody_joints.rigid_body_link(handle).copied() else {
                continue;
            };
            let Some(pose) = self
                .world
                .multibody_joints
                .get_multibody(link.multibody)
                .and_then(|mb| mb.link(link.id))
                .map(|l| *l.local_to_world())
            else {
                continue;
            };
            // Look before touching: a mutable index marks the body modified,
            // which makes rapier redo its bookkeeping (and changes bits).
            if *self.world.bodies[handle].position() != pose {
                self.world.bodies[handle].set_position(pose, false);
                moved = true;
            }
        }
        if moved {
            // Rays are cast before the next step: give them colliders where
            // the bodies now are (the broad phase's boxes follow at that step).
            self.world
                .bodies
                .propagate_modified_body_positions_to_colliders(&mut self.world.colliders);
        }
    }

    /// Distance between the hinge point as carried by the parent body and
    /// by the child body: 0 for a perfect joint.
    pub fn joint_gap(&self, j: usize) -> f32 {
        let joint = &self.joints[j];
        let a = self
            .body_pose(joint.parent_segment)
            .transform_point(joint.anchor_in_parent);
        let b = self
            .body_pose(joint.child_segment)
            .transform_point(joint.anchor_in_child);
        (a - b).length()
    }
}
