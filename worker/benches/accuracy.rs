//! Physics accuracy against a fine reference, the comparison that chose
//! the default [`PhysicsSettings`].
//!
//! For random genomes at the paper's caps (each grown in a random
//! environment and driven by its own evolved controllers), every candidate
//! setting is run beside the reference (1 ms steps, 4 solver iterations),
//! and the servo angle traces are compared: RMS difference per servo, the
//! largest hinge gap, unstable runs, and the relative difference of light
//! and energy.
//!
//! With contacts (a panel pushed into the floor by a stalled servo, a heavy
//! arm that can fall either way), rapier's answer depends on the solver
//! iterations as much as on the step, and some robots are chaotic: no two
//! fine settings agree on them. So the reference is run twice, at 4 and at
//! 16 solver iterations; a robot whose two references agree within 0.1° RMS
//! on every servo is *well-posed*, and candidates are judged on those
//! (figures over all robots are printed too).
//!
//! `cargo bench -p pulvinus-worker --bench accuracy -- [--genomes N] [--seed S]
//!  [--reference SPEC] [--candidates SPEC;SPEC;...]`, a SPEC being the
//! `key=value,...` form of [`PhysicsSettings::from_spec`] (e.g. `dt=10,it=1`).

use pulvinus_common::catalogue::Caps;
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{Environment, SeededRng, Variation, develop};
use pulvinus_worker::{PhysicsSettings, RunOptions, run};
use rand::{RngExt, SeedableRng};
use std::time::Instant;

struct Args {
    genomes: usize,
    seed: u64,
    reference: String,
    check: String,
    candidates: Vec<String>,
}

