//! `master validate`: a run's best robot on the real robot.

use crate::validate;
use anyhow::Result;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

/// The flags of `master validate`.
#[derive(Args, Debug)]
pub struct ValidateArgs {
    /// The run directory.
    pub dir: PathBuf,
    /// Serve the hardware worker here, e.g. 0.0.0.0:50052.
    #[arg(long)]
    pub listen: std::net::SocketAddr,
    /// Shared secret the hardware worker must present (needed unless
    /// --listen is a loopback address).
    #[arg(long, env = "PULVINUS_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Give up when no hardware worker has finished within this many seconds.
    #[arg(long, default_value_t = 3600)]
    pub wait_seconds: u64,
}

pub fn validate(args: ValidateArgs) -> Result<()> {
    let ValidateArgs {
        dir,
        listen,
        token,
        wait_seconds,
    } = args;
    let token = token.unwrap_or_default();
    if token.is_empty() && !listen.ip().is_loopback() {
        anyhow::bail!(
            "refusing to serve {listen} without a token: give --token (or PULVINUS_TOKEN) \
             and pass the same to the hardware worker"
        );
    }
    print_validation(&validate::validate(
        &dir,
        listen,
        token,
        std::time::Duration::from_secs(wait_seconds),
    )?)?;
    Ok(())
}

/// A validation as CSV on stdout, and where its files went.
pub fn print_validation((slot, v): &(PathBuf, validate::Validation)) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "quantity,measured,simulated")?;
    writeln!(
        out,
        "fitness,{:.4},{:.4}",
        v.measured.fitness, v.simulated.fitness
    )?;
    writeln!(
        out,
        "light,{:.4},{:.4}",
        v.measured.light, v.simulated.light
    )?;
    writeln!(
        out,
        "energy_rad,{:.4},{:.4}",
        v.measured.energy, v.simulated.energy
    )?;
    for (j, rms) in v.rms_angle_deg.iter().enumerate() {
        writeln!(out, "rms_angle_deg_servo_{},{rms:.2},", j + 1)?;
    }
    eprintln!(
        "validated on {} in {:.1} s; traces and validation.json in {}",
        v.worker,
        v.seconds,
        slot.display()
    );
    Ok(())
}
