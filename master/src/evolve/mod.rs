//! Evolution: the search and the runs made of it.
//! - [`ga`]: the paper's steady-state GA as ask/tell, with its state for
//!   bit-for-bit resume, and MAP-Elites behind the same interface;
//! - [`archive`]: MAP-Elites' grid of behaviour cells (its descriptors);
//! - [`run`]: a run driven to its budget, its evaluations stored round by
//!   round, resumed from its last round;
//! - [`backend`]: where simulations run (threads, the cluster, a stand-in
//!   for tests), behind one trait;
//! - [`experiment`]: grids of conditions × seeds, each cell a run;
//! - [`progress`]: the bar (or log lines) a run or grid shows meanwhile.

pub mod archive;
pub mod backend;
pub mod experiment;
pub mod ga;
pub mod progress;
pub mod run;
