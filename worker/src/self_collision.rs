//! The self-collision filter: which of a robot's rigid parts may meet.
//!
//! On the real robot every part is rigid, and any part meets any other it
//! reaches: brackets, plates, servo bodies, cubes and solar panels alike,
//! a sibling's panel or a grandparent's bracket as much as a neighbour's.
//! The simulator keeps two parts apart only where the modules touch by
//! construction:
//!
//! - parts of one segment, which are joined rigidly and never move
//!   relative to each other;
//! - parts of two segments that touch or overlap with every hinge at 0
//!   (the body plan as developed), such as a flower's petal on its hub at
//!   the petal's hinge: they are in contact for as long as the robot is
//!   built, and a contact between them would only hold the hinge.
//!
//! It is decided from the body plan's geometry alone, box by box, and the
//! same filter serves both engines and the MJCF export, so that MuJoCo
//! collides exactly the pairs the simulator does.

use crate::world::pose;
use pulvinus_common::BodyPlan;
use rapier3d::parry::query;
use rapier3d::parry::shape::Cuboid;
use rapier3d::prelude::Vector;

/// Two boxes this close at rest (or overlapping) touch by construction, m:
/// faces that meet exactly, with room for the rounding of the poses a body
/// plan is developed through.
pub const TOUCHING: f64 = 1e-4;

/// The pairs of a body plan's boxes (`plan.shapes`) that may collide.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SelfCollision {
    /// Each shape's segment.
    segment: Vec<usize>,
    /// Shapes of different segments that touch at rest, as (a, b) with
    /// a < b, sorted.
    excluded: Vec<(usize, usize)>,
}

impl SelfCollision {
    /// The filter of `plan`.
    pub fn of(plan: &BodyPlan) -> SelfCollision {
        let cuboids: Vec<(Cuboid, rapier3d::prelude::Pose, f64)> = plan
            .shapes
            .iter()
            .map(|s| {
                let h = s.obb.half_extents;
                (
                    Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32)),
                    pose(&s.obb.pose),
                    h.norm(),
                )
            })
            .collect();
        let mut excluded = Vec::new();
        for (a, sa) in plan.shapes.iter().enumerate() {
            for (b, sb) in plan.shapes.iter().enumerate().skip(a + 1) {
                if sa.segment == sb.segment {
                    continue;
                }
                // Bounding spheres apart: the boxes are too.
                let centres =
                    (sa.obb.pose.translation.vector - sb.obb.pose.translation.vector).norm();
                if centres > cuboids[a].2 + cuboids[b].2 + TOUCHING {
                    continue;
                }
                // parry's contact query (separating axes for two boxes),
                // not its distance query, which is off by millimetres for
                // some turned boxes (a flower's petal on its hub).
                let ((c1, p1, _), (c2, p2, _)) = (&cuboids[a], &cuboids[b]);
                let touching = query::contact(p1, c1, p2, c2, TOUCHING as f32)
                    .ok()
                    .flatten()
                    .is_some_and(|c| f64::from(c.dist) <= TOUCHING);
                if touching {
                    excluded.push((a, b));
                }
            }
        }
        SelfCollision {
            segment: plan.shapes.iter().map(|s| s.segment).collect(),
            excluded,
        }
    }

    /// Whether shapes `a` and `b` may collide: they are of two segments and
    /// do not touch at rest.
    pub fn may_collide(&self, a: usize, b: usize) -> bool {
        self.segment[a] != self.segment[b]
            && self.excluded.binary_search(&(a.min(b), a.max(b))).is_err()
    }

    /// Whether shapes `a` and `b`, of a segment and of its parent, stay
    /// more than `margin` apart at every angle of the hinge between them:
    /// their extents along the hinge's axis are that far apart (a turn
    /// about the axis moves neither along it). A servo's bracket legs and
    /// its own body are (1.5 mm apart, across the axis).
    pub fn apart_along_hinge(plan: &BodyPlan, a: usize, b: usize, margin: f64) -> bool {
        let (sa, sb) = (plan.shapes[a].segment, plan.shapes[b].segment);
        let child = if plan.segments[sa].parent == Some(sb) {
            sa
        } else if plan.segments[sb].parent == Some(sa) {
            sb
        } else {
            return false;
        };
        let hinge = &plan.segments[child].frame;
        let axis = hinge.rotation * nalgebra::Vector3::x();
        let along = |i: usize| {
            let obb = &plan.shapes[i].obb;
            let centre = axis.dot(&(obb.pose.translation.vector - hinge.translation.vector));
            let reach = obb.projected_radius(&axis);
            (centre - reach, centre + reach)
        };
        let ((a0, a1), (b0, b1)) = (along(a), along(b));
        a0 - b1 > margin || b0 - a1 > margin
    }

    /// The pairs of shapes of two segments that never collide, (a, b) with
    /// a < b, in order.
    pub fn excluded(&self) -> &[(usize, usize)] {
        &self.excluded
    }

    /// The deepest interpenetrations over a motion (the hinges' angles at
    /// each of `steps`): of two boxes that may collide, and of a moving box
    /// in the floor or in an obstacle. Measured by the catalogue's
    /// separating-axis test in f64 ([`Obb::penetration`]), which neither
    /// engine's collision detection uses.
    ///
    /// [`Obb::penetration`]: pulvinus_common::geometry::Obb::penetration
    pub fn deepest_overlaps(&self, plan: &BodyPlan, steps: &[Vec<f64>]) -> Overlaps {
        let mut deepest = Overlaps::default();
        let mut keep = |environment: bool,
                        depth: f64,
                        step: usize,
                        first: String,
                        second: &dyn Fn() -> String| {
            let slot = if environment {
                &mut deepest.environment
            } else {
                &mut deepest.parts
            };
            if depth > 0.0 && slot.as_ref().is_none_or(|d| depth > d.depth) {
                *slot = Some(Overlap {
                    depth,
                    step,
                    first,
                    second: second(),
                });
            }
        };
        let obstacles = plan.environment.obstacles();
        for (step, angles) in steps.iter().enumerate() {
            let boxes = plan.shapes_at(angles);
            for (a, box_a) in boxes.iter().enumerate() {
                let fixed = plan.shapes[a].segment == 0;
                if !fixed {
                    let name = part_name(plan, a);
                    keep(true, -box_a.lowest_z(), step, name.clone(), &|| {
                        "floor".into()
                    });
                    for (o, obstacle) in obstacles.iter().enumerate() {
                        keep(
                            true,
                            box_a.penetration(obstacle),
                            step,
                            name.clone(),
                            &|| format!("obstacle_{o}"),
                        );
                    }
                }
                for (b, box_b) in boxes.iter().enumerate().skip(a + 1) {
                    if !self.may_collide(a, b) {
                        continue;
                    }
                    let reach = box_a.half_extents.norm() + box_b.half_extents.norm();
                    if (box_a.centre() - box_b.centre()).norm() > reach {
                        continue;
                    }
                    keep(
                        false,
                        box_a.penetration(box_b),
                        step,
                        part_name(plan, a),
                        &|| part_name(plan, b),
                    );
                }
            }
        }
        deepest
    }
}

