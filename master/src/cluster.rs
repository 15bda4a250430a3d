//! The master's side of the wire: the gRPC `Work` service in front of the
//! [`Scheduler`], and the supervisor of local worker processes.
//!
//! The handler is thin: it checks the hello (token, protocol version),
//! converts messages and hands them to the scheduler. A stream that breaks
//! (an oversized message, say) is ended with its error status, so the
//! worker learns why.

use anyhow::{Context, Result};
use pulvinus_common::proto::v1 as wire;
use pulvinus_proto::v1::master_server::{Master, MasterServer};
use pulvinus_proto::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tonic::{Request, Response, Status as RpcStatus, Streaming};

pub use crate::scheduler::{HEARTBEAT_INTERVAL, HEARTBEAT_TIMEOUT, Scheduler};

/// The `Work` service: the token it demands and the scheduler behind it.
#[derive(Clone)]
struct WorkService {
    scheduler: Scheduler,
    token: Arc<String>,
}

fn task_message(m: wire::master_message::Message) -> wire::MasterMessage {
    wire::MasterMessage { message: Some(m) }
}

type OutStream = Pin<Box<dyn Stream<Item = Result<wire::MasterMessage, RpcStatus>> + Send>>;

#[tonic::async_trait]
impl Master for WorkService {
    type WorkStream = OutStream;

    async fn work(
        &self,
        request: Request<Streaming<wire::WorkerMessage>>,
    ) -> Result<Response<OutStream>, RpcStatus> {
        let peer = request.remote_addr();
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
        let name = if hello.name.is_empty() {
            None
        } else {
            Some(hello.name.chars().take(200).collect::<String>())
        };
        // Failures are counted per worker: by name, or by address if unnamed
        // (so one unnamed client reconnecting is still one worker).
        let identity = name
            .clone()
            .or(peer.map(|a| a.ip().to_string()))
            .unwrap_or_else(|| "unnamed".into());
        let w = self.scheduler.join(
            name.unwrap_or_else(|| format!("worker-{}", identity)),
            identity,
            kind,
            hello.slots,
            tx.clone(),
        );
        let _ = tx
            .send(Ok(task_message(wire::master_message::Message::Welcome(
                wire::Welcome {
                    protocol_version: PROTOCOL_VERSION,
                    heartbeat_millis: HEARTBEAT_INTERVAL.as_millis() as u32,
                },
            ))))
            .await;
        let scheduler = self.scheduler.clone();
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
                    Err(e) => {
                        // An oversized or undecodable message: say so, rather
                        // than end the stream as if all were well.
                        let _ = tx.send(Err(e.clone())).await;
                        break format!("stream error: {}", e.message());
                    }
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
    service: &WorkService,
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
    let service = MasterServer::new(service.clone())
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
    let scheduler = Scheduler::new();
    let work = WorkService {
        scheduler: scheduler.clone(),
        token: Arc::new(token),
    };
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<MasterServer<Scheduler>>()
        .await;
    let (shutdown, shutdown_rx) = watch::channel(false);
    let loopback = SocketAddr::from(([127, 0, 0, 1], 0));
    let (local_address, local) = spawn_server(
        loopback,
        &work,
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
            spawn_server(public, &work, health_service, tls, shutdown_rx).await?;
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

/// Local worker processes, restarted when they die, killed on drop. Each
/// has a pipe from the master on its stdin and `--watch-stdin`, so a
/// master killed outright (no drop runs) still takes its workers with it.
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
                    let mut command = tokio::process::Command::new(&binary);
                    command
                        .args(["--master", &url, "--slots", "1", "--name", &format!("local-{i}"), "--retry-seconds", "10", "--watch-stdin"])
                        .env("PULVINUS_TOKEN", &token)
                        .kill_on_drop(true)
                        // Held open by this task, closed by the kernel if the
                        // master dies: the worker then leaves at once.
                        .stdin(std::process::Stdio::piped());
                    // Out of the terminal's process group: a Ctrl-C is the
                    // master's to handle (it finishes the round, then lets
                    // its workers go), not a signal that takes the workers
                    // from under it.
                    #[cfg(unix)]
                    command.process_group(0);
                    let child = command.spawn();
                    let (mut child, _lifeline) = match child {
                        Ok(mut c) => {
                            let lifeline = c.stdin.take();
                            (c, lifeline)
                        }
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
