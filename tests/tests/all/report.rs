//! What people look at, as they make it: a grid's report (HTML, SVG, PNG,
//! CSV), robot pictures, URDF and build sheets from the command line.

use pulvinus_tests::{master, run, run_ok};
use std::path::Path;

const GRID: &str = r#"
name = "tiny"
evaluations = 48
population = 12
seeds = 3

[[group]]
name = "environments"
environments = ["stationary", "blocked"]
max_solar = [1]

[[group]]
name = "energy"
environments = ["moving"]
max_solar = [1, 5]
energy_cost = [0.0, 8.0]
"#;

/// Rows of a CSV file (header skipped), honouring quoted fields.
fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|line| {
            let (mut fields, mut field, mut quoted) = (vec![], String::new(), false);
            for c in line.chars() {
                match c {
                    '"' => quoted = !quoted,
                    ',' if !quoted => fields.push(std::mem::take(&mut field)),
                    c => field.push(c),
                }
            }
            fields.push(field);
            fields
        })
        .collect()
}

#[test]
fn a_grid_report_is_self_contained_with_figures_tables_and_robots() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, GRID).unwrap();
    let grid = dir.path().join("grid");
    run_ok(
        master()
            .arg("experiment")
            .arg(&file)
            .args(["--threads", "2", "--out"])
            .arg(&grid),
    );
    let out = dir.path().join("report");
    run_ok(master().arg("report").arg(&grid).arg("--out").arg(&out));

    // 6 conditions × 3 seeds.
    let finals = csv_rows(&out.join("final.csv"));
    assert_eq!(finals.len(), 18);
    assert!(finals.iter().all(|r| r[4] == "true"), "every run complete");
    // Each row ends with its condition's label, search and flowers.
    assert!(
        finals
            .iter()
            .all(|r| r[7].contains(&r[8]) && r[9] == "ga" && r[10] == "false"),
        "{finals:?}"
    );
    // The paper's comparisons that this grid allows: cost 0 vs 8 for 1 and
    // 5 panels, 1 vs 5 panels at cost 0 and 8, stationary vs blocked.
    let tests = csv_rows(&out.join("mann_whitney.csv"));
    let names: Vec<&str> = tests.iter().map(|r| r[0].as_str()).collect();
    for wanted in [
        "cost 0 vs cost 8, ≤1 panel(s)",
        "cost 0 vs cost 8, ≤5 panel(s)",
        "≤1 vs ≤5 panels, cost 0",
        "≤1 vs ≤5 panels, cost 8",
        "stationary vs blocked, ≤1 panel(s), cost 0",
    ] {
        assert!(names.contains(&wanted), "{wanted} in {names:?}");
    }
    // Columns: … u, p, p_holm, method, direction, paper_direction, paper_p.
    let header = std::fs::read_to_string(out.join("mann_whitney.csv")).unwrap();
    assert!(header.starts_with(
        "comparison,measure,a,b,n_a,n_b,median_a,median_b,u,p,p_holm,method,direction,paper_direction,paper_p\n"
    ));
    let raw: Vec<f64> = tests.iter().map(|r| r[9].parse().unwrap()).collect();
    let holm: Vec<f64> = tests.iter().map(|r| r[10].parse().unwrap()).collect();
    for (p, h) in raw.iter().zip(&holm) {
        assert!((0.0..=1.0).contains(p) && (0.0..=1.0).contains(h));
        assert!(h >= p, "Holm's p is never below the raw p");
    }
    // Holm over the family: the smallest p times the number of tests.
    let (smallest, at) = raw
        .iter()
        .enumerate()
        .map(|(i, p)| (*p, i))
        .fold((f64::MAX, 0), |a, b| if b.0 < a.0 { b } else { a });
    let m = raw.len() as f64;
    assert!((holm[at] - (smallest * m).min(1.0)).abs() < 1e-12);
    let paper = tests
        .iter()
        .find(|r| r[0].contains("cost 0 vs cost 8, ≤1"))
        .unwrap();
    assert_eq!(paper[13], "cost 0 > cost 8", "the paper's direction");
    assert_eq!(paper.last().unwrap(), "0.0000779");
    let caps = tests
        .iter()
        .find(|r| r[0] == "≤1 vs ≤5 panels, cost 0")
        .unwrap();
    assert_eq!(caps[13], "≤1 > ≤5");

    // The page: inline figures, robots, the table; nothing fetched from outside.
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.matches("<svg").count() >= 6,
        "figures and robots inline"
    );
    assert!(html.contains("Mann–Whitney"));
    let external = html
        .match_indices("http")
        .filter(|(i, _)| !html[*i..].starts_with("http://www.w3.org/2000/svg"))
        .count();
    assert_eq!(external, 0, "self-contained");
    // In a real browser at a phone's width nothing sticks out sideways.
    assert!(html.contains("name=\"viewport\""));
    // It logs nothing to the console (browser::dom checks).
    let dom = crate::browser::dom(
        &crate::browser::file_url(&out.join("index.html"), ""),
        (400, 800),
    );
    assert!(dom.contains("data-fits=\"true\""), "the page fits 400 px");
    // The box plot shows every seed's robot as a dot: the moving light's
    // 2 caps × 2 costs × 3 seeds.
    let boxes = std::fs::read_to_string(out.join("movement-by-cost.svg")).unwrap();
    assert_eq!(boxes.matches("<circle").count(), 12, "a dot per run");
    for stem in [
        "fitness-costs-solar1",
        "fitness-environments-solar1",
        "movement-by-cost",
        "robot-moving-solar5-cost0",
    ] {
        let png = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{stem}.png");
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}.svg");
    }

    // docs/findings.md's tables from this report: every U and p of the
    // movement tests recomputed with SciPy from final.csv (the script
    // exits non-zero on any disagreement).
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/findings.py");
    let tables = run_ok(
        std::process::Command::new("python3")
            .arg(&script)
            .arg("--findings")
            .arg(&out)
            .arg("--sweep")
            .arg(&out)
            .arg("--environments")
            .arg(&out),
    );
    assert!(
        tables.contains("| cost 0 vs cost 8, ≤1 panel(s) | 3 + 3 |"),
        "{tables}"
    );
    assert!(tables.contains(": 4 of 4 agree."), "{tables}");
    assert!(tables.contains("| 8 | "), "the sweep's table: {tables}");
    assert!(tables.contains("| stationary | 3 | "), "{tables}");

    // No runs: a clear error.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let failed = run(master().arg("report").arg(&empty).arg("--out").arg(&out));
    assert!(!failed.status.success());
    assert!(String::from_utf8_lossy(&failed.stderr).contains("no run directories"));
}

