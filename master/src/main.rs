//! `master`: the pulvinus command line. It runs evolution (the GA, the
//! run store, the worker service and local workers), experiment grids and
//! their reports, sends robots to the hardware worker, and turns genomes
//! into body plans, single evaluations, pictures, URDF and build sheets.

use pulvinus_master::analysis::report;
use pulvinus_master::evolve::{experiment, ga, run};
use pulvinus_master::export::{build_sheet, render, urdf};
use pulvinus_master::store::files::{RunStatus, Summary};
use pulvinus_master::{cluster, store, validate};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::scenario::Scenario;
use pulvinus_common::text::count;
use pulvinus_common::{Caps, Environment, Genome, SeededRng, Variation, develop};
use pulvinus_worker::{PhysicsSettings, RunOptions};
use rand::SeedableRng;
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "master",
    version,
    about = "pulvinus: evolve plant-like modular robots that harvest light",
    long_about = "pulvinus evolves sessile, plant-like modular robots (a fixed base, a cube, \
                  servos and solar panels) grown from an L-system genome, and scores them by the \
                  light their panels absorb in a rapier3d simulation, minus the energy their \
                  servos spend.\n\n\
                  Set RUST_LOG (e.g. RUST_LOG=debug) for more log output on stderr."
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// With no command, `master` runs evolution with these flags (see `master run --help`).
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run evolution: the steady-state GA of the paper, its evaluations in
    /// the simulator, every evaluation stored in DIR/run.db.
    ///
    /// With no flags: the paper's moving-light scenario, energy cost 0, up to
    /// 5 panels, population 92, 46 000 evaluations, seed 0, on every core.
    /// DIR gets run.db (SQLite: every evaluation, each round's population,
    /// the checkpoint), evaluations.csv (for pandas or R), best.json (the best
    /// genome, its body plan and its result) and summary.json. Ctrl-C or
    /// SIGTERM stops after the current round; `master resume DIR` continues
    /// exactly where it stopped.
    Run(RunArgs),
    /// Run (or continue) a grid of conditions × seeds from an experiment file.
    ///
    /// Each cell is a normal run directory under OUT
    /// (<environment>-solar<K>-cost<c>/seed-<s>); running the same file again
    /// skips finished cells and resumes a half-finished one. The repository
    /// ships deploy/experiments/paper.toml (the paper's 288 runs) and
    /// quick.toml (the same shape, small enough for a laptop).
    Experiment {
        /// The experiment file (TOML).
        file: PathBuf,
        /// Where the grid's run directories go.
        #[arg(long)]
        out: PathBuf,
        /// List the cells (one per line; the first is cell 0) and exit.
        #[arg(long)]
        dry_run: bool,
        /// Run only this cell (0-based, in --dry-run order); repeatable.
        /// One SLURM array task per cell uses this.
        #[arg(long)]
        cell: Vec<usize>,
        /// Let a changed file add cells (more seeds, new conditions) to the
        /// grid already in --out. Without it a changed file is refused; a
        /// changed budget, population, episode or rate always is.
        #[arg(long)]
        add_cells: bool,
        #[command(flatten)]
        exec: ExecArgs,
    },
    /// Continue a stopped or killed run from its last committed round.
    ///
    /// The continued run is bit for bit the run that would have happened
    /// without the interruption, whatever the workers.
    Resume {
        /// The run directory.
        dir: PathBuf,
        /// A new budget for the whole run, evaluations (at least those it
        /// has made): the continued run is then bit for bit the run that
        /// had this budget from the start. Stored with the run.
        #[arg(long)]
        evaluations: Option<u64>,
        #[command(flatten)]
        exec: ExecArgs,
    },
    /// Run a finished run's best robot on the real robot and compare it
    /// with the simulation.
    ///
    /// Serves one hardware task at --listen and waits for a hardware worker
    /// (`hardware-worker --master URL --port /dev/ttyACM0 --token …`) to
    /// join and run it. The measured trace, the simulated one and
    /// validation.json (both results and, per servo, the RMS difference
    /// between simulated and measured angle) go to DIR/validation/<n>/.
    Validate {
        /// The run directory.
        dir: PathBuf,
        /// Serve the hardware worker here, e.g. 0.0.0.0:50052.
        #[arg(long)]
        listen: std::net::SocketAddr,
        /// Shared secret the hardware worker must present (needed unless
        /// --listen is a loopback address).
        #[arg(long, env = "PULVINUS_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Give up when no hardware worker has finished within this many seconds.
        #[arg(long, default_value_t = 3600)]
        wait_seconds: u64,
    },
    /// Ask a master whether it is serving (the gRPC health check); exit 0
    /// if it is. For container health checks and scripts.
    Health {
        /// The master's URL.
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        url: String,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 5)]
        timeout_seconds: u64,
    },
    /// Write a report of experiments or runs: index.html (self-contained),
    /// figures as SVG and PNG, tables as CSV.
    ///
    /// Reads every run directory under the given directories (an
    /// experiment's output, or single runs), groups them by condition over
    /// seeds and draws best-fitness curves (mean and min–max band), box
    /// plots of the final best robots' angular movement per energy cost and
    /// panel cap, the paper's Mann–Whitney U tests beside its p-values, and
    /// a picture of each condition's final best robot.
    Report {
        /// Experiment or run directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the report goes.
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw a robot in 3D: SVG or PNG, by the output's extension.
    ///
    /// A fixed camera from the front right and above; modules in their genome
    /// state's colour, solar panels dark blue with cells, the environment's
    /// obstacles translucent grey, the light as a yellow sun (at the frame's
    /// edge, in its direction, when it is outside the picture).
    Render {
        /// The genome (JSON): a genome file, or a run's best.json.
        genome: PathBuf,
        /// The picture to write: robot.svg or robot.png.
        #[arg(long, short)]
        out: PathBuf,
        #[command(flatten)]
        conditions: Conditions,
        /// Show the light where it is at this time of the 5 s episode, s
        /// (the moving light crosses the sky; the others stay put).
        #[arg(long, default_value_t = 2.5)]
        light_time: f64,
    },
    /// Write a robot as URDF (links with masses and inertias, box visuals and
    /// collisions, revolute joints with the servo limits, the base fixed to
    /// the world), for ROS tools, PyBullet or MuJoCo.
    ExportUrdf {
        /// The genome (JSON): a genome file, or a run's best.json.
        genome: PathBuf,
        /// The URDF file to write.
        #[arg(long, short)]
        out: PathBuf,
        #[command(flatten)]
        conditions: Conditions,
    },
    /// Write a robot as MJCF for MuJoCo, with the simulator's physics: one
    /// body per rigid segment with its boxes and masses, a hinge per servo
    /// (±90°, no joint damping), the servo model as a general actuator
    /// (force 20·ctrl − 20·q − 0.5·q̇ within ±1.5 N·m: feed it
    /// ctrl = s + (d/k)·ṡ for a setpoint s), the floor, the environment's
    /// obstacles and the simulator's contact filter. The project's MuJoCo
    /// reference runs exactly this file (see docs/physics.md).
    ExportMjcf {
        /// The genome (JSON): a genome file, or a run's best.json.
        genome: PathBuf,
        /// The MJCF file to write.
        #[arg(long, short)]
        out: PathBuf,
        #[command(flatten)]
        conditions: Conditions,
        /// MuJoCo's time step, s.
        #[arg(long, default_value_t = 1e-4, allow_negative_numbers = true)]
        timestep: f64,
    },
    /// Write a build sheet (Markdown): the bill of modules against the lab
    /// inventory, servo IDs, and assembly steps in order; with --out, a
    /// picture of the robot (SVG) is written beside it and shown.
    BuildSheet {
        /// The genome (JSON): a genome file, or a run's best.json.
        genome: PathBuf,
        /// The sheet to write (default: stdout, without the picture).
        #[arg(long, short)]
        out: Option<PathBuf>,
        #[command(flatten)]
        conditions: Conditions,
    },
    /// Create genomes.
    #[command(subcommand)]
    Genome(GenomeCommand),
    /// Develop a genome into its body plan and print it as JSON.
    ///
    /// The body plan lists every module (kind, state, parent, face,
    /// orientation, world pose, colour), the servo joints, the solar panels
    /// with their ray origins, the rigid segments, the count of each kind
    /// and why rules were skipped.
    Develop {
        /// The genome file (JSON).
        genome: PathBuf,
        #[command(flatten)]
        conditions: Conditions,
        /// Print a one-line summary instead of the whole body plan.
        #[arg(long)]
        summary: bool,
    },
    /// Evaluate one genome in the simulator and print the result as JSON.
    ///
    /// The result holds the fitness and its parts (light, energy, angular
    /// movement), the status (ok, or why the run was scored 0) and the
    /// angular-movement trace. With --trace, the full per-step trace (joint
    /// targets and measured angles, panel normals, visible rays, light
    /// position) is written as CSV.
    Evaluate {
        /// The genome file (JSON).
        genome: PathBuf,
        #[command(flatten)]
        conditions: Conditions,
        /// Energy cost c: fitness = light − c · Σ|Δθ| / T. Default: a run's
        /// best.json's own, else 0.
        #[arg(long)]
        energy_cost: Option<f64>,
        /// Episode length T in seconds. Default: a run's best.json's own, else 5.
        #[arg(long)]
        episode: Option<f64>,
        /// Write the full per-step trace to this CSV file.
        #[arg(long, value_name = "FILE.csv")]
        trace: Option<PathBuf>,
        /// Physics settings for studies, as key=value pairs (dt in ms, it,
        /// unit, hz, mu, k, d, contacts, engine), e.g. "engine=rapier,dt=1",
        /// over the measured defaults. Default: a run's best.json's own,
        /// else those defaults (the articulated core, 5 ms steps).
        #[arg(long)]
        physics: Option<String>,
    },
}

