//! `hardware-worker`: the evolved robot on its real AX-18A bus. Scans the
//! bus, replays a genome's controller and records what the servos did,
//! serves a virtual bus for tests and demos, and (with `--master`) joins a
//! master as its hardware worker.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use pulvinus_common::catalogue::Caps;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{Environment, Genome};
use pulvinus_hardware::bus::{Bus, BusOptions};
use pulvinus_hardware::protocol::{AX18A_MODEL, MAX_ID};
use pulvinus_hardware::replay::{ReplayOptions, load_map, replay};
use pulvinus_hardware::virtual_bus::{Faults, RunningBus, VirtualBus};
use pulvinus_hardware::worker::HardwareEvaluator;
use pulvinus_worker::client::{ConnectArgs, serve};
use pulvinus_worker::{PhysicsSettings, RunOptions};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "hardware-worker",
    version,
    about = "pulvinus on the real robot: AX-18A servos on a Dynamixel protocol 1.0 bus",
    long_about = "Drives the evolved robot's servos through a USB2AX (or any half-duplex \
                  Dynamixel adapter).\n\n\
                  Safety: no servo is ever commanded past ±90° or faster than --max-speed; \
                  torque is turned on only for the servos the body plan needs, and off again \
                  at the end, on Ctrl-C and on any error. A bus that does not hold the servos \
                  the body plan needs is refused before anything moves.\n\n\
                  With no subcommand, `hardware-worker --master URL --port PATH` joins that \
                  master as its hardware worker (one slot) and runs the hardware tasks it is \
                  sent (`master validate DIR`). Set RUST_LOG for more log output."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    worker: WorkerArgs,
}

/// Worker mode: serve a master's hardware tasks.
#[derive(Args, Debug)]
struct WorkerArgs {
    /// The master's URL, e.g. http://10.0.0.5:50051 (worker mode).
    #[arg(long)]
    master: Option<String>,
    /// The serial port of the robot's bus, e.g. /dev/ttyACM0 (worker mode).
    #[arg(long)]
    port: Option<String>,
    #[command(flatten)]
    bus: BusSettings,
    #[command(flatten)]
    motion: MotionSettings,
    #[command(flatten)]
    connect: ConnectArgs,
    /// Which bus ID plays which servo, when not IDs 1..N in development order (TOML).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Wall seconds per model second for every task.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the servos that answer on a bus: ID, model, position.
    Scan {
        #[command(flatten)]
        bus: BusArgs,
        /// Lowest ID to try.
        #[arg(long, default_value_t = 1)]
        first: u8,
        /// Highest ID to try (up to 253; each absent ID costs one timeout per attempt).
        #[arg(long, default_value_t = 32)]
        last: u8,
    },
    /// Run a genome's evolved controller on the bus for one episode and record the trace.
    Replay(ReplayArgs),
    /// Serve N virtual AX-18A servos on a pseudo-terminal until Ctrl-C.
    VirtualBus(VirtualBusArgs),
}

#[derive(Args, Debug)]
struct BusArgs {
    /// The serial port, e.g. /dev/ttyACM0 (a USB2AX) or a virtual bus's path.
    #[arg(long)]
    port: String,
    #[command(flatten)]
    settings: BusSettings,
}

#[derive(Args, Debug)]
struct BusSettings {
    /// Baud rate: the AX-18A's factory setting is 1000000; the paper's servos ran at 57600.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// How long to wait for each reply, ms.
    #[arg(long, default_value_t = 20)]
    timeout_ms: u64,
    /// Attempts per request before a servo counts as not answering.
    #[arg(long, default_value_t = 3)]
    attempts: u32,
}

/// How servos may move: for the commands that move them (`scan` only
/// reads, so it has no such flag).
#[derive(Args, Debug)]
struct MotionSettings {
    /// The fastest any servo is told to move, °/s (the simulated servo's top speed is 300).
    #[arg(long, default_value_t = MotionSettings::SIMULATED_TOP_SPEED)]
    max_speed: f64,
}

impl MotionSettings {
    const SIMULATED_TOP_SPEED: f64 = 300.0;
}

