//! # pulvinus-common
//!
//! The pure model of pulvinus, shared by the master, the workers and the
//! tools: synchronous, with no networking, threads or physics engine.
//!
//! - [`catalogue`]: the five module types, their geometry, faces and the
//!   lab inventory caps.
//! - [`genome`]: the context-sensitive L-system genome and its JSON format;
//!   [`proto`]: its protobuf wire form.
//! - [`develop`]: genome → [`body::BodyPlan`], the plain-data robot every
//!   downstream part (simulator, hardware worker, renderer, URDF, build
//!   sheet) reads.
//! - [`controller`]: the tiny sinusoid/step network that drives each servo.
//! - [`variation`]: random genomes, mutation and crossover, RNG passed in.
//! - [`environment`]: the four environments (light path, obstacles);
//!   [`scenario`]: what an evaluation is asked and answers, and its trace.
//! - [`geometry`]: poses and exact box tests; [`light`]: light and
//!   fitness from joint angles alone (for motion measured on hardware).

pub mod body;
mod bounded;
pub mod catalogue;
pub mod controller;
pub mod develop;
pub mod environment;
pub mod genome;
pub mod geometry;
pub mod light;
pub mod proto;
pub mod scenario;
pub mod variation;

pub use body::BodyPlan;
pub use catalogue::{Caps, ModuleKind};
pub use develop::develop;
pub use environment::Environment;
pub use genome::{Genome, GenomeError};
pub use variation::Variation;

pub use bounded::{MAX_RULES, MAX_STATES};

/// The RNG every seeded part of pulvinus uses: ChaCha8, portable and
/// serialisable (a run's checkpoint stores its state).
pub type SeededRng = rand_chacha::ChaCha8Rng;

/// Writes `bytes` to `path` through a temporary file and a rename, so a
/// crash leaves the old content or the new, never a torn file.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}
