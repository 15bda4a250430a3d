//! The hardware worker as a lab member runs it, against virtual AX-18A
//! buses: `virtual-bus`, `scan`, `replay`, and `master validate` with a
//! hardware worker, including one whose bus dies mid-run.

use pulvinus_tests::{binary, master, run_ok, spawn_announcing};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn hardware_worker() -> Command {
    Command::new(binary("hardware-worker"))
}

/// A virtual bus process with `servos` servos (and extra flags), linked at
/// `link`; killed when dropped.
struct VirtualBusProcess {
    child: Child,
    link: PathBuf,
}

impl VirtualBusProcess {
    fn start(servos: u32, link: &Path, extra: &[&str]) -> Self {
        let mut child = hardware_worker()
            .args(["virtual-bus", "--servos", &servos.to_string(), "--link"])
            .arg(link)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        assert!(first.starts_with("/dev/pts/"), "printed {first:?}");
        assert!(link.exists(), "linked at {}", link.display());
        VirtualBusProcess {
            child,
            link: link.to_path_buf(),
        }
    }

    fn port(&self) -> &str {
        self.link.to_str().unwrap()
    }
}

impl Drop for VirtualBusProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn scan_lists_exactly_the_virtual_servos() {
    let dir = tempfile::tempdir().unwrap();
    let bus = VirtualBusProcess::start(3, &dir.path().join("bus"), &[]);
    let out = run_ok(hardware_worker().args(["scan", "--port", bus.port(), "--last", "6"]));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "id,model,name,position,angle_deg");
    assert_eq!(
        &lines[1..],
        [
            "1,18,AX-18A,512,0.0",
            "2,18,AX-18A,512,0.0",
            "3,18,AX-18A,512,0.0"
        ]
    );
}

/// A small finished run whose best robot has servos.
fn finished_run(dir: &Path) -> (PathBuf, usize) {
    let run = dir.join("run");
    run_ok(
        master()
            .args(["run", "--evaluations", "184", "--threads", "2", "--out"])
            .arg(&run),
    );
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("best.json")).unwrap()).unwrap();
    let servos = best["body_plan"]["joints"].as_array().unwrap().len();
    assert!(servos > 0, "the seed-0 run's best robot has servos");
    (run, servos)
}

#[test]
fn replay_prints_measured_beside_simulated_and_writes_traces() {
    let dir = tempfile::tempdir().unwrap();
    let (run, servos) = finished_run(dir.path());
    let bus = VirtualBusProcess::start(servos as u32, &dir.path().join("bus"), &[]);
    // A run's best.json is accepted as it is.
    let genome = run.join("best.json");
    let (measured, simulated) = (dir.path().join("m.csv"), dir.path().join("s.csv"));
    let out = run_ok(
        hardware_worker()
            .arg("replay")
            .arg(&genome)
            .args(["--port", bus.port(), "--episode", "1", "--out"])
            .arg(&measured)
            .arg("--sim-out")
            .arg(&simulated),
    );
    assert!(
        out.starts_with("quantity,measured,simulated\nfitness,"),
        "{out}"
    );
    assert_eq!(out.matches("rms_angle_deg_servo_").count(), servos);
    for file in [&measured, &simulated] {
        let text = std::fs::read_to_string(file).unwrap();
        assert_eq!(text.lines().count(), 1 + 20, "header and 20 steps");
        assert!(
            text.lines()
                .next()
                .unwrap()
                .contains(&format!("angle_{servos}"))
        );
    }
    // The run's scenario is used (no note), a flag that differs from it
    // is noted, and a bare genome says it takes the defaults.
    let replayed = |genome: &Path, extra: &[&str]| {
        let out = hardware_worker()
            .arg("replay")
            .arg(genome)
            .args(["--port", bus.port(), "--episode", "1"])
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let noted = replayed(&genome, &["--env", "stationary"]);
    assert!(
        noted.contains("--env stationary overrides the run's environment (moving)"),
        "{noted}"
    );
    assert!(!noted.contains("bare genome"), "{noted}");
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&genome).unwrap()).unwrap();
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, best["genome"].to_string()).unwrap();
    let noted = replayed(&bare, &[]);
    assert!(noted.contains("is a bare genome"), "{noted}");
    // A bus with one servo too few is refused, with the missing ID named.
    drop(bus);
    let small = VirtualBusProcess::start(servos as u32 - 1, &dir.path().join("small"), &[]);
    let refused = hardware_worker()
        .arg("replay")
        .arg(&genome)
        .args(["--port", small.port()])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains(&format!("[{servos}] did not answer")),
        "{stderr}"
    );
}

/// Starts `master validate` on a random loopback port; returns it and the port.
fn start_validate(run: &Path) -> (Child, u16) {
    let (child, port, _) = spawn_announcing(
        master().arg("validate").arg(run).args([
            "--listen",
            "127.0.0.1:0",
            "--token",
            "sesame",
            "--wait-seconds",
            "120",
        ]),
        "serving the hardware task at ",
    );
    (child, port)
}

fn join(port: u16, bus: &str) -> Command {
    let mut cmd = hardware_worker();
    cmd.args([
        "--master",
        &format!("http://127.0.0.1:{port}"),
        "--port",
        bus,
        "--token",
        "sesame",
    ]);
    cmd
}

