//! Runs as a user starts them: determinism across thread counts and with
//! the phenotype cache on or off, `kill -9` then `master resume` giving the
//! same evaluations as an undisturbed run, and a run directory that is
//! never overwritten.

use pulvinus_tests::{master, run, run_ok};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// The deterministic columns of evaluations.csv (all but worker, seconds, reason).
fn deterministic(dir: &Path, with_cache_column: bool) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("evaluations.csv")).expect("evaluations.csv");
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| {
            !matches!(**h, "worker" | "seconds" | "reason")
                && (with_cache_column || **h != "cache_hit")
        })
        .map(|(i, _)| i)
        .collect();
    text.lines()
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

fn small_run(out: &Path, extra: &[&str]) {
    run_ok(
        master()
            .args([
                "run",
                "--env",
                "stationary",
                "--evaluations",
                "150",
                "--population",
                "15",
                "--seed",
                "4",
                "--out",
            ])
            .arg(out)
            .args(extra),
    );
}

/// `master resume` by the build that made a run says nothing of its
/// physics; when the run's recorded physics fingerprint is another
/// build's, it warns, naming both, and still resumes.
#[test]
fn a_resume_under_other_physics_warns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    small_run(&out, &["--threads", "1"]);
    let resume = |budget: &str| {
        let output =
            run(master()
                .arg("resume")
                .arg(&out)
                .args(["--evaluations", budget, "--threads", "1"]));
        assert!(output.status.success(), "{output:?}");
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let quiet = resume("165");
    assert!(!quiet.contains("physics fingerprint"), "{quiet}");
    let db = rusqlite::Connection::open(out.join("run.db")).unwrap();
    db.execute(
        "UPDATE meta SET value = 'ab12cd34ef56' WHERE key = 'physics_fingerprint'",
        [],
    )
    .unwrap();
    drop(db);
    let told = resume("180");
    assert!(
        told.contains("physics fingerprint is ab12cd34ef56") && told.contains("other bits"),
        "{told}"
    );
    assert_eq!(deterministic(&out, true).len(), 181, "resumed to 180");
}

#[test]
fn one_thread_or_two_give_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    small_run(&a, &["--threads", "1"]);
    small_run(&b, &["--threads", "2"]);
    let (ra, rb) = (deterministic(&a, true), deterministic(&b, true));
    assert_eq!(ra.len(), 151, "header and 150 evaluations");
    assert_eq!(ra, rb);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "complete");
    assert_eq!(summary["evaluations"], 150);
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["fitness"], summary["best_fitness"]);
    assert!(best["body_plan"]["modules"].is_array() && best["genome"]["states"].is_array());
}

#[test]
fn the_cache_changes_speed_not_results() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("cached"), dir.path().join("uncached"));
    small_run(&a, &[]);
    small_run(&b, &["--no-cache"]);
    assert_eq!(deterministic(&a, false), deterministic(&b, false));
    let hits = |d: &Path| -> u64 {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap())
                .unwrap();
        s["cache_hits"].as_u64().unwrap()
    };
    assert!(hits(&a) > 0, "dormant mutations give cache hits");
    assert_eq!(hits(&b), 0);
}