fn args() -> Args {
    let mut out = Args {
        genomes: 300,
        seed: 1,
        reference: "dt=1,it=4".into(),
        check: "dt=1,it=16".into(),
        candidates: vec!["dt=10,it=1".into(), "dt=5,it=1".into(), "dt=5,it=2".into()],
    };
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < raw.len() {
        let value = raw.get(i + 1).cloned().unwrap_or_default();
        match raw[i].as_str() {
            "--genomes" => out.genomes = value.parse().expect("--genomes N"),
            "--seed" => out.seed = value.parse().expect("--seed S"),
            "--reference" => out.reference = value,
            "--check" => out.check = value,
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

#[derive(Default)]
struct Tally {
    servo_rms_deg: Vec<f64>,
    well_posed_rms_deg: Vec<f64>,
    max_gap_mm: f64,
    unstable: usize,
    light_rel: Vec<f64>,
    energy_rel: Vec<f64>,
    seconds: f64,
    runs: usize,
    /// Servos within 1° of the reference or within the references' own
    /// spread (how far the 16-iteration check is from it), and servos
    /// counted for that.
    within_spread: usize,
    spread_counted: usize,
}

fn main() {
    let args = args();
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(args.seed);
    let reference = PhysicsSettings::from_spec(&args.reference).expect("--reference");
    let settings: Vec<PhysicsSettings> = args
        .candidates
        .iter()
        .map(|c| PhysicsSettings::from_spec(c).expect("--candidates"))
        .collect();
    let mut tallies: Vec<Tally> = args.candidates.iter().map(|_| Tally::default()).collect();
    let mut reference_seconds = 0.0;
    let mut robots = 0;
    let mut servos_total = 0;
    let mut reference_unstable = 0;
    let check = PhysicsSettings::from_spec(&args.check).expect("--check");
    let mut well_posed_robots = 0;
    let mut well_posed_servos = 0;
    while robots < args.genomes {
        let mut g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        for _ in 0..rng.random_range(0..6) {
            let other = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
            g = v.offspring(&g, &other, &mut rng);
        }
        let env = Environment::ALL[rng.random_range(0..4)];
        let plan = develop(&g, env, &Caps::inventory()).expect("valid genome");
        if plan.joints.is_empty() {
            continue;
        }
        robots += 1;
        servos_total += plan.joints.len();
        let scenario = Scenario {
            environment: env,
            ..Scenario::default()
        };
        let start = Instant::now();
        let truth = run(&plan, &scenario, &reference, RunOptions { trace: true });
        reference_seconds += start.elapsed().as_secs_f64();
        if !truth.evaluation.status.is_ok() {
            reference_unstable += 1;
            continue;
        }
        let truth_trace = truth.trace.as_ref().expect("trace");
        let servo_rms = |a: &pulvinus_common::scenario::Trace,
                         b: &pulvinus_common::scenario::Trace,
                         j: usize| {
            let sq: f64 = a
                .steps
                .iter()
                .zip(&b.steps)
                .map(|(x, y)| (x.angles[j] - y.angles[j]).powi(2))
                .sum();
            (sq / a.steps.len().max(1) as f64).sqrt().to_degrees()
        };
        let second = run(&plan, &scenario, &check, RunOptions { trace: true });
        // How far apart the two references are on each servo: the best any
        // setting can be judged to, where it exceeds 1°.
        let spreads: Option<Vec<f64>> = second.evaluation.status.is_ok().then(|| {
            (0..plan.joints.len())
                .map(|j| servo_rms(second.trace.as_ref().expect("trace"), truth_trace, j))
                .collect()
        });
        let well_posed = spreads.as_ref().is_some_and(|s| s.iter().all(|&x| x < 0.1));
        if well_posed {
            well_posed_robots += 1;
            well_posed_servos += plan.joints.len();
        }
        for (tally, settings) in tallies.iter_mut().zip(&settings) {
            let start = Instant::now();
            let got = run(&plan, &scenario, settings, RunOptions { trace: true });
            tally.seconds += start.elapsed().as_secs_f64();
            tally.runs += 1;
            tally.max_gap_mm = tally.max_gap_mm.max(got.max_joint_gap as f64 * 1000.0);
            if !got.evaluation.status.is_ok() {
                tally.unstable += 1;
                continue;
            }
            let trace = got.trace.as_ref().expect("trace");
            for j in 0..plan.joints.len() {
                let rms = servo_rms(trace, truth_trace, j);
                tally.servo_rms_deg.push(rms);
                if let Some(spreads) = &spreads {
                    tally.spread_counted += 1;
                    if rms <= spreads[j].max(1.0) {
                        tally.within_spread += 1;
                    }
                }
                if well_posed {
                    tally.well_posed_rms_deg.push(rms);
                }
            }
            let rel = |a: f64, b: f64| {
                if b.abs() > 1e-9 {
                    (a - b).abs() / b.abs()
                } else {
                    (a - b).abs()
                }
            };
            tally
                .light_rel
                .push(rel(got.evaluation.light, truth.evaluation.light));
            tally
                .energy_rel
                .push(rel(got.evaluation.energy, truth.evaluation.energy));
        }
    }
    println!(
        "{robots} random robots with servos ({servos_total} servos), random environments; reference {}: {:.0} ms per evaluation, {reference_unstable} unstable",
        args.reference,
        1000.0 * reference_seconds / robots as f64
    );
    println!(
        "well-posed (the {} and {} references agree within 0.1° RMS on every servo): {well_posed_robots} robots, {well_posed_servos} servos",
        args.reference, args.check
    );
    println!(
        "{:<24} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9} {:>10} {:>11} {:>11} {:>9} {:>11} {:>11} {:>8}",
        "setting",
        "wp p95°",
        "wp max°",
        "wp ≤1°",
        "rms med°",
        "rms p95°",
        "rms max°",
        "≤1° share",
        "≤1°|spread",
        "gap max mm",
        "unstable",
        "light p95",
        "energy p95",
        "ms/eval"
    );
    for (mut t, name) in tallies.into_iter().zip(&args.candidates) {
        t.servo_rms_deg.sort_by(f64::total_cmp);
        t.well_posed_rms_deg.sort_by(f64::total_cmp);
        let wp_within = t.well_posed_rms_deg.iter().filter(|&&x| x <= 1.0).count() as f64
            / t.well_posed_rms_deg.len().max(1) as f64;
        t.light_rel.sort_by(f64::total_cmp);
        t.energy_rel.sort_by(f64::total_cmp);
        let within = t.servo_rms_deg.iter().filter(|&&x| x <= 1.0).count() as f64
            / t.servo_rms_deg.len().max(1) as f64;
        println!(
            "{:<24} {:>9.3} {:>9.3} {:>9.1}% {:>9.3} {:>9.3} {:>9.3} {:>9.1}% {:>10.1}% {:>11.4} {:>9} {:>10.2}% {:>10.2}% {:>8.2}",
            name,
            percentile(&t.well_posed_rms_deg, 0.95),
            t.well_posed_rms_deg.last().copied().unwrap_or(f64::NAN),
            100.0 * wp_within,
            percentile(&t.servo_rms_deg, 0.5),
            percentile(&t.servo_rms_deg, 0.95),
            t.servo_rms_deg.last().copied().unwrap_or(f64::NAN),
            100.0 * within,
            100.0 * t.within_spread as f64 / t.spread_counted.max(1) as f64,
            t.max_gap_mm,
            t.unstable,
            100.0 * percentile(&t.light_rel, 0.95),
            100.0 * percentile(&t.energy_rel, 0.95),
            1000.0 * t.seconds / t.runs.max(1) as f64,
        );
    }
}
