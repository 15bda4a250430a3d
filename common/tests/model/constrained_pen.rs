//! What the constrained environment's pen allows, as the model documents
//! it (docs/model.md, "Environments"): walls 0.15 × 0.01 × 0.12 centred
//! 0.075 from the base leave 140 mm between their inner faces, and a solar
//! panel is 141 mm long, so no panel fits inside the pen below the walls'
//! 12 cm tops: a panel has to be lifted above them first.

use pulvinus_common::catalogue::{Caps, ModuleKind};
use pulvinus_common::controller::{Network, NeuronKind};
use pulvinus_common::genome::{DEFAULT_LAYOUT, Rule, State};
use pulvinus_common::{BodyPlan, Environment, Genome, SeededRng, Variation, develop};
use rand::SeedableRng;

fn state(module: ModuleKind, rules: &[(u32, u32, u32)]) -> State {
    let controller = (module == ModuleKind::Servo).then(|| {
        Network::starting(NeuronKind::Sine {
            amplitude: 0.0,
            frequency: 0.0,
            phase: 0.0,
        })
    });
    State {
        module,
        rules: rules
            .iter()
            .map(|&(face, child, orientation)| Rule {
                face,
                child,
                orientation,
            })
            .collect(),
        controller,
    }
}

fn grow(states: Vec<State>, environment: Environment) -> BodyPlan {
    develop(&Genome { states }, environment, &Caps::inventory()).unwrap()
}

#[test]
fn the_pen_is_a_millimetre_narrower_than_a_panel() {
    let walls = Environment::Constrained.obstacles();
    let inner = walls
        .iter()
        .map(|w| w.centre().x.abs() - w.half_extents.x)
        .filter(|&x| x > 0.0)
        .fold(f64::INFINITY, f64::min);
    assert!((2.0 * inner - 0.140).abs() < 1e-12, "{inner}");
    let panel = grow(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Solar, &[]),
        ],
        Environment::Stationary,
    );
    let longest = panel
        .shapes
        .iter()
        .filter(|s| s.is_panel)
        .map(|s| 2.0 * s.obb.half_extents.max())
        .fold(0.0, f64::max);
    assert!((longest - 0.141).abs() < 1e-12, "{longest}");
}

/// A panel on the base's top site, in either orientation, or one cube up,
/// is refused for meeting a wall; on a servo (whose bracket top is 8 cm up)
/// with a cube on it, the panel clears the walls and is placed.
#[test]
fn panels_must_be_lifted_over_the_walls() {
    for orientation in [0, 1] {
        let flat = grow(
            vec![
                state(ModuleKind::Base, &[(1, 1, orientation)]),
                state(ModuleKind::Solar, &[]),
            ],
            Environment::Constrained,
        );
        assert_eq!(flat.panels.len(), 0);
        assert_eq!(flat.skipped.obstacle, 1);
    }
    let one_cube_up = grow(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Cube, &[(0, 2, 0)]),
            state(ModuleKind::Solar, &[]),
        ],
        Environment::Constrained,
    );
    assert_eq!(one_cube_up.panels.len(), 0);
    let lifted = grow(
        vec![
            state(ModuleKind::Base, &[(1, 1, 0)]),
            state(ModuleKind::Servo, &[(0, 2, 0)]),
            state(ModuleKind::Cube, &[(0, 3, 0)]),
            state(ModuleKind::Solar, &[]),
        ],
        Environment::Constrained,
    );
    assert_eq!(lifted.panels.len(), 1);
}

/// Over thousands of random genomes, every panel placed in the pen reaches
/// above the walls' tops.
#[test]
fn no_panel_lies_below_the_wall_tops() {
    let v = Variation::default();
    let mut rng = SeededRng::seed_from_u64(3);
    let mut panels = 0;
    for _ in 0..3000 {
        let g = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
        let plan = develop(&g, Environment::Constrained, &Caps::inventory()).unwrap();
        for shape in plan.shapes.iter().filter(|s| s.is_panel) {
            panels += 1;
            let highest = shape
                .obb
                .corners()
                .iter()
                .map(|c| c.z)
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                highest > 0.12,
                "a panel entirely below the walls' tops: {highest}"
            );
        }
    }
    assert!(panels > 100, "only {panels} panels grew");
}
