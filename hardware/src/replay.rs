//! Replay: an evolved controller on the real (or virtual) bus in real
//! time, and the measured trace it leaves.
//!
//! Each control step k, at k·dt·time_scale after the start, reads every
//! servo's present position (the measured angles), steps the controllers
//! (exactly as the simulator does: measure first, then control), and sends
//! one SYNC_WRITE of goal positions and the speed cap. The trace is scored
//! by [`pulvinus_common::light::score_motion`]: panel normals by forward
//! kinematics of the measured angles, rays against the robot's own boxes
//! and the environment, so a measured run gets a light-equivalent score on
//! the simulator's scale.
//!
//! Before moving, the bus must hold the servos the body plan needs (IDs
//! 1..N in development order, or as a [`ServoMap`] says), each an AX-18A;
//! the robot is brought to 0 rad first. Torque goes off at the end, on any
//! error, and when the stop flag (Ctrl-C) is raised.

use crate::bus::{Bus, BusError};
use pulvinus_common::BodyPlan;
use pulvinus_common::controller::Controller;
use pulvinus_common::light::score_motion;
use pulvinus_common::scenario::{Evaluation, Scenario, Trace};
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Which bus servo plays which joint of the body plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServoMap {
    /// Per joint (body plan order): bus ID, and whether its positive
    /// direction is the model's negative one.
    pub servos: Vec<(u8, bool)>,
}

/// A mapping file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("cannot read servo map {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("servo map {path}: {message}")]
    Invalid { path: String, message: String },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    servo: Vec<MapEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapEntry {
    /// The servo's ID in the body plan (1..N, development order).
    joint: u32,
    bus_id: u8,
    #[serde(default)]
    reversed: bool,
}

impl ServoMap {
    /// Servo ID i of the body plan is bus ID i.
    pub fn identity(servos: usize) -> Self {
        ServoMap {
            servos: (1..=servos).map(|id| (id as u8, false)).collect(),
        }
    }

    /// Reads a TOML map: `[[servo]] joint = 1, bus_id = 7, reversed = true`,
    /// one entry for each of the plan's `servos` joints.
    pub fn load(path: &Path, servos: usize) -> Result<Self, MapError> {
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, servos).map_err(|message| MapError::Invalid {
            path: path.display().to_string(),
            message,
        })
    }

    fn parse(text: &str, servos: usize) -> Result<Self, String> {
        let file: MapFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut map = vec![None; servos];
        for entry in file.servo {
            let j = entry.joint as usize;
            if j == 0 || j > servos {
                return Err(format!(
                    "joint {} does not exist; the body plan has servos 1..={servos}",
                    entry.joint
                ));
            }
            if !(1..=crate::protocol::MAX_ID).contains(&entry.bus_id) {
                return Err(format!("bus_id {} is not a servo ID (1-253)", entry.bus_id));
            }
            if map[j - 1].replace((entry.bus_id, entry.reversed)).is_some() {
                return Err(format!("joint {j} is mapped twice"));
            }
        }
        let mut ids: Vec<u8> = map.iter().flatten().map(|(id, _)| *id).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("bus_id {} is given to two joints", w[0]));
        }
        let servos = map
            .into_iter()
            .enumerate()
            .map(|(j, m)| m.ok_or_else(|| format!("joint {} has no servo", j + 1)))
            .collect::<Result<_, _>>()?;
        Ok(ServoMap { servos })
    }

    pub fn bus_ids(&self) -> Vec<u8> {
        self.servos.iter().map(|(id, _)| *id).collect()
    }

    /// Angles between the model's sense and the bus's: a reversed servo
    /// turns the other way (the flip is its own inverse).
    fn orient(&self, angles: &[f64]) -> Vec<f64> {
        angles
            .iter()
            .zip(&self.servos)
            .map(|(a, (_, reversed))| if *reversed { -a } else { *a })
            .collect()
    }
}

/// How a replay runs.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Wall seconds per model second (2 runs at half speed).
    pub time_scale: f64,
    /// How long the robot may take to reach 0 rad before the run.
    pub homing_timeout: Duration,
    /// Raised (by Ctrl-C, say) to stop between steps.
    pub stop: Arc<AtomicBool>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            time_scale: 1.0,
            homing_timeout: Duration::from_secs(5),
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Why a replay did not finish.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("the servo map covers {map} servos; the body plan has {plan}")]
    MapMismatch { map: usize, plan: usize },
    #[error(
        "servo {id} did not reach 0° within {seconds:.1} s (it is at {degrees:.1}°): is it blocked?"
    )]
    Homing { id: u8, seconds: f64, degrees: f64 },
    #[error("interrupted at step {step}; torque is off")]
    Interrupted { step: usize },
    #[error("time scale {0} is not a positive number")]
    TimeScale(f64),
    #[error(
        "the robot has {flowers} flower(s): their petals' actuator is not a Dynamixel on the bus, so it cannot be replayed"
    )]
    Flowers { flowers: usize },
}

