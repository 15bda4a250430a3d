//! The worker's connection loop: dial the master, hold one bidirectional
//! stream, evaluate the tasks it sends, return results, send heartbeats.
//!
//! The loop is generic over an [`Evaluator`], so the simulation worker and
//! the hardware worker share it. A lost connection is retried (with
//! backoff, for a bounded time), so workers started before their master,
//! or kept across a master restart, find it; a master's `Shutdown` ends the
//! worker cleanly when the run is over, and is a pause before reconnecting
//! when only the master is stopping.

use crate::settings::PhysicsSettings;
use anyhow::{Context, Result, anyhow, bail};
use pulvinus_common::Genome;
use pulvinus_common::proto::v1 as wire;
use pulvinus_common::scenario::{Evaluation, Scenario, Status, Trace};
use pulvinus_proto::v1::master_client::MasterClient;
use pulvinus_proto::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// One task as the worker sees it, decoded and checked.
#[derive(Clone, Debug)]
pub struct TaskSpec {
    pub id: u64,
    pub genome: Genome,
    pub scenario: Scenario,
    pub physics: PhysicsSettings,
}

/// What an evaluator returns for a task.
#[derive(Clone, Debug)]
pub struct TaskOutcome {
    pub evaluation: Evaluation,
    /// A full trace, sent back with the result (the hardware worker's
    /// measured motion).
    pub trace: Option<Trace>,
}

/// An evaluator that cannot go on (a servo bus that failed): the worker
/// leaves, so the master gives the task to another worker.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct EvaluatorFailed(pub String);

/// Something that turns a task into an evaluation: the simulator, or the
/// servo bus. It runs on a blocking thread. An `Err` ends the worker.
pub trait Evaluator: Send + Sync + 'static {
    fn kind(&self) -> wire::WorkerKind;
    fn evaluate(&self, task: &TaskSpec) -> Result<TaskOutcome, EvaluatorFailed>;
}

/// The rapier3d simulator as an evaluator.
pub struct Simulator;

impl Evaluator for Simulator {
    fn kind(&self) -> wire::WorkerKind {
        wire::WorkerKind::Simulation
    }

    fn evaluate(&self, task: &TaskSpec) -> Result<TaskOutcome, EvaluatorFailed> {
        fault_injection(task.id);
        let evaluation = match pulvinus_common::develop(
            &task.genome,
            task.scenario.environment,
            &task.scenario.caps,
        ) {
            Ok(plan) => crate::sim::evaluate(&plan, &task.scenario, &task.physics),
            Err(e) => Evaluation::failed(Status::Failed(format!("genome does not develop: {e}"))),
        };
        Ok(TaskOutcome {
            evaluation,
            trace: None,
        })
    }
}

/// Fault injection for the cross-process tests, so that a test can act on
/// a worker at a known point of a run instead of after a guessed sleep:
///
/// - `PULVINUS_FAULT_ABORT_ON_TASK=N[,M…]`: the worker aborts (as a crash
///   would) when it is handed one of those tasks.
/// - `PULVINUS_FAULT_STALL_ON_TASK=N[,M…]` or `first`: the worker never
///   answers that task (or the first it is handed), holding its lease, and
///   says so on stderr (`fault injection: stalling on task N`) once it
///   holds it. Its connection stays alive.
/// - `PULVINUS_FAULT_DELAY_MS=N`: every evaluation takes at least N ms, so
///   that a run's length does not depend on how fast the machine is.
fn fault_injection(task: u64) {
    let names = |var: &str, task: u64| {
        std::env::var(var).is_ok_and(|spec| {
            spec.split(',')
                .any(|t| t.trim().parse() == Ok(task) || t.trim() == "first" && first_task())
        })
    };
    if names("PULVINUS_FAULT_ABORT_ON_TASK", task) {
        eprintln!("fault injection: aborting on task {task}");
        std::process::abort();
    }
    if names("PULVINUS_FAULT_STALL_ON_TASK", task) {
        eprintln!("fault injection: stalling on task {task}");
        loop {
            std::thread::park();
        }
    }
    if let Some(ms) = std::env::var("PULVINUS_FAULT_DELAY_MS")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        std::thread::sleep(Duration::from_millis(ms));
    }
}