#[derive(Subcommand, Debug)]
enum GenomeCommand {
    /// Print a random genome (the paper's 8-state layout) as JSON.
    ///
    /// The same seed always gives the same genome. A summary of what it
    /// develops into under the given conditions goes to stderr.
    Random {
        /// Seed of the random number generator.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        conditions: Conditions,
        /// Write the genome to this file instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    conditions: Conditions,
    /// Energy cost c: fitness = light − c · Σ|Δθ| / T (the paper: 0, 0.1, 0.5, 2, 8).
    #[arg(long, default_value_t = 0.0)]
    energy_cost: f64,
    /// Seed: the run is a pure function of scenario, seed and budget.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Evaluations in the whole run, the initial population included.
    #[arg(long, default_value_t = 46_000)]
    evaluations: u64,
    /// Population size (and the size of each round of offspring).
    #[arg(long, default_value_t = 92)]
    population: usize,
    #[command(flatten)]
    evolution: EvolutionArgs,
    /// The run directory (must not hold a run yet).
    #[arg(long, default_value = "runs/run")]
    out: PathBuf,
    /// Physics settings as key=value pairs over the measured defaults (the
    /// articulated core at 5 ms steps), e.g. "engine=rapier" (rapier's
    /// multibodies, the engine of earlier runs) or "engine=rapier,dt=1";
    /// keys: dt (ms), it, unit, hz, mu, k, d, contacts, engine (core or
    /// rapier; it, unit and hz are rapier's). Stored with the run: `resume`
    /// keeps them.
    #[arg(long, default_value = "")]
    physics: String,
    #[command(flatten)]
    exec: ExecArgs,
    /// Simulate every offspring, even repeats of an evaluated phenotype
    /// (results are identical; only slower).
    #[arg(long)]
    no_cache: bool,
    /// If --out already holds a run, continue it (as `master resume`)
    /// instead of refusing: for services and job scripts that restart.
    #[arg(long)]
    resume_existing: bool,
    /// When the run is complete, send its best robot to a hardware worker
    /// (which joins at --listen) and store the comparison, as `master
    /// validate` does; wait at most this many seconds for one.
    #[arg(long, value_name = "SECONDS")]
    validate_on_hardware: Option<u64>,
}

/// The episode length and the GA's variation rates (docs/model.md §5):
/// the paper's by default. An experiment file has the same keys, with `_`
/// for `-`.
#[derive(Args, Debug, Clone)]
struct EvolutionArgs {
    /// Episode length T, s: how long each robot is simulated and scored.
    #[arg(long, default_value_t = Scenario::default().episode_seconds)]
    episode: f64,
    /// Chance that each morphology gene (one face slot of one state) is
    /// redrawn in an offspring.
    #[arg(long, default_value_t = Variation::default().morphology_rate)]
    morphology_rate: f64,
    /// Chance of each structural operator of control mutation, and of each
    /// controller parameter's change.
    #[arg(long, default_value_t = Variation::default().control_rate)]
    control_rate: f64,
    /// Chance, at each state, that a segment copied from the second parent
    /// starts there.
    #[arg(long, default_value_t = Variation::default().crossover_rate)]
    crossover_rate: f64,
    /// Size of a parameter nudge (half of the parameter changes; the
    /// others redraw it).
    #[arg(long, default_value_t = Variation::default().nudge)]
    nudge: f64,
}

impl EvolutionArgs {
    fn variation(&self) -> Variation {
        Variation::with_rates(
            self.morphology_rate,
            self.control_rate,
            self.crossover_rate,
            self.nudge,
        )
    }
}

/// Where evaluations run.
#[derive(Args, Debug, Clone)]
struct ExecArgs {
    /// Local worker processes to start (default: one per core). They run
    /// the `worker` binary beside this one, on the loopback address, and
    /// are restarted if they die. 0: only remote workers (needs --listen).
    #[arg(long)]
    workers: Option<usize>,
    /// Also serve remote workers here, e.g. 0.0.0.0:50051. Anything but a
    /// loopback address needs --token.
    #[arg(long)]
    listen: Option<std::net::SocketAddr>,
    /// Shared secret workers must present (default for a loopback-only
    /// master: a random one given to the local workers).
    #[arg(long, env = "PULVINUS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Serve remote workers over TLS with this certificate (PEM); needs --tls-key.
    #[arg(long, requires = "tls_key", requires = "listen")]
    tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Evaluate on this many threads of the master instead of worker processes.
    #[arg(long, conflicts_with_all = ["workers", "listen"])]
    threads: Option<usize>,
}

/// The conditions a genome develops under.
#[derive(Args, Debug, Clone)]
struct Conditions {
    /// Environment: stationary, constrained, blocked or moving. Obstacles
    /// block placement, so the same genome can grow differently. Default:
    /// a run's best.json's own, else moving.
    #[arg(long)]
    env: Option<Environment>,
    /// Most solar modules a robot may use (the paper runs 1, 2 and 5; the
    /// lab has 5). Default: a run's best.json's own caps, else 5.
    #[arg(long)]
    max_solar: Option<u32>,
}

impl Conditions {
    /// The flags over the defaults (moving, 5 panels): for new robots.
    fn fresh(&self) -> Result<(Environment, Caps)> {
        let caps = Caps::with_max_solar(self.max_solar.unwrap_or(5)).context("--max-solar")?;
        Ok((self.env.unwrap_or_default(), caps))
    }