/// A finished replay: the measured motion scored like a simulated one.
#[derive(Clone, Debug)]
pub struct Replay {
    pub evaluation: Evaluation,
    pub trace: Trace,
    /// Wall time of the control loop.
    pub seconds: f64,
}

/// Within this of 0 rad counts as home.
const HOME_TOLERANCE: f64 = 0.035;

/// Runs the body plan's controllers on the bus for one episode of
/// `scenario`. Torque is off afterwards, whatever happened.
pub fn replay(
    bus: &mut Bus,
    plan: &BodyPlan,
    scenario: &Scenario,
    map: &ServoMap,
    options: &ReplayOptions,
) -> Result<Replay, ReplayError> {
    if !(options.time_scale.is_finite() && options.time_scale > 0.0) {
        return Err(ReplayError::TimeScale(options.time_scale));
    }
    let flowers = plan.count(pulvinus_common::ModuleKind::Flower) as usize;
    if flowers > 0 {
        return Err(ReplayError::Flowers { flowers });
    }
    if map.servos.len() != plan.servo_count() {
        return Err(ReplayError::MapMismatch {
            map: map.servos.len(),
            plan: plan.servo_count(),
        });
    }
    let ids = map.bus_ids();
    bus.check_servos(&ids)?;
    let result = drive(bus, plan, scenario, map, &ids, options);
    let released = bus.torque_off(&ids);
    let (steps, seconds) = result?;
    released?;
    let (evaluation, trace) = score_motion(plan, scenario, &steps);
    Ok(Replay {
        evaluation,
        trace,
        seconds,
    })
}

type Steps = Vec<(Vec<f64>, Vec<f64>)>;

fn drive(
    bus: &mut Bus,
    plan: &BodyPlan,
    scenario: &Scenario,
    map: &ServoMap,
    ids: &[u8],
    options: &ReplayOptions,
) -> Result<(Steps, f64), ReplayError> {
    let speed = bus.options().max_speed;
    let servos = ids.len();
    bus.set_torque(ids, true)?;

    // Home: every joint to 0 rad, as the simulation starts.
    bus.move_to(ids, &vec![0.0; servos], speed)?;
    let homing = Instant::now();
    loop {
        let angles = bus.angles(ids)?;
        let worst = angles
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        match worst {
            Some((i, a)) if a.abs() > HOME_TOLERANCE => {
                if homing.elapsed() > options.homing_timeout {
                    return Err(ReplayError::Homing {
                        id: ids[i],
                        seconds: options.homing_timeout.as_secs_f64(),
                        degrees: a.to_degrees(),
                    });
                }
                if options.stop.load(Ordering::Relaxed) {
                    return Err(ReplayError::Interrupted { step: 0 });
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            _ => break,
        }
    }

    let mut controllers: Vec<Controller> = plan
        .joints
        .iter()
        .map(|j| Controller::new(&j.controller, scenario.control_period))
        .collect();
    let period = scenario.control_period * options.time_scale;
    let mut steps = Vec::with_capacity(scenario.steps());
    let start = Instant::now();
    for k in 0..scenario.steps() {
        if options.stop.load(Ordering::Relaxed) {
            return Err(ReplayError::Interrupted { step: k });
        }
        let due = start + Duration::from_secs_f64(k as f64 * period);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let angles = map.orient(&bus.angles(ids)?);
        let targets: Vec<f64> = controllers
            .iter_mut()
            .map(|c| Controller::target_angle(c.step()))
            .collect();
        bus.move_to(ids, &map.orient(&targets), speed)?;
        steps.push((targets, angles));
    }
    Ok((steps, start.elapsed().as_secs_f64()))
}

/// The servo map of a replay: from a TOML file, or IDs 1..N.
pub fn load_map(path: Option<&Path>, plan: &BodyPlan) -> Result<ServoMap, MapError> {
    match path {
        Some(p) => ServoMap::load(p, plan.servo_count()),
        None => Ok(ServoMap::identity(plan.servo_count())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_parse_and_bad_maps_are_named() {
        let map = ServoMap::parse(
            "[[servo]]\njoint = 2\nbus_id = 7\n[[servo]]\njoint = 1\nbus_id = 3\nreversed = true\n",
            2,
        )
        .unwrap();
        assert_eq!(map.servos, [(3, true), (7, false)]);
        assert_eq!(map.orient(&[0.5, 0.25]), [-0.5, 0.25]);
        let err = |text: &str| ServoMap::parse(text, 2).unwrap_err();
        assert!(err("[[servo]]\njoint = 3\nbus_id = 1\n").contains("joint 3 does not exist"));
        assert!(err("[[servo]]\njoint = 1\nbus_id = 1\n").contains("joint 2 has no servo"));
        assert!(
            err("[[servo]]\njoint = 1\nbus_id = 1\n[[servo]]\njoint = 2\nbus_id = 1\n")
                .contains("bus_id 1 is given to two joints")
        );
        assert!(err("[[servo]]\njoint = 1\nbus_id = 254\n").contains("not a servo ID"));
        assert!(err("[[servo]]\njoint = 1\nbus = 1\n").contains("unknown field"));
    }
}