/// Whether this is the first call in this process (the first task handed
/// to this worker), for `first` in the fault-injection variables.
fn first_task() -> bool {
    static TAKEN: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    !TAKEN.swap(true, std::sync::atomic::Ordering::SeqCst)
}

impl From<&PhysicsSettings> for wire::PhysicsSettings {
    fn from(s: &PhysicsSettings) -> Self {
        wire::PhysicsSettings {
            physics_dt: s.physics_dt,
            solver_iterations: s.solver_iterations as u32,
            length_unit: s.length_unit,
            contact_frequency: s.contact_frequency,
            friction: s.friction,
            contacts: s.contacts,
            stiffness: s.stiffness,
            damping: s.damping,
            max_linear_speed: s.max_linear_speed,
            max_angular_speed: s.max_angular_speed,
            step_budget: s.step_budget,
            servo_substeps: s.servo_substeps,
            engine: match s.engine {
                crate::settings::Engine::Rapier => wire::Engine::Rapier,
                crate::settings::Engine::Core => wire::Engine::Core,
            } as i32,
        }
    }
}

impl TryFrom<&wire::PhysicsSettings> for PhysicsSettings {
    type Error = anyhow::Error;
    fn try_from(w: &wire::PhysicsSettings) -> Result<Self> {
        let s = PhysicsSettings {
            physics_dt: w.physics_dt,
            solver_iterations: w.solver_iterations as usize,
            length_unit: w.length_unit,
            contact_frequency: w.contact_frequency,
            friction: w.friction,
            contacts: w.contacts,
            stiffness: w.stiffness,
            damping: w.damping,
            max_linear_speed: w.max_linear_speed,
            max_angular_speed: w.max_angular_speed,
            step_budget: w.step_budget,
            servo_substeps: w.servo_substeps,
            engine: match wire::Engine::try_from(w.engine) {
                Ok(wire::Engine::Unspecified | wire::Engine::Rapier) => {
                    crate::settings::Engine::Rapier
                }
                Ok(wire::Engine::Core) => crate::settings::Engine::Core,
                Err(_) => bail!(
                    "physics.engine {} is unknown: expected rapier or core",
                    w.engine
                ),
            },
        };
        s.validate().map_err(|e| anyhow!(e))?;
        Ok(s)
    }
}

/// What a run's tasks are evaluated under, decoded and checked once per
/// connection from the master's `RunContext`.
#[derive(Clone, Debug)]
pub struct RunSettings {
    pub scenario: Scenario,
    pub physics: PhysicsSettings,
}

/// Most run contexts one connection keeps (a grid of 288 runs sends 288;
/// each is a few hundred bytes).
pub const MAX_CONTEXTS: usize = 4096;

/// Decodes a run context, naming what is wrong.
pub fn decode_context(context: &wire::RunContext) -> Result<RunSettings> {
    let id = context.context_id;
    let scenario = context
        .scenario
        .as_ref()
        .ok_or_else(|| anyhow!("run context {id} has no scenario"))?;
    let physics = context
        .physics
        .as_ref()
        .ok_or_else(|| anyhow!("run context {id} has no physics settings"))?;
    Ok(RunSettings {
        scenario: Scenario::try_from(scenario)
            .with_context(|| format!("run context {id}: scenario"))?,
        physics: PhysicsSettings::try_from(physics).with_context(|| format!("run context {id}"))?,
    })
}

/// Decodes a task message under its run's context (`None` if the master
/// never sent the context it names), naming what is wrong.
pub fn decode_task(
    task: &wire::Task,
    context: Option<&Result<RunSettings, String>>,
) -> Result<TaskSpec> {
    let genome = task
        .genome
        .as_ref()
        .ok_or_else(|| anyhow!("task {} has no genome", task.task_id))?;
    let settings = match context {
        None => bail!(
            "task {} names run context {}, which the master never sent",
            task.task_id,
            task.context_id
        ),
        Some(Err(e)) => bail!("task {}: {e}", task.task_id),
        Some(Ok(settings)) => settings,
    };
    Ok(TaskSpec {
        id: task.task_id,
        genome: Genome::try_from(genome)
            .with_context(|| format!("task {}: genome", task.task_id))?,
        scenario: settings.scenario,
        physics: settings.physics,
    })
}

