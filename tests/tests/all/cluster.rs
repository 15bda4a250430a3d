//! The master and its workers as separate processes on loopback: the same
//! run with 1 or 3 workers, a worker killed with SIGKILL mid-round, a
//! worker that crashes on one genome, clients with a wrong token or
//! protocol version, a rogue worker sending malformed results, and the
//! standard gRPC health check.

use pulvinus_common::proto::v1 as wire;
use pulvinus_proto::v1::master_client::MasterClient;
use pulvinus_tests::{
    Log, Reaped, binary, master, run_ok, spawn_announcing, spawn_logged, wait_for_line, worker,
};
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};
use tokio_stream::wrappers::ReceiverStream;

fn rows(dir: &Path) -> Vec<String> {
    pulvinus_tests::deterministic_rows(dir)
}

const RUN: [&str; 9] = [
    "run",
    "--env",
    "moving",
    "--evaluations",
    "240",
    "--population",
    "24",
    "--seed",
    "3",
];

#[test]
fn one_worker_or_three_give_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, t) = (
        dir.path().join("one"),
        dir.path().join("three"),
        dir.path().join("threads"),
    );
    run_ok(master().args(RUN).args(["--workers", "1", "--out"]).arg(&a));
    run_ok(master().args(RUN).args(["--workers", "3", "--out"]).arg(&b));
    run_ok(master().args(RUN).args(["--threads", "2", "--out"]).arg(&t));
    assert_eq!(rows(&a).len(), 241);
    assert_eq!(rows(&a), rows(&b));
    assert_eq!(rows(&a), rows(&t));
    let workers: std::collections::BTreeSet<String> =
        std::fs::read_to_string(b.join("evaluations.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(16).unwrap().to_owned())
            .filter(|w| w.starts_with("local-"))
            .collect();
    assert!(
        workers.len() >= 2,
        "the three workers shared the work: {workers:?}"
    );
}

/// Asserts two runs' rows are equal, showing the first that differ.
fn same_rows(got: &[String], want: &[String], what: &str) {
    if let Some(i) = (0..got.len().max(want.len())).find(|&i| got.get(i) != want.get(i)) {
        panic!(
            "{what}: {} rows against {}; first difference at row {i}:\n got  {:?}\n want {:?}",
            got.len(),
            want.len(),
            got.get(i),
            want.get(i)
        );
    }
}

/// `--physics engine=core` runs the articulated core on the workers (it
/// travels with each task), as deterministically as rapier: one worker,
/// two, or threads give the same run; and it is not rapier's run.
#[test]
fn the_core_engine_runs_the_same_on_any_number_of_workers() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "run",
        "--env",
        "blocked",
        "--evaluations",
        "96",
        "--population",
        "24",
        "--seed",
        "5",
    ];
    let out = |name: &str| dir.path().join(name);
    for (physics, evaluators, name) in [
        ("engine=core", ["--workers", "1"], "one"),
        ("engine=core", ["--workers", "2"], "two"),
        ("engine=core", ["--threads", "2"], "threads"),
        ("engine=rapier", ["--threads", "2"], "rapier"),
    ] {
        run_ok(
            master()
                .args(args)
                .args(["--physics", physics])
                .args(evaluators)
                .arg("--out")
                .arg(out(name)),
        );
    }
    let one = rows(&out("one"));
    assert_eq!(one.len(), 97);
    same_rows(&rows(&out("two")), &one, "two workers");
    same_rows(&rows(&out("threads")), &one, "threads");
    assert_ne!(rows(&out("rapier")), one, "the engine setting took effect");
    let summary = std::fs::read_to_string(out("one").join("summary.json")).unwrap();
    assert!(summary.contains(r#""engine": "core""#), "{summary}");
}

/// The RUN with threads only: the reference an undisturbed run gives.
fn reference(dir: &Path) -> Vec<String> {
    run_ok(
        master()
            .args(RUN)
            .args(["--threads", "1", "--out"])
            .arg(dir),
    );
    rows(dir)
}

/// A `worker` process named `name` joining the master on `port` with the token "sesame".
fn external_worker(port: u16, name: &str) -> Child {
    worker_command(port, name)
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// The command of `external_worker`, to add to.
fn worker_command(port: u16, name: &str) -> std::process::Command {
    let mut cmd = worker();
    cmd.args([
        "--master",
        &format!("http://127.0.0.1:{port}"),
        "--token",
        "sesame",
        "--name",
        name,
    ]);
    cmd
}

/// A worker that takes the first task it is handed and never answers it
/// (`PULVINUS_FAULT_STALL_ON_TASK=first`), returned once it holds that
/// task's lease: the point at which a test acts on a worker mid-task.
fn stalling_worker(port: u16, name: &str) -> (Reaped, Log) {
    let (child, log) =
        spawn_logged(worker_command(port, name).env("PULVINUS_FAULT_STALL_ON_TASK", "first"));
    assert!(
        wait_for_line(&log, Duration::from_secs(60), |l| l
            .contains("fault injection: stalling on task")),
        "{name} never held a task: {:?}",
        log.lock().unwrap()
    );
    (child, log)
}

/// Sends a signal (e.g. "-STOP") to a process.
fn signal(child: &Child, which: &str) {
    let status = std::process::Command::new("kill")
        .args([which, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill {which}");
}

/// The RUN with no local worker, serving remote workers with token
/// "sesame" on a random loopback port, writing to `out`: nothing is
/// evaluated until a test's own worker joins, so the run cannot end
/// before the test has done what it came to do.
fn idle_master(out: &Path) -> (Reaped, u16, Log) {
    let out = out.to_str().unwrap();
    let mut args: Vec<&str> = RUN.to_vec();
    args.extend([
        "--workers",
        "0",
        "--listen",
        "127.0.0.1:0",
        "--token",
        "sesame",
        "--out",
        out,
    ]);
    let (child, port, log) = start_master(&args);
    (Reaped(child), port, log)
}

/// Starts a master serving on a random loopback port; returns it, the port
/// and its stderr lines as they come.
fn start_master(args: &[&str]) -> (Child, u16, Log) {
    spawn_announcing(master().args(args), "serving workers at ")
}

fn wait_for(child: &mut Child, within: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + within;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "{} did not finish within {within:?}",
            child.id()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn killing_a_worker_mid_round_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, hurt) = (dir.path().join("whole"), dir.path().join("hurt"));
    let whole_rows = reference(&whole);
    // The victim is the run's only worker, killed with SIGKILL while it
    // holds a task; a second worker then finishes the run.
    let (mut m, port, log) = idle_master(&hurt);
    let (mut victim, _) = stalling_worker(port, "victim");
    victim.kill().unwrap();
    victim.wait().unwrap();
    assert!(
        wait_for_line(&log, Duration::from_secs(60), |l| l.contains("worker lost")
            && l.contains("\"victim\"")),
        "the master did not notice the victim's death: {:?}",
        log.lock().unwrap()
    );
    let lost = log
        .lock()
        .unwrap()
        .iter()
        .find(|l| l.contains("worker lost") && l.contains("\"victim\""))
        .cloned()
        .unwrap();
    // It held the task it ran and the one it kept ready (`--prefetch 1`).
    let requeued: usize = lost
        .split(" tasks requeued")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("a requeued count");
    assert!((1..=2).contains(&requeued), "{lost}");
    let _finisher = Reaped(external_worker(port, "finisher"));
    assert!(wait_for(&mut m, Duration::from_secs(120)).success());
    assert_eq!(rows(&hurt), whole_rows);
}

#[test]
fn a_genome_that_crashes_its_workers_is_recorded_as_failed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("crashy");
    // Every local worker aborts on task 30; the master restarts them each time.
    let status = master()
        .args(RUN)
        .args(["--workers", "2", "--no-cache", "--out"])
        .arg(&out)
        .env("PULVINUS_FAULT_ABORT_ON_TASK", "30")
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(out.join("evaluations.csv")).unwrap();
    let row: Vec<&str> = text
        .lines()
        .find(|l| l.starts_with("30,"))
        .unwrap()
        .split(',')
        .collect();
    assert_eq!(row[7], "failed");
    assert_eq!(row[8], "0");
    assert!(row[18].contains("took down 3 workers"), "{row:?}");
    assert_eq!(text.lines().count(), 241, "the run completed");
}

fn hello(token: &str, version: u32) -> wire::WorkerMessage {
    wire::WorkerMessage {
        message: Some(wire::worker_message::Message::Hello(wire::Hello {
            kind: wire::WorkerKind::Simulation as i32,
            slots: 1,
            protocol_version: version,
            token: token.into(),
            name: "test-client".into(),
            physics_fingerprint: pulvinus_worker::fingerprint::physics_fingerprint().to_vec(),
        })),
    }
}

fn hello_with_fingerprint(fingerprint: Vec<u8>) -> wire::WorkerMessage {
    let mut greeting = hello("sesame", pulvinus_proto::PROTOCOL_VERSION);
    if let Some(wire::worker_message::Message::Hello(h)) = &mut greeting.message {
        h.physics_fingerprint = fingerprint;
    }
    greeting
}

async fn try_join(port: u16, token: &str, version: u32) -> Result<(), tonic::Status> {
    join_with(port, hello(token, version)).await
}

async fn join_with(port: u16, greeting: wire::WorkerMessage) -> Result<(), tonic::Status> {
    let mut client = MasterClient::connect(format!("http://127.0.0.1:{port}"))
        .await
        .unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(greeting).await.unwrap();
    let mut inbound = client.work(ReceiverStream::new(rx)).await?.into_inner();
    inbound.message().await.map(|_| ())
}

#[test]
fn wrong_token_or_version_is_refused_and_health_is_served() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("guarded");
    // No worker joins, so the run waits and the master serves throughout.
    let (_master, port, _) = idle_master(&out);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let e = try_join(port, "wrong", pulvinus_proto::PROTOCOL_VERSION)
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        let e = try_join(port, "sesame", 99).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::FailedPrecondition);
        assert!(
            e.message().contains("protocol version 99"),
            "{}",
            e.message()
        );
        // A simulation worker whose physics computes other bits (another
        // build's), or that does not say, would change the run's results.
        for fingerprint in [vec![0u8; 32], vec![]] {
            let e = join_with(port, hello_with_fingerprint(fingerprint.clone()))
                .await
                .unwrap_err();
            assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e}");
            let named = pulvinus_worker::fingerprint::short(&fingerprint);
            assert!(
                e.message()
                    .contains(&format!("physics fingerprint is {named}"))
                    && e.message().contains(&pulvinus_worker::fingerprint::short(
                        &pulvinus_worker::fingerprint::physics_fingerprint()
                    )),
                "{}",
                e.message()
            );
        }
        let channel = tonic::transport::Endpoint::from_shared(format!("http://127.0.0.1:{port}"))
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let reply = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: "pulvinus.v1.Master".into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            reply.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32
        );
    });
    // The same check from the command line, as a container health check runs it.
    let url = format!("http://127.0.0.1:{port}");
    let out = run_ok(master().args(["health", "--url", &url]));
    assert_eq!(out.trim(), "serving");
}

