//! MAP-Elites' archive: which search a run makes, and, for MAP-Elites, the
//! grid of behaviour cells its elites live in.
//!
//! A robot's cell is given by its descriptors, each an axis of the grid:
//! by default the solar panels it uses (0 to the cap) × its angular
//! movement, binned on a log scale (the paper's measure, docs/model.md
//! §6). A cell keeps one elite: a newcomer takes it when the cell is empty
//! or when its fitness is at least the elite's (ties go to the newcomer, as
//! the GA's replacement). Evaluations that did not end `ok` (a genome that
//! does not develop, a broken or unstable robot) have no behaviour to place
//! and enter no cell.
//!
//! Written by hand: the archive is a few dozen cells indexed by small
//! integers, and what matters is that its order and ties are exactly
//! stated (for bit-identical runs), which a general QD crate would hide.

use serde::{Deserialize, Serialize};

/// The search a run makes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Strategy {
    /// The paper's steady-state GA.
    #[default]
    Ga,
    /// MAP-Elites over the grid of these axes.
    MapElites { axes: Vec<Axis> },
}

/// Which search a run makes, by name: `--strategy`, an experiment group's
/// `strategies`, and a grid condition's.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchKind {
    #[default]
    Ga,
    MapElites,
}

impl SearchKind {
    pub fn is_ga(&self) -> bool {
        *self == SearchKind::Ga
    }

    /// The search's name in files: `ga` or `map-elites`.
    pub fn name(&self) -> &'static str {
        match self {
            SearchKind::Ga => "ga",
            SearchKind::MapElites => "map-elites",
        }
    }

    /// The search's name for people.
    pub fn describe(&self) -> &'static str {
        match self {
            SearchKind::Ga => "the GA",
            SearchKind::MapElites => "MAP-Elites",
        }
    }

    /// The strategy, with MAP-Elites' axes parsed from `descriptors` (the
    /// panels axis up to `max_panels` unless it says otherwise).
    pub fn strategy(self, descriptors: &str, max_panels: u32) -> Result<Strategy, ArchiveError> {
        Ok(match self {
            SearchKind::Ga => Strategy::Ga,
            SearchKind::MapElites => Strategy::MapElites {
                axes: parse_axes(descriptors, max_panels)?,
            },
        })
    }

    /// The kind of `strategy`.
    pub fn of(strategy: &Strategy) -> SearchKind {
        match strategy {
            Strategy::Ga => SearchKind::Ga,
            Strategy::MapElites { .. } => SearchKind::MapElites,
        }
    }
}

/// The default `--descriptors`.
pub const DEFAULT_DESCRIPTORS: &str = "panels,movement";

/// One descriptor of a robot, as an axis of the archive's grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Axis {
    /// Solar panels on the robot, 0 to `max` (one bin each).
    Panels { max: u32 },
    /// Servos, 0 to `max`.
    Servos { max: u32 },
    /// Modules, 1 to `max` (bin 0 unused: every robot has its base).
    Modules { max: u32 },
    /// Angular movement of the panels over the episode, rad: bin 0 below
    /// `low` (still), then `bins` − 1 bins equally wide in log(movement)
    /// from `low` to `high`, the last taking everything above.
    Movement { bins: u32, low: f64, high: f64 },
}

/// What a robot's descriptors are read from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Traits {
    pub panels: usize,
    pub servos: usize,
    pub modules: usize,
    pub movement: f64,
}

/// Most cells a grid may have: far beyond any useful archive, small enough
/// that a typo cannot ask for gigabytes.
pub const MAX_CELLS: u64 = 1_000_000;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArchiveError {
    #[error("MAP-Elites needs 1 to 3 axes, not {0}")]
    AxisCount(usize),
    #[error(
        "the movement axis needs at least 2 bins and 0 < low < high (finite), not bins = {bins}, low = {low}, high = {high}"
    )]
    Movement { bins: u32, low: f64, high: f64 },
    #[error("the {0} axis needs a maximum of at least 1")]
    Maximum(&'static str),
    #[error("the grid has {0} cells, more than the {MAX_CELLS} allowed")]
    TooLarge(u64),
    #[error(
        "unknown descriptor {0:?}: expected panels, servos, modules or movement (e.g. movement:11:0.001:100 for bins, low and high)"
    )]
    Unknown(String),
    #[error("descriptor {0:?}: {1}")]
    Malformed(String, String),
}

impl Axis {
    /// The default movement axis: still, then 10 bins of half a decade from
    /// 1 mrad to 100 rad (the findings' movements span 1e-3 to ~10 rad).
    pub const MOVEMENT: Axis = Axis::Movement {
        bins: 11,
        low: 1e-3,
        high: 100.0,
    };

