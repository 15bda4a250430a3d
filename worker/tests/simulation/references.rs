//! The simulator against references that share nothing with rapier: the
//! Lagrangian model of `support/lagrangian.rs` (fixed-base chains, no
//! contacts), and MuJoCo at 0.1 ms running the robot exported as MJCF
//! with the same servo model (`tools/mujoco_reference.py`; needs `python3`
//! with `mujoco`, which the test script installs).

use crate::lagrangian;
use crate::mujoco;
use crate::robots;
use crate::stats;

use robots::saturated_arm;

use pulvinus_common::catalogue::Caps;
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{BodyPlan, Environment, SeededRng, Variation, develop};
use pulvinus_worker::{Outcome, PhysicsSettings, RunOptions, run};
use rand::SeedableRng;

fn servo_model(plan: &BodyPlan, settings: &PhysicsSettings) -> lagrangian::Servo {
    lagrangian::Servo::of(plan, settings)
}

fn traced(plan: &BodyPlan, scenario: &Scenario, settings: &PhysicsSettings) -> Outcome {
    run(plan, scenario, settings, RunOptions::traced())
}

fn angles(outcome: &Outcome) -> Vec<Vec<f64>> {
    outcome
        .trace
        .as_ref()
        .unwrap()
        .steps
        .iter()
        .map(|s| s.angles.clone())
        .collect()
}

/// The core's episode of `plan`, which must end `ok`.
fn ok_on_core(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> pulvinus_worker::articulated::CoreOutcome {
    let core = pulvinus_worker::articulated::episode(plan, scenario, settings).unwrap();
    assert!(
        core.evaluation.status.is_ok(),
        "{:?}",
        core.evaluation.status
    );
    core
}

/// MuJoCo's runs of robots the core ran, driven by the core's targets.
fn on_mujoco(
    robots: &[(
        BodyPlan,
        Scenario,
        pulvinus_worker::articulated::CoreOutcome,
    )],
    settings: &PhysicsSettings,
) -> Vec<mujoco::MujocoRun> {
    let jobs = robots
        .iter()
        .map(|(plan, scenario, core)| {
            mujoco::job(plan, settings, scenario.control_period, &core.trace)
        })
        .collect();
    mujoco::run(jobs).1
}

/// The saturated arm against the Lagrangian reference under `settings`:
/// the worst servo difference through the first 0.6 s, and at rest (the
/// end of a 2 s episode), degrees.
fn saturated_arm_errors(settings: &PhysicsSettings) -> (f64, f64) {
    let plan = saturated_arm();
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let ours = traced(&plan, &scenario, settings);
    assert!(
        ours.evaluation.status.is_ok(),
        "{:?}",
        ours.evaluation.status
    );
    assert_eq!(ours.contact_steps, 0, "the arm must touch nothing");
    let reference = lagrangian::simulate(&plan, &scenario, servo_model(&plan, settings), 1e-4);
    assert!(reference.within_limits(0.01));
    // The second servo's swing drives the first past its torque cap for
    // tens of milliseconds.
    assert!(
        reference.saturated_steps[0] > 300,
        "{:?}",
        reference.saturated_steps
    );
    let worst = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs().to_degrees())
            .fold(0.0, f64::max)
    };
    let ours = angles(&ours);
    let early_steps = (0.6 / scenario.control_period).round() as usize + 1;
    let early = ours
        .iter()
        .zip(&reference.angles)
        .take(early_steps)
        .map(|(a, b)| worst(a, b))
        .fold(0.0, f64::max);
    let at_rest = worst(ours.last().unwrap(), reference.angles.last().unwrap());
    (early, at_rest)
}

