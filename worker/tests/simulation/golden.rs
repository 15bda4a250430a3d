//! Golden tests of the simulator with answers worked out by hand (or by
//! plain geometry, independent of rapier), plus determinism and failure
//! handling.

use crate::robots;

use robots::state;

use nalgebra::{Point3, Vector3};
use pulvinus_common::body::{PlacedModule, PlacedShape};
use pulvinus_common::catalogue::{Caps, ModuleKind};
use pulvinus_common::controller::{Network, NeuronKind};
use pulvinus_common::genome::State;
use pulvinus_common::geometry::Obb;
use pulvinus_common::scenario::{Scenario, Status};
use pulvinus_common::{BodyPlan, Environment, Genome, SeededRng, Variation, develop};
use pulvinus_worker::{PhysicsSettings, RunOptions, evaluate, run};
use rand::SeedableRng;

fn plan(states: Vec<State>, env: Environment) -> BodyPlan {
    develop(&Genome { states }, env, &Caps::inventory()).unwrap()
}

fn scenario(env: Environment) -> Scenario {
    Scenario {
        environment: env,
        ..Scenario::default()
    }
}

/// Mean over a panel's rays of max(0, cos) toward a point light, in f64.
fn mean_cos(origins: &[Point3<f64>], normal: &Vector3<f64>, light: &Point3<f64>) -> f64 {
    origins
        .iter()
        .map(|o| normal.dot(&(light - o).normalize()).max(0.0))
        .sum::<f64>()
        / origins.len() as f64
}

fn solar_on_site(site: u32, env: Environment) -> BodyPlan {
    plan(
        vec![
            state(ModuleKind::Base, &[(site, 1, 0)], None),
            state(ModuleKind::Solar, &[], None),
        ],
        env,
    )
}

#[test]
fn flat_panel_under_the_stationary_light() {
    let p = solar_on_site(1, Environment::Stationary);
    assert_eq!(p.panels.len(), 1);
    let panel = &p.panels[0];
    // Facing straight up, 1 m below the light: the centre ray's cosine is 1,
    // the corner rays' (0.0635, 0.0558) off-axis at 0.927 m: cos ≈ 0.9959.
    let light = Point3::new(0.0, 0.0, 1.0);
    let expected = (1.0 - 0.2 / 5.0) * mean_cos(&panel.ray_origins, &panel.normal, &light);
    let corner_cos = 0.9274 / (0.0635f64.powi(2) + 0.0558f64.powi(2) + 0.9274f64.powi(2)).sqrt();
    assert!((expected - 0.96 * (1.0 + 4.0 * corner_cos) / 5.0).abs() < 1e-4);
    let e = evaluate(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
    );
    assert_eq!(e.status, Status::Ok);
    assert!(
        (e.light - expected).abs() < 1e-5,
        "light {} expected {expected}",
        e.light
    );
    assert_eq!(e.fitness, e.light);
    assert_eq!((e.energy, e.angular_movement), (0.0, 0.0));
    assert_eq!(e.movement_trace.len(), 100);
}

#[test]
fn blocked_environment_shades_the_flat_panel() {
    let p = solar_on_site(1, Environment::Blocked);
    let e = evaluate(
        &p,
        &scenario(Environment::Blocked),
        &PhysicsSettings::rapier(),
    );
    assert_eq!(e.status, Status::Ok);
    assert_eq!(e.light, 0.0);
}

#[test]
fn tilted_panel_earns_the_cosine() {
    // A panel on a cube on the +45° site faces (1, 0, 1)/√2: seen from ~9 cm
    // off-axis the light at (0, 0, 1) is about 50° off the normal, cos ≈ 0.64.
    // (A solar module straight on a tilted site would dip below the floor.)
    let p = plan(
        vec![
            state(ModuleKind::Base, &[(2, 1, 0)], None),
            state(ModuleKind::Cube, &[(0, 2, 0)], None),
            state(ModuleKind::Solar, &[], None),
        ],
        Environment::Stationary,
    );
    let panel = &p.panels[0];
    let light = Point3::new(0.0, 0.0, 1.0);
    let per_step = mean_cos(&panel.ray_origins, &panel.normal, &light);
    assert!((0.6..0.75).contains(&per_step), "{per_step}");
    let e = evaluate(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
    );
    assert!(
        (e.light - 0.96 * per_step).abs() < 1e-5,
        "{} vs {}",
        e.light,
        0.96 * per_step
    );
}

