//! Poses, oriented boxes and the exact overlap tests development relies on.
//!
//! Every module is a handful of boxes, so an exact box–box test is all
//! development needs. It is the separating-axis test on the 15 candidate
//! axes of two oriented boxes, written here rather than taken from a
//! collision crate: the only pure-geometry crates of the rapier family speak
//! glam, and `common` keeps one math library (nalgebra) and no physics
//! engine. Boxes that only touch (a child sitting flush on its parent's
//! face) do not overlap: a penetration has to exceed [`CONTACT_TOLERANCE`]
//! along every axis to count.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A rigid transform in metres: rotation, then translation.
pub type Pose = Isometry3<f64>;

/// Depth (m) below which two boxes are taken to touch rather than overlap.
/// It absorbs floating-point round-off of flush faces (around 1e-16 m), far
/// below any physical clearance in the catalogue (the tightest is 0.9 mm).
pub const CONTACT_TOLERANCE: f64 = 1e-6;

/// The angle between two directions, rad, in [0, π]: atan2(|a×b|, a·b).
///
/// This is the paper's angular-movement measure per step (docs/model.md,
/// "Light and fitness": the turn of a panel normal between two control steps). It is
/// accurate for every angle, where `acos` of the dot product, or any f32
/// formula, rounds turns below ~0.02° to 0; neither vector needs to be
/// unit length.
pub fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    libm::atan2(a.cross(b).norm(), a.dot(b))
}

/// The rotation by `angle` about the unit `axis`: nalgebra's
/// `UnitQuaternion::from_axis_angle` (cos ½θ, sin ½θ · axis), with the
/// sine and cosine from libm. nalgebra takes them from the platform's C
/// library, whose routines are picked by CPU (glibc has FMA versions) and
/// may differ in the last bit from one machine to another; libm's are the
/// same arithmetic everywhere, so a body plan and its scored poses are the
/// same bits on every worker.
pub fn rotation_about(axis: &nalgebra::Unit<Vector3<f64>>, angle: f64) -> UnitQuaternion<f64> {
    let (sin, cos) = libm::sincos(angle / 2.0);
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::from_parts(cos, axis.as_ref() * sin))
}

/// Builds a pose from a translation and a rotation about an axis.
pub fn pose(translation: [f64; 3], axis: Vector3<f64>, angle: f64) -> Pose {
    let rotation = if angle == 0.0 {
        UnitQuaternion::identity()
    } else {
        rotation_about(&nalgebra::Unit::new_normalize(axis), angle)
    };
    Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        rotation,
    )
}

/// A pose whose z axis is `normal` and whose x axis is `tangent` (both
/// unit and orthogonal), at `origin`: the frame of a connection face.
pub fn frame(origin: Point3<f64>, normal: Vector3<f64>, tangent: Vector3<f64>) -> Pose {
    let z = normal.normalize();
    let x = (tangent - z * tangent.dot(&z)).normalize();
    let y = z.cross(&x);
    let matrix = nalgebra::Matrix3::from_columns(&[x, y, z]);
    let rotation =
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(matrix));
    Isometry3::from_parts(Translation3::from(origin.coords), rotation)
}

/// An oriented box: a centre pose and half extents along its own axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obb {
    #[serde(with = "plain_pose")]
    pub pose: Pose,
    pub half_extents: Vector3<f64>,
}

impl Obb {
    pub fn new(pose: Pose, half_extents: Vector3<f64>) -> Self {
        Self { pose, half_extents }
    }

    /// An axis-aligned box with its centre at `centre`.
    pub fn aligned(centre: [f64; 3], half_extents: [f64; 3]) -> Self {
        Self::new(
            Isometry3::translation(centre[0], centre[1], centre[2]),
            Vector3::from(half_extents),
        )
    }

    /// The same box seen through `by` (e.g. module frame to world).
    pub fn transformed(&self, by: &Pose) -> Obb {
        Obb::new(by * self.pose, self.half_extents)
    }

    /// The box's farthest reach along the unit vector `n`: the largest
    /// n · x over its points x.
    pub fn reach_along(&self, n: &Vector3<f64>) -> f64 {
        let centre = n.dot(&self.pose.translation.vector);
        let local = self.pose.rotation.inverse_transform_vector(n);
        centre
            + local.x.abs() * self.half_extents.x
            + local.y.abs() * self.half_extents.y
            + local.z.abs() * self.half_extents.z
    }