/// How a worker connects.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    /// The master's URL, e.g. `http://127.0.0.1:50051`.
    pub master: String,
    pub token: String,
    pub slots: u32,
    /// Tasks to ask for beyond `slots`, held ready in a queue.
    pub prefetch: u32,
    pub name: String,
    /// Keep trying to (re)connect for this long before giving up.
    pub retry_for: Duration,
    /// CA certificate (PEM) to verify a TLS master with; TLS is used when
    /// this is given or the URL is `https://`.
    pub tls_ca: Option<Vec<u8>>,
    /// The name the master's certificate is for (default: the URL's host).
    pub tls_domain: Option<String>,
    /// Leave when stdin closes: a master starts its local workers with a
    /// pipe on stdin, so they go with it even when it is killed outright.
    pub watch_stdin: bool,
}

/// The command-line flags of how a worker reaches its master, shared by
/// `worker` and `hardware-worker` (each adds `--master` its own way).
#[derive(clap::Args, Clone, Debug)]
pub struct ConnectArgs {
    /// The master's shared token.
    #[arg(
        long,
        env = "PULVINUS_TOKEN",
        default_value = "",
        hide_env_values = true
    )]
    pub token: String,
    /// A name for the master's logs and store (default: host and process id).
    #[arg(long)]
    pub name: Option<String>,
    /// Keep trying to reach the master for this many seconds before giving up.
    #[arg(long, default_value_t = 60)]
    pub retry_seconds: u64,
    /// Verify a TLS master with this CA certificate (PEM); use an https:// URL.
    #[arg(long)]
    pub tls_ca: Option<std::path::PathBuf>,
    /// The name on the master's certificate, if not the URL's host.
    #[arg(long)]
    pub tls_domain: Option<String>,
    /// Exit as soon as stdin closes. `master --workers N` starts its local
    /// workers with a pipe on stdin, so they die with it (within
    /// milliseconds, even after a `kill -9`).
    #[arg(long)]
    pub watch_stdin: bool,
}

impl ConnectArgs {
    /// The options for a worker with `slots` slots dialling `master`; the
    /// default name is `<host>:<pid>` followed by `name_suffix`.
    pub fn options(self, master: String, slots: u32, name_suffix: &str) -> Result<WorkerOptions> {
        // A URL that can never connect is refused now, not retried.
        if !(master.starts_with("http://") || master.starts_with("https://")) {
            bail!(
                "--master {master:?} has no scheme: write http://{master} (or https://{master} with --tls-ca)"
            );
        }
        if let Err(e) = tonic::transport::Endpoint::from_shared(master.clone()) {
            bail!("--master {master:?} is not a URL ({e}); expected http://host:port");
        }
        if master.starts_with("https://") && self.tls_ca.is_none() {
            bail!("an https:// master needs --tls-ca: the CA certificate that signed the master's");
        }
        let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".into());
        Ok(WorkerOptions {
            master,
            token: self.token,
            slots,
            prefetch: 0,
            name: self
                .name
                .unwrap_or_else(|| format!("{host}:{}{name_suffix}", std::process::id())),
            retry_for: Duration::from_secs(self.retry_seconds),
            tls_ca: self
                .tls_ca
                .as_ref()
                .map(|p| std::fs::read(p).with_context(|| format!("reading {}", p.display())))
                .transpose()?,
            tls_domain: self.tls_domain,
            watch_stdin: self.watch_stdin,
        })
    }
}

/// How often the connection is pinged, and how long a ping may go
/// unanswered before the master counts as gone.
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);
const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(10);

/// How long one dial may take, the name lookup included. tonic's connect
/// timeout covers only the TCP handshake: a lookup whose query was lost
/// (a compose network's DNS reloading as the master's container restarts)
/// waits out the resolver's own retries, 40 s in a podman network, while
/// the master is back within a second. The lookup cannot be cancelled (it
/// is getaddrinfo on a blocking thread), but the next try starts a fresh
/// one.
const DIAL_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a master may take to answer the hello: a live one answers at
/// once, and one that accepted the connection as it went down never will
/// (the worker then tries again, within its retry period).
const WELCOME_TIMEOUT: Duration = Duration::from_secs(10);

/// Why a session ended.
enum SessionEnd {
    /// The master said goodbye: the run is over, or only it is stopping.
    Shutdown { reason: String, run_over: bool },
}