    /// The conditions to rebuild the genome at `path` under: a run's
    /// best.json carries its run's, which the flags override with a note; a
    /// bare genome takes the flags over the defaults, and says so.
    fn for_genome(
        &self,
        path: &std::path::Path,
        stored: Option<&run::StoredContext>,
    ) -> Result<(Environment, Caps)> {
        let Some(stored) = stored else {
            if self.env.is_none() || self.max_solar.is_none() {
                let (env, caps) = self.fresh()?;
                eprintln!(
                    "note: {} is a bare genome: developing it in the {env} environment with up to {} (--env and --max-solar choose)",
                    path.display(),
                    count(caps.solar as u64, "panel")
                );
            }
            return self.fresh();
        };
        let run = &stored.scenario;
        let env = match self.env {
            Some(e) if e != run.environment => {
                eprintln!(
                    "note: --env {e} overrides the {} environment of the run {} comes from",
                    run.environment,
                    path.display()
                );
                e
            }
            _ => run.environment,
        };
        let caps = match self.max_solar {
            Some(k) if k != run.caps.solar => {
                eprintln!(
                    "note: --max-solar {k} overrides the run's {}",
                    count(run.caps.solar as u64, "panel")
                );
                Caps::with_max_solar(k).context("--max-solar")?
            }
            _ => run.caps,
        };
        Ok((env, caps))
    }
}

/// What a run is about to do, said before it starts (a bare `master` is a
/// whole paper-length run).
fn announce(config: &run::RunConfig, out: &std::path::Path, exec: &ExecArgs) -> String {
    let on = match (exec.threads, exec.local_workers()) {
        (Some(t), _) => count(t as u64, "thread"),
        (None, 0) => "remote workers only".to_string(),
        (None, w) => count(w as u64, "local worker"),
    };
    let scenario = &config.scenario;
    let v = &config.ga.variation;
    let rates = if *v == Variation::default() {
        String::new()
    } else {
        format!(
            ", rates: morphology {}, control {}, crossover {}, nudge {}",
            v.morphology_rate, v.control_rate, v.crossover_rate, v.nudge
        )
    };
    format!(
        "starting a run of {} (population {}, seed {}) in the {} environment, up to {}, energy cost {}, {} s episodes{rates}, on {}, into {}; Ctrl-C stops after the current round and `master resume {}` continues",
        count(config.ga.budget, "evaluation"),
        config.ga.population,
        config.seed,
        scenario.environment,
        count(scenario.caps.solar as u64, "panel"),
        scenario.energy_cost,
        scenario.episode_seconds,
        on,
        out.display(),
        out.display()
    )
}

fn summary(plan: &pulvinus_common::BodyPlan) -> String {
    let kinds: Vec<String> = plan
        .counts
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| format!("{n} {k}"))
        .collect();
    format!(
        "{} ({}), {}, {} in the {} environment",
        count(plan.modules.len() as u64, "module"),
        kinds.join(", "),
        count(plan.joints.len() as u64, "servo"),
        count(plan.panels.len() as u64, "panel"),
        plan.environment
    )
}

