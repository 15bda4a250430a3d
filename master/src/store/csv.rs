//! `evaluations.csv`: every stored evaluation as one row, for pandas and
//! R (docs/data.md lists the columns). It is appended after each committed
//! round and rewritten from run.db on resume; both go through [`Line`], so
//! the two can never write a row differently.

use super::EvaluationRow;
use std::fmt::Write;

/// The file's name in a run directory.
pub const EVALUATIONS_CSV: &str = "evaluations.csv";

/// The header row.
pub const HEADER: &str = "evaluation,round,origin,parent,second_parent,rival,accepted,status,fitness,light,energy,angular_movement,modules,servos,panels,cache_hit,worker,seconds,reason\n";

/// One evaluation's row.
pub struct Line<'a> {
    pub id: u64,
    pub round: u64,
    /// `initial` or `offspring`.
    pub origin: &'a str,
    /// (parent, second parent, rival); an initial genome's index stands as
    /// its parent.
    pub parents: [Option<u64>; 3],
    pub accepted: bool,
    pub status: &'a str,
    pub fitness: f64,
    pub light: f64,
    pub energy: f64,
    pub angular_movement: f64,
    pub modules: u32,
    pub servos: u32,
    pub panels: u32,
    pub cache_hit: bool,
    pub worker: &'a str,
    pub seconds: f64,
    /// Why it failed; empty when it did not.
    pub reason: &'a str,
}

/// A text field, quoted when it holds a comma, a quote or a line break.
fn field(text: &str) -> std::borrow::Cow<'_, str> {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\"")).into()
    } else {
        text.into()
    }
}

impl<'a> Line<'a> {
    /// The row of an evaluation about to be committed.
    pub fn of(r: &'a EvaluationRow) -> Line<'a> {
        let (origin, parents) = super::origin_columns(&r.origin);
        let e = &r.evaluation;
        Line {
            id: r.id,
            round: r.round,
            origin,
            parents,
            accepted: r.accepted,
            status: e.status.name(),
            fitness: e.fitness,
            light: e.light,
            energy: e.energy,
            angular_movement: e.angular_movement,
            modules: r.modules,
            servos: r.servos,
            panels: r.panels,
            cache_hit: r.cache_hit,
            worker: &r.worker,
            seconds: r.seconds,
            reason: e.status.reason().unwrap_or(""),
        }
    }

    /// Appends the row, with its line break, to `out`.
    pub fn push_to(&self, out: &mut String) {
        let id = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
        let [parent, second, rival] = self.parents.map(id);
        writeln!(
            out,
            "{},{},{},{parent},{second},{rival},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.id,
            self.round,
            self.origin,
            self.accepted as u8,
            self.status,
            self.fitness,
            self.light,
            self.energy,
            self.angular_movement,
            self.modules,
            self.servos,
            self.panels,
            self.cache_hit as u8,
            field(self.worker),
            self.seconds,
            field(self.reason),
        )
        .expect("writing to a String cannot fail");
    }
}
