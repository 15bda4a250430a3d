//! Build sheets: how to put an evolved robot together on the lab bench,
//! as Markdown. The bill of modules against the lab inventory, the servo
//! IDs to set before fitting (the hardware worker expects IDs 1..N in
//! development order), and the assembly steps in development order: which
//! module goes on which face of which module, turned how far, each with
//! its genome state and colour. With pictures: the finished robot with
//! its modules numbered, a diagram of each module kind's faces (numbers,
//! names, the reference arrow orientations are counted from), and one
//! picture per step with the module it adds outlined. The parts the model
//! adds to the paper's modules (the base's pedestal, the servos' U
//! brackets) are flagged with their sizes.

use super::hex_colour;
use nalgebra::Vector3;
use pulvinus_common::catalogue::Part;
use pulvinus_common::{BodyPlan, ModuleKind};
use std::fmt::Write;

/// The pictures a sheet shows, as paths relative to it.
#[derive(Clone, Debug, Default)]
pub struct Pictures {
    /// The finished robot, modules numbered.
    pub robot: Option<String>,
    /// Step k's picture (module k added, outlined) at index k − 1.
    pub steps: Vec<String>,
    /// The face diagram of each module kind the robot uses.
    pub faces: Vec<(ModuleKind, String)>,
}

/// A direction in a module's frame in words: an axis, or its components.
fn direction(v: &Vector3<f64>) -> String {
    for (axis, name) in [
        (Vector3::x(), "x"),
        (Vector3::y(), "y"),
        (Vector3::z(), "z"),
    ] {
        let d = v.dot(&axis);
        if d > 1.0 - 1e-9 {
            return format!("+{name}");
        }
        if d < -1.0 + 1e-9 {
            return format!("−{name}");
        }
    }
    format!("({:.2}, {:.2}, {:.2})", v.x, v.y, v.z)
}

/// The part the model adds to a kind's module, if any: its name, its
/// boxes' sizes in words (mm, from the catalogue), and what it is for.
fn model_part(kind: ModuleKind) -> Option<(&'static str, String, &'static str)> {
    let (name, prefix, what) = match kind {
        ModuleKind::Base => (
            "pedestal",
            "pedestal",
            "under site 1, so that modules on the tilted sites clear the base",
        ),
        ModuleKind::Servo => (
            "U bracket",
            "bracket",
            "on the servo horn; it turns with the shaft, and the servo's top, left and right faces are its faces",
        ),
        _ => return None,
    };
    let sizes: Vec<String> = kind
        .spec()
        .shapes
        .iter()
        .filter(|s| s.name.starts_with(prefix))
        .map(|s| {
            let h = s.local.half_extents * 2000.0;
            let part = s
                .name
                .strip_prefix(prefix)
                .unwrap_or("")
                .trim_start_matches('_');
            let part = if part.is_empty() {
                String::new()
            } else {
                format!("{} ", part.replace('_', " "))
            };
            format!("{part}{:.1} × {:.1} × {:.1}", h.x, h.y, h.z)
        })
        .collect();
    Some((name, sizes.join("; "), what))
}

/// The build sheet. `title` names the genome; `pictures` are paths
/// (relative to the sheet) of rendered images to show, if any. Its
/// sections in order: what the robot is, the bill of modules, the parts
/// the model adds, each module kind's faces, the servo IDs, and the
/// assembly steps.
pub fn build_sheet(plan: &BodyPlan, title: &str, pictures: &Pictures) -> String {
    let mut out = String::new();
    introduction(&mut out, plan, title, pictures);
    bill_of_modules(&mut out, plan);
    let kinds: Vec<ModuleKind> = ModuleKind::ALL
        .into_iter()
        .filter(|&k| plan.count(k) > 0)
        .collect();
    model_parts(&mut out, plan, &kinds);
    faces(&mut out, &kinds, pictures);
    servo_ids(&mut out, plan);
    assembly(&mut out, plan, pictures);
    out
}

