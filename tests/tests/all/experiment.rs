//! Experiment grids as a user runs them: every cell a run directory, a
//! second invocation resumes instead of starting over, and a grid killed
//! midway finishes with the same results as an undisturbed one.

use pulvinus_tests::{master, run_ok};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

const GRID: &str = r#"
name = "tiny"
evaluations = 48
population = 12
seeds = 2

[[group]]
name = "environments"
environments = ["stationary", "blocked"]
max_solar = [1]

[[group]]
name = "energy"
environments = ["stationary"]
max_solar = [1]
energy_cost = [0.0, 2.0]
"#;

fn cell_rows(dir: &Path) -> Vec<String> {
    pulvinus_tests::deterministic_rows(dir)
}

fn cells(out: &Path) -> Vec<std::path::PathBuf> {
    let mut dirs: Vec<_> = std::fs::read_dir(out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .flat_map(|c| {
            std::fs::read_dir(c.path())
                .unwrap()
                .filter_map(|e| e.ok())
                .map(|e| e.path())
        })
        .collect();
    dirs.sort();
    dirs
}

/// A grid as a user runs it, step by step: the cells it lists (the shared
/// cell once), all run; a second invocation that changes nothing; one cell
/// alone by its index; and a grid killed midway that, run again, finishes
/// as the undisturbed one. Long because each step checks what the one
/// before left.
#[test]
fn a_grid_runs_every_cell_once_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, GRID).unwrap();
    let listed = run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--dry-run", "--out"])
            .arg(dir.path().join("x")),
    );
    // stationary and blocked at cost 0, stationary at cost 2 (stationary cost 0 is shared): 3 conditions × 2 seeds.
    assert_eq!(listed.lines().count(), 6, "{listed}");
    assert!(listed.contains("stationary-solar1-cost2/seed-1"));

    let whole = dir.path().join("whole");
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--threads", "2", "--out"])
            .arg(&whole),
    );
    let done = cells(&whole);
    assert_eq!(done.len(), 6);
    for cell in &done {
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(cell.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["status"], "complete", "{}", cell.display());
        assert_eq!(cell_rows(cell).len(), 49);
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("experiment.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["cells"].as_array().unwrap().len(), 6);

    // Running it again changes nothing.
    let before: Vec<Vec<String>> = done.iter().map(|c| cell_rows(c)).collect();
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--threads", "2", "--out"])
            .arg(&whole),
    );
    assert_eq!(
        done.iter().map(|c| cell_rows(c)).collect::<Vec<_>>(),
        before
    );

    // One cell alone (as a SLURM array task runs it), by its --dry-run index.
    let single = dir.path().join("single");
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--threads", "2", "--cell", "4", "--out"])
            .arg(&single),
    );
    let only = cells(&single);
    assert_eq!(only.len(), 1);
    let listed_4 = listed.lines().nth(4).unwrap();
    assert!(listed_4.ends_with(only[0].strip_prefix(&single).unwrap().to_str().unwrap()));
    let twin = done
        .iter()
        .find(|c| c.ends_with(only[0].strip_prefix(&single).unwrap()));
    assert_eq!(cell_rows(&only[0]), cell_rows(twin.unwrap()));
    let beyond = master()
        .arg("experiment")
        .arg(&file)
        .args(["--threads", "1", "--cell", "6", "--out"])
        .arg(&single)
        .output()
        .unwrap();
    assert!(!beyond.status.success());
    assert!(String::from_utf8_lossy(&beyond.stderr).contains("cells 0..=5"));

    // Kill a second grid once its third cell has started, then run it
    // again. Its one worker takes at least 20 ms an evaluation, so the
    // grid's 288 take 5.8 s however fast the machine is: the kill lands
    // mid-grid.
    let killed = dir.path().join("killed");
    let mut child = master()
        .arg("experiment")
        .arg(&file)
        .args(["--workers", "1", "--out"])
        .arg(&killed)
        .env("PULVINUS_FAULT_DELAY_MS", "20")
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !killed.exists() || cells(&killed).len() < 3 {
        assert!(
            Instant::now() < deadline,
            "the grid never started its third cell"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the grid ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let finished = cells(&killed)
        .iter()
        .filter(|c| {
            std::fs::read_to_string(c.join("summary.json"))
                .is_ok_and(|t| t.contains("\"complete\""))
        })
        .count();
    assert!(finished < 6, "killed mid-grid ({finished} cells complete)");
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--workers", "2", "--out"])
            .arg(&killed),
    );
    let resumed = cells(&killed);
    assert_eq!(resumed.len(), 6);
    for (a, b) in done.iter().zip(&resumed) {
        assert_eq!(a.file_name(), b.file_name());
        assert_eq!(cell_rows(a), cell_rows(b), "{}", b.display());
    }
}

#[test]
fn a_bad_experiment_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, GRID.replace("max_solar = [1]", "max_solar = [7]")).unwrap();
    let out = master()
        .arg("experiment")
        .arg(&file)
        .args(["--dry-run", "--out", "x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("max_solar 7") && err.contains("bad.toml"),
        "{err}"
    );
}

