//! Evaluation speed on one core.
//!
//! 1. Random genomes at the paper's caps (the lab inventory: up to 8
//!    servos and 5 panels), in the moving-light scenario: evaluations per
//!    second on the articulated core (the default engine) and on rapier,
//!    and where the time goes on each (core: dynamics, contact solve,
//!    collision detection, rays and scoring, controller, connection watch;
//!    rapier: world building, physics, rays, controller).
//! 2. A fixed 15-module robot (1 base, 1 cube, 8 servos, 5 solar panels,
//!    found by a seeded search): seconds per 5 s evaluation on rapier and
//!    on the core, against Revolve2 1.2.4's time for its 15-module, 8-hinge
//!    robot (`park_v1`, a 5 s episode at its standard parameters), measured
//!    live in the same run by `benches/revolve2/time_revolve2.sh` (which
//!    installs Revolve2 from PyPI into a venv under `target/` the first
//!    time; `--no-revolve2` skips it, and no ratio is printed).
//! 3. The same for an evolved 15-module robot (a fixture genome), which,
//!    unlike the fixed one, leans on the floor: contacts cost.
//! 4. For each engine, the ratio of a whole evaluation to its bare steps
//!    on the same robot (rapier's `step()` with the motors resting; the
//!    core's step with the servos resting, no contacts): the cost outside
//!    the bare step, contacts included for a robot in contact.
//! 5. With `--genome FILE` (a genome, or a run's best.json), the same for
//!    that robot.
//!
//! 6. With `--core-only`, only the default engine's speed on the random
//!    robots and the evolved one (a quick whole process, to compare
//!    builds by), and a digest of their results: two builds that print the
//!    same digest scored every robot to the bit.
//!
//! `cargo bench -p pulvinus-worker --bench evaluate -- [--genomes N] [--reps R]
//! [--genome FILE] [--no-revolve2] [--core-only] [--physics SPEC]`, SPEC the
//! core's settings over its defaults (`PhysicsSettings::from_spec`, e.g.
//! `sub=5`).
//! Speeds are medians of R repetitions (these machines are shared).

use pulvinus_common::catalogue::Caps;
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{BodyPlan, Environment, Genome, SeededRng, Variation, develop};
use pulvinus_worker::fingerprint::hash_evaluation;
use pulvinus_worker::{PhysicsSettings, RunOptions, Timing, articulated, bare_physics, run};
use rand::SeedableRng;
use sha2::{Digest, Sha256};
use std::path::Path;
use std::time::{Duration, Instant};

/// The speed-up over Revolve2 that the speed issue aims at.
const TARGET_SPEEDUP: f64 = 135.0;
/// The best robot of a 9 200-evaluation run (`master run --evaluations
/// 9200`, seed 0, moving light, on 2026-12-14): 15 modules, 8 servos, 5
/// panels, in contact with the floor for most of its episode.
const EVOLVED_ROBOT: &str = "benches/data/evolved-robot.json";