impl BusSettings {
    /// The bus options, with servos moving at most `motion`'s speed (none:
    /// the bus only reads, and the simulated servo's top speed stands).
    fn options(&self, motion: Option<&MotionSettings>) -> Result<BusOptions> {
        let max_speed = motion.map_or(MotionSettings::SIMULATED_TOP_SPEED, |m| m.max_speed);
        if !(max_speed.is_finite() && max_speed > 0.0) {
            bail!("--max-speed is {max_speed}; it must be a positive number of °/s");
        }
        Ok(BusOptions {
            baud: self.baud,
            timeout: Duration::from_millis(self.timeout_ms),
            attempts: self.attempts,
            max_speed: max_speed.to_radians(),
        })
    }
}

impl BusArgs {
    fn open(&self, motion: Option<&MotionSettings>) -> Result<Bus> {
        Ok(Bus::open(&self.port, self.settings.options(motion)?)?)
    }
}

#[derive(Args, Debug)]
struct ReplayArgs {
    /// The genome (JSON): a genome file, or a run's best.json.
    genome: PathBuf,
    #[command(flatten)]
    bus: BusArgs,
    #[command(flatten)]
    motion: MotionSettings,
    /// The environment whose light the motion is scored under (default:
    /// the run's, for a best.json; else moving). `--environment` is the
    /// old name.
    #[arg(long, alias = "environment")]
    env: Option<Environment>,
    /// Episode length T, s (default: the run's, for a best.json; else 5).
    /// `--episode-seconds` is the old name.
    #[arg(long, alias = "episode-seconds")]
    episode: Option<f64>,
    /// Control period, s (default: the run's, for a best.json; else 0.05).
    #[arg(long)]
    control_period: Option<f64>,
    /// Energy cost c of the score (default: the run's, for a best.json;
    /// else 0).
    #[arg(long)]
    energy_cost: Option<f64>,
    /// At most this many solar panels (default: the run's cap, for a
    /// best.json; else the lab inventory's 5).
    #[arg(long)]
    max_solar: Option<u32>,
    /// Wall seconds per model second: 2 runs the controller at half speed.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Which bus ID plays which servo, when not IDs 1..N in development order (TOML).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Write the measured trace here (CSV, one row per control step).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the simulated trace here, for comparison.
    #[arg(long)]
    sim_out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct VirtualBusArgs {
    /// Servos on the bus, IDs 1..N.
    #[arg(long, default_value_t = 3)]
    servos: u8,
    /// Make a symlink here to the bus's pseudo-terminal (removed on exit).
    #[arg(long)]
    link: Option<PathBuf>,
    /// Fault: corrupt every reply's checksum after this many packets.
    #[arg(long)]
    corrupt_after: Option<u64>,
    /// Fault: servo ID stops answering after K packets, given as ID:K.
    #[arg(long, value_parser = parse_silent)]
    silent_after: Option<(u8, u64)>,
    /// Fault: close the port after this many packets.
    #[arg(long)]
    close_after: Option<u64>,
}

fn parse_silent(text: &str) -> Result<(u8, u64), String> {
    let (id, k) = text
        .split_once(':')
        .ok_or_else(|| format!("'{text}' is not ID:PACKETS"))?;
    Ok((
        id.parse().map_err(|e| format!("ID '{id}': {e}"))?,
        k.parse().map_err(|e| format!("packets '{k}': {e}"))?,
    ))
}

fn main() -> std::process::ExitCode {
    pulvinus_worker::cli::init_logging();
    let cli = Cli::parse();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("error: cannot handle Ctrl-C: {e}");
        return std::process::ExitCode::FAILURE;
    }
    let result = match cli.command {
        Some(Command::Scan { bus, first, last }) => scan(&bus, first, last),
        Some(Command::Replay(args)) => run_replay(&args, stop),
        Some(Command::VirtualBus(args)) => virtual_bus(&args, &stop),
        None => serve_master(cli.worker, stop),
    };
    pulvinus_worker::cli::exit_code(result)
}