/// The deepest overlaps of a motion ([`SelfCollision::deepest_overlaps`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlaps {
    /// Of two of the robot's parts.
    pub parts: Option<Overlap>,
    /// Of a part and the floor or an obstacle.
    pub environment: Option<Overlap>,
}

/// Two parts of a robot (or a part and the floor or an obstacle) inside
/// each other.
#[derive(Clone, Debug, PartialEq)]
pub struct Overlap {
    /// How deep, m.
    pub depth: f64,
    /// At which of the steps looked at.
    pub step: usize,
    /// The parts, by [`part_name`] (or "floor", "obstacle_<i>").
    pub first: String,
    pub second: String,
}

/// The name of shape `i` of `plan`: its module's index and the box's name
/// in the catalogue, e.g. `m7_bracket_leg_left` (the MJCF export's geom
/// names).
pub fn part_name(plan: &BodyPlan, i: usize) -> String {
    let shape = &plan.shapes[i];
    format!("m{}_{}", shape.module, shape.name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::catalogue::Caps;
    use pulvinus_common::genome::{DEFAULT_LAYOUT, parse_layout};
    use pulvinus_common::geometry::Obb;
    use pulvinus_common::{Environment, SeededRng, Variation, develop};
    use rand::SeedableRng;

    /// Random robots of the paper's layout and of the flowers layout, in
    /// every environment.
    fn robots() -> Vec<BodyPlan> {
        let mut rng = SeededRng::seed_from_u64(37);
        let flowers = parse_layout("flowers").unwrap();
        let mut out = Vec::new();
        for layout in [&DEFAULT_LAYOUT[..], &flowers[..]] {
            for _ in 0..80 {
                let genome = Variation::default().random_genome(layout, &mut rng);
                for environment in Environment::ALL {
                    if let Ok(plan) = develop(&genome, environment, &Caps::default()) {
                        out.push(plan);
                    }
                }
            }
        }
        out
    }

    /// The box grown by `by` on every side.
    fn grown(obb: &Obb, by: f64) -> Obb {
        Obb::new(obb.pose, obb.half_extents.add_scalar(by))
    }

    /// Each pair the filter keeps apart touches at rest, and each pair of
    /// two segments it lets collide is apart at rest: held against the
    /// catalogue's own separating-axis test in f64 (not parry's distance,
    /// which the filter uses). Boxes within `TOUCHING` of each other
    /// overlap once each is grown by half of it; boxes farther apart than
    /// that do not once each is grown by a quarter (a box grown by d lies
    /// within √3·d of it).
    #[test]
    fn the_excluded_pairs_are_exactly_the_pairs_that_touch_at_rest() {
        let (mut excluded, mut colliding) = (0, 0);
        for plan in robots() {
            let filter = SelfCollision::of(&plan);
            for (a, sa) in plan.shapes.iter().enumerate() {
                for (b, sb) in plan.shapes.iter().enumerate().skip(a + 1) {
                    if sa.segment == sb.segment {
                        assert!(!filter.may_collide(a, b));
                        continue;
                    }
                    if filter.may_collide(a, b) {
                        colliding += 1;
                        let quarter = TOUCHING / 4.0;
                        assert!(
                            !grown(&sa.obb, quarter).overlaps(&grown(&sb.obb, quarter)),
                            "{} and {} may collide but touch at rest",
                            sa.name,
                            sb.name
                        );
                    } else {
                        excluded += 1;
                        let half = TOUCHING / 2.0 + 1e-9;
                        assert!(
                            grown(&sa.obb, half).overlaps(&grown(&sb.obb, half)),
                            "{} and {} are kept apart but do not touch at rest",
                            sa.name,
                            sb.name
                        );
                    }
                }
            }
        }
        eprintln!("{excluded} pairs kept apart, {colliding} that may collide");
        assert!(colliding > 10_000, "{colliding}");
    }
}