/// rapier, its hidden joint damping gone and its motor aimed at the
/// setpoint, converges on the saturated arm to the Lagrangian reference:
/// at 1 ms steps it is within 2° through the first 0.6 s and 0.5° at rest.
/// (At the default 5 ms the first-order step errs by several degrees
/// while the servo is saturated; the accuracy bench prints every setting.)
#[test]
fn saturated_arm_follows_the_lagrangian_reference_at_1_ms() {
    let fine = PhysicsSettings::from_spec("dt=1,it=1").unwrap();
    let (early, at_rest) = saturated_arm_errors(&fine);
    let (default_early, default_at_rest) = saturated_arm_errors(&PhysicsSettings::rapier());
    eprintln!(
        "saturated arm, worst servo difference from the Lagrangian reference: 1 ms {early:.2}° in the first 0.6 s, {at_rest:.3}° at rest; default {default_early:.2}°, {default_at_rest:.3}°"
    );
    assert!(early <= 2.0, "{early:.3}° apart in the first 0.6 s");
    assert!(at_rest <= 0.5, "{at_rest:.3}° apart at rest");
    assert!(
        default_at_rest <= 0.5,
        "default: {default_at_rest:.3}° apart at rest"
    );
}

/// The reference itself: halving its step changes the saturated arm's
/// motion by far less than the bounds it is used for.
#[test]
fn lagrangian_reference_is_converged() {
    let plan = saturated_arm();
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 1.0,
        ..Scenario::default()
    };
    let servo = servo_model(&plan, &PhysicsSettings::rapier());
    let coarse = lagrangian::simulate(&plan, &scenario, servo, 2e-4);
    let fine = lagrangian::simulate(&plan, &scenario, servo, 1e-4);
    let worst = coarse
        .angles
        .iter()
        .flatten()
        .zip(fine.angles.iter().flatten())
        .map(|(a, b)| (a - b).abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "0.2 ms and 0.1 ms differ by {worst}°");
}

/// The two references agree with each other on the saturated arm: MuJoCo
/// at 0.1 ms running the exported MJCF, and the Lagrangian model.
#[test]
fn mujoco_and_the_lagrangian_model_agree_on_the_saturated_arm() {
    let plan = saturated_arm();
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let settings = PhysicsSettings::rapier();
    let ours = traced(&plan, &scenario, &settings);
    let job = mujoco::job(
        &plan,
        &settings,
        scenario.control_period,
        ours.trace.as_ref().unwrap(),
    );
    let (_, runs) = mujoco::run(vec![job]);
    assert_eq!(runs[0].contact_steps, 0);
    let lagrangian = lagrangian::simulate(&plan, &scenario, servo_model(&plan, &settings), 1e-4);
    let worst = runs[0]
        .angles
        .iter()
        .flatten()
        .zip(lagrangian.angles.iter().flatten())
        .map(|(a, b)| (a - b).abs().to_degrees())
        .fold(0.0, f64::max);
    eprintln!("saturated arm: MuJoCo and the Lagrangian model at most {worst:.3}° apart");
    assert!(
        worst < 0.2,
        "MuJoCo and the Lagrangian model {worst:.3}° apart"
    );
}

