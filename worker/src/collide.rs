//! Collision detection for the articulated core: where the robot's boxes
//! touch the floor, the obstacles and each other, as contact points.
//!
//! Every collider of these robots is a box and the floor is the plane
//! z = 0, so the work is small and known in advance; this module does it
//! without a physics world:
//!
//! - **Broad phase by hand**: the candidate pairs are fixed when the robot
//!   is built (each moving box with the floor, each obstacle and each box
//!   of the fixed base segment the self-collision filter lets it meet;
//!   boxes of two moving segments the filter lets meet, panels as every
//!   other part), and a pair is looked at only when its bounding spheres
//!   come within the prediction distance. rapier's broad phase,
//!   which rebuilds its tree for every moved body each step, costs more
//!   than the whole rest of a contact-free step on these robots.
//! - **Margins carried over steps**: a pair (or a box and the floor) found
//!   apart by a margin is not looked at again until its segments could
//!   have moved that far: each step, every segment's largest displacement
//!   of any of its points is bounded (its sphere's centre moved, plus its
//!   rotation's change times the sphere's radius) and taken off the
//!   margins. The bound is conservative, so the points found are exactly
//!   those of looking at every pair every step (a test holds them equal
//!   over whole episodes). Margins are kept for the boxes of two segments
//!   as a group (their segments' spheres), and for each pair in a group
//!   whose spheres meet: most steps, most pairs cost nothing.
//! - **Box on floor by hand**, in f64: the corners within the prediction
//!   distance of the plane (a box's lowest points are corners), at the
//!   midpoint between corner and plane, normal +z. This is what parry's
//!   box–box manifold gives against the floor slab, in a few
//!   multiplications.
//! - **Box on box by parry** (rapier's narrow phase): its cuboid–cuboid
//!   manifold (separating axes and face clipping), kept per pair so its
//!   feature ids follow a point from step to step.
//!
//! The base segment is fixed, so its boxes are looked at as the obstacles
//! are (fixed boxes), each against the moving boxes the filter lets it
//! meet.

use crate::articulated::MAX_HINGES;
use crate::self_collision::SelfCollision;
use crate::settings::PhysicsSettings;
use crate::world::{RobotWorld, pose};
use nalgebra::{Isometry3, Matrix3, Vector3};
use pulvinus_common::BodyPlan;
use rapier3d::parry::query::ContactManifold;
use rapier3d::parry::query::details::contact_manifold_cuboid_cuboid;
use rapier3d::parry::shape::Cuboid;
use rapier3d::prelude::{ColliderHandle, Pose, RigidBodyHandle, Vector};

/// A contact point between a robot segment and the floor, an obstacle or
/// another segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPoint {
    /// The joints that turn the two sides (None: the world, or the base).
    /// The normal points from the first side to the second.
    pub joints: [Option<usize>; 2],
    /// Where it acts, m (midway between the two surfaces).
    pub point: Vector3<f64>,
    pub normal: Vector3<f64>,
    /// Signed distance, m (negative: penetrating).
    pub gap: f64,
    /// Which point this is, stable while it lasts (pair, features).
    pub key: [u32; 4],
}

/// One box of a moving segment, in its segment's frame.
struct RobotBox {
    joint: usize,
    /// Its place in the body plan's shapes.
    shape: usize,
    /// Rotation and centre in the segment's frame (the frame at the hinge).
    rotation: Matrix3<f64>,
    centre: Vector3<f64>,
    half: Vector3<f64>,
    cuboid: Cuboid,
    radius: f64,
}

/// What a box can meet besides the floor.
enum Other {
    /// A fixed box: an obstacle, or a box of the base segment.
    Fixed(usize),
    /// A box of another moving segment.
    Box(usize),
}

struct Pair {
    first: usize,
    other: Other,
    manifold: ContactManifold<(), ()>,
}

