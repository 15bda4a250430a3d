//! Physics accuracy against independent references, the comparison that
//! chose the default [`PhysicsSettings`].
//!
//! For random genomes at the paper's caps (each grown in a random
//! environment and driven by its own controllers), every candidate setting
//! is run, and its servo angles (RMS over the episode, per servo) are
//! compared with:
//! - **MuJoCo** at 0.1 ms running the robot exported as MJCF with the same
//!   servo model (`tools/mujoco_reference.py`), on the same joint targets.
//!   Robots that touch nothing in MuJoCo but their base are reported on
//!   their own; over all robots, the *chaotic* ones (rapier's two fine
//!   settings, 1 ms at 4 and at 16 solver iterations, disagree by more
//!   than 0.1° RMS on a servo: no fine setting pins their motion) are
//!   counted and reported separately;
//! - the **Lagrangian model** of `tests/support/lagrangian.rs` (robots with
//!   1–3 servos that touch nothing and stay inside ±90°), at 0.1 ms;
//! - the **saturated two-servo arm** against the Lagrangian model: worst
//!   servo difference through the first 0.6 s and at rest;
//! - rapier itself at 1 ms / 4 iterations, on robots that are not chaotic
//!   (the figure the defaults were once chosen by).
//!
//! Light and energy are compared with MuJoCo's motion scored by the same
//! code (`pulvinus_common::light::score_motion`, the hardware's scorer), so
//! only the physics differs; "ρ light" and "ρ fitness" are the Spearman
//! rank correlations of light and of fitness over the robots (against
//! MuJoCo's motion so scored), and SciPy's ρ of the same fitnesses is
//! printed beside ours.
//!
//! `cargo bench -p pulvinus-worker --bench accuracy -- [--genomes N] [--seed S]
//!  [--candidates SPEC;SPEC;...]`, a SPEC being the `key=value,...` form of
//! [`PhysicsSettings::from_spec`] over rapier's defaults (e.g. `dt=10,it=1`),
//! or `core` (the default engine), or `core,SPEC` (e.g. `core,sub=5`).

#[path = "../tests/support/lagrangian.rs"]
mod lagrangian;
#[path = "../tests/support/mujoco.rs"]
mod mujoco;
#[path = "../tests/support/robots.rs"]
mod robots;
#[path = "../tests/support/stats.rs"]
mod stats;

use pulvinus_common::catalogue::Caps;
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::light::score_motion;
use pulvinus_common::scenario::{Scenario, Trace};
use pulvinus_common::{BodyPlan, Environment, SeededRng, Variation, develop};
use pulvinus_worker::{Outcome, PhysicsSettings, RunOptions, run};
use rand::{RngExt, SeedableRng};
use std::time::Instant;

struct Args {
    genomes: usize,
    seed: u64,
    candidates: Vec<String>,
}

