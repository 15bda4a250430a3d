//! How many results one master takes in, and how busy it keeps a large
//! pool. A real `master` process serves a fleet of workers over gRPC on
//! the loopback: the worker's own connection loop
//! (`pulvinus_worker::client::serve`, run in this process) with an
//! evaluator that answers at once with a valid result (no light, no
//! movement, a zero trace of the scenario's length), so the master, not the
//! physics, is what is measured: results/s, and its time per round by what
//! it did (`master_seconds` of summary.json: ask, evaluate, tell, store,
//! files).
//!
//! Then the pool: an experiment of several cells at once
//! (`--concurrent-cells`) on the large fleet, each evaluation taking
//! `--work-ms` on its slot, and the pool's utilisation, busy slot-seconds ÷
//! (slots × wall): `--cells K` at once, and then automatic concurrency
//! over a grid of `--grid-cells` cells.
//!
//! `cargo bench -p pulvinus-master --bench capacity -- [--evaluations N] [--work-ms M] [--cells K] [--grid-cells G] [--pool-only]`
//! (defaults: 46 000 evaluations, fleets of 4 × 23 and 8 × 64 slots;
//! then the pool at 100 ms and at 20 ms of work a task: 12 cells of 4 600
//! at once on the 8 × 64 fleet, then `auto` over 24).
//!
//! The fleet shares the machine with the master: on a 2-core machine the
//! figures are what one master manages while its workers' connection
//! loops take the other core. So each figure comes with the master
//! process's own CPU time (all its threads: the main loop, the store's
//! thread, its gRPC runtime) per result, which is what a master on a node
//! of its own would spend, and with the fleet's CPU time and the share of
//! the machine's cores the two kept busy: near 100 %, the figure is the
//! shared cores', not the master's own limit.

use pulvinus_common::proto::v1 as wire;
use pulvinus_common::scenario::{Evaluation, Status};
use pulvinus_worker::client::{Evaluator, EvaluatorFailed, TaskOutcome, TaskSpec, WorkerOptions};
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

mod support;
use support::arg;

/// The fleet's connection loops share this machine's cores with the
/// master they stand in front of; mimalloc (the master's allocator too)
/// keeps their share small, so the figures are more the master's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Answers every task with a valid result after `work` (0: at once).
struct Answering {
    work: Duration,
    answered: AtomicU64,
}

impl Evaluator for Answering {
    fn kind(&self) -> wire::WorkerKind {
        wire::WorkerKind::Simulation
    }

    fn evaluate(&self, task: &TaskSpec) -> Result<TaskOutcome, EvaluatorFailed> {
        if !self.work.is_zero() {
            std::thread::sleep(self.work);
        }
        self.answered.fetch_add(1, Ordering::Relaxed);
        Ok(TaskOutcome {
            evaluation: Evaluation {
                status: Status::Ok,
                fitness: 0.0,
                light: 0.0,
                energy: 0.0,
                angular_movement: 0.0,
                movement_trace: vec![0.0; task.scenario.steps()],
            },
            trace: None,
        })
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

/// The CPU seconds (user + system) of this process's waited-for children
/// so far: the master processes the bench has run.
fn children_cpu_seconds() -> f64 {
    cpu_seconds(libc::RUSAGE_CHILDREN)
}

/// The CPU seconds (user + system) of this process so far: the fleet.
fn own_cpu_seconds() -> f64 {
    cpu_seconds(libc::RUSAGE_SELF)
}

fn cpu_seconds(who: libc::c_int) -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(who, &mut usage);
        usage
    };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}

/// What one master process did against the fleet.
struct FleetRun {
    /// Tasks the fleet answered.
    answered: u64,
    /// Wall seconds from the master's start to its exit.
    wall: f64,
    /// The master process's CPU seconds, all its threads.
    master_cpu: f64,
    /// The fleet's CPU seconds (this process's, over the same time).
    fleet_cpu: f64,
}

impl FleetRun {
    /// How busy the machine's cores were with the master and the fleet:
    /// near 100 %, the bench measures the cores they share, not a limit of
    /// the master's own.
    fn cores_busy(&self) -> String {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        format!(
            "the fleet {:.2} CPU s; master and fleet kept {:.0} % of the {cores} cores busy",
            self.fleet_cpu,
            100.0 * (self.master_cpu + self.fleet_cpu) / (cores as f64 * self.wall)
        )
    }
}