fn random_token() -> String {
    use rand::TryRng;
    let mut bytes = [0u8; 16];
    rand::rngs::SysRng.try_fill_bytes(&mut bytes).ok();
    if bytes == [0u8; 16] {
        // No OS randomness: fall back to time and process id (local use only).
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        bytes[..16].copy_from_slice(&(t ^ std::process::id() as u128).to_le_bytes());
    }
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The evaluation machinery of a run: threads, or a service with workers.
struct Evaluators {
    execution: run::Execution,
    runtime: Option<tokio::runtime::Runtime>,
    service: Option<cluster::Service>,
    locals: Option<cluster::LocalWorkers>,
}

impl ExecArgs {
    /// The local worker processes to start: `--workers`, or one per core.
    fn local_workers(&self) -> usize {
        self.workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}

impl Evaluators {
    fn start(args: &ExecArgs) -> Result<Self> {
        let mut execution = run::Execution::default();
        let stop = execution.stop.clone();
        // A second signal quits at once, unless it comes within 2 s of the
        // first: schedulers (SLURM's scancel, systemd) signal the master
        // and its job script together, and the script passes it on.
        let first = std::sync::OnceLock::<std::time::Instant>::new();
        ctrlc::set_handler(move || {
            let since = *first.get_or_init(std::time::Instant::now);
            if stop.swap(true, std::sync::atomic::Ordering::SeqCst) {
                if since.elapsed() > std::time::Duration::from_secs(2) {
                    std::process::exit(130);
                }
                return;
            }
            eprintln!("\nstopping after this round (press again to quit at once)");
        })
        .context("installing the Ctrl-C / SIGTERM handler")?;
        if let Some(t) = args.threads {
            anyhow::ensure!(t >= 1, "--threads must be at least 1");
            execution.backend = run::Backend::Threads(t);
            return Ok(Evaluators {
                execution,
                runtime: None,
                service: None,
                locals: None,
            });
        }
        let local = args.local_workers();
        if let Some(listen) = args.listen
            && !listen.ip().is_loopback()
            && args.token.as_deref().unwrap_or("").is_empty()
        {
            anyhow::bail!(
                "refusing to serve {listen} without a token: anyone who can reach it could join the run. \
                 Give --token (or PULVINUS_TOKEN) and pass the same to the workers"
            );
        }
        anyhow::ensure!(
            local > 0 || args.listen.is_some(),
            "--workers 0 needs --listen, or nothing will evaluate"
        );
        let token = args
            .token
            .clone()
            .filter(|t| !t.is_empty())
            .unwrap_or_else(random_token);
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let listen = cluster::Listen {
            public: args.listen,
            tls: args
                .tls_cert
                .clone()
                .zip(args.tls_key.clone())
                .map(|(cert, key)| cluster::TlsFiles { cert, key }),
        };
        let service = runtime.block_on(cluster::serve(listen, token.clone()))?;
        let url = format!("http://{}", service.local_address);
        let locals = if local > 0 {
            let _guard = runtime.enter();
            Some(cluster::LocalWorkers::start(local, &url, &token)?)
        } else {
            None
        };
        if let Some(address) = service.public_address {
            let tls = args.tls_cert.is_some();
            eprintln!(
                "serving workers at {address} (worker --master {}://<this host>:{} --token …{})",
                if tls { "https" } else { "http" },
                address.port(),
                if tls {
                    " --tls-ca <the certificate's CA>"
                } else {
                    ""
                }
            );
        }
        execution.backend = run::Backend::Workers {
            runtime: runtime.handle().clone(),
            scheduler: service.scheduler.clone(),
        };
        Ok(Evaluators {
            execution,
            runtime: Some(runtime),
            service: Some(service),
            locals,
        })
    }

    fn stop(self) {
        if let Some(runtime) = self.runtime {
            runtime.block_on(async {
                if let Some(locals) = &self.locals {
                    locals.begin_stop();
                }
                if let Some(service) = self.service {
                    service.stop().await;
                }
                if let Some(locals) = self.locals {
                    locals.stop().await;
                }
            });
        }
    }
}

/// The run's outcome, on stdout (the result; logs and progress go to
/// stderr), and how to continue a run that did not finish.
fn report(summary: &Summary, dir: &std::path::Path) -> Result<()> {
    writeln!(
        std::io::stdout(),
        "{}: {} of {} evaluations, best fitness {:.4} (evaluation {}), {} cache hits, {:.1} evaluations/s",
        summary.status,
        summary.evaluations,
        summary.budget,
        summary.best_fitness,
        summary.best_evaluation,
        summary.cache_hits,
        summary.evaluations_per_second
    )?;
    if summary.status != RunStatus::Complete {
        eprintln!("continue with: master resume {}", dir.display());
    }
    Ok(())
}

/// A genome file, or a run's best.json, with the file named on error.
/// A genome file, or a run's best.json with the run's context (scenario
/// and physics) beside its genome.
fn load_genome(path: &std::path::Path) -> Result<(Genome, Option<run::StoredContext>)> {
    let text = pulvinus_common::read_text_bounded(path, pulvinus_common::genome::MAX_GENOME_BYTES)
        .with_context(|| format!("loading {}", path.display()))?;
    let genome =
        Genome::from_json_or_best(&text).with_context(|| format!("loading {}", path.display()))?;
    Ok((genome, run::StoredContext::of(&text)))
}

/// `load_genome`, developed under the conditions `for_genome` resolves.
fn load_and_develop(
    path: &std::path::Path,
    conditions: &Conditions,
) -> Result<pulvinus_common::BodyPlan> {
    let (genome, stored) = load_genome(path)?;
    let (env, caps) = conditions.for_genome(path, stored.as_ref())?;
    Ok(develop(&genome, env, &caps)?)
}

fn print_validation((slot, v): &(PathBuf, validate::Validation)) -> Result<()> {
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

fn run(cli: Cli) -> Result<()> {
    match cli.command.unwrap_or(Command::Run(cli.run)) {
        Command::Run(args) => {
            let (environment, caps) = args.conditions.fresh()?;
            let config = run::RunConfig {
                scenario: Scenario {
                    environment,
                    energy_cost: args.energy_cost,
                    caps,
                    episode_seconds: args.evolution.episode,
                    ..Scenario::default()
                },
                ga: ga::GaConfig {
                    population: args.population,
                    round_size: args.population,
                    budget: args.evaluations,
                    variation: args.evolution.variation(),
                    ..ga::GaConfig::default()
                },
                seed: args.seed,
                physics: PhysicsSettings::from_spec(&args.physics)
                    .map_err(|e| anyhow::anyhow!("--physics: {e}"))?,
                cache: !args.no_cache,
            };
            // Before any worker starts.
            config
                .scenario
                .validate()
                .map_err(|e| anyhow::anyhow!("the scenario (--episode, --energy-cost): {e}"))?;
            match config.ga.validate() {
                Ok(()) => {}
                Err(e @ ga::GaError::Variation(_)) => anyhow::bail!("the GA's rates: {e}"),
                Err(e) => anyhow::bail!("--evaluations and --population: {e}"),
            }
            anyhow::ensure!(
                args.validate_on_hardware.is_none() || args.exec.listen.is_some(),
                "--validate-on-hardware needs --listen: the hardware worker joins there"
            );
            let existing = args.out.join(store::DATABASE).exists();
            // Refused before any worker starts.
            if !args.resume_existing {
                store::RunStore::refuse_existing(&args.out)?;
            }
            if !existing {
                eprintln!("{}", announce(&config, &args.out, &args.exec));
            }
            let evaluators = Evaluators::start(&args.exec)?;
            let result = if args.resume_existing && existing {
                eprintln!("{} holds a run; resuming it", args.out.display());
                run::resume(&args.out, &evaluators.execution)
            } else {
                run::start(&args.out, config, &evaluators.execution)
            };
            let validation = match (
                &result,
                args.validate_on_hardware,
                &evaluators.execution.backend,
            ) {
                (Ok(summary), Some(wait), run::Backend::Workers { runtime, scheduler })
                    if summary.status == RunStatus::Complete =>
                {
                    Some(validate::validate_with(
                        runtime,
                        scheduler,
                        &args.out,
                        std::time::Duration::from_secs(wait),
                    ))
                }
                _ => None,
            };
            evaluators.stop();
            report(&result?, &args.out)?;
            if let Some(validation) = validation {
                print_validation(&validation?)?;
            }
        }
        Command::Experiment {
            file,
            out,
            dry_run,
            mut cell,
            add_cells,
            exec,
        } => {
            cell.sort_unstable();
            cell.dedup();
            let experiment = experiment::Experiment::load(&file)?;
            let cells = experiment.cells(&out);
            if dry_run {
                let mut stdout = std::io::stdout().lock();
                for c in &cells {
                    writeln!(stdout, "{}", c.dir.display())?;
                }
                eprintln!(
                    "{}: {} conditions × {} seeds = {} runs of {} evaluations",
                    experiment.name,
                    experiment.conditions().len(),
                    experiment.seeds().len(),
                    cells.len(),
                    experiment.evaluations
                );
                return Ok(());
            }
            // Before any worker starts.
            experiment::check_directory(&experiment, &out, add_cells)?;
            let evaluators = Evaluators::start(&exec)?;
            let result =
                experiment::run_grid(&experiment, &out, &evaluators.execution, &cell, add_cells);
            evaluators.stop();
            let finished = result?;
            let wanted = if cell.is_empty() {
                cells.len()
            } else {
                cell.len()
            };
            eprintln!("{finished} of {wanted} runs complete in {}", out.display());
            if finished < wanted {
                eprintln!(
                    "continue with: master experiment {} --out {}",
                    file.display(),
                    out.display()
                );
            }
        }
        Command::Validate {
            dir,
            listen,
            token,
            wait_seconds,
        } => {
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
        }
        Command::Report { dirs, out } => {
            let r = report::report(&dirs, &out)?;
            eprintln!(
                "{} runs in {} conditions, {} tests: open {}",
                r.runs,
                r.conditions,
                r.comparisons,
                r.index.display()
            );
        }
        Command::Render {
            genome,
            out,
            conditions,
            light_time,
        } => {
            let plan = load_and_develop(&genome, &conditions)?;
            let picture = render::render(&plan, &[], light_time, 5.0);
            let bytes = match out.extension().and_then(|e| e.to_str()) {
                Some("svg") => picture.svg.into_bytes(),
                Some("png") => render::png(&picture)?,
                _ => anyhow::bail!("{}: give a .svg or .png file", out.display()),
            };
            pulvinus_common::write_file(&out, &bytes)?;
            eprintln!("{}: {}", out.display(), summary(&plan));
        }
        Command::ExportUrdf {
            genome,
            out,
            conditions,
        } => {
            let plan = load_and_develop(&genome, &conditions)?;
            let name = genome
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("robot");
            pulvinus_common::write_file(&out, urdf::urdf(&plan, name).as_bytes())?;
            eprintln!("{}: {}", out.display(), summary(&plan));
        }
        Command::ExportMjcf {
            genome,
            out,
            conditions,
            timestep,
        } => {
            anyhow::ensure!(
                timestep.is_finite() && timestep > 0.0 && timestep <= 0.05,
                "--timestep {timestep}: expected 0 < s ≤ 0.05"
            );
            let (loaded, stored) = load_genome(&genome)?;
            let (env, caps) = conditions.for_genome(&genome, stored.as_ref())?;
            let plan = develop(&loaded, env, &caps)?;
            let physics = stored.map_or_else(PhysicsSettings::default, |s| s.physics);
            let mjcf = pulvinus_worker::mjcf::mjcf(&plan, &physics, timestep);
            pulvinus_common::write_file(&out, mjcf.as_bytes())?;
            eprintln!("{}: {}", out.display(), summary(&plan));
        }
        Command::BuildSheet {
            genome,
            out,
            conditions,
        } => {
            let plan = load_and_develop(&genome, &conditions)?;
            let title = genome.display().to_string();
            match out {
                Some(out) => {
                    // The pictures go beside the sheet, named after it.
                    let stem = out
                        .file_stem()
                        .and_then(|s| s.to_str())
                        .unwrap_or("robot")
                        .to_string();
                    let mut pictures = build_sheet::Pictures::default();
                    let mut written = 0u64;
                    let mut write_picture = |name: String, svg: String| -> Result<String> {
                        pulvinus_common::write_file(&out.with_file_name(&name), svg.as_bytes())?;
                        written += 1;
                        Ok(name)
                    };
                    let numbered = render::Annotations {
                        upto: None,
                        numbers: true,
                    };
                    pictures.robot = Some(write_picture(
                        format!("{stem}.svg"),
                        render::render_with(&plan, &[], 2.5, 5.0, &numbered).svg,
                    )?);
                    for m in plan.modules.iter().skip(1) {
                        let step = render::Annotations {
                            upto: Some(m.id),
                            numbers: true,
                        };
                        pictures.steps.push(write_picture(
                            format!("{stem}-step-{}.svg", m.id),
                            render::render_with(&plan, &[], 2.5, 5.0, &step).svg,
                        )?);
                    }
                    for kind in pulvinus_common::ModuleKind::ALL {
                        if plan.count(kind) > 0 {
                            pictures.faces.push((
                                kind,
                                write_picture(
                                    format!("{stem}-faces-{kind}.svg"),
                                    render::face_diagram(kind),
                                )?,
                            ));
                        }
                    }
                    let sheet = build_sheet::build_sheet(&plan, &title, &pictures);
                    pulvinus_common::write_file(&out, sheet.as_bytes())?;
                    eprintln!(
                        "{} and {} beside it ({stem}*.svg)",
                        out.display(),
                        count(written, "picture")
                    );
                }
                None => write!(
                    std::io::stdout(),
                    "{}",
                    build_sheet::build_sheet(&plan, &title, &build_sheet::Pictures::default())
                )?,
            }
        }
        Command::Health {
            url,
            timeout_seconds,
        } => {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            let status = runtime
                .block_on(async {
                    let check = async {
                        let channel = tonic::transport::Endpoint::from_shared(url.clone())?
                            .connect()
                            .await?;
                        let mut client =
                            tonic_health::pb::health_client::HealthClient::new(channel);
                        let reply = client
                            .check(tonic_health::pb::HealthCheckRequest {
                                service: "pulvinus.v1.Master".into(),
                            })
                            .await?;
                        anyhow::Ok(reply.into_inner().status)
                    };
                    tokio::time::timeout(std::time::Duration::from_secs(timeout_seconds), check)
                        .await
                        .map_err(|_| {
                            anyhow::anyhow!("no answer from {url} in {timeout_seconds} s")
                        })?
                })
                .with_context(|| format!("no master answering at {url}"))?;
            let serving = tonic_health::pb::health_check_response::ServingStatus::Serving as i32;
            anyhow::ensure!(status == serving, "{url} is not serving (status {status})");
            writeln!(std::io::stdout(), "serving")?;
        }
        Command::Resume {
            dir,
            evaluations,
            exec,
        } => {
            // Before any worker starts.
            let config = run::resumed_config(&dir, evaluations)?;
            eprintln!(
                "resuming the run in {} ({} in all)",
                dir.display(),
                count(config.ga.budget, "evaluation")
            );
            let evaluators = Evaluators::start(&exec)?;
            let result = run::resume_with_budget(&dir, &evaluators.execution, evaluations);
            evaluators.stop();
            report(&result?, &dir)?;
        }
        Command::Genome(GenomeCommand::Random {
            seed,
            conditions,
            out,
        }) => {
            let (env, caps) = conditions.fresh()?;
            let mut rng = SeededRng::seed_from_u64(seed);
            let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
            let plan = develop(&genome, env, &caps)?;
            eprintln!("seed {seed}: develops into {}", summary(&plan));
            match out {
                Some(path) => genome.save(&path)?,
                None => writeln!(std::io::stdout(), "{}", genome.to_json())?,
            }
        }
        Command::Evaluate {
            genome,
            conditions,
            energy_cost,
            episode,
            trace,
            physics,
        } => {
            let path = genome;
            let (genome, stored) = load_genome(&path)?;
            let (environment, caps) = conditions.for_genome(&path, stored.as_ref())?;
            let run_scenario = stored.as_ref().map(|s| s.scenario);
            let scenario = Scenario {
                environment,
                episode_seconds: episode
                    .or(run_scenario.map(|s| s.episode_seconds))
                    .unwrap_or(5.0),
                energy_cost: energy_cost
                    .or(run_scenario.map(|s| s.energy_cost))
                    .unwrap_or(0.0),
                control_period: run_scenario.map_or(0.05, |s| s.control_period),
                caps,
            };
            scenario.validate()?;
            let settings = match (&physics, &stored) {
                (Some(spec), stored) => {
                    if stored.is_some() {
                        eprintln!("note: --physics {spec:?} replaces the run's physics settings");
                    }
                    PhysicsSettings::from_spec(spec)
                        .map_err(|e| anyhow::anyhow!("--physics: {e}"))?
                }
                (None, Some(stored)) => stored.physics,
                (None, None) => PhysicsSettings::default(),
            };
            let plan = develop(&genome, environment, &caps)?;
            let outcome = pulvinus_worker::run(
                &plan,
                &scenario,
                &settings,
                RunOptions {
                    trace: trace.is_some(),
                },
            );
            if let (Some(file), Some(t)) = (&trace, &outcome.trace) {
                pulvinus_common::write_file(file, t.to_csv().as_bytes())?;
            }
            let report = serde_json::json!({
                "genome": path,
                "scenario": scenario,
                "robot": summary(&plan),
                "evaluation": outcome.evaluation,
                "seconds": outcome.timing.total.as_secs_f64(),
                "trace": trace,
            });
            writeln!(
                std::io::stdout(),
                "{}",
                serde_json::to_string_pretty(&report)?
            )?;
        }
        Command::Develop {
            genome,
            conditions,
            summary: short,
        } => {
            let plan = load_and_develop(&genome, &conditions)?;
            if short {
                writeln!(std::io::stdout(), "{}", summary(&plan))?;
            } else {
                writeln!(
                    std::io::stdout(),
                    "{}",
                    serde_json::to_string_pretty(&plan)?
                )?;
            }
        }
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    pulvinus_worker::cli::init_logging();
    pulvinus_worker::cli::exit_code(run(Cli::parse()))
}