/// Resolves on Ctrl-C or SIGTERM.
async fn termination() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => return std::future::pending().await,
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Resolves when stdin reaches its end (or fails), if `watch` is set.
async fn stdin_closed(watch: bool) {
    if !watch {
        return std::future::pending().await;
    }
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    // A plain thread: reading stdin blocks, and nothing else needs it.
    let spawned = std::thread::Builder::new()
        .name("watch-stdin".into())
        .spawn(move || {
            use std::io::Read;
            let mut sink = [0u8; 256];
            let mut stdin = std::io::stdin();
            while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
            let _ = tx.send(());
        });
    if spawned.is_err() {
        return std::future::pending().await;
    }
    let _ = rx.await;
}

/// Serves the master until it shuts down, reconnecting after failures. On
/// Ctrl-C or SIGTERM (or, with `watch_stdin`, when stdin closes) the stream
/// is closed at once, so the master requeues this worker's tasks without
/// waiting for missed heartbeats.
pub async fn serve(options: WorkerOptions, evaluator: Arc<dyn Evaluator>) -> Result<()> {
    tokio::select! {
        result = serve_until_shutdown(&options, evaluator) => result,
        _ = termination() => {
            tracing::info!("signal received; leaving the master");
            Ok(())
        }
        _ = stdin_closed(options.watch_stdin) => {
            tracing::info!("stdin closed: the master that started this worker is gone; leaving");
            Ok(())
        }
    }
}

