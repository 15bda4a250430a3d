//! The body plan: the developed robot as plain data, and its forward
//! kinematics.
//!
//! This is the hinge of the system. The simulator, the hardware worker,
//! the renderer, the URDF exporter and the build sheets all read a body
//! plan and nothing else of the genome. Everything is given in the world
//! frame with every servo at 0 rad; [`BodyPlan::segment_poses`] moves the
//! rigid segments for other joint angles.

use crate::catalogue::{JointKind, ModuleKind, Part, servo};
use crate::controller::Network;
use crate::environment::Environment;
use crate::geometry::{Obb, Pose, plain_pose};
use nalgebra::{Point3, Translation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One placed module.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacedModule {
    /// Index in [`BodyPlan::modules`]; 0 is the base. Creation order.
    pub id: usize,
    pub kind: ModuleKind,
    /// The genome state it was grown from.
    pub state: u32,
    pub parent: Option<usize>,
    /// The parent's female face it sits on.
    pub parent_face: Option<u32>,
    /// Quarter turns about that face's normal.
    pub orientation: u32,
    /// Development iteration that placed it (0 for the base, 1-5).
    pub depth: u32,
    /// World pose of the module frame (origin at the male face centre).
    #[serde(with = "plain_pose")]
    pub pose: Pose,
    /// Colour of its state, as RGB.
    pub colour: [u8; 3],
    /// The segment its fixed part belongs to.
    pub segment: usize,
    /// For a servo: the segment its bracket turns with.
    pub bracket_segment: Option<usize>,
    /// For a servo: its bus ID (1..N in creation order).
    pub servo_id: Option<u32>,
    /// For a flower: the segments its five petals turn with.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub petal_segments: Vec<usize>,
}

/// One box of the robot, in the world at zero joint angles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacedShape {
    pub module: usize,
    pub name: String,
    pub segment: usize,
    pub obb: Obb,
    pub mass: f64,
    pub is_panel: bool,
}

/// One hinge: a servo's, or a flower petal's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServoJoint {
    pub module: usize,
    /// What drives it (left out of a stored plan for a servo, so plans and
    /// cache keys of robots without flowers are what they were).
    #[serde(default, skip_serializing_if = "JointKind::is_servo")]
    pub kind: JointKind,
    /// Bus ID: 1..N in the order servos were created; 0 for a petal,
    /// which is not on the bus.
    pub servo_id: u32,
    pub state: u32,
    pub parent_segment: usize,
    pub child_segment: usize,
    pub anchor: Point3<f64>,
    /// Unit axis; positive angles turn right-handed about it.
    pub axis: Vector3<f64>,
    pub lower_limit: f64,
    pub upper_limit: f64,
    pub max_torque: f64,
    pub max_speed: f64,
    /// The network this servo runs (a copy of its state's; a petal runs
    /// its flower's).
    pub controller: Network,
}

impl ServoJoint {
    pub fn is_servo(&self) -> bool {
        self.kind.is_servo()
    }

    /// The target angle for a network output `out` ∈ [−1, 1]: a servo's
    /// 0.5·π·out (±90°); a petal's π/4·(out + 1), from closed at −1 to
    /// fully open at 1.
    pub fn target_angle(&self, out: f64) -> f64 {
        match self.kind {
            JointKind::Servo => crate::controller::Controller::target_angle(out),
            JointKind::Petal(_) => std::f64::consts::FRAC_PI_4 * (out + 1.0),
        }
    }

    /// This hinge's torque cap over a servo's: exactly 1 for a servo. A
    /// petal's motor is the servo model scaled by it (its stiffness and
    /// damping too, so that it tracks like a servo of that torque).
    pub fn torque_share(&self) -> f64 {
        match self.kind {
            JointKind::Servo => 1.0,
            JointKind::Petal(_) => self.max_torque / servo::MAX_TORQUE,
        }
    }

