//! The commands that export a robot: `render` (SVG/PNG), `animate`
//! (HTML/GIF), `export-urdf`, `export-mjcf` and `build-sheet`.

use super::robot::{Conditions, EpisodeFlags, load_and_develop, load_genome, summary};
use crate::export::{animate, build_sheet, render, urdf};
use anyhow::{Context, Result};
use clap::Args;
use pulvinus_common::develop;
use pulvinus_common::scenario::Trace;
use pulvinus_common::text::count;
use pulvinus_worker::RunOptions;
use std::io::Write;
use std::path::PathBuf;

/// The flags of `master render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The genome (JSON): a genome file, or a run's best.json.
    pub genome: PathBuf,
    /// The picture to write: robot.svg or robot.png.
    #[arg(long, short)]
    pub out: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
    /// Show the light where it is at this time of the 5 s episode, s
    /// (the moving light crosses the sky; the others stay put).
    #[arg(long, default_value_t = 2.5)]
    pub light_time: f64,
    /// Pose the robot as its simulated episode has it at this time, s (the
    /// control step nearest it), with the light there too. Without it the
    /// robot is drawn as developed: every servo at 0°, flowers closed.
    #[arg(long)]
    pub at: Option<f64>,
    #[command(flatten)]
    pub episode: EpisodeFlags,
}

pub fn render(args: RenderArgs) -> Result<()> {
    let RenderArgs {
        genome: path,
        out,
        conditions,
        light_time,
        at,
        episode,
    } = args;
    let (genome, stored) = load_genome(&path)?;
    let (env, caps) = conditions.for_genome(&path, stored.as_ref())?;
    let plan = develop(&genome, env, &caps)?;
    let (angles, light_time, seconds) = match at {
        None => (vec![], light_time, 5.0),
        Some(t) => {
            let (scenario, physics) = episode.resolve(stored.as_ref(), env, caps)?;
            anyhow::ensure!(
                t.is_finite() && (0.0..=scenario.episode_seconds).contains(&t),
                "--at {t}: expected a time from 0 to the episode's {} s",
                scenario.episode_seconds
            );
            let outcome = pulvinus_worker::run(&plan, &scenario, &physics, RunOptions::traced());
            anyhow::ensure!(
                outcome.evaluation.status.is_ok(),
                "the episode did not end ok ({}): there is no pose to draw",
                outcome.evaluation.status.name()
            );
            let trace = outcome.trace.context("the simulator returned no trace")?;
            let k = ((t / scenario.control_period).round() as usize).min(trace.steps.len() - 1);
            let step = &trace.steps[k];
            (step.angles.clone(), step.time, scenario.episode_seconds)
        }
    };
    let picture = render::render(&plan, &angles, light_time, seconds);
    let bytes = match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => picture.svg.into_bytes(),
        Some("png") => render::png(&picture)?,
        _ => anyhow::bail!("{}: give a .svg or .png file", out.display()),
    };
    pulvinus_common::write_file(&out, &bytes)?;
    eprintln!("{}: {}", out.display(), summary(&plan));
    Ok(())
}

/// The flags of `master export-urdf`.
#[derive(Args, Debug)]
pub struct ExportUrdfArgs {
    /// The genome (JSON): a genome file, or a run's best.json.
    pub genome: PathBuf,
    /// The URDF file to write.
    #[arg(long, short)]
    pub out: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
}

pub fn export_urdf(args: ExportUrdfArgs) -> Result<()> {
    let ExportUrdfArgs {
        genome,
        out,
        conditions,
    } = args;
    let plan = load_and_develop(&genome, &conditions)?;
    let name = genome
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("robot");
    pulvinus_common::write_file(&out, urdf::urdf(&plan, name).as_bytes())?;
    eprintln!("{}: {}", out.display(), summary(&plan));
    Ok(())
}

/// The flags of `master export-mjcf`.
#[derive(Args, Debug)]
pub struct ExportMjcfArgs {
    /// The genome (JSON): a genome file, or a run's best.json.
    pub genome: PathBuf,
    /// The MJCF file to write.
    #[arg(long, short)]
    pub out: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
    /// MuJoCo's time step, s.
    #[arg(long, default_value_t = 1e-4, allow_negative_numbers = true)]
    pub timestep: f64,
    /// Also write the episode as a control sequence (CSV): per control
    /// step its time, every servo's target, and the angles pulvinus
    /// measured. `python3 worker/tools/mujoco_replay.py robot.xml
    /// controls.csv --view` plays it in MuJoCo's viewer; without --view it
    /// reports how closely MuJoCo tracks the pulvinus angles.
    #[arg(long)]
    pub controls: Option<PathBuf>,
    #[command(flatten)]
    pub episode: EpisodeFlags,
}

