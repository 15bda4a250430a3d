//! The `master` command line as a user meets it: genomes created in one
//! process and developed in another, `--help` that explains, and clear
//! errors for bad input.

use pulvinus_common::{BodyPlan, Genome, ModuleKind};
use pulvinus_tests::{master, run, run_ok};

#[test]
fn random_genome_is_reproducible_and_develops() {
    let a = run_ok(master().args(["genome", "random", "--seed", "42"]));
    let b = run_ok(master().args(["genome", "random", "--seed", "42"]));
    let c = run_ok(master().args(["genome", "random", "--seed", "43"]));
    assert_eq!(a, b, "same seed, same genome");
    assert_ne!(a, c);
    let genome = Genome::from_json(&a).expect("valid genome JSON");
    assert_eq!(genome.states.len(), 8);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.json");
    std::fs::write(&path, &a).unwrap();
    let text = run_ok(
        master()
            .arg("develop")
            .arg(&path)
            .args(["--env", "stationary"]),
    );
    let plan: BodyPlan = serde_json::from_str(&text).expect("body plan JSON");
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    // Modules carry their kind; counts per kind add up.
    let kinds: Vec<&str> = value["modules"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds[0], "base");
    let total: u64 = value["counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(total as usize, kinds.len());
    assert_eq!(plan.count(ModuleKind::Servo) as usize, plan.joints.len());
}

#[test]
fn max_solar_caps_development() {
    let dir = tempfile::tempdir().unwrap();
    // Find a seed whose genome grows more than one panel, then cap it at 1.
    for seed in 0..200u64 {
        let path = dir.path().join(format!("{seed}.json"));
        run_ok(
            master()
                .args(["genome", "random", "--seed", &seed.to_string(), "--out"])
                .arg(&path),
        );
        let plan = |cap: &str| -> BodyPlan {
            serde_json::from_str(&run_ok(master().arg("develop").arg(&path).args([
                "--env",
                "stationary",
                "--max-solar",
                cap,
            ])))
            .unwrap()
        };
        let free = plan("5");
        if free.count(ModuleKind::Solar) > 1 {
            let capped = plan("1");
            assert_eq!(capped.count(ModuleKind::Solar), 1);
            return;
        }
    }
    panic!("no seed in 0..200 grew two panels");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.json");
    std::fs::write(&path, r#"{"states":[{"module":"base","rules":[{"face":7,"child":1,"orientation":0}]},{"module":"cube"}]}"#).unwrap();
    let out = run(master().arg("develop").arg(&path));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("states[0].rules[0].face"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    std::fs::write(&path, r#"{"states":[{"module":"base","rul"#).unwrap();
    let err = String::from_utf8_lossy(&run(master().arg("develop").arg(&path)).stderr).into_owned();
    assert!(err.contains("malformed") && err.contains("line 1"), "{err}");

    let err = String::from_utf8_lossy(
        &run(master().args(["develop", "/nonexistent/genome.json"])).stderr,
    )
    .into_owned();
    assert!(err.contains("/nonexistent/genome.json"), "{err}");

    let out = run(master().args(["genome", "random", "--max-solar", "9"]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("only 5"));

    let out = run(master().args(["develop", "x.json", "--env", "sunny"]));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("stationary, constrained, blocked or moving")
    );
}

/// Found by review: each of these escaped (an endless read, a physics
/// setting run for ever, an 8 TB allocation, a 20 KB echo).
#[test]
fn hostile_inputs_are_refused_cleanly() {
    let refused = |cmd: &mut std::process::Command, says: &str| {
        let out = run(cmd);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "accepted: {err}");
        assert!(err.contains(says), "{err:?} should say {says:?}");
        assert!(!err.contains("panicked") && err.len() < 1000, "{err}");
    };
    refused(master().args(["develop", "/dev/zero"]), "larger than the");

    let dir = tempfile::tempdir().unwrap();
    let genome = dir.path().join("g.json");
    std::fs::write(
        &genome,
        run_ok(master().args(["genome", "random", "--seed", "4"])),
    )
    .unwrap();
    for (spec, says) in [
        ("dt=-1", "physics_dt"),
        ("dt=nan", "physics_dt"),
        ("it=0", "solver_iterations"),
        ("it=100000000", "solver_iterations"),
    ] {
        refused(
            master()
                .arg("evaluate")
                .arg(&genome)
                .args(["--physics", spec]),
            says,
        );
    }

    let grid = "[[group]]\nname='g'\nenvironments=['moving']\nmax_solar=[1]\n";
    let huge = dir.path().join("huge.toml");
    std::fs::write(
        &huge,
        format!("name='x'\nevaluations=10\nseeds=1099511627776\n{grid}"),
    )
    .unwrap();
    let out = dir.path().join("out");
    refused(
        master()
            .arg("experiment")
            .arg(&huge)
            .arg("--out")
            .arg(&out)
            .arg("--dry-run"),
        "a grid may hold at most",
    );
    let deep = dir.path().join("deep.toml");
    std::fs::write(
        &deep,
        format!("name = {}{}", "[".repeat(10_000), "]".repeat(10_000)),
    )
    .unwrap();
    refused(
        master()
            .arg("experiment")
            .arg(&deep)
            .arg("--out")
            .arg(&out)
            .arg("--dry-run"),
        "not a valid experiment: line 1",
    );
}

#[test]
fn help_explains_every_command() {
    let help = run_ok(master().arg("--help"));
    assert!(help.contains("genome") && help.contains("develop"));
    let help = run_ok(master().args(["genome", "random", "--help"]));
    for flag in ["--seed", "--max-solar", "--env", "--out"] {
        assert!(help.contains(flag), "{flag} missing from:\n{help}");
    }
}

#[test]
fn health_of_no_master_fails_naming_the_url() {
    let out = run(master().args([
        "health",
        "--url",
        "http://127.0.0.1:1",
        "--timeout-seconds",
        "3",
    ]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no master answering at http://127.0.0.1:1"),
        "{err}"
    );
}

/// A budget that cannot evaluate the initial population (0, or below the
/// population) is refused before any worker starts, naming both numbers;
/// an experiment file with one is refused the same way.
#[test]
fn a_budget_below_the_population_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    for (evaluations, population) in [("0", "92"), ("50", "92"), ("11", "12")] {
        let out_dir = dir.path().join(format!("run-{evaluations}"));
        let out = run(master()
            .args([
                "run",
                "--evaluations",
                evaluations,
                "--population",
                population,
            ])
            .arg("--out")
            .arg(&out_dir));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{stderr}");
        assert!(
            stderr.contains(&format!(
                "a budget of {evaluations} evaluations is less than the population of {population}"
            )),
            "{stderr}"
        );
        // Refused before the run began: no worker said a word, and
        // nothing was written.
        assert!(!stderr.contains("worker"), "{stderr}");
        assert!(!out_dir.exists(), "{}", out_dir.display());
    }
    let file = dir.path().join("small.toml");
    std::fs::write(
        &file,
        "name='x'\nevaluations=10\nseeds=1\n[[group]]\nname='g'\nenvironments=['moving']\nmax_solar=[1]\n",
    )
    .unwrap();
    let out = run(master()
        .arg("experiment")
        .arg(&file)
        .arg("--out")
        .arg(dir.path().join("grid")));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("evaluations = 10 is less than population = 92"),
        "{stderr}"
    );
}

/// A log that goes to a file or a pipe is plain text (no colour codes),
/// and counts take their noun's number ("1 worker", "1 panel").
#[test]
fn redirected_logs_are_plain_text_and_counts_read_right() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(master()
        .args([
            "run",
            "--evaluations",
            "12",
            "--population",
            "12",
            "--workers",
            "1",
            "--max-solar",
            "1",
        ])
        .arg("--out")
        .arg(dir.path().join("run")));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // It said what it was about to do, before anything else.
    assert!(
        stderr.lines().next().is_some_and(|l| l.starts_with(
            "starting a run of 12 evaluations (population 12, seed 0) in the moving environment, up to 1 panel, energy cost 0, 5 s episodes, on 1 local worker"
        )),
        "{stderr}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "colour codes in a piped log:\n{stderr}"
    );
    // A second run into the same directory is refused before any worker
    // starts.
    let again = run(master()
        .args(["run", "--evaluations", "12", "--population", "12"])
        .arg("--out")
        .arg(dir.path().join("run")));
    let refused = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success());
    assert!(refused.contains("already holds a run"), "{refused}");
    assert!(!refused.contains("worker"), "{refused}");
    assert!(
        stderr.contains("1 worker,") || stderr.contains("1 worker "),
        "{stderr}"
    );
    assert!(!stderr.contains("1 workers"), "{stderr}");
    let developed = run_ok(
        master()
            .arg("develop")
            .arg(dir.path().join("run/best.json"))
            .arg("--summary"),
    );
    assert!(
        !developed.contains(" 1 panels") && !developed.contains(" 1 servos"),
        "{developed}"
    );
}

