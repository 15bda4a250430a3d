//! The simulator's integration tests, as one test binary, with the
//! references they share (the support files, which the accuracy bench
//! reads too):
//! - [`golden`]: answers worked out by hand, determinism, failures;
//! - [`flower`]: the actuated flower on both engines;
//! - [`articulated`]: the articulated core against the Lagrangian model,
//!   and its scoring against rapier's;
//! - [`references`]: both engines against MuJoCo at 0.1 ms and the
//!   Lagrangian model, at the fidelity thresholds.

#[path = "../support/lagrangian.rs"]
mod lagrangian;
#[path = "../support/mujoco.rs"]
mod mujoco;
#[path = "../support/robots.rs"]
mod robots;
#[path = "../support/stats.rs"]
mod stats;

mod articulated;
mod flower;
mod golden;
mod references;
