//! The simulation's fingerprint: a SHA-256 of what this build's physics
//! computes for a few fixed robots, worked out once per process.
//!
//! A run gives the same rows on any number of workers because every worker
//! computes the same bits; a worker built from other physics code (an older
//! or newer pulvinus whose arithmetic changed, as the core's did when its
//! contact sweeps were rearranged) would change a run's results without a
//! word. The protocol version does not catch that: the messages stay the
//! same. So a simulation worker says its fingerprint when it connects and
//! the master, which links the same simulator, refuses one whose
//! fingerprint differs from its own. A hash of behaviour rather than a
//! version number, because nobody has to remember to bump it: any change
//! to the arithmetic of the engines, the controller, the light or the
//! scoring shows in the bits of these episodes.
//!
//! The robots: the speed bench's evolved robot (servos, panels, leaning
//! on the floor: contacts and rays) and a flower on the base (the wide
//! core, petals), each for one second of the moving light on both engines,
//! 10–20 ms in all on a release build.

use crate::{PhysicsSettings, RunOptions, run};
use pulvinus_common::scenario::{Evaluation, Scenario};
use pulvinus_common::{Genome, develop};
use sha2::{Digest, Sha256};
use std::sync::OnceLock;

/// The evolved robot of the speed bench (`benches/data/evolved-robot.json`).
const EVOLVED_ROBOT: &str = include_str!("../benches/data/evolved-robot.json");

/// This build's fingerprint (computed on first use, then kept).
pub fn physics_fingerprint() -> [u8; 32] {
    static FINGERPRINT: OnceLock<[u8; 32]> = OnceLock::new();
    *FINGERPRINT.get_or_init(compute)
}

/// A fingerprint in hex (as a run store records it).
pub fn hex(fingerprint: &[u8]) -> String {
    fingerprint.iter().map(|b| format!("{b:02x}")).collect()
}

/// The first bytes of a fingerprint in hex, to name it in a message.
pub fn short(fingerprint: &[u8]) -> String {
    if fingerprint.is_empty() {
        return "none".into();
    }
    hex(&fingerprint[..fingerprint.len().min(6)])
}

fn compute() -> [u8; 32] {
    let scenario = Scenario {
        episode_seconds: 1.0,
        ..Scenario::default()
    };
    let evolved =
        Genome::from_json_or_best(EVOLVED_ROBOT).expect("the bench's evolved robot parses");
    let mut hash = Sha256::new();
    for genome in [evolved, Genome::flower_on_base(0.5)] {
        let plan = develop(&genome, scenario.environment, &scenario.caps)
            .expect("the fingerprint's robots develop");
        for settings in [PhysicsSettings::default(), PhysicsSettings::rapier()] {
            let outcome = run(&plan, &scenario, &settings, RunOptions::default());
            hash_evaluation(&mut hash, &outcome.evaluation);
        }
    }
    hash.finalize().into()
}

/// Adds an evaluation's bits to `hash`: its status, its scores and its
/// movement trace (also the speed bench's digest of what it scored).
pub fn hash_evaluation(hash: &mut Sha256, e: &Evaluation) {
    hash.update(format!("{:?}", e.status).as_bytes());
    for x in [e.fitness, e.light, e.energy, e.angular_movement]
        .iter()
        .chain(&e.movement_trace)
    {
        hash.update(x.to_bits().to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fingerprint is the same on every call and tells the engines'
    /// results apart: it hashes episodes that move and score light.
    #[test]
    fn the_fingerprint_is_stable_and_hashes_moving_robots() {
        assert_eq!(physics_fingerprint(), physics_fingerprint());
        assert_eq!(physics_fingerprint(), compute());
        let evolved = Genome::from_json_or_best(EVOLVED_ROBOT).unwrap();
        let scenario = Scenario {
            episode_seconds: 1.0,
            ..Scenario::default()
        };
        let plan = develop(&evolved, scenario.environment, &scenario.caps).unwrap();
        let e = crate::evaluate(&plan, &scenario, &PhysicsSettings::default());
        assert!(e.light > 0.0 && e.angular_movement > 0.0, "{e:?}");
        assert_eq!(short(&physics_fingerprint()).len(), 12);
        assert_eq!(short(&[]), "none");
    }
}