#[test]
fn a_worker_without_the_token_is_refused_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("guarded");
    let (_master, port, _) = idle_master(&out);
    let output = worker()
        .args([
            "--master",
            &format!("http://127.0.0.1:{port}"),
            "--token",
            "nope",
        ])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        err.contains("refused") && err.contains("wrong token"),
        "{err}"
    );
}

#[test]
fn listening_beyond_loopback_needs_a_token() {
    let out = master()
        .args([
            "run",
            "--listen",
            "0.0.0.0:0",
            "--evaluations",
            "100",
            "--out",
            "/tmp/never",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("without a token"));
}

/// What a rogue session does with the first task it is given.
#[derive(Clone, Copy, Debug)]
enum Rogue {
    WrongTaskId,
    NanFitness,
    NoEvaluation,
    RaggedTrace,
    HugeFitness,
    ShortMovementTrace,
    /// Answers a task of an earlier session (a duplicate of a stale lease).
    Duplicate,
    /// Takes the task and drops the stream without answering.
    DropsMidTask,
    /// Takes the task and sends nothing more, heartbeats included.
    GoesSilent,
    /// A result larger than the message limit.
    Oversized,
}

/// One rogue session named "rogue" on the master at `port`; returns the
/// task id it was given, and the status its stream ended with (if it
/// waited to see it). Its template answer is a plausible lie for a robot
/// without panels (which no check can catch), so each behaviour tests one
/// check. Long because it is one session of the raw protocol, hello to
/// end, with each rogue behaviour's answer spelled out beside the others.
async fn rogue_session(port: u16, behaviour: Rogue) -> Option<(u64, Option<tonic::Status>)> {
    let mut client = MasterClient::connect(format!("http://127.0.0.1:{port}"))
        .await
        .ok()?
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    let mut greeting = hello("sesame", pulvinus_proto::PROTOCOL_VERSION);
    if let Some(wire::worker_message::Message::Hello(h)) = &mut greeting.message {
        h.name = "rogue".into();
    }
    tx.send(greeting).await.unwrap();
    let mut inbound = client
        .work(ReceiverStream::new(rx))
        .await
        .ok()?
        .into_inner();
    let _welcome = inbound.message().await;
    let request = wire::WorkerMessage {
        message: Some(wire::worker_message::Message::Request(wire::WorkRequest {
            free_slots: 1,
        })),
    };
    tx.send(request).await.unwrap();
    // The run's context comes once, before the first task that names it.
    let mut context = None;
    let task = loop {
        match tokio::time::timeout(Duration::from_secs(10), inbound.message())
            .await
            .unwrap_or(Ok(None))
        {
            Ok(Some(wire::MasterMessage {
                message: Some(wire::master_message::Message::Context(c)),
            })) => context = Some(c.context_id),
            Ok(Some(wire::MasterMessage {
                message: Some(wire::master_message::Message::Task(task)),
            })) => break task,
            _ => return None,
        }
    };
    assert_eq!(
        context,
        Some(task.context_id),
        "the task's run context was sent before it"
    );
    let id = task.task_id;
    let good = wire::Evaluation {
        status: wire::Status::Ok as i32,
        fitness: 0.0,
        movement_trace: vec![0.0; 100],
        ..Default::default()
    };
    let result = |task_id, evaluation, trace| wire::TaskResult {
        task_id,
        evaluation,
        seconds: 0.0,
        trace,
    };
    let answer = match behaviour {
        Rogue::WrongTaskId => result(id + 1_000_000, Some(good), None),
        Rogue::NanFitness => result(
            id,
            Some(wire::Evaluation {
                fitness: f64::NAN,
                ..good
            }),
            None,
        ),
        Rogue::NoEvaluation => result(id, None, None),
        Rogue::RaggedTrace => result(
            id,
            Some(good),
            Some(wire::Trace {
                steps: vec![
                    wire::TraceStep {
                        light_position: vec![0.0, 0.0, 1.0],
                        targets: vec![0.0, 0.0],
                        angles: vec![0.0, 0.0],
                        ..Default::default()
                    },
                    wire::TraceStep {
                        light_position: vec![0.0, 0.0, 1.0],
                        ..Default::default()
                    },
                ],
            }),
        ),
        Rogue::HugeFitness => result(
            id,
            Some(wire::Evaluation {
                fitness: 1e300,
                light: 1e300,
                ..good
            }),
            None,
        ),
        Rogue::ShortMovementTrace => result(
            id,
            Some(wire::Evaluation {
                movement_trace: vec![0.0; 3],
                ..good
            }),
            None,
        ),
        // Task 0 was answered in the first round: a duplicate, however
        // plausible.
        Rogue::Duplicate => {
            assert_ne!(id, 0);
            result(0, Some(good), None)
        }
        Rogue::DropsMidTask => return Some((id, None)),
        Rogue::GoesSilent => {
            tokio::time::sleep(HEARTBEAT_TIMEOUT + Duration::from_secs(2)).await;
            return Some((id, None));
        }
        Rogue::Oversized => result(
            id,
            Some(wire::Evaluation {
                movement_trace: vec![0.0; 2_200_000],
                ..good
            }),
            None,
        ),
    };
    let _ = tx
        .send(wire::WorkerMessage {
            message: Some(wire::worker_message::Message::Result(answer)),
        })
        .await;
    // The master ends a stream that sent garbage with an error status.
    let end = match tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match inbound.message().await {
                Ok(Some(_)) => continue,
                Ok(None) => return None,
                Err(status) => return Some(status),
            }
        }
    })
    .await
    {
        Ok(end) => end,
        Err(_) => panic!("{behaviour:?}: the master kept the stream open"),
    };
    Some((id, end))
}