/// The title, what the robot is, and its picture.
fn introduction(out: &mut String, plan: &BodyPlan, title: &str, pictures: &Pictures) {
    let _ = writeln!(out, "# Build sheet: {title}\n");
    let _ = writeln!(
        out,
        "A robot of {} modules ({} servos, {}{} solar panels), developed in the {} environment. \
         Module numbers are development order; module 0 is the base.\n",
        plan.modules.len(),
        plan.servo_count(),
        match plan.count(ModuleKind::Flower) {
            0 => String::new(),
            n => format!(
                "{} with 5 petals each, ",
                pulvinus_common::text::count(n as u64, "flower")
            ),
        },
        plan.panels.len(),
        plan.environment
    );
    if let Some(picture) = &pictures.robot {
        let _ = writeln!(
            out,
            "![The finished robot, each module's number on it]({picture})\n"
        );
    }
}

/// The modules needed against the lab inventory.
fn bill_of_modules(out: &mut String, plan: &BodyPlan) {
    let _ = writeln!(out, "## Bill of modules\n");
    let _ = writeln!(out, "| module | needed | in the lab | left over |");
    let _ = writeln!(out, "|---|---:|---:|---:|");
    let mut short = vec![];
    for kind in ModuleKind::ALL {
        let needed = plan.count(kind);
        let have = kind.spec().inventory;
        if needed > have {
            short.push(kind);
        }
        let _ = writeln!(
            out,
            "| {kind} | {needed} | {have} | {} |",
            have as i64 - needed as i64
        );
    }
    if short.is_empty() {
        let _ = writeln!(out, "\nThe lab inventory covers every module.\n");
    } else {
        let names: Vec<String> = short.iter().map(|k| k.to_string()).collect();
        let _ = writeln!(
            out,
            "\n**The lab does not have enough: {}.**\n",
            names.join(", ")
        );
    }
}

/// The parts the model adds (pedestal, U bracket): to be made.
fn model_parts(out: &mut String, plan: &BodyPlan, kinds: &[ModuleKind]) {
    let added: Vec<(ModuleKind, u32)> = kinds
        .iter()
        .filter(|&&k| model_part(k).is_some())
        .map(|&k| (k, plan.count(k)))
        .collect();
    if !added.is_empty() {
        let _ = writeln!(out, "## Parts the model adds (make these)\n");
        let _ = writeln!(
            out,
            "The paper's modules do not give these parts; the simulated robot has them, so \
             the real one needs them, made to these outer sizes (mm; x along a servo's hinge \
             axis):\n"
        );
        let _ = writeln!(out, "| part | of | needed | boxes, x × y × z mm | where |");
        let _ = writeln!(out, "|---|---|---:|---|---|");
        for (kind, n) in added {
            if let Some((name, sizes, what)) = model_part(kind) {
                let _ = writeln!(
                    out,
                    "| **{name}** (model) | {kind} | {n} | {sizes} | {what} |"
                );
            }
        }
        let _ = writeln!(out);
    }
    flower_parts(out, plan);
}

/// A flower's hub, petals and actuator: the model's sizes, to be made.
fn flower_parts(out: &mut String, plan: &BodyPlan) {
    let flowers = plan.count(ModuleKind::Flower);
    if flowers == 0 {
        return;
    }
    use pulvinus_common::catalogue::flower;
    let [l, w, t] = flower::PETAL_SIZE.map(|x| x * 1000.0);
    let _ = writeln!(out, "## Flowers (make these)\n");
    let _ = writeln!(
        out,
        "Each of the {flowers} flower(s) is a 55 × 55 × {:.0} mm hub (80 g) with five petals \
         round its top, each a {l:.0} × {w:.0} × {t:.0} mm solar panel (10 g) hinged on the \
         hub's top edge, 27.5 mm from its centre, at 72° spacing. One actuator opens all five \
         together through a linkage, from closed (0°: petals upright, panels facing each \
         other) to fully open (90°: petals flat, panels up): a micro servo of {:.3} N·m and \
         {:.2} rad/s (the SG90 class). It is not a Dynamixel and not on the servo bus: it \
         needs its own driver, and the hardware worker refuses robots with flowers. The \
         petals start closed.\n",
        flower::HUB_HEIGHT * 1000.0,
        flower::ACTUATOR_TORQUE,
        flower::MAX_SPEED,
    );
}