    /// The box's own axes as unit vectors in the outer frame.
    pub fn axes(&self) -> [Vector3<f64>; 3] {
        let m = self.pose.rotation.to_rotation_matrix();
        [
            m.matrix().column(0).into_owned(),
            m.matrix().column(1).into_owned(),
            m.matrix().column(2).into_owned(),
        ]
    }

    pub fn centre(&self) -> Point3<f64> {
        Point3::from(self.pose.translation.vector)
    }

    /// Half the box's extent when projected on the unit vector `axis`.
    pub fn projected_radius(&self, axis: &Vector3<f64>) -> f64 {
        self.projected_radius_with_axes(&self.axes(), axis)
    }

    /// [`Obb::projected_radius`] given the box's [`Obb::axes`], for a
    /// caller that keeps them: the same arithmetic, so the same bits.
    pub fn projected_radius_with_axes(
        &self,
        [a, b, c]: &[Vector3<f64>; 3],
        axis: &Vector3<f64>,
    ) -> f64 {
        self.half_extents.x * a.dot(axis).abs()
            + self.half_extents.y * b.dot(axis).abs()
            + self.half_extents.z * c.dot(axis).abs()
    }

    /// The lowest z any point of the box reaches.
    pub fn lowest_z(&self) -> f64 {
        self.centre().z - self.projected_radius(&Vector3::z())
    }

    /// The eight corners, in the outer frame.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let h = self.half_extents;
        let mut out = [Point3::origin(); 8];
        for (i, corner) in out.iter_mut().enumerate() {
            let local = Point3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            );
            *corner = self.pose * local;
        }
        out
    }

    /// How deep the two boxes interpenetrate, m: the least distance one
    /// must move for them to come apart (0 when they touch or are apart).
    /// For two convex polyhedra that is the least overlap of their
    /// projections over the separating-axis candidates, the boxes' face
    /// normals and the cross products of their edges.
    pub fn penetration(&self, other: &Obb) -> f64 {
        let (a, b) = (self.axes(), other.axes());
        let offset = other.centre() - self.centre();
        let overlap = |axis: Vector3<f64>| -> Option<f64> {
            let norm = axis.norm();
            // (Nearly) parallel edges: the face axes cover that direction.
            if norm < 1e-6 {
                return None;
            }
            let axis = axis / norm;
            Some(
                self.projected_radius_with_axes(&a, &axis)
                    + other.projected_radius_with_axes(&b, &axis)
                    - offset.dot(&axis).abs(),
            )
        };
        let faces = a.iter().chain(b.iter()).filter_map(|&axis| overlap(axis));
        let edges = a
            .iter()
            .flat_map(|ea| b.iter().map(move |eb| ea.cross(eb)))
            .filter_map(overlap);
        faces.chain(edges).fold(f64::INFINITY, f64::min).max(0.0)
    }

    /// True when the two boxes interpenetrate by more than
    /// [`CONTACT_TOLERANCE`]; boxes that touch or are apart do not overlap.
    pub fn overlaps(&self, other: &Obb) -> bool {
        self.overlaps_with_axes(&self.axes(), other, &other.axes())
    }

    /// [`Obb::overlaps`] given both boxes' [`Obb::axes`], for a caller that
    /// tests one box against many and keeps each box's axes: the same
    /// arithmetic, so the same answer to the bit.
    pub fn overlaps_with_axes(
        &self,
        a: &[Vector3<f64>; 3],
        other: &Obb,
        b: &[Vector3<f64>; 3],
    ) -> bool {
        let offset = other.centre() - self.centre();
        let separates = |axis: Vector3<f64>| -> bool {
            let norm = axis.norm();
            // Cross products of (nearly) parallel edges carry no new
            // information: the face axes already cover that direction.
            if norm < 1e-6 {
                return false;
            }
            let axis = axis / norm;
            let distance = offset.dot(&axis).abs();
            distance
                >= self.projected_radius_with_axes(a, &axis)
                    + other.projected_radius_with_axes(b, &axis)
                    - CONTACT_TOLERANCE
        };
        for axis in a.iter().chain(b.iter()) {
            if separates(*axis) {
                return false;
            }
        }
        for ea in a {
            for eb in b {
                if separates(ea.cross(eb)) {
                    return false;
                }
            }
        }
        true
    }

    /// False when the ray from `origin` along the unit `direction` surely
    /// misses this box within `max_distance`: the segment passes outside
    /// the box's bounding sphere (with room for rounding). A cheap test
    /// before [`Obb::ray_hit`], which needs the box's frame: most of a
    /// panel's rays pass far from most of the robot's boxes.
    #[inline]
    pub fn ray_may_hit(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        max_distance: f64,
    ) -> bool {
        ray_passes_sphere(
            origin,
            direction,
            max_distance,
            &Point3::from(self.pose.translation.vector),
            self.half_extents.norm_squared(),
        )
    }

    /// Distance along a ray to where it enters this box, if it does within
    /// `max_distance` (slab method). A ray starting inside hits at 0.
    pub fn ray_hit(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        max_distance: f64,
    ) -> Option<f64> {
        let local_origin = self.pose.inverse_transform_point(origin);
        let local_direction = self.pose.inverse_transform_vector(direction);
        let mut t_min: f64 = 0.0;
        let mut t_max = max_distance;
        for i in 0..3 {
            let o = local_origin[i];
            let d = local_direction[i];
            let h = self.half_extents[i];
            if d.abs() < 1e-12 {
                if o < -h || o > h {
                    return None;
                }
            } else {
                let inv = 1.0 / d;
                let (mut t0, mut t1) = ((-h - o) * inv, (h - o) * inv);
                if t0 > t1 {
                    std::mem::swap(&mut t0, &mut t1);
                }
                t_min = t_min.max(t0);
                t_max = t_max.min(t1);
                if t_min > t_max {
                    return None;
                }
            }
        }
        Some(t_min)
    }
}

