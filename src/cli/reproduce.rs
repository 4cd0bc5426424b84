//! `fault-lab reproduce`: the paper's protocol end to end (data, figures, report.md).

use super::preset_world;
use crate::measure::cores::Cores;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory (a rerun reuses its finished phases).
    #[arg(long)]
    pub out: PathBuf,
    /// A demonstration-sized protocol (about a minute on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Reproduce from this preset's shipped state (default: spec-default).
    #[arg(long, default_value = "spec-default")]
    pub preset: String,
    /// Worlds stepping at once, each on one thread (default: all cores; the results do not
    /// depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

pub(super) fn cmd_reproduce(a: ReproduceArgs) -> Result<()> {
    let start = preset_world(&a.preset)?;
    let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let ring = crate::engine::io::shipped::preset(&a.preset)
        .map_err(anyhow::Error::msg)?
        .ring;
    let report = crate::studies::reproduce::reproduce(&a.out, a.quick, &start, ring, &cores)?;
    println!("{}", std::fs::read_to_string(&report)?);
    eprintln!("report: {}", report.display());
    Ok(())
}