/// Random robots with 1–3 servos that touch nothing but their base: the
/// simulator's servo angles against MuJoCo's (RMS over the episode), and
/// MuJoCo against the Lagrangian model.
#[test]
fn contact_free_robots_follow_mujoco() {
    let settings = PhysicsSettings::rapier();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(5);
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let mut robots = Vec::new();
    while robots.len() < 6 {
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, scenario.environment, &Caps::inventory()).unwrap();
        if !(1..=3).contains(&plan.joints.len()) {
            continue;
        }
        let ours = traced(&plan, &scenario, &settings);
        if ours.evaluation.status.is_ok() && ours.contact_steps == 0 {
            robots.push((plan, ours));
        }
    }
    let jobs = robots
        .iter()
        .map(|(plan, ours)| {
            mujoco::job(
                plan,
                &settings,
                scenario.control_period,
                ours.trace.as_ref().unwrap(),
            )
        })
        .collect();
    let (_, runs) = mujoco::run(jobs);
    let mut worst_rms = 0.0f64;
    let (mut compared, mut both) = (0, 0);
    for ((plan, ours), reference) in robots.iter().zip(&runs) {
        if reference.contact_steps > 0 {
            continue;
        }
        compared += 1;
        let rms = mujoco::servo_rms(&angles(ours), &reference.angles);
        assert!(rms.iter().all(|x| x.is_finite()));
        worst_rms = rms.iter().copied().fold(worst_rms, f64::max);
        let lagrangian = lagrangian::simulate(plan, &scenario, servo_model(plan, &settings), 1e-4);
        if lagrangian.within_limits(0.01) {
            both += 1;
            let apart = mujoco::servo_rms(&lagrangian.angles, &reference.angles);
            let apart = apart.iter().copied().fold(0.0, f64::max).to_degrees();
            assert!(
                apart < 0.05,
                "MuJoCo and the Lagrangian model {apart:.3}° RMS apart"
            );
        }
    }
    assert!(
        compared >= 4 && both >= 2,
        "{compared} robots compared, {both} with both references"
    );
    eprintln!(
        "contact-free robots: worst servo RMS against MuJoCo {:.3}°",
        worst_rms.to_degrees()
    );
    assert!(
        worst_rms.to_degrees() <= 0.5,
        "a servo {:.3}° RMS from MuJoCo",
        worst_rms.to_degrees()
    );
}

/// The articulated core's whole episode (motion scored like any measured
/// motion) on random robots of 1–8 servos that touch nothing: its servo
/// angles against MuJoCo's, RMS per servo, p95 ≤ 0.5°.
#[test]
fn the_articulated_core_follows_mujoco_on_contact_free_robots() {
    let settings = PhysicsSettings::rapier();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(31);
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let mut robots = Vec::new();
    while robots.len() < 10 {
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, scenario.environment, &Caps::inventory()).unwrap();
        if plan.joints.is_empty() {
            continue;
        }
        let rapier = traced(&plan, &scenario, &settings);
        if rapier.evaluation.status.is_ok() && rapier.contact_steps == 0 {
            robots.push((plan, rapier));
        }
    }
    let jobs = robots
        .iter()
        .map(|(plan, rapier)| {
            mujoco::job(
                plan,
                &settings,
                scenario.control_period,
                rapier.trace.as_ref().unwrap(),
            )
        })
        .collect();
    let (_, runs) = mujoco::run(jobs);
    let mut rms = Vec::new();
    for ((plan, rapier), reference) in robots.iter().zip(&runs) {
        if reference.contact_steps > 0 {
            continue;
        }
        let (evaluation, trace) =
            pulvinus_worker::articulated::contact_free_episode(plan, &scenario, &settings).unwrap();
        assert!(evaluation.status.is_ok(), "{:?}", evaluation.status);
        let ours: Vec<Vec<f64>> = trace.steps.iter().map(|s| s.angles.clone()).collect();
        rms.extend(mujoco::servo_rms(&ours, &reference.angles));
        // The same motion earns the same light as rapier's, scored apart.
        let light = rapier.evaluation.light;
        assert!(
            (evaluation.light - light).abs() <= 0.02 * light.max(0.05),
            "light {} against rapier's {light}",
            evaluation.light
        );
    }
    rms.sort_by(f64::total_cmp);
    let p95 = rms[((rms.len() - 1) as f64 * 0.95).round() as usize].to_degrees();
    eprintln!(
        "articulated core on {} servos against MuJoCo: RMS p95 {p95:.3}°, max {:.3}°",
        rms.len(),
        rms.last().unwrap().to_degrees()
    );
    assert!(rms.len() >= 10);
    assert!(p95 <= 0.5, "servo RMS p95 {p95:.3}° from MuJoCo");
}