/// Each used module kind's faces, with their diagrams.
fn faces(out: &mut String, kinds: &[ModuleKind], pictures: &Pictures) {
    let _ = writeln!(out, "## Faces of each module\n");
    let _ = writeln!(
        out,
        "A module goes on a **female face** of its parent, its own **mounting face** (M) \
         flat against it. Each female face has a reference arrow; \"turned k·90°\" means \
         the child's own arrow (M's) points along the face's arrow turned k·90° \
         **counter-clockwise, seen from outside the face** (0° = the two arrows together). \
         Directions are in the module's own frame: +z from its mounting face into it, and \
         for a servo x along the hinge axis.\n"
    );
    for kind in kinds {
        let spec = kind.spec();
        let _ = writeln!(out, "### {kind}\n");
        if let Some((_, picture)) = pictures.faces.iter().find(|(k, _)| k == kind) {
            let _ = writeln!(out, "![The faces of the {kind} module]({picture})\n");
        }
        let _ = writeln!(
            out,
            "| face | name | moves with | outward | reference arrow |"
        );
        let _ = writeln!(out, "|---:|---|---|---|---|");
        for (i, f) in spec.faces.iter().enumerate() {
            let moves = match f.part {
                Part::Fixed => "the module",
                Part::Bracket => "the servo's bracket (turns)",
                Part::Petal(_) => "a petal (turns)",
            };
            let _ = writeln!(
                out,
                "| {i} | {} | {moves} | {} | {} |",
                f.name,
                direction(&(f.frame.rotation * Vector3::z())),
                direction(&(f.frame.rotation * Vector3::x())),
            );
        }
        if *kind != ModuleKind::Base {
            let _ = writeln!(out, "| M | mounting face | the module | −z | +x |");
        }
        let _ = writeln!(out);
    }
}

/// The servo IDs to set, by module.
fn servo_ids(out: &mut String, plan: &BodyPlan) {
    if plan.servo_count() > 0 {
        let _ = writeln!(out, "## Servo IDs\n");
        let _ = writeln!(
            out,
            "Set each servo's ID (Dynamixel protocol 1.0, address 3) before fitting it; \
             `hardware-worker scan` lists what the bus sees.\n"
        );
        let _ = writeln!(out, "| servo ID | module | state | colour |");
        let _ = writeln!(out, "|---:|---:|---:|---|");
        for j in plan.joints.iter().filter(|j| j.is_servo()) {
            let m = &plan.modules[j.module];
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                j.servo_id,
                m.id,
                m.state,
                hex_colour(m.colour)
            );
        }
        let _ = writeln!(out);
    }
}