/// A random genome (seed 4: servos and panels) written to DIR/g.json.
fn random_genome(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("g.json");
    let text = run_ok(master().args(["genome", "random", "--seed", "4"]));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn render_urdf_and_build_sheet_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let genome = random_genome(dir.path());
    for name in ["robot.svg", "robot.png"] {
        let path = dir.path().join("pictures").join(name);
        run_ok(master().arg("render").arg(&genome).arg("-o").arg(&path));
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"<svg") || &bytes[1..4] == b"PNG");
    }
    let bad = run(master()
        .arg("render")
        .arg(&genome)
        .arg("-o")
        .arg(dir.path().join("robot.gif")));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("give a .svg or .png file"));
    // --at poses the robot where its episode has it: not as developed.
    let posed = dir.path().join("posed.svg");
    run_ok(
        master()
            .arg("render")
            .arg(&genome)
            .args(["--at", "2.5", "-o"])
            .arg(&posed),
    );
    let rest = std::fs::read(dir.path().join("pictures/robot.svg")).unwrap();
    assert_ne!(std::fs::read(&posed).unwrap(), rest);
    let late = run(master()
        .arg("render")
        .arg(&genome)
        .args(["--at", "9", "-o"])
        .arg(&posed));
    assert!(
        String::from_utf8_lossy(&late.stderr)
            .contains("--at 9: expected a time from 0 to the episode's 5 s")
    );

    let urdf = dir.path().join("robot.urdf");
    run_ok(
        master()
            .arg("export-urdf")
            .arg(&genome)
            .arg("-o")
            .arg(&urdf),
    );
    let text = std::fs::read_to_string(&urdf).unwrap();
    assert!(text.contains("<robot name=\"g\">") && text.contains("type=\"revolute\""));

    let sheet = dir.path().join("sheet/robot.md");
    run_ok(
        master()
            .arg("build-sheet")
            .arg(&genome)
            .arg("-o")
            .arg(&sheet),
    );
    let md = std::fs::read_to_string(&sheet).unwrap();
    assert!(
        md.contains("## Bill of modules")
            && md.contains("![The finished robot, each module's number on it](robot.svg)"),
        "{md}"
    );
    // Every picture the sheet shows is beside it and is SVG: the robot,
    // one per assembly step, one per module kind's faces.
    let shown: Vec<&str> = md
        .lines()
        .filter_map(|l| l.trim().split("](").nth(1))
        .map(|rest| rest.trim_end_matches(')'))
        .collect();
    let steps = md.lines().filter(|l| l.starts_with("1. Module ")).count();
    assert_eq!(shown.iter().filter(|p| p.contains("-step-")).count(), steps);
    assert!(shown.iter().any(|p| p.ends_with("-faces-base.svg")));
    for picture in shown {
        let svg = std::fs::read_to_string(dir.path().join("sheet").join(picture)).unwrap();
        assert!(roxmltree::Document::parse(&svg).is_ok(), "{picture}");
    }
}