fn args() -> Args {
    let mut out = Args {
        genomes: 300,
        seed: 1,
        candidates: vec!["core".into(), "dt=5,it=1".into(), "dt=1,it=1".into()],
    };
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < raw.len() {
        let value = raw.get(i + 1).cloned().unwrap_or_default();
        match raw[i].as_str() {
            "--genomes" => out.genomes = value.parse().expect("--genomes N"),
            "--seed" => out.seed = value.parse().expect("--seed S"),
            "--candidates" => out.candidates = value.split(';').map(String::from).collect(),
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    out
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn sorted(mut xs: Vec<f64>) -> Vec<f64> {
    xs.sort_by(f64::total_cmp);
    xs
}

fn angles(trace: &Trace) -> Vec<Vec<f64>> {
    trace.steps.iter().map(|s| s.angles.clone()).collect()
}

fn rms_deg(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<f64> {
    mujoco::servo_rms(a, b)
        .into_iter()
        .map(f64::to_degrees)
        .collect()
}

/// What one robot gives.
struct Robot {
    plan: BodyPlan,
    scenario: Scenario,
    chaotic: bool,
    /// rapier 1 ms / 4 iterations.
    fine: Outcome,
    /// Each candidate's run.
    candidates: Vec<Outcome>,
    candidate_seconds: Vec<f64>,
}

#[derive(Default)]
struct Tally {
    contact_free: Vec<f64>,
    well_posed: Vec<f64>,
    chaotic: Vec<f64>,
    lagrangian: Vec<f64>,
    rapier_fine: Vec<f64>,
    light_rel: Vec<f64>,
    energy_rel: Vec<f64>,
    light: Vec<f64>,
    fitness: Vec<f64>,
    unstable: usize,
}

/// The whole bench, in its stages: the settings to compare; random robots
/// run under each and under rapier's fine settings; MuJoCo on every robot;
/// each setting's differences tallied; the table.
fn main() {
    let args = args();
    // "core" is the articulated core at the default settings, "core,SPEC"
    // the core with SPEC over them (e.g. "core,sub=5"); anything else is a
    // rapier setting over rapier's defaults.
    let is_core: Vec<bool> = args
        .candidates
        .iter()
        .map(|c| c == "core" || c.starts_with("core,"))
        .collect();
    let settings: Vec<PhysicsSettings> = args
        .candidates
        .iter()
        .zip(&is_core)
        .map(|(c, &core)| {
            let spec = match core {
                true => c.trim_start_matches("core").to_string(),
                false => format!("engine=rapier,{c}"),
            };
            PhysicsSettings::from_spec(&spec).expect("--candidates")
        })
        .collect();
    let (robots, reference_unstable) = sample(&args, &settings, &is_core);
    let jobs = robots
        .iter()
        .map(|r| {
            mujoco::job(
                &r.plan,
                &PhysicsSettings::default(),
                r.scenario.control_period,
                r.fine.trace.as_ref().unwrap(),
            )
        })
        .collect();
    let mujoco_start = Instant::now();
    let (version, references) = mujoco::run(jobs);
    let mujoco_seconds = mujoco_start.elapsed().as_secs_f64();

    let tallied = tally(&robots, &references, settings.len());
    report(
        &args,
        &settings,
        &is_core,
        &robots,
        tallied,
        reference_unstable,
        (&version, mujoco_seconds),
    );
}

/// `args.genomes` random robots with a servo (mutated and crossed over a
/// few times, in random environments), each run under rapier's fine
/// settings, their check (16 iterations) and every candidate setting;
/// robots unstable in the fine settings are counted, not kept.
fn sample(args: &Args, settings: &[PhysicsSettings], is_core: &[bool]) -> (Vec<Robot>, usize) {
    let fine = PhysicsSettings::reference();
    let check = PhysicsSettings {
        solver_iterations: 16,
        ..PhysicsSettings::reference()
    };
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(args.seed);
    let mut robots = Vec::new();
    let mut reference_unstable = 0;
    let start = Instant::now();
    while robots.len() + reference_unstable < args.genomes {
        let mut g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        for _ in 0..rng.random_range(0..6) {
            let other = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
            g = v.offspring(&g, &other, &mut rng);
        }
        let environment = Environment::ALL[rng.random_range(0..4)];
        let plan = develop(&g, environment, &Caps::inventory()).expect("valid genome");
        if plan.joints.is_empty() {
            continue;
        }
        let scenario = Scenario {
            environment,
            ..Scenario::default()
        };
        let traced = |s: &PhysicsSettings| run(&plan, &scenario, s, RunOptions::traced());
        let fine_run = traced(&fine);
        let check_run = traced(&check);
        if !(fine_run.evaluation.status.is_ok() && check_run.evaluation.status.is_ok()) {
            reference_unstable += 1;
            continue;
        }
        let spread = rms_deg(
            &angles(fine_run.trace.as_ref().unwrap()),
            &angles(check_run.trace.as_ref().unwrap()),
        );
        let mut candidates = Vec::new();
        let mut candidate_seconds = Vec::new();
        for (s, &core) in settings.iter().zip(is_core) {
            let t = Instant::now();
            candidates.push(if core {
                on_core(&plan, &scenario, s)
            } else {
                traced(s)
            });
            candidate_seconds.push(t.elapsed().as_secs_f64());
        }
        robots.push(Robot {
            plan,
            scenario,
            chaotic: spread.iter().any(|&x| x > 0.1),
            fine: fine_run,
            candidates,
            candidate_seconds,
        });
    }
    eprintln!(
        "rapier runs done in {:.0} s; MuJoCo next",
        start.elapsed().as_secs_f64()
    );
    (robots, reference_unstable)
}

/// What the candidates are measured by, over all robots.
struct Tallied {
    tallies: Vec<Tally>,
    mujoco_light: Vec<f64>,
    mujoco_fitness: Vec<f64>,
    /// The two independent references against each other.
    references_apart: Vec<f64>,
    contact_free: usize,
    chaotic: usize,
    lagrangian_robots: usize,
}

/// Each candidate setting's differences from MuJoCo (and, where it
/// applies, the Lagrangian model and rapier's fine settings), robot by
/// robot, the motions all scored by `score_motion`. Long because every
/// measure of the table is gathered in the one pass over the robots.
fn tally(robots: &[Robot], references: &[mujoco::MujocoRun], candidates: usize) -> Tallied {
    let mut tallies: Vec<Tally> = (0..candidates).map(|_| Tally::default()).collect();
    let mut mujoco_light = Vec::new();
    let mut mujoco_fitness = Vec::new();
    // The two independent references against each other.
    let mut references_apart = Vec::new();
    let (mut contact_free, mut chaotic, mut lagrangian_robots) = (0, 0, 0);
    for (robot, reference) in robots.iter().zip(references) {
        let touches = reference.contact_steps > 0;
        contact_free += usize::from(!touches);
        chaotic += usize::from(robot.chaotic);
        let steps: Vec<(Vec<f64>, Vec<f64>)> = robot
            .fine
            .trace
            .as_ref()
            .unwrap()
            .steps
            .iter()
            .zip(&reference.angles)
            .map(|(s, a)| (s.targets.clone(), a.clone()))
            .collect();
        let (mujoco_scored, _) = score_motion(&robot.plan, &robot.scenario, &steps);
        mujoco_light.push(mujoco_scored.light);
        mujoco_fitness.push(mujoco_scored.fitness);
        let lagrangian = (!touches && robot.plan.joints.len() <= 3).then(|| {
            let servo = lagrangian::Servo::of(&robot.plan, &PhysicsSettings::default());
            lagrangian::simulate(&robot.plan, &robot.scenario, servo, 1e-4)
        });
        let lagrangian = lagrangian.filter(|l| l.within_limits(0.01));
        lagrangian_robots += usize::from(lagrangian.is_some());
        if let Some(l) = &lagrangian {
            references_apart.extend(rms_deg(&l.angles, &reference.angles));
        }
        for (tally, got) in tallies.iter_mut().zip(&robot.candidates) {
            if !got.evaluation.status.is_ok() {
                tally.unstable += 1;
                tally.light.push(0.0);
                tally.fitness.push(0.0);
                continue;
            }
            let ours = angles(got.trace.as_ref().unwrap());
            let rms = rms_deg(&ours, &reference.angles);
            if !touches {
                tally.contact_free.extend(&rms);
            }
            if robot.chaotic {
                tally.chaotic.extend(&rms);
            } else {
                tally.well_posed.extend(&rms);
                tally
                    .rapier_fine
                    .extend(rms_deg(&ours, &angles(robot.fine.trace.as_ref().unwrap())));
            }
            if let Some(l) = &lagrangian {
                tally.lagrangian.extend(rms_deg(&ours, &l.angles));
            }
            let steps: Vec<(Vec<f64>, Vec<f64>)> = got
                .trace
                .as_ref()
                .unwrap()
                .steps
                .iter()
                .map(|s| (s.targets.clone(), s.angles.clone()))
                .collect();
            let (scored, _) = score_motion(&robot.plan, &robot.scenario, &steps);
            let rel = |a: f64, b: f64| {
                if b.abs() > 1e-9 {
                    (a - b).abs() / b.abs()
                } else {
                    (a - b).abs()
                }
            };
            tally.light_rel.push(rel(scored.light, mujoco_scored.light));
            tally
                .energy_rel
                .push(rel(scored.energy, mujoco_scored.energy));
            tally.light.push(scored.light);
            tally.fitness.push(scored.fitness);
        }
    }

    Tallied {
        tallies,
        mujoco_light,
        mujoco_fitness,
        references_apart,
        contact_free,
        chaotic,
        lagrangian_robots,
    }
}

/// The table: how the robots came out, the references against each
/// other, then a row per candidate setting. Long because the table's
/// columns are written out where they are computed.
fn report(
    args: &Args,
    settings: &[PhysicsSettings],
    is_core: &[bool],
    robots: &[Robot],
    tallied: Tallied,
    reference_unstable: usize,
    (version, mujoco_seconds): (&str, f64),
) {
    let Tallied {
        tallies,
        mujoco_light,
        mujoco_fitness,
        references_apart,
        contact_free,
        chaotic,
        lagrangian_robots,
    } = tallied;
    let servos: usize = robots.iter().map(|r| r.plan.joints.len()).sum();
    println!(
        "{} random robots ({servos} servos) at the paper's caps, random environments, 5 s episodes; {reference_unstable} more were unstable in rapier's fine settings",
        robots.len()
    );
    println!(
        "MuJoCo {version} at {} ms: {contact_free} robots touch nothing but their base; {:.2} s per robot",
        mujoco::TIMESTEP * 1e3,
        mujoco_seconds / robots.len().max(1) as f64
    );
    println!(
        "chaotic (rapier at 1 ms, 4 and 16 iterations, > 0.1° RMS apart on a servo): {chaotic} robots; Lagrangian model (1–3 servos, contact-free, inside ±90°): {lagrangian_robots} robots"
    );
    let references_apart = sorted(references_apart);
    println!(
        "MuJoCo against the Lagrangian model on those: servo RMS p95 {:.3}°, max {:.3}°",
        percentile(&references_apart, 0.95),
        references_apart.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "servo RMS in degrees; arm = the saturated two-servo arm against the Lagrangian model"
    );
    println!(
        "{:<14} {:>14} {:>16} {:>16} {:>14} {:>13} {:>11} {:>11} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "setting",
        "free p95/max",
        "not chaotic med/p95",
        "chaotic med/p95",
        "Lagr p95/max",
        "rapier1ms p95",
        "arm 0.6 s",
        "arm rest",
        "light p95",
        "energy p95",
        "ρ light",
        "ρ fitness",
        "unstable",
        "ms/eval"
    );
    for (i, (tally, name)) in tallies.into_iter().zip(&args.candidates).enumerate() {
        let free = sorted(tally.contact_free);
        let well = sorted(tally.well_posed);
        let wild = sorted(tally.chaotic);
        let lagr = sorted(tally.lagrangian);
        let fine = sorted(tally.rapier_fine);
        let light_rel = sorted(tally.light_rel);
        let energy_rel = sorted(tally.energy_rel);
        let (arm_early, arm_rest) = arm_errors(&settings[i], is_core[i]);
        let ms = 1000.0 * robots.iter().map(|r| r.candidate_seconds[i]).sum::<f64>()
            / robots.len().max(1) as f64;
        println!(
            "{:<14} {:>6.3}/{:<7.3} {:>7.3}/{:<8.3} {:>7.3}/{:<8.3} {:>6.3}/{:<7.3} {:>13.3} {:>10.2}° {:>10.3}° {:>8.2}% {:>8.2}% {:>9.4} {:>9.4} {:>8} {:>8.2}",
            name,
            percentile(&free, 0.95),
            free.last().copied().unwrap_or(f64::NAN),
            percentile(&well, 0.5),
            percentile(&well, 0.95),
            percentile(&wild, 0.5),
            percentile(&wild, 0.95),
            percentile(&lagr, 0.95),
            lagr.last().copied().unwrap_or(f64::NAN),
            percentile(&fine, 0.95),
            arm_early,
            arm_rest,
            100.0 * percentile(&light_rel, 0.95),
            100.0 * percentile(&energy_rel, 0.95),
            stats::spearman(&tally.light, &mujoco_light),
            stats::spearman(&tally.fitness, &mujoco_fitness),
            tally.unstable,
            ms
        );
        match stats::scipy_spearman(&tally.fitness, &mujoco_fitness) {
            Ok(rho) => println!("{:<14} SciPy's ρ fitness: {rho:.6}", ""),
            Err(e) => println!("{:<14} SciPy's ρ fitness: not run ({e})", ""),
        }
    }
}

/// The saturated arm under `settings` against the Lagrangian model: worst
/// servo difference through the first 0.6 s, and at the end of 2 s, degrees.
fn arm_errors(settings: &PhysicsSettings, core: bool) -> (f64, f64) {
    let plan = robots::saturated_arm();
    let scenario = Scenario {
        environment: Environment::Stationary,
        episode_seconds: 2.0,
        ..Scenario::default()
    };
    let ours = if core {
        on_core(&plan, &scenario, settings)
    } else {
        run(&plan, &scenario, settings, RunOptions::traced())
    };
    let ours = angles(ours.trace.as_ref().unwrap());
    let servo = lagrangian::Servo::of(&plan, settings);
    let reference = lagrangian::simulate(&plan, &scenario, servo, 1e-4);
    let worst = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs().to_degrees())
            .fold(0.0, f64::max)
    };
    let early = ours
        .iter()
        .zip(&reference.angles)
        .take(13)
        .map(|(a, b)| worst(a, b))
        .fold(0.0, f64::max);
    (
        early,
        worst(ours.last().unwrap(), reference.angles.last().unwrap()),
    )
}

/// An episode on the articulated core, as an `Outcome` with its trace.
fn on_core(plan: &BodyPlan, scenario: &Scenario, settings: &PhysicsSettings) -> Outcome {
    let outcome =
        pulvinus_worker::articulated::episode(plan, scenario, settings).expect("at most 8 servos");
    Outcome {
        trace: outcome.evaluation.status.is_ok().then_some(outcome.trace),
        evaluation: outcome.evaluation,
        timing: Default::default(),
        max_joint_gap: 0.0,
        contact_steps: outcome.contact_steps,
        step_angles: Vec::new(),
    }
}