/// The pairs between one segment and another segment or an obstacle.
struct Group {
    joint: usize,
    /// The other segment's joint, or `MAX_HINGES` + the fixed box's index.
    other: usize,
    pairs: std::ops::Range<usize>,
    /// As a pair's (`Detector::pair_margin`), for the two segments'
    /// bounding spheres (or the segment's and the fixed box's).
    margin: f64,
    /// While the group is near: what its segments may have moved since its
    /// pairs' margins were last brought up to date, and the smallest of
    /// those margins then. Until the one passes the other no pair can need
    /// a look, so the pairs are not visited (most steps of a robot whose
    /// neighbouring segments' spheres overlap).
    pending: f64,
    nearest: f64,
    /// While the group is near: how far its spheres overlapped (less the
    /// prediction distance) when last measured, less what its segments
    /// have moved since. While positive they still overlap, and are not
    /// measured again.
    inside: f64,
}

/// A box that never moves: an obstacle of the environment, or a box of the
/// base segment (fixed to the world), in world coordinates.
struct Fixed {
    rotation: Matrix3<f64>,
    centre: Vector3<f64>,
    cuboid: Cuboid,
    radius: f64,
    /// The base box's place in the body plan's shapes (None: an obstacle,
    /// which every box meets).
    shape: Option<usize>,
}

/// A segment's bounding sphere, in its frame.
#[derive(Clone, Copy)]
struct Sphere {
    centre: Vector3<f64>,
    radius: f64,
}

/// The core's collision detector for one robot in its environment.
pub struct Detector {
    /// Each moving segment's bounding sphere, by the joint that turns it.
    spheres: [Option<Sphere>; MAX_HINGES],
    groups: Vec<Group>,
    /// Each segment's rotation and its sphere's centre (world) at the last
    /// call, and whether there was one.
    last_rotation: [Matrix3<f64>; MAX_HINGES],
    last_centre: [Vector3<f64>; MAX_HINGES],
    seen: bool,
    boxes: Vec<RobotBox>,
    fixed: Vec<Fixed>,
    pairs: Vec<Pair>,
    /// Each pair's margin: how far apart the two boxes' bounding spheres
    /// are beyond the prediction distance, less what their segments may
    /// have moved since (≤ 0: look). Apart from the pairs, so that passing
    /// over a group's pairs reads one short run of memory.
    pair_margin: Vec<f64>,
    /// Each box's rotation and centre in the world, if placed this call.
    placed: Vec<Option<(Matrix3<f64>, Vector3<f64>)>>,
    /// Each box's height above the prediction distance, less what its
    /// segment may have moved since (≤ 0: look).
    floor_margin: Vec<f64>,
    prediction: f64,
    /// False: every margin is dropped each call (every pair looked at every
    /// step), for the test that holds the two ways equal.
    carry_margins: bool,
}

/// Key of the floor in a contact's key.
const FLOOR: u32 = u32::MAX;