const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(10);

/// A rogue client with the token, reconnecting under one name, tries each
/// kind of garbage; the run completes with the evaluations of a clean run,
/// every garbage result is answered with an error status, and the tasks it
/// dropped are not recorded as failed.
#[test]
fn malformed_results_do_no_harm() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, rogue) = (dir.path().join("whole"), dir.path().join("rogue"));
    let whole_rows = reference(&whole);
    // An honest worker runs the first round; it is then frozen (SIGSTOP)
    // while the rogue has its go, so the run cannot end before the rogue
    // is done, and thawed to finish the run.
    let (mut m, port, log) = idle_master(&rogue);
    let mut honest = Reaped(external_worker(port, "honest"));
    // Once the first round is committed, task 0 has been answered: the
    // rogue's duplicate of it comes too late.
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(rogue.join("evaluations.csv")).map_or(0, |t| t.lines().count())
        < 2
    {
        assert!(Instant::now() < deadline, "the first round never committed");
        std::thread::sleep(Duration::from_millis(20));
    }
    signal(&honest, "-STOP");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut refused = vec![];
    rt.block_on(async {
        let behaviours = [
            Rogue::WrongTaskId,
            Rogue::NanFitness,
            Rogue::NoEvaluation,
            Rogue::RaggedTrace,
            Rogue::HugeFitness,
            Rogue::ShortMovementTrace,
            Rogue::Duplicate,
            Rogue::Oversized,
            Rogue::DropsMidTask,
            Rogue::DropsMidTask,
            Rogue::DropsMidTask,
            Rogue::DropsMidTask,
            Rogue::GoesSilent,
        ];
        for behaviour in behaviours {
            let started = Instant::now();
            let session = rogue_session(port, behaviour).await;
            eprintln!("{behaviour:?}: {:?} after {:?}", session, started.elapsed());
            let (_, end) = session.unwrap_or_else(|| panic!("{behaviour:?}: no session"));
            if !matches!(behaviour, Rogue::DropsMidTask | Rogue::GoesSilent) {
                let status = end.unwrap_or_else(|| panic!("{behaviour:?} ended without an error"));
                assert_ne!(status.code(), tonic::Code::Ok, "{behaviour:?}");
                refused.push((behaviour, status.message().to_owned()));
            }
        }
    });
    signal(&honest, "-CONT");
    assert!(wait_for(&mut m, Duration::from_secs(120)).success());
    assert!(wait_for(&mut honest, Duration::from_secs(60)).success());
    for line in log.lock().unwrap().iter() {
        if ["WARN", "ERROR", "re-issued"]
            .iter()
            .any(|k| line.contains(k))
        {
            eprintln!("master: {line}");
        }
    }
    same_rows(&rows(&rogue), &whole_rows, "garbage never reached the run");
    assert!(refused.len() >= 5, "the rogue had a go: {refused:?}");
    let lines = log.lock().unwrap().clone();
    assert!(
        lines
            .iter()
            .any(|l| l.contains("rogue") && l.contains("result refused")),
        "a refusal names the worker"
    );
    assert!(!lines.iter().any(|l| l.contains("recorded as failed")));
}