async fn serve_until_shutdown(
    options: &WorkerOptions,
    evaluator: Arc<dyn Evaluator>,
) -> Result<()> {
    let mut backoff = Duration::from_millis(100);
    let mut failing_since: Option<Instant> = None;
    let mut ever_connected = false;
    loop {
        // Each try, connecting included, ends by the retry deadline.
        let left = failing_since.map_or(options.retry_for, |since| {
            options.retry_for.saturating_sub(since.elapsed())
        });
        let mut welcomed = false;
        let within = left.max(Duration::from_millis(200));
        let outcome = session(options, evaluator.clone(), within, &mut welcomed).await;
        if welcomed {
            ever_connected = true;
            // It was connected: a new failure starts a new retry period.
            failing_since = None;
            backoff = Duration::from_millis(100);
        }
        match outcome {
            // A worker its master started (watching its stdin) goes with
            // that master: a restarted master starts workers of its own.
            Ok(SessionEnd::Shutdown { reason, run_over }) if run_over || options.watch_stdin => {
                tracing::info!(reason, "master shut down; worker exiting");
                return Ok(());
            }
            Ok(SessionEnd::Shutdown { reason, .. }) => {
                // A master restarted by compose, systemd or a job script
                // comes back at the same address: wait for it as for a
                // lost connection.
                failing_since = Some(Instant::now());
                tracing::info!(
                    reason,
                    "master stopping; reconnecting for up to {:?}",
                    options.retry_for
                );
                // Not at once: the stopping master still listens for a moment.
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(e) => {
                if e.downcast_ref::<EvaluatorFailed>().is_some() {
                    return Err(e.context("the worker cannot evaluate any more"));
                }
                if let Some(status) = e.downcast_ref::<tonic::Status>()
                    && matches!(
                        status.code(),
                        tonic::Code::Unauthenticated | tonic::Code::FailedPrecondition
                    )
                {
                    // Refusals are final: retrying cannot fix a token or a version.
                    return Err(anyhow!(
                        "the master refused this worker: {}",
                        status.message()
                    ));
                }
                let since = *failing_since.get_or_insert_with(Instant::now);
                let left = options.retry_for.saturating_sub(since.elapsed());
                if left.is_zero() {
                    return Err(e.context(format!(
                        "no master at {} for {:?}",
                        options.master, options.retry_for
                    )));
                }
                let pause = backoff.min(left);
                let what = if ever_connected {
                    format!("connection to {} lost", options.master)
                } else {
                    format!("cannot reach {}", options.master)
                };
                tracing::warn!(
                    "{what}: {}; retrying in {pause:?}",
                    crate::cli::error_text(&e)
                );
                tokio::time::sleep(pause).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
        }
    }
}

/// The run contexts a connection was sent, by id: decoded, or why not.
type Contexts = std::collections::HashMap<u64, Arc<Result<RunSettings, String>>>;

type Job = (
    wire::Task,
    Option<Arc<Result<RunSettings, String>>>,
    mpsc::Sender<Result<wire::TaskResult, EvaluatorFailed>>,
);

/// One long-lived thread per slot, fed through a channel: evaluations run
/// on warm threads (a fresh thread per task measured 25 % slower, from cold
/// caches and allocator arenas), and the async side never blocks.
fn evaluation_threads(slots: u32, evaluator: Arc<dyn Evaluator>) -> std::sync::mpsc::Sender<Job> {
    let (tx, rx) = std::sync::mpsc::channel::<Job>();
    let rx = Arc::new(std::sync::Mutex::new(rx));
    for i in 0..slots.max(1) {
        let (rx, evaluator) = (rx.clone(), evaluator.clone());
        let spawned = std::thread::Builder::new()
            .name(format!("evaluate-{i}"))
            .spawn(move || {
                loop {
                    let job = rx.lock().map(|r| r.recv());
                    let Ok(Ok((task, context, done))) = job else {
                        return;
                    };
                    let start = Instant::now();
                    let outcome = match decode_task(&task, context.as_deref()) {
                        Ok(spec) => evaluator.evaluate(&spec),
                        Err(e) => Ok(TaskOutcome {
                            evaluation: Evaluation::failed(Status::Failed(format!("{e:#}"))),
                            trace: None,
                        }),
                    };
                    let result = outcome.map(|o| wire::TaskResult {
                        task_id: task.task_id,
                        evaluation: Some(wire::Evaluation::from(&o.evaluation)),
                        seconds: start.elapsed().as_secs_f64(),
                        trace: o.trace.as_ref().map(wire::Trace::from),
                    });
                    let _ = done.blocking_send(result);
                }
            });
        if let Err(e) = spawned {
            tracing::error!("cannot start evaluation thread {i}: {e}");
        }
    }
    tx
}

/// One connection to the master, from dialling to the end of its stream.
/// Dialling gives up after `connect_within`; `welcomed` is set once the
/// master accepted this worker. Long because it is the connection's one
/// event loop (messages in, results out, heartbeats), its state local.
async fn session(
    options: &WorkerOptions,
    evaluator: Arc<dyn Evaluator>,
    connect_within: Duration,
    welcomed: &mut bool,
) -> Result<SessionEnd> {
    let dial_within = DIAL_TIMEOUT.min(connect_within);
    let mut endpoint = tonic::transport::Endpoint::from_shared(options.master.clone())
        .with_context(|| {
            format!(
                "{:?} is not a master URL (expected http://host:port)",
                options.master
            )
        })?
        .connect_timeout(dial_within)
        // A master whose host vanished (a restarted container's old
        // address, a cut link) sends no reset: HTTP/2 pings notice it.
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true);
    if options.tls_ca.is_some() || options.master.starts_with("https://") {
        let Some(ca) = &options.tls_ca else {
            bail!("an https:// master needs --tls-ca: the CA certificate that signed the master's");
        };
        let mut tls = tonic::transport::ClientTlsConfig::new()
            .ca_certificate(tonic::transport::Certificate::from_pem(ca));
        if let Some(domain) = &options.tls_domain {
            tls = tls.domain_name(domain.clone());
        }
        endpoint = endpoint.tls_config(tls).context("configuring TLS")?;
    }
    let channel = tokio::time::timeout(dial_within, endpoint.connect())
        .await
        .map_err(|_| {
            anyhow!(
                "connecting to {} took over {dial_within:?} (looking up its name included)",
                options.master
            )
        })?
        .with_context(|| format!("connecting to {}", options.master))?;
    let mut client = MasterClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (tx, rx) = mpsc::channel::<wire::WorkerMessage>(256);
    let send = |m: wire::worker_message::Message| wire::WorkerMessage { message: Some(m) };
    let kind = evaluator.kind();
    tx.send(send(wire::worker_message::Message::Hello(wire::Hello {
        kind: kind as i32,
        slots: options.slots,
        protocol_version: PROTOCOL_VERSION,
        token: options.token.clone(),
        name: options.name.clone(),
        physics_fingerprint: if kind == wire::WorkerKind::Simulation {
            crate::fingerprint::physics_fingerprint().to_vec()
        } else {
            vec![]
        },
    })))
    .await?;
    let answer_within = connect_within.min(WELCOME_TIMEOUT);
    let mut inbound = tokio::time::timeout(answer_within, client.work(ReceiverStream::new(rx)))
        .await
        .map_err(|_| anyhow!("the master did not answer within {answer_within:?}"))?
        .map_err(anyhow::Error::new)?
        .into_inner();
    let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
    let (done_tx, mut done_rx) = mpsc::channel::<Result<wire::TaskResult, EvaluatorFailed>>(64);
    let jobs = evaluation_threads(options.slots, evaluator.clone());
    let mut contexts = Contexts::new();
    loop {
        tokio::select! {
            message = inbound.message() => {
                let message = message.map_err(anyhow::Error::new)?;
                let Some(message) = message.and_then(|m| m.message) else {
                    bail!("the master closed the stream");
                };
                match message {
                    wire::master_message::Message::Welcome(w) => {
                        if !*welcomed {
                            *welcomed = true;
                            let every = Duration::from_millis(w.heartbeat_millis.clamp(100, 60_000) as u64);
                            heartbeat = tokio::time::interval(every);
                            tx.send(send(wire::worker_message::Message::Request(wire::WorkRequest { free_slots: options.slots + options.prefetch }))).await?;
                        }
                    }
                    wire::master_message::Message::Context(context) => {
                        if contexts.len() >= MAX_CONTEXTS && !contexts.contains_key(&context.context_id) {
                            bail!("the master sent more than {MAX_CONTEXTS} run contexts on one connection");
                        }
                        let decoded = decode_context(&context).map_err(|e| format!("{e:#}"));
                        contexts.insert(context.context_id, Arc::new(decoded));
                    }
                    wire::master_message::Message::Task(task) => {
                        let context = contexts.get(&task.context_id).cloned();
                        if jobs.send((task, context, done_tx.clone())).is_err() {
                            bail!("the evaluation threads are gone");
                        }
                    }
                    wire::master_message::Message::Shutdown(s) => {
                        return Ok(SessionEnd::Shutdown {
                            reason: s.reason,
                            run_over: s.run_over,
                        });
                    }
                }
            }
            Some(result) = done_rx.recv() => {
                // A failed evaluator ends the session without answering:
                // the master hands the task to another worker.
                let result = result?;
                tx.send(send(wire::worker_message::Message::Result(result))).await?;
                tx.send(send(wire::worker_message::Message::Request(wire::WorkRequest { free_slots: 1 }))).await?;
            }
            _ = heartbeat.tick() => {
                tx.send(send(wire::worker_message::Message::Heartbeat(wire::Heartbeat {}))).await?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(context_id: u64) -> wire::Task {
        let genome = pulvinus_common::Variation::default().random_genome(
            &pulvinus_common::genome::DEFAULT_LAYOUT,
            &mut <pulvinus_common::SeededRng as rand::SeedableRng>::seed_from_u64(1),
        );
        wire::Task {
            task_id: 4,
            genome: Some(wire::Genome::from(&genome)),
            context_id,
        }
    }

    /// A task takes its scenario and physics from the run context it
    /// names; one that names a context never sent, or a bad one, is
    /// refused with the reason.
    #[test]
    fn tasks_are_decoded_under_their_run_context() {
        let context = wire::RunContext {
            context_id: 2,
            scenario: Some(wire::Scenario::from(&Scenario {
                energy_cost: 8.0,
                ..Scenario::default()
            })),
            physics: Some(wire::PhysicsSettings::from(&PhysicsSettings::default())),
        };
        let settings = decode_context(&context).map_err(|e| e.to_string());
        let spec = decode_task(&task(2), Some(&settings)).unwrap();
        assert_eq!(spec.scenario.energy_cost, 8.0);
        assert_eq!(spec.physics, PhysicsSettings::default());
        let e = decode_task(&task(3), None).unwrap_err().to_string();
        assert!(
            e.contains("run context 3") && e.contains("never sent"),
            "{e}"
        );
        let no_physics = wire::RunContext {
            physics: None,
            ..context
        };
        let bad = decode_context(&no_physics).map_err(|e| e.to_string());
        let e = decode_task(&task(2), Some(&bad)).unwrap_err().to_string();
        assert!(e.contains("no physics settings"), "{e}");
    }
}
