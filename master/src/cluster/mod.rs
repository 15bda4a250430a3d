//! Distribution: evaluations on worker processes over gRPC.
//! - [`scheduler`]: which worker runs which task, and what happens when a
//!   worker dies, stalls or lies; it deals in domain types only;
//! - [`result_check`]: what a worker's answer must satisfy to be taken;
//! - [`service`]: the thin tonic handler in front of the scheduler;
//! - [`server`]: TLS, the listening ports and health checking;
//! - [`local`]: the supervisor of this machine's worker processes;
//! - [`health`]: the health check, asked as a client.

pub mod health;
pub mod local;
pub mod result_check;
pub mod scheduler;
pub mod server;
pub mod service;

pub use local::{LocalWorkers, worker_binary};
pub use scheduler::{HEARTBEAT_INTERVAL, HEARTBEAT_TIMEOUT, Scheduler};
pub use server::{Listen, Service, TlsFiles, serve};
