//! What the distribution costs: the same GA run (no phenotype cache, so
//! every evaluation is simulated) with evaluations on 2 worker processes
//! over gRPC, and on 2 threads of the master; their evaluations/s ratio is
//! the distribution overhead (target ≥ 0.95). With `--paper`, also one
//! paper-length run (46 000 evaluations, cache on) on 2 local workers: its
//! wall time and cache hit rate.
//!
//! `cargo bench -p pulvinus-master --bench distribution -- [--evaluations N] [--reps R] [--paper]`
//! (defaults: 7 pairs of 1 380-evaluation runs).

use std::path::Path;
use std::process::Command;

mod support;
use support::arg;

fn run(dir: &Path, evaluations: u64, extra: &[&str]) -> serde_json::Value {
    let _ = std::fs::remove_dir_all(dir);
    let status = Command::new(env!("CARGO_BIN_EXE_master"))
        .args([
            "run",
            "--seed",
            "1",
            "--evaluations",
            &evaluations.to_string(),
            "--out",
        ])
        .arg(dir)
        .args(extra)
        .env("RUST_LOG", "warn")
        .status()
        .expect("running master");
    assert!(status.success(), "master run failed");
    let mut summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("json");
    // How busy the two evaluation slots were: the evaluation seconds each
    // task reported, over 2 × the wall time.
    let busy = pulvinus_master::store::RunStore::open(dir)
        .and_then(|store| store.evaluation_seconds())
        .expect("the run's evaluation seconds");
    let wall = summary["wall_seconds"].as_f64().unwrap();
    summary["busy_share"] = (busy / (2.0 * wall)).into();
    summary["evaluation_seconds"] = busy.into();
    summary
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let evaluations = arg("--evaluations", 1380);
    let reps = arg("--reps", 7) as usize;
    let paper = std::env::args().any(|a| a == "--paper");
    let base = std::env::temp_dir().join(format!("pulvinus-distribution-{}", std::process::id()));
    let (mut workers, mut threads, mut ratios) = (vec![], vec![], vec![]);
    let (mut busy_w, mut busy_t, mut cost) = (vec![], vec![], vec![]);
    for rep in 0..reps {
        // Back to back, in alternating order, so a slow spell of the shared
        // machine falls on both sides of the pairs alike.
        let workers_run = || {
            run(
                &base.join("workers"),
                evaluations,
                &["--workers", "2", "--no-cache"],
            )
        };
        let threads_run = || {
            run(
                &base.join("threads"),
                evaluations,
                &["--threads", "2", "--no-cache"],
            )
        };
        let (w, t) = if rep % 2 == 0 {
            let w = workers_run();
            (w, threads_run())
        } else {
            let t = threads_run();
            (workers_run(), t)
        };
        let (rw, rt) = (
            w["evaluations_per_second"].as_f64().unwrap(),
            t["evaluations_per_second"].as_f64().unwrap(),
        );
        workers.push(rw);
        threads.push(rt);
        ratios.push(rw / rt);
        busy_w.push(w["busy_share"].as_f64().unwrap());
        busy_t.push(t["busy_share"].as_f64().unwrap());
        cost.push(
            w["evaluation_seconds"].as_f64().unwrap() / t["evaluation_seconds"].as_f64().unwrap(),
        );
    }
    let (w, t) = (median(workers.clone()), median(threads.clone()));
    println!("{evaluations}-evaluation run, cache off, median of {reps}:");
    println!("  2 worker processes over gRPC: {w:.1} evaluations/s  {workers:.1?}");
    println!("  2 threads in the master:      {t:.1} evaluations/s  {threads:.1?}");
    println!(
        "  distribution overhead ratio (workers ÷ threads): {:.3} (ratio of medians); {:.3} (median of the {reps} back-to-back pairs {ratios:.3?})",
        w / t,
        median(ratios.clone())
    );
    println!(
        "  where it goes: slots busy {:.1} % (workers) vs {:.1} % (threads); evaluation seconds per task, workers ÷ threads: {:.3}",
        100.0 * median(busy_w),
        100.0 * median(busy_t),
        median(cost)
    );
    if paper {
        let p = run(&base.join("paper"), 46_000, &["--workers", "2"]);
        let seconds = p["wall_seconds"].as_f64().unwrap();
        let hits = p["cache_hits"].as_u64().unwrap();
        println!(
            "paper-length run (46 000 evaluations, moving light, 2 local workers): {:.0} s wall ({:.1} min), best fitness {:.4}, {hits} cache hits ({:.1} %)",
            seconds,
            seconds / 60.0,
            p["best_fitness"].as_f64().unwrap(),
            100.0 * hits as f64 / 46_000.0
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}