/// The articulated core with contacts (rapier finding them, the core
/// resolving them in joint space) on random robots that come into contact
/// (within rapier's prediction distance) with the floor, an obstacle or
/// themselves: over the servos of robots that are
/// not chaotic (rapier's two fine settings agree within 0.1° RMS), the RMS
/// against MuJoCo has median < 2° and p95 < 5°; and no robot goes unstable.
#[test]
fn the_articulated_core_with_contacts_follows_mujoco() {
    let settings = PhysicsSettings::rapier();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(41);
    let environments = [
        Environment::Stationary,
        Environment::Constrained,
        Environment::Blocked,
        Environment::Moving,
    ];
    let mut robots = Vec::new();
    let mut i = 0;
    while robots.len() < 20 {
        let environment = environments[i % 4];
        i += 1;
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, environment, &Caps::inventory()).unwrap();
        if plan.joints.is_empty() {
            continue;
        }
        let scenario = Scenario {
            environment,
            episode_seconds: 3.0,
            ..Scenario::default()
        };
        let core = ok_on_core(&plan, &scenario, &settings);
        if core.contact_steps > 0 {
            robots.push((plan, scenario, core));
        }
    }
    let runs = on_mujoco(&robots, &settings);
    let fine = |solver_iterations| PhysicsSettings {
        solver_iterations,
        ..PhysicsSettings::reference()
    };
    let mut rms = Vec::new();
    let mut chaotic = 0;
    for ((plan, scenario, core), reference) in robots.iter().zip(&runs) {
        let a = traced(plan, scenario, &fine(4));
        let b = traced(plan, scenario, &fine(16));
        let spread = mujoco::servo_rms(&angles(&a), &angles(&b));
        if spread.iter().any(|x| x.to_degrees() > 0.1) {
            chaotic += 1;
            continue;
        }
        let ours: Vec<Vec<f64>> = core.trace.steps.iter().map(|s| s.angles.clone()).collect();
        rms.extend(mujoco::servo_rms(&ours, &reference.angles));
    }
    assert!(rms.iter().all(|x| x.is_finite()));
    rms.sort_by(f64::total_cmp);
    let at = |p: f64| rms[((rms.len() - 1) as f64 * p).round() as usize].to_degrees();
    eprintln!(
        "articulated core with contacts on {} robots ({chaotic} chaotic left out), {} servos: RMS against MuJoCo median {:.3}°, p95 {:.3}°",
        robots.len(),
        rms.len(),
        at(0.5),
        at(0.95)
    );
    assert!(rms.len() >= 20);
    assert!(at(0.5) < 2.0 && at(0.95) < 5.0);
}

/// The speed bench's evolved robot, which leans on the floor with its
/// panels: MuJoCo (0.1 ms) against rapier (5 ms and 1 ms) and the core,
/// by servo RMS and by the light and energy of the motion (each engine's
/// angles scored by the same code).
#[test]
fn the_evolved_robot_against_mujoco() {
    let genome = pulvinus_common::Genome::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/data/evolved-robot.json"),
    )
    .unwrap();
    let scenario = Scenario::default();
    let plan = develop(&genome, scenario.environment, &Caps::inventory()).unwrap();
    let settings = PhysicsSettings::rapier();
    let core = pulvinus_worker::articulated::episode(&plan, &scenario, &settings).unwrap();
    let (_, runs) = mujoco::run(vec![mujoco::job(
        &plan,
        &settings,
        scenario.control_period,
        &core.trace,
    )]);
    let reference = &runs[0];
    let score = |angles: &[Vec<f64>]| {
        let steps: Vec<(Vec<f64>, Vec<f64>)> = core
            .trace
            .steps
            .iter()
            .zip(angles)
            .map(|(s, a)| (s.targets.clone(), a.clone()))
            .collect();
        pulvinus_common::light::score_motion(&plan, &scenario, &steps).0
    };
    let truth = score(&reference.angles);
    let report = |name: &str, angles: &[Vec<f64>]| {
        let rms = mujoco::servo_rms(angles, &reference.angles);
        let worst = rms.iter().fold(0.0f64, |a, &b| a.max(b)).to_degrees();
        let e = score(angles);
        eprintln!(
            "{name:>12}: worst servo RMS {worst:6.2}°, light {:.4} (MuJoCo {:.4}), energy {:.3} (MuJoCo {:.3})",
            e.light, truth.light, e.energy, truth.energy
        );
        (worst, e)
    };
    let core_angles: Vec<Vec<f64>> = core.trace.steps.iter().map(|s| s.angles.clone()).collect();
    let (core_worst, core_e) = report("core", &core_angles);
    let (rapier_worst, rapier_e) =
        report("rapier 5 ms", &angles(&traced(&plan, &scenario, &settings)));
    let (fine_worst, fine_e) = report(
        "rapier 1 ms",
        &angles(&traced(&plan, &scenario, &PhysicsSettings::reference())),
    );
    assert!(reference.contact_steps > 0, "it leans on the floor");
    // rapier, whose soft contacts are its own, follows MuJoCo's motion less
    // closely where the robot's parts press on each other (5.5° at 1 ms,
    // 7.8° at 5 ms on 2026-12-25), and its light within 2 %.
    assert!(
        fine_worst < 7.0 && rapier_worst < 10.0,
        "{fine_worst}° {rapier_worst}°"
    );
    for e in [&rapier_e, &fine_e] {
        assert!((e.light - truth.light).abs() < 0.02 * truth.light);
    }
    // So does the core, whose soft contacts are MuJoCo's (with rigid ones
    // its servos stuck on the floor where MuJoCo's slide: 65° off), and its
    // energy with them: rapier's pressed contacts jitter at 5 ms.
    assert!(core_worst < 2.0, "{core_worst}°");
    assert!((core_e.light - truth.light).abs() < 0.01 * truth.light);
    assert!((core_e.energy - truth.energy).abs() < 0.05 * truth.energy);
}