#[test]
fn kill_nine_then_resume_gives_the_undisturbed_run() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    let args = [
        "run",
        "--env",
        "moving",
        "--evaluations",
        "600",
        "--population",
        "20",
        "--seed",
        "11",
        "--threads",
        "1",
    ];
    run_ok(master().args(args).arg("--out").arg(&whole));

    let mut child = master()
        .args(args)
        .arg("--out")
        .arg(&killed)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once at least two rounds are committed (summary.json is rewritten after each).
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let rounds = std::fs::read_to_string(killed.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["rounds"].as_u64())
            .unwrap_or(0);
        if rounds >= 2 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the run never committed two rounds"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Frozen, it keeps its lock and its PID, and cannot finish before the
    // kill however fast the machine is.
    stop(&child);
    // While it holds the directory, a second master is refused it.
    let second = run(master().arg("resume").arg(&killed).args(["--threads", "1"]));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "a second master ran: {err}");
    assert!(
        err.contains(&format!("is in use by PID {} on ", child.id())),
        "{err}"
    );
    assert!(child.try_wait().unwrap().is_none(), "the first is unharmed");
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // Its lock file stays behind, and blocks nothing (below).
    assert!(killed.join("master.lock").exists());
    let partial = deterministic(&killed, true).len();
    assert!(partial < 601, "killed before the end ({partial} rows)");

    let out = run_ok(master().arg("resume").arg(&killed).args(["--threads", "2"]));
    let _ = out;
    assert_eq!(deterministic(&killed, true), deterministic(&whole, true));
}

/// MAP-Elites as a user runs it: the same evaluations on one thread, on
/// two local worker processes, and when a shorter run is killed with
/// SIGKILL once its first round is committed and resumed with the larger
/// budget on two workers; the announcement says what the grid is, some
/// but not all evaluations enter the archive, and best.json is the
/// fittest evaluation.
#[test]
fn map_elites_runs_alike_on_any_workers_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "run",
        "--strategy",
        "map-elites",
        "--descriptors",
        "panels,movement:6:0.01:10",
        "--evaluations",
        "300",
        "--population",
        "20",
        "--seed",
        "5",
    ];
    let (threads, workers, resumed) = (
        dir.path().join("threads"),
        dir.path().join("workers"),
        dir.path().join("resumed"),
    );
    let said = run(master()
        .args(args)
        .args(["--threads", "1", "--out"])
        .arg(&threads));
    assert!(said.status.success());
    let said = String::from_utf8_lossy(&said.stderr);
    assert!(
        said.contains("with MAP-Elites over 36 cells (panels × movement)"),
        "{said}"
    );
    run_ok(
        master()
            .args(args)
            .args(["--workers", "2", "--out"])
            .arg(&workers),
    );
    assert_eq!(deterministic(&threads, true), deterministic(&workers, true));

    let mut first = args.to_vec();
    first[6] = "140";
    let mut child = master()
        .args(&first)
        .args(["--threads", "1", "--out"])
        .arg(&resumed)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !resumed.join("summary.json").exists() {
        assert!(Instant::now() < deadline, "no round was committed");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    stop(&child);
    let partial = deterministic(&resumed, true).len();
    assert!(partial < 141, "killed before the end ({partial} rows)");
    child.kill().unwrap();
    child.wait().unwrap();
    run_ok(
        master()
            .arg("resume")
            .arg(&resumed)
            .args(["--evaluations", "300", "--workers", "2"]),
    );
    assert_eq!(deterministic(&resumed, true), deterministic(&threads, true));

    // The archive: per cell of (panels, movement bin), the fittest ok row,
    // which is also the run's best overall.
    let text = std::fs::read_to_string(threads.join("evaluations.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let accepted = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(column("accepted")) == Some("1"))
        .count();
    assert!(
        accepted > 10 && accepted < 300,
        "{accepted} entered the archive"
    );
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(threads.join("best.json")).unwrap()).unwrap();
    let top = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(column("fitness"))
                .unwrap()
                .parse::<f64>()
                .unwrap()
        })
        .fold(f64::MIN, f64::max);
    assert_eq!(best["fitness"].as_f64().unwrap(), top);
}

#[test]
fn a_run_directory_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    small_run(&a, &[]);
    let before = std::fs::read(a.join("run.db")).unwrap();
    let out = run(master()
        .args(["run", "--evaluations", "30", "--population", "15", "--out"])
        .arg(&a));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("already holds a run") && err.contains("resume"),
        "{err}"
    );
    assert_eq!(std::fs::read(a.join("run.db")).unwrap(), before);

    // Resuming a finished run changes nothing, and neither does `run
    // --resume-existing` (what services and job scripts use on restart).
    let rows = deterministic(&a, true);
    run_ok(master().arg("resume").arg(&a));
    assert_eq!(deterministic(&a, true), rows);
    small_run(&a, &["--resume-existing"]);
    assert_eq!(deterministic(&a, true), rows);
}

