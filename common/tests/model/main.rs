//! The model's integration tests, as one test binary:
//! - [`properties`]: property tests over random genomes and operators;
//! - [`constrained_pen`]: what the constrained environment's pen allows.

mod constrained_pen;
mod properties;
