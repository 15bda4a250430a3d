//! `master report DIR... --out DIR`: what an experiment found, as one
//! self-contained `index.html` (figures inline, no network needed), the
//! figures as SVG and PNG, and the tables as CSV.
//!
//! Every run directory under the given directories is read (its
//! configuration and fitnesses from run.db, its best.json) and
//! grouped by condition (environment, panel cap, energy cost) over seeds:
//! - best-fitness curves, mean over seeds with a min–max band: per panel
//!   cap across environments at cost 0 (the paper's Figure 7) and per
//!   panel cap across energy costs under the moving light (Figure 11 A-C);
//! - box plots of the angular movement of each seed's final best robot
//!   per cost and panel cap (Figure 11 D);
//! - the Mann–Whitney U tests the paper makes, beside its p-values, and
//!   best-fitness comparisons between environments;
//! - a picture of each condition's final best robot (Figures 6, 8, 9).

use super::charts::{PALETTE, Series, box_chart, line_chart};
use super::load::{Grid, RunData, best_at, load_all};
use super::paper;
use crate::analysis::archives::{
    archive_figures, archive_table, flower_comparisons, strategy_comparisons,
};
use crate::analysis::stats::{MannWhitney, mann_whitney};
use crate::export::render;
use anyhow::{Context, Result};
use pulvinus_common::Environment;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// What the report wrote.
pub struct Report {
    pub index: PathBuf,
    pub runs: usize,
    pub conditions: usize,
    pub comparisons: usize,
}

/// A figure: its file stem, its caption and its SVG.
pub(super) struct Figure {
    pub stem: String,
    pub caption: String,
    pub svg: String,
}

/// One test of the statistics table.
pub(super) struct Comparison {
    pub name: String,
    pub measure: &'static str,
    pub a: String,
    pub b: String,
    pub n: (usize, usize),
    pub medians: (f64, f64),
    pub result: MannWhitney,
    /// Holm's adjustment of `result.p` over the report's family of tests.
    pub holm_p: f64,
    pub paper: Option<paper::Finding>,
}

impl Comparison {
    /// Which side is larger, in words.
    pub fn direction(&self) -> String {
        if self.result.effect > 0.0 {
            format!("{} > {}", self.a, self.b)
        } else if self.result.effect < 0.0 {
            format!("{} < {}", self.a, self.b)
        } else {
            "no difference".into()
        }
    }

    /// The direction the paper found, in words.
    pub fn paper_direction(&self) -> Option<String> {
        self.paper.map(|f| {
            if f.first_larger {
                format!("{} > {}", self.a, self.b)
            } else {
                format!("{} < {}", self.a, self.b)
            }
        })
    }
}

/// A condition's final best robot, drawn.
pub(super) struct RobotPicture {
    pub label: String,
    pub seed: u64,
    pub fitness: f64,
    pub stem: String,
    pub svg: String,
}

/// Reads every run under `dirs` and writes the report into `out`.
pub fn report(dirs: &[PathBuf], out: &Path) -> Result<Report> {
    let runs = load_all(dirs)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let write = |name: &str, bytes: &[u8]| pulvinus_common::write_file(&out.join(name), bytes);
    let grid = Grid::of(&runs)?;
    write("final.csv", final_table(&grid).as_bytes())?;
    write("curves.csv", curve_table(&grid).as_bytes())?;
    write("archives.csv", archive_table(&grid).as_bytes())?;
    let mut figures = fitness_figures(&grid);
    figures.extend(movement_figure(&grid));
    figures.extend(archive_figures(&grid));
    let fonts = crate::export::png::Rasteriser::with_system_fonts();
    for f in &figures {
        write(&format!("{}.svg", f.stem), f.svg.as_bytes())?;
        write(&format!("{}.png", f.stem), &fonts.png(&f.svg)?)?;
    }
    let comparisons = comparisons(&grid);
    write(
        "mann_whitney.csv",
        comparison_table(&comparisons).as_bytes(),
    )?;
    let robots = robot_pictures(&grid)?;
    for r in &robots {
        write(&format!("{}.svg", r.stem), r.svg.as_bytes())?;
        write(
            &format!("{}.png", r.stem),
            &crate::export::png::Rasteriser::plain().png(&r.svg)?,
        )?;
    }
    let page = super::html::page(&super::html::Page {
        dirs,
        runs: runs.len(),
        complete: runs.iter().filter(|r| r.complete).count(),
        conditions: grid.by_condition.len(),
        figures: &figures,
        comparisons: &comparisons,
        robots: &robots,
    });
    write("index.html", page.as_bytes())?;
    Ok(Report {
        index: out.join("index.html"),
        runs: runs.len(),
        conditions: grid.by_condition.len(),
        comparisons: comparisons.len(),
    })
}