#[test]
fn a_stalled_worker_does_not_stall_the_round() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, slow) = (dir.path().join("whole"), dir.path().join("slow"));
    let whole_rows = reference(&whole);
    // The sloth takes a task and is frozen (SIGSTOP) holding its lease: it
    // never answers, nor sends a heartbeat. Only then does a second worker
    // join, and the run must finish without the sloth.
    let (mut m, port, log) = idle_master(&slow);
    let (sloth, _) = stalling_worker(port, "sloth");
    signal(&sloth, "-STOP");
    let _honest = Reaped(external_worker(port, "honest"));
    let status = wait_for(&mut m, Duration::from_secs(120));
    signal(&sloth, "-CONT");
    drop(sloth);
    assert!(status.success());
    let lines = log.lock().unwrap().clone();
    assert!(
        lines
            .iter()
            .any(|l| l.contains("re-issued to a second worker"))
            || lines
                .iter()
                .any(|l| l.contains("sloth") && l.contains("missed its heartbeats")),
        "the frozen worker's task was taken over: {lines:?}"
    );
    assert_eq!(rows(&slow), whole_rows);
}

#[test]
fn remote_workers_can_use_tls() {
    let dir = tempfile::tempdir().unwrap();
    let key = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let (cert, private) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert, key.cert.pem()).unwrap();
    std::fs::write(&private, key.signing_key.serialize_pem()).unwrap();
    let (whole, secure) = (dir.path().join("whole"), dir.path().join("secure"));
    let whole_rows = reference(&whole);
    let out = secure.to_str().unwrap().to_owned();
    let (cert_s, key_s) = (
        cert.to_str().unwrap().to_owned(),
        private.to_str().unwrap().to_owned(),
    );
    let mut args: Vec<&str> = RUN.to_vec();
    // No local workers: only the TLS worker evaluates.
    args.extend([
        "--workers",
        "0",
        "--listen",
        "127.0.0.1:0",
        "--token",
        "sesame",
        "--tls-cert",
        &cert_s,
    ]);
    args.extend(["--tls-key", &key_s, "--out", &out]);
    let (mut m, port, _) = start_master(&args);
    // A plain-text client cannot talk to the TLS port.
    let plain = std::process::Command::new(binary("worker"))
        .args([
            "--master",
            &format!("http://127.0.0.1:{port}"),
            "--token",
            "sesame",
            "--retry-seconds",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!plain.status.success());
    let mut worker = std::process::Command::new(binary("worker"))
        .args([
            "--master",
            &format!("https://localhost:{port}"),
            "--token",
            "sesame",
            "--tls-ca",
        ])
        .arg(&cert)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    assert!(wait_for(&mut m, Duration::from_secs(120)).success());
    assert!(
        wait_for(&mut worker, Duration::from_secs(30)).success(),
        "the worker left when the master shut down"
    );
    assert_eq!(rows(&secure), whole_rows);
}