/// The fitness ranks of random robots on the default engine follow
/// MuJoCo's: robots with servos and panels at the paper's caps, in random
/// environments, over 5 s episodes, each robot's MuJoCo motion scored by
/// the same code. Spearman's ρ ≥ 0.998 (the speed issue's threshold; the
/// accuracy bench gives it on 300 robots), and ours equals SciPy's.
#[test]
fn fitness_ranks_follow_mujoco() {
    let settings = PhysicsSettings::default();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(43);
    let mut robots = Vec::new();
    let mut i = 0;
    while robots.len() < 60 {
        let environment = Environment::ALL[i % 4];
        i += 1;
        let mut g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let other = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        g = v.offspring(&g, &other, &mut rng);
        let plan = develop(&g, environment, &Caps::inventory()).unwrap();
        if plan.joints.is_empty() || plan.panels.is_empty() {
            continue;
        }
        let scenario = Scenario {
            environment,
            ..Scenario::default()
        };
        let core = ok_on_core(&plan, &scenario, &settings);
        robots.push((plan, scenario, core));
    }
    let runs = on_mujoco(&robots, &settings);
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for ((plan, scenario, core), reference) in robots.iter().zip(&runs) {
        let steps: Vec<(Vec<f64>, Vec<f64>)> = core
            .trace
            .steps
            .iter()
            .zip(&reference.angles)
            .map(|(s, a)| (s.targets.clone(), a.clone()))
            .collect();
        ours.push(core.evaluation.fitness);
        theirs.push(
            pulvinus_common::light::score_motion(plan, scenario, &steps)
                .0
                .fitness,
        );
    }
    let rho = stats::spearman(&ours, &theirs);
    let scipy = stats::scipy_spearman(&ours, &theirs)
        .unwrap_or_else(|e| panic!("SciPy (deploy/ci/install-test-deps.sh installs it): {e}"));
    let touching = robots.iter().filter(|r| r.2.contact_steps > 0).count();
    eprintln!(
        "fitness ranks of {} robots ({touching} in contact) against MuJoCo: ρ {rho:.5} (SciPy {scipy:.5})",
        robots.len()
    );
    assert!((rho - scipy).abs() < 1e-12, "ours {rho} vs SciPy {scipy}");
    assert!(touching >= 20, "{touching} robots in contact");
    assert!(rho >= 0.998, "ρ {rho}");
}
