//! `master report`: what runs and experiments found, as HTML.

use crate::analysis::report;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// The flags of `master report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Experiment or run directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where the report goes.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn report(args: ReportArgs) -> Result<()> {
    let ReportArgs { dirs, out } = args;
    let r = report::report(&dirs, &out)?;
    eprintln!(
        "{} runs in {} conditions, {} tests: open {}",
        r.runs,
        r.conditions,
        r.comparisons,
        r.index.display()
    );
    Ok(())
}
