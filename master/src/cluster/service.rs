//! The gRPC `Master` service: a thin handler in front of the
//! [`Scheduler`]. It checks the hello (token, protocol version), converts
//! messages at the edge and hands them to the scheduler. A stream that
//! breaks (an oversized message, say) is ended with its error status, so
//! the worker learns why.

use super::result_check;
use super::scheduler::{
    FromWorker, HEARTBEAT_INTERVAL, HEARTBEAT_TIMEOUT, Refusal, Scheduler, ToWorker, WorkerKind,
};
use anyhow::Result;
use pulvinus_common::proto::v1 as wire;
use pulvinus_proto::PROTOCOL_VERSION;
use pulvinus_proto::v1::master_server::Master;
use std::pin::Pin;
use std::sync::Arc;
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tonic::{Request, Response, Status as RpcStatus, Streaming};

/// The `Work` service: the token it demands and the scheduler behind it.
#[derive(Clone)]
pub(super) struct WorkService {
    pub(super) scheduler: Scheduler,
    pub(super) token: Arc<String>,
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
        let kind = self.admit(&hello)?;
        // The stream's wire messages, and the scheduler's, put on the wire
        // by `forward`.
        let (tx, rx) = mpsc::channel(1024);
        let (to_worker, from_scheduler) = mpsc::channel(1024);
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
            to_worker,
        );
        let _ = tx
            .send(Ok(task_message(wire::master_message::Message::Welcome(
                wire::Welcome {
                    protocol_version: PROTOCOL_VERSION,
                    heartbeat_millis: HEARTBEAT_INTERVAL.as_millis() as u32,
                },
            ))))
            .await;
        tokio::spawn(forward(from_scheduler, tx.clone()));
        tokio::spawn(relay(self.scheduler.clone(), w, inbound, tx));
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

impl WorkService {
    /// Checks a hello (the protocol version, the token, a simulation
    /// worker's physics fingerprint) and returns the
    /// worker's kind; the status refuses it.
    fn admit(&self, hello: &wire::Hello) -> Result<WorkerKind, RpcStatus> {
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
            Ok(wire::WorkerKind::Simulation) => WorkerKind::Simulation,
            Ok(wire::WorkerKind::Hardware) => WorkerKind::Hardware,
            _ => {
                return Err(RpcStatus::failed_precondition(format!(
                    "unknown worker kind {}: expected simulation or hardware",
                    hello.kind
                )));
            }
        };
        // A simulation worker of other physics would change the run's
        // results without a word (`pulvinus_worker::fingerprint`).
        // Worked out (once per process) only when a simulation worker comes.
        if kind == WorkerKind::Simulation {
            let ours = pulvinus_worker::fingerprint::physics_fingerprint();
            if hello.physics_fingerprint != ours {
                use pulvinus_worker::fingerprint::short;
                return Err(RpcStatus::failed_precondition(format!(
                    "this worker's physics fingerprint is {}, the master's {}: its simulator computes other bits, so it would change the run's results; run workers of the master's pulvinus build",
                    short(&hello.physics_fingerprint),
                    short(&ours)
                )));
            }
        }
        Ok(kind)
    }
}

/// Hands a worker's messages to the scheduler until its stream ends or
/// breaks (then ends it with the error, so the worker learns why), and
/// drops the worker.
async fn relay(
    scheduler: Scheduler,
    w: u64,
    mut inbound: Streaming<wire::WorkerMessage>,
    tx: mpsc::Sender<Result<wire::MasterMessage, RpcStatus>>,
) {
    let why = loop {
        match inbound.message().await {
            Ok(Some(wire::WorkerMessage { message: Some(m) })) => {
                if let Err(refusal) = scheduler.on_message(w, from_wire(m)) {
                    let status = match &refusal {
                        Refusal::Gone(why) => RpcStatus::cancelled(why.clone()),
                        Refusal::Invalid(why) => RpcStatus::invalid_argument(why.clone()),
                    };
                    let _ = tx.send(Err(status)).await;
                    break format!("sent a bad message: {refusal}");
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
}

/// A worker's message as the scheduler takes it (a result decoded).
fn from_wire(m: wire::worker_message::Message) -> FromWorker {
    match m {
        wire::worker_message::Message::Hello(_) => FromWorker::Hello,
        wire::worker_message::Message::Heartbeat(_) => FromWorker::Heartbeat,
        wire::worker_message::Message::Request(r) => FromWorker::Request {
            free_slots: r.free_slots,
        },
        wire::worker_message::Message::Result(r) => FromWorker::Result(result_check::decode(&r)),
    }
}

/// The scheduler's messages for a worker, put on its stream as they come
/// (genomes turned into their wire form here, off the scheduler's lock).
async fn forward(
    mut from_scheduler: mpsc::Receiver<ToWorker>,
    tx: mpsc::Sender<Result<wire::MasterMessage, RpcStatus>>,
) {
    while let Some(m) = from_scheduler.recv().await {
        let m = match m {
            ToWorker::Context(c) => wire::master_message::Message::Context(wire::RunContext {
                context_id: c.id,
                scenario: Some(wire::Scenario::from(&c.scenario)),
                physics: Some(wire::PhysicsSettings::from(&c.physics)),
            }),
            ToWorker::Task {
                task_id,
                context_id,
                genome,
            } => wire::master_message::Message::Task(wire::Task {
                task_id,
                genome: Some(wire::Genome::from(&*genome)),
                context_id,
            }),
            ToWorker::Shutdown { reason, run_over } => {
                wire::master_message::Message::Shutdown(wire::Shutdown { reason, run_over })
            }
        };
        if tx.send(Ok(task_message(m))).await.is_err() {
            return;
        }
    }
}

/// Compares two secrets in time that does not depend on where they differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
