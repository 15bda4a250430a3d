//! `master report DIR... --out DIR`: what an experiment found, as one
//! self-contained `index.html` (figures inline, no network needed), the
//! figures as SVG and PNG, and the tables as CSV.
//!
//! Every run directory under the given directories is read (its
//! configuration from run.db, its evaluations.csv and best.json) and
//! grouped by condition (environment, panel cap, energy cost) over seeds:
//! - best-fitness curves, mean over seeds with a min–max band: per panel
//!   cap across environments at cost 0 (the paper's Figure 7) and per
//!   panel cap across energy costs under the moving light (Figure 11 A-C);
//! - box plots of the angular movement of each seed's final best robot
//!   per cost and panel cap (Figure 11 D);
//! - the Mann–Whitney U tests the paper makes, beside its p-values, and
//!   best-fitness comparisons between environments;
//! - a picture of each condition's final best robot (Figures 6, 8, 9).

use crate::analysis::stats::{MannWhitney, mann_whitney};
use crate::evolve::experiment::Condition;
use crate::evolve::run::RunConfig;
use crate::export::render;
use crate::store::files::{BestFile, RunStatus, Summary};
use crate::store::{DATABASE, RunStore};
use anyhow::{Context, Result};
use pulvinus_common::{Environment, Genome};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Okabe–Ito colours, distinguishable for colour-blind readers.
const PALETTE: [&str; 8] = [
    "#0072b2", "#e69f00", "#009e73", "#d55e00", "#cc79a7", "#56b4e9", "#f0e442", "#000000",
];

/// What the report reads of one run.
struct RunData {
    dir: PathBuf,
    condition: Condition,
    seed: u64,
    budget: u64,
    /// (evaluations done, best fitness so far), one point per evaluation.
    best_so_far: Vec<(u64, f64)>,
    final_fitness: f64,
    movement: f64,
    genome: Genome,
    complete: bool,
}

fn find_runs(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    if dir.join(DATABASE).exists() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    if depth == 0 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for e in entries {
        find_runs(&e, depth - 1, out)?;
    }
    Ok(())
}

/// What the report needs of the run in `dir`, from its store (the
/// configuration and every fitness), its best.json and its summary.json.
fn load_run(dir: &Path) -> Result<RunData> {
    let store = RunStore::open(dir)?;
    let config: RunConfig = serde_json::from_str(&store.config_json()?)
        .with_context(|| format!("{}: configuration", dir.display()))?;
    let mut best = f64::NEG_INFINITY;
    let best_so_far = store
        .fitnesses()?
        .into_iter()
        .map(|(evaluation, fitness)| {
            best = best.max(fitness);
            (evaluation + 1, best)
        })
        .collect();
    let best_file = BestFile::read(dir)?;
    // A run killed before its first summary counts as unfinished.
    let complete = Summary::read(dir).is_ok_and(|s| s.status == RunStatus::Complete);
    Ok(RunData {
        dir: dir.to_path_buf(),
        condition: Condition::of(&config.scenario),
        seed: config.seed,
        budget: config.ga.budget,
        best_so_far,
        final_fitness: best_file.fitness,
        movement: best_file.result.angular_movement,
        genome: best_file.genome,
        complete,
    })
}

/// Best fitness after `at` evaluations.
fn best_at(run: &RunData, at: u64) -> Option<f64> {
    let i = run.best_so_far.partition_point(|(e, _)| *e <= at);
    (i > 0).then(|| run.best_so_far[i - 1].1)
}

