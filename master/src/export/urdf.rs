//! URDF export of a body plan, so an evolved robot loads in ROS tools,
//! PyBullet or MuJoCo.
//!
//! One link per rigid segment, its frame the segment frame (at the hinge,
//! x along the joint axis; the world frame for the base): inertial from
//! the segment's boxes (mass, centre of mass, the boxes' inertia tensors
//! moved there by the parallel-axis rule), and one `<visual>` and one
//! `<collision>` box per module box, coloured by genome state. One
//! revolute joint per servo with the model's limits (±90°), effort
//! (1.5 N·m) and velocity (5.236 rad/s). A fixed joint holds the base to a
//! `world` link. Written by hand: the schema is small and fixed, and every
//! name in it is ours.

use nalgebra::{Matrix3, Point3, Vector3};
use pulvinus_common::BodyPlan;
use pulvinus_common::catalogue::JointKind;
use pulvinus_common::geometry::Pose;
use std::fmt::Write;

/// Roll, pitch, yaw (R = Rz(yaw)·Ry(pitch)·Rx(roll), URDF's convention),
/// from atan2 throughout: accurate also near pitch = ±90°, where
/// nalgebra's `euler_angles` loses about 1e-8 rad, and a servo frame with
/// a vertical axis sits exactly there.
fn rpy(rotation: &nalgebra::UnitQuaternion<f64>) -> (f64, f64, f64) {
    let r = rotation.to_rotation_matrix().into_inner();
    let cos_pitch = r[(0, 0)].hypot(r[(1, 0)]);
    let pitch = (-r[(2, 0)]).atan2(cos_pitch);
    if cos_pitch > 1e-12 {
        (
            r[(2, 1)].atan2(r[(2, 2)]),
            pitch,
            r[(1, 0)].atan2(r[(0, 0)]),
        )
    } else {
        // Gimbal lock: only roll − yaw (or roll + yaw) is defined; put it in yaw.
        (0.0, pitch, (-r[(0, 1)]).atan2(r[(1, 1)]))
    }
}

/// A number as the URDF shows it: rounding noise below 1e-12 (sums that
/// should be 0, like -2.2e-37) as 0, small and large magnitudes with an
/// exponent, the rest as the shortest decimal that reads back the same.
/// (Rust's `{}` never writes an exponent: 2.2e-37 came out as 0.0…02188.)
struct N(f64);

impl std::fmt::Display for N {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x = self.0;
        if x.abs() < 1e-12 {
            write!(f, "0")
        } else if x.abs() < 1e-3 || x.abs() >= 1e7 {
            write!(f, "{x:e}")
        } else {
            write!(f, "{x}")
        }
    }
}

/// `xyz="…" rpy="…"` of a pose.
fn origin(pose: &Pose) -> String {
    let t = pose.translation.vector;
    let (roll, pitch, yaw) = rpy(&pose.rotation);
    format!(
        "xyz=\"{} {} {}\" rpy=\"{} {} {}\"",
        N(t.x),
        N(t.y),
        N(t.z),
        N(roll),
        N(pitch),
        N(yaw)
    )
}

/// Link name of segment `s`.
pub fn link_name(s: usize) -> String {
    if s == 0 {
        "base".into()
    } else {
        format!("segment_{s}")
    }
}