/// `resume --evaluations N` extends a finished run into the run that had N
/// from the start, bit for bit, even when the old budget cut its last
/// round short (100 of population 15: the sixth round after 10 of its 15
/// offspring), and twice over; a budget below what was made is refused
/// before any worker starts, and nothing changes.
#[test]
fn resume_with_more_evaluations_gives_the_run_that_had_them_from_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, grown) = (dir.path().join("whole"), dir.path().join("grown"));
    small_run(&whole, &["--threads", "1"]);
    let short = |out: &Path| {
        let mut cmd = master();
        cmd.args([
            "run",
            "--env",
            "stationary",
            "--evaluations",
            "100",
            "--population",
            "15",
            "--seed",
            "4",
            "--threads",
            "1",
            "--out",
        ])
        .arg(out);
        run_ok(&mut cmd)
    };
    let said = short(&grown);
    assert!(
        said.starts_with("complete: 100 of 100 evaluations"),
        "{said}"
    );
    let before = std::fs::read(grown.join("run.db")).unwrap();
    let refused =
        run(master()
            .arg("resume")
            .arg(&grown)
            .args(["--evaluations", "99", "--workers", "1"]));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("--evaluations 99: the run has made 100 evaluations already"),
        "{stderr}"
    );
    assert!(!stderr.contains("worker"), "{stderr}");
    assert_eq!(std::fs::read(grown.join("run.db")).unwrap(), before);
    for budget in ["112", "150"] {
        let said = run_ok(master().arg("resume").arg(&grown).args([
            "--evaluations",
            budget,
            "--threads",
            "2",
        ]));
        assert!(
            said.starts_with(&format!("complete: {budget} of {budget}")),
            "{said}"
        );
    }
    assert_eq!(deterministic(&grown, true), deterministic(&whole, true));
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let (a, b) = (summary(&whole), summary(&grown));
    for key in [
        "status",
        "evaluations",
        "budget",
        "rounds",
        "best_fitness",
        "best_evaluation",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
    assert_eq!(a["ga"], b["ga"]);
    // Resumed with nothing to add, it stays as it is.
    run_ok(master().arg("resume").arg(&grown).args(["--threads", "1"]));
    assert_eq!(deterministic(&grown, true), deterministic(&whole, true));
}

#[test]
fn a_foreign_database_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("run.db"),
        b"SQLite format 3\0 but then nothing sensible at all",
    )
    .unwrap();
    let out = run(master().arg("resume").arg(dir.path()));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a pulvinus run database"), "{err}");
    assert!(!err.contains("panicked"));
    // Refused before any worker started, as is a directory with no run.
    assert!(!err.contains("worker"), "{err}");
    let empty = tempfile::tempdir().unwrap();
    let out = run(master().arg("resume").arg(empty.path()));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("holds no run (no run.db)"), "{err}");
    assert!(!err.contains("worker"), "{err}");
}

