//! The actuated flower against poses worked by hand (docs/model.md §1-2):
//! where its petals' hinges, normals and rays are at an opening angle, what
//! light they catch, what the network's output asks of the actuator and
//! what a petal's radian costs.

use nalgebra::{Point3, Vector3};
use pulvinus_common::catalogue::{Caps, JointKind, ModuleKind, flower, servo};
use pulvinus_common::light::LightProbe;
use pulvinus_common::{BodyPlan, Environment, Genome, develop};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

fn flower_on_base(out: f64, environment: Environment) -> BodyPlan {
    develop(
        &Genome::flower_on_base(out),
        environment,
        &Caps::inventory(),
    )
    .unwrap()
}

/// Petal i's hand-worked pose at opening `angle`, in the flower's module
/// frame: its hinge point, its panel normal, and its five ray origins
/// (centre, then (±25, ±12.5) mm along its length and width).
fn by_hand(i: usize, angle: f64) -> (Point3<f64>, Vector3<f64>, Vec<Point3<f64>>) {
    let around = 2.0 * PI * i as f64 / 5.0;
    let radial = Vector3::new(libm::cos(around), libm::sin(around), 0.0);
    let up = Vector3::z();
    let hinge = Point3::new(0.0, 0.0, 0.030) + radial * 0.0275;
    // Upright at 0 with the panel facing the axis; flat at 90°, panel up.
    let length = up * libm::cos(angle) + radial * libm::sin(angle);
    let normal = -radial * libm::cos(angle) + up * libm::sin(angle);
    let width = up.cross(&radial);
    let centre = hinge + length * 0.032;
    // 1.5 mm to the panel's surface, rays 3.5 mm above it.
    let lift = normal * (0.0015 + 0.0035);
    let mut rays = vec![centre + lift];
    for (u, v) in [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)] {
        rays.push(centre + length * (0.025 * u) + width * (0.0125 * v) + lift);
    }
    (hinge, normal, rays)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn a_flower_is_five_petal_hinges_that_open_from_upright_to_flat() {
    let plan = flower_on_base(1.0, Environment::Stationary);
    assert_eq!(plan.count(ModuleKind::Flower), 1);
    assert_eq!((plan.servo_count(), plan.petal_joint_count()), (0, 5));
    assert_eq!(plan.panels.len(), 5);
    let module = &plan.modules[1];
    assert_eq!(module.petal_segments.len(), 5);
    for (i, joint) in plan.joints.iter().enumerate() {
        assert_eq!(joint.kind, JointKind::Petal(i as u8));
        assert_eq!(joint.servo_id, 0, "a petal is not on the bus");
        assert_eq!((joint.lower_limit, joint.upper_limit), (0.0, FRAC_PI_2));
        assert!(close(joint.max_torque, 0.176 / 5.0));
        assert!(close(joint.max_speed, 10.47));
        let (hinge, _, _) = by_hand(i, 0.0);
        assert!((joint.anchor - module.pose * hinge).norm() < 1e-12);
    }
    for step in 0..=6 {
        let angle = FRAC_PI_2 * step as f64 / 6.0;
        let poses = plan.segment_poses(&[angle; 5]);
        for (i, panel) in plan.panels.iter().enumerate() {
            let (_, normal, rays) = by_hand(i, angle);
            let moved = plan.displacement(&poses, panel.segment);
            let got = moved * panel.normal;
            assert!(
                (got - module.pose.rotation * normal).norm() < 1e-12,
                "petal {i} at {angle}: normal {got:?}"
            );
            for (r, origin) in panel.ray_origins.iter().enumerate() {
                let want = module.pose * rays[r];
                assert!(
                    (moved * origin - want).norm() < 1e-12,
                    "petal {i} ray {r} at {angle}"
                );
            }
        }
        // The petals never overlap one another, open or closed.
        let shapes = plan.shapes_at(&[angle; 5]);
        let petals: Vec<_> = plan
            .shapes
            .iter()
            .zip(&shapes)
            .filter(|(s, _)| s.name.starts_with("petal_"))
            .map(|(_, b)| *b)
            .collect();
        for a in 0..5 {
            for b in a + 1..5 {
                assert!(
                    !petals[a].overlaps(&petals[b]),
                    "petals {a}, {b} at {angle}"
                );
            }
        }
    }
}

#[test]
fn the_petals_catch_the_light_that_reaches_their_rays() {
    let plan = flower_on_base(1.0, Environment::Stationary);
    let module = &plan.modules[1];
    let lamp = Point3::new(0.0, 0.0, 1.0);
    let mut probe = LightProbe::new(&plan);
    for angle in [0.0, FRAC_PI_4, FRAC_PI_2] {
        let exposure = probe.expose(&[angle; 5], &lamp);
        for i in 0..5 {
            // Nothing is above a petal's rays: each counts its cosine.
            let (_, normal, rays) = by_hand(i, angle);
            let normal = module.pose.rotation * normal;
            let want = rays
                .iter()
                .map(|r| {
                    let from = module.pose * r;
                    normal.dot(&(lamp - from).normalize()).max(0.0)
                })
                .sum::<f64>()
                / 5.0;
            assert!(
                (exposure.harvest[i] - want).abs() < 1e-12,
                "petal {i} at {angle}: {} against {want}",
                exposure.harvest[i]
            );
            assert_eq!(exposure.visible_rays[i], 5, "petal {i} at {angle}");
        }
        let total: f64 = exposure.harvest.iter().sum();
        if angle == 0.0 {
            // Closed, the panels face each other: under 0.03 each.
            assert!(total < 0.15, "{total}");
        } else if angle == FRAC_PI_2 {
            assert!(total > 4.9, "{total}");
        }
    }
    // The blocked environment's plate, 0.3 m up and 0.15 m square, shades
    // every ray of the open flower: the farthest passes it 66 mm out.
    let plan = flower_on_base(1.0, Environment::Blocked);
    let exposure = LightProbe::new(&plan).expose(&[FRAC_PI_2; 5], &lamp);
    assert_eq!(exposure.visible_rays, vec![0; 5]);
    assert_eq!(exposure.harvest, vec![0.0; 5]);
}

#[test]
fn the_output_opens_the_flower_and_a_petal_radian_costs_its_torque_share() {
    let plan = flower_on_base(1.0, Environment::Stationary);
    let petal = &plan.joints[0];
    assert_eq!(petal.target_angle(-1.0), 0.0);
    assert!(close(petal.target_angle(0.0), FRAC_PI_4));
    assert!(close(petal.target_angle(1.0), FRAC_PI_2));
    assert!(close(
        petal.energy_weight(),
        0.176 / 5.0 / servo::MAX_TORQUE
    ));
    // Five petals turning a radian together: the actuator's radian at its
    // torque's share of a servo's.
    let five: f64 = plan.joints.iter().map(|j| j.energy_weight()).sum();
    assert!(close(five, flower::ACTUATOR_TORQUE / servo::MAX_TORQUE));
}
