//! Property tests over thousands of random genomes and operator sequences:
//! development terminates within its caps, yields no overlapping module and
//! nothing below the floor; the JSON and protobuf forms round-trip exactly.

use proptest::prelude::*;
use pulvinus_common::catalogue::{Caps, ModuleKind};
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::geometry::CONTACT_TOLERANCE;
use pulvinus_common::{Environment, Genome, SeededRng, Variation, develop};
use rand::{RngExt, SeedableRng};

/// A genome made by a random genome followed by a sequence of operators
/// (0 morphology, 1 control, 2 crossover with another random genome, 3 a
/// whole offspring step), with aggressive rates so sequences wander far.
fn evolved_genome(seed: u64, ops: &[u8]) -> Genome {
    let mut rng = SeededRng::seed_from_u64(seed);
    let wild = Variation {
        morphology_rate: 0.4,
        control_rate: 0.5,
        crossover_rate: 0.3,
        ..Variation::default()
    };
    let mut g = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
    for op in ops {
        match op % 4 {
            0 => wild.mutate_morphology(&mut g, &mut rng),
            1 => wild.mutate_control(&mut g, &mut rng),
            2 => {
                let other = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
                wild.crossover(&mut g, &other, &mut rng);
            }
            _ => {
                let other = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
                g = wild.offspring(&g, &other, &mut rng);
            }
        }
    }
    g
}

fn environment(i: u8) -> Environment {
    Environment::ALL[i as usize % 4]
}

fn caps(seed: u64) -> Caps {
    let mut rng = SeededRng::seed_from_u64(seed ^ 0x5eed);
    let inventory = Caps::inventory();
    Caps {
        base: 1,
        cube: rng.random_range(0..=inventory.cube),
        servo: rng.random_range(0..=inventory.servo),
        solar: rng.random_range(0..=inventory.solar),
        flower: rng.random_range(0..=inventory.flower),
        total: rng.random_range(1..=inventory.total),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn development_respects_caps_floor_and_overlap(
        seed in any::<u64>(),
        ops in proptest::collection::vec(any::<u8>(), 0..30),
        env in any::<u8>(),
        capped in any::<bool>(),
    ) {
        let genome = evolved_genome(seed, &ops);
        prop_assert!(genome.validate().is_ok());
        let caps = if capped { caps(seed) } else { Caps::inventory() };
        let plan = develop(&genome, environment(env), &caps).unwrap();

        // Caps.
        prop_assert!(plan.modules.len() as u32 <= caps.total);
        for kind in ModuleKind::ALL {
            prop_assert!(plan.count(kind) <= caps.of(kind), "{kind}: {} > {}", plan.count(kind), caps.of(kind));
            let listed = plan.modules.iter().filter(|m| m.kind == kind).count() as u32;
            prop_assert_eq!(listed, plan.count(kind));
        }
        // Five iterations at most.
        prop_assert!(plan.modules.iter().all(|m| m.depth <= 5));
        // Floor: every module but the base stays above z = 0.
        for s in plan.shapes.iter().filter(|s| s.module != 0) {
            prop_assert!(s.obb.lowest_z() >= -CONTACT_TOLERANCE, "{} of module {} at z {}", s.name, s.module, s.obb.lowest_z());
        }
        // No two modules overlap; nothing enters an obstacle.
        for (i, a) in plan.shapes.iter().enumerate() {
            for b in &plan.shapes[i + 1..] {
                if a.module != b.module {
                    prop_assert!(!a.obb.overlaps(&b.obb), "module {} {} overlaps module {} {}", a.module, a.name, b.module, b.name);
                }
            }
            if a.module != 0 {
                for o in plan.environment.obstacles() {
                    prop_assert!(!a.obb.overlaps(&o));
                }
            }
        }
        // Structure: one segment per servo plus the base's; servo IDs 1..N in order.
        prop_assert_eq!(plan.segments.len(), plan.joints.len() + 1);
        for (k, j) in plan.joints.iter().enumerate() {
            prop_assert_eq!(j.servo_id as usize, k + 1);
            prop_assert!(j.parent_segment < j.child_segment);
        }
        prop_assert_eq!(plan.panels.len() as u32, plan.count(ModuleKind::Solar) + 5 * plan.count(ModuleKind::Flower));
        // Deterministic.
        prop_assert_eq!(&develop(&genome, environment(env), &caps).unwrap(), &plan);
    }

    #[test]
    fn json_and_protobuf_round_trip_exactly(seed in any::<u64>(), ops in proptest::collection::vec(any::<u8>(), 0..30)) {
        let genome = evolved_genome(seed, &ops);
        let from_json = Genome::from_json(&genome.to_json()).unwrap();
        prop_assert_eq!(&from_json, &genome);
        let from_proto = Genome::from_protobuf(&genome.to_protobuf()).unwrap();
        prop_assert_eq!(&from_proto, &genome);
        // Bit-exact floats, not just equal ones.
        prop_assert_eq!(from_json.to_json(), genome.to_json());
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_decoders(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = Genome::from_protobuf(&bytes);
        if let Ok(text) = std::str::from_utf8(&bytes) {
            let _ = Genome::from_json(text);
        }
    }
}

#[test]
fn body_plan_json_round_trips() {
    let mut rng = SeededRng::seed_from_u64(11);
    for _ in 0..50 {
        let g = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, Environment::Moving, &Caps::inventory()).unwrap();
        let text = serde_json::to_string(&plan).unwrap();
        let back: pulvinus_common::BodyPlan = serde_json::from_str(&text).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
    }
}