/// Found by review: commands reading a run's best.json rebuilt its robot
/// under the default scenario (a 1-panel run's best developed with 3
/// panels; `evaluate` gave 0.672 against the stored 0.698, silently).
#[test]
fn a_runs_best_robot_is_rebuilt_under_the_runs_own_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("capped");
    run_ok(
        master()
            .args([
                "run",
                "--env",
                "blocked",
                "--max-solar",
                "1",
                "--energy-cost",
                "0.5",
                "--evaluations",
                "72",
                "--population",
                "24",
                "--seed",
                "8",
                "--threads",
                "2",
                "--physics",
                "dt=2.5",
                "--out",
            ])
            .arg(&out),
    );
    let best_path = out.join("best.json");
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&best_path).unwrap()).unwrap();
    let develop = run(master().arg("develop").arg(&best_path).arg("--summary"));
    let summary = String::from_utf8_lossy(&develop.stdout).into_owned();
    assert!(summary.contains("in the blocked environment"), "{summary}");
    let panels: u32 = summary
        .split(", ")
        .find_map(|part| {
            // "1 panel" or "0 panels".
            part.strip_suffix(" panels in the blocked environment\n")
                .or_else(|| part.strip_suffix(" panel in the blocked environment\n"))
        })
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("{summary}"));
    assert!(panels <= 1, "{summary}");
    assert!(String::from_utf8_lossy(&develop.stderr).is_empty());

    let evaluated: serde_json::Value =
        serde_json::from_str(&run_ok(master().arg("evaluate").arg(&best_path))).unwrap();
    assert_eq!(
        evaluated["evaluation"]["fitness"], best["result"]["fitness"],
        "the stored fitness, bit for bit"
    );
    assert_eq!(evaluated["scenario"]["energy_cost"], 0.5);

    let overridden =
        run(master()
            .arg("develop")
            .arg(&best_path)
            .args(["--env", "moving", "--summary"]));
    assert!(
        String::from_utf8_lossy(&overridden.stderr)
            .contains("note: --env moving overrides the blocked environment"),
        "{}",
        String::from_utf8_lossy(&overridden.stderr)
    );

    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, run_ok(master().args(["genome", "random"]))).unwrap();
    let plain = run(master().arg("develop").arg(&bare).arg("--summary"));
    assert!(
        String::from_utf8_lossy(&plain.stderr).contains("is a bare genome"),
        "{}",
        String::from_utf8_lossy(&plain.stderr)
    );
}

/// `master run --body best.json` evolves the controllers of that run's
/// best robot alone: every evaluation is of the same body (its modules,
/// servos and panels, and its best robot developed, equal the body's), in
/// the best.json's own environment and caps, the same on one thread or
/// two; the body's own controller is evaluation 0. A body without servos
/// is refused, naming the file.
#[test]
fn a_fixed_body_evolves_only_its_controllers() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source");
    run_ok(
        master()
            .args([
                "run",
                "--env",
                "blocked",
                "--max-solar",
                "2",
                "--evaluations",
                "120",
                "--population",
                "12",
                "--seed",
                "3",
                "--threads",
                "2",
                "--out",
            ])
            .arg(&source),
    );
    let best = source.join("best.json");
    let body_run = |out: &Path, threads: &str| {
        let output = run(master()
            .args(["run", "--body"])
            .arg(&best)
            .args(["--evaluations", "96", "--population", "16", "--seed", "9"])
            .args(["--threads", threads, "--out"])
            .arg(out));
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let said = body_run(&a, "1");
    assert!(
        said.contains("evolving the controllers of the body in"),
        "{said}"
    );
    assert!(said.contains("in the blocked environment"), "{said}");
    body_run(&b, "2");
    assert_eq!(deterministic(&a, true), deterministic(&b, true));

    let summary = |file: &Path| -> String {
        let out = run_ok(master().arg("develop").arg(file).arg("--summary"));
        out.trim().to_string()
    };
    let body = summary(&best);
    assert_eq!(summary(&a.join("best.json")), body);
    let text = std::fs::read_to_string(a.join("evaluations.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 96);
    let source_best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&best).unwrap()).unwrap();
    let plan = &source_best["body_plan"];
    for row in &rows {
        assert_eq!(row[column("status")], "ok", "{row:?}");
        assert_eq!(
            row[column("modules")].parse::<usize>().unwrap(),
            plan["modules"].as_array().unwrap().len(),
            "{row:?}"
        );
        assert_eq!(
            row[column("servos")].parse::<usize>().unwrap(),
            plan["joints"].as_array().unwrap().len()
        );
        assert_eq!(
            row[column("panels")].parse::<usize>().unwrap(),
            plan["panels"].as_array().unwrap().len()
        );
    }
    // The body as given comes first, and scores as it did in its own run
    // (the same scenario and physics: the defaults of both runs).
    assert_eq!(
        rows[0][column("fitness")].parse::<f64>().unwrap(),
        source_best["fitness"].as_f64().unwrap()
    );
    let fitnesses: std::collections::HashSet<&str> =
        rows.iter().map(|r| r[column("fitness")]).collect();
    assert!(fitnesses.len() > 10, "the controllers vary: {fitnesses:?}");

    let servoless = dir.path().join("servoless.json");
    std::fs::write(
        &servoless,
        r#"{"states":[{"module":"base","rules":[{"face":1,"child":1,"orientation":0}]},{"module":"solar"}]}"#,
    )
    .unwrap();
    let refused = run(master()
        .args(["run", "--body"])
        .arg(&servoless)
        .args(["--evaluations", "20", "--population", "4", "--out"])
        .arg(dir.path().join("never")));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        err.contains("servoless.json") && err.contains("no servo"),
        "{err}"
    );
    assert!(!dir.path().join("never").exists());
}