/// A grid's directory remembers its grid: a changed budget is refused with
/// the difference listed, and nothing is reported complete under it; new
/// cells are refused until --add-cells asks for them; and a cell whose own
/// stored run has other settings than the file (a directory written before
/// the grid was remembered) is refused naming the setting. All before a
/// worker starts. Long because it is the list of changes a grid must
/// refuse, each tried in turn on the same directory.
#[test]
fn a_changed_experiment_file_is_refused_with_its_differences() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("one.toml");
    let grid = |evaluations: u32, seeds: u32, extra: &str| {
        format!(
            "name = \"one\"\nevaluations = {evaluations}\npopulation = 12\nseeds = {seeds}\nepisode = 1.0\n{extra}\n[[group]]\nname = \"g\"\nenvironments = [\"stationary\"]\nmax_solar = [1]\n"
        )
    };
    let out = dir.path().join("out");
    let experiment = |extra: &[&str]| {
        let mut cmd = master();
        cmd.arg("experiment")
            .arg(&file)
            .args(["--workers", "1", "--out"])
            .arg(&out)
            .args(extra);
        pulvinus_tests::run(&mut cmd)
    };
    std::fs::write(&file, grid(24, 1, "")).unwrap();
    let first = experiment(&[]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let cell = out.join("stationary-solar1-cost0/seed-0");
    let rows = cell_rows(&cell);
    assert_eq!(rows.len(), 25);
    // The episode key reached the cell's run.
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cell.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["scenario"]["episode_seconds"], 1.0, "{best}");

    std::fs::write(&file, grid(36, 1, "")).unwrap();
    let changed = experiment(&[]);
    let stderr = String::from_utf8_lossy(&changed.stderr);
    assert!(!changed.status.success(), "{stderr}");
    assert!(
        stderr.contains("evaluations: 24 in the directory, 36 in the file"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("worker") && !stderr.contains("complete"),
        "{stderr}"
    );
    assert_eq!(cell_rows(&cell), rows);

    std::fs::write(&file, grid(24, 2, "")).unwrap();
    let more = experiment(&[]);
    let stderr = String::from_utf8_lossy(&more.stderr);
    assert!(!more.status.success(), "{stderr}");
    assert!(
        stderr.contains(
            "1 cell (stationary-solar1-cost0/seed-1) of the file is new (--add-cells adds them)"
        ),
        "{stderr}"
    );
    let added = experiment(&["--add-cells"]);
    assert!(
        added.status.success(),
        "{}",
        String::from_utf8_lossy(&added.stderr)
    );
    assert_eq!(
        cell_rows(&out.join("stationary-solar1-cost0/seed-1")).len(),
        25
    );
    assert_eq!(cell_rows(&cell), rows);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("experiment.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["cells"].as_array().unwrap().len(), 2);
    assert_eq!(manifest["episode"], 1.0);

    // Without the manifest, each cell's own run is checked.
    std::fs::remove_file(out.join("experiment.json")).unwrap();
    std::fs::write(&file, grid(24, 2, "morphology_rate = 0.3")).unwrap();
    let rated = experiment(&[]);
    let stderr = String::from_utf8_lossy(&rated.stderr);
    assert!(!rated.status.success(), "{stderr}");
    assert!(
        stderr.contains("seed-0 was run with other settings")
            && stderr.contains("morphology_rate: 0.15 in its run, 0.3 in the file"),
        "{stderr}"
    );
    std::fs::write(&file, grid(24, 2, "crossover_rate = 1.5")).unwrap();
    let bad = experiment(&[]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        stderr.contains("crossover_rate is 1.5; expected a probability"),
        "{stderr}"
    );
}

/// `--concurrent-cells`: cells run at once over one worker pool, each the
/// same run as when the cells run in turn.
#[test]
fn cells_at_once_over_one_pool_are_the_cells_run_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, GRID).unwrap();
    let (in_turn, at_once) = (dir.path().join("in-turn"), dir.path().join("at-once"));
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--threads", "2", "--out"])
            .arg(&in_turn),
    );
    let out = master()
        .arg("experiment")
        .arg(&file)
        .args(["--workers", "3", "--concurrent-cells", "4", "--out"])
        .arg(&at_once)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    // Four cells began before the first ended.
    let before_first_end = log
        .lines()
        .take_while(|l| !l.contains(": complete ("))
        .filter(|l| l.contains("run started"))
        .count();
    assert_eq!(before_first_end, 4, "{log}");
    let (a, b) = (cells(&in_turn), cells(&at_once));
    assert_eq!(a.len(), 6);
    assert_eq!(b.len(), 6);
    for (a, b) in a.iter().zip(&b) {
        assert_eq!(a.file_name(), b.file_name());
        assert_eq!(cell_rows(a), cell_rows(b), "{}", b.display());
    }
    // The default, auto: 13 one-slot workers outnumber a round of 12, so
    // more cells start as the workers connect; the runs are the same.
    let auto = dir.path().join("auto");
    let out = master()
        .arg("experiment")
        .arg(&file)
        .args(["--workers", "13", "--out"])
        .arg(&auto)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("running more cells at once"), "{log}");
    for (a, b) in cells(&in_turn).iter().zip(&cells(&auto)) {
        assert_eq!(cell_rows(a), cell_rows(b), "{}", b.display());
    }
    let zero = master()
        .arg("experiment")
        .arg(&file)
        .args(["--threads", "1", "--concurrent-cells", "0", "--out"])
        .arg(dir.path().join("zero"))
        .output()
        .unwrap();
    assert!(!zero.status.success());
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--concurrent-cells"));
    assert!(
        String::from_utf8_lossy(&zero.stderr)
            .contains("expected a number of cells (at least 1) or auto")
    );
}
