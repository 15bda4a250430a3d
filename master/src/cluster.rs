//! The master's side of the wire: the gRPC `Work` service, the scheduler
//! behind it, and the supervisor of local worker processes.
//!
//! The handler is thin: it checks the hello (token, protocol version),
//! converts messages and hands them to the [`Scheduler`], a plain state
//! object behind a std mutex that is never held across an `.await`.
//!
//! Scheduling: every task is leased to a worker when it asks for work. A
//! worker whose stream ends or whose heartbeats stop (a sweep every second)
//! loses its leases, and those tasks go back to the front of the queue. A
//! task that has taken down 3 workers is answered as failed (fitness 0,
//! with the reason) and the run goes on. A result for a task already
//! answered, or unknown, is dropped: the first answer wins. When the queue
//! is empty, an idle worker is given a copy of the longest-running leased
//! task once it has run for [`STRAGGLER_AFTER`] (at most two leases per
//! task), so one slow worker cannot stall a round. A result that does not decode (NaN fitness, missing fields)
//! is refused and its sender disconnected, as if it had crashed.

use anyhow::{Context, Result};
use pulvinus_common::proto::v1 as wire;
use pulvinus_common::scenario::{Evaluation, Status, Trace};
use pulvinus_proto::v1::master_server::{Master, MasterServer};
use pulvinus_proto::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION};
use std::collections::{HashMap, HashSet, VecDeque};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tokio_stream::Stream;
use tonic::{Request, Response, Status as RpcStatus, Streaming};

/// A worker that has been silent this long is taken for dead.
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(10);
/// Workers send heartbeats this often.
pub const HEARTBEAT_INTERVAL: Duration = Duration::from_millis(1000);
/// Worker losses a task may cause before it is recorded as failed.
pub const ALLOWED_FAILURES: u32 = 3;
/// Most simultaneous leases of one task (the original and one re-issue).
const MAX_LEASES: usize = 2;
/// A task leased this long ago may be re-issued to an idle worker. Tasks
/// take milliseconds; re-issuing every round's last task at once would only
/// duplicate work on a healthy cluster.
pub const STRAGGLER_AFTER: Duration = Duration::from_secs(2);

/// An answered task.
#[derive(Clone, Debug)]
pub struct Answer {
    pub task_id: u64,
    pub evaluation: Evaluation,
    /// The measured trace a hardware worker returns.
    pub trace: Option<Trace>,
    pub worker: String,
    pub seconds: f64,
}

struct TaskEntry {
    message: wire::Task,
    /// The kind of worker that may run it.
    kind: wire::WorkerKind,
    /// Workers currently holding it, and since when.
    leases: Vec<(u64, Instant)>,
    failures: u32,
}

struct WorkerEntry {
    name: String,
    kind: wire::WorkerKind,
    sender: mpsc::Sender<Result<wire::MasterMessage, RpcStatus>>,
    /// Tasks it runs at once; credits beyond them are for tasks held ready.
    slots: usize,
    free: u32,
    /// Tasks it was sent and has not answered, each with its place in the
    /// order of sending. A copy another worker answered first stays here
    /// until its own late result comes back: it still occupies a slot.
    leased: HashMap<u64, u64>,
    last_seen: Instant,
}

/// The scheduler's state.
#[derive(Default)]
struct State {
    queue: VecDeque<u64>,
    tasks: HashMap<u64, TaskEntry>,
    workers: HashMap<u64, WorkerEntry>,
    next_worker: u64,
    /// Tasks sent so far, to number each lease.
    sent: u64,
    answers: Vec<Answer>,
}

/// Leases tasks to workers and collects their answers.
#[derive(Clone)]
pub struct Scheduler {
    state: Arc<Mutex<State>>,
    /// Bumped whenever answers arrive.
    answered: Arc<watch::Sender<u64>>,
    token: Arc<String>,
    /// Set once the run is over: workers leaving then is expected.
    closing: Arc<std::sync::atomic::AtomicBool>,
}

fn task_message(m: wire::master_message::Message) -> wire::MasterMessage {
    wire::MasterMessage { message: Some(m) }
}

