//! MJCF (MuJoCo's model format) export of a body plan with the simulator's
//! physics: the robot as the simulator builds it, for MuJoCo to run as an
//! independent reference (and for anyone who works in MuJoCo).
//!
//! - One body per rigid segment, nested as the servo tree, each with a
//!   hinge about its frame's x axis (±90°, no joint damping, friction or
//!   armature: the servo model is all the torque a joint gets) and one box
//!   geom per module box, with the box's mass (MuJoCo derives each body's
//!   inertia from them, as the simulator does).
//! - One actuator per servo that is exactly the servo model of
//!   `settings.rs`: a general actuator with force
//!   k·ctrl − k·q − d·q̇ capped at the servo torque; fed
//!   ctrl = s + (d/k)·ṡ (setpoint s, its slew rate ṡ), it gives
//!   τ = clamp(k·(s − q) + d·(ṡ − q̇), ±τmax).
//! - Contacts as the simulator filters them: the floor (a plane at z = 0)
//!   and obstacles touch every segment; panels touch only those
//!   (`contype`/`conaffinity` bits); segment pairs the simulator never
//!   lets touch (parent, grandparent, siblings, children, grandchildren,
//!   the base) are `<exclude>`d; friction is the simulator's. The base
//!   touches nothing (it is fixed, and the simulator filters it out).
//!
//! - The servo model's stiffness, damping and per-servo top speed as
//!   `<custom><numeric>` fields, so that a control sequence (the episode's
//!   targets) can be replayed from the file alone.
//!
//! Written by hand: the schema needed is small and every name in it is ours.

use crate::settings::PhysicsSettings;
use crate::world::excluded_segments;
use pulvinus_common::BodyPlan;
use pulvinus_common::geometry::Pose;
use std::fmt::Write;

/// `pos="…" quat="…"` of a pose (MuJoCo's quaternions are w x y z).
fn placement(pose: &Pose) -> String {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    format!(
        "pos=\"{} {} {}\" quat=\"{} {} {} {}\"",
        t.x, t.y, t.z, q.w, q.i, q.j, q.k
    )
}

/// Body name of segment `s` (0 is the base, part of the world body).
pub fn body_name(s: usize) -> String {
    format!("segment_{s}")
}

/// Joint and actuator name of a hinge: `servo_<bus ID>`, or a flower
/// petal's `flower<module>_petal<i>`.
pub fn joint_name(joint: &pulvinus_common::body::ServoJoint) -> String {
    match joint.kind {
        pulvinus_common::catalogue::JointKind::Servo => format!("servo_{}", joint.servo_id),
        pulvinus_common::catalogue::JointKind::Petal(i) => {
            format!("flower{}_petal{i}", joint.module)
        }
    }
}

/// Panels' colour in the viewer (as `master render` draws them).
const PANEL_RGB: [u8; 3] = [28, 44, 86];

// Contact bits: robot boxes collide with robot boxes and the environment;
// panels only with the environment.
const ROBOT_BIT: u32 = 1;
const PANEL_BIT: u32 = 2;

