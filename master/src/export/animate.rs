//! A simulated episode, animated: `master animate` records every box's
//! pose at every control step (forward kinematics from the simulator's
//! measured joint angles), the light's position, and the light absorbed
//! and energy spent so far (through the shared scorer), and writes it as
//! a self-contained HTML page (a canvas renderer written for these box
//! scenes, the episode inlined as JSON: it needs no network) or as a GIF
//! of the robot pictures, one frame per control step.

use super::hex_colour;
use super::render::{self, PANEL_COLOUR};
use anyhow::{Context, Result};
use pulvinus_common::BodyPlan;
use pulvinus_common::geometry::Obb;
use pulvinus_common::light::{LightProbe, Scorer};
use pulvinus_common::scenario::{Evaluation, Scenario, Trace};
use pulvinus_worker::{PhysicsSettings, RunOptions};
use serde::Serialize;

/// One box of the scene, as the page draws it.
#[derive(Serialize)]
struct SceneBox {
    /// Half its size along its own axes, m.
    half: [f64; 3],
    /// `#rrggbb`.
    colour: String,
    /// A solar panel (drawn with its cells).
    panel: bool,
    /// Drawn translucent (the environment's obstacles).
    ghost: bool,
}

/// A box's pose: its centre, m, and its rotation as a quaternion (w, x, y, z).
type Placement = [f64; 7];

/// One control step.
#[derive(Serialize)]
struct Step {
    t: f64,
    light_position: [f64; 3],
    /// Per robot box, its placement (obstacles stay where `obstacles` has them).
    boxes: Vec<Placement>,
    /// Light absorbed, energy spent and the fitness they make, up to and
    /// including this step.
    light: f64,
    energy: f64,
    fitness: f64,
}

/// A recorded episode: what the page and the GIF show.
#[derive(Serialize)]
pub struct Recording {
    pub title: String,
    pub environment: String,
    pub episode_seconds: f64,
    pub control_period: f64,
    pub energy_cost: f64,
    /// The robot's boxes, then the obstacles'.
    boxes: Vec<SceneBox>,
    /// The obstacles' placements (after the robot's boxes in `boxes`).
    obstacles: Vec<Placement>,
    steps: Vec<Step>,
    /// The simulator's own result.
    pub evaluation: Evaluation,
    /// The joint angles at each step, for the GIF.
    #[serde(skip)]
    angles: Vec<Vec<f64>>,
}

impl Recording {
    /// The number of control steps recorded.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }
}

fn placement(obb: &Obb) -> Placement {
    let c = obb.centre();
    let q = obb.pose.rotation;
    let round = |x: f64| (x * 1e5).round() / 1e5;
    [c.x, c.y, c.z, q.w, q.i, q.j, q.k].map(round)
}

/// Simulates `plan` in `scenario` with a trace and records the episode.
pub fn record(
    plan: &BodyPlan,
    scenario: &Scenario,
    physics: &PhysicsSettings,
    title: &str,
) -> Result<Recording> {
    let outcome = pulvinus_worker::run(plan, scenario, physics, RunOptions::traced());
    let trace: Trace = outcome.trace.context("the simulator returned no trace")?;
    let mut boxes: Vec<SceneBox> = plan
        .shapes
        .iter()
        .map(|s| SceneBox {
            half: s.obb.half_extents.into(),
            colour: hex_colour(if s.is_panel {
                PANEL_COLOUR
            } else {
                plan.modules[s.module].colour
            }),
            panel: s.is_panel,
            ghost: false,
        })
        .collect();
    let obstacles = plan.environment.obstacles();
    boxes.extend(obstacles.iter().map(|o| SceneBox {
        half: o.half_extents.into(),
        colour: "#969696".into(),
        panel: false,
        ghost: true,
    }));
    let mut probe = LightProbe::new(plan);
    let mut scorer = Scorer::new(scenario, plan);
    let mut steps = Vec::with_capacity(trace.steps.len());
    let mut angles = Vec::with_capacity(trace.steps.len());
    for s in &trace.steps {
        let lamp = nalgebra::Point3::from(s.light_position);
        let exposure = probe.expose(&s.angles, &lamp);
        scorer.step(s.step, &s.angles, &s.panel_normals, &exposure.harvest);
        steps.push(Step {
            t: s.time,
            light_position: s.light_position,
            boxes: plan.shapes_at(&s.angles).iter().map(placement).collect(),
            light: scorer.light(),
            energy: scorer.energy(),
            fitness: scorer.fitness(),
        });
        angles.push(s.angles.clone());
    }
    Ok(Recording {
        title: title.to_owned(),
        environment: plan.environment.to_string(),
        episode_seconds: scenario.episode_seconds,
        control_period: scenario.control_period,
        energy_cost: scenario.energy_cost,
        boxes,
        obstacles: obstacles.iter().map(placement).collect(),
        steps,
        evaluation: outcome.evaluation,
        angles,
    })
}