/// A master stopped before its run is over (SIGTERM, as compose or
/// systemd restart it) tells its workers to wait, not to leave: a remote
/// worker reconnects to the resumed master at the same address, the run
/// completes on it alone, identical to the run never stopped, and only then
/// does the worker leave.
#[test]
fn a_remote_worker_waits_for_a_restarted_master() {
    let dir = tempfile::tempdir().unwrap();
    const LONGER: [&str; 9] = [
        "run",
        "--env",
        "moving",
        "--evaluations",
        "1200",
        "--population",
        "24",
        "--seed",
        "3",
    ];
    let whole = dir.path().join("whole");
    run_ok(
        master()
            .args(LONGER)
            .args(["--threads", "2", "--out"])
            .arg(&whole),
    );
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let address = format!("127.0.0.1:{port}");
    let out = dir.path().join("restarted");
    let serve = ["--workers", "0", "--listen", &address, "--token", "sesame"];
    let (mut first, _, log) = spawn_announcing(
        master().args(LONGER).args(serve).arg("--out").arg(&out),
        "serving workers at ",
    );
    // Each evaluation takes at least 5 ms on the patient worker, so the
    // 1 104 evaluations after the first rounds take 5.5 s however fast
    // the machine is, and the stop lands mid-run.
    let (mut worker, worker_log) = spawn_logged(
        worker()
            .args([
                "--master",
                &format!("http://{address}"),
                "--token",
                "sesame",
            ])
            .args(["--name", "patient", "--retry-seconds", "60"])
            .env("PULVINUS_FAULT_DELAY_MS", "5"),
    );
    assert!(wait_for_line(&log, Duration::from_secs(60), |l| l
        .contains("worker joined")));
    let committed = || pulvinus_tests::committed(&out);
    let deadline = Instant::now() + Duration::from_secs(60);
    while committed() < 96 {
        assert!(Instant::now() < deadline, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    signal(&first, "-TERM");
    assert!(wait_for(&mut first, Duration::from_secs(60)).success());
    let stopped_at = committed();
    assert!(stopped_at < 1200, "the run ended before it was stopped");
    assert!(
        wait_for_line(&worker_log, Duration::from_secs(30), |l| l
            .contains("master stopping; reconnecting")),
        "the worker did not wait for the master: {:?}",
        worker_log.lock().unwrap()
    );
    assert!(
        worker.try_wait().unwrap().is_none(),
        "the worker left with a master that was only stopping"
    );
    let mut second = master()
        .arg("resume")
        .arg(&out)
        .args(serve)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    assert!(
        wait_for(&mut second, Duration::from_secs(180)).success(),
        "the resumed master's run, on the worker that waited for it"
    );
    assert!(
        wait_for(&mut worker, Duration::from_secs(30)).success(),
        "the worker left once the run was over"
    );
    same_rows(
        &rows(&out),
        &rows(&whole),
        &format!("stopped at {stopped_at}, resumed"),
    );
}

#[test]
fn sigterm_makes_a_worker_leave_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, left) = (dir.path().join("whole"), dir.path().join("left"));
    let whole_rows = reference(&whole);
    // The leaver is the run's only worker and holds a task when SIGTERM
    // comes; a second worker then finishes the run.
    let (mut m, port, log) = idle_master(&left);
    let (mut leaver, _) = stalling_worker(port, "leaver");
    signal(&leaver, "-TERM");
    assert!(
        wait_for(&mut leaver, Duration::from_secs(10)).success(),
        "SIGTERM ends the worker cleanly"
    );
    assert!(
        wait_for_line(&log, Duration::from_secs(5), |l| l.contains("leaver")
            && l.contains("worker lost")),
        "the master did not notice the leaver go: {:?}",
        log.lock().unwrap()
    );
    let _finisher = Reaped(external_worker(port, "finisher"));
    assert!(wait_for(&mut m, Duration::from_secs(120)).success());
    let lines = log.lock().unwrap().clone();
    let gone: Vec<&String> = lines
        .iter()
        .filter(|l| l.contains("leaver") && l.contains("worker lost"))
        .collect();
    assert_eq!(gone.len(), 1, "{gone:?}");
    assert!(
        !gone[0].contains("heartbeats") && !gone[0].contains(" 0 tasks requeued"),
        "noticed at once, not by a missed heartbeat, with its task: {gone:?}"
    );
    assert_eq!(rows(&left), whole_rows);
}