/// The assembly steps, in development order, each with its picture.
fn assembly(out: &mut String, plan: &BodyPlan, pictures: &Pictures) {
    let _ = writeln!(out, "## Assembly, in order\n");
    let _ = writeln!(
        out,
        "1. Fix the **base** (module 0) to the bench, its sites up."
    );
    for m in plan.modules.iter().skip(1) {
        let (Some(parent), Some(face)) = (m.parent, m.parent_face) else {
            continue;
        };
        let parent = &plan.modules[parent];
        let face_name = parent
            .kind
            .spec()
            .faces
            .get(face as usize)
            .map_or("?", |f| f.name);
        let servo = m
            .servo_id
            .map(|id| format!(" It is servo ID {id}."))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "1. Module {}: a **{}** (state {}, colour {}) on face {} \"{}\" of module {} ({}), \
             turned {}° about that face's normal.{servo}",
            m.id,
            m.kind,
            m.state,
            hex_colour(m.colour),
            face,
            face_name,
            parent.id,
            parent.kind,
            m.orientation * 90
        );
        if let Some(picture) = pictures.steps.get(m.id - 1) {
            let _ = writeln!(
                out,
                "\n   ![Step {}: module {} added, outlined]({picture})\n",
                m.id, m.id
            );
        }
    }
    let _ = writeln!(
        out,
        "\nEvery servo starts at its centre position (0°, position 512) when the robot is \
         assembled: the body plan is given at zero angles."
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::genome::DEFAULT_LAYOUT;
    use pulvinus_common::{Caps, Environment, SeededRng, Variation, develop};
    use rand::SeedableRng;

    #[test]
    fn a_sheet_lists_every_module_once_in_order_with_its_servo_id() {
        let plan = (0..100)
            .filter_map(|seed| {
                let mut rng = SeededRng::seed_from_u64(seed);
                let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
                develop(&genome, Environment::Moving, &Caps::inventory()).ok()
            })
            .find(|p| p.joints.len() >= 2 && p.modules.len() >= 5)
            .unwrap();
        let pictures = Pictures {
            robot: Some("robot.svg".into()),
            steps: (1..plan.modules.len())
                .map(|k| format!("robot-step-{k}.svg"))
                .collect(),
            faces: vec![(ModuleKind::Servo, "robot-faces-servo.svg".into())],
        };
        let sheet = build_sheet(&plan, "g.json", &pictures);
        assert!(sheet.contains("![The finished robot, each module's number on it](robot.svg)"));
        for k in 1..plan.modules.len() {
            assert!(
                sheet.contains(&format!(
                    "![Step {k}: module {k} added, outlined](robot-step-{k}.svg)"
                )),
                "step {k}"
            );
        }
        // Each kind's faces are listed, with the servo's diagram, and the
        // model's own parts flagged with their sizes.
        assert!(sheet.contains("![The faces of the servo module](robot-faces-servo.svg)"));
        assert!(
            sheet.contains("| 2 | right | the servo's bracket (turns) | +x | +z |"),
            "{sheet}"
        );
        assert!(sheet.contains("| M | mounting face | the module | −z | +x |"));
        assert!(
            sheet.contains("| **pedestal** (model) | base | 1 | 35.0 × 35.0 × 41.2 |"),
            "{sheet}"
        );
        assert!(sheet.contains(&format!(
            "| **U bracket** (model) | servo | {} | top 55.0 × 55.0 × 3.0; leg right 3.0 × 36.0 × 47.0; leg left 3.0 × 36.0 × 47.0 |",
            plan.joints.len()
        )), "{sheet}");
        assert!(sheet.contains("counter-clockwise, seen from outside the face"));
        let steps: Vec<&str> = sheet.lines().filter(|l| l.starts_with("1. ")).collect();
        assert_eq!(steps.len(), plan.modules.len(), "the base and each module");
        for (m, step) in plan.modules.iter().zip(&steps).skip(1) {
            assert!(step.starts_with(&format!("1. Module {}: a **{}**", m.id, m.kind)));
            if let Some(id) = m.servo_id {
                assert!(step.ends_with(&format!("It is servo ID {id}.")), "{step}");
            }
        }
        let servo_rows = sheet
            .lines()
            .filter(|l| l.starts_with("| ") && l.split('|').count() == 6);
        assert!(servo_rows.count() >= plan.joints.len());
        let bill = sheet.lines().find(|l| l.starts_with("| servo | ")).unwrap();
        assert_eq!(
            bill,
            format!(
                "| servo | {} | 8 | {} |",
                plan.joints.len(),
                8 - plan.joints.len() as i64
            )
        );
    }

    /// A robot with a flower: no servo IDs to set, and the flower's parts
    /// and off-bus actuator described.
    #[test]
    fn a_sheet_describes_the_flower_and_its_actuator() {
        let plan = super::super::flower_on_base();
        let sheet = build_sheet(&plan, "flower", &Pictures::default());
        assert!(
            sheet.contains("0 servos, 1 flower with 5 petals each, 5 solar panels"),
            "{sheet}"
        );
        assert!(!sheet.contains("## Servo IDs"), "{sheet}");
        assert!(sheet.contains("## Flowers (make these)"));
        assert!(sheet.contains("0.176 N·m"));
        assert!(sheet.contains("not on the servo bus"));
    }
}