/// The robot as URDF: a link per rigid segment (mass, inertia, box
/// visuals and collisions), a revolute joint per servo, the base fixed to
/// the world. Long because the document is written top to bottom in the
/// order URDF readers expect, each element where it appears.
///
/// A servo's joint is `servo_<bus ID>`; a flower's petals' are
/// `flower<module>_petal<i>`, petals 1-4 mimicking petal 0.
pub fn urdf(plan: &BodyPlan, name: &str) -> String {
    let mut out = String::new();
    let name: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let _ = writeln!(out, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        out,
        "<!-- A pulvinus robot: {} modules, {} servos, {} panels, developed in the {} environment. -->",
        plan.modules.len(),
        plan.servo_count(),
        plan.panels.len(),
        plan.environment
    );
    let _ = writeln!(out, "<robot name=\"{name}\">");
    // One material per genome state in use.
    let mut states: Vec<u32> = plan.modules.iter().map(|m| m.state).collect();
    states.sort_unstable();
    states.dedup();
    for state in &states {
        let colour = plan
            .modules
            .iter()
            .find(|m| m.state == *state)
            .map(|m| m.colour)
            .unwrap_or([128, 128, 128]);
        let _ = writeln!(
            out,
            "  <material name=\"state_{state}\"><color rgba=\"{} {} {} 1\"/></material>",
            N(colour[0] as f64 / 255.0),
            N(colour[1] as f64 / 255.0),
            N(colour[2] as f64 / 255.0)
        );
    }
    let _ = writeln!(out, "  <link name=\"world\"/>");
    let _ = writeln!(
        out,
        "  <joint name=\"base_fixed\" type=\"fixed\">\n    <parent link=\"world\"/>\n    <child link=\"base\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n  </joint>"
    );
    for (s, segment) in plan.segments.iter().enumerate() {
        let to_link = segment.frame.inverse();
        let shapes: Vec<_> = plan.shapes.iter().filter(|x| x.segment == s).collect();
        let mass: f64 = shapes.iter().map(|x| x.mass).sum();
        let com_world: Point3<f64> = if mass > 0.0 {
            Point3::from(
                shapes
                    .iter()
                    .map(|x| x.obb.centre().coords * x.mass)
                    .sum::<Vector3<f64>>()
                    / mass,
            )
        } else {
            segment.frame.translation.vector.into()
        };
        let com = to_link * com_world;
        // Inertia about the centre of mass, in link axes.
        let mut inertia = Matrix3::zeros();
        for x in &shapes {
            let h = x.obb.half_extents;
            let m = x.mass;
            let local = Matrix3::from_diagonal(&Vector3::new(
                m / 3.0 * (h.y * h.y + h.z * h.z),
                m / 3.0 * (h.x * h.x + h.z * h.z),
                m / 3.0 * (h.x * h.x + h.y * h.y),
            ));
            let box_in_link = to_link * x.obb.pose;
            let r = box_in_link.rotation.to_rotation_matrix();
            let rotated = r.matrix() * local * r.matrix().transpose();
            let d = box_in_link.translation.vector - com.coords;
            let shift = Matrix3::identity() * d.dot(&d) - d * d.transpose();
            inertia += rotated + shift * m;
        }
        let _ = writeln!(out, "  <link name=\"{}\">", link_name(s));
        let _ = writeln!(
            out,
            "    <inertial>\n      <origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\n      <mass value=\"{}\"/>\n      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    </inertial>",
            N(com.x),
            N(com.y),
            N(com.z),
            N(mass),
            N(inertia[(0, 0)]),
            N(inertia[(0, 1)]),
            N(inertia[(0, 2)]),
            N(inertia[(1, 1)]),
            N(inertia[(1, 2)]),
            N(inertia[(2, 2)])
        );
        for x in &shapes {
            let pose = origin(&(to_link * x.obb.pose));
            let size = x.obb.half_extents * 2.0;
            let module = &plan.modules[x.module];
            let geometry = format!(
                "<geometry><box size=\"{} {} {}\"/></geometry>",
                N(size.x),
                N(size.y),
                N(size.z)
            );
            let _ = writeln!(
                out,
                "    <visual name=\"m{}_{}_{}\">\n      <origin {pose}/>\n      {geometry}\n      <material name=\"state_{}\"/>\n    </visual>",
                module.id, module.kind, x.name, module.state
            );
            let _ = writeln!(
                out,
                "    <collision name=\"m{}_{}_{}\">\n      <origin {pose}/>\n      {geometry}\n    </collision>",
                module.id, module.kind, x.name
            );
        }
        let _ = writeln!(out, "  </link>");
    }
    for joint in &plan.joints {
        let child = &plan.segments[joint.child_segment];
        let parent = &plan.segments[joint.parent_segment];
        let relative = parent.frame.inverse() * child.frame;
        // A flower's petals 1-4 mimic its petal 0: one actuator drives them.
        let mimic = match joint.kind {
            JointKind::Petal(i) if i > 0 => format!(
                "\n    <mimic joint=\"{}\" multiplier=\"1\" offset=\"0\"/>",
                joint_name(JointKind::Petal(0), joint.module, 0)
            ),
            _ => String::new(),
        };
        let _ = writeln!(
            out,
            "  <joint name=\"{}\" type=\"revolute\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    <origin {}/>\n    <axis xyz=\"1 0 0\"/>\n    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>{mimic}\n  </joint>",
            joint_name(joint.kind, joint.module, joint.servo_id),
            link_name(joint.parent_segment),
            link_name(joint.child_segment),
            origin(&relative),
            N(joint.lower_limit),
            N(joint.upper_limit),
            N(joint.max_torque),
            N(joint.max_speed)
        );
    }
    let _ = writeln!(out, "</robot>");
    out
}