    /// Bins along the axis.
    pub fn bins(&self) -> u32 {
        match *self {
            Axis::Panels { max } | Axis::Servos { max } | Axis::Modules { max } => max + 1,
            Axis::Movement { bins, .. } => bins,
        }
    }

    /// The axis's name, as in `--descriptors` and the report.
    pub fn name(&self) -> &'static str {
        match self {
            Axis::Panels { .. } => "panels",
            Axis::Servos { .. } => "servos",
            Axis::Modules { .. } => "modules",
            Axis::Movement { .. } => "movement",
        }
    }

    /// The bin of `traits` on this axis (counts past the maximum go in the
    /// last bin).
    pub fn bin(&self, traits: &Traits) -> u32 {
        let count = |n: usize, max: u32| (n as u64).min(max as u64) as u32;
        match *self {
            Axis::Panels { max } => count(traits.panels, max),
            Axis::Servos { max } => count(traits.servos, max),
            Axis::Modules { max } => count(traits.modules, max),
            Axis::Movement { bins, low, high } => {
                let m = traits.movement;
                // Below low, negative or NaN: still.
                if m.partial_cmp(&low).is_none_or(|o| o.is_lt()) {
                    return 0;
                }
                let share = (m.ln() - low.ln()) / (high.ln() - low.ln());
                let bin = 1.0 + (share * (bins - 1) as f64).floor();
                (bin as u32).min(bins - 1)
            }
        }
    }

    /// The lower edge of `bin`, for labels (movement in rad).
    pub fn lower_edge(&self, bin: u32) -> f64 {
        match *self {
            Axis::Movement { bins, low, high } if bin > 0 => {
                let share = (bin - 1) as f64 / (bins - 1) as f64;
                (low.ln() + share * (high.ln() - low.ln())).exp()
            }
            Axis::Movement { .. } => 0.0,
            _ => bin as f64,
        }
    }

    fn validate(&self) -> Result<(), ArchiveError> {
        match *self {
            Axis::Movement { bins, low, high }
                if bins < 2 || !(low > 0.0 && high > low && high.is_finite()) =>
            {
                return Err(ArchiveError::Movement { bins, low, high });
            }
            Axis::Panels { max } | Axis::Servos { max } | Axis::Modules { max } if max == 0 => {
                return Err(ArchiveError::Maximum(self.name()));
            }
            _ => {}
        }
        Ok(())
    }
}

/// The default axes for a run capped at `max_panels` panels: panels ×
/// movement.
pub fn default_axes(max_panels: u32) -> Vec<Axis> {
    vec![Axis::Panels { max: max_panels }, Axis::MOVEMENT]
}

/// Checks a grid: 1 to 3 valid axes and at most [`MAX_CELLS`] cells.
pub fn validate(axes: &[Axis]) -> Result<(), ArchiveError> {
    if axes.is_empty() || axes.len() > 3 {
        return Err(ArchiveError::AxisCount(axes.len()));
    }
    for axis in axes {
        axis.validate()?;
    }
    let cells = cells(axes);
    if cells > MAX_CELLS {
        return Err(ArchiveError::TooLarge(cells));
    }
    Ok(())
}

/// Cells in the grid.
pub fn cells(axes: &[Axis]) -> u64 {
    axes.iter().map(|a| a.bins() as u64).product()
}

/// The cell of `traits`: its bins, the first axis varying slowest.
pub fn cell(axes: &[Axis], traits: &Traits) -> u32 {
    axes.iter()
        .fold(0u64, |at, a| at * a.bins() as u64 + a.bin(traits) as u64) as u32
}

/// The bins of `cell`, one per axis.
pub fn bins_of(axes: &[Axis], cell: u32) -> Vec<u32> {
    let mut rest = cell;
    let mut out = vec![0; axes.len()];
    for (slot, axis) in out.iter_mut().zip(axes).rev() {
        *slot = rest % axis.bins();
        rest /= axis.bins();
    }
    out
}