/// The last columns of `final.csv` and `curves.csv`: the condition's
/// label, its search and whether its layout has flowers (after the older
/// columns, so that readers by position still read those).
fn condition_columns(c: &crate::evolve::experiment::Condition) -> String {
    format!("{},{},{}", c.label(), c.search.name(), c.flowers)
}

/// `final.csv`: every run's final best robot.
fn final_table(grid: &Grid<'_>) -> String {
    let mut table = String::from(
        "environment,max_solar,energy_cost,seed,complete,best_fitness,angular_movement,dir,condition,search,flowers\n",
    );
    for (c, rs) in grid.conditions() {
        for r in rs {
            let _ = writeln!(
                table,
                "{},{},{},{},{},{},{},{},{}",
                c.environment,
                c.max_solar,
                c.energy_cost,
                r.seed,
                r.complete,
                r.final_fitness,
                r.movement,
                r.dir.display(),
                condition_columns(c)
            );
        }
    }
    table
}

/// `curves.csv`: each run's best fitness over evaluations, on about 200
/// points (and its last).
fn curve_table(grid: &Grid<'_>) -> String {
    let mut table = String::from(
        "environment,max_solar,energy_cost,seed,evaluations,best_fitness,condition,search,flowers\n",
    );
    for (c, rs) in grid.conditions() {
        for r in rs {
            let step = (r.best_so_far.len() / 200).max(1);
            for (i, (e, b)) in r.best_so_far.iter().enumerate() {
                if i % step == 0 || i + 1 == r.best_so_far.len() {
                    let _ = writeln!(
                        table,
                        "{},{},{},{},{e},{b},{}",
                        c.environment,
                        c.max_solar,
                        c.energy_cost,
                        r.seed,
                        condition_columns(c)
                    );
                }
            }
        }
    }
    table
}

/// A condition's best fitness over evaluations: the mean over its seeds
/// with a min–max band, on 60 points.
fn curve_series(rs: &[&RunData], name: String, colour: &'static str) -> Series {
    let budget = rs.iter().map(|r| r.budget).max().unwrap_or(1);
    let points = 60;
    let mut s = Series {
        name,
        colour,
        xs: vec![],
        mean: vec![],
        low: vec![],
        high: vec![],
    };
    for k in 1..=points {
        let at = budget * k / points;
        let values: Vec<f64> = rs.iter().filter_map(|r| best_at(r, at)).collect();
        if values.is_empty() {
            continue;
        }
        s.xs.push(at as f64);
        s.mean
            .push(values.iter().sum::<f64>() / values.len() as f64);
        s.low.push(values.iter().copied().fold(f64::MAX, f64::min));
        s.high.push(values.iter().copied().fold(f64::MIN, f64::max));
    }
    s
}

/// Per panel cap: best fitness across environments at cost 0 (the paper's
/// Figure 7), and across energy costs under the moving light (Figure 11
/// A-C), where there is more than one line to draw.
fn fitness_figures(grid: &Grid<'_>) -> Vec<Figure> {
    let mut figures = vec![];
    for &k in &grid.caps {
        let series: Vec<Series> = Environment::ALL
            .iter()
            .enumerate()
            .filter_map(|(i, env)| {
                grid.find(*env, k, 0.0)
                    .map(|rs| curve_series(rs, env.to_string(), PALETTE[i]))
            })
            .collect();
        if series.len() > 1 {
            figures.push(Figure {
                stem: format!("fitness-environments-solar{k}"),
                caption: format!(
                    "Best fitness per environment, at most {k} panel(s), no energy cost (cf. the paper's Figure 7)."
                ),
                svg: line_chart(&format!("Environments, ≤{k} panel(s), cost 0"), &series),
            });
        }
        let series: Vec<Series> = grid
            .costs
            .iter()
            .enumerate()
            .filter_map(|(i, cost)| {
                grid.find(Environment::Moving, k, *cost)
                    .map(|rs| curve_series(rs, format!("cost {cost}"), PALETTE[i % PALETTE.len()]))
            })
            .collect();
        if series.len() > 1 {
            figures.push(Figure {
                stem: format!("fitness-costs-solar{k}"),
                caption: format!(
                    "Best fitness under the moving light per energy cost, at most {k} panel(s) (cf. Figure 11 A-C)."
                ),
                svg: line_chart(&format!("Moving light, ≤{k} panel(s)"), &series),
            });
        }
    }
    if figures.is_empty() {
        // Nothing to compare (a single run, say): each condition's curve.
        let series: Vec<Series> = grid
            .conditions()
            .enumerate()
            .map(|(i, (c, rs))| curve_series(rs, c.describe(), PALETTE[i % PALETTE.len()]))
            .collect();
        figures.push(Figure {
            stem: "fitness".into(),
            caption: "Best fitness over evaluations (mean over seeds, min–max band).".into(),
            svg: line_chart("Best fitness", &series),
        });
    }
    figures
}