#[test]
fn a_module_shading_a_panel_takes_exactly_its_rays() {
    // The flat panel, and a cube module fixed 0.3 m up over its +x edge: the
    // rays from the two +x corners pass x ≈ 0.048 there and are shaded; the
    // centre and −x rays pass beside it.
    let mut p = solar_on_site(1, Environment::Stationary);
    let open = evaluate(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
    );
    let id = p.modules.len();
    let cube = Obb::aligned([0.055, 0.0, 0.3], [0.025, 0.08, 0.01]);
    let mut module: PlacedModule = p.modules[1].clone();
    module.id = id;
    module.kind = ModuleKind::Cube;
    p.modules.push(module);
    p.shapes.push(PlacedShape {
        module: id,
        name: "cube".into(),
        segment: 0,
        obb: cube,
        mass: 0.3,
        is_panel: false,
    });
    let panel = &p.panels[0];
    let light = Point3::new(0.0, 0.0, 1.0);
    let shaded: Vec<usize> = (0..5)
        .filter(|&i| {
            let o = panel.ray_origins[i];
            let d = light - o;
            cube.ray_hit(&o, &d.normalize(), d.norm()).is_some()
        })
        .collect();
    assert_eq!(shaded, vec![1, 3], "the two +x corner rays");
    let lost: f64 = shaded
        .iter()
        .map(|&i| {
            panel
                .normal
                .dot(&(light - panel.ray_origins[i]).normalize())
        })
        .sum::<f64>();
    let outcome = run(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
        RunOptions::traced(),
    );
    let e = outcome.evaluation;
    assert!(
        (open.light - e.light - 0.96 * lost / 5.0).abs() < 1e-5,
        "lost {} expected {}",
        open.light - e.light,
        0.96 * lost / 5.0
    );
    let trace = outcome.trace.unwrap();
    let visible: Vec<u8> = trace.steps.iter().map(|s| s.visible_rays[0]).collect();
    assert!(visible.iter().all(|&v| v == 3), "{visible:?}");
}

fn sweeping_servo(amplitude: f64) -> BodyPlan {
    // A bare servo on the flat site, driven by out = A·sin(t) (f = 0.4 → ω = 1 rad/s).
    let net = Network::starting(NeuronKind::Sine {
        amplitude,
        frequency: 0.4,
        phase: 0.0,
    });
    plan(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)], None),
            state(ModuleKind::Servo, &[], Some(net)),
        ],
        Environment::Stationary,
    )
}

#[test]
fn a_sweeping_servo_pays_for_its_path() {
    // Target 0.5·π·0.5·sin t: over t = 0 … 4.95 s the path of the target is
    // 0.25π·(1 + 2 + (1 − |sin 4.95|)) rad; the servo tracks it with lag.
    let p = sweeping_servo(0.5);
    let amplitude = 0.25 * std::f64::consts::PI;
    let path = amplitude * (1.0 + 2.0 + (1.0 - libm::sin(4.95).abs()));
    let s = Scenario {
        energy_cost: 2.0,
        ..scenario(Environment::Stationary)
    };
    let outcome = run(&p, &s, &PhysicsSettings::rapier(), RunOptions::traced());
    let e = &outcome.evaluation;
    assert_eq!(e.status, Status::Ok);
    assert!(
        (e.energy - path).abs() / path < 0.03,
        "energy {} path {path}",
        e.energy
    );
    assert!((e.fitness - (e.light - 2.0 * e.energy / 5.0)).abs() < 1e-12);
    assert_eq!(e.light, 0.0);
    // The measured angle follows the target closely (one control step of lag).
    let trace = outcome.trace.unwrap();
    let rms = (trace
        .steps
        .windows(2)
        .map(|w| (w[1].angles[0] - w[0].targets[0]).powi(2))
        .sum::<f64>()
        / (trace.steps.len() - 1) as f64)
        .sqrt();
    assert!(
        rms.to_degrees() < 1.5,
        "tracking RMS {:.2}°",
        rms.to_degrees()
    );
}

