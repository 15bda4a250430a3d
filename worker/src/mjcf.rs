//! MJCF (MuJoCo's model format) export of a body plan with the simulator's
//! physics: the robot as the simulator builds it, for MuJoCo to run as an
//! independent reference (and for anyone who works in MuJoCo).
//!
//! - One body per rigid segment, nested as the servo tree, each with a
//!   hinge about its frame's x axis (±90°, the motor's back-EMF as the
//!   joint's damping, no friction or armature: the servo model is all the
//!   torque a joint gets) and one box
//!   geom per module box, with the box's mass (MuJoCo derives each body's
//!   inertia from them, as the simulator does).
//! - One actuator per servo that is exactly the servo model of
//!   `settings.rs`: a general actuator with force
//!   k·ctrl − k·q − d·q̇ capped at the servo torque; fed
//!   ctrl = s + (d/k)·ṡ (setpoint s, its slew rate ṡ), it gives
//!   τ = clamp(k·(s − q) + d·(ṡ − q̇), ±τmax).
//! - Contacts as the simulator's self-collision filter has them
//!   ([`crate::self_collision`]): every box touches the floor (a plane at
//!   z = 0), the obstacles and every box of another segment, panels and
//!   the fixed base (a static body, `segment_0`) included; MuJoCo's own
//!   parent–child filter is off. Where two segments have boxes that touch
//!   by construction, the pair of bodies is `<exclude>`d and each of their
//!   other pairs of boxes is listed as an explicit `<pair>` with the same
//!   contact parameters; friction is the simulator's.
//!
//! - The servo model's stiffness, damping and per-servo top speed as
//!   `<custom><numeric>` fields, so that a control sequence (the episode's
//!   targets) can be replayed from the file alone.
//!
//! Written by hand: the schema needed is small and every name in it is ours.

use crate::self_collision::{SelfCollision, part_name};
use crate::settings::PhysicsSettings;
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

/// Body name of segment `s` (0 is the base, a static body).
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
        "  <option timestep=\"{timestep}\" gravity=\"0 0 -9.81\" integrator=\"Euler\">\n    <flag filterparent=\"disable\"/>\n  </option>"
    );
    // Stiff limits (their time constant at MuJoCo's floor of two steps),
    // friction without torsion or rolling, as the simulator has it, and
    // the articulated core's contact softness (MuJoCo's defaults, written
    // out so that the two cannot part).
    let [timeconst, dampratio] = crate::articulated::CONTACT_SOLREF;
    let [low, high, width, mid] = crate::articulated::CONTACT_SOLIMP;
    let contact = format!(
        "condim=\"3\" solref=\"{timeconst} {dampratio}\" solimp=\"{low} {high} {width} {mid} 2\""
    );
    let _ = writeln!(
        out,
        "  <default>\n    <joint solreflimit=\"{} 1\"/>\n    <geom {contact} friction=\"{friction} 0 0\" contype=\"1\" conaffinity=\"1\"/>\n    <pair {contact} friction=\"{friction} {friction} 0 0 0\"/>\n  </default>",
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
        "    <geom name=\"floor\" type=\"plane\" size=\"5 5 0.1\" rgba=\"0.82 0.82 0.8 1\"/>"
    );
    for (i, obstacle) in plan.environment.obstacles().iter().enumerate() {
        let h = obstacle.half_extents;
        let _ = writeln!(
            out,
            "    <geom name=\"obstacle_{i}\" type=\"box\" size=\"{} {} {}\" {}/>",
            h.x,
            h.y,
            h.z,
            placement(&obstacle.pose),
        );
    }
    write_body(&mut out, plan, 0, 2);
    let _ = writeln!(out, "  </worldbody>");
    write_contacts(&mut out, plan);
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

/// The self-collision filter's exclusions: per pair of segments with boxes
/// that touch by construction, the bodies excluded and their other pairs
/// of boxes listed.
fn write_contacts(out: &mut String, plan: &BodyPlan) {
    let filter = SelfCollision::of(plan);
    let mut segment_pairs: Vec<(usize, usize)> = filter
        .excluded()
        .iter()
        .map(|&(a, b)| {
            let (sa, sb) = (plan.shapes[a].segment, plan.shapes[b].segment);
            (sa.min(sb), sa.max(sb))
        })
        .collect();
    segment_pairs.sort_unstable();
    segment_pairs.dedup();
    let _ = writeln!(out, "  <contact>");
    for &(sa, sb) in &segment_pairs {
        let _ = writeln!(
            out,
            "    <exclude body1=\"{}\" body2=\"{}\"/>",
            body_name(sa),
            body_name(sb)
        );
        let of = |s: usize| (0..plan.shapes.len()).filter(move |&i| plan.shapes[i].segment == s);
        for a in of(sa) {
            for b in of(sb).filter(|&b| filter.may_collide(a, b)) {
                let _ = writeln!(
                    out,
                    "    <pair geom1=\"{}\" geom2=\"{}\"/>",
                    part_name(plan, a),
                    part_name(plan, b)
                );
            }
        }
    }
    let _ = writeln!(out, "  </contact>");
}

/// One box geom per shape of segment `s`, in the segment's frame.
fn write_geoms(out: &mut String, plan: &BodyPlan, s: usize, indent: &str) {
    let to_segment = plan.segments[s].frame.inverse();
    for (i, shape) in plan
        .shapes
        .iter()
        .enumerate()
        .filter(|(_, x)| x.segment == s)
    {
        let h = shape.obb.half_extents;
        // The module's colour, as the pictures draw it (looks only).
        let [r, g, b] = if shape.is_panel {
            PANEL_RGB
        } else {
            plan.modules[shape.module].colour
        }
        .map(|c| f64::from(c) / 255.0);
        let _ = writeln!(
            out,
            "{indent}<geom name=\"{}\" type=\"box\" size=\"{} {} {}\" {} mass=\"{}\" rgba=\"{r:.3} {g:.3} {b:.3} 1\"/>",
            part_name(plan, i),
            h.x,
            h.y,
            h.z,
            placement(&(to_segment * shape.obb.pose)),
            shape.mass
        );
    }
}

/// Segment `s` as a body (the base's fixed to the world, every other on
/// its hinge), with its boxes and, nested, the segments it carries.
fn write_body(out: &mut String, plan: &BodyPlan, s: usize, depth: usize) {
    let indent = "  ".repeat(depth);
    let segment = &plan.segments[s];
    let to_parent = match segment.parent {
        Some(p) => plan.segments[p].frame.inverse() * segment.frame,
        None => segment.frame,
    };
    let _ = writeln!(
        out,
        "{indent}<body name=\"{}\" {}>",
        body_name(s),
        placement(&to_parent)
    );
    if let Some(j) = segment.joint {
        let joint = &plan.joints[j];
        let _ = writeln!(
            out,
            "{indent}  <joint name=\"{}\" type=\"hinge\" axis=\"1 0 0\" range=\"{} {}\" damping=\"{}\" armature=\"0\" frictionloss=\"0\"/>",
            joint_name(joint),
            joint.lower_limit,
            joint.upper_limit,
            joint.back_emf()
        );
    }
    write_geoms(out, plan, s, &format!("{indent}  "));
    for child in plan.segments.iter().filter(|c| c.parent == Some(s)) {
        write_body(out, plan, child.id, depth + 1);
    }
    let _ = writeln!(out, "{indent}</body>");
}