/// Box plots of the final best robots' angular movement under the moving
/// light, per energy cost and panel cap (Figure 11 D).
fn movement_figure(grid: &Grid<'_>) -> Option<Figure> {
    if grid.costs.is_empty() {
        return None;
    }
    let groups: Vec<String> = grid.costs.iter().map(|c| format!("cost {c}")).collect();
    let series: Vec<(String, &'static str, Vec<Vec<f64>>)> = grid
        .caps
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let per_cost = grid
                .costs
                .iter()
                .map(|c| {
                    grid.find(Environment::Moving, k, *c)
                        .map(movement)
                        .unwrap_or_default()
                })
                .collect();
            (
                format!("≤{k} panel(s)"),
                PALETTE[i % PALETTE.len()],
                per_cost,
            )
        })
        .collect();
    Some(Figure {
        stem: "movement-by-cost".into(),
        caption: "Angular movement of each seed's final best robot under the moving light, per energy cost and panel cap (cf. Figure 11 D).".into(),
        svg: box_chart("Angular movement by energy cost", "energy cost", &groups, &series),
    })
}

/// The final best robots' movements, of the runs that are complete: a run
/// still going (a grid reported while it runs) is no seed's final robot.
fn movement(rs: &[&RunData]) -> Vec<f64> {
    rs.iter()
        .filter(|r| r.complete)
        .map(|r| r.movement)
        .collect()
}

/// The final best fitnesses of the complete runs.
fn fitness(rs: &[&RunData]) -> Vec<f64> {
    rs.iter()
        .filter(|r| r.complete)
        .map(|r| r.final_fitness)
        .collect()
}

pub(super) fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    super::charts::quantile(&v, 0.5)
}

/// The Mann–Whitney test of `a` against `b`, if it can be made (both
/// samples non-empty).
pub(super) fn compare(
    name: String,
    measure: &'static str,
    (a_label, a): (String, Vec<f64>),
    (b_label, b): (String, Vec<f64>),
    paper: Option<paper::Finding>,
) -> Option<Comparison> {
    let result = mann_whitney(&a, &b).ok()?;
    Some(Comparison {
        name,
        measure,
        a: a_label,
        b: b_label,
        n: (a.len(), b.len()),
        medians: (median(&a), median(&b)),
        result,
        holm_p: f64::NAN,
        paper,
    })
}