/// The angular movement recomputed from the trace's panel normals, in f64
/// by another exact formula (the angle between unit vectors n, m is
/// 2·atan2(|n − m|, |n + m|)): Σ over steps per panel, mean over panels.
fn movement_from_normals(trace: &pulvinus_common::scenario::Trace) -> f64 {
    let panels = trace.steps[0].panel_normals.len();
    let mut total = 0.0;
    for w in trace.steps.windows(2) {
        for p in 0..panels {
            let n = Vector3::from(w[1].panel_normals[p]).normalize();
            let m = Vector3::from(w[0].panel_normals[p]).normalize();
            total += 2.0 * libm::atan2((n - m).norm(), (n + m).norm());
        }
    }
    total / panels as f64
}

/// A panel on a servo that creeps (turns of ~0.005° a control step, which
/// single precision rounds to 0) and random robots: the angular movement
/// agrees with the trace's normals to 1e-9 relative.
#[test]
fn angular_movement_is_exact_for_creeping_and_random_robots() {
    let creeping = Network::starting(NeuronKind::Sine {
        amplitude: 0.001,
        frequency: 0.4,
        phase: 0.0,
    });
    let creeper = plan(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)], None),
            state(ModuleKind::Servo, &[(0, 2, 0)], Some(creeping)),
            state(ModuleKind::Solar, &[], None),
        ],
        Environment::Stationary,
    );
    let mut robots = vec![creeper];
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(21);
    while robots.len() < 8 {
        let g = v.random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng);
        let p = develop(&g, Environment::Moving, &Caps::inventory()).unwrap();
        if !p.panels.is_empty() && !p.joints.is_empty() {
            robots.push(p);
        }
    }
    for (i, p) in robots.iter().enumerate() {
        let outcome = run(
            p,
            &scenario(p.environment),
            &PhysicsSettings::rapier(),
            RunOptions::traced(),
        );
        let e = &outcome.evaluation;
        assert_eq!(e.status, Status::Ok);
        let expected = movement_from_normals(outcome.trace.as_ref().unwrap());
        assert!(
            (e.angular_movement - expected).abs() <= 1e-9 * expected.abs().max(1e-300),
            "robot {i}: {} against {expected}",
            e.angular_movement
        );
        if i == 0 {
            // The creeper turns ~0.005° a step: it moves, and every step
            // counts (its target is sin(0) = 0 for the first control step).
            let per_step = expected / (e.movement_trace.len() - 1) as f64;
            assert!(per_step.to_degrees() > 1e-3 && per_step.to_degrees() < 0.02);
            let zero_steps = e
                .movement_trace
                .iter()
                .skip(2)
                .filter(|&&x| x == 0.0)
                .count();
            assert_eq!(zero_steps, 0, "{:?}", e.movement_trace);
        }
    }
}

#[test]
fn servo_never_passes_its_limits() {
    // A step neuron asking for full deflection: the target is ±90° and the servo
    // stops at its limit.
    let net = Network::starting(NeuronKind::Step {
        threshold: 0.0,
        weight: 1.0,
    });
    let p = plan(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)], None),
            state(ModuleKind::Servo, &[], Some(net)),
        ],
        Environment::Stationary,
    );
    let out = run(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
        RunOptions::traced(),
    );
    let trace = out.trace.unwrap();
    let last = trace.steps.last().unwrap().angles[0];
    assert!(
        last <= std::f64::consts::FRAC_PI_2 + 0.02 && last > 1.4,
        "{last}"
    );
}

