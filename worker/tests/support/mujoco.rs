//! MuJoCo as a reference: the robot exported as MJCF with the servo model
//! as its actuators, run by `tools/mujoco_reference.py` (python3 with the
//! `mujoco` package) on the joint targets the simulator's own episode used.

#![allow(dead_code)]

use pulvinus_common::BodyPlan;
use pulvinus_common::scenario::Trace;
use pulvinus_worker::PhysicsSettings;
use pulvinus_worker::mjcf::{joint_name, mjcf};
use serde_json::{Value, json};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

/// MuJoCo's step for the reference, s.
pub const TIMESTEP: f64 = 1e-4;

/// One robot's episode in MuJoCo.
#[derive(Clone, Debug)]
pub struct MujocoRun {
    /// angles[k][j]: servo j at control step k, rad.
    pub angles: Vec<Vec<f64>>,
    /// MuJoCo steps with any contact.
    pub contact_steps: u64,
    pub largest_angle: f64,
    pub seconds: f64,
}

/// A job for the script: the robot, and the targets of `trace`.
pub fn job(
    plan: &BodyPlan,
    settings: &PhysicsSettings,
    control_period: f64,
    trace: &Trace,
) -> Value {
    let joints: Vec<String> = plan.joints.iter().map(joint_name).collect();
    let targets: Vec<&Vec<f64>> = trace.steps.iter().map(|s| &s.targets).collect();
    json!({
        "mjcf": mjcf(plan, settings, TIMESTEP),
        "joints": joints,
        "control_period": control_period,
        "stiffness": settings.stiffness as f64,
        "damping": settings.damping as f64,
        "max_speed": plan.joints.iter().map(|j| j.max_speed).collect::<Vec<f64>>(),
        "targets": targets,
    })
}

/// Runs jobs, split in order over one python process per core; the
/// MuJoCo version and the runs, in the jobs' order.
pub fn run(jobs: Vec<Value>) -> (String, Vec<MujocoRun>) {
    let processes = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.len())
        .max(1);
    let chunk = jobs.len().div_ceil(processes).max(1);
    let chunks: Vec<Vec<Value>> = jobs.chunks(chunk).map(|c| c.to_vec()).collect();
    let answers: Vec<(String, Vec<MujocoRun>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|c| scope.spawn(move || run_in_one_process(c)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let version = answers.first().map_or("?".to_string(), |a| a.0.clone());
    (version, answers.into_iter().flat_map(|a| a.1).collect())
}

/// Runs jobs in one python process.
fn run_in_one_process(jobs: Vec<Value>) -> (String, Vec<MujocoRun>) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/mujoco_reference.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python3 runs (the test script installs it with mujoco)");
    let input = serde_json::to_vec(&json!({ "jobs": jobs })).unwrap();
    child.stdin.take().unwrap().write_all(&input).unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{} failed", script.display());
    let value: Value = serde_json::from_slice(&output.stdout).unwrap();
    let runs = value["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| MujocoRun {
            angles: serde_json::from_value(r["angles"].clone()).unwrap(),
            contact_steps: r["contact_steps"].as_u64().unwrap(),
            largest_angle: r["largest_angle"].as_f64().unwrap(),
            seconds: r["seconds"].as_f64().unwrap(),
        })
        .collect();
    (value["mujoco"].as_str().unwrap_or("?").to_string(), runs)
}

/// Per servo, the RMS over the episode of the angle difference, rad.
pub fn servo_rms(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<f64> {
    let servos = a.first().map_or(0, |x| x.len());
    (0..servos)
        .map(|j| {
            let sum: f64 = a.iter().zip(b).map(|(x, y)| (x[j] - y[j]).powi(2)).sum();
            (sum / a.len() as f64).sqrt()
        })
        .collect()
}