/// The processes whose parent is `pid`, with their command names.
fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut out = vec![];
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid …: comm may hold spaces, so split after ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let comm = stat[open + 1..close].to_owned();
        let ppid = stat[close + 2..].split_whitespace().nth(1);
        if ppid.and_then(|p| p.parse().ok()) == Some(pid) {
            out.push((child, comm));
        }
    }
    out
}

/// Alive: present and not a zombie (a reaper may be slow to collect it).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        stat.rfind(')')
            .and_then(|i| stat[i + 2..].split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X")
    })
}

/// Found by review: local workers outlived a `kill -9`'d master by about
/// 11 s (their retry loop), unable to rejoin the resumed master.
#[test]
fn local_workers_die_with_a_killed_master() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("long");
    let out = out.to_str().unwrap();
    let (mut m, _port, log) = start_master(&[
        "run",
        "--evaluations",
        "1000000",
        "--workers",
        "2",
        "--listen",
        "127.0.0.1:0",
        "--token",
        "sesame",
        "--out",
        out,
    ]);
    let deadline = Instant::now() + Duration::from_secs(60);
    while log
        .lock()
        .unwrap()
        .iter()
        .filter(|l| l.contains("worker joined"))
        .count()
        < 2
    {
        assert!(Instant::now() < deadline, "the local workers never joined");
        std::thread::sleep(Duration::from_millis(20));
    }
    let workers: Vec<u32> = children_of(m.id())
        .into_iter()
        .filter(|(_, comm)| comm == "worker")
        .map(|(pid, _)| pid)
        .collect();
    assert_eq!(workers.len(), 2, "{:?}", children_of(m.id()));
    m.kill().unwrap(); // SIGKILL: no destructor, no goodbye
    m.wait().unwrap();
    let killed = Instant::now();
    while workers.iter().any(|&w| alive(w)) {
        // They go within milliseconds (their stdin closes); the bound is
        // loose for a loaded machine, and the failure it guards against
        // was workers left running for good.
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "local workers still running {:?} after the master died",
            killed.elapsed()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!("local workers gone {:?} after the master", killed.elapsed());
}

