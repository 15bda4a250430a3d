//! Analysis: what runs and experiments found.
//! - [`report`]: the HTML report with its figures and CSV tables;
//! - [`stats`]: the Mann–Whitney U test with exact and tie-corrected p.

pub mod report;
pub mod stats;