/// The robot, its environment and the servo actuators as MJCF, stepped
/// every `timestep` seconds.
pub fn mjcf(plan: &BodyPlan, settings: &PhysicsSettings, timestep: f64) -> String {
    let mut out = String::new();
    let friction = settings.friction as f64;
    let _ = writeln!(
        out,
        "<!-- A pulvinus robot: {} modules, {} servos, {} panels, in the {} environment. -->",
        plan.modules.len(),
        plan.servo_count(),
        plan.panels.len(),
        plan.environment
    );
    let _ = writeln!(out, "<mujoco model=\"pulvinus\">");
    let _ = writeln!(out, "  <compiler angle=\"radian\" autolimits=\"true\"/>");
    let _ = writeln!(
        out,
        "  <option timestep=\"{timestep}\" gravity=\"0 0 -9.81\" integrator=\"Euler\"/>"
    );
    // Stiff limits (their time constant at MuJoCo's floor of two steps),
    // friction without torsion or rolling, as the simulator has it, and
    // the articulated core's contact softness (MuJoCo's defaults, written
    // out so that the two cannot part).
    let [timeconst, dampratio] = crate::articulated::CONTACT_SOLREF;
    let [low, high, width, mid] = crate::articulated::CONTACT_SOLIMP;
    let _ = writeln!(
        out,
        "  <default>\n    <joint solreflimit=\"{} 1\"/>\n    <geom condim=\"3\" friction=\"{friction} 0 0\" solref=\"{timeconst} {dampratio}\" solimp=\"{low} {high} {width} {mid} 2\"/>\n  </default>",
        2.0 * timestep
    );
    // Looks only: a lit scene and a light floor for MuJoCo's viewer.
    let _ = writeln!(
        out,
        "  <visual>\n    <headlight ambient=\"0.45 0.45 0.45\" diffuse=\"0.6 0.6 0.6\"/>\n  </visual>"
    );
    let _ = writeln!(out, "  <worldbody>");
    let _ = writeln!(
        out,
        "    <light name=\"sun\" pos=\"0 0 3\" dir=\"0 0 -1\" directional=\"true\"/>"
    );
    let _ = writeln!(
        out,
        "    <geom name=\"floor\" type=\"plane\" size=\"5 5 0.1\" rgba=\"0.82 0.82 0.8 1\" contype=\"{ROBOT_BIT}\" conaffinity=\"{}\"/>",
        ROBOT_BIT | PANEL_BIT
    );
    for (i, obstacle) in plan.environment.obstacles().iter().enumerate() {
        let h = obstacle.half_extents;
        let _ = writeln!(
            out,
            "    <geom name=\"obstacle_{i}\" type=\"box\" size=\"{} {} {}\" {} contype=\"{ROBOT_BIT}\" conaffinity=\"{}\"/>",
            h.x,
            h.y,
            h.z,
            placement(&obstacle.pose),
            ROBOT_BIT | PANEL_BIT
        );
    }
    write_geoms(&mut out, plan, 0, "    ");
    for child in plan.segments.iter().filter(|s| s.parent == Some(0)) {
        write_body(&mut out, plan, child.id, 2);
    }
    let _ = writeln!(out, "  </worldbody>");
    let _ = writeln!(out, "  <contact>");
    for a in 1..plan.segments.len() {
        let mut excluded = excluded_segments(plan, a);
        excluded.sort_unstable();
        excluded.dedup();
        for b in excluded.into_iter().filter(|&b| b > a) {
            let _ = writeln!(
                out,
                "    <exclude body1=\"{}\" body2=\"{}\"/>",
                body_name(a),
                body_name(b)
            );
        }
    }
    let _ = writeln!(out, "  </contact>");
    let _ = writeln!(out, "  <actuator>");
    let (k, d) = (settings.stiffness as f64, settings.damping as f64);
    for joint in &plan.joints {
        let name = joint_name(joint);
        // A petal's motor is the servo's scaled by its torque share (the
        // same d/k, which the replay script reads once for every joint).
        let share = joint.torque_share();
        let (k, d) = (k * share, d * share);
        let _ = writeln!(
            out,
            "    <general name=\"{name}\" joint=\"{name}\" gaintype=\"fixed\" biastype=\"affine\" gainprm=\"{k}\" biasprm=\"0 {} {}\" forcerange=\"{} {}\"/>",
            -k, -d, -joint.max_torque, joint.max_torque
        );
    }
    let _ = writeln!(out, "  </actuator>");
    // The servo model's parameters, for a script that drives the
    // actuators from a control sequence (`worker/tools/mujoco_replay.py`):
    // MuJoCo keeps them as the model's `numeric` fields.
    let speeds: Vec<String> = plan
        .joints
        .iter()
        .map(|j| j.max_speed.to_string())
        .collect();
    let _ = writeln!(out, "  <custom>");
    let _ = writeln!(
        out,
        "    <numeric name=\"servo_stiffness\" data=\"{k}\"/>\n    <numeric name=\"servo_damping\" data=\"{d}\"/>"
    );
    if !speeds.is_empty() {
        let _ = writeln!(
            out,
            "    <numeric name=\"servo_max_speed\" data=\"{}\"/>",
            speeds.join(" ")
        );
    }
    let _ = writeln!(out, "  </custom>");
    let _ = writeln!(out, "</mujoco>");
    out
}

/// One box geom per shape of segment `s`, in the segment's frame.
fn write_geoms(out: &mut String, plan: &BodyPlan, s: usize, indent: &str) {
    let to_segment = plan.segments[s].frame.inverse();
    for shape in plan.shapes.iter().filter(|x| x.segment == s) {
        let h = shape.obb.half_extents;
        let (contype, conaffinity) = if s == 0 {
            (0, 0)
        } else if shape.is_panel {
            (PANEL_BIT, 0)
        } else {
            (ROBOT_BIT, ROBOT_BIT)
        };
        // The module's colour, as the pictures draw it (looks only).
        let [r, g, b] = if shape.is_panel {
            PANEL_RGB
        } else {
            plan.modules[shape.module].colour
        }
        .map(|c| f64::from(c) / 255.0);
        let _ = writeln!(
            out,
            "{indent}<geom name=\"m{}_{}\" type=\"box\" size=\"{} {} {}\" {} mass=\"{}\" contype=\"{contype}\" conaffinity=\"{conaffinity}\" rgba=\"{r:.3} {g:.3} {b:.3} 1\"/>",
            shape.module,
            shape.name,
            h.x,
            h.y,
            h.z,
            placement(&(to_segment * shape.obb.pose)),
            shape.mass
        );
    }
}

fn write_body(out: &mut String, plan: &BodyPlan, s: usize, depth: usize) {
    let indent = "  ".repeat(depth);
    let segment = &plan.segments[s];
    let parent = &plan.segments[segment.parent.unwrap_or(0)];
    let joint = &plan.joints[segment
        .joint
        .expect("a segment off the base hangs on a servo")];
    let _ = writeln!(
        out,
        "{indent}<body name=\"{}\" {}>",
        body_name(s),
        placement(&(parent.frame.inverse() * segment.frame))
    );
    let _ = writeln!(
        out,
        "{indent}  <joint name=\"{}\" type=\"hinge\" axis=\"1 0 0\" range=\"{} {}\" damping=\"0\" armature=\"0\" frictionloss=\"0\"/>",
        joint_name(joint),
        joint.lower_limit,
        joint.upper_limit
    );
    write_geoms(out, plan, s, &format!("{indent}  "));
    for child in plan.segments.iter().filter(|c| c.parent == Some(s)) {
        write_body(out, plan, child.id, depth + 1);
    }
    let _ = writeln!(out, "{indent}</body>");
}
