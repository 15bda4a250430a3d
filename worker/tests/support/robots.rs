//! Robots the references are run on, shared by the tests and the accuracy
//! bench.

#![allow(dead_code)]

use pulvinus_common::catalogue::{Caps, ModuleKind};
use pulvinus_common::controller::{Network, NeuronKind};
use pulvinus_common::genome::{Rule, State};
use pulvinus_common::{BodyPlan, Environment, Genome, develop};

/// A genome state from its module, rules (face, child, orientation) and
/// network.
pub fn state(module: ModuleKind, rules: &[(u32, u32, u32)], net: Option<Network>) -> State {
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
        controller: net,
    }
}

/// A servo network whose output is the constant `out` (a step neuron over
/// the constant input): target 0.5·π·out.
pub fn constant(out: f64) -> Option<Network> {
    Some(Network::starting(NeuronKind::Step {
        threshold: 0.0,
        weight: out,
    }))
}

/// The torque-saturated two-servo arm: a servo on the base's top site
/// (target 27°), a second servo on its bracket (target 81°) carrying a cube
/// and a solar panel. The second servo's swing loads the first past its
/// 1.5 N·m, so the first is thrown beyond its target before it settles.
pub fn saturated_arm() -> BodyPlan {
    let genome = Genome {
        states: vec![
            state(ModuleKind::Base, &[(1, 1, 0)], None),
            state(ModuleKind::Servo, &[(0, 2, 0)], constant(0.3)),
            state(ModuleKind::Servo, &[(0, 3, 0)], constant(0.9)),
            state(ModuleKind::Cube, &[(0, 4, 0)], None),
            state(ModuleKind::Solar, &[], None),
        ],
    };
    let plan = develop(&genome, Environment::Stationary, &Caps::inventory()).unwrap();
    assert_eq!(plan.joints.len(), 2);
    assert_eq!(plan.panels.len(), 1);
    plan
}
