//! The actuated flower in both engines: its petals follow the network's
//! command at the actuator's speed to where it asks, the two engines agree,
//! a robot of 8 servos and 2 flowers (18 hinges, the wide core) runs, and
//! random robots of the flowers layout stay stable.

use pulvinus_common::catalogue::{Caps, ModuleKind, flower, servo};
use pulvinus_common::genome::parse_layout;
use pulvinus_common::scenario::{Scenario, Trace};
use pulvinus_common::{BodyPlan, Environment, Genome, SeededRng, Variation, develop};
use pulvinus_worker::{PhysicsSettings, RunOptions, run};
use rand::SeedableRng;
use std::f64::consts::FRAC_PI_4;

fn flower_on_base(out: f64) -> BodyPlan {
    develop(
        &Genome::flower_on_base(out),
        Environment::Stationary,
        &Caps::inventory(),
    )
    .unwrap()
}

/// Runs `plan` twice on the default engine: it ends ok, with the same
/// evaluation both times.
fn ok_and_repeatable(plan: &BodyPlan, scenario: &Scenario) -> pulvinus_worker::Outcome {
    let settings = PhysicsSettings::default();
    let first = run(plan, scenario, &settings, RunOptions::default());
    assert!(
        first.evaluation.status.is_ok(),
        "{:?}",
        first.evaluation.status
    );
    let again = run(plan, scenario, &settings, RunOptions::default());
    assert_eq!(first.evaluation, again.evaluation);
    first
}

fn traced(plan: &BodyPlan, settings: &PhysicsSettings) -> (f64, f64, Trace) {
    let outcome = run(
        plan,
        &Scenario {
            environment: Environment::Stationary,
            ..Scenario::default()
        },
        settings,
        RunOptions::traced(),
    );
    assert!(
        outcome.evaluation.status.is_ok(),
        "{:?}",
        outcome.evaluation.status
    );
    let e = outcome.evaluation;
    (e.fitness, e.energy, outcome.trace.expect("asked for"))
}

#[test]
fn the_petals_open_to_the_commanded_angle_at_the_actuators_speed() {
    for out in [-1.0, -0.5, 0.0, 1.0] {
        let plan = flower_on_base(out);
        let target = FRAC_PI_4 * (out + 1.0);
        let mut runs = vec![];
        for settings in [PhysicsSettings::default(), PhysicsSettings::rapier()] {
            let (fitness, energy, trace) = traced(&plan, &settings);
            let engine = format!("{:?}", settings.engine);
            for step in &trace.steps {
                let t = step.time;
                for (j, &angle) in step.angles.iter().enumerate() {
                    // Never ahead of the actuator's slewed setpoint by more
                    // than the servo model's overshoot (under 1°), never
                    // past its range.
                    let slack = 1f64.to_radians();
                    assert!(
                        angle <= flower::MAX_SPEED * t + slack && angle >= -slack,
                        "{engine} out {out}: petal {j} at {angle} at t = {t}"
                    );
                    assert!(angle <= flower::OPEN + 0.01, "{engine}: {angle}");
                    if t >= 0.5 {
                        assert!(
                            (angle - target).abs() < 1f64.to_radians(),
                            "{engine} out {out}: petal {j} at {angle}, asked {target}, t = {t}"
                        );
                    }
                }
            }
            // The five petals' turns, priced at their torque share.
            let share = flower::ACTUATOR_TORQUE / servo::MAX_TORQUE;
            assert!(
                (energy - share * target).abs() < 0.05 * share * target + 1e-6,
                "{engine} out {out}: energy {energy}, by hand {}",
                share * target
            );
            runs.push((fitness, trace));
        }
        // The two engines agree on the whole motion and the light.
        let (core, rapier) = (&runs[0], &runs[1]);
        for (a, b) in core.1.steps.iter().zip(&rapier.1.steps) {
            for (x, y) in a.angles.iter().zip(&b.angles) {
                assert!(
                    (x - y).abs() < 2f64.to_radians(),
                    "out {out} at t = {}: core {x}, rapier {y}",
                    a.time
                );
            }
        }
        assert!(
            (core.0 - rapier.0).abs() < 0.01 * core.0.abs().max(0.1),
            "out {out}: fitness core {}, rapier {}",
            core.0,
            rapier.0
        );
        if out == 1.0 {
            // Open, the five petals face the light: nearly five panels' worth
            // less the first 0.2 s, and the climb there.
            assert!(core.0 > 4.4, "{}", core.0);
        }
    }
}

/// Random robots of the flowers layout (a flower state added to the
/// paper's) with at least one flower: the first `count` of a seeded stream.
fn flowered(count: usize, seed: u64) -> Vec<BodyPlan> {
    let layout = parse_layout("flowers").unwrap();
    let variation = Variation::default();
    let mut rng = SeededRng::seed_from_u64(seed);
    let mut out = vec![];
    while out.len() < count {
        let genome = variation.random_genome(&layout, &mut rng);
        let plan = develop(&genome, Environment::Moving, &Caps::inventory()).unwrap();
        if plan.count(ModuleKind::Flower) > 0 {
            out.push(plan);
        }
    }
    out
}