impl Scheduler {
    pub fn new(token: String) -> Self {
        let (answered, _) = watch::channel(0);
        Scheduler {
            state: Arc::new(Mutex::new(State::default())),
            answered: Arc::new(answered),
            token: Arc::new(token),
            closing: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Number of connected simulation workers.
    pub fn workers(&self) -> usize {
        self.workers_of(wire::WorkerKind::Simulation)
    }

    /// Number of connected workers of one kind.
    pub fn workers_of(&self, kind: wire::WorkerKind) -> usize {
        self.lock()
            .workers
            .values()
            .filter(|w| w.kind == kind)
            .count()
    }

    /// Queues tasks for simulation workers.
    pub fn submit(&self, tasks: Vec<wire::Task>) {
        self.submit_for(wire::WorkerKind::Simulation, tasks);
    }

    /// Queues tasks for workers of one kind: a hardware task goes only to
    /// a hardware worker, and is never run twice at once.
    pub fn submit_for(&self, kind: wire::WorkerKind, tasks: Vec<wire::Task>) {
        let mut state = self.lock();
        for t in tasks {
            state.queue.push_back(t.task_id);
            state.tasks.insert(
                t.task_id,
                TaskEntry {
                    message: t,
                    kind,
                    leases: vec![],
                    failures: 0,
                },
            );
        }
        Self::dispatch(&mut state);
    }

    /// Waits until every task in `ids` is answered, and returns the answers.
    pub async fn collect(&self, ids: &[u64]) -> HashMap<u64, Answer> {
        let wanted: HashSet<u64> = ids.iter().copied().collect();
        let mut got: HashMap<u64, Answer> = HashMap::new();
        let mut changes = self.answered.subscribe();
        loop {
            {
                let mut state = self.lock();
                let answers = std::mem::take(&mut state.answers);
                for a in answers {
                    if wanted.contains(&a.task_id) {
                        got.entry(a.task_id).or_insert(a);
                    }
                }
            }
            if got.len() == wanted.len() {
                return got;
            }
            let _ = tokio::time::timeout(Duration::from_millis(500), changes.changed()).await;
        }
    }

    fn answer(
        state: &mut State,
        task_id: u64,
        evaluation: Evaluation,
        trace: Option<Trace>,
        worker: String,
        seconds: f64,
    ) -> bool {
        if state.tasks.remove(&task_id).is_none() {
            return false;
        }
        state.queue.retain(|&t| t != task_id);
        state.answers.push(Answer {
            task_id,
            evaluation,
            trace,
            worker,
            seconds,
        });
        true
    }

    /// Hands queued tasks (or, with nothing queued, copies of the oldest
    /// running ones) to workers with free slots.
    fn dispatch(state: &mut State) {
        let worker_ids: Vec<u64> = state.workers.keys().copied().collect();
        let mut ids = worker_ids;
        ids.sort_unstable();
        for w in ids {
            while let Some(worker) = state.workers.get(&w) {
                if worker.free == 0 {
                    break;
                }
                let kind = worker.kind;
                let of_kind = |t: &u64| state.tasks.get(t).is_some_and(|e| e.kind == kind);
                let queued = state.queue.iter().position(of_kind);
                // A task held ready behind a busy slot waits for that slot;
                // near the end of a round an idle worker could have run it.
                // So ready-tasks are handed out only while the queue still
                // holds a task for every slot of this kind.
                let ready_task = worker.leased.len() >= worker.slots;
                if ready_task {
                    let slots: usize = state
                        .workers
                        .values()
                        .filter(|x| x.kind == kind)
                        .map(|x| x.slots)
                        .sum();
                    if state.queue.iter().filter(|t| of_kind(t)).count() <= slots {
                        break;
                    }
                }
                let next = match queued.and_then(|i| state.queue.remove(i)) {
                    Some(t) => Some(t),
                    None if ready_task => None,
                    None => state
                        .tasks
                        .iter()
                        .filter(|(id, e)| {
                            e.kind == wire::WorkerKind::Simulation
                                && kind == wire::WorkerKind::Simulation
                                && e.leases.len() < MAX_LEASES
                                && e.leases
                                    .first()
                                    .is_some_and(|(_, since)| since.elapsed() >= STRAGGLER_AFTER)
                                && !worker.leased.contains_key(id)
                        })
                        .min_by_key(|(id, e)| (e.leases[0].1, **id))
                        .map(|(id, _)| *id),
                };
                let Some(task_id) = next else { break };
                if let Some(entry) = state.tasks.get(&task_id)
                    && !entry.leases.is_empty()
                {
                    tracing::info!(
                        task_id,
                        "re-issued to a second worker: running for {:?}",
                        entry.leases[0].1.elapsed()
                    );
                }
                let Some(entry) = state.tasks.get_mut(&task_id) else {
                    continue;
                };
                let message =
                    task_message(wire::master_message::Message::Task(entry.message.clone()));
                let worker = state.workers.get_mut(&w).expect("present");
                if worker.sender.try_send(Ok(message)).is_err() {
                    // The stream is gone or full; the sweep will clean it up.
                    // (A straggler copy is still running elsewhere.)
                    if entry.leases.is_empty() {
                        state.queue.push_front(task_id);
                    }
                    break;
                }
                entry.leases.push((w, Instant::now()));
                worker.free -= 1;
                state.sent += 1;
                worker.leased.insert(task_id, state.sent);
            }
        }
    }

    /// Removes a worker; its leased tasks go back to the queue, or are
    /// answered as failed once they have taken down enough workers.
    fn lose_worker(&self, w: u64, why: &str) {
        let mut state = self.lock();
        let Some(worker) = state.workers.remove(&w) else {
            return;
        };
        // It ran its tasks in the order it was sent them, `slots` at a time:
        // the oldest were running, the rest only held ready, and only a task
        // that was running can have taken the worker down.
        let mut held: Vec<(u64, u64)> = worker.leased.iter().map(|(&t, &n)| (n, t)).collect();
        held.sort_unstable();
        let mut failed = vec![];
        let mut requeue = vec![];
        for (i, (_, task_id)) in held.into_iter().enumerate() {
            if let Some(entry) = state.tasks.get_mut(&task_id) {
                entry.leases.retain(|(holder, _)| *holder != w);
                if i < worker.slots {
                    entry.failures += 1;
                }
                if entry.failures >= ALLOWED_FAILURES {
                    failed.push((task_id, entry.failures));
                } else if entry.leases.is_empty() {
                    requeue.push(task_id);
                }
            }
        }
        if self.closing.load(std::sync::atomic::Ordering::SeqCst) {
            tracing::debug!(worker = worker.name, "worker left: {why}");
        } else {
            tracing::warn!(
                worker = worker.name,
                "worker lost: {why}; {} tasks requeued",
                requeue.len()
            );
        }
        for task_id in requeue.into_iter().rev() {
            state.queue.push_front(task_id);
        }
        let any_failed = !failed.is_empty();
        for (task_id, n) in failed {
            let reason = format!("task took down {n} workers (last: {why})");
            tracing::error!(task_id, "{reason}; recorded as failed");
            Self::answer(
                &mut state,
                task_id,
                Evaluation::failed(Status::Failed(reason)),
                None,
                "none".into(),
                0.0,
            );
        }
        Self::dispatch(&mut state);
        drop(state);
        if any_failed {
            self.answered.send_modify(|n| *n += 1);
        }
    }

    /// Drops workers that have missed their heartbeats.
    pub fn sweep(&self) {
        let silent: Vec<u64> = {
            let state = self.lock();
            state
                .workers
                .iter()
                .filter(|(_, w)| w.last_seen.elapsed() > HEARTBEAT_TIMEOUT)
                .map(|(id, _)| *id)
                .collect()
        };
        for w in silent {
            self.lose_worker(w, "missed its heartbeats");
        }
        // Stragglers become eligible for re-issue with time alone.
        Self::dispatch(&mut self.lock());
    }

    /// Tells every worker to leave.
    pub fn shutdown(&self, reason: &str) {
        self.closing
            .store(true, std::sync::atomic::Ordering::SeqCst);
        let state = self.lock();
        for w in state.workers.values() {
            let _ = w
                .sender
                .try_send(Ok(task_message(wire::master_message::Message::Shutdown(
                    wire::Shutdown {
                        reason: reason.into(),
                    },
                ))));
        }
    }

    fn on_message(&self, w: u64, message: wire::worker_message::Message) -> Result<(), RpcStatus> {
        let mut state = self.lock();
        if let Some(worker) = state.workers.get_mut(&w) {
            worker.last_seen = Instant::now();
        }
        match message {
            wire::worker_message::Message::Hello(_) => {
                return Err(RpcStatus::invalid_argument("hello sent twice"));
            }
            wire::worker_message::Message::Heartbeat(_) => {}
            wire::worker_message::Message::Request(r) => {
                if let Some(worker) = state.workers.get_mut(&w) {
                    worker.free = (worker.free + r.free_slots).min(1024);
                }
                Self::dispatch(&mut state);
            }
            wire::worker_message::Message::Result(r) => {
                let holds = state
                    .workers
                    .get(&w)
                    .is_some_and(|worker| worker.leased.contains_key(&r.task_id));
                if holds && let Some(worker) = state.workers.get_mut(&w) {
                    // Answered or not, the slot it took is free again.
                    worker.leased.remove(&r.task_id);
                }
                if !state.tasks.contains_key(&r.task_id) || !holds {
                    tracing::debug!(
                        task_id = r.task_id,
                        "late, duplicate or unknown result dropped"
                    );
                    return Ok(());
                }
                let evaluation = r
                    .evaluation
                    .as_ref()
                    .ok_or_else(|| {
                        RpcStatus::invalid_argument(format!(
                            "result for task {} has no evaluation",
                            r.task_id
                        ))
                    })
                    .and_then(|e| {
                        Evaluation::try_from(e).map_err(|e| {
                            RpcStatus::invalid_argument(format!(
                                "result for task {}: {e}",
                                r.task_id
                            ))
                        })
                    })?;
                let trace = r
                    .trace
                    .as_ref()
                    .map(Trace::try_from)
                    .transpose()
                    .map_err(|e| {
                        RpcStatus::invalid_argument(format!(
                            "result for task {}: trace: {e}",
                            r.task_id
                        ))
                    })?;
                let seconds = if r.seconds.is_finite() {
                    r.seconds.max(0.0)
                } else {
                    0.0
                };
                let name = state
                    .workers
                    .get(&w)
                    .map(|x| x.name.clone())
                    .unwrap_or_default();
                Self::answer(&mut state, r.task_id, evaluation, trace, name, seconds);
                drop(state);
                self.answered.send_modify(|n| *n += 1);
            }
        }
        Ok(())
    }
}

type OutStream = Pin<Box<dyn Stream<Item = Result<wire::MasterMessage, RpcStatus>> + Send>>;

#[tonic::async_trait]
impl Master for Scheduler {
    type WorkStream = OutStream;

    async fn work(
        &self,
        request: Request<Streaming<wire::WorkerMessage>>,
    ) -> Result<Response<OutStream>, RpcStatus> {
        let mut inbound = request.into_inner();
        let first = tokio::time::timeout(HEARTBEAT_TIMEOUT, inbound.message())
            .await
            .map_err(|_| RpcStatus::deadline_exceeded("no hello"))??
            .and_then(|m| m.message);
        let Some(wire::worker_message::Message::Hello(hello)) = first else {
            return Err(RpcStatus::invalid_argument(
                "the first message must be a hello",
            ));
        };
        if hello.protocol_version != PROTOCOL_VERSION {
            return Err(RpcStatus::failed_precondition(format!(
                "this worker speaks protocol version {}; the master speaks {PROTOCOL_VERSION}: run matching pulvinus builds",
                hello.protocol_version
            )));
        }
        if !constant_time_eq(hello.token.as_bytes(), self.token.as_bytes()) {
            return Err(RpcStatus::unauthenticated(
                "wrong token: give the master's with --token or PULVINUS_TOKEN",
            ));
        }
        let kind = match wire::WorkerKind::try_from(hello.kind) {
            Ok(k @ (wire::WorkerKind::Simulation | wire::WorkerKind::Hardware)) => k,
            _ => {
                return Err(RpcStatus::failed_precondition(format!(
                    "unknown worker kind {}: expected simulation or hardware",
                    hello.kind
                )));
            }
        };
        let (tx, rx) = mpsc::channel(1024);
        let w = {
            let mut state = self.lock();
            state.next_worker += 1;
            let w = state.next_worker;
            let name = if hello.name.is_empty() {
                format!("worker-{w}")
            } else {
                hello.name.chars().take(200).collect()
            };
            tracing::info!(
                worker = name,
                slots = hello.slots,
                kind = kind.as_str_name(),
                "worker joined"
            );
            state.workers.insert(
                w,
                WorkerEntry {
                    name,
                    kind,
                    sender: tx.clone(),
                    slots: hello.slots.max(1) as usize,
                    free: 0,
                    leased: HashMap::new(),
                    last_seen: Instant::now(),
                },
            );
            w
        };
        let _ = tx
            .send(Ok(task_message(wire::master_message::Message::Welcome(
                wire::Welcome {
                    protocol_version: PROTOCOL_VERSION,
                    heartbeat_millis: HEARTBEAT_INTERVAL.as_millis() as u32,
                },
            ))))
            .await;
        let scheduler = self.clone();
        tokio::spawn(async move {
            let why = loop {
                match inbound.message().await {
                    Ok(Some(wire::WorkerMessage { message: Some(m) })) => {
                        if let Err(status) = scheduler.on_message(w, m) {
                            let _ = tx.send(Err(status.clone())).await;
                            break format!("sent a bad message: {}", status.message());
                        }
                    }
                    Ok(Some(_)) => {}
                    Ok(None) => break "closed its stream".to_string(),
                    Err(e) => break format!("stream error: {}", e.message()),
                }
            };
            scheduler.lose_worker(w, &why);
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A running master service.
pub struct Service {
    pub scheduler: Scheduler,
    /// The loopback address local workers dial (plain gRPC).
    pub local_address: SocketAddr,
    /// The address remote workers dial, if the master serves them.
    pub public_address: Option<SocketAddr>,
    shutdown: watch::Sender<bool>,
    servers: Vec<tokio::task::JoinHandle<()>>,
}

/// A certificate and its private key (PEM files) for serving over TLS.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// Where the master listens: always on a loopback port for its own local
/// workers, and at `public` (over TLS when given) for remote ones.
#[derive(Clone, Debug, Default)]
pub struct Listen {
    pub public: Option<SocketAddr>,
    pub tls: Option<TlsFiles>,
}

async fn spawn_server(
    listen: SocketAddr,
    scheduler: &Scheduler,
    health: tonic_health::pb::health_server::HealthServer<
        impl tonic_health::pb::health_server::Health,
    >,
    tls: Option<tonic::transport::ServerTlsConfig>,
    mut shutdown: watch::Receiver<bool>,
) -> Result<(SocketAddr, tokio::task::JoinHandle<()>)> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("binding {listen}"))?;
    let address = listener.local_addr()?;
    let service = MasterServer::new(scheduler.clone())
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls).context("configuring TLS")?;
    }
    // Small messages both ways: without TCP_NODELAY, Nagle's algorithm and
    // delayed ACKs hold tasks and results back by milliseconds.
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let server = tokio::spawn(async move {
        let result = builder
            .add_service(health)
            .add_service(service)
            .serve_with_incoming_shutdown(incoming, async move {
                let _ = shutdown.wait_for(|stop| *stop).await;
            })
            .await;
        if let Err(e) = result {
            tracing::error!("gRPC server on {address} stopped: {e}");
        }
    });
    Ok((address, server))
}

/// Serves the Work stream and gRPC health checking.
pub async fn serve(listen: Listen, token: String) -> Result<Service> {
    let scheduler = Scheduler::new(token);
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<MasterServer<Scheduler>>()
        .await;
    let (shutdown, shutdown_rx) = watch::channel(false);
    let loopback = SocketAddr::from(([127, 0, 0, 1], 0));
    let (local_address, local) = spawn_server(
        loopback,
        &scheduler,
        health_service.clone(),
        None,
        shutdown_rx.clone(),
    )
    .await?;
    let mut servers = vec![local];
    let mut public_address = None;
    if let Some(public) = listen.public {
        let tls = match &listen.tls {
            Some(files) => {
                let read = |p: &PathBuf| {
                    std::fs::read(p).with_context(|| format!("reading {}", p.display()))
                };
                let identity =
                    tonic::transport::Identity::from_pem(read(&files.cert)?, read(&files.key)?);
                Some(tonic::transport::ServerTlsConfig::new().identity(identity))
            }
            None => None,
        };
        let secure = tls.is_some();
        let (address, server) =
            spawn_server(public, &scheduler, health_service, tls, shutdown_rx).await?;
        tracing::info!(%address, tls = secure, "master listening for remote workers");
        public_address = Some(address);
        servers.push(server);
    }
    let sweeper = scheduler.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tick.tick().await;
            sweeper.sweep();
        }
    });
    Ok(Service {
        scheduler,
        local_address,
        public_address,
        shutdown,
        servers,
    })
}