/// The page's renderer and controls (written for these scenes: boxes,
/// panels and a sun, orbited on a canvas).
const SCRIPT: &str = include_str!("animate.js");

/// The animation as one self-contained HTML page.
pub fn html(recording: &Recording) -> Result<String> {
    // Inlined in a <script> element: "</" must not appear in it.
    let data = serde_json::to_string(recording)?.replace("</", "<\\/");
    let title = super::escape(&recording.title);
    Ok(format!(
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}: pulvinus</title>
<style>
body{{font-family:sans-serif;margin:0;color:#222;background:#fff}}
header{{padding:8px 12px}} h1{{font-size:17px;margin:0 0 4px}}
#view{{display:block;width:100%;max-width:900px;aspect-ratio:4/3;touch-action:none;cursor:grab;border-top:1px solid #ddd;border-bottom:1px solid #ddd}}
#controls{{display:flex;flex-wrap:wrap;gap:10px;align-items:center;padding:8px 12px}}
#time{{flex:1;min-width:160px}} #readout{{font-variant-numeric:tabular-nums}}
</style></head>
<body data-status="loading">
<header><h1>{title}</h1><div id="about"></div></header>
<canvas id="view" width="900" height="675"></canvas>
<div id="controls"><button id="play" type="button">Pause</button>
<input id="time" type="range" min="0" max="0" step="1" value="0" aria-label="time">
<span id="readout"></span></div>
<p style="padding:0 12px;font-size:13px;color:#555">Drag to orbit, scroll to zoom. Open with <code>#t=2.5</code> to start paused at 2.5 s.</p>
<script type="application/json" id="episode">{data}</script>
<script>
{SCRIPT}
</script>
</body></html>
"#
    ))
}

/// The animation as a GIF: the robot's picture at every control step, in
/// one frame that fits them all, `scale` × 800 px square.
pub fn gif(plan: &BodyPlan, recording: &Recording, scale: f32) -> Result<Vec<u8>> {
    let poses: Vec<(Vec<f64>, f64)> = recording
        .angles
        .iter()
        .zip(&recording.steps)
        .map(|(a, s)| (a.clone(), s.t))
        .collect();
    let pictures = render::render_sequence(plan, &poses, recording.episode_seconds);
    let rasteriser = super::png::Rasteriser::plain();
    let size = (800.0 * scale).round() as u16;
    let mut bytes = Vec::new();
    {
        let mut encoder = ::gif::Encoder::new(&mut bytes, size, size, &[])?;
        encoder.set_repeat(::gif::Repeat::Infinite)?;
        let delay = (recording.control_period * 100.0).round().max(1.0) as u16;
        for picture in &pictures {
            let pixmap = rasteriser.pixmap_scaled(&picture.svg, scale)?;
            let mut rgba = pixmap.data().to_vec();
            let mut frame = ::gif::Frame::from_rgba_speed(
                pixmap.width() as u16,
                pixmap.height() as u16,
                &mut rgba,
                10,
            );
            frame.delay = delay;
            encoder.write_frame(&frame)?;
        }
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The angle, radians, that turns one unit quaternion (w, x, y, z)
    /// into another.
    fn turn(a: &Placement, b: &Placement) -> f64 {
        let dot: f64 = (3..7).map(|i| a[i] * b[i]).sum();
        2.0 * dot.abs().min(1.0).acos()
    }

    #[test]
    fn an_animated_flower_opens_its_petals() {
        let plan = super::super::flower_on_base();
        let recording = record(
            &plan,
            &Scenario::default(),
            &PhysicsSettings::default(),
            "a flower",
        )
        .unwrap();
        assert!(recording.evaluation.status.is_ok());
        let petals: Vec<usize> = plan
            .shapes
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_panel)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(petals.len(), 5, "a flower's five petal panels");
        let (first, last) = (&recording.steps[0], recording.steps.last().unwrap());
        for &p in &petals {
            // Closed (upright) at the start, fully open (90°) by the end.
            let turned = turn(&first.boxes[p], &last.boxes[p]).to_degrees();
            assert!(
                (turned - 90.0).abs() < 2.0,
                "petal box {p} turned {turned:.1}°"
            );
        }
        // The page carries the petals' poses, and the GIF draws them.
        assert!(html(&recording).unwrap().contains("\"panel\":true"));
        assert!(!gif(&plan, &recording, 0.25).unwrap().is_empty());
    }
}