/// False when the segment from `origin` along the unit `direction`, of
/// length `max_distance`, surely passes outside the sphere at `centre` of
/// squared radius `radius2` (with room for rounding).
#[inline]
pub fn ray_passes_sphere(
    origin: &Point3<f64>,
    direction: &Vector3<f64>,
    max_distance: f64,
    centre: &Point3<f64>,
    radius2: f64,
) -> bool {
    let to_centre = centre - origin;
    let along = to_centre.dot(direction).clamp(0.0, max_distance);
    let closest = to_centre - direction * along;
    closest.norm_squared() <= radius2 * (1.0 + 1e-8) + 1e-24
}

/// Pose serialised as plain arrays, for files people open in pandas or
/// numpy: `translation` [x, y, z] and `rotation` as a quaternion [w, x, y, z].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlainPose {
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

impl From<&Pose> for PlainPose {
    fn from(p: &Pose) -> Self {
        let q = p.rotation.quaternion();
        PlainPose {
            translation: [p.translation.x, p.translation.y, p.translation.z],
            rotation: [q.w, q.i, q.j, q.k],
        }
    }
}

impl From<PlainPose> for Pose {
    fn from(p: PlainPose) -> Self {
        let [w, i, j, k] = p.rotation;
        let q = nalgebra::Quaternion::new(w, i, j, k);
        // Keep a unit quaternion bit for bit, so that files round-trip
        // exactly; normalise only what is visibly off the unit sphere.
        let rotation = if (q.norm_squared() - 1.0).abs() < 1e-9 {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::from_quaternion(q)
        };
        Isometry3::from_parts(Translation3::from(Vector3::from(p.translation)), rotation)
    }
}

