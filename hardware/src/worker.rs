//! The hardware worker: an [`Evaluator`] that runs each task on the
//! robot's servo bus instead of the simulator, for the master's shared
//! connection loop.
//!
//! It has one slot (there is one robot). Each task's genome is developed
//! under the task's scenario and replayed on the bus; the result is the
//! light-equivalent score of the measured motion with the measured trace.
//! A bus that fails (a servo that stops answering, a corrupt line, the
//! port gone, or a robot that does not match the body plan) ends the
//! worker after torque is off: the master then gives the task to another
//! worker rather than recording a bus fault as the robot's fitness.

use crate::bus::{Bus, BusOptions};
use crate::replay::{ReplayOptions, load_map, replay};
use pulvinus_common::proto::v1 as wire;
use pulvinus_common::scenario::{Evaluation, Status};
use pulvinus_worker::client::{Evaluator, EvaluatorFailed, TaskOutcome, TaskSpec};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// Runs tasks on the servo bus at `port`.
pub struct HardwareEvaluator {
    pub port: String,
    pub bus: BusOptions,
    /// A servo map (TOML) when bus IDs are not 1..N in development order.
    pub map: Option<PathBuf>,
    pub time_scale: f64,
    /// Raised on Ctrl-C or SIGTERM: stops a replay between steps.
    pub stop: Arc<AtomicBool>,
    /// Held while the robot moves, so the process can wait for torque to
    /// be off before it exits (see [`HardwareEvaluator::wait_idle`]).
    pub busy: Arc<Mutex<()>>,
}

impl HardwareEvaluator {
    /// Blocks until no replay is running: call before exiting, after
    /// raising `stop`, so the robot is never left with torque on.
    pub fn wait_idle(busy: &Mutex<()>) {
        drop(busy.lock().unwrap_or_else(|e| e.into_inner()));
    }
}

impl Evaluator for HardwareEvaluator {
    fn kind(&self) -> wire::WorkerKind {
        wire::WorkerKind::Hardware
    }

    fn evaluate(&self, task: &TaskSpec) -> Result<TaskOutcome, EvaluatorFailed> {
        let scenario = &task.scenario;
        let plan =
            match pulvinus_common::develop(&task.genome, scenario.environment, &scenario.caps) {
                Ok(plan) => plan,
                Err(e) => {
                    return Ok(TaskOutcome {
                        evaluation: Evaluation::failed(Status::Failed(format!(
                            "genome does not develop: {e}"
                        ))),
                        trace: None,
                    });
                }
            };
        let failed = |e: &dyn std::fmt::Display| {
            tracing::error!(task = task.id, "hardware run failed: {e}");
            EvaluatorFailed(format!("task {}: {e}", task.id))
        };
        let _moving = self.busy.lock().unwrap_or_else(|e| e.into_inner());
        let map = load_map(self.map.as_deref(), &plan).map_err(|e| failed(&e))?;
        let mut bus = Bus::open(&self.port, self.bus).map_err(|e| failed(&e))?;
        tracing::info!(
            task = task.id,
            servos = plan.servo_count(),
            panels = plan.panels.len(),
            "replaying on {}",
            self.port
        );
        let options = ReplayOptions {
            time_scale: self.time_scale,
            stop: self.stop.clone(),
            ..ReplayOptions::default()
        };
        let measured = replay(&mut bus, &plan, scenario, &map, &options).map_err(|e| failed(&e))?;
        tracing::info!(
            task = task.id,
            fitness = measured.evaluation.fitness,
            "hardware run done in {:.1} s",
            measured.seconds
        );
        Ok(TaskOutcome {
            evaluation: measured.evaluation,
            trace: Some(measured.trace),
        })
    }
}
