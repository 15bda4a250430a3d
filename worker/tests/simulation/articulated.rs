//! The articulated core (`pulvinus_worker::articulated`) against the
//! Lagrangian model of `support/lagrangian.rs`, which shares no code with
//! it: the same accelerations at random states, and the same motion of the
//! torque-saturated arm and of random contact-free robots.

use crate::lagrangian;
use crate::robots;

use nalgebra::DVector;
use pulvinus_common::catalogue::Caps;
use pulvinus_common::controller::Controller;
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{BodyPlan, Environment, SeededRng, Variation, develop};
use pulvinus_worker::PhysicsSettings;
use pulvinus_worker::articulated::{Articulated, ServoModel, State, Tree, Vec8};
use rand::{RngExt, SeedableRng};

fn servo(plan: &BodyPlan, j: usize) -> ServoModel {
    ServoModel::of(plan, j, &PhysicsSettings::default())
}

fn servo_model(plan: &BodyPlan) -> lagrangian::Servo {
    lagrangian::Servo::of(plan, &PhysicsSettings::default())
}

fn random_robots(seed: u64, servos: std::ops::RangeInclusive<usize>) -> Vec<BodyPlan> {
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < 12 {
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, Environment::Stationary, &Caps::inventory()).unwrap();
        if servos.contains(&plan.joints.len()) {
            out.push(plan);
        }
    }
    out
}

/// The core's joint accelerations equal the Lagrangian model's at random
/// angles, velocities and torques, on robots of 1–8 servos.
#[test]
fn accelerations_match_the_lagrangian_model() {
    let mut rng = SeededRng::seed_from_u64(9);
    let mut worst = 0.0f64;
    let robots = random_robots(4, 1..=8);
    // Big and branching trees are among them.
    assert!(robots.iter().any(|p| p.joints.len() >= 5));
    assert!(robots.iter().any(|p| {
        p.segments
            .iter()
            .any(|s| p.segments.iter().filter(|c| c.parent == Some(s.id)).count() >= 2)
    }));
    for plan in robots {
        let n = plan.joints.len();
        let tree = Tree::new(&plan, |j| servo(&plan, j)).unwrap();
        let model = lagrangian::Model::new(&plan);
        for _ in 0..5 {
            let mut state = State {
                angle: Vec8::zeros(),
                velocity: Vec8::zeros(),
            };
            let mut torque = Vec8::zeros();
            for j in 0..n {
                state.angle[j] = rng.random_range(-1.5..1.5);
                state.velocity[j] = rng.random_range(-5.0..5.0);
                torque[j] = rng.random_range(-1.5..1.5);
            }
            let ours = tree.acceleration(&state, &torque);
            let q = DVector::from_iterator(n, state.angle.iter().take(n).copied());
            let qd = DVector::from_iterator(n, state.velocity.iter().take(n).copied());
            let tau = DVector::from_iterator(n, torque.iter().take(n).copied());
            let theirs = model.acceleration(&q, &qd, &tau);
            let scale = theirs.amax().max(1.0);
            for j in 0..n {
                let apart = (ours[j] - theirs[j]).abs() / scale;
                assert!(apart.is_finite(), "a non-finite acceleration");
                worst = worst.max(apart);
            }
        }
    }
    assert!(worst < 1e-6, "accelerations differ by {worst} relative");
}

/// Runs the plan's controllers through `scenario` on the core: the setpoint
/// slewed per physics step of `outer` seconds, `inner` servo substeps in each.
/// The core's servo substeps per physics step at the default settings.
fn default_substeps() -> usize {
    PhysicsSettings::default().core_substeps()
}

fn run_core(plan: &BodyPlan, scenario: &Scenario, outer: f64, inner: usize) -> Vec<Vec<f64>> {
    let n = plan.joints.len();
    let tree = Tree::<8>::new(plan, |j| servo(plan, j)).unwrap();
    let mut core = Articulated::new(tree);
    let mut controllers: Vec<Controller> = plan
        .joints
        .iter()
        .map(|j| Controller::new(&j.controller, scenario.control_period))
        .collect();
    let substeps = (scenario.control_period / outer).round() as usize;
    let max_step = plan.joints[0].max_speed * outer;
    let mut setpoint = vec![0.0; n];
    let mut angles = Vec::new();
    for _ in 0..scenario.steps() {
        angles.push(core.state.angle.iter().take(n).copied().collect());
        let targets: Vec<f64> = controllers
            .iter_mut()
            .map(|c| Controller::target_angle(c.step()))
            .collect();
        for _ in 0..substeps {
            let slew: Vec<f64> = (0..n)
                .map(|j| (targets[j] - setpoint[j]).clamp(-max_step, max_step) / outer)
                .collect();
            core.step(outer / inner as f64, inner, &setpoint, &slew, &mut [], 0.0);
            for j in 0..n {
                setpoint[j] += slew[j] * outer;
            }
        }
    }
    angles
}