impl Detector {
    /// The detector for `plan`, reporting points within `prediction` m.
    /// It precomputes, once per robot, everything `find` reads: each box in
    /// its segment's frame, the fixed boxes in the world, the segments'
    /// spheres, the pairs the self-collision filter lets meet and parry's
    /// shapes.
    pub fn new(plan: &BodyPlan, prediction: f64) -> Detector {
        let filter = SelfCollision::of(plan);
        let cuboid =
            |h: &Vector3<f64>| Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32));
        let mut boxes = Vec::new();
        let mut fixed: Vec<Fixed> = plan
            .environment
            .obstacles()
            .iter()
            .map(|o| Fixed {
                rotation: o.pose.rotation.to_rotation_matrix().into_inner(),
                centre: o.pose.translation.vector,
                cuboid: cuboid(&o.half_extents),
                radius: o.half_extents.norm(),
                shape: None,
            })
            .collect();
        for (index, shape) in plan.shapes.iter().enumerate() {
            let segment = &plan.segments[shape.segment];
            let h = shape.obb.half_extents;
            let Some(joint) = segment.joint else {
                fixed.push(Fixed {
                    rotation: shape.obb.pose.rotation.to_rotation_matrix().into_inner(),
                    centre: shape.obb.pose.translation.vector,
                    cuboid: cuboid(&h),
                    radius: h.norm(),
                    shape: Some(index),
                });
                continue;
            };
            let local = segment.frame.inverse() * shape.obb.pose;
            boxes.push(RobotBox {
                joint,
                shape: index,
                rotation: local.rotation.to_rotation_matrix().into_inner(),
                centre: local.translation.vector,
                half: h,
                cuboid: cuboid(&h),
                radius: h.norm(),
            });
        }
        // Pairs the filter lets collide, but for the pairs of a segment and
        // its parent that the hinge between them keeps apart (they never
        // touch: looking at them would find points that never push).
        let meets = |a: usize, b: usize| {
            filter.may_collide(a, b)
                && !SelfCollision::apart_along_hinge(plan, a, b, crate::self_collision::TOUCHING)
        };
        let mut pairs = Vec::new();
        for (i, b) in boxes.iter().enumerate() {
            for (f, other) in fixed.iter().enumerate() {
                if other.shape.is_none_or(|s| meets(b.shape, s)) {
                    pairs.push(Pair {
                        first: i,
                        other: Other::Fixed(f),
                        manifold: ContactManifold::new(),
                    });
                }
            }
            for (j, c) in boxes.iter().enumerate().skip(i + 1) {
                if meets(b.shape, c.shape) {
                    pairs.push(Pair {
                        first: i,
                        other: Other::Box(j),
                        manifold: ContactManifold::new(),
                    });
                }
            }
        }
        // Pairs of the same two segments (or segment and fixed box) side by
        // side: the order their points are reported in.
        let side = |pair: &Pair| {
            (
                boxes[pair.first].joint,
                match pair.other {
                    Other::Fixed(f) => MAX_HINGES + f,
                    Other::Box(j) => boxes[j].joint,
                },
            )
        };
        pairs.sort_by_key(|p| side(p));
        let mut groups: Vec<Group> = Vec::new();
        for (i, pair) in pairs.iter().enumerate() {
            let (a, b) = side(pair);
            match groups.last_mut() {
                Some(g) if g.joint == a && g.other == b => g.pairs.end = i + 1,
                _ => groups.push(Group {
                    joint: a,
                    other: b,
                    pairs: i..i + 1,
                    margin: 0.0,
                    pending: 0.0,
                    nearest: 0.0,
                    inside: 0.0,
                }),
            }
        }
        let mut spheres = [None; MAX_HINGES];
        for (joint, sphere) in spheres.iter_mut().enumerate() {
            let own: Vec<&RobotBox> = boxes.iter().filter(|b| b.joint == joint).collect();
            if own.is_empty() {
                continue;
            }
            let centre = own.iter().map(|b| b.centre).sum::<Vector3<f64>>() / own.len() as f64;
            let radius = own
                .iter()
                .map(|b| (b.centre - centre).norm() + b.radius)
                .fold(0.0, f64::max);
            *sphere = Some(Sphere { centre, radius });
        }
        Detector {
            spheres,
            groups,
            last_rotation: [Matrix3::zeros(); MAX_HINGES],
            last_centre: [Vector3::zeros(); MAX_HINGES],
            seen: false,
            placed: vec![None; boxes.len()],
            floor_margin: vec![0.0; boxes.len()],
            pair_margin: vec![0.0; pairs.len()],
            carry_margins: true,
            boxes,
            fixed,
            pairs,
            prediction,
        }
    }

    /// The same detector looking at every pair at every call, its margins
    /// not carried over: the reference the margins are tested against.
    pub fn without_margins(plan: &BodyPlan, prediction: f64) -> Detector {
        Detector {
            carry_margins: false,
            ..Detector::new(plan, prediction)
        }
    }

    /// The contact points with the segments where `rotation[j]` and
    /// `origin[j]` put the frame of the segment that joint j turns.
    ///
    /// Long on purpose: one pass of the broad phase and the narrow phase
    /// (each segment's sphere and how far it moved, then the floor, the
    /// fixed boxes and the filtered segment pairs, each culled by spheres and
    /// separating axes before parry is asked) over the detector's cached
    /// bounds, in one fixed order so the contacts come out the same on
    /// every run.
    pub fn find(
        &mut self,
        rotation: &[Matrix3<f64>],
        origin: &[Vector3<f64>],
        out: &mut Vec<ContactPoint>,
    ) {
        out.clear();
        let prediction = self.prediction;
        // How far any point of each segment may have moved since the last
        // call (infinite on the first), with room for rounding.
        let mut moved = [f64::INFINITY; MAX_HINGES];
        // Each segment's sphere's centre where it is now.
        let mut centres = [Vector3::zeros(); MAX_HINGES];
        let carried = self.seen && self.carry_margins;
        for (j, sphere) in self.spheres.iter().enumerate() {
            let Some(s) = sphere else { continue };
            centres[j] = origin[j] + rotation[j] * s.centre;
            if carried {
                let centre = centres[j] - self.last_centre[j];
                let turn = (rotation[j] - self.last_rotation[j]).norm();
                moved[j] = (centre.norm() + turn * s.radius) * (1.0 + 1e-9) + 1e-12;
            }
            self.last_rotation[j] = rotation[j];
            self.last_centre[j] = centres[j];
        }
        self.seen = true;
        self.placed.iter_mut().for_each(|p| *p = None);
        let boxes = &self.boxes;
        let placed = &mut self.placed;
        let mut place = |i: usize| -> (Matrix3<f64>, Vector3<f64>) {
            *placed[i].get_or_insert_with(|| {
                let b = &boxes[i];
                let r = &rotation[b.joint];
                (r * b.rotation, origin[b.joint] + r * b.centre)
            })
        };
        for (i, b) in boxes.iter().enumerate() {
            let margin = &mut self.floor_margin[i];
            *margin -= moved[b.joint];
            if *margin > 0.0 {
                continue;
            }
            let pose = place(i);
            // The box's lowest point: its centre less its extent along z.
            let reach = (0..3)
                .map(|a| pose.0[(2, a)].abs() * b.half[a])
                .sum::<f64>();
            *margin = pose.1.z - reach - prediction;
            if *margin <= 0.0 {
                floor_contacts(i as u32, b, &pose, prediction, out);
            }
        }
        let spheres = &self.spheres;
        let sphere = |j: usize| spheres[j].map(|s| (centres[j], s.radius));
        for group in &mut self.groups {
            let (a, b) = (group.joint, group.other);
            let step = moved[a] + if b < MAX_HINGES { moved[b] } else { 0.0 };
            group.margin -= step;
            if group.margin > 0.0 {
                continue;
            }
            // Spheres that overlapped by more than their segments have
            // moved since still overlap: only a group that may have come
            // apart is measured again.
            group.inside -= step;
            if group.inside <= 0.0 {
                let Some(first) = sphere(a) else { continue };
                let second = if b < MAX_HINGES {
                    sphere(b)
                } else {
                    let f = &self.fixed[b - MAX_HINGES];
                    Some((f.centre, f.radius))
                };
                let Some(second) = second else { continue };
                group.margin = (first.0 - second.0).norm() - (first.1 + second.1 + prediction);
                if group.margin > 0.0 {
                    // Apart: its pairs are looked at afresh once it is near.
                    self.pair_margin[group.pairs.clone()].fill(0.0);
                    group.pending = 0.0;
                    group.nearest = 0.0;
                    group.inside = 0.0;
                    for pair in &mut self.pairs[group.pairs.clone()] {
                        if !pair.manifold.points.is_empty() {
                            pair.manifold.clear();
                        }
                    }
                    continue;
                }
                group.inside = -group.margin;
            }
            group.pending += step;
            if group.nearest - group.pending > 0.0 {
                continue;
            }
            let step = std::mem::take(&mut group.pending);
            let mut nearest = f64::INFINITY;
            for pair_index in group.pairs.clone() {
                let margin = &mut self.pair_margin[pair_index];
                *margin -= step;
                if *margin > 0.0 {
                    nearest = nearest.min(*margin);
                    continue;
                }
                let pair = &mut self.pairs[pair_index];
                let first = &boxes[pair.first];
                let (joint2, cuboid2, radius2) = match pair.other {
                    Other::Fixed(f) => (None, &self.fixed[f].cuboid, self.fixed[f].radius),
                    Other::Box(j) => (Some(boxes[j].joint), &boxes[j].cuboid, boxes[j].radius),
                };
                let pose1 = place(pair.first);
                let pose2 = match pair.other {
                    Other::Fixed(f) => (self.fixed[f].rotation, self.fixed[f].centre),
                    Other::Box(j) => place(j),
                };
                let reach = first.radius + radius2 + prediction;
                let distance = (pose1.1 - pose2.1).norm();
                *margin = distance - reach;
                if *margin > 0.0 {
                    nearest = nearest.min(*margin);
                    if !pair.manifold.points.is_empty() {
                        pair.manifold.clear();
                    }
                    continue;
                }
                let pos12 = frame_pose(
                    &(pose1.0.transpose() * pose2.0),
                    pose1.0.transpose() * (pose2.1 - pose1.1),
                );
                contact_manifold_cuboid_cuboid(
                    &pos12,
                    &first.cuboid,
                    cuboid2,
                    prediction as f32,
                    &mut pair.manifold,
                );
                if pair.manifold.points.is_empty() {
                    // Apart, if nearer than their spheres say: the
                    // separating-axis gap is a lower bound on the boxes'
                    // distance (less room for parry's f32).
                    *margin = margin.max(separation(&pos12, &first.cuboid, cuboid2) - prediction);
                }
                nearest = nearest.min(*margin);
                let n = pair.manifold.local_n1;
                let normal = pose1.0 * Vector3::new(n.x as f64, n.y as f64, n.z as f64);
                for point in &pair.manifold.points {
                    let p = point.local_p1;
                    let p1 = pose1.1 + pose1.0 * Vector3::new(p.x as f64, p.y as f64, p.z as f64);
                    out.push(ContactPoint {
                        joints: [Some(first.joint), joint2],
                        point: p1 + normal * (point.dist as f64 / 2.0),
                        normal,
                        gap: point.dist as f64,
                        key: [pair_index as u32, point.fid1.0, point.fid2.0, 1],
                    });
                }
            }
            group.nearest = nearest;
        }
    }
}