/// The episode's control sequence as CSV: `step,time` then each hinge's
/// `target_<joint>` and `angle_<joint>` (rad; `servo_<id>`, or a petal's
/// `flower<module>_petal<i>`), one row per control step, the angles
/// measured at the step before its targets apply.
pub fn control_sequence(plan: &pulvinus_common::BodyPlan, trace: &Trace) -> String {
    use std::fmt::Write as _;
    let names: Vec<String> = plan
        .joints
        .iter()
        .map(pulvinus_worker::mjcf::joint_name)
        .collect();
    let mut out = String::from("step,time");
    for prefix in ["target", "angle"] {
        for name in &names {
            let _ = write!(out, ",{prefix}_{name}");
        }
    }
    out.push('\n');
    for s in &trace.steps {
        let _ = write!(out, "{},{}", s.step, s.time);
        for v in s.targets.iter().chain(&s.angles) {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

pub fn export_mjcf(args: ExportMjcfArgs) -> Result<()> {
    let ExportMjcfArgs {
        genome,
        out,
        conditions,
        timestep,
        controls,
        episode,
    } = args;
    anyhow::ensure!(
        timestep.is_finite() && timestep > 0.0 && timestep <= 0.05,
        "--timestep {timestep}: expected 0 < s ≤ 0.05"
    );
    let (loaded, stored) = load_genome(&genome)?;
    let (env, caps) = conditions.for_genome(&genome, stored.as_ref())?;
    let (scenario, physics) = episode.resolve(stored.as_ref(), env, caps)?;
    let plan = develop(&loaded, env, &caps)?;
    let mjcf = pulvinus_worker::mjcf::mjcf(&plan, &physics, timestep);
    pulvinus_common::write_file(&out, mjcf.as_bytes())?;
    eprintln!("{}: {}", out.display(), summary(&plan));
    if let Some(controls) = controls {
        let outcome = pulvinus_worker::run(&plan, &scenario, &physics, RunOptions::traced());
        let trace = outcome.trace.context("the simulator returned no trace")?;
        pulvinus_common::write_file(&controls, control_sequence(&plan, &trace).as_bytes())?;
        eprintln!(
            "{}: {} control steps of {} s; fitness {:.4} ({})",
            controls.display(),
            trace.steps.len(),
            scenario.control_period,
            outcome.evaluation.fitness,
            outcome.evaluation.status.name()
        );
    }
    Ok(())
}

/// The flags of `master build-sheet`.
#[derive(Args, Debug)]
pub struct BuildSheetArgs {
    /// The genome (JSON): a genome file, or a run's best.json.
    pub genome: PathBuf,
    /// The sheet to write (default: stdout, without the picture).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub conditions: Conditions,
}

pub fn build_sheet(args: BuildSheetArgs) -> Result<()> {
    let BuildSheetArgs {
        genome,
        out,
        conditions,
    } = args;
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
    Ok(())
}

/// The flags of `master animate`.
#[derive(Args, Debug)]
pub struct AnimateArgs {
    /// The genome (JSON): a genome file, or a run's best.json (whose run's
    /// scenario and physics the episode then runs under).
    pub genome: PathBuf,
    /// The animation to write: robot.html (a page that plays the episode in
    /// 3D, orbit and zoom with the mouse, no network needed) or robot.gif
    /// (the robot's picture at every control step, for slides).
    #[arg(long, short)]
    pub out: PathBuf,
    #[command(flatten)]
    pub conditions: Conditions,
    #[command(flatten)]
    pub episode: EpisodeFlags,
    /// The GIF's size, as a share of 800 px.
    #[arg(long, default_value_t = 0.5)]
    pub gif_scale: f32,
}

/// Simulates the genome's episode and writes it as a page or a GIF.
pub fn animate(args: AnimateArgs) -> Result<()> {
    let (genome, stored) = load_genome(&args.genome)?;
    let (env, caps) = args.conditions.for_genome(&args.genome, stored.as_ref())?;
    let (scenario, physics) = args.episode.resolve(stored.as_ref(), env, caps)?;
    let plan = develop(&genome, env, &caps)?;
    let title = args
        .genome
        .file_name()
        .map_or("robot".into(), |n| n.to_string_lossy().into_owned());
    let recording = animate::record(&plan, &scenario, &physics, &title)?;
    let bytes = match args.out.extension().and_then(|e| e.to_str()) {
        Some("html") => animate::html(&recording)?.into_bytes(),
        Some("gif") => {
            anyhow::ensure!(
                args.gif_scale > 0.05 && args.gif_scale <= 2.0,
                "--gif-scale {}: expected more than 0.05 and at most 2",
                args.gif_scale
            );
            animate::gif(&plan, &recording, args.gif_scale)?
        }
        _ => anyhow::bail!("{}: give a .html or .gif file", args.out.display()),
    };
    pulvinus_common::write_file(&args.out, &bytes)?;
    eprintln!(
        "{}: {} control steps of {}; fitness {:.4} ({})",
        args.out.display(),
        recording.len(),
        summary(&plan),
        recording.evaluation.fitness,
        recording.evaluation.status.name()
    );
    Ok(())
}