#[test]
fn same_robot_same_bits() {
    let mut rng = SeededRng::seed_from_u64(99);
    let v = Variation::default();
    for _ in 0..5 {
        let g = v.random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng);
        let p = develop(&g, Environment::Moving, &Caps::inventory()).unwrap();
        let s = Scenario::default();
        let a = run(&p, &s, &PhysicsSettings::rapier(), RunOptions::traced());
        let p2 = p.clone();
        let b = std::thread::spawn(move || {
            run(
                &p2,
                &Scenario::default(),
                &PhysicsSettings::rapier(),
                RunOptions::traced(),
            )
        })
        .join()
        .unwrap();
        assert_eq!(
            a.evaluation.fitness.to_bits(),
            b.evaluation.fitness.to_bits()
        );
        assert_eq!(a.evaluation.energy.to_bits(), b.evaluation.energy.to_bits());
        let bits = |t: &[f64]| t.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&a.evaluation.movement_trace),
            bits(&b.evaluation.movement_trace)
        );
        assert_eq!(a.trace, b.trace);
    }
}

#[test]
fn non_finite_input_is_unstable_not_a_panic() {
    let mut p = sweeping_servo(0.5);
    p.segments[1].frame.translation.vector.x = f64::NAN;
    let e = evaluate(
        &p,
        &scenario(Environment::Stationary),
        &PhysicsSettings::rapier(),
    );
    assert!(!e.status.is_ok(), "{:?}", e.status);
    assert_eq!(e.fitness, 0.0);
    assert!(e.status.reason().is_some());
}

#[test]
fn the_step_budget_is_enforced() {
    let p = sweeping_servo(0.5);
    let settings = PhysicsSettings {
        step_budget: 100,
        ..PhysicsSettings::rapier()
    };
    let e = evaluate(&p, &scenario(Environment::Stationary), &settings);
    assert!(
        matches!(&e.status, Status::Failed(r) if r.contains("budget")),
        "{:?}",
        e.status
    );
}

#[test]
fn bad_scenario_is_a_failed_evaluation() {
    let p = sweeping_servo(0.5);
    let s = Scenario {
        episode_seconds: -1.0,
        ..Scenario::default()
    };
    let e = evaluate(&p, &s, &PhysicsSettings::rapier());
    assert!(
        matches!(&e.status, Status::Failed(r) if r.contains("episode_seconds")),
        "{:?}",
        e.status
    );
}

/// A robot (found by the accuracy bench: seed 1, robot 52, blocked light)
/// on which rapier 0.36 left one link's body 2.9 mm off its hinge for one
/// physics step; the simulator puts it back, so no hinge ever opens.
#[test]
fn hinges_stay_closed_on_the_stray_link_robot() {
    let genome = Genome::from_json_or_best(include_str!("../data/stray-link-robot.json")).unwrap();
    let plan = develop(&genome, Environment::Blocked, &Caps::inventory()).unwrap();
    assert_eq!(plan.joints.len(), 8);
    let out = run(
        &plan,
        &scenario(Environment::Blocked),
        &PhysicsSettings::rapier(),
        RunOptions::default(),
    );
    assert!(out.evaluation.status.is_ok(), "{:?}", out.evaluation.status);
    assert!(
        out.max_joint_gap < 1e-4,
        "hinge gap {} mm",
        out.max_joint_gap * 1e3
    );
}

/// Over random robots at the paper's caps, no hinge opens past 1 mm.
#[test]
fn hinges_stay_closed_on_random_robots() {
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(52);
    let mut worst = 0.0f32;
    let mut robots = 0;
    while robots < 30 {
        let g = v.random_genome(&pulvinus_common::genome::DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, Environment::Moving, &Caps::inventory()).unwrap();
        if plan.joints.is_empty() {
            continue;
        }
        robots += 1;
        let out = run(
            &plan,
            &scenario(Environment::Moving),
            &PhysicsSettings::rapier(),
            RunOptions::default(),
        );
        worst = worst.max(out.max_joint_gap);
    }
    assert!(worst < 1e-3, "worst hinge gap {} mm", worst * 1e3);
}