    /// The motor's back-EMF on this hinge as a joint damping, N·m·s/rad
    /// (docs/model.md §2): a servo's [`servo::BACK_EMF`], a petal's scaled
    /// by its torque share as its stiffness and damping are.
    pub fn back_emf(&self) -> f64 {
        servo::BACK_EMF * self.torque_share()
    }

    /// What a radian of this hinge costs, relative to a servo's radian: its
    /// [`torque_share`](Self::torque_share). The paper's energy term prices
    /// servo turns; a petal's hinge, with a fifth of a micro servo's
    /// torque, costs that much less per radian.
    pub fn energy_weight(&self) -> f64 {
        self.torque_share()
    }
}

/// One light-harvesting surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Panel {
    pub module: usize,
    pub segment: usize,
    pub centre: Point3<f64>,
    pub normal: Vector3<f64>,
    pub ray_origins: [Point3<f64>; 5],
}

/// Modules joined without a servo between them: one rigid body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub id: usize,
    pub parent: Option<usize>,
    /// The joint that connects it to its parent (None for the base segment).
    pub joint: Option<usize>,
    /// The segment frame in the world at zero angles: at the hinge with x
    /// along the joint axis, or the world frame for the base segment.
    #[serde(with = "plain_pose")]
    pub frame: Pose,
    /// Modules whose fixed part is here (a servo's bracket lies in the next segment).
    pub modules: Vec<usize>,
    pub mass: f64,
    pub centre_of_mass: Point3<f64>,
}

/// The developed robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BodyPlan {
    pub environment: Environment,
    pub modules: Vec<PlacedModule>,
    pub shapes: Vec<PlacedShape>,
    pub joints: Vec<ServoJoint>,
    pub panels: Vec<Panel>,
    pub segments: Vec<Segment>,
    /// Modules of each kind (every kind listed, zeros included).
    pub counts: BTreeMap<ModuleKind, u32>,
    /// Why rules did not fire: the context the L-system was sensitive to.
    pub skipped: SkippedRules,
}

/// Rules that development skipped, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SkippedRules {
    /// The face already held a module.
    pub occupied: u32,
    /// The child's type cap or the total cap was reached.
    pub cap: u32,
    /// The child would reach below the floor.
    pub floor: u32,
    /// The child would overlap a module of the robot.
    pub overlap: u32,
    /// The child would enter an environment obstacle.
    pub obstacle: u32,
}

/// Colours per state, repeating past twelve. State 0 (the base) is grey.
pub const STATE_COLOURS: [[u8; 3]; 12] = [
    [128, 128, 128],
    [230, 159, 0],
    [86, 180, 233],
    [0, 158, 115],
    [240, 228, 66],
    [0, 114, 178],
    [213, 94, 0],
    [204, 121, 167],
    [153, 102, 51],
    [102, 204, 204],
    [170, 68, 153],
    [68, 170, 68],
];

pub fn state_colour(state: u32) -> [u8; 3] {
    STATE_COLOURS[state as usize % STATE_COLOURS.len()]
}

/// Rotation by `angle` about the x axis through the origin.
fn turn_about_x(angle: f64) -> Pose {
    Pose::from_parts(
        Translation3::identity(),
        crate::geometry::rotation_about(&Unit::new_unchecked(Vector3::x()), angle),
    )
}

/// The constant parts of a body plan's chain of segment frames, worked
/// out once for the many poses a scorer asks for: each segment's frame at
/// rest in its parent's, and the inverse of its frame (for
/// [`BodyPlan::displacement`]). The poses come out as
/// [`BodyPlan::segment_poses`] makes them, which goes through it.
#[derive(Clone, Debug)]
pub struct SegmentChain {
    links: Vec<Link>,
}

#[derive(Clone, Debug)]
struct Link {
    place: Place,
    frame_inverse: Pose,
}

/// Where a segment's frame is.
#[derive(Clone, Debug)]
enum Place {
    /// Turned by `joint` on `parent`, `rest` its frame in the parent's at
    /// zero angle.
    Hinged {
        parent: usize,
        joint: usize,
        rest: Pose,
    },
    /// Fixed in the world (the base).
    Fixed(Pose),
}

