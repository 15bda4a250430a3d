//! Collision detection for the articulated core: where the robot's boxes
//! touch the floor, the obstacles and each other, as contact points.
//!
//! Every collider of these robots is a box and the floor is the plane
//! z = 0, so the work is small and known in advance; this module does it
//! without a physics world:
//!
//! - **Broad phase by hand**: the candidate pairs are fixed when the robot
//!   is built (each moving box with the floor and each obstacle; boxes of
//!   segments the simulator's self-collision filter lets meet, panels only
//!   with the environment), and a pair is looked at only when its bounding
//!   spheres come within the prediction distance. rapier's broad phase,
//!   which rebuilds its tree for every moved body each step, costs more
//!   than the whole rest of a contact-free step on these robots.
//! - **Box on floor by hand**, in f64: the corners within the prediction
//!   distance of the plane (a box's lowest points are corners), at the
//!   midpoint between corner and plane, normal +z. This is what parry's
//!   box–box manifold gives against the floor slab, in a few
//!   multiplications.
//! - **Box on box by parry** (rapier's narrow phase): its cuboid–cuboid
//!   manifold (separating axes and face clipping), kept per pair so its
//!   feature ids follow a point from step to step.
//!
//! The base segment is fixed, so its boxes (which touch only fixed things
//! or are filtered out) are not looked at.

use crate::articulated::MAX_JOINTS;
use crate::settings::PhysicsSettings;
use crate::world::{RobotWorld, excluded_segments, pose};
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

/// One robot box, in its segment's frame.
struct RobotBox {
    joint: usize,
    segment: usize,
    /// Rotation and centre in the segment's frame (the frame at the hinge).
    rotation: Matrix3<f64>,
    centre: Vector3<f64>,
    half: Vector3<f64>,
    cuboid: Cuboid,
    radius: f64,
}

/// What a box can meet besides the floor.
enum Other {
    Obstacle(usize),
    Box(usize),
}

struct Pair {
    first: usize,
    other: Other,
    manifold: ContactManifold<(), ()>,
}

struct Obstacle {
    rotation: Matrix3<f64>,
    centre: Vector3<f64>,
    cuboid: Cuboid,
    radius: f64,
}

/// The pairs between one segment and another segment or an obstacle.
struct Group {
    joint: usize,
    /// The other segment's joint, or `MAX_JOINTS` + the obstacle's index.
    other: usize,
    pairs: std::ops::Range<usize>,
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
    spheres: [Option<Sphere>; MAX_JOINTS],
    groups: Vec<Group>,
    boxes: Vec<RobotBox>,
    obstacles: Vec<Obstacle>,
    pairs: Vec<Pair>,
    /// Each box's rotation and centre in the world this step.
    placed: Vec<(Matrix3<f64>, Vector3<f64>)>,
    prediction: f64,
}

/// Key of the floor in a contact's key.
const FLOOR: u32 = u32::MAX;