#[test]
fn robots_with_flowers_are_stable_deterministic_and_alike_on_both_engines() {
    let scenario = Scenario {
        environment: Environment::Moving,
        ..Scenario::default()
    };
    let plans = flowered(40, 7);
    let (mut core_fitness, mut rapier_fitness) = (vec![], vec![]);
    let mut rapier_failures = 0;
    for plan in &plans {
        let core = ok_and_repeatable(plan, &scenario);
        let rapier = run(
            plan,
            &scenario,
            &PhysicsSettings::rapier(),
            RunOptions::default(),
        );
        if !rapier.evaluation.status.is_ok() {
            // rapier's multibody, the reference engine, can run away on
            // the deepest trees (docs/physics.md): counted, not compared.
            rapier_failures += 1;
            eprintln!(
                "rapier {:?} on {} hinges; the core scores {:.4}",
                rapier.evaluation.status,
                plan.joints.len(),
                core.evaluation.fitness
            );
            continue;
        }
        core_fitness.push(core.evaluation.fitness);
        rapier_fitness.push(rapier.evaluation.fitness);
    }
    let rho = crate::stats::spearman(&core_fitness, &rapier_fitness);
    eprintln!(
        "{} robots with flowers: Spearman ρ core/rapier {rho:.4}",
        plans.len()
    );
    assert!(rho > 0.98, "ρ = {rho}");
    assert!(rapier_failures <= 1, "rapier failed on {rapier_failures}");
}

#[test]
fn two_flowers_and_servos_run_on_the_wide_core_as_on_rapier() {
    // The first robots of a seeded stream with both flowers and more
    // hinges than the narrow core's 8.
    let layout = parse_layout("base,cube,servo,servo,servo,servo,flower,flower").unwrap();
    let variation = Variation::default();
    let mut rng = SeededRng::seed_from_u64(11);
    let mut wide = vec![];
    for _ in 0..20_000 {
        let genome = variation.random_genome(&layout, &mut rng);
        let plan = develop(&genome, Environment::Stationary, &Caps::inventory()).unwrap();
        if plan.count(ModuleKind::Flower) == 2 && plan.servo_count() >= 2 {
            wide.push(plan);
            if wide.len() == 5 {
                break;
            }
        }
    }
    assert_eq!(wide.len(), 5, "too few robots with two flowers");
    let scenario = Scenario::default();
    let mut differences = vec![];
    for plan in &wide {
        assert!(plan.joints.len() > pulvinus_worker::articulated::MAX_JOINTS);
        let core = ok_and_repeatable(plan, &scenario);
        let rapier = run(
            plan,
            &scenario,
            &PhysicsSettings::rapier(),
            RunOptions::default(),
        );
        assert!(
            rapier.evaluation.status.is_ok(),
            "{:?}",
            rapier.evaluation.status
        );
        eprintln!(
            "{} servos, 2 flowers, {} hinges: fitness core {:.4}, rapier {:.4}",
            plan.servo_count(),
            plan.joints.len(),
            core.evaluation.fitness,
            rapier.evaluation.fitness
        );
        differences.push(
            (core.evaluation.fitness - rapier.evaluation.fitness).abs()
                / rapier.evaluation.fitness.abs().max(0.2),
        );
    }
    differences.sort_by(f64::total_cmp);
    assert!(
        differences[2] < 0.02,
        "median difference {}",
        differences[2]
    );
}

/// The core's petals against MuJoCo at 0.1 ms running the exported MJCF
/// (its petal actuators are the scaled servo model) on the core's own
/// targets: the flower on the base opening to 45° and to 90°, and random
/// robots with flowers that touch nothing but their base, 3 s each.
#[test]
fn the_petals_follow_mujoco() {
    let settings = PhysicsSettings::default();
    let scenario = Scenario {
        environment: Environment::Moving,
        episode_seconds: 3.0,
        ..Scenario::default()
    };
    let mut robots = vec![flower_on_base(0.0), flower_on_base(1.0)];
    robots.extend(flowered(60, 3).into_iter().filter(|plan| {
        pulvinus_worker::articulated::episode(plan, &scenario, &settings)
            .is_ok_and(|o| o.evaluation.status.is_ok() && o.contact_steps == 0)
    }));
    robots.truncate(10);
    let cores: Vec<_> = robots
        .iter()
        .map(|plan| pulvinus_worker::articulated::episode(plan, &scenario, &settings).unwrap())
        .collect();
    let jobs = robots
        .iter()
        .zip(&cores)
        .map(|(plan, core)| {
            crate::mujoco::job(plan, &settings, scenario.control_period, &core.trace)
        })
        .collect();
    let (version, runs) = crate::mujoco::run(jobs);
    let (mut petals, mut servos) = (vec![], vec![]);
    for ((plan, core), reference) in robots.iter().zip(&cores).zip(&runs) {
        let ours: Vec<Vec<f64>> = core.trace.steps.iter().map(|s| s.angles.clone()).collect();
        for (joint, rms) in plan
            .joints
            .iter()
            .zip(crate::mujoco::servo_rms(&ours, &reference.angles))
        {
            if joint.is_servo() {
                servos.push(rms.to_degrees());
            } else {
                petals.push(rms.to_degrees());
            }
        }
    }
    let worst = |x: &[f64]| x.iter().copied().fold(0.0, f64::max);
    let median = |x: &mut Vec<f64>| {
        x.sort_by(f64::total_cmp);
        x[x.len() / 2]
    };
    eprintln!(
        "MuJoCo {version}, {} robots: petal RMS median {:.3}° max {:.3}° ({} petals); servo RMS median {:.3}° max {:.3}° ({} servos)",
        robots.len(),
        median(&mut petals),
        worst(&petals),
        petals.len(),
        median(&mut servos),
        worst(&servos),
        servos.len()
    );
    assert!(robots.len() >= 6, "{} robots", robots.len());
    assert!(median(&mut petals) < 0.15 && worst(&petals) < 0.5);
}