impl SegmentChain {
    pub fn of(plan: &BodyPlan) -> SegmentChain {
        let links = plan
            .segments
            .iter()
            .map(|seg| Link {
                place: match (seg.parent, seg.joint) {
                    (Some(parent), Some(joint)) => Place::Hinged {
                        parent,
                        joint,
                        rest: plan.segments[parent].frame.inverse() * seg.frame,
                    },
                    _ => Place::Fixed(seg.frame),
                },
                frame_inverse: seg.frame.inverse(),
            })
            .collect();
        SegmentChain { links }
    }

    /// Every segment's world pose at `angles` into `poses` (cleared first;
    /// missing angles count as 0).
    pub fn poses_into(&self, angles: &[f64], poses: &mut Vec<Pose>) {
        poses.clear();
        for link in &self.links {
            let pose = match &link.place {
                Place::Hinged {
                    parent,
                    joint,
                    rest,
                } => {
                    let angle = angles.get(*joint).copied().unwrap_or(0.0);
                    poses[*parent] * rest * turn_about_x(angle)
                }
                Place::Fixed(frame) => *frame,
            };
            poses.push(pose);
        }
    }

    /// Each segment's [`BodyPlan::displacement`] under `poses`, into `out`
    /// (cleared first).
    pub fn displacements_into(&self, poses: &[Pose], out: &mut Vec<Pose>) {
        out.clear();
        out.extend(
            poses
                .iter()
                .zip(&self.links)
                .map(|(pose, link)| pose * link.frame_inverse),
        );
    }
}

impl BodyPlan {
    pub fn count(&self, kind: ModuleKind) -> u32 {
        self.counts.get(&kind).copied().unwrap_or(0)
    }

    /// Servos on the bus (petal hinges are not counted).
    pub fn servo_count(&self) -> usize {
        self.joints.iter().filter(|j| j.is_servo()).count()
    }

    /// Hinges of flower petals.
    pub fn petal_joint_count(&self) -> usize {
        self.joints.len() - self.servo_count()
    }

    /// World poses of every segment frame for the given joint angles (one
    /// per joint, in joint order; missing angles count as 0).
    pub fn segment_poses(&self, angles: &[f64]) -> Vec<Pose> {
        let mut poses = Vec::with_capacity(self.segments.len());
        SegmentChain::of(self).poses_into(angles, &mut poses);
        poses
    }

    /// The transform taking zero-angle world coordinates of something in
    /// segment `s` to its world coordinates under `poses`.
    pub fn displacement(&self, poses: &[Pose], s: usize) -> Pose {
        poses[s] * self.segments[s].frame.inverse()
    }

    /// Panel normals for the given joint angles.
    pub fn panel_normals(&self, angles: &[f64]) -> Vec<Vector3<f64>> {
        let poses = self.segment_poses(angles);
        self.panels
            .iter()
            .map(|p| self.displacement(&poses, p.segment) * p.normal)
            .collect()
    }

    /// Every shape moved to the given joint angles.
    pub fn shapes_at(&self, angles: &[f64]) -> Vec<Obb> {
        let poses = self.segment_poses(angles);
        let moves: Vec<Pose> = (0..self.segments.len())
            .map(|s| self.displacement(&poses, s))
            .collect();
        self.shapes
            .iter()
            .map(|s| s.obb.transformed(&moves[s.segment]))
            .collect()
    }

    /// The part of module `m` a face or shape of `part` moves with.
    pub fn segment_of(&self, m: usize, part: Part) -> usize {
        let module = &self.modules[m];
        match part {
            Part::Bracket => module.bracket_segment.unwrap_or(module.segment),
            Part::Fixed => module.segment,
            Part::Petal(i) => module
                .petal_segments
                .get(i as usize)
                .copied()
                .unwrap_or(module.segment),
        }
    }
}