/// A master address without a scheme is refused at once with what to
/// write instead, not retried for a minute as a "lost" connection; and an
/// error's causes are printed once each.
#[test]
fn a_master_address_without_a_scheme_is_refused_at_once() {
    // (The binary is built first: the clock times the worker alone.)
    let worker = pulvinus_tests::binary("worker");
    let started = std::time::Instant::now();
    let out = run(std::process::Command::new(&worker).args([
        "--master",
        "127.0.0.1:59999",
        "--retry-seconds",
        "60",
    ]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        started.elapsed().as_secs() < 30,
        "took {:?}",
        started.elapsed()
    );
    assert!(
        stderr.contains("has no scheme: write http://127.0.0.1:59999"),
        "{stderr}"
    );
    assert!(!stderr.contains("lost"), "{stderr}");
    // Never connected: the retries say so.
    let out = run(std::process::Command::new(&worker).args([
        "--master",
        "http://127.0.0.1:9",
        "--retry-seconds",
        "1",
    ]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("cannot reach http://127.0.0.1:9"),
        "{stderr}"
    );
    assert!(!stderr.contains("lost"), "{stderr}");
    for line in stderr.lines() {
        let parts: Vec<&str> = line.split(": ").collect();
        for (i, p) in parts.iter().enumerate() {
            assert!(
                p.len() < 12 || !parts[i + 1..].contains(p),
                "{p:?} twice in {line:?}"
            );
        }
    }
}

/// A listing piped into a reader that has stopped reading (`master
/// experiment --dry-run | head`) ends quietly and successfully, as Unix
/// tools do, instead of panicking on the closed pipe.
#[test]
fn a_closed_pipe_ends_a_listing_quietly() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let paper =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/experiments/paper.toml");
    let dir = tempfile::tempdir().unwrap();
    let out = run(master()
        .arg("experiment")
        .arg(&paper)
        .arg("--out")
        .arg(dir.path())
        .arg("--dry-run")
        .stdout(writer));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!stderr.contains("error"), "{stderr}");
}