fn serve_master(args: WorkerArgs, stop: Arc<AtomicBool>) -> Result<()> {
    if !(args.time_scale.is_finite() && args.time_scale > 0.0) {
        bail!(
            "--time-scale is {}; it must be a positive number",
            args.time_scale
        );
    }
    let (Some(master), Some(port)) = (args.master, args.port) else {
        bail!(
            "give a subcommand (scan, replay, virtual-bus), or --master URL --port PATH to serve \
             a master as its hardware worker; see --help"
        );
    };
    let bus_options = args.bus.options(Some(&args.motion))?;
    // Fail now, not at the first task, when the port cannot be opened.
    drop(Bus::open(&port, bus_options)?);
    let options = args.connect.options(master, 1, ":hardware")?;
    let evaluator = HardwareEvaluator {
        port,
        bus: bus_options,
        map: args.map,
        time_scale: args.time_scale,
        stop: stop.clone(),
        busy: Default::default(),
    };
    let busy = evaluator.busy.clone();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let result = runtime.block_on(serve(options, Arc::new(evaluator)));
    // Whatever ended the session, a replay in flight stops at its next
    // step and turns torque off before the process exits.
    stop.store(true, Ordering::Relaxed);
    HardwareEvaluator::wait_idle(&busy);
    result
}

fn scan(args: &BusArgs, first: u8, last: u8) -> Result<()> {
    if first == 0 || last > MAX_ID || first > last {
        bail!("IDs {first}..={last}: servo IDs run from 1 to {MAX_ID}");
    }
    let mut bus = args.open(None)?;
    let found = bus.scan(first..=last)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "id,model,name,position,angle_deg")?;
    for s in &found {
        let name = if s.model == AX18A_MODEL {
            "AX-18A"
        } else {
            "other"
        };
        writeln!(
            out,
            "{},{},{name},{},{:.1}",
            s.id,
            s.model,
            s.position,
            s.angle().to_degrees()
        )?;
    }
    eprintln!(
        "{} servo(s) answered on {} at {} baud (IDs {first}..={last} tried)",
        found.len(),
        args.port,
        args.settings.baud
    );
    Ok(())
}

/// The scenario to replay under: a run's best.json carries its run's
/// (environment, panel cap, episode, control period, energy cost), which
/// the flags override with a note; a bare genome gets the defaults, and a
/// note says so.
fn replay_scenario(args: &ReplayArgs, text: &str) -> Result<Scenario> {
    /// The part of a run's best.json (or of a bare genome, which has none)
    /// that replay reads beside the genome.
    #[derive(serde::Deserialize)]
    struct RunContext {
        #[serde(default)]
        scenario: Option<Scenario>,
    }
    let stored = serde_json::from_str::<RunContext>(text)
        .with_context(|| format!("the scenario in {}", args.genome.display()))?
        .scenario;
    let from_run = stored.is_some();
    let mut scenario = stored.unwrap_or_default();
    if !from_run {
        eprintln!(
            "note: {} is a bare genome: replaying it under the default scenario ({} environment, up to {} panels, {} s) unless flags say otherwise",
            args.genome.display(),
            scenario.environment,
            scenario.caps.solar,
            scenario.episode_seconds
        );
    }
    // A flag that differs from the run's value takes its place, noted.
    fn take<T: PartialEq + std::fmt::Display + Copy>(
        flag: Option<T>,
        value: &mut T,
        name: &str,
        what: &str,
        from_run: bool,
    ) {
        if let Some(v) = flag.filter(|v| v != value) {
            if from_run {
                eprintln!("note: --{name} {v} overrides the run's {what} ({value})");
            }
            *value = v;
        }
    }
    let mut solar = scenario.caps.solar;
    take(
        args.env,
        &mut scenario.environment,
        "env",
        "environment",
        from_run,
    );
    take(
        args.max_solar,
        &mut solar,
        "max-solar",
        "panel cap",
        from_run,
    );
    take(
        args.episode,
        &mut scenario.episode_seconds,
        "episode",
        "episode length in s",
        from_run,
    );
    take(
        args.control_period,
        &mut scenario.control_period,
        "control-period",
        "control period in s",
        from_run,
    );
    take(
        args.energy_cost,
        &mut scenario.energy_cost,
        "energy-cost",
        "energy cost",
        from_run,
    );
    if solar != scenario.caps.solar {
        scenario.caps = Caps::with_max_solar(solar)?;
    }
    scenario.validate()?;
    Ok(scenario)
}

