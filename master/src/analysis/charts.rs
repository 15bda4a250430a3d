//! The report's charts, drawn as SVG by hand: line charts with bands and
//! box plots are a few dozen elements each, and hand-written SVG keeps
//! them exact, small and free of a plotting stack (resvg rasterises them).

use crate::export::escape;
use std::fmt::Write;

/// Okabe–Ito colours, distinguishable for colour-blind readers.
pub(super) const PALETTE: [&str; 8] = [
    "#0072b2", "#e69f00", "#009e73", "#d55e00", "#cc79a7", "#56b4e9", "#f0e442", "#000000",
];

/// One line of a line chart: a mean with a band from low to high.
pub(super) struct Series {
    pub name: String,
    pub colour: &'static str,
    pub xs: Vec<f64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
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

/// A number as a label: at most three decimals, no trailing zeros.
pub(super) fn number(v: f64) -> String {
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

/// Lines with bands, over evaluations.
pub(super) fn line_chart(title: &str, series: &[Series]) -> String {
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

/// The `q` quantile of sorted values, interpolated.
pub(super) fn quantile(sorted: &[f64], q: f64) -> f64 {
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
pub(super) fn box_chart(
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
            draw_box(&mut svg, &values, left, width, colour, &y);
        }
    }
    let entries: Vec<(String, &str)> = series.iter().map(|(n, c, _)| (n.clone(), *c)).collect();
    legend(&mut svg, &entries);
    svg.push_str("</svg>\n");
    svg
}

/// One box at `left`, `width` wide: whiskers to the extremes, the
/// quartiles, the median, and every value as a dot.
fn draw_box(
    svg: &mut String,
    values: &[f64],
    left: f64,
    width: f64,
    colour: &str,
    y: &dyn Fn(f64) -> f64,
) {
    let mid = left + width / 2.0;
    let (q1, q2, q3) = (
        quantile(values, 0.25),
        quantile(values, 0.5),
        quantile(values, 0.75),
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
    for v in values {
        let _ = writeln!(
            svg,
            "<circle cx=\"{mid:.1}\" cy=\"{:.1}\" r=\"2.2\" fill=\"{colour}\"/>",
            y(*v)
        );
    }
}

/// Viridis at `t` ∈ [0, 1], interpolated between five of its stops
/// (perceptually even, readable in grey and by colour-blind readers).
fn viridis(t: f64) -> String {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let at = t * (STOPS.len() - 1) as f64;
    let i = (at.floor() as usize).min(STOPS.len() - 2);
    let f = at - i as f64;
    let c: Vec<u8> = (0..3)
        .map(|k| (STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f).round() as u8)
        .collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// A heat map: `values[row][column]` (None: an empty cell, drawn light
/// grey), rows labelled up the y axis from the bottom, columns along x,
/// with a colour bar from the smallest value to the largest.
pub(super) fn heat_map(
    title: &str,
    (x_label, x_ticks): (&str, &[String]),
    (y_label, y_ticks): (&str, &[String]),
    values: &[Vec<Option<f64>>],
) -> String {
    let mut svg = String::new();
    frame(&mut svg, title, x_label, y_label);
    let rows = values.len().max(1);
    let columns = values.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let known: Vec<f64> = values.iter().flatten().flatten().copied().collect();
    let lo = known.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = known.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if known.is_empty() {
        (0.0, 1.0)
    } else if hi > lo {
        (lo, hi)
    } else {
        (lo, lo + 1.0)
    };
    let (cw, ch) = (
        (W - LEFT - RIGHT) / columns as f64,
        (H - TOP - BOTTOM) / rows as f64,
    );
    for (r, row) in values.iter().enumerate() {
        let top = H - BOTTOM - (r + 1) as f64 * ch;
        for (c, value) in row.iter().enumerate() {
            let fill = value.map_or("#eeeeee".to_string(), |v| viridis((v - lo) / (hi - lo)));
            let _ = writeln!(
                svg,
                "<rect x=\"{:.1}\" y=\"{top:.1}\" width=\"{cw:.1}\" height=\"{ch:.1}\" fill=\"{fill}\" stroke=\"white\" stroke-width=\"0.5\"/>",
                LEFT + c as f64 * cw
            );
        }
    }
    for (r, label) in y_ticks.iter().enumerate().take(rows) {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            LEFT - 6.0,
            H - BOTTOM - (r as f64 + 0.5) * ch + 4.0,
            escape(label)
        );
    }
    for (c, label) in x_ticks.iter().enumerate().take(columns) {
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\" font-size=\"10\">{}</text>",
            LEFT + (c as f64 + 0.5) * cw,
            H - BOTTOM + 14.0,
            escape(label)
        );
    }
    let _ = writeln!(
        svg,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#333\"/>",
        W - LEFT - RIGHT,
        H - TOP - BOTTOM
    );
    // The colour bar, bottom to top.
    let (bar_x, steps) = (W - RIGHT + 20.0, 40);
    let bar_h = H - TOP - BOTTOM;
    for k in 0..steps {
        let t = (k as f64 + 0.5) / steps as f64;
        let _ = writeln!(
            svg,
            "<rect x=\"{bar_x}\" y=\"{:.1}\" width=\"16\" height=\"{:.2}\" fill=\"{}\"/>",
            TOP + bar_h * (1.0 - (k + 1) as f64 / steps as f64),
            bar_h / steps as f64 + 0.3,
            viridis(t)
        );
    }
    for (v, y) in [(hi, TOP + 4.0), (lo, TOP + bar_h + 4.0)] {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{y:.1}\">{}</text>",
            bar_x + 22.0,
            number(v)
        );
    }
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{:.1}\">best fitness</text><rect x=\"{bar_x}\" y=\"{:.1}\" width=\"16\" height=\"10\" fill=\"#eeeeee\"/><text x=\"{}\" y=\"{:.1}\">empty</text>",
        bar_x + 22.0,
        TOP + bar_h / 2.0,
        TOP + bar_h + 18.0,
        bar_x + 22.0,
        TOP + bar_h + 27.0
    );
    svg.push_str("</svg>\n");
    svg
}