/// Parses `--descriptors`: a comma-separated list of axes, each a name
/// with optional `:`-separated parameters: `panels[:max]`,
/// `servos[:max]`, `modules[:max]`, `movement[:bins:low:high]`;
/// `max_panels` is the panels axis's default maximum (the run's cap).
pub fn parse_axes(text: &str, max_panels: u32) -> Result<Vec<Axis>, ArchiveError> {
    let axes = text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|spec| {
            let mut parts = spec.split(':');
            let name = parts.next().unwrap_or_default();
            let numbers: Vec<&str> = parts.collect();
            let bad = |why: &str| ArchiveError::Malformed(spec.to_string(), why.to_string());
            let max = |default: u32| -> Result<u32, ArchiveError> {
                match numbers.as_slice() {
                    [] => Ok(default),
                    [m] => m
                        .parse()
                        .map_err(|_| bad("the maximum is not a whole number")),
                    _ => Err(bad("takes at most one number, its maximum")),
                }
            };
            let axis = match name {
                "panels" => Axis::Panels {
                    max: max(max_panels)?,
                },
                "servos" => Axis::Servos { max: max(8)? },
                "modules" => Axis::Modules { max: max(17)? },
                "movement" => match numbers.as_slice() {
                    [] => Axis::MOVEMENT,
                    [bins, low, high] => Axis::Movement {
                        bins: bins
                            .parse()
                            .map_err(|_| bad("bins is not a whole number"))?,
                        low: low.parse().map_err(|_| bad("low is not a number"))?,
                        high: high.parse().map_err(|_| bad("high is not a number"))?,
                    },
                    _ => return Err(bad("takes bins, low and high, or nothing")),
                },
                other => return Err(ArchiveError::Unknown(other.to_string())),
            };
            axis.validate()?;
            Ok(axis)
        })
        .collect::<Result<Vec<Axis>, ArchiveError>>()?;
    validate(&axes)?;
    Ok(axes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traits(panels: usize, movement: f64) -> Traits {
        Traits {
            panels,
            servos: 2,
            modules: 5,
            movement,
        }
    }

    /// Movement bins by hand: still below 1 mrad, then half decades, the
    /// top bin open; NaN and negative are still.
    #[test]
    fn movement_bins_are_half_decades_from_a_milliradian() {
        let a = Axis::MOVEMENT;
        let bin = |m: f64| a.bin(&traits(0, m));
        assert_eq!(bin(0.0), 0);
        assert_eq!(bin(9.9e-4), 0);
        assert_eq!(bin(f64::NAN), 0);
        assert_eq!(bin(-1.0), 0);
        assert_eq!(bin(1e-3), 1);
        assert_eq!(bin(3.1e-3), 1); // below 10^-2.5 = 3.16e-3
        assert_eq!(bin(3.2e-3), 2);
        assert_eq!(bin(1.01), 7); // 10^0 starts the 7th half-decade
        assert_eq!(bin(4.2), 8);
        assert_eq!(bin(99.0), 10);
        assert_eq!(bin(1e9), 10);
        assert!((a.lower_edge(7) - 1.0).abs() < 1e-12);
        assert!((a.lower_edge(2) - 10f64.powf(-2.5)).abs() < 1e-15);
    }

    /// Cells number the grid row by row and come back to their bins.
    #[test]
    fn cells_and_bins_agree() {
        let axes = default_axes(5);
        assert_eq!(cells(&axes), 66);
        assert_eq!(cell(&axes, &traits(0, 0.0)), 0);
        assert_eq!(cell(&axes, &traits(1, 0.0)), 11);
        assert_eq!(cell(&axes, &traits(5, 4.2)), 5 * 11 + 8);
        assert_eq!(
            cell(&axes, &traits(9, 4.2)),
            5 * 11 + 8,
            "past the cap: last bin"
        );
        for c in 0..66 {
            let bins = bins_of(&axes, c);
            assert_eq!(bins[0] * 11 + bins[1], c);
        }
    }

    #[test]
    fn descriptors_parse_with_clear_errors() {
        assert_eq!(parse_axes("panels,movement", 2).unwrap(), default_axes(2));
        assert_eq!(
            parse_axes("servos:4, movement:5:0.01:10", 5).unwrap(),
            vec![
                Axis::Servos { max: 4 },
                Axis::Movement {
                    bins: 5,
                    low: 0.01,
                    high: 10.0
                }
            ]
        );
        let err = |t: &str| parse_axes(t, 5).unwrap_err().to_string();
        assert!(err("colour").contains("unknown descriptor \"colour\""));
        assert!(err("movement:5:1").contains("takes bins, low and high"));
        assert!(err("movement:1:0.01:10").contains("at least 2 bins"));
        assert!(err("movement:5:0:10").contains("0 < low < high"));
        assert!(err("panels:x").contains("not a whole number"));
        assert!(err("").contains("1 to 3 axes"));
        assert!(err("panels,servos,modules,movement").contains("1 to 3 axes"));
        assert!(err("modules:100000,servos:100000").contains("cells"));
    }
}