fn run_replay(args: &ReplayArgs, stop: Arc<AtomicBool>) -> Result<()> {
    let text =
        pulvinus_common::read_text_bounded(&args.genome, pulvinus_common::genome::MAX_GENOME_BYTES)
            .with_context(|| format!("loading {}", args.genome.display()))?;
    let genome = Genome::from_json_or_best(&text)
        .with_context(|| format!("loading {}", args.genome.display()))?;
    let scenario = replay_scenario(args, &text)?;
    let plan = pulvinus_common::develop(&genome, scenario.environment, &scenario.caps)
        .with_context(|| format!("developing {}", args.genome.display()))?;
    if plan.servo_count() == 0 {
        bail!("the genome's robot has no servos: there is nothing to drive");
    }
    let map = load_map(args.map.as_deref(), &plan)?;
    let mut bus = args.bus.open(Some(&args.motion))?;
    eprintln!(
        "replaying {} ({}, {}) on {} for {} s × {}",
        args.genome.display(),
        pulvinus_common::text::count(plan.servo_count() as u64, "servo"),
        pulvinus_common::text::count(plan.panels.len() as u64, "panel"),
        args.bus.port,
        scenario.episode_seconds,
        args.time_scale
    );
    let options = ReplayOptions {
        time_scale: args.time_scale,
        stop,
        ..ReplayOptions::default()
    };
    let measured = replay(&mut bus, &plan, &scenario, &map, &options)?;
    if let Some(out) = &args.out {
        pulvinus_common::write_file(out, measured.trace.to_csv().as_bytes())?;
    }
    let simulated = pulvinus_worker::run(
        &plan,
        &scenario,
        &PhysicsSettings::default(),
        RunOptions::traced(),
    );
    if let (Some(out), Some(trace)) = (&args.sim_out, &simulated.trace) {
        pulvinus_common::write_file(out, trace.to_csv().as_bytes())?;
    }
    let (m, s) = (&measured.evaluation, &simulated.evaluation);
    let mut out = std::io::stdout().lock();
    writeln!(out, "quantity,measured,simulated")?;
    writeln!(out, "fitness,{:.4},{:.4}", m.fitness, s.fitness)?;
    writeln!(out, "light,{:.4},{:.4}", m.light, s.light)?;
    writeln!(out, "energy_rad,{:.4},{:.4}", m.energy, s.energy)?;
    writeln!(
        out,
        "angular_movement_rad,{:.4},{:.4}",
        m.angular_movement, s.angular_movement
    )?;
    if let Some(trace) = &simulated.trace {
        for (j, rms) in trace.angle_rms(&measured.trace).iter().enumerate() {
            writeln!(
                out,
                "rms_angle_deg_servo_{},{:.2},",
                j + 1,
                rms.to_degrees()
            )?;
        }
    }
    eprintln!(
        "control loop took {:.2} s; simulated status {}",
        measured.seconds,
        s.status.name()
    );
    Ok(())
}

fn virtual_bus(args: &VirtualBusArgs, stop: &AtomicBool) -> Result<()> {
    if args.servos == 0 || args.servos > MAX_ID {
        bail!("--servos {}: a bus holds 1 to {MAX_ID} servos", args.servos);
    }
    let faults = Faults {
        corrupt_after: args.corrupt_after,
        silent_after: args.silent_after,
        close_after: args.close_after,
    };
    let bus = RunningBus::start(VirtualBus::new(args.servos, faults))
        .context("opening a pseudo-terminal")?;
    if let Some(link) = &args.link {
        if link.symlink_metadata().is_ok() {
            std::fs::remove_file(link).with_context(|| format!("replacing {}", link.display()))?;
        }
        std::os::unix::fs::symlink(bus.path(), link)
            .with_context(|| format!("linking {}", link.display()))?;
    }
    println!("{}", bus.path().display());
    eprintln!(
        "virtual bus: {} AX-18A servo(s), IDs 1..={}, on {}{}; Ctrl-C to stop",
        args.servos,
        args.servos,
        bus.path().display(),
        args.link
            .as_ref()
            .map(|l| format!(" (linked at {})", l.display()))
            .unwrap_or_default()
    );
    while !stop.load(Ordering::Relaxed) && bus.is_running() {
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(link) = &args.link {
        let _ = std::fs::remove_file(link);
    }
    bus.stop()?;
    Ok(())
}
