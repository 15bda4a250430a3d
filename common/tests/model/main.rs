//! The model's integration tests, as one test binary:
//! - [`properties`]: property tests over random genomes and operators;
//! - [`constrained_pen`]: what the constrained environment's pen allows;
//! - [`flower`]: the actuated flower against hand-worked poses.

mod constrained_pen;
mod flower;
mod properties;