/// A lower bound on the distance between two boxes (`pos12`: the second
/// in the first's frame), m: the largest gap along any separating axis
/// (the faces' normals and the edges' cross products, as parry's SAT finds
/// them), less a margin for its f32 arithmetic. Not positive when they
/// touch.
fn separation(pos12: &Pose, cuboid1: &Cuboid, cuboid2: &Cuboid) -> f64 {
    use rapier3d::parry::query::sat;
    let faces1 = sat::cuboid_cuboid_find_local_separating_normal_oneway(cuboid1, cuboid2, pos12).0;
    let faces2 =
        sat::cuboid_cuboid_find_local_separating_normal_oneway(cuboid2, cuboid1, &pos12.inverse())
            .0;
    let edges = sat::cuboid_cuboid_find_local_separating_edge_twoway(cuboid1, cuboid2, pos12).0;
    faces1.max(faces2).max(edges) as f64 - 1e-5
}

/// A frame given by its rotation matrix and origin, as rapier's pose.
fn frame_pose(rotation: &Matrix3<f64>, origin: Vector3<f64>) -> Pose {
    pose(&Isometry3::from_parts(
        origin.into(),
        // Closed form (`from_matrix` iterates).
        nalgebra::UnitQuaternion::from_rotation_matrix(
            &nalgebra::Rotation3::from_matrix_unchecked(*rotation),
        ),
    ))
}