/// `scan` only reads the bus: it takes no --max-speed (it had one that did
/// nothing), while replay, which moves servos, does.
#[test]
fn only_commands_that_move_servos_take_a_speed_limit() {
    let hardware = || std::process::Command::new(pulvinus_tests::binary("hardware-worker"));
    let scan = run(hardware().args(["scan", "--port", "/nonexistent", "--max-speed", "10"]));
    let stderr = String::from_utf8_lossy(&scan.stderr);
    assert!(!scan.status.success());
    assert!(stderr.contains("--max-speed"), "{stderr}");
    let help = run_ok(hardware().args(["replay", "--help"]));
    assert!(
        help.contains("--max-speed") && help.contains("--episode "),
        "{help}"
    );
    let help = run_ok(hardware().args(["scan", "--help"]));
    assert!(!help.contains("--max-speed"), "{help}");
}

/// The episode length and the GA's rates are flags: they are announced,
/// reach the run (a stored episode of 1 s; other rates give another run),
/// and a rate that is not a probability is refused before anything starts.
#[test]
fn the_episode_and_the_ga_rates_are_flags() {
    let dir = tempfile::tempdir().unwrap();
    let small = |name: &str, extra: &[&str]| {
        let out = run(master()
            .args([
                "run",
                "--evaluations",
                "24",
                "--population",
                "12",
                "--threads",
                "1",
                "--env",
                "stationary",
            ])
            .args(extra)
            .arg("--out")
            .arg(dir.path().join(name)));
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (ok, stderr) = small("paper", &["--episode", "1"]);
    assert!(ok, "{stderr}");
    assert!(stderr.contains("1 s episodes, on 1 thread"), "{stderr}");
    let (ok, stderr) = small(
        "rated",
        &[
            "--episode",
            "1",
            "--morphology-rate",
            "0.5",
            "--nudge",
            "0.1",
        ],
    );
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("rates: morphology 0.5, control 0.1, crossover 0.2, nudge 0.1"),
        "{stderr}"
    );
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("rated/best.json")).unwrap())
            .unwrap();
    assert_eq!(best["scenario"]["episode_seconds"], 1.0, "{best}");
    let csv = |name: &str| {
        std::fs::read_to_string(dir.path().join(name).join("evaluations.csv")).unwrap()
    };
    let genomes = |text: String| -> Vec<String> {
        // The offspring's fitness columns: other rates breed other robots.
        text.lines()
            .skip(13)
            .map(|l| l.split(',').nth(8).unwrap().to_string())
            .collect()
    };
    assert_ne!(genomes(csv("paper")), genomes(csv("rated")));
    for (flag, value, says) in [
        (
            "--crossover-rate",
            "1.5",
            "crossover_rate is 1.5; expected a probability",
        ),
        ("--episode", "0", "episode_seconds is 0"),
    ] {
        let (ok, stderr) = small(&format!("bad{flag}"), &[flag, value]);
        assert!(!ok);
        assert!(stderr.contains(says), "{stderr}");
        assert!(!dir.path().join(format!("bad{flag}")).exists());
    }
}