struct Series {
    name: String,
    colour: &'static str,
    xs: Vec<f64>,
    mean: Vec<f64>,
    low: Vec<f64>,
    high: Vec<f64>,
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Round tick steps for a range.
fn ticks(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / count as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let start = (lo / step).ceil() * step;
    (0..)
        .map(|k| start + k as f64 * step)
        .take_while(|v| *v <= hi + 1e-9 * span)
        .collect()
}

fn number(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1000.0 {
        format!("{}", v.round())
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 170.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 55.0;

fn frame(svg: &mut String, title: &str, x_label: &str, y_label: &str) {
    let _ = writeln!(
        svg,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"12\">"
    );
    let _ = writeln!(svg, "<rect width=\"{W}\" height=\"{H}\" fill=\"white\"/>");
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"14\" font-weight=\"bold\">{}</text>",
        LEFT + (W - LEFT - RIGHT) / 2.0,
        escape(title)
    );
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
        LEFT + (W - LEFT - RIGHT) / 2.0,
        H - 12.0,
        escape(x_label)
    );
    let _ = writeln!(
        svg,
        "<text transform=\"translate(18 {}) rotate(-90)\" text-anchor=\"middle\">{}</text>",
        TOP + (H - TOP - BOTTOM) / 2.0,
        escape(y_label)
    );
}

fn y_axis(svg: &mut String, lo: f64, hi: f64, y: &dyn Fn(f64) -> f64) {
    for t in ticks(lo, hi, 6) {
        let py = y(t);
        let _ = writeln!(
            svg,
            "<line x1=\"{LEFT}\" y1=\"{py:.1}\" x2=\"{}\" y2=\"{py:.1}\" stroke=\"#e6e6e6\"/><text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            W - RIGHT,
            LEFT - 6.0,
            py + 4.0,
            number(t)
        );
    }
    let _ = writeln!(
        svg,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#333\"/>",
        W - LEFT - RIGHT,
        H - TOP - BOTTOM
    );
}

fn legend(svg: &mut String, entries: &[(String, &str)]) {
    for (i, (name, colour)) in entries.iter().enumerate() {
        let y = TOP + 10.0 + i as f64 * 18.0;
        let _ = writeln!(
            svg,
            "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"10\" fill=\"{colour}\"/><text x=\"{}\" y=\"{}\">{}</text>",
            W - RIGHT + 12.0,
            y - 9.0,
            W - RIGHT + 32.0,
            y,
            escape(name)
        );
    }
}

fn line_chart(title: &str, series: &[Series]) -> String {
    let mut svg = String::new();
    frame(
        &mut svg,
        title,
        "evaluations",
        "best fitness (mean, min–max over seeds)",
    );
    let x_max = series
        .iter()
        .flat_map(|s| s.xs.iter().copied())
        .fold(1.0, f64::max);
    let (mut lo, mut hi) = (0.0f64, f64::MIN);
    for s in series {
        for v in s.low.iter().chain(&s.high) {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if hi <= lo {
        hi = lo + 1.0;
    }
    hi += 0.05 * (hi - lo);
    let x = |v: f64| LEFT + v / x_max * (W - LEFT - RIGHT);
    let y = |v: f64| H - BOTTOM - (v - lo) / (hi - lo) * (H - TOP - BOTTOM);
    y_axis(&mut svg, lo, hi, &y);
    for t in ticks(0.0, x_max, 5) {
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            x(t),
            H - BOTTOM + 16.0,
            number(t)
        );
    }
    for s in series {
        let band: Vec<String> =
            s.xs.iter()
                .zip(&s.high)
                .map(|(a, b)| format!("{:.1},{:.1}", x(*a), y(*b)))
                .chain(
                    s.xs.iter()
                        .zip(&s.low)
                        .rev()
                        .map(|(a, b)| format!("{:.1},{:.1}", x(*a), y(*b))),
                )
                .collect();
        let _ = writeln!(
            svg,
            "<polygon points=\"{}\" fill=\"{}\" fill-opacity=\"0.15\" stroke=\"none\"/>",
            band.join(" "),
            s.colour
        );
        let line: Vec<String> =
            s.xs.iter()
                .zip(&s.mean)
                .map(|(a, b)| format!("{:.1},{:.1}", x(*a), y(*b)))
                .collect();
        let _ = writeln!(
            svg,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"2\"/>",
            line.join(" "),
            s.colour
        );
    }
    let entries: Vec<(String, &str)> = series.iter().map(|s| (s.name.clone(), s.colour)).collect();
    legend(&mut svg, &entries);
    svg.push_str("</svg>\n");
    svg
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos.fract());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

/// Box plots: for each x group, one box per series (median, quartiles,
/// whiskers to the extremes, every value as a dot).
fn box_chart(
    title: &str,
    x_label: &str,
    groups: &[String],
    series: &[(String, &'static str, Vec<Vec<f64>>)],
) -> String {
    let mut svg = String::new();
    frame(
        &mut svg,
        title,
        x_label,
        "angular movement of the final best robot, rad",
    );
    let (mut lo, mut hi) = (0.0f64, f64::MIN);
    for (_, _, per_group) in series {
        for v in per_group.iter().flatten() {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if hi <= lo {
        hi = lo + 1.0;
    }
    hi += 0.05 * (hi - lo);
    let y = |v: f64| H - BOTTOM - (v - lo) / (hi - lo) * (H - TOP - BOTTOM);
    y_axis(&mut svg, lo, hi, &y);
    let slot = (W - LEFT - RIGHT) / groups.len().max(1) as f64;
    let width = slot * 0.8 / series.len().max(1) as f64;
    for (g, name) in groups.iter().enumerate() {
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            LEFT + slot * (g as f64 + 0.5),
            H - BOTTOM + 16.0,
            escape(name)
        );
        for (k, (_, colour, per_group)) in series.iter().enumerate() {
            let mut values = per_group.get(g).cloned().unwrap_or_default();
            if values.is_empty() {
                continue;
            }
            values.sort_by(f64::total_cmp);
            let left = LEFT + slot * g as f64 + slot * 0.1 + width * k as f64;
            let mid = left + width / 2.0;
            let (q1, q2, q3) = (
                quantile(&values, 0.25),
                quantile(&values, 0.5),
                quantile(&values, 0.75),
            );
            let _ = writeln!(
                svg,
                "<line x1=\"{mid:.1}\" y1=\"{:.1}\" x2=\"{mid:.1}\" y2=\"{:.1}\" stroke=\"{colour}\"/>",
                y(values[0]),
                y(*values.last().unwrap())
            );
            let _ = writeln!(
                svg,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{colour}\" fill-opacity=\"0.35\" stroke=\"{colour}\"/>",
                left + width * 0.1,
                y(q3),
                width * 0.8,
                (y(q1) - y(q3)).max(0.5)
            );
            let _ = writeln!(
                svg,
                "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"2.5\"/>",
                left + width * 0.1,
                y(q2),
                left + width * 0.9,
                y(q2)
            );
            for v in &values {
                let _ = writeln!(
                    svg,
                    "<circle cx=\"{mid:.1}\" cy=\"{:.1}\" r=\"2.2\" fill=\"{colour}\"/>",
                    y(*v)
                );
            }
        }
    }
    let entries: Vec<(String, &str)> = series.iter().map(|(n, c, _)| (n.clone(), *c)).collect();
    legend(&mut svg, &entries);
    svg.push_str("</svg>\n");
    svg
}

/// One row of the statistics table.
struct Comparison {
    name: String,
    measure: &'static str,
    a: String,
    b: String,
    n: (usize, usize),
    medians: (f64, f64),
    result: MannWhitney,
    paper_p: Option<f64>,
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// What the report wrote.
pub struct Report {
    pub index: PathBuf,
    pub runs: usize,
    pub conditions: usize,
    pub comparisons: usize,
}

/// Reads every run under `dirs` and writes the report into `out`.
pub fn report(dirs: &[PathBuf], out: &Path) -> Result<Report> {
    let mut paths = vec![];
    for d in dirs {
        find_runs(d, 3, &mut paths)?;
    }
    anyhow::ensure!(
        !paths.is_empty(),
        "no run directories (with a run.db) under {}",
        dirs.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut runs = vec![];
    for p in &paths {
        runs.push(load_run(p).with_context(|| format!("reading the run in {}", p.display()))?);
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let write = |name: &str, bytes: &[u8]| pulvinus_common::write_file(&out.join(name), bytes);

    // Group by condition, in a stable order.
    let mut by_condition: BTreeMap<(usize, u32, u64), (Condition, Vec<&RunData>)> = BTreeMap::new();
    for r in &runs {
        by_condition
            .entry(r.condition.order())
            .or_insert((r.condition, vec![]))
            .1
            .push(r);
    }
    for (_, rs) in by_condition.values_mut() {
        rs.sort_by_key(|r| r.seed);
    }
    let find = |env: Environment, solar: u32, cost: f64| {
        by_condition
            .values()
            .find(|(c, _)| c.environment == env && c.max_solar == solar && c.energy_cost == cost)
            .map(|(_, rs)| rs.clone())
    };
    let caps: Vec<u32> = {
        let mut v: Vec<u32> = runs.iter().map(|r| r.condition.max_solar).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let costs: Vec<f64> = {
        let mut v: Vec<f64> = runs
            .iter()
            .filter(|r| r.condition.environment == Environment::Moving)
            .map(|r| r.condition.energy_cost)
            .collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };

    // Tables: the final result of every run, and the curves.
    let mut finals = String::from(
        "environment,max_solar,energy_cost,seed,complete,best_fitness,angular_movement,dir\n",
    );
    let mut curves =
        String::from("environment,max_solar,energy_cost,seed,evaluations,best_fitness\n");
    for (c, rs) in by_condition.values() {
        for r in rs {
            let _ = writeln!(
                finals,
                "{},{},{},{},{},{},{},{}",
                c.environment,
                c.max_solar,
                c.energy_cost,
                r.seed,
                r.complete,
                r.final_fitness,
                r.movement,
                r.dir.display()
            );
            let step = (r.best_so_far.len() / 200).max(1);
            for (i, (e, b)) in r.best_so_far.iter().enumerate() {
                if i % step == 0 || i + 1 == r.best_so_far.len() {
                    let _ = writeln!(
                        curves,
                        "{},{},{},{},{e},{b}",
                        c.environment, c.max_solar, c.energy_cost, r.seed
                    );
                }
            }
        }
    }
    write("final.csv", finals.as_bytes())?;
    write("curves.csv", curves.as_bytes())?;

    // Curves: mean over seeds with a min–max band, on 60 points.
    let series_of = |rs: &[&RunData], name: String, colour: &'static str| {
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
    };
    let mut figures: Vec<(String, String, String)> = vec![]; // (file stem, caption, svg)
    for &k in &caps {
        let series: Vec<Series> = Environment::ALL
            .iter()
            .enumerate()
            .filter_map(|(i, env)| {
                find(*env, k, 0.0).map(|rs| series_of(&rs, env.to_string(), PALETTE[i]))
            })
            .collect();
        if series.len() > 1 {
            figures.push((
                format!("fitness-environments-solar{k}"),
                format!(
                    "Best fitness per environment, at most {k} panel(s), no energy cost (cf. the paper's Figure 7)."
                ),
                line_chart(&format!("Environments, ≤{k} panel(s), cost 0"), &series),
            ));
        }
        let series: Vec<Series> = costs
            .iter()
            .enumerate()
            .filter_map(|(i, cost)| {
                find(Environment::Moving, k, *cost)
                    .map(|rs| series_of(&rs, format!("cost {cost}"), PALETTE[i % PALETTE.len()]))
            })
            .collect();
        if series.len() > 1 {
            figures.push((
                format!("fitness-costs-solar{k}"),
                format!(
                    "Best fitness under the moving light per energy cost, at most {k} panel(s) (cf. Figure 11 A-C)."
                ),
                line_chart(&format!("Moving light, ≤{k} panel(s)"), &series),
            ));
        }
    }
    if !costs.is_empty() {
        let groups: Vec<String> = costs.iter().map(|c| format!("cost {c}")).collect();
        let series: Vec<(String, &'static str, Vec<Vec<f64>>)> = caps
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let per_cost = costs
                    .iter()
                    .map(|c| {
                        find(Environment::Moving, k, *c)
                            .map(|rs| rs.iter().map(|r| r.movement).collect())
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
        figures.push((
            "movement-by-cost".into(),
            "Angular movement of each seed's final best robot under the moving light, per energy cost and panel cap (cf. Figure 11 D).".into(),
            box_chart("Angular movement by energy cost", "energy cost", &groups, &series),
        ));
    }
    let fonts = crate::export::png::Rasteriser::with_system_fonts();
    for (stem, _, svg) in &figures {
        write(&format!("{stem}.svg"), svg.as_bytes())?;
        write(&format!("{stem}.png"), &fonts.png(svg)?)?;
    }

    // Statistics.
    let movement = |rs: &[&RunData]| rs.iter().map(|r| r.movement).collect::<Vec<f64>>();
    let fitness = |rs: &[&RunData]| rs.iter().map(|r| r.final_fitness).collect::<Vec<f64>>();
    let mut comparisons = vec![];
    let mut compare = |name: String,
                       measure: &'static str,
                       (a_label, a): (String, Vec<f64>),
                       (b_label, b): (String, Vec<f64>),
                       paper_p: Option<f64>| {
        if let Ok(result) = mann_whitney(&a, &b) {
            comparisons.push(Comparison {
                name,
                measure,
                a: a_label,
                b: b_label,
                n: (a.len(), b.len()),
                medians: (median(&a), median(&b)),
                result,
                paper_p,
            });
        }
    };
    let highest = costs.last().copied();
    let paper_cost = |k: u32| match k {
        1 => Some(0.0000779),
        2 => Some(0.0000300),
        5 => Some(0.0050966),
        _ => None,
    };
    if let Some(high) = highest.filter(|h| *h > 0.0) {
        for &k in &caps {
            if let (Some(a), Some(b)) = (
                find(Environment::Moving, k, 0.0),
                find(Environment::Moving, k, high),
            ) {
                compare(
                    format!("cost 0 vs cost {high}, ≤{k} panel(s)"),
                    "angular movement",
                    ("cost 0".into(), movement(&a)),
                    (format!("cost {high}"), movement(&b)),
                    if high == 8.0 { paper_cost(k) } else { None },
                );
            }
        }
    }
    let mut cost_points = vec![0.0];
    cost_points.extend(highest.filter(|h| *h > 0.0));
    for &cost in &cost_points {
        for (ka, kb, paper) in [
            (
                1u32,
                5u32,
                if cost == 0.0 {
                    Some(0.0030495)
                } else if cost == 8.0 {
                    Some(0.0070689)
                } else {
                    None
                },
            ),
            (2, 1, None),
            (2, 5, None),
        ] {
            if let (Some(a), Some(b)) = (
                find(Environment::Moving, ka, cost),
                find(Environment::Moving, kb, cost),
            ) {
                compare(
                    format!("≤{ka} vs ≤{kb} panels, cost {cost}"),
                    "angular movement",
                    (format!("≤{ka}"), movement(&a)),
                    (format!("≤{kb}"), movement(&b)),
                    paper,
                );
            }
        }
    }
    for &k in &caps {
        for (i, ea) in Environment::ALL.iter().enumerate() {
            for eb in &Environment::ALL[i + 1..] {
                if let (Some(a), Some(b)) = (find(*ea, k, 0.0), find(*eb, k, 0.0)) {
                    compare(
                        format!("{ea} vs {eb}, ≤{k} panel(s), cost 0"),
                        "best fitness",
                        (ea.to_string(), fitness(&a)),
                        (eb.to_string(), fitness(&b)),
                        None,
                    );
                }
            }
        }
    }
    let mut table = String::from(
        "comparison,measure,a,b,n_a,n_b,median_a,median_b,u,p,method,direction,paper_p\n",
    );
    let direction = |c: &Comparison| {
        if c.result.effect > 0.0 {
            format!("{} > {}", c.a, c.b)
        } else if c.result.effect < 0.0 {
            format!("{} < {}", c.a, c.b)
        } else {
            "no difference".into()
        }
    };
    for c in &comparisons {
        let _ = writeln!(
            table,
            "\"{}\",{},{},{},{},{},{},{},{},{},{},\"{}\",{}",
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
            format!("{:?}", c.result.method).to_lowercase(),
            direction(c),
            c.paper_p.map(|p| p.to_string()).unwrap_or_default()
        );
    }
    write("mann_whitney.csv", table.as_bytes())?;

    // The final best robot of each condition (the best of its seeds).
    let mut robots = vec![];
    for (c, rs) in by_condition.values() {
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
        let picture = render::render(&plan, &[], 2.5, 5.0);
        let stem = format!("robot-{}", c.label());
        write(&format!("{stem}.svg"), picture.svg.as_bytes())?;
        write(&format!("{stem}.png"), &render::png(&picture)?)?;
        robots.push((
            c.describe(),
            best.seed,
            best.final_fitness,
            stem,
            picture.svg,
        ));
    }

    // The page.
    let mut html = String::new();
    let _ = writeln!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>pulvinus report</title>\n<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 7px;text-align:right}}td:first-child,th:first-child{{text-align:left}}figure{{display:inline-block;margin:8px;vertical-align:top}}figcaption{{font-size:13px;max-width:640px}}.robot svg{{width:300px;height:300px}}.sig{{font-weight:bold}}</style></head><body>"
    );
    let complete = runs.iter().filter(|r| r.complete).count();
    let _ = writeln!(
        html,
        "<h1>pulvinus report</h1>\n<p>{} runs ({} complete) in {} conditions, from {}. Tables: <a href=\"final.csv\">final.csv</a> (each run's final best robot), <a href=\"curves.csv\">curves.csv</a> (best fitness over evaluations), <a href=\"mann_whitney.csv\">mann_whitney.csv</a>.</p>",
        runs.len(),
        complete,
        by_condition.len(),
        escape(
            &dirs
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    );
    let _ = writeln!(html, "<h2>Fitness over evaluations, and movement</h2>");
    for (stem, caption, svg) in &figures {
        let _ = writeln!(
            html,
            "<figure>{svg}<figcaption>{} (<a href=\"{stem}.svg\">SVG</a>, <a href=\"{stem}.png\">PNG</a>)</figcaption></figure>",
            escape(caption)
        );
    }
    let _ = writeln!(
        html,
        "<h2>Mann–Whitney U tests (two-sided)</h2>\n<p>On each seed's final best robot. Bold: p &lt; 0.05. The paper's p-values are for 12 seeds of 46 000 evaluations; with fewer seeds the same effect gives larger p.</p>\n<table><tr><th>comparison</th><th>measure</th><th>n</th><th>medians</th><th>U</th><th>p</th><th>direction</th><th>paper's p</th></tr>"
    );
    for c in &comparisons {
        let _ = writeln!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{} / {}</td><td>{} / {}</td><td>{}</td><td class=\"{}\">{:.4}</td><td>{}</td><td>{}</td></tr>",
            escape(&c.name),
            c.measure,
            c.n.0,
            c.n.1,
            number(c.medians.0),
            number(c.medians.1),
            c.result.u,
            if c.result.p < 0.05 { "sig" } else { "" },
            c.result.p,
            escape(&direction(c)),
            c.paper_p
                .map(|p| format!("{p}"))
                .unwrap_or_else(|| "–".into())
        );
    }
    let _ = writeln!(html, "</table>\n<h2>Final best robots</h2>");
    for (label, seed, fitness, stem, svg) in &robots {
        let _ = writeln!(
            html,
            "<figure class=\"robot\">{svg}<figcaption>{}: seed {seed}, fitness {fitness:.3} (<a href=\"{stem}.png\">PNG</a>)</figcaption></figure>",
            escape(label)
        );
    }
    let _ = writeln!(html, "</body></html>");
    write("index.html", html.as_bytes())?;
    Ok(Report {
        index: out.join("index.html"),
        runs: runs.len(),
        conditions: by_condition.len(),
        comparisons: comparisons.len(),
    })
}