/// serde adapter: `#[serde(with = "plain_pose")]` on a [`Pose`] field.
pub mod plain_pose {
    use super::{PlainPose, Pose};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(pose: &Pose, s: S) -> Result<S::Ok, S::Error> {
        PlainPose::from(pose).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Pose, D::Error> {
        PlainPose::deserialize(d).map(Pose::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_4;

    /// `rotation_about` is nalgebra's rotation (to rounding), its sine and
    /// cosine libm's to the bit.
    #[test]
    #[allow(clippy::disallowed_methods)] // nalgebra's, to compare with
    fn rotation_about_is_nalgebras_with_libms_trigonometry() {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -1.2, 0.7));
        for step in -400..=400 {
            let angle = step as f64 * 0.0123;
            let ours = rotation_about(&axis, angle);
            let theirs = UnitQuaternion::from_axis_angle(&axis, angle);
            assert!(ours.angle_to(&theirs) < 1e-14, "{angle}");
            let q = ours.quaternion();
            assert_eq!(q.w.to_bits(), libm::cos(angle / 2.0).to_bits());
            assert_eq!(q.i.to_bits(), (axis.x * libm::sin(angle / 2.0)).to_bits());
        }
    }

    /// Worked cases: faces pushed into each other, a box turned 45° with
    /// an edge in a face, boxes touching and apart; and on random pairs,
    /// boxes interpenetrate exactly when the separating-axis test says
    /// they overlap, as deep whichever is first.
    #[test]
    fn penetration_is_the_least_distance_that_parts_the_boxes() {
        let unit = Obb::aligned([0.0, 0.0, 0.0], [0.5, 0.5, 0.5]);
        let pushed = Obb::aligned([0.998, 0.3, -0.2], [0.5, 0.5, 0.5]);
        assert!((unit.penetration(&pushed) - 0.002).abs() < 1e-12);
        // Turned 45° about z, its edge 0.003 inside the face x = 0.5.
        let reach = 0.5 * std::f64::consts::SQRT_2;
        let turned = Obb::new(
            pose([0.5 + reach - 0.003, 0.0, 0.0], Vector3::z(), FRAC_PI_4),
            Vector3::new(0.5, 0.5, 0.5),
        );
        assert!((unit.penetration(&turned) - 0.003).abs() < 1e-12);
        let apart = Obb::aligned([1.2, 0.0, 0.0], [0.5, 0.5, 0.5]);
        assert_eq!(unit.penetration(&apart), 0.0);
        let touching = Obb::aligned([1.0, 0.0, 0.0], [0.5, 0.5, 0.5]);
        assert_eq!(unit.penetration(&touching), 0.0);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut deep, mut apart) = (0, 0);
        for _ in 0..20_000 {
            let mut random_box = || {
                let axis = Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5);
                Obb::new(
                    pose(
                        [next() * 0.1, next() * 0.1, next() * 0.1],
                        axis,
                        next() * 6.0,
                    ),
                    Vector3::new(
                        0.005 + next() * 0.05,
                        0.003 + next() * 0.05,
                        0.003 + next() * 0.03,
                    ),
                )
            };
            let (a, b) = (random_box(), random_box());
            let depth = a.penetration(&b);
            assert!((depth - b.penetration(&a)).abs() < 1e-12);
            if depth > CONTACT_TOLERANCE {
                assert!(a.overlaps(&b), "{depth}");
                deep += 1;
            } else if !a.overlaps(&b) {
                apart += 1;
            }
        }
        assert!(deep > 1_000 && apart > 1_000, "{deep} deep, {apart} apart");
    }

    #[test]
    fn angle_between_is_exact_for_tiny_and_large_turns() {
        let x = Vector3::x();
        for angle in [0.0, 1e-9, 1e-6, 3e-4, 0.1, 1.0, 3.0, std::f64::consts::PI] {
            let turned = Vector3::new(libm::cos(angle), libm::sin(angle), 0.0);
            let got = angle_between(&x, &turned);
            assert!(
                (got - angle).abs() <= 1e-15 * angle.max(1.0),
                "{angle}: {got}"
            );
            // Lengths do not matter.
            assert!((angle_between(&(x * 3.0), &(turned * 0.25)) - got).abs() <= 1e-15);
        }
    }

    #[test]
    fn flush_boxes_touch_but_do_not_overlap() {
        let a = Obb::aligned([0.0, 0.0, 0.0], [0.5, 0.5, 0.5]);
        let b = Obb::aligned([1.0, 0.0, 0.0], [0.5, 0.5, 0.5]);
        assert!(!a.overlaps(&b));
        let c = Obb::aligned([0.999, 0.0, 0.0], [0.5, 0.5, 0.5]);
        assert!(a.overlaps(&c));
    }

    #[test]
    fn rotated_box_separated_only_by_an_edge_axis() {
        // Two cubes turned 45° about different axes: their faces' axes
        // overlap, and only an edge-edge cross axis separates them.
        let a = Obb::new(
            pose([0.0, 0.0, 0.0], Vector3::z(), FRAC_PI_4),
            Vector3::repeat(0.5),
        );
        let b = Obb::new(
            pose([1.3, 1.3, 0.0], Vector3::x(), FRAC_PI_4),
            Vector3::repeat(0.5),
        );
        // Face axes of a: x' and y' at 45°; projection distance of centres
        // on (1,1,0)/√2 is 1.838; radii 0.707 + 0.5·(...) -> they separate.
        assert!(!a.overlaps(&b));
        let b_near = Obb::new(
            pose([0.7, 0.7, 0.0], Vector3::x(), FRAC_PI_4),
            Vector3::repeat(0.5),
        );
        assert!(a.overlaps(&b_near));
    }

    #[test]
    fn lowest_z_of_a_tilted_box() {
        // A unit cube turned 45° about y reaches 0.5·√2 below its centre.
        let b = Obb::new(
            pose([0.0, 0.0, 1.0], Vector3::y(), FRAC_PI_4),
            Vector3::repeat(0.5),
        );
        assert!((b.lowest_z() - (1.0 - 0.5 * 2f64.sqrt())).abs() < 1e-12);
    }

    #[test]
    fn ray_hits_and_misses() {
        let b = Obb::aligned([0.0, 0.0, 1.0], [0.1, 0.1, 0.1]);
        let up = Vector3::z();
        let hit = b.ray_hit(&Point3::origin(), &up, 10.0).unwrap();
        assert!((hit - 0.9).abs() < 1e-12);
        assert!(b.ray_hit(&Point3::new(0.2, 0.0, 0.0), &up, 10.0).is_none());
        assert!(b.ray_hit(&Point3::origin(), &up, 0.5).is_none());
    }

    /// The sphere test never rules out a ray the slab test finds a hit
    /// for, and rules out most rays that miss, over random boxes and rays.
    #[test]
    fn the_sphere_test_keeps_every_hit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (mut hits, mut misses, mut ruled_out) = (0, 0, 0);
        for _ in 0..200_000 {
            let mut v = |scale: f64| {
                Vector3::new(
                    rng.random_range(-scale..scale),
                    rng.random_range(-scale..scale),
                    rng.random_range(-scale..scale),
                )
            };
            let (centre, half, axis, origin) = (v(1.0), v(0.3).abs(), v(1.0), v(1.5));
            // Roughly towards the box, so that hits and near misses abound.
            let direction = (centre - origin + v(0.6)).normalize();
            let b = Obb {
                pose: pose([centre.x, centre.y, centre.z], axis, axis.norm() * 3.0),
                half_extents: half,
            };
            let distance = rng.random_range(0.0..3.0);
            let origin = Point3::from(origin);
            let may = b.ray_may_hit(&origin, &direction, distance);
            if b.ray_hit(&origin, &direction, distance).is_some() {
                hits += 1;
                assert!(may, "{b:?} {origin} {direction} {distance}");
            } else {
                misses += 1;
                ruled_out += usize::from(!may);
            }
        }
        eprintln!("{hits} hits, {ruled_out} of {misses} misses ruled out");
        assert!(hits > 10_000, "{hits} hits");
        assert!(
            ruled_out * 2 > misses,
            "{ruled_out} of {misses} misses ruled out"
        );
    }

    #[test]
    fn frame_axes_are_as_asked() {
        let f = frame(Point3::new(1.0, 2.0, 3.0), Vector3::x(), Vector3::z());
        let r = f.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::x() - Vector3::z()).norm() < 1e-12);
        // y = z × x = x_world × z_world = −y_world.
        assert!((r * Vector3::y() + Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn plain_pose_round_trips() {
        let p = pose([0.1, -0.2, 0.3], Vector3::new(1.0, 2.0, 3.0), 0.7);
        let back = Pose::from(PlainPose::from(&p));
        assert!((back.translation.vector - p.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&p.rotation) < 1e-12);
    }
}
