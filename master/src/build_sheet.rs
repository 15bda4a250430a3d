//! Build sheets: how to put an evolved robot together on the lab bench,
//! as Markdown. The bill of modules against the lab inventory, the servo
//! IDs to set before fitting (the hardware worker expects IDs 1..N in
//! development order), and the assembly steps in development order: which
//! module goes on which face of which module, turned how far, each with
//! its genome state and colour, and a picture of the finished robot.

use pulvinus_common::{BodyPlan, ModuleKind};
use std::fmt::Write;

/// `#rrggbb` of a colour.
fn hex([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// The build sheet. `title` names the genome; `picture` is a path (relative
/// to the sheet) of a rendered image to show, if any.
pub fn build_sheet(plan: &BodyPlan, title: &str, picture: Option<&str>) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Build sheet: {title}\n");
    let _ = writeln!(
        out,
        "A robot of {} modules ({} servos, {} solar panels), developed in the {} environment. \
         Module numbers are development order; module 0 is the base.\n",
        plan.modules.len(),
        plan.joints.len(),
        plan.panels.len(),
        plan.environment
    );
    if let Some(picture) = picture {
        let _ = writeln!(out, "![The finished robot]({picture})\n");
    }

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

    if !plan.joints.is_empty() {
        let _ = writeln!(out, "## Servo IDs\n");
        let _ = writeln!(
            out,
            "Set each servo's ID (Dynamixel protocol 1.0, address 3) before fitting it; \
             `hardware-worker scan` lists what the bus sees.\n"
        );
        let _ = writeln!(out, "| servo ID | module | state | colour |");
        let _ = writeln!(out, "|---:|---:|---:|---|");
        for j in &plan.joints {
            let m = &plan.modules[j.module];
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                j.servo_id,
                m.id,
                m.state,
                hex(m.colour)
            );
        }
        let _ = writeln!(out);
    }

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
            hex(m.colour),
            face,
            face_name,
            parent.id,
            parent.kind,
            m.orientation * 90
        );
    }
    let _ = writeln!(
        out,
        "\nEvery servo starts at its centre position (0°, position 512) when the robot is \
         assembled: the body plan is given at zero angles."
    );
    out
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
        let sheet = build_sheet(&plan, "g.json", Some("robot.svg"));
        assert!(sheet.contains("![The finished robot](robot.svg)"));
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
}