/// A joint's name: `servo_<bus ID>`, or `flower<module>_petal<i>`.
pub fn joint_name(kind: JointKind, module: usize, servo_id: u32) -> String {
    match kind {
        JointKind::Servo => format!("servo_{servo_id}"),
        JointKind::Petal(i) => format!("flower{module}_petal{i}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use pulvinus_common::genome::DEFAULT_LAYOUT;
    use pulvinus_common::{Caps, Environment, SeededRng, Variation, develop};
    use rand::SeedableRng;
    use std::collections::HashMap;

    fn numbers(text: &str) -> Vec<f64> {
        text.split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect()
    }

    fn pose_of(node: roxmltree::Node) -> Pose {
        let o = node
            .children()
            .find(|c| c.has_tag_name("origin"))
            .expect("an origin");
        let xyz = numbers(o.attribute("xyz").unwrap());
        let rpy = numbers(o.attribute("rpy").unwrap());
        Pose::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        )
    }

    /// Random robots with servos and panels, from seeded genomes.
    fn robots() -> Vec<BodyPlan> {
        (0..200)
            .filter_map(|seed| {
                let mut rng = SeededRng::seed_from_u64(seed);
                let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
                develop(&genome, Environment::Stationary, &Caps::inventory()).ok()
            })
            .filter(|p| p.joints.len() >= 2 && !p.panels.is_empty())
            .take(10)
            .collect()
    }

    #[test]
    fn rpy_round_trips_also_at_gimbal_lock() {
        use std::f64::consts::FRAC_PI_2;
        for (r, p, y) in [
            (0.3, 0.2, -1.1),
            (0.3, FRAC_PI_2, 0.7),
            (-0.4, -FRAC_PI_2, 2.0),
            (3.0, 1.5, -3.0),
            (0.0, 0.0, 0.0),
        ] {
            let q = UnitQuaternion::from_euler_angles(r, p, y);
            let (a, b, c) = rpy(&q);
            let back = UnitQuaternion::from_euler_angles(a, b, c);
            assert!(
                back.angle_to(&q) < 1e-12,
                "{r} {p} {y}: {}",
                back.angle_to(&q)
            );
        }
    }

    #[test]
    fn numbers_read_as_a_person_would_write_them() {
        assert_eq!(N(-2.188e-37).to_string(), "0");
        assert_eq!(N(1.5e-5).to_string(), "1.5e-5");
        assert_eq!(N(0.025).to_string(), "0.025");
        assert_eq!(
            N(-std::f64::consts::FRAC_PI_2).to_string(),
            "-1.5707963267948966"
        );
        // Every number of every exported robot is short and reads back.
        for plan in robots() {
            let text = urdf(&plan, "robot");
            let doc = roxmltree::Document::parse(&text).unwrap();
            for node in doc.descendants().filter(|n| n.is_element()) {
                for attribute in node.attributes() {
                    if matches!(attribute.name(), "name" | "link" | "type" | "version") {
                        continue;
                    }
                    for word in attribute.value().split_whitespace() {
                        assert!(word.len() <= 24, "{}: {word}", attribute.name());
                        assert!(word.parse::<f64>().is_ok(), "{}: {word}", attribute.name());
                    }
                }
            }
        }
    }

    #[test]
    fn exported_urdf_matches_the_body_plan() {
        let plans = robots();
        assert!(plans.len() >= 5, "enough robots to test");
        for plan in &plans {
            let text = urdf(plan, "robot");
            let doc = roxmltree::Document::parse(&text).expect("well-formed XML");
            let robot = doc.root_element();
            assert_eq!(robot.tag_name().name(), "robot");
            let links: Vec<_> = robot
                .children()
                .filter(|n| n.has_tag_name("link"))
                .collect();
            assert_eq!(links.len(), plan.segments.len() + 1, "segments and world");
            let joints: Vec<_> = robot
                .children()
                .filter(|n| n.has_tag_name("joint"))
                .collect();
            let revolute: Vec<_> = joints
                .iter()
                .filter(|j| j.attribute("type") == Some("revolute"))
                .collect();
            assert_eq!(revolute.len(), plan.joints.len());
            for j in &revolute {
                let limit = j.children().find(|c| c.has_tag_name("limit")).unwrap();
                let get = |a| limit.attribute(a).unwrap().parse::<f64>().unwrap();
                assert!((get("lower") + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
                assert!((get("upper") - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
                assert_eq!(get("effort"), 1.5);
                assert!((get("velocity") - 5.236).abs() < 1e-3);
            }
            // Masses: every link's, and the total, against the modules'.
            let mut total = 0.0;
            for link in &links {
                if let Some(inertial) = link.children().find(|c| c.has_tag_name("inertial")) {
                    let mass = inertial
                        .children()
                        .find(|c| c.has_tag_name("mass"))
                        .unwrap();
                    total += mass.attribute("value").unwrap().parse::<f64>().unwrap();
                }
            }
            let expected: f64 = plan.shapes.iter().map(|s| s.mass).sum();
            assert!((total - expected).abs() < 1e-9, "{total} vs {expected}");
            // Link poses at zero angles by chaining the joint origins.
            let mut world: HashMap<String, Pose> = HashMap::new();
            world.insert("world".into(), Pose::identity());
            while world.len() < links.len() {
                for j in &joints {
                    let parent = j.children().find(|c| c.has_tag_name("parent")).unwrap();
                    let child = j.children().find(|c| c.has_tag_name("child")).unwrap();
                    let (p, c) = (
                        parent.attribute("link").unwrap(),
                        child.attribute("link").unwrap(),
                    );
                    if let Some(at) = world.get(p).copied() {
                        world.entry(c.to_string()).or_insert(at * pose_of(*j));
                    }
                }
            }
            for (s, segment) in plan.segments.iter().enumerate() {
                let got = world[&link_name(s)];
                assert!((got.translation.vector - segment.frame.translation.vector).norm() < 1e-9);
                let turn = got.rotation.angle_to(&segment.frame.rotation);
                assert!(turn < 1e-9, "segment {s}: {turn} rad off");
            }
            // Every panel box where the body plan has it.
            let mut panels = 0;
            for link in &links {
                let at = world[link.attribute("name").unwrap()];
                for v in link.children().filter(|c| c.has_tag_name("visual")) {
                    let name = v.attribute("name").unwrap();
                    if !name.ends_with("_panel") {
                        continue;
                    }
                    panels += 1;
                    let module: usize = name[1..name.find('_').unwrap()].parse().unwrap();
                    let shape = plan
                        .shapes
                        .iter()
                        .find(|s| s.module == module && s.is_panel)
                        .unwrap();
                    let centre = (at * pose_of(v)).translation.vector;
                    assert!((centre - shape.obb.centre().coords).norm() < 1e-9);
                }
            }
            assert_eq!(panels, plan.panels.len());
        }
    }

    /// A flower's five petal hinges are revolute joints of 0-90° at a fifth
    /// of its actuator's torque, petals 1-4 mimicking petal 0.
    #[test]
    fn a_flowers_petals_are_hinges_that_mimic_the_first() {
        let plan = super::super::flower_on_base();
        let text = urdf(&plan, "flower");
        let doc = roxmltree::Document::parse(&text).expect("well-formed XML");
        let petals: Vec<_> = doc
            .descendants()
            .filter(|n| n.has_tag_name("joint") && n.attribute("type") == Some("revolute"))
            .collect();
        assert_eq!(petals.len(), 5);
        for (i, j) in petals.iter().enumerate() {
            assert_eq!(
                j.attribute("name"),
                Some(format!("flower1_petal{i}").as_str())
            );
            let limit = j.children().find(|c| c.has_tag_name("limit")).unwrap();
            let get = |a| limit.attribute(a).unwrap().parse::<f64>().unwrap();
            assert_eq!(get("lower"), 0.0);
            assert!((get("upper") - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
            assert!((get("effort") - 0.176 / 5.0).abs() < 1e-12);
            let mimic = j.children().find(|c| c.has_tag_name("mimic"));
            assert_eq!(
                mimic.and_then(|m| m.attribute("joint")),
                (i > 0).then_some("flower1_petal0"),
                "petal {i}"
            );
        }
    }
}
