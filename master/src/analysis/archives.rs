//! The report's view of behaviour: every run's archive (the best fitness
//! reached in each cell of a behaviour grid: MAP-Elites' own archive, and
//! for a GA run the same placement of its evaluations in the default grid
//! at its panel cap), its coverage and QD-score, the archives drawn as heat
//! maps, and the GA against MAP-Elites where a report has both under one
//! condition.
//!
//! Coverage is the share of the grid's cells reached; the QD-score is the
//! sum over reached cells of the best fitness there, each taken as at
//! least 0 (so an extra cell never lowers it, under an energy cost too).

use super::charts::{heat_map, number};
use super::load::{Grid, RunData};
use super::report::{Comparison, Figure, compare, median};
use crate::evolve::archive::{self, Axis, SearchKind};
use crate::evolve::experiment::Condition;
use std::collections::BTreeMap;
use std::fmt::Write;

/// The share of `r`'s grid its evaluations reached.
pub(super) fn coverage(r: &RunData) -> f64 {
    r.archive.len() as f64 / archive::cells(&r.axes) as f64
}

/// Σ max(0, best fitness) over the cells `r` reached.
pub(super) fn qd_score(r: &RunData) -> f64 {
    r.archive.values().map(|f| f.max(0.0)).sum()
}

/// One number of a run, compared across searches.
type Measure = fn(&RunData) -> f64;

fn axes_names(axes: &[Axis]) -> String {
    axes.iter()
        .map(|a| a.name())
        .collect::<Vec<_>>()
        .join(" x ")
}

/// `archives.csv`: one row per run.
pub(super) fn archive_table(grid: &Grid<'_>) -> String {
    let mut out = String::from(
        "condition,search,environment,max_solar,energy_cost,seed,complete,descriptors,cells,filled,coverage,qd_score,best_fitness\n",
    );
    for (c, rs) in grid.conditions() {
        for r in rs {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                c.label(),
                c.search.name(),
                c.environment,
                c.max_solar,
                c.energy_cost,
                r.seed,
                u8::from(r.complete),
                axes_names(&r.axes),
                archive::cells(&r.axes),
                r.archive.len(),
                coverage(r),
                qd_score(r),
                r.final_fitness
            );
        }
    }
    out
}

/// A tick label for `bin` of `axis`.
fn tick(axis: &Axis, bin: u32) -> String {
    match axis {
        Axis::Movement { .. } if bin == 0 => "still".into(),
        Axis::Movement { .. } => number(axis.lower_edge(bin)),
        _ => bin.to_string(),
    }
}

fn axis_label(axis: &Axis) -> String {
    match axis {
        Axis::Panels { .. } => "solar panels".into(),
        Axis::Servos { .. } => "servos".into(),
        Axis::Modules { .. } => "modules".into(),
        Axis::Movement { .. } => "angular movement, rad (lower edge of the bin)".into(),
    }
}

/// One heat map per condition whose complete runs share a grid of one or
/// two axes: the best fitness in each cell over its seeds, titled with
/// the median coverage and QD-score.
pub(super) fn archive_figures(grid: &Grid<'_>) -> Vec<Figure> {
    let mut figures = vec![];
    for (c, rs) in grid.conditions() {
        let complete: Vec<&&RunData> = rs.iter().filter(|r| r.complete).collect();
        let Some(first) = complete.first() else {
            continue;
        };
        let axes = &first.axes;
        if axes.len() > 2 || complete.iter().any(|r| &r.axes != axes) {
            continue;
        }
        let mut best: BTreeMap<u32, f64> = BTreeMap::new();
        for r in &complete {
            for (&cell, &f) in &r.archive {
                let b = best.entry(cell).or_insert(f);
                *b = b.max(f);
            }
        }
        // Rows: the first axis of two (bottom to top); columns: the last.
        let (rows, columns) = match axes.as_slice() {
            [only] => (None, *only),
            [row, column] => (Some(*row), *column),
            _ => continue,
        };
        let row_bins = rows.map_or(1, |a| a.bins());
        let values: Vec<Vec<Option<f64>>> = (0..row_bins)
            .map(|r| {
                (0..columns.bins())
                    .map(|col| best.get(&(r * columns.bins() + col)).copied())
                    .collect()
            })
            .collect();
        let x_ticks: Vec<String> = (0..columns.bins()).map(|b| tick(&columns, b)).collect();
        let y_ticks: Vec<String> = match rows {
            Some(a) => (0..a.bins()).map(|b| tick(&a, b)).collect(),
            None => vec![String::new()],
        };
        let cover = median(&complete.iter().map(|r| coverage(r)).collect::<Vec<_>>());
        let qd = median(&complete.iter().map(|r| qd_score(r)).collect::<Vec<_>>());
        let search = match c.search {
            SearchKind::Ga => "the GA's evaluations",
            SearchKind::MapElites => "MAP-Elites' archive",
        };
        figures.push(Figure {
            stem: format!("archive-{}", c.label()),
            caption: format!(
                "Best fitness per behaviour cell over {} seed(s), {search}: {}. Median coverage {:.0} % of {} cells, median QD-score {} (archives.csv has every run).",
                complete.len(),
                c.describe(),
                100.0 * cover,
                archive::cells(axes),
                number(qd)
            ),
            svg: heat_map(
                &format!("{}: {:.0} % covered", c.describe(), 100.0 * cover),
                (&axis_label(&columns), &x_ticks),
                (
                    &rows.map_or(String::new(), |a| axis_label(&a)),
                    &y_ticks,
                ),
                &values,
            ),
        });
    }
    figures
}

