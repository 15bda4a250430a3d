//! The pulvinus master as a library, so that tests, benches and other
//! programs drive evolution in-process instead of through the `master`
//! binary. Its rooms, by concern:
//! - [`evolve`]: the GA, runs, experiment grids, progress;
//! - [`cluster`]: distribution to worker processes over gRPC (scheduler,
//!   service, server, local worker supervision);
//! - [`store`]: a run's files (run.db, evaluations.csv, best.json,
//!   summary.json) and its lock;
//! - [`analysis`]: reports and statistics;
//! - [`dashboard`]: the live page of runs (curves, workers, the best robot);
//! - [`export`]: pictures, URDF and build sheets of a developed robot;
//! - [`validate`]: the run's best robot on the real robot.
//!
//! `src/main.rs` is the command line over these.

pub mod analysis;
pub mod cluster;
pub mod commands;
pub mod dashboard;
pub mod evolve;
pub mod export;
pub mod store;
pub mod validate;