/// The paper's tests where the grid has their conditions: movement at
/// cost 0 against the highest cost, per panel cap; movement between panel
/// caps at cost 0 and at the highest cost; and best fitness between
/// environments at cost 0 (all among the GA's runs); then the GA against
/// MAP-Elites where both ran ([`strategy_comparisons`]); and without
/// against with flowers where both ran ([`flower_comparisons`]).
fn comparisons(grid: &Grid<'_>) -> Vec<Comparison> {
    let mut out = vec![];
    let moving = |k: u32, cost: f64| grid.find(Environment::Moving, k, cost);
    let highest = grid.costs.last().copied().filter(|h| *h > 0.0);
    if let Some(high) = highest {
        for &k in &grid.caps {
            if let (Some(a), Some(b)) = (moving(k, 0.0), moving(k, high)) {
                out.extend(compare(
                    format!("cost 0 vs cost {high}, ≤{k} panel(s)"),
                    "angular movement",
                    ("cost 0".into(), movement(a)),
                    (format!("cost {high}"), movement(b)),
                    paper::cost_effect(k, high),
                ));
            }
        }
    }
    for cost in std::iter::once(0.0).chain(highest) {
        for (ka, kb) in [(1u32, 5u32), (2, 1), (2, 5)] {
            if let (Some(a), Some(b)) = (moving(ka, cost), moving(kb, cost)) {
                out.extend(compare(
                    format!("≤{ka} vs ≤{kb} panels, cost {cost}"),
                    "angular movement",
                    (format!("≤{ka}"), movement(a)),
                    (format!("≤{kb}"), movement(b)),
                    paper::cap_effect(ka, kb, cost),
                ));
            }
        }
    }
    for &k in &grid.caps {
        for (i, ea) in Environment::ALL.iter().enumerate() {
            for eb in &Environment::ALL[i + 1..] {
                if let (Some(a), Some(b)) = (grid.find(*ea, k, 0.0), grid.find(*eb, k, 0.0)) {
                    out.extend(compare(
                        format!("{ea} vs {eb}, ≤{k} panel(s), cost 0"),
                        "best fitness",
                        (ea.to_string(), fitness(a)),
                        (eb.to_string(), fitness(b)),
                        None,
                    ));
                }
            }
        }
    }
    out.extend(strategy_comparisons(grid));
    out.extend(flower_comparisons(grid));
    let ps: Vec<f64> = out.iter().map(|c| c.result.p).collect();
    for (c, holm_p) in out.iter_mut().zip(crate::analysis::stats::holm(&ps)) {
        c.holm_p = holm_p;
    }
    out
}

/// `mann_whitney.csv`.
fn comparison_table(comparisons: &[Comparison]) -> String {
    let mut table = String::from(
        "comparison,measure,a,b,n_a,n_b,median_a,median_b,u,p,p_holm,method,direction,paper_direction,paper_p\n",
    );
    for c in comparisons {
        let _ = writeln!(
            table,
            "\"{}\",{},{},{},{},{},{},{},{},{},{},{},\"{}\",\"{}\",{}",
            c.name,
            c.measure,
            c.a,
            c.b,
            c.n.0,
            c.n.1,
            c.medians.0,
            c.medians.1,
            c.result.u,
            c.result.p,
            c.holm_p,
            format!("{:?}", c.result.method).to_lowercase(),
            c.direction(),
            c.paper_direction().unwrap_or_default(),
            c.paper.map(|f| f.p.to_string()).unwrap_or_default()
        );
    }
    table
}

/// The final best robot of each condition (the best of its seeds), drawn.
fn robot_pictures(grid: &Grid<'_>) -> Result<Vec<RobotPicture>> {
    let mut robots = vec![];
    for (c, rs) in grid.conditions() {
        let Some(best) = rs
            .iter()
            .max_by(|a, b| a.final_fitness.total_cmp(&b.final_fitness))
        else {
            continue;
        };
        let caps = pulvinus_common::Caps::with_max_solar(c.max_solar)?;
        let Ok(plan) = pulvinus_common::develop(&best.genome, c.environment, &caps) else {
            continue;
        };
        robots.push(RobotPicture {
            label: c.describe(),
            seed: best.seed,
            fitness: best.final_fitness,
            stem: format!("robot-{}", c.label()),
            svg: render::render(&plan, &[], 2.5, 5.0).svg,
        });
    }
    Ok(robots)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evolve::experiment::Condition;

    fn run(seed: u64, movement: f64, complete: bool) -> RunData {
        RunData {
            dir: format!("seed-{seed}").into(),
            condition: Condition {
                environment: Environment::Moving,
                max_solar: 1,
                energy_cost: 0.0,
                search: Default::default(),
                flowers: false,
            },
            seed,
            budget: 92,
            best_so_far: vec![(1, 0.5)],
            final_fitness: 0.5,
            movement,
            genome: pulvinus_common::Genome { states: vec![] },
            complete,
            settings: vec![],
            axes: crate::evolve::archive::default_axes(1),
            archive: Default::default(),
        }
    }

    /// Found reporting the findings grid while it ran: a half-done run's
    /// best robot was tested as a seed's final one.
    #[test]
    fn only_complete_runs_are_tested_and_plotted() {
        let runs = [run(0, 1.0, true), run(1, 2.0, true), run(2, 9.0, false)];
        let rs: Vec<&RunData> = runs.iter().collect();
        assert_eq!(movement(&rs), vec![1.0, 2.0]);
        assert_eq!(fitness(&rs), vec![0.5, 0.5]);
    }
}