/// `--layout flowers` gives the genomes a flower state, so robots grow
/// flowers (here the best one does, within the cap of 2), and the run
/// says its layout; a layout without the base first is refused.
#[test]
fn a_layout_with_flowers_grows_flowers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("flowers");
    let said = run(master()
        .args(["run", "--layout", "flowers", "--evaluations", "276"])
        .args([
            "--population",
            "92",
            "--seed",
            "0",
            "--threads",
            "2",
            "--out",
        ])
        .arg(&out));
    assert!(said.status.success());
    assert!(
        String::from_utf8_lossy(&said.stderr)
            .contains("layout base,cube,servo,servo,servo,servo,solar,solar,flower"),
        "{}",
        String::from_utf8_lossy(&said.stderr)
    );
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("best.json")).unwrap()).unwrap();
    let states = best["genome"]["states"].as_array().unwrap();
    assert_eq!(states.len(), 9);
    assert_eq!(states[8]["module"], "flower");
    let flowers = best["body_plan"]["modules"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["kind"] == "flower")
        .count();
    assert!((1..=2).contains(&flowers), "{flowers} flowers");

    let refused = run(master()
        .args(["run", "--layout", "cube,base", "--out"])
        .arg(dir.path().join("never")));
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr)
            .contains("--layout cube,base: the first state (the axiom) must be the base")
    );
}

/// Ctrl-C (SIGINT to the terminal's whole process group) stops a run after
/// its round, quietly: the local workers are not in that group, so none is
/// "lost" or "restarting", and the outcome goes to stdout.
#[test]
fn ctrl_c_stops_a_run_quietly() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let child = master()
        .args([
            "run",
            "--evaluations",
            "100000",
            "--population",
            "20",
            "--workers",
            "2",
            "--out",
        ])
        .arg(&out)
        .process_group(0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_none_or(|v| v["rounds"].as_u64().unwrap_or(0) < 2)
    {
        assert!(Instant::now() < deadline, "no round committed");
        std::thread::sleep(Duration::from_millis(50));
    }
    let group = format!("-{}", child.id());
    run_ok(std::process::Command::new("kill").args(["-INT", "--", &group]));
    let output = child.wait_with_output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(output.status.success(), "{stderr}");
    assert!(stdout.starts_with("stopped: "), "{stdout}");
    assert!(!stderr.contains("WARN"), "{stderr}");
    assert!(!stderr.contains("restarting"), "{stderr}");
}

/// Freezes a process (SIGSTOP): it holds what it holds, and does no more.
fn stop(child: &std::process::Child) {
    let status = std::process::Command::new("kill")
        .args(["-STOP", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill -STOP");
}