#[test]
fn an_exported_urdf_loads_and_steps_in_mujoco() {
    let mujoco = std::process::Command::new("python3")
        .args(["-c", "import mujoco"])
        .output();
    assert!(
        mujoco.is_ok_and(|o| o.status.success()),
        "MuJoCo's Python package is not installed: run deploy/ci/install-test-deps.sh"
    );
    let dir = tempfile::tempdir().unwrap();
    let genome = random_genome(dir.path());
    let plan: serde_json::Value =
        serde_json::from_str(&run_ok(master().arg("develop").arg(&genome))).unwrap();
    let urdf = dir.path().join("robot.urdf");
    run_ok(
        master()
            .arg("export-urdf")
            .arg(&genome)
            .arg("-o")
            .arg(&urdf),
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/mujoco_urdf_check.py");
    let seen: serde_json::Value = serde_json::from_str(&run_ok(
        std::process::Command::new("python3").arg(script).arg(&urdf),
    ))
    .unwrap();
    let joints = plan["joints"].as_array().unwrap();
    assert_eq!(seen["joints"].as_array().unwrap().len(), joints.len());
    for r in seen["ranges"].as_array().unwrap() {
        let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        assert!(
            (lo + std::f64::consts::FRAC_PI_2).abs() < 1e-9
                && (hi - lo - std::f64::consts::PI).abs() < 1e-9
        );
    }
    let shapes = plan["shapes"].as_array().unwrap();
    assert_eq!(
        seen["geoms"].as_u64().unwrap() as usize,
        shapes.len(),
        "one collision box per box"
    );
    let moving: f64 = shapes
        .iter()
        .filter(|s| s["segment"].as_u64() != Some(0))
        .map(|s| s["mass"].as_f64().unwrap())
        .sum();
    assert!((seen["moving_mass"].as_f64().unwrap() - moving).abs() < 1e-9);
}

#[test]
fn an_exported_mjcf_loads_in_mujoco_with_one_actuator_per_servo() {
    let dir = tempfile::tempdir().unwrap();
    let genome = random_genome(dir.path());
    let plan: serde_json::Value =
        serde_json::from_str(&run_ok(master().arg("develop").arg(&genome))).unwrap();
    let mjcf = dir.path().join("robot.xml");
    run_ok(
        master()
            .arg("export-mjcf")
            .arg(&genome)
            .arg("-o")
            .arg(&mjcf),
    );
    let check = "import json, sys, mujoco\n\
                 m = mujoco.MjModel.from_xml_path(sys.argv[1]); d = mujoco.MjData(m)\n\
                 for _ in range(100): mujoco.mj_step(m, d)\n\
                 print(json.dumps({'joints': m.njnt, 'actuators': m.nu, 'timestep': m.opt.timestep,\n\
                   'damping': m.dof_damping.tolist(), 'finite': bool((abs(d.qpos) < 10).all())}))";
    let seen: serde_json::Value = serde_json::from_str(&run_ok(
        std::process::Command::new("python3")
            .args(["-c", check])
            .arg(&mjcf),
    ))
    .unwrap();
    let servos = plan["joints"].as_array().unwrap().len() as u64;
    assert_eq!(seen["joints"].as_u64().unwrap(), servos);
    assert_eq!(seen["actuators"].as_u64().unwrap(), servos);
    assert_eq!(seen["timestep"].as_f64().unwrap(), 1e-4);
    // Each hinge's damping is its motor's back-EMF, and nothing else.
    let back_emf = pulvinus_common::catalogue::servo::BACK_EMF;
    assert!(
        seen["damping"]
            .as_array()
            .unwrap()
            .iter()
            .all(|d| d.as_f64().is_some_and(|d| (d - back_emf).abs() < 1e-12)),
        "{}",
        seen["damping"]
    );
    assert_eq!(seen["finite"], true);
    // Bad input is refused with a clear error.
    let out = master()
        .arg("export-mjcf")
        .arg(&genome)
        .args(["-o", "/dev/null", "--timestep", "-1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--timestep"));
}

/// The episode's control sequence, replayed by the documented script in
/// MuJoCo on the exported model, tracks the angles pulvinus measured: the
/// same servo model and the same physics, run by an engine we did not write.
#[test]
fn an_exported_episode_replayed_in_mujoco_tracks_the_pulvinus_trace() {
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../worker/tools/mujoco_replay.py");
    // Robots of 8 and 5 servos that move (seeds 2 and 3 of `genome random`).
    for seed in ["2", "3"] {
        let genome = dir.path().join(format!("g{seed}.json"));
        run_ok(
            master()
                .args(["genome", "random", "--seed", seed, "--out"])
                .arg(&genome),
        );
        let (mjcf, controls) = (
            dir.path().join("robot.xml"),
            dir.path().join("controls.csv"),
        );
        run_ok(
            master()
                .arg("export-mjcf")
                .arg(&genome)
                .args(["--env", "stationary", "-o"])
                .arg(&mjcf)
                .arg("--controls")
                .arg(&controls),
        );
        let plan: serde_json::Value = serde_json::from_str(&run_ok(
            master()
                .arg("develop")
                .arg(&genome)
                .args(["--env", "stationary"]),
        ))
        .unwrap();
        let servos = plan["joints"].as_array().unwrap().len();
        let table = std::fs::read_to_string(&controls).unwrap();
        let header: Vec<&str> = table.lines().next().unwrap().split(',').collect();
        assert_eq!(header.len(), 2 + 2 * servos, "{header:?}");
        assert_eq!(table.lines().count(), 101, "a row per control step");
        let seen: serde_json::Value = serde_json::from_str(&run_ok(
            std::process::Command::new("python3")
                .arg(&script)
                .arg(&mjcf)
                .arg(&controls)
                .arg("--json"),
        ))
        .unwrap();
        let tracked = seen["servos"].as_array().unwrap();
        assert_eq!(tracked.len(), servos);
        // Servos move by tens of degrees; MuJoCo follows within a fraction
        // of one (measured: 0.08° RMS at most over these robots).
        let moved: f64 = table
            .lines()
            .skip(1)
            .map(|row| {
                row.split(',')
                    .nth(2 + servos)
                    .unwrap()
                    .parse::<f64>()
                    .unwrap()
                    .abs()
            })
            .fold(0.0, f64::max);
        assert!(
            moved.to_degrees() > 5.0,
            "servo 1 hardly moved: {moved} rad"
        );
        for t in tracked {
            let (rms, largest) = (
                t["rms_degrees"].as_f64().unwrap(),
                t["max_degrees"].as_f64().unwrap(),
            );
            assert!(rms < 0.5 && largest < 2.0, "seed {seed}: {t}");
        }
    }
    // A file that is not a control sequence is refused, naming it.
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "time,x\n1,2\n").unwrap();
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(dir.path().join("robot.xml"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a control sequence"));
}

/// `examples/analyse.py`, as the README gives it, on a real run: it loads
/// run.db into pandas, decodes the movement traces (and checks them
/// against the stored angular movement), and draws the fitness curve.
#[test]
fn the_analysis_example_reads_a_run_and_plots_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    run_ok(
        master()
            .args([
                "run",
                "--env",
                "stationary",
                "--evaluations",
                "40",
                "--population",
                "10",
                "--threads",
                "2",
                "--out",
            ])
            .arg(&out),
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/analyse.py");
    let plot = dir.path().join("curve.png");
    let said = run_ok(
        std::process::Command::new("python3")
            .arg(&script)
            .arg(&out)
            .arg("--out")
            .arg(&plot),
    );
    assert!(said.starts_with("40 evaluations in 4 rounds"), "{said}");
    assert!(said.contains("over 100 steps"), "{said}");
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(png.len() > 10_000, "{} bytes", png.len());
    // A directory without a run is named.
    let missing = run(std::process::Command::new("python3")
        .arg(&script)
        .arg(dir.path()));
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("holds no run"));
}

/// A single run's report draws its fitness curve; runs that share a
/// condition but not a budget are refused, not pooled as seeds.
#[test]
fn a_single_run_has_its_curve_and_unlike_runs_are_not_pooled() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = |name: &str, evaluations: &str, seed: &str| {
        let out = dir.path().join(name);
        run_ok(
            master()
                .args([
                    "run",
                    "--threads",
                    "2",
                    "--population",
                    "12",
                    "--evaluations",
                ])
                .args([evaluations, "--seed", seed, "--out"])
                .arg(&out),
        );
        out
    };
    let one = run_dir("one", "36", "1");
    let report = dir.path().join("report");
    run_ok(master().arg("report").arg(&one).arg("--out").arg(&report));
    let svg = std::fs::read_to_string(report.join("fitness.svg")).unwrap();
    assert!(svg.contains("<polyline"), "the run's curve is drawn");
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("Best fitness over evaluations"));

    let longer = run_dir("longer", "48", "2");
    let mixed = run(master()
        .arg("report")
        .arg(&one)
        .arg(&longer)
        .arg("--out")
        .arg(dir.path().join("mixed")));
    assert!(!mixed.status.success());
    let stderr = String::from_utf8_lossy(&mixed.stderr);
    assert!(
        stderr.contains("evaluations 36 against 48") && stderr.contains("report them separately"),
        "{stderr}"
    );
}
