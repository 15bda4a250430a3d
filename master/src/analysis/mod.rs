//! Analysis: what runs and experiments found.
//! - [`report`]: the report of runs and grids: tables, figures, tests,
//!   pictures; built from [`load`] (runs read from their stores and files,
//!   grouped by condition), [`charts`] (SVG line and box charts),
//!   [`paper`] (the paper's p-values, as data) and [`html`] (the page);
//! - [`archives`]: every run's behaviour archive, its coverage and
//!   QD-score, heat maps, and the GA against MAP-Elites;
//! - [`stats`]: the Mann–Whitney U test with exact and tie-corrected p.

pub mod archives;
pub mod charts;
pub mod html;
pub mod load;
pub mod paper;
pub mod report;
pub mod stats;