impl Detector {
    /// The detector for `plan`, reporting points within `prediction` m.
    pub fn new(plan: &BodyPlan, prediction: f64) -> Detector {
        let mut boxes = Vec::new();
        let mut panel = Vec::new();
        for shape in &plan.shapes {
            let segment = &plan.segments[shape.segment];
            let Some(joint) = segment.joint else {
                continue;
            };
            let h = shape.obb.half_extents;
            let local = segment.frame.inverse() * shape.obb.pose;
            boxes.push(RobotBox {
                joint,
                segment: shape.segment,
                rotation: local.rotation.to_rotation_matrix().into_inner(),
                centre: local.translation.vector,
                half: h,
                cuboid: Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32)),
                radius: h.norm(),
            });
            panel.push(shape.is_panel);
        }
        let obstacles: Vec<Obstacle> = plan
            .environment
            .obstacles()
            .iter()
            .map(|o| {
                let h = o.half_extents;
                Obstacle {
                    rotation: o.pose.rotation.to_rotation_matrix().into_inner(),
                    centre: o.pose.translation.vector,
                    cuboid: Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32)),
                    radius: h.norm(),
                }
            })
            .collect();
        let excluded: Vec<Vec<usize>> = plan
            .segments
            .iter()
            .map(|s| excluded_segments(plan, s.id))
            .collect();
        let mut pairs = Vec::new();
        for (i, b) in boxes.iter().enumerate() {
            for o in 0..obstacles.len() {
                pairs.push(Pair {
                    first: i,
                    other: Other::Obstacle(o),
                    manifold: ContactManifold::new(),
                });
            }
            if panel[i] {
                continue;
            }
            for (j, c) in boxes.iter().enumerate().skip(i + 1) {
                if !panel[j] && !excluded[b.segment].contains(&c.segment) {
                    pairs.push(Pair {
                        first: i,
                        other: Other::Box(j),
                        manifold: ContactManifold::new(),
                    });
                }
            }
        }
        // Pairs of the same two segments (or segment and obstacle) side by
        // side, so that a group whose segments are apart is passed over whole.
        let side = |pair: &Pair| {
            (
                boxes[pair.first].joint,
                match pair.other {
                    Other::Obstacle(o) => MAX_JOINTS + o,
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
                }),
            }
        }
        let mut spheres = [None; MAX_JOINTS];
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
            placed: vec![(Matrix3::identity(), Vector3::zeros()); boxes.len()],
            boxes,
            obstacles,
            pairs,
            prediction,
        }
    }

    /// The contact points with the segments where `rotation[j]` and
    /// `origin[j]` put the frame of the segment that joint j turns.
    pub fn find(
        &mut self,
        rotation: &[Matrix3<f64>],
        origin: &[Vector3<f64>],
        out: &mut Vec<ContactPoint>,
    ) {
        out.clear();
        let prediction = self.prediction;
        // Whole segments first: which can touch the floor, an obstacle, or
        // each other (by their bounding spheres); only their boxes are
        // placed and looked at.
        let mut world = [None; MAX_JOINTS];
        for (j, sphere) in self.spheres.iter().enumerate() {
            if let Some(s) = sphere {
                world[j] = Some((origin[j] + rotation[j] * s.centre, s.radius));
            }
        }
        let near = |a: (Vector3<f64>, f64), b: &Vector3<f64>, radius: f64| {
            let reach = a.1 + radius + prediction;
            (a.0 - b).norm_squared() <= reach * reach
        };
        let mut floor = [false; MAX_JOINTS];
        let mut obstacle = [false; MAX_JOINTS];
        let mut segments = [[false; MAX_JOINTS]; MAX_JOINTS];
        for j in 0..MAX_JOINTS {
            let Some(a) = world[j] else { continue };
            floor[j] = a.0.z - a.1 <= prediction;
            obstacle[j] = self.obstacles.iter().any(|o| near(a, &o.centre, o.radius));
            for k in j + 1..MAX_JOINTS {
                if let Some(b) = world[k] {
                    segments[j][k] = near(a, &b.0, b.1);
                    segments[k][j] = segments[j][k];
                }
            }
        }
        let wanted: [bool; MAX_JOINTS] =
            std::array::from_fn(|j| floor[j] || obstacle[j] || segments[j].iter().any(|&x| x));
        for (b, placed) in self.boxes.iter().zip(self.placed.iter_mut()) {
            if wanted[b.joint] {
                let r = &rotation[b.joint];
                *placed = (r * b.rotation, origin[b.joint] + r * b.centre);
            }
        }
        for (i, (b, placed)) in self.boxes.iter().zip(&self.placed).enumerate() {
            if floor[b.joint] {
                floor_contacts(i as u32, b, placed, prediction, out);
            }
        }
        for group in &self.groups {
            let possible = if group.other >= MAX_JOINTS {
                obstacle[group.joint]
            } else {
                segments[group.joint][group.other]
            };
            for pair_index in group.pairs.clone() {
                let pair = &mut self.pairs[pair_index];
                if !possible {
                    if !pair.manifold.points.is_empty() {
                        pair.manifold.clear();
                    }
                    continue;
                }
                let first = &self.boxes[pair.first];
                let pose1 = &self.placed[pair.first];
                let (pose2, cuboid2, radius2, joint2) = match pair.other {
                    Other::Obstacle(o) => {
                        let o = &self.obstacles[o];
                        ((o.rotation, o.centre), &o.cuboid, o.radius, None)
                    }
                    Other::Box(j) => {
                        let b = &self.boxes[j];
                        (self.placed[j], &b.cuboid, b.radius, Some(b.joint))
                    }
                };
                let reach = first.radius + radius2 + prediction;
                if (pose1.1 - pose2.1).norm_squared() > reach * reach {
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
        }
    }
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
    // The box's lowest point: its centre less its extent along z.
    let reach = (0..3).map(|a| r[(2, a)].abs() * b.half[a]).sum::<f64>();
    if centre.z - reach > prediction {
        return;
    }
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
/// simulator's own filtered compound colliders), giving the same points:
/// the reference [`Detector`] is tested against.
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
