//! # pulvinus-worker
//!
//! The simulation side of pulvinus: [`sim::run`] turns a body plan and a
//! scenario into an evaluation (fitness, light, energy, angular movement,
//! and on request a full trace) by stepping a rapier3d world built from the
//! body plan ([`world`]) with the tunables of [`settings`].
//!
//! The simulator knows nothing of gRPC; the worker binary's connection loop
//! (a later layer) calls it.

pub mod settings;
pub mod sim;
mod world;

pub use settings::PhysicsSettings;
pub use sim::{Outcome, RunOptions, Timing, bare_physics, evaluate, run};