/// Runs `master ARGS --workers 0 --listen …` against `connections` workers
/// of `slots` slots each.
fn with_fleet(args: &[String], connections: u32, slots: u32, work: Duration) -> FleetRun {
    let cpu_before = children_cpu_seconds();
    let fleet_before = own_cpu_seconds();
    let port = free_port();
    let token = "capacity-bench";
    let started = Instant::now();
    let mut master = Command::new(env!("CARGO_BIN_EXE_master"))
        .args(args)
        .args(["--workers", "0", "--listen", &format!("127.0.0.1:{port}")])
        .args(["--token", token])
        // CAPACITY_MASTER_LOG=info shows the master's log (when a grid
        // runs more cells at once, say); warnings only by default.
        .env(
            "RUST_LOG",
            std::env::var("CAPACITY_MASTER_LOG").unwrap_or("warn".into()),
        )
        .spawn()
        .expect("starting master");
    let evaluator = Arc::new(Answering {
        work,
        answered: AtomicU64::new(0),
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .max_blocking_threads(connections as usize * slots as usize + 8)
        .enable_all()
        .build()
        .expect("a runtime");
    runtime.block_on(async {
        let mut fleet = vec![];
        for i in 0..connections {
            let options = WorkerOptions {
                master: format!("http://127.0.0.1:{port}"),
                token: token.into(),
                slots,
                prefetch: slots,
                name: format!("fleet-{i}"),
                retry_for: Duration::from_secs(30),
                tls_ca: None,
                tls_domain: None,
                watch_stdin: false,
            };
            let evaluator: Arc<dyn Evaluator> = evaluator.clone();
            fleet.push(tokio::spawn(pulvinus_worker::client::serve(
                options, evaluator,
            )));
        }
        for worker in fleet {
            worker
                .await
                .expect("a fleet worker")
                .expect("a fleet worker's session");
        }
    });
    assert!(master.wait().expect("master").success(), "master failed");
    FleetRun {
        answered: evaluator.answered.load(Ordering::Relaxed),
        wall: started.elapsed().as_secs_f64(),
        master_cpu: children_cpu_seconds() - cpu_before,
        fleet_cpu: own_cpu_seconds() - fleet_before,
    }
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary.json"))
        .expect("summary.json parses")
}

fn capacity(evaluations: u64, connections: u32, slots: u32) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // No phenotype cache: every evaluation goes over the wire.
    let args: Vec<String> = [
        "run",
        "--no-cache",
        "--seed",
        "1",
        "--evaluations",
        &evaluations.to_string(),
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect();
    let run = with_fleet(&args, connections, slots, Duration::ZERO);
    let FleetRun {
        answered,
        wall: process,
        master_cpu,
        ..
    } = run;
    let s = summary(&out);
    let wall = s["wall_seconds"].as_f64().unwrap();
    let rounds = s["rounds"].as_f64().unwrap();
    let done = s["evaluations"].as_u64().unwrap();
    let m = &s["master_seconds"];
    let per_round = |k: &str| m[k].as_f64().unwrap() / rounds * 1e3;
    let bytes = std::fs::metadata(out.join("run.db")).map_or(0, |m| m.len());
    println!(
        "{connections} × {slots} slots: {done} evaluations ({answered} answered by the fleet) in {wall:.2} s of run ({process:.2} s with start-up): {:.0} results/s; the master process used {master_cpu:.2} CPU s, {:.0} µs a result; {}",
        done as f64 / wall,
        master_cpu / done as f64 * 1e6,
        run.cores_busy()
    );
    println!(
        "  per round (ms): ask {:.2}, evaluate {:.2}, tell {:.2}, store (waited) {:.2}, files {:.2}; the store thread {:.2}; run.db {:.0} bytes per evaluation",
        per_round("ask"),
        per_round("evaluate"),
        per_round("tell"),
        per_round("store"),
        per_round("files"),
        per_round("store_thread"),
        bytes as f64 / done as f64
    );
}

fn utilisation(cells: u64, concurrency: &str, connections: u32, slots: u32, work: Duration) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pool.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"pool\"\nevaluations = 4600\npopulation = 92\nseeds = {cells}\n\
             [[group]]\nname = \"pool\"\nenvironments = [\"moving\"]\nmax_solar = [5]\nenergy_cost = [0.0]\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("grid");
    let args: Vec<String> = vec![
        "experiment".into(),
        file.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--concurrent-cells".into(),
        concurrency.to_string(),
    ];
    let run = with_fleet(&args, connections, slots, work);
    let FleetRun {
        answered,
        wall,
        master_cpu,
        ..
    } = run;
    let busy = answered as f64 * work.as_secs_f64();
    let pool = (connections * slots) as f64;
    println!(
        "pool of {connections} × {slots} slots, {cells} cells, --concurrent-cells {concurrency}, {} ms a task (the slots ask for {:.0} results/s): {answered} tasks in {wall:.2} s (start-up included), utilisation {:.1} % (busy slot-seconds {busy:.1} ÷ {pool} slots × {wall:.2} s); the master process used {master_cpu:.2} CPU s ({:.2} cores, {:.0} µs a task); {}",
        work.as_millis(),
        pool / work.as_secs_f64().max(1e-9),
        100.0 * busy / (pool * wall),
        master_cpu / wall,
        master_cpu / answered.max(1) as f64 * 1e6,
        run.cores_busy()
    );
}

fn main() {
    if std::env::args().any(|a| a == "--test" || a == "--list") {
        return; // `cargo test --benches` runs this with --test: nothing to check
    }
    let evaluations = arg("--evaluations", 46_000);
    let cells = arg("--cells", 12);
    if cells == 0 || evaluations < 92 {
        eprintln!("--cells must be at least 1 and --evaluations at least 92 (a population)");
        std::process::exit(2);
    }
    if !std::env::args().any(|a| a == "--pool-only") {
        capacity(evaluations, 4, 23);
        capacity(evaluations, 8, 64);
    }
    // 100 ms tasks ask 5 120 results/s of the master, well within what it
    // takes in; 20 ms tasks ask 25 600, more than a master and a fleet of
    // 512 slot threads sharing 2 cores can serve.
    let given = std::env::args().any(|a| a == "--work-ms");
    let times: Vec<u64> = if given {
        vec![arg("--work-ms", 20)]
    } else {
        vec![100, 20]
    };
    for ms in times {
        let work = Duration::from_millis(ms);
        utilisation(cells, &cells.to_string(), 8, 64, work);
        utilisation(arg("--grid-cells", 24), "auto", 8, 64, work);
    }
}