/// Found by review: the retry deadline was checked only after a failed
/// try and its backoff, so `--retry-seconds 5` gave up after 6.3 s.
#[test]
fn a_worker_gives_up_at_its_retry_deadline() {
    // A port nobody listens on: bound, then released.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let worker = binary("worker"); // (may build it: not timed)
    let started = Instant::now();
    let out = std::process::Command::new(worker)
        .env("RUST_LOG", "info")
        .args([
            "--master",
            &format!("http://127.0.0.1:{port}"),
            "--retry-seconds",
            "5",
        ])
        .output()
        .unwrap();
    let took = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("no master at"), "{stderr}");
    // The pauses between tries fit in the retry period: the last one is
    // cut to what is left of it, not the backoff's full length.
    let pauses: Vec<Duration> = stderr
        .lines()
        .filter_map(|l| l.split("retrying in ").nth(1))
        .map(|p| parse_debug_duration(p.trim()))
        .collect();
    assert!(pauses.len() >= 4, "{stderr}");
    let paused: Duration = pauses.iter().sum();
    assert!(
        paused <= Duration::from_secs(5),
        "paused {paused:?}: {pauses:?}"
    );
    assert!(
        paused >= Duration::from_millis(4000),
        "gave up early, after pauses of {paused:?}: {pauses:?}"
    );
    // A loose bound on the whole: start-up and dials on a loaded machine.
    assert!(
        took >= Duration::from_millis(4900) && took < Duration::from_secs(15),
        "gave up after {took:?}"
    );
}

/// A `Duration` as its `Debug` writes it ("100ms", "1.6s", "12.5µs").
fn parse_debug_duration(text: &str) -> Duration {
    let split = text
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(text.len());
    let (number, unit) = text.split_at(split);
    let number: f64 = number
        .parse()
        .unwrap_or_else(|_| panic!("a duration: {text:?}"));
    let seconds = match unit {
        "s" => number,
        "ms" => number / 1e3,
        "µs" | "us" => number / 1e6,
        "ns" => number / 1e9,
        _ => panic!("a duration's unit: {text:?}"),
    };
    Duration::from_secs_f64(seconds)
}
