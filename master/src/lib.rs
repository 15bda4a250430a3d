//! The pulvinus master as a library, its rooms by concern, so that tests,
//! benches and other programs can drive evolution in-process instead of
//! through the `master` binary:
//! - evolution: [`ga`] (the steady-state GA as ask/tell), [`run`] (a run
//!   driven to its budget, stored and resumed), [`experiment`] (grids of
//!   conditions × seeds);
//! - distribution: [`scheduler`] (leases, failures, stragglers),
//!   [`cluster`] (the gRPC service, TLS, local worker supervision),
//!   [`result_check`] (what a worker's answer must satisfy);
//! - the store: [`store`] (run.db and its lock), [`progress`];
//! - analysis: [`report`], [`stats`];
//! - body-plan exports and the real robot: [`render`], [`urdf`],
//!   [`build_sheet`], [`validate`].
//!
//! `src/main.rs` is the command line over these.

pub mod build_sheet;
pub mod cluster;
pub mod experiment;
pub mod ga;
pub mod progress;
pub mod render;
pub mod report;
pub mod result_check;
pub mod run;
pub mod scheduler;
pub mod stats;
pub mod store;
pub mod urdf;
pub mod validate;
