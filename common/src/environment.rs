//! The four environments of docs/model.md §7: where the light is, over time, and
//! which obstacles stand around the base. Obstacles block placement during
//! development and light rays alike.

use crate::geometry::Obb;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Environment {
    /// A light fixed 1 m above the base.
    Stationary,
    /// The stationary light, and four walls penning the base in 15 cm.
    Constrained,
    /// The stationary light, and a plate 0.3 m above the base.
    Blocked,
    /// A winter sun on an arc spanning the episode (the paper's default for
    /// the energy-cost experiments).
    #[default]
    Moving,
}

impl Environment {
    pub const ALL: [Environment; 4] = [
        Environment::Stationary,
        Environment::Constrained,
        Environment::Blocked,
        Environment::Moving,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Environment::Stationary => "stationary",
            Environment::Constrained => "constrained",
            Environment::Blocked => "blocked",
            Environment::Moving => "moving",
        }
    }

    /// The environment's fixed obstacles, as boxes in the world.
    pub fn obstacles(self) -> Vec<Obb> {
        match self {
            Environment::Stationary | Environment::Moving => vec![],
            Environment::Constrained => {
                // Walls 0.15 × 0.01 × 0.12 (long side along the wall).
                let (long, thin, tall) = (0.075, 0.005, 0.06);
                vec![
                    Obb::aligned([0.075, 0.0, 0.06], [thin, long, tall]),
                    Obb::aligned([-0.075, 0.0, 0.06], [thin, long, tall]),
                    Obb::aligned([0.0, 0.075, 0.06], [long, thin, tall]),
                    Obb::aligned([0.0, -0.075, 0.06], [long, thin, tall]),
                ]
            }
            Environment::Blocked => vec![Obb::aligned([0.0, 0.0, 0.3], [0.075, 0.075, 0.005])],
        }
    }

    /// Where the light is at time `t` of an episode lasting `episode` s.
    pub fn light_position(self, t: f64, episode: f64) -> Point3<f64> {
        match self {
            Environment::Moving => {
                let tau = if episode > 0.0 {
                    PI * (t / episode).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                Point3::new(1.22 * tau - 1.98, 2.0 * libm::sin(tau), libm::sin(tau))
            }
            _ => Point3::new(0.0, 0.0, 1.0),
        }
    }
}

impl fmt::Display for Environment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Environment {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Environment::ALL
            .into_iter()
            .find(|e| e.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown environment {s:?}; expected stationary, constrained, blocked or moving"
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_light_spans_the_arc() {
        let start = Environment::Moving.light_position(0.0, 5.0);
        assert!((start - Point3::new(-1.98, 0.0, 0.0)).norm() < 1e-12);
        let noon = Environment::Moving.light_position(2.5, 5.0);
        assert!((noon - Point3::new(1.22 * PI / 2.0 - 1.98, 2.0, 1.0)).norm() < 1e-12);
        let end = Environment::Moving.light_position(5.0, 5.0);
        assert!((end.x - (1.22 * PI - 1.98)).abs() < 1e-12 && end.z.abs() < 1e-12);
    }

    #[test]
    fn names_parse_back() {
        for e in Environment::ALL {
            assert_eq!(e.name().parse::<Environment>().unwrap(), e);
        }
        assert!(
            "sunny"
                .parse::<Environment>()
                .unwrap_err()
                .contains("sunny")
        );
    }

    #[test]
    fn pen_walls_enclose_15_cm() {
        let walls = Environment::Constrained.obstacles();
        assert_eq!(walls.len(), 4);
        for w in &walls {
            assert!((w.lowest_z()).abs() < 1e-12);
        }
    }
}
