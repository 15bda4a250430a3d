//! The report's page: one self-contained `index.html`, its figures inline
//! as SVG, so it opens anywhere with no network.

use super::charts::number;
use super::report::{Comparison, Figure, RobotPicture};
use crate::export::escape;
use std::fmt::Write;
use std::path::PathBuf;

/// What the page shows.
pub(super) struct Page<'a> {
    pub dirs: &'a [PathBuf],
    pub runs: usize,
    pub complete: usize,
    pub conditions: usize,
    pub figures: &'a [Figure],
    pub comparisons: &'a [Comparison],
    pub robots: &'a [RobotPicture],
}

/// Narrow screens get one column and tables that scroll inside their box;
/// wide ones two figure columns.
const STYLE: &str = "body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 12px;color:#222}table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}td:first-child,th:first-child{text-align:left}.wide{overflow-x:auto;max-width:100%}figure{display:inline-block;margin:8px 0;vertical-align:top;width:100%;max-width:100%}figure svg{width:100%;height:auto;max-width:100%}figcaption{font-size:13px}.robot{width:300px}.robot svg{width:300px;height:300px}.sig{font-weight:bold}@media (min-width:1000px){figure{width:calc(50% - 12px);margin:8px 4px}}";

/// The whole page.
pub(super) fn page(p: &Page<'_>) -> String {
    let mut html = String::new();
    let _ = writeln!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>pulvinus report</title>\n<style>{STYLE}</style></head><body>"
    );
    let sources: Vec<String> = p.dirs.iter().map(|d| d.display().to_string()).collect();
    let _ = writeln!(
        html,
        "<h1>pulvinus report</h1>\n<p>{} runs ({} complete) in {} conditions, from {}. Tables: <a href=\"final.csv\">final.csv</a> (each run's final best robot), <a href=\"curves.csv\">curves.csv</a> (best fitness over evaluations), <a href=\"mann_whitney.csv\">mann_whitney.csv</a>.</p>",
        p.runs,
        p.complete,
        p.conditions,
        escape(&sources.join(", "))
    );
    let _ = writeln!(html, "<h2>Fitness over evaluations, and movement</h2>");
    for f in p.figures {
        let _ = writeln!(
            html,
            "<figure>{}<figcaption>{} (<a href=\"{stem}.svg\">SVG</a>, <a href=\"{stem}.png\">PNG</a>)</figcaption></figure>",
            f.svg,
            escape(&f.caption),
            stem = f.stem
        );
    }
    tests_table(&mut html, p.comparisons);
    let _ = writeln!(html, "<h2>Final best robots</h2>");
    for r in p.robots {
        let _ = writeln!(
            html,
            "<figure class=\"robot\">{}<figcaption>{}: seed {}, fitness {:.3} (<a href=\"{}.png\">PNG</a>)</figcaption></figure>",
            r.svg,
            escape(&r.label),
            r.seed,
            r.fitness,
            r.stem
        );
    }
    // Says whether anything sticks out sideways (the tests read it).
    let _ = writeln!(
        html,
        "<script>document.body.dataset.fits = String(document.documentElement.scrollWidth <= window.innerWidth);</script>"
    );
    let _ = writeln!(html, "</body></html>");
    html
}

/// The Mann–Whitney tests as a table.
fn tests_table(html: &mut String, comparisons: &[Comparison]) {
    let _ = writeln!(
        html,
        "<h2>Mann–Whitney U tests (two-sided)</h2>\n<p>On each seed's final best robot, of the complete runs (a run still going is left out of the tests and box plots). Holm p: adjusted over the whole table (the family of tests); bold: Holm p &lt; 0.05. The paper's p-values are for {} seeds of 46 000 evaluations; with fewer seeds the same effect gives larger p.</p>\n<div class=\"wide\"><table><tr><th>comparison</th><th>measure</th><th>n</th><th>medians</th><th>U</th><th>p</th><th>Holm p</th><th>direction</th><th>the paper's direction and p</th></tr>",
        super::paper::SEEDS
    );
    for c in comparisons {
        let _ = writeln!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{} / {}</td><td>{} / {}</td><td>{}</td><td>{:.4}</td><td class=\"{}\">{:.4}</td><td>{}</td><td>{}</td></tr>",
            escape(&c.name),
            c.measure,
            c.n.0,
            c.n.1,
            number(c.medians.0),
            number(c.medians.1),
            c.result.u,
            c.result.p,
            if c.holm_p < 0.05 { "sig" } else { "" },
            c.holm_p,
            escape(&c.direction()),
            match (c.paper_direction(), c.paper) {
                (Some(d), Some(f)) => format!("{}, p {}", escape(&d), f.p),
                _ => "–".into(),
            }
        );
    }
    let _ = writeln!(html, "</table></div>");
}