/// The corners of box `b` (placed at `placed`) within `prediction` of the
/// floor, as contacts from the floor (normal +z) to the box.
fn floor_contacts(
    index: u32,
    b: &RobotBox,
    (r, centre): &(Matrix3<f64>, Vector3<f64>),
    prediction: f64,
    out: &mut Vec<ContactPoint>,
) {
    for corner in 0..8u32 {
        let sign = |a: u32| if corner >> a & 1 == 1 { 1.0 } else { -1.0 };
        let offset = r * Vector3::new(sign(0) * b.half.x, sign(1) * b.half.y, sign(2) * b.half.z);
        let p = centre + offset;
        if p.z <= prediction {
            out.push(ContactPoint {
                joints: [None, Some(b.joint)],
                point: Vector3::new(p.x, p.y, p.z / 2.0),
                normal: Vector3::z(),
                gap: p.z,
                key: [index, FLOOR, corner, 0],
            });
        }
    }
}

/// rapier's collision pipeline on kinematic copies of the segments (the
/// simulator's own compound colliders, under the same self-collision
/// filter), giving the same points: the reference [`Detector`] is tested
/// against.
pub struct RapierDetector {
    robot: RobotWorld,
    /// The joint that turns each segment (None: the base).
    segment_joint: Vec<Option<usize>>,
    body_segment: std::collections::HashMap<RigidBodyHandle, usize>,
}