impl Service {
    /// Says goodbye to the workers and stops serving.
    pub async fn stop(self) {
        self.scheduler.shutdown("the run is over");
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = self.shutdown.send(true);
        for server in self.servers {
            let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
        }
    }
}

/// Local worker processes, restarted when they die, killed on drop.
pub struct LocalWorkers {
    stop: Arc<std::sync::atomic::AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

/// The `worker` binary beside this `master`.
pub fn worker_binary() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the master binary")?;
    let path = exe.with_file_name(if cfg!(windows) {
        "worker.exe"
    } else {
        "worker"
    });
    anyhow::ensure!(
        path.exists(),
        "no worker binary beside the master at {}",
        path.display()
    );
    Ok(path)
}

impl LocalWorkers {
    /// Starts `count` workers against `master_url`.
    pub fn start(count: usize, master_url: &str, token: &str) -> Result<Self> {
        let binary = worker_binary()?;
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut tasks = Vec::new();
        for i in 0..count {
            let (binary, url, token, stop) = (
                binary.clone(),
                master_url.to_owned(),
                token.to_owned(),
                stop.clone(),
            );
            tasks.push(tokio::spawn(async move {
                let mut restarts = 0u32;
                while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                    let child = tokio::process::Command::new(&binary)
                        .args(["--master", &url, "--slots", "1", "--name", &format!("local-{i}"), "--retry-seconds", "10"])
                        .env("PULVINUS_TOKEN", &token)
                        .kill_on_drop(true)
                        .stdin(std::process::Stdio::null())
                        .spawn();
                    let mut child = match child {
                        Ok(c) => c,
                        Err(e) => {
                            tracing::error!("cannot start worker {i}: {e}");
                            tokio::time::sleep(Duration::from_secs(1)).await;
                            continue;
                        }
                    };
                    loop {
                        tokio::select! {
                            status = child.wait() => {
                                if !stop.load(std::sync::atomic::Ordering::SeqCst) {
                                    restarts += 1;
                                    tracing::warn!("local worker {i} exited ({status:?}); restarting (restart {restarts})");
                                    tokio::time::sleep(Duration::from_millis(200)).await;
                                }
                                break;
                            }
                            _ = tokio::time::sleep(Duration::from_millis(200)) => {
                                if stop.load(std::sync::atomic::Ordering::SeqCst) {
                                    let _ = tokio::time::timeout(Duration::from_secs(3), child.wait()).await;
                                    let _ = child.kill().await;
                                    return;
                                }
                            }
                        }
                    }
                }
            }));
        }
        Ok(LocalWorkers { stop, tasks })
    }

    /// From now on, workers that exit are not restarted.
    pub fn begin_stop(&self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
    }

    /// Stops the workers (they were told to shut down; stragglers are killed).
    pub async fn stop(self) {
        self.begin_stop();
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn worker(
        state: &mut State,
        id: u64,
        credits: u32,
    ) -> mpsc::Receiver<Result<wire::MasterMessage, RpcStatus>> {
        let (sender, receiver) = mpsc::channel(64);
        state.workers.insert(
            id,
            WorkerEntry {
                name: format!("w{id}"),
                kind: wire::WorkerKind::Simulation,
                sender,
                slots: 1,
                free: credits,
                leased: HashMap::new(),
                last_seen: Instant::now(),
            },
        );
        receiver
    }

    fn queue(state: &mut State, ids: std::ops::Range<u64>) {
        for task_id in ids {
            state.queue.push_back(task_id);
            state.tasks.insert(
                task_id,
                TaskEntry {
                    message: wire::Task {
                        task_id,
                        ..Default::default()
                    },
                    kind: wire::WorkerKind::Simulation,
                    leases: vec![],
                    failures: 0,
                },
            );
        }
    }

    /// Each one-slot worker asks for two tasks (one to run, one held ready).
    #[test]
    fn ready_tasks_go_out_while_the_queue_is_long() {
        let mut state = State::default();
        let _a = worker(&mut state, 1, 2);
        let _b = worker(&mut state, 2, 2);
        queue(&mut state, 0..10);
        Scheduler::dispatch(&mut state);
        assert_eq!(state.workers[&1].leased.len(), 2);
        assert_eq!(state.workers[&2].leased.len(), 2);
        assert_eq!(state.queue.len(), 6);
    }

    /// Near the end of a round a ready task could wait behind a long
    /// evaluation while another worker sits idle: only free slots are fed.
    #[test]
    fn the_last_tasks_of_a_round_go_only_to_free_slots() {
        let mut state = State::default();
        let _a = worker(&mut state, 1, 2);
        let _b = worker(&mut state, 2, 2);
        queue(&mut state, 0..3);
        Scheduler::dispatch(&mut state);
        // Worker 1 takes one to run and, with 2 left for 2 slots, no more;
        // worker 2 takes one to run; the last waits for whoever frees first.
        assert_eq!(state.workers[&1].leased.len(), 1);
        assert_eq!(state.workers[&2].leased.len(), 1);
        assert_eq!(state.queue.len(), 1);
        assert_eq!(state.workers[&1].free, 1, "the credit is kept for later");
    }

    fn result(task_id: u64) -> wire::worker_message::Message {
        wire::worker_message::Message::Result(wire::TaskResult {
            task_id,
            evaluation: Some(wire::Evaluation::from(&Evaluation::failed(Status::Failed(
                "test".into(),
            )))),
            seconds: 0.01,
            trace: None,
        })
    }

    /// A worker that dies was running its oldest task; the one it held
    /// ready did not take it down and is not charged for it.
    #[test]
    fn only_the_running_task_is_charged_for_a_lost_worker() {
        let scheduler = Scheduler::new(String::new());
        let _a = worker(&mut scheduler.lock(), 1, 2);
        queue(&mut scheduler.lock(), 0..10);
        Scheduler::dispatch(&mut scheduler.lock());
        scheduler.lose_worker(1, "killed");
        let state = scheduler.lock();
        assert_eq!(state.tasks[&0].failures, 1);
        assert_eq!(state.tasks[&1].failures, 0);
        assert_eq!(
            state.queue.iter().take(3).copied().collect::<Vec<_>>(),
            [0, 1, 2]
        );
    }

    /// When a straggler's copy is answered elsewhere, the straggler is still
    /// busy with it: its slot stays taken until its own late result.
    #[test]
    fn a_late_copy_keeps_its_slot_until_it_answers() {
        let scheduler = Scheduler::new(String::new());
        let _a = worker(&mut scheduler.lock(), 1, 1);
        let _b = worker(&mut scheduler.lock(), 2, 0);
        queue(&mut scheduler.lock(), 0..1);
        Scheduler::dispatch(&mut scheduler.lock());
        {
            // Worker 2 got a copy of task 0 (as a straggler re-issue would).
            let mut state = scheduler.lock();
            state
                .tasks
                .get_mut(&0)
                .unwrap()
                .leases
                .push((2, Instant::now()));
            state.workers.get_mut(&2).unwrap().leased.insert(0, 99);
        }
        scheduler.on_message(2, result(0)).unwrap();
        assert!(scheduler.lock().workers[&1].leased.contains_key(&0));
        assert!(!scheduler.lock().workers[&2].leased.contains_key(&0));
        // Worker 1 asks for a ready task; with the queue short it gets none,
        // because its slot is still taken by the late copy.
        queue(&mut scheduler.lock(), 1..2);
        scheduler
            .on_message(
                1,
                wire::worker_message::Message::Request(wire::WorkRequest { free_slots: 1 }),
            )
            .unwrap();
        assert_eq!(scheduler.lock().workers[&1].leased.len(), 1);
        // Its late result frees the slot (and is otherwise dropped).
        scheduler.on_message(1, result(0)).unwrap();
        assert!(scheduler.lock().workers[&1].leased.is_empty());
        assert_eq!(scheduler.lock().answers.len(), 1, "the first answer wins");
    }
}
