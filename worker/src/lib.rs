//! # pulvinus-worker
//!
//! The simulation side of pulvinus: [`sim::run`] turns a body plan and a
//! scenario into an evaluation (fitness, light, energy, angular movement,
//! and on request a full trace) with the tunables of [`settings`], on the
//! engine they name: by default [`articulated`], the reduced-coordinate
//! core with MuJoCo's contacts, whose collision detection is [`collide`];
//! or a rapier3d world built from the body plan (`world.rs`). [`mjcf`]
//! exports a robot for the MuJoCo reference. [`fingerprint`] hashes what
//! this build's physics computes, so that a master refuses workers of
//! other physics.
//!
//! The simulator knows nothing of gRPC; [`client`] is the worker's
//! connection loop to the master, generic over an `Evaluator`, and the
//! `worker` binary runs it with the simulator.

pub mod articulated;
pub mod cli;
pub mod client;
pub mod collide;
pub mod fingerprint;
pub mod mjcf;
pub mod self_collision;
pub mod settings;
pub mod sim;
mod world;

pub use settings::PhysicsSettings;
pub use sim::{Outcome, RunOptions, Timing, bare_physics, evaluate, run};
