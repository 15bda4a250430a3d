//! `master validate DIR`: the run's best robot on the real robot.
//!
//! The master serves one hardware task (the best genome under the run's
//! scenario) to the first hardware worker that joins, simulates the same
//! genome with a full trace, and stores both traces and the comparison in
//! `DIR/validation/<n>/` (n counts up, so validations never overwrite each
//! other): `measured.csv`, `simulated.csv` and `validation.json` with the
//! fitness parts of both and, per servo, the RMS difference between the
//! simulated and the measured angle. A hardware worker that fails mid-run
//! leaves; the task waits for the next one.

use crate::cluster;
use anyhow::{Context, Result, bail};
use pulvinus_common::Genome;
use pulvinus_common::scenario::Evaluation;
use pulvinus_worker::RunOptions;
use serde::Serialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What `validation.json` holds.
#[derive(Serialize)]
pub struct Validation {
    /// The evaluation (in run.db) whose genome was validated.
    pub evaluation: u64,
    pub worker: String,
    pub measured: Evaluation,
    pub simulated: Evaluation,
    /// Per servo (bus ID order), RMS of simulated − measured angle, degrees.
    pub rms_angle_deg: Vec<f64>,
    /// Wall time the hardware worker spent, s.
    pub seconds: f64,
}

/// The best genome of a run, from its best.json.
fn best_genome(dir: &Path) -> Result<(u64, Genome)> {
    let best = crate::store::files::BestFile::read(dir)?;
    Ok((best.evaluation, best.genome))
}

/// The next free `DIR/validation/<n>`.
fn next_slot(dir: &Path) -> PathBuf {
    let root = dir.join("validation");
    (1..)
        .map(|n| root.join(n.to_string()))
        .find(|p| !p.exists())
        .expect("an unused number")
}

pub fn validate(
    dir: &Path,
    listen: SocketAddr,
    token: String,
    wait: Duration,
) -> Result<(PathBuf, Validation)> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let service = runtime.block_on(cluster::serve(
        cluster::Listen {
            public: Some(listen),
            tls: None,
        },
        token,
    ))?;
    let address = service.public_address.unwrap_or(listen);
    eprintln!(
        "serving the hardware task at {address} (hardware-worker --master http://<this host>:{} \
         --port <the bus> --token …)",
        address.port()
    );
    let result = validate_with(runtime.handle(), &service.scheduler, dir, wait);
    // Its one task is done (or given up): nothing more for the hardware worker.
    runtime.block_on(service.stop(true));
    result
}

/// Validates through a scheduler that is already serving (a run's own,
/// at its end).
pub fn validate_with(
    runtime: &tokio::runtime::Handle,
    scheduler: &cluster::Scheduler,
    dir: &Path,
    wait: Duration,
) -> Result<(PathBuf, Validation)> {
    let config = crate::evolve::run::stored_config(dir)?;
    let (evaluation, genome) = best_genome(dir)?;
    let plan =
        pulvinus_common::develop(&genome, config.scenario.environment, &config.scenario.caps)?;
    let flowers = plan.count(pulvinus_common::ModuleKind::Flower);
    if flowers > 0 {
        bail!(
            "the best robot of {} has {}: their petals' actuator is not on the Dynamixel bus, so it cannot be validated on hardware",
            dir.display(),
            pulvinus_common::text::count(flowers as u64, "flower"),
        );
    }
    if plan.servo_count() == 0 {
        bail!(
            "the best robot of {} has no servos: there is nothing to validate on hardware",
            dir.display()
        );
    }
    eprintln!(
        "validating evaluation {evaluation} ({}, {}): waiting for a hardware worker",
        pulvinus_common::text::count(plan.servo_count() as u64, "servo"),
        pulvinus_common::text::count(plan.panels.len() as u64, "panel"),
    );
    // Task IDs of a run count up from 0; this one cannot collide with them.
    let task_id = u64::MAX;
    scheduler.submit_for(
        crate::cluster::scheduler::WorkerKind::Hardware,
        &config.scenario,
        &config.physics,
        [(task_id, &genome, &plan)],
    );
    let answer =
        runtime.block_on(async { tokio::time::timeout(wait, scheduler.collect(&[task_id])).await });
    let Ok(mut answers) = answer else {
        bail!(
            "no hardware worker finished the run within {} s",
            wait.as_secs()
        );
    };
    let answer = answers
        .remove(&task_id)
        .context("the hardware task's answer")?;
    if !answer.evaluation.status.is_ok() {
        bail!(
            "the hardware run was not scored: {}",
            answer.evaluation.status.reason().unwrap_or("unknown")
        );
    }
    let measured_trace = answer.trace.context("the hardware worker sent no trace")?;
    let simulated = pulvinus_worker::run(
        &plan,
        &config.scenario,
        &config.physics,
        RunOptions::traced(),
    );
    let simulated_trace = simulated.trace.context("the simulator made no trace")?;
    let validation = Validation {
        evaluation,
        worker: answer.worker,
        measured: answer.evaluation,
        simulated: simulated.evaluation,
        rms_angle_deg: simulated_trace
            .angle_rms(&measured_trace)
            .iter()
            .map(|r| r.to_degrees())
            .collect(),
        seconds: answer.seconds,
    };
    let slot = next_slot(dir);
    std::fs::create_dir_all(&slot).with_context(|| format!("creating {}", slot.display()))?;
    let write = |name: &str, bytes: &[u8]| pulvinus_common::write_file(&slot.join(name), bytes);
    write("measured.csv", measured_trace.to_csv().as_bytes())?;
    write("simulated.csv", simulated_trace.to_csv().as_bytes())?;
    write(
        "validation.json",
        serde_json::to_string_pretty(&validation)?.as_bytes(),
    )?;
    Ok((slot, validation))
}