fn worst_deg(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let apart = (x - y).abs().to_degrees();
            assert!(apart.is_finite(), "a non-finite angle");
            apart
        })
        .fold(0.0, f64::max)
}

/// The saturated arm on the core at its default 5 ms steps and servo
/// substeps: within 2° of the Lagrangian model through the first 0.6 s and
/// 0.5° at rest (a first-order 5 ms step of everything errs by 7°).
#[test]
fn the_core_follows_the_saturated_arm() {
    let plan = robots::saturated_arm();
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let reference = lagrangian::simulate(&plan, &scenario, servo_model(&plan), 1e-4);
    let ours = run_core(&plan, &scenario, 0.005, default_substeps());
    let early = ours
        .iter()
        .zip(&reference.angles)
        .take(13)
        .map(|(a, b)| worst_deg(a, b))
        .fold(0.0, f64::max);
    let at_rest = worst_deg(ours.last().unwrap(), reference.angles.last().unwrap());
    eprintln!("core on the saturated arm: {early:.3}° in the first 0.6 s, {at_rest:.4}° at rest");
    assert!(early <= 2.0, "{early:.3}° in the first 0.6 s");
    assert!(at_rest <= 0.5, "{at_rest:.3}° at rest");
}

/// Random robots with 1–3 servos, contacts left out (the Lagrangian model
/// has none): the servo angles follow the Lagrangian model, RMS per servo ≤ 0.5°,
/// where the model applies (inside ±90°); and the limits hold.
#[test]
fn the_core_follows_random_chains() {
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 3.0,
        ..Scenario::default()
    };
    let mut compared = 0;
    let mut worst = 0.0f64;
    for plan in random_robots(17, 1..=3) {
        let ours = run_core(&plan, &scenario, 0.005, default_substeps());
        for step in &ours {
            assert!(
                step.iter()
                    .all(|a| a.abs() <= std::f64::consts::FRAC_PI_2 + 1e-9)
            );
        }
        let reference = lagrangian::simulate(&plan, &scenario, servo_model(&plan), 1e-4);
        if !reference.within_limits(0.01) {
            continue;
        }
        compared += 1;
        for j in 0..plan.joints.len() {
            let sq: f64 = ours
                .iter()
                .zip(&reference.angles)
                .map(|(a, b)| (a[j] - b[j]).powi(2))
                .sum();
            worst = worst.max((sq / ours.len() as f64).sqrt().to_degrees());
        }
    }
    eprintln!("core on {compared} random chains: worst servo RMS {worst:.3}°");
    assert!(
        compared >= 4,
        "only {compared} robots stayed inside the limits"
    );
    assert!(
        worst <= 0.5,
        "a servo {worst:.3}° RMS from the Lagrangian model"
    );
}

/// `engine=core` reaches the core through the simulator's entry point (the
/// one workers call), with its outcome unchanged, and travels the wire.
#[test]
fn engine_core_is_the_core_behind_the_simulator() {
    let settings = PhysicsSettings::from_spec("engine=core").unwrap();
    let wire = pulvinus_common::proto::v1::PhysicsSettings::from(&settings);
    assert_eq!(PhysicsSettings::try_from(&wire).unwrap(), settings);
    let scenario = Scenario::default();
    let mut compared = 0;
    let with_panels: Vec<BodyPlan> = (0..40)
        .flat_map(|seed| random_robots(seed, 1..=8))
        .filter(|p| !p.panels.is_empty())
        .take(5)
        .collect();
    for plan in with_panels {
        let direct = pulvinus_worker::articulated::episode(&plan, &scenario, &settings).unwrap();
        let through = pulvinus_worker::sim::run(
            &plan,
            &scenario,
            &settings,
            pulvinus_worker::RunOptions::traced(),
        );
        assert_eq!(through.evaluation, direct.evaluation);
        assert_eq!(through.trace.as_ref(), Some(&direct.trace));
        assert_eq!(through.contact_steps, direct.contact_steps);
        if direct.evaluation.status.is_ok() && direct.evaluation.light > 0.0 {
            compared += 1;
        }
    }
    assert!(compared >= 3, "only {compared} robots harvested light");
}

/// A random robot with 1–8 servos in `environment` and its episode on
/// the core, or None if it has no servos or its episode was not `ok`.
fn random_episode(
    v: &Variation,
    rng: &mut SeededRng,
    environment: Environment,
    settings: &PhysicsSettings,
) -> Option<(BodyPlan, pulvinus_worker::articulated::CoreOutcome)> {
    let g = v.random_genome(&DEFAULT_LAYOUT, rng);
    let plan = develop(&g, environment, &Caps::inventory()).unwrap();
    if plan.joints.is_empty() || plan.joints.len() > 8 {
        return None;
    }
    let scenario = Scenario {
        environment,
        ..Scenario::default()
    };
    let outcome = pulvinus_worker::articulated::episode(&plan, &scenario, settings).unwrap();
    outcome.evaluation.status.is_ok().then_some((plan, outcome))
}