fn arg(name: &str, default: usize) -> usize {
    arg_text(name)
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The value after `name` on the command line.
fn arg_text(name: &str) -> Option<String> {
    let raw: Vec<String> = std::env::args().collect();
    raw.iter()
        .position(|a| a == name)
        .and_then(|i| raw.get(i + 1))
        .cloned()
}

/// Revolve2's median seconds per 5 s episode of its 15-module robot, timed
/// now on this machine (`reps` episodes), or None with `--no-revolve2`.
fn revolve2_seconds(reps: usize) -> Option<f64> {
    if std::env::args().any(|a| a == "--no-revolve2") {
        return None;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/revolve2/time_revolve2.sh");
    let output = std::process::Command::new("bash")
        .arg(&script)
        .args(["--reps", &reps.max(3).to_string()])
        .stderr(std::process::Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", script.display()));
    assert!(output.status.success(), "{} failed", script.display());
    let text = String::from_utf8_lossy(&output.stdout);
    for line in text.lines() {
        println!("  {line}");
    }
    text.lines()
        .find_map(|l| l.strip_prefix("revolve2_seconds_per_episode_median="))
        .and_then(|v| v.trim().parse().ok())
        .or_else(|| panic!("{} printed no median", script.display()))
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// A genome that develops into exactly 1 base, 1 cube, 8 servos and 5
/// panels in the moving environment: a seeded hill-climb on module count.
fn fifteen_module_robot() -> (Genome, BodyPlan) {
    let v = Variation {
        morphology_rate: 0.3,
        ..Variation::default()
    };
    let caps = Caps::inventory();
    let mut rng = SeededRng::seed_from_u64(15);
    let mut best = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
    let mut best_plan = develop(&best, Environment::Moving, &caps).expect("valid");
    for _ in 0..200_000 {
        if best_plan.modules.len() == 15 {
            return (best, best_plan);
        }
        let child = v.offspring(&best, &best, &mut rng);
        let plan = develop(&child, Environment::Moving, &caps).expect("valid");
        if plan.modules.len() >= best_plan.modules.len() {
            best = child;
            best_plan = plan;
        }
    }
    panic!(
        "no 15-module robot found; best had {}",
        best_plan.modules.len()
    );
}

/// The bench in its parts: random genomes on both engines, then the fixed
/// and the evolved 15-module robots (and `--genome`'s) against Revolve2.
fn main() {
    let genomes = arg("--genomes", 200);
    let reps = arg("--reps", 5);
    // The default engine (the articulated core, or `--physics SPEC` over
    // its defaults), and rapier's multibodies.
    let core = match arg_text("--physics") {
        Some(spec) => {
            PhysicsSettings::from_spec(&spec).unwrap_or_else(|e| panic!("--physics: {e}"))
        }
        None => PhysicsSettings::default(),
    };
    let settings = PhysicsSettings::rapier();
    let scenario = Scenario::default();
    let plans = random_robots(genomes, &scenario);
    if std::env::args().any(|a| a == "--core-only") {
        time_core_only(&plans, &scenario, &core, reps);
        return;
    }
    time_random(&plans, &scenario, &core, &settings, reps);
    time_robots(&scenario, &core, &settings, reps);
}

/// `--core-only`: the default engine alone, through the simulator's `run`,
/// on the random robots and on the evolved one (20 evaluations a
/// repetition), medians: quick, and a whole process to compare builds by.
fn time_core_only(plans: &[BodyPlan], scenario: &Scenario, core: &PhysicsSettings, reps: usize) {
    let evolved = evolved_robot(scenario);
    let (mut random, mut robot) = (Vec::new(), Vec::new());
    let mut digest = Sha256::new();
    for rep in 0..reps {
        let start = Instant::now();
        for plan in plans {
            let outcome = run(plan, scenario, core, RunOptions::default());
            if rep == 0 {
                hash_evaluation(&mut digest, &outcome.evaluation);
            }
        }
        random.push(plans.len() as f64 / start.elapsed().as_secs_f64());
        let start = Instant::now();
        for i in 0..20 {
            let outcome = run(&evolved, scenario, core, RunOptions::default());
            if rep == 0 && i == 0 {
                hash_evaluation(&mut digest, &outcome.evaluation);
            }
        }
        robot.push(start.elapsed().as_secs_f64() / 20.0);
    }
    let digest: String = digest.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    println!(
        "the articulated core alone: {} random genomes at {:.1} evaluations/s, the evolved robot at {:.2} ms per evaluation (medians of {reps}); results digest {digest}",
        plans.len(),
        median(random),
        median(robot) * 1e3
    );
}

/// The evolved robot's body plan ([`EVOLVED_ROBOT`]).
fn evolved_robot(scenario: &Scenario) -> BodyPlan {
    let genome = Genome::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(EVOLVED_ROBOT))
        .expect("the evolved robot's genome");
    develop(&genome, scenario.environment, &Caps::inventory()).expect("valid")
}

/// `genomes` random genomes at the paper's caps, through three rounds of
/// offspring so the sample looks like a population mid-run, developed.
fn random_robots(genomes: usize, scenario: &Scenario) -> Vec<BodyPlan> {
    let caps = Caps::inventory();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(2017);
    let mut population: Vec<Genome> = (0..genomes)
        .map(|_| v.random_genome(&DEFAULT_LAYOUT, &mut rng))
        .collect();
    // A few offspring rounds so the sample looks like a population mid-run.
    for _ in 0..3 {
        for i in 0..population.len() {
            let other = population[(i * 31 + 7) % population.len()].clone();
            population[i] = v.offspring(&population[i], &other, &mut rng);
        }
    }
    let plans: Vec<BodyPlan> = population
        .iter()
        .map(|g| develop(g, scenario.environment, &caps).expect("valid"))
        .collect();
    plans
}

/// Both engines on the random robots, in turn rep by rep: the ratio is
/// taken pair by pair (its median quoted), so a drift of the machine's
/// speed during the bench moves both sides of a pair alike.
fn time_random(
    plans: &[BodyPlan],
    scenario: &Scenario,
    core: &PhysicsSettings,
    settings: &PhysicsSettings,
    reps: usize,
) {
    let genomes = plans.len();
    let modules: usize = plans.iter().map(|p| p.modules.len()).sum();
    let servos: usize = plans.iter().map(|p| p.joints.len()).sum();
    let panels: usize = plans.iter().map(|p| p.panels.len()).sum();
    println!(
        "{genomes} random genomes at the paper's caps, moving light, 5 s episodes, physics every {} ms; {:.1} modules, {:.1} servos, {:.1} panels per robot",
        settings.physics_dt * 1000.0,
        modules as f64 / genomes as f64,
        servos as f64 / genomes as f64,
        panels as f64 / genomes as f64
    );
    let mut core_rates = Vec::new();
    let mut rates = Vec::new();
    let mut ratios = Vec::new();
    let mut timing = Timing::default();
    for _ in 0..reps {
        let start = Instant::now();
        for plan in plans {
            let _ = run(plan, scenario, core, RunOptions::default());
        }
        core_rates.push(genomes as f64 / start.elapsed().as_secs_f64());
        timing = Timing::default();
        let start = Instant::now();
        for plan in plans {
            timing += run(plan, scenario, settings, RunOptions::default()).timing;
        }
        rates.push(genomes as f64 / start.elapsed().as_secs_f64());
        ratios.push(core_rates[core_rates.len() - 1] / rates[rates.len() - 1]);
    }
    let core_rate = median(core_rates);
    let mut whole_run = articulated::CoreTiming::default();
    for plan in plans {
        if let Ok(o) = articulated::timed_episode(plan, scenario, core) {
            whole_run += o.timing;
        }
    }
    println!(
        "  the articulated core (the default): {core_rate:.1} evaluations/s on one core (median of {reps}; {:.2} ms each); {}",
        1000.0 / core_rate,
        where_the_time_goes(&[whole_run], plans.len())
    );
    let share = |d: Duration| 100.0 * d.as_secs_f64() / timing.total.as_secs_f64();
    println!(
        "  rapier: {:.1} evaluations/s on one core (median of {reps}; {:.2} ms each): build {:.1}%, physics {:.1}%, rays {:.1}%, controller {:.2}%, other {:.1}%",
        median(rates.clone()),
        1000.0 / median(rates.clone()),
        share(timing.build),
        share(timing.physics),
        share(timing.rays),
        share(timing.control),
        100.0
            - share(timing.build)
            - share(timing.physics)
            - share(timing.rays)
            - share(timing.control)
    );
    println!(
        "  {} rays cast per evaluation on average; the core ÷ rapier, evaluations/s: {} pairs",
        timing.rays_cast / genomes as u64,
        spread(&ratios)
    );
}

/// The fixed and the evolved 15-module robots, and `--genome`'s, on both
/// engines, against Revolve2 timed before and after.
fn time_robots(
    scenario: &Scenario,
    core: &PhysicsSettings,
    settings: &PhysicsSettings,
    reps: usize,
) {
    let caps = Caps::inventory();
    println!("Revolve2 1.2.4, timed now on this machine:");
    let revolve2 = revolve2_seconds(reps);
    let (_genome, robot) = fifteen_module_robot();
    time_robot(
        "fixed 15-module robot",
        &robot,
        scenario,
        settings,
        reps,
        revolve2,
    );
    time_core(&robot, scenario, core, reps, revolve2, settings);
    // The fixed robot never touches anything; evolved ones lean on the
    // floor, and contacts cost.
    let plan = evolved_robot(scenario);
    time_robot(
        &format!("evolved {}-module robot", plan.modules.len()),
        &plan,
        scenario,
        settings,
        reps,
        revolve2,
    );
    time_core(&plan, scenario, core, reps, revolve2, settings);
    if let Some(seconds) = revolve2 {
        // Timed again after ours, so a change of the machine's load shows.
        let after = revolve2_seconds(reps).unwrap_or(seconds);
        println!(
            "Revolve2 before and after: {:.3} s and {after:.3} s per episode",
            seconds
        );
    }

    if let Some(path) = arg_text("--genome") {
        let genome =
            Genome::load(Path::new(&path)).unwrap_or_else(|e| panic!("--genome {path}: {e}"));
        let plan = develop(&genome, scenario.environment, &caps)
            .unwrap_or_else(|e| panic!("--genome {path}: {e}"));
        time_robot(
            &format!("{path} ({} modules)", plan.modules.len()),
            &plan,
            scenario,
            settings,
            reps,
            revolve2,
        );
        time_core(&plan, scenario, core, reps, revolve2, settings);
    }
}

/// Times one robot: whole evaluations and bare `step()` calls on its world,
/// interleaved, medians; against Revolve2 (timed in this run) and the
/// speed issue's aim.
fn time_robot(
    label: &str,
    robot: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    reps: usize,
    revolve2: Option<f64>,
) {
    let mut per_eval = Vec::new();
    let mut bare = Vec::new();
    for _ in 0..reps.max(3) * 2 {
        let start = Instant::now();
        let outcome = run(robot, scenario, settings, RunOptions::default());
        per_eval.push(start.elapsed().as_secs_f64());
        assert!(
            outcome.evaluation.status.is_ok(),
            "{:?}",
            outcome.evaluation.status
        );
        bare.push(bare_physics(robot, scenario, settings).as_secs_f64());
    }
    let (eval_s, bare_s) = (median(per_eval), median(bare));
    let against = revolve2.map_or(String::new(), |r| {
        format!(", {:.1}× faster than Revolve2's {r:.3} s", r / eval_s)
    });
    println!(
        "{label} ({} servos in {} branches off the base, {} panels): {:.2} ms per evaluation (median){against}",
        robot.joints.len(),
        robot
            .joints
            .iter()
            .filter(|j| j.parent_segment == 0)
            .count(),
        robot.panels.len(),
        eval_s * 1000.0,
    );
    println!(
        "  bare step() calls on the same world: {:.2} ms; whole evaluation ÷ bare physics = {:.3}",
        bare_s * 1000.0,
        eval_s / bare_s
    );
    let steps = scenario.steps() as f64 * settings.substeps(scenario.control_period) as f64;
    print!(
        "  {steps:.0} physics steps per evaluation: {:.1} µs per bare rapier step()",
        bare_s * 1e6 / steps
    );
    match revolve2 {
        Some(r) => println!(
            "; {TARGET_SPEEDUP}× Revolve2 ({:.2} ms) needs ≤ {:.2} µs per step, whole evaluation included",
            r / TARGET_SPEEDUP * 1e3,
            r / TARGET_SPEEDUP * 1e6 / steps
        ),
        None => println!(),
    }
}

/// Times the articulated core (the default engine) on one robot: whole
/// evaluations through the simulator's entry point (`run`), each right
/// after one of rapier's (`rapier` settings), the speed-up being the median
/// of the pairs' ratios; against Revolve2's; bare core steps (no contacts,
/// servos resting, nothing scored); and timed episodes taken apart,
/// medians of each part.
fn time_core(
    robot: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    reps: usize,
    revolve2: Option<f64>,
    rapier: &PhysicsSettings,
) {
    let mut whole = Vec::new();
    let mut bare = Vec::new();
    let mut parts = Vec::new();
    let mut ratios = Vec::new();
    for _ in 0..reps.max(3) * 2 {
        let start = Instant::now();
        let _ = run(robot, scenario, rapier, RunOptions::default());
        let rapier_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let outcome = run(robot, scenario, settings, RunOptions::default());
        whole.push(start.elapsed().as_secs_f64());
        ratios.push(rapier_s / whole[whole.len() - 1]);
        assert!(
            outcome.evaluation.status.is_ok(),
            "{:?}",
            outcome.evaluation.status
        );
        bare.push(
            articulated::bare_steps(robot, scenario, settings)
                .expect("at most 8 servos")
                .as_secs_f64(),
        );
        parts.push(
            articulated::timed_episode(robot, scenario, settings)
                .expect("at most 8 servos")
                .timing,
        );
    }
    let (whole, bare) = (median(whole), median(bare));
    let steps = scenario.steps() as f64 * settings.substeps(scenario.control_period) as f64;
    let against = revolve2.map_or(String::new(), |r| {
        format!(", {:.1}× faster than Revolve2", r / whole)
    });
    println!(
        "  the articulated core (the default): {:.2} ms per evaluation (median){against}; rapier ÷ core, evaluation by evaluation: {} pairs",
        whole * 1e3,
        spread(&ratios)
    );
    println!(
        "  bare core steps on the same robot: {:.2} ms ({:.2} µs per 5 ms step); whole evaluation ÷ bare core steps = {:.2}",
        bare * 1e3,
        bare * 1e6 / steps,
        whole / bare
    );
    println!("  {}", where_the_time_goes(&parts, parts.len()));
}

/// "median (min–max) of N": a ratio's spread over its pairs.
fn spread(ratios: &[f64]) -> String {
    format!(
        "{:.2} ({:.2}–{:.2}) of {}",
        median(ratios.to_vec()),
        ratios.iter().copied().fold(f64::INFINITY, f64::min),
        ratios.iter().copied().fold(0.0, f64::max),
        ratios.len()
    )
}

/// The parts of timed core episodes as shares of their total (medians),
/// and the contact solves of their `evaluations` evaluations.
fn where_the_time_goes(parts: &[articulated::CoreTiming], evaluations: usize) -> String {
    let part = |f: fn(&articulated::CoreTiming) -> Duration| {
        median(parts.iter().map(|p| f(p).as_secs_f64()).collect())
    };
    let total = part(|p| p.total);
    let share = |f: fn(&articulated::CoreTiming) -> Duration| 100.0 * part(f) / total;
    let named = [
        ("dynamics", share(|p| p.dynamics)),
        ("contact solve", share(|p| p.contacts)),
        ("collision detection", share(|p| p.detection)),
        ("rays and scoring", share(|p| p.scoring)),
        ("controller", share(|p| p.control)),
        ("watch", share(|p| p.watch)),
    ];
    let listed: f64 = named.iter().map(|(_, x)| x).sum();
    let mut text = String::from("where the time goes (timed episodes):");
    for (name, x) in named {
        text += &format!(" {name} {x:.1}%,");
    }
    let solves: u64 = parts.iter().map(|p| p.contact_solves).sum();
    let swept: u64 = parts.iter().map(|p| p.swept_solves).sum();
    text += &format!(" other {:.1}%", 100.0 - listed);
    if solves > 0 {
        text += &format!(
            "; {:.0} contact solves per evaluation, {:.2}% of them left to the sweeps",
            solves as f64 / evaluations as f64,
            100.0 * swept as f64 / solves as f64
        );
    }
    text
}