/// The GA against MAP-Elites under each condition that has complete runs
/// of both on one grid: best fitness, coverage and QD-score.
pub(super) fn strategy_comparisons(grid: &Grid<'_>) -> Vec<Comparison> {
    let mut out = vec![];
    for (c, ga) in grid.conditions() {
        if c.search != SearchKind::Ga {
            continue;
        }
        let Some(elites) = grid.find_like(&Condition {
            search: SearchKind::MapElites,
            ..*c
        }) else {
            continue;
        };
        let (ga, elites): (Vec<&RunData>, Vec<&RunData>) = (
            ga.iter().filter(|r| r.complete).copied().collect(),
            elites.iter().filter(|r| r.complete).copied().collect(),
        );
        let Some(axes) = ga.first().map(|r| &r.axes) else {
            continue;
        };
        if ga.iter().chain(&elites).any(|r| &r.axes != axes) {
            continue;
        }
        let label = format!(
            "GA vs MAP-Elites, {}, ≤{} panel(s), cost {}{}",
            c.environment,
            c.max_solar,
            c.energy_cost,
            if c.flowers { ", flowers" } else { "" }
        );
        let measures: [(&'static str, Measure); 3] = [
            ("best fitness", |r| r.final_fitness),
            ("coverage", coverage),
            ("QD-score", qd_score),
        ];
        for (measure, of) in measures {
            out.extend(compare(
                label.clone(),
                measure,
                ("GA".into(), ga.iter().map(|r| of(r)).collect()),
                ("MAP-Elites".into(), elites.iter().map(|r| of(r)).collect()),
                None,
            ));
        }
    }
    out
}

/// Each condition run both without and with flowers (the same search on
/// one grid): best fitness, coverage and QD-score.
pub(super) fn flower_comparisons(grid: &Grid<'_>) -> Vec<Comparison> {
    let mut out = vec![];
    for (c, without) in grid.conditions() {
        if c.flowers {
            continue;
        }
        let Some(with) = grid.find_like(&Condition {
            flowers: true,
            ..*c
        }) else {
            continue;
        };
        let (without, with): (Vec<&RunData>, Vec<&RunData>) = (
            without.iter().filter(|r| r.complete).copied().collect(),
            with.iter().filter(|r| r.complete).copied().collect(),
        );
        let label = format!(
            "without vs with flowers, {}, ≤{} panel(s), cost {}{}",
            c.environment,
            c.max_solar,
            c.energy_cost,
            match c.search {
                SearchKind::Ga => String::new(),
                other => format!(", {}", other.describe()),
            }
        );
        let same_grid = without
            .first()
            .is_some_and(|first| without.iter().chain(&with).all(|r| r.axes == first.axes));
        let mut measures: Vec<(&'static str, Measure)> =
            vec![("best fitness", |r| r.final_fitness)];
        if same_grid {
            measures.push(("coverage", coverage));
            measures.push(("QD-score", qd_score));
        }
        for (measure, of) in measures {
            out.extend(compare(
                label.clone(),
                measure,
                (
                    "without flowers".into(),
                    without.iter().map(|r| of(r)).collect(),
                ),
                ("with flowers".into(), with.iter().map(|r| of(r)).collect()),
                None,
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::Environment;

    fn run(search: SearchKind, seed: u64, cells: &[(u32, f64)]) -> RunData {
        RunData {
            dir: format!("{search:?}-{seed}").into(),
            condition: Condition {
                environment: Environment::Moving,
                max_solar: 1,
                energy_cost: 0.0,
                search,
                flowers: false,
            },
            seed,
            budget: 92,
            best_so_far: vec![(1, 0.5)],
            final_fitness: cells.iter().map(|c| c.1).fold(0.0, f64::max),
            movement: 0.0,
            genome: pulvinus_common::Genome { states: vec![] },
            complete: true,
            settings: vec![],
            axes: archive::default_axes(1),
            archive: cells.iter().copied().collect(),
        }
    }

    /// Coverage and QD-score by hand on the 2 × 11 grid of one panel; the
    /// heat map holds each cell's best over the seeds where the grid puts
    /// it; the GA is compared with MAP-Elites on all three measures.
    #[test]
    fn archives_are_measured_drawn_and_compared() {
        let ga = run(SearchKind::Ga, 0, &[(0, 0.1), (11, 0.9), (12, -0.5)]);
        assert!((coverage(&ga) - 3.0 / 22.0).abs() < 1e-15);
        assert_eq!(qd_score(&ga), 1.0, "a negative elite counts as 0");
        let runs = [
            ga,
            run(SearchKind::Ga, 1, &[(0, 0.2)]),
            run(SearchKind::MapElites, 0, &[(0, 0.3), (11, 0.4), (21, 2.0)]),
            run(SearchKind::MapElites, 1, &[(0, 0.3), (5, 0.4)]),
        ];
        let grid = Grid::of(&runs).unwrap();
        let table = archive_table(&grid);
        assert_eq!(table.lines().count(), 5);
        assert!(
            table.contains(
                "moving-solar1-cost0-map-elites,map-elites,moving,1,0,0,1,panels x movement,22,3,"
            ),
            "{table}"
        );
        let figures = archive_figures(&grid);
        assert_eq!(figures.len(), 2);
        assert_eq!(figures[1].stem, "archive-moving-solar1-cost0-map-elites");
        assert!(
            figures[1].caption.contains("over 2 seed(s)"),
            "{}",
            figures[1].caption
        );
        assert!(figures[1].caption.contains("of 22 cells"));
        // 5 cells filled of 22 in the union: 0, 5, 11, 21 (and the GA's own).
        let filled = |svg: &str| svg.matches("height=\"").count();
        assert!(filled(&figures[1].svg) > 22, "every cell drawn");
        let comparisons = strategy_comparisons(&grid);
        let measures: Vec<&str> = comparisons.iter().map(|c| c.measure).collect();
        assert_eq!(measures, ["best fitness", "coverage", "QD-score"]);
        assert_eq!(comparisons[0].n, (2, 2));
        let (a, b) = comparisons[2].medians;
        assert!(
            (a - 0.6).abs() < 1e-12 && (b - 1.7).abs() < 1e-12,
            "{a} {b}"
        );
    }

    /// Runs without and with flowers under one condition are compared on
    /// all three measures, their medians by hand; the GA-vs-MAP-Elites
    /// tests leave them alone.
    #[test]
    fn runs_with_flowers_are_compared_with_runs_without() {
        let flowered = |seed, cells: &[(u32, f64)]| {
            let mut r = run(SearchKind::Ga, seed, cells);
            r.condition.flowers = true;
            r.dir = format!("flowers-{seed}").into();
            r
        };
        let runs = [
            run(SearchKind::Ga, 0, &[(0, 0.1)]),
            run(SearchKind::Ga, 1, &[(0, 0.3)]),
            flowered(0, &[(0, 0.5), (11, 1.5)]),
            flowered(1, &[(0, 0.7), (12, 2.5)]),
        ];
        let grid = Grid::of(&runs).unwrap();
        assert!(strategy_comparisons(&grid).is_empty());
        let comparisons = flower_comparisons(&grid);
        let measures: Vec<&str> = comparisons.iter().map(|c| c.measure).collect();
        assert_eq!(measures, ["best fitness", "coverage", "QD-score"]);
        assert!(
            comparisons[0]
                .name
                .starts_with("without vs with flowers, moving")
        );
        assert_eq!(
            (comparisons[0].a.as_str(), comparisons[0].b.as_str()),
            ("without flowers", "with flowers")
        );
        assert_eq!(comparisons[0].medians, (0.2, 2.0));
        assert_eq!(comparisons[2].medians, (0.2, 2.6));
    }
}