fn finish(mut child: Child, within: Duration) -> String {
    let deadline = Instant::now() + within;
    while child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "validate did not finish in time");
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "the master failed");
    String::from_utf8(out.stdout).unwrap()
}

/// `master validate run` answered by a hardware worker on a virtual bus of
/// `servos` servos (under `dir`): one line of RMS per servo.
fn validate_on_a_virtual_bus(run: &Path, servos: usize, dir: &Path) {
    let bus = VirtualBusProcess::start(servos as u32, &dir.join("bus"), &[]);
    let (validate, port) = start_validate(run);
    let worker = join(port, bus.port()).output().unwrap();
    assert!(
        worker.status.success(),
        "{}",
        String::from_utf8_lossy(&worker.stderr)
    );
    let out = finish(validate, Duration::from_secs(60));
    assert_eq!(out.matches("rms_angle_deg_servo_").count(), servos, "{out}");
}

#[test]
fn validate_runs_the_best_robot_on_a_hardware_worker_and_stores_sim_against_real() {
    let dir = tempfile::tempdir().unwrap();
    let (run, servos) = finished_run(dir.path());
    validate_on_a_virtual_bus(&run, servos, dir.path());
    let slot = run.join("validation/1");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(slot.join("validation.json")).unwrap())
            .unwrap();
    assert_eq!(v["rms_angle_deg"].as_array().unwrap().len(), servos);
    assert!(v["measured"]["fitness"].is_number() && v["simulated"]["fitness"].is_number());
    assert!(v["worker"].as_str().unwrap().ends_with(":hardware"));
    for name in ["measured.csv", "simulated.csv"] {
        let text = std::fs::read_to_string(slot.join(name)).unwrap();
        assert_eq!(text.lines().count(), 101, "{name}: header and 100 steps");
    }
}

/// The lab's loop: a run that evolved only the controllers of the built
/// robot (`master run --body` its run's best.json) validates on that
/// robot's bus, servo for servo.
#[test]
fn a_fixed_body_run_validates_on_the_robot_it_was_built_for() {
    let dir = tempfile::tempdir().unwrap();
    let (run, servos) = finished_run(dir.path());
    let control = dir.path().join("control");
    run_ok(
        master()
            .args(["run", "--body"])
            .arg(run.join("best.json"))
            .args([
                "--evaluations",
                "92",
                "--population",
                "23",
                "--threads",
                "2",
            ])
            .arg("--out")
            .arg(&control),
    );
    validate_on_a_virtual_bus(&control, servos, dir.path());
    assert!(control.join("validation/1/validation.json").exists());
}

#[test]
fn a_hardware_worker_whose_bus_dies_gives_the_task_back() {
    let dir = tempfile::tempdir().unwrap();
    let (run, servos) = finished_run(dir.path());
    // This bus closes its port after 60 packets: mid-episode.
    let dying = VirtualBusProcess::start(
        servos as u32,
        &dir.path().join("dying"),
        &["--close-after", "60"],
    );
    let (validate, port) = start_validate(&run);
    let first = join(port, dying.port()).output().unwrap();
    assert!(!first.status.success(), "the first worker fails");
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(stderr.contains("is gone"), "{stderr}");
    // The master still waits; a healthy robot finishes the task.
    let healthy = VirtualBusProcess::start(servos as u32, &dir.path().join("healthy"), &[]);
    let second = join(port, healthy.port()).output().unwrap();
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    finish(validate, Duration::from_secs(60));
    assert!(run.join("validation/1/validation.json").exists());
}

#[test]
fn robotis_sdk_cannot_tell_the_virtual_bus_from_servos() {
    let sdk = Command::new("python3")
        .args(["-c", "import dynamixel_sdk"])
        .output();
    assert!(
        sdk.is_ok_and(|o| o.status.success()),
        "ROBOTIS's DynamixelSDK for Python is not installed: run deploy/ci/install-test-deps.sh \
         (it does `pip install dynamixel-sdk==4.1.0`)"
    );
    let dir = tempfile::tempdir().unwrap();
    let bus = VirtualBusProcess::start(4, &dir.path().join("bus"), &[]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/robotis_sdk_check.py");
    let out = run_ok(Command::new("python3").arg(script).args([bus.port(), "4"]));
    assert_eq!(out.trim(), "ok");
}

#[test]
fn a_run_can_end_with_its_best_robot_on_hardware() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (child, port, _) = spawn_announcing(
        master()
            .args([
                "run",
                "--evaluations",
                "184",
                "--workers",
                "1",
                "--listen",
                "127.0.0.1:0",
                "--token",
                "sesame",
                "--validate-on-hardware",
                "120",
                "--out",
            ])
            .arg(&run),
        "serving workers at ",
    );
    // The hardware worker may join at once: it gets no simulation tasks,
    // and waits for the run's end.
    // The same run as finished_run (seed 0, 184 evaluations): its best
    // robot has 5 servos, whatever executes it.
    let best_servos = 5;
    let bus = VirtualBusProcess::start(best_servos, &dir.path().join("bus"), &[]);
    let worker = join(port, bus.port()).output().unwrap();
    assert!(
        worker.status.success(),
        "{}",
        String::from_utf8_lossy(&worker.stderr)
    );
    let out = finish(child, Duration::from_secs(120));
    assert!(out.contains("rms_angle_deg_servo_5"), "{out}");
    assert!(run.join("validation/1/validation.json").exists());
    assert!(run.join("summary.json").exists());
}