/// The core's own collision detector finds the contact points rapier's
/// pipeline finds (the simulator's filtered colliders on kinematic bodies),
/// at the poses random robots take in their episodes, in every environment:
/// every point either reports that penetrates the other reports too, at the
/// same place, with the same normal and depth.
#[test]
fn the_core_finds_the_contacts_rapier_finds() {
    use pulvinus_worker::articulated::contact_points;
    use pulvinus_worker::collide::ContactPoint;
    let settings = PhysicsSettings::default();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(7);
    let (mut poses, mut compared, mut self_contacts, mut obstacle_contacts) = (0, 0, 0, 0);
    // Each side's points, the floor or obstacle first, as (joints, point, normal, gap).
    let canonical = |p: &ContactPoint| {
        if p.joints[0].is_some() && p.joints[1].is_none()
            || (p.joints[0] > p.joints[1] && p.joints[1].is_some())
        {
            ([p.joints[1], p.joints[0]], p.point, -p.normal, p.gap)
        } else {
            (p.joints, p.point, p.normal, p.gap)
        }
    };
    let environments = Environment::ALL;
    while poses < 1000 {
        let environment = environments[poses % environments.len()];
        let Some((plan, outcome)) = random_episode(&v, &mut rng, environment, &settings) else {
            continue;
        };
        for step in outcome.trace.steps.iter().step_by(37) {
            poses += 1;
            let ours: Vec<_> = contact_points(&plan, &settings, &step.angles, false)
                .unwrap()
                .iter()
                .map(canonical)
                .collect();
            let theirs: Vec<_> = contact_points(&plan, &settings, &step.angles, true)
                .unwrap()
                .iter()
                .map(canonical)
                .collect();
            for (a, b, name) in [(&ours, &theirs, "ours"), (&theirs, &ours, "rapier's")] {
                // Penetrating by 20 µm or more (the contacts' stiffness
                // keeps pressed parts within a few tenths of a millimetre).
                for p in a.iter().filter(|p| p.3 < -2e-5) {
                    let found = b.iter().find(|q| {
                        q.0 == p.0
                            && (q.1 - p.1).norm() < 1e-4
                            && (q.2 - p.2).norm() < 1e-4
                            && (q.3 - p.3).abs() < 1e-5
                    });
                    assert!(
                        found.is_some(),
                        "{name} point {p:?} ({environment:?}) has no match among {b:?}"
                    );
                    compared += 1;
                    self_contacts += usize::from(p.0[0].is_some());
                    obstacle_contacts += usize::from(p.0[0].is_none() && p.2.z.abs() < 0.9);
                }
            }
        }
    }
    eprintln!(
        "{compared} penetrating points matched over {poses} poses ({self_contacts} between segments, {obstacle_contacts} on obstacle sides)"
    );
    assert!(compared > 300 && self_contacts > 20 && obstacle_contacts > 20);
}

/// The detector's margins carried over steps lose nothing: over whole
/// episodes of random robots in every environment (their angles at every
/// control step, and at nine points between, as the 5 ms physics steps
/// see them), the detector reports exactly the points it reports when it
/// looks at every pair at every step.
#[test]
fn margins_carried_over_steps_find_every_point() {
    use pulvinus_worker::collide::Detector;
    let settings = PhysicsSettings::default();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(8);
    let (mut robots, mut poses, mut points) = (0, 0, 0);
    let environments = Environment::ALL;
    while robots < 100 {
        let environment = environments[robots % environments.len()];
        let Some((plan, outcome)) = random_episode(&v, &mut rng, environment, &settings) else {
            continue;
        };
        robots += 1;
        let tree = Tree::new(&plan, |j| servo(&plan, j)).unwrap();
        let mut kept = Detector::new(&plan, 0.002);
        let mut every = Detector::without_margins(&plan, 0.002);
        let (mut found, mut fresh) = (Vec::new(), Vec::new());
        for pair in outcome.trace.steps.windows(2) {
            for k in 0..10 {
                let t = k as f64 / 10.0;
                let mut state = State {
                    angle: Vec8::zeros(),
                    velocity: Vec8::zeros(),
                };
                for j in 0..plan.joints.len() {
                    state.angle[j] = pair[0].angles[j] * (1.0 - t) + pair[1].angles[j] * t;
                }
                let kinematics = tree.kinematics(&state);
                kept.find(&kinematics.rotation, &kinematics.origin, &mut found);
                every.find(&kinematics.rotation, &kinematics.origin, &mut fresh);
                assert_eq!(
                    found, fresh,
                    "{environment:?}, robot {robots}, pose {poses}"
                );
                poses += 1;
                points += found.len();
            }
        }
    }
    eprintln!("{poses} poses of {robots} robots, {points} points, all alike");
    assert!(points > 10_000);
}

