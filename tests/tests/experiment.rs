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
    std::fs::read_to_string(dir.join("evaluations.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(16).collect::<Vec<_>>().join(","))
        .collect()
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

    // Kill a second grid once its third cell has started, then run it again.
    let killed = dir.path().join("killed");
    let mut child = master()
        .arg("experiment")
        .arg(&file)
        .args(["--threads", "1", "--out"])
        .arg(&killed)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !killed.exists() || cells(&killed).len() < 3 {
        assert!(Instant::now() < deadline);
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    child.wait().unwrap();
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