impl RapierDetector {
    pub fn new(plan: &BodyPlan, settings: &PhysicsSettings) -> RapierDetector {
        let robot = RobotWorld::build_kinematic(plan, settings);
        let body_segment = robot
            .bodies
            .iter()
            .enumerate()
            .map(|(s, &h)| (h, s))
            .collect();
        RapierDetector {
            robot,
            segment_joint: plan.segments.iter().map(|s| s.joint).collect(),
            body_segment,
        }
    }

    /// As [`Detector::find`].
    pub fn find(
        &mut self,
        rotation: &[Matrix3<f64>],
        origin: &[Vector3<f64>],
        out: &mut Vec<ContactPoint>,
    ) {
        for (s, joint) in self.segment_joint.iter().enumerate() {
            if let Some(j) = *joint {
                self.robot.world.bodies[self.robot.bodies[s]]
                    .set_position(frame_pose(&rotation[j], origin[j]), false);
            }
        }
        self.robot.world.detect_collisions(&(), &());
        out.clear();
        let world = &self.robot.world;
        for pair in world.contact_pairs() {
            let side = |h: ColliderHandle| {
                world.colliders[h]
                    .parent()
                    .and_then(|b| self.body_segment.get(&b))
                    .and_then(|&s| self.segment_joint[s])
            };
            let joints = [side(pair.collider1), side(pair.collider2)];
            if joints == [None, None] {
                continue;
            }
            let collider1 = &world.colliders[pair.collider1];
            let (c1, c2) = (
                pair.collider1.into_raw_parts().0,
                pair.collider2.into_raw_parts().0,
            );
            for (m, manifold) in pair.manifolds().iter().enumerate() {
                if self.robot.hooks.excludes(
                    pair.collider1,
                    manifold.subshape1,
                    pair.collider2,
                    manifold.subshape2,
                ) {
                    continue;
                }
                let shape1 = *collider1.position()
                    * manifold.subshape_pos1().copied().unwrap_or(Pose::IDENTITY);
                let normal = shape1.rotation * manifold.local_n1;
                let normal = Vector3::new(normal.x as f64, normal.y as f64, normal.z as f64);
                for (index, point) in manifold.points.iter().enumerate() {
                    let p1 = shape1.transform_point(point.local_p1);
                    out.push(ContactPoint {
                        joints,
                        point: Vector3::new(p1.x as f64, p1.y as f64, p1.z as f64)
                            + normal * (point.dist as f64 / 2.0),
                        normal,
                        gap: point.dist as f64,
                        key: [c1, c2, m as u32, index as u32],
                    });
                }
            }
        }
    }
}
