//! Helpers shared by the cross-process tests: build the workspace's
//! binaries once, find them, and run them with a clear report on failure.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::Once;

static BUILD: Once = Once::new();

/// The directory the test binary was built into (`target/<profile>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>")
        .to_path_buf()
}

/// Path to one of the workspace's binaries, building them all on first use
/// with the same cargo and profile that built the tests.
pub fn binary(name: &str) -> PathBuf {
    BUILD.call_once(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let profile = profile_dir();
        let release = profile.file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(cargo);
        // `--tests` resolves features as `cargo test --workspace` does (the
        // master's dev-dependencies turn on tokio's test-util), so the
        // binaries reuse the tests' build of every dependency instead of a
        // second build of each crate that depends on tokio.
        cmd.args(["build", "--workspace", "--bins", "--tests", "--quiet"]);
        // What cargo sets for this test process is not this build's: ring's
        // build script reruns when CARGO_MANIFEST_DIR or CARGO_PKG_* differ
        // from the last build's, and every crate above it is then rebuilt,
        // here and again by the next `cargo test`.
        for (key, _) in std::env::vars_os() {
            let key = key.to_string_lossy();
            if key.starts_with("CARGO_PKG_")
                || [
                    "CARGO_MANIFEST_DIR",
                    "CARGO_MANIFEST_PATH",
                    "CARGO_MANIFEST_LINKS",
                    "CARGO_CRATE_NAME",
                    "CARGO_PRIMARY_PACKAGE",
                    "CARGO_TARGET_TMPDIR",
                    "OUT_DIR",
                ]
                .contains(&&*key)
            {
                cmd.env_remove(&*key);
            }
        }
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("running cargo build");
        assert!(
            status.success(),
            "cargo build of the workspace binaries failed"
        );
    });
    let path = profile_dir().join(name);
    assert!(
        path.exists(),
        "binary {} not found after building",
        path.display()
    );
    path
}

/// Runs a command to completion and returns its output, whatever its status.
pub fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("running {cmd:?}: {e}"))
}

/// Runs a command that must succeed; returns its stdout.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = run(cmd);
    assert!(
        out.status.success(),
        "{cmd:?} failed with {}:\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

/// The `master` binary as a command, logging at the level the tests read
/// (whatever `RUST_LOG` the developer's shell has).
pub fn master() -> Command {
    let mut cmd = Command::new(binary("master"));
    cmd.env("RUST_LOG", "info");
    cmd
}

/// The `worker` binary as a command, logging as `master()` does.
pub fn worker() -> Command {
    let mut cmd = Command::new(binary("worker"));
    cmd.env("RUST_LOG", "info");
    cmd
}

/// Lines a spawned process has written to stderr so far.
pub type Log = std::sync::Arc<std::sync::Mutex<Vec<String>>>;

/// A child process that is killed and reaped when dropped, so that a test
/// that fails leaves no process behind to load the machine for the next.
pub struct Reaped(pub std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl std::ops::Deref for Reaped {
    type Target = std::process::Child;
    fn deref(&self) -> &std::process::Child {
        &self.0
    }
}

impl std::ops::DerefMut for Reaped {
    fn deref_mut(&mut self) -> &mut std::process::Child {
        &mut self.0
    }
}

/// Spawns `cmd` with stdout discarded and its stderr lines collected into
/// a log as they come.
pub fn spawn_logged(cmd: &mut Command) -> (Reaped, Log) {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}"));
    let stderr = child.stderr.take().expect("piped stderr");
    let log: Log = Default::default();
    let lines = log.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            lines.lock().unwrap().push(line);
        }
    });
    (Reaped(child), log)
}

/// Spawns `cmd` (stdout piped, stderr read here) and waits until it
/// writes `marker` followed by an address (`…:PORT`) on stderr; returns
/// the child, that port, and its stderr lines as they come.
pub fn spawn_announcing(cmd: &mut Command, marker: &str) -> (std::process::Child, u16, Log) {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}"));
    let stderr = child.stderr.take().expect("piped stderr");
    let (tx, rx) = std::sync::mpsc::channel();
    let log: Log = Default::default();
    let lines = log.clone();
    let wanted = marker.to_string();
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            lines.lock().unwrap().push(line.clone());
            if !sent && let Some(rest) = line.split(wanted.as_str()).nth(1) {
                // `HOST:PORT`, or a URL `http://HOST:PORT/`.
                let address = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or_default()
                    .trim_end_matches('/');
                let port = address
                    .rsplit(':')
                    .next()
                    .and_then(|p| p.parse::<u16>().ok());
                tx.send(port).unwrap();
                sent = true;
            }
        }
    });
    let port = rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .ok()
        .flatten()
        .unwrap_or_else(|| panic!("{cmd:?} did not announce '{marker}ADDRESS:PORT'"));
    (child, port, log)
}

/// Waits until a line of `log` satisfies `wanted`, for at most `within`;
/// whether one did. For tests that must act once a process has reached a
/// point (a worker has joined), not after a guessed sleep.
pub fn wait_for_line(
    log: &Log,
    within: std::time::Duration,
    wanted: impl Fn(&str) -> bool,
) -> bool {
    let deadline = std::time::Instant::now() + within;
    loop {
        if log.lock().unwrap().iter().any(|l| wanted(l)) {
            return true;
        }
        if std::time::Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A run's evaluations.csv without the columns that may differ between
/// equal runs (worker, seconds, reason): its first 16, header included.
pub fn deterministic_rows(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("evaluations.csv"))
        .unwrap_or_else(|e| panic!("reading {}/evaluations.csv: {e}", dir.display()))
        .lines()
        .map(|l| l.split(',').take(16).collect::<Vec<_>>().join(","))
        .collect()
}

/// The evaluations a run has committed, from its summary.json (0 before
/// the first round).
pub fn committed(dir: &std::path::Path) -> u64 {
    std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|s| s["evaluations"].as_u64())
        .unwrap_or(0)
}