/// No runaways on the default engine: 1 000 random genomes (their
/// offspring, as a population mid-run has), in random environments, all
/// end their 5 s episode `ok` (a non-finite state or a joint above the
/// speed bound would be `unstable`).
#[test]
fn a_thousand_random_genomes_run_without_a_runaway() {
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(1000);
    let settings = PhysicsSettings::default();
    assert_eq!(settings.engine, pulvinus_worker::settings::Engine::Core);
    let (mut with_servos, mut bad) = (0, Vec::new());
    for _ in 0..1000 {
        let mut g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        for _ in 0..rng.random_range(0..6) {
            let other = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
            g = v.offspring(&g, &other, &mut rng);
        }
        let environment = Environment::ALL[rng.random_range(0..4)];
        let plan = develop(&g, environment, &Caps::inventory()).unwrap();
        with_servos += usize::from(!plan.joints.is_empty());
        let scenario = Scenario {
            environment,
            ..Scenario::default()
        };
        let outcome = pulvinus_worker::sim::run(
            &plan,
            &scenario,
            &settings,
            pulvinus_worker::RunOptions::default(),
        );
        if !outcome.evaluation.status.is_ok() {
            bad.push(format!("{environment:?}: {:?}", outcome.evaluation.status));
        }
    }
    assert!(with_servos > 400, "{with_servos} robots with servos");
    assert!(bad.is_empty(), "{} of 1000 not ok: {bad:?}", bad.len());
}

/// The simulator's two scorers agree: rapier's evaluation (light from
/// rapier's own ray casts on its bodies, movement from its bodies' panel
/// normals) and `light::score_motion` (the core's and the hardware's:
/// forward kinematics of the measured angles, rays against the analytic
/// boxes) on the same motion, for random robots with servos and panels in
/// every environment. Energy is the same sum of the same angles (to the
/// f32 rounding of rapier's), light and movement differ only by rapier's
/// f32 geometry.
#[test]
fn rapier_s_scoring_and_the_shared_scorer_agree() {
    use pulvinus_worker::{RunOptions, run};
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(31);
    let (mut compared, mut lit) = (0, 0);
    let (mut worst_light, mut worst_movement) = (0.0f64, 0.0f64);
    while compared < 24 {
        let environment = Environment::ALL[compared % Environment::ALL.len()];
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, environment, &Caps::inventory()).unwrap();
        if plan.joints.is_empty() || plan.panels.is_empty() {
            continue;
        }
        let scenario = Scenario {
            environment,
            energy_cost: 0.5,
            ..Scenario::default()
        };
        let outcome = run(
            &plan,
            &scenario,
            &PhysicsSettings::rapier(),
            RunOptions::traced(),
        );
        if !outcome.evaluation.status.is_ok() {
            continue;
        }
        let trace = outcome.trace.expect("asked for");
        let steps: Vec<(Vec<f64>, Vec<f64>)> = trace
            .steps
            .iter()
            .map(|s| (s.targets.clone(), s.angles.clone()))
            .collect();
        let (shared, _) = pulvinus_common::light::score_motion(&plan, &scenario, &steps);
        let e = &outcome.evaluation;
        assert!(
            (shared.energy - e.energy).abs() <= 1e-6 * e.energy.max(1.0),
            "energy {} vs {}",
            shared.energy,
            e.energy
        );
        worst_light = worst_light.max((shared.light - e.light).abs() / e.light.max(1e-3));
        // Relative, with room for the f32 rounding of rapier's normals over
        // the steps: 1e-3 of (movement + 0.1 rad), 1e-4 rad for a robot
        // that hardly moves.
        worst_movement = worst_movement
            .max((shared.angular_movement - e.angular_movement).abs() / (e.angular_movement + 0.1));
        assert!(
            (shared.fitness - e.fitness).abs() <= 0.01 * e.fitness.abs().max(0.1),
            "fitness {} vs {}",
            shared.fitness,
            e.fitness
        );
        lit += usize::from(e.light > 0.0);
        compared += 1;
    }
    eprintln!(
        "rapier's scorer against the shared one on {compared} robots: light within {worst_light:.2e}, movement within {worst_movement:.2e} (of it + 0.1 rad)"
    );
    assert!(lit >= compared / 2, "{lit} of {compared} robots lit");
    assert!(worst_light <= 0.01, "light {worst_light}");
    assert!(worst_movement <= 1e-3, "movement {worst_movement}");
}
