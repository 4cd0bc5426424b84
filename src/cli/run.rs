//! `fault-lab run`: the fault headless for a duration (plate.csv, slips.csv, summary.json,
//! the seismogram and its spectrogram, the final state).

use super::{positive_time, step_threads, PerturbArgs, StartArgs};
use crate::studies::run::{run, RunOptions};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Simulated duration [time units].
    #[arg(long)]
    pub duration: f64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Sampling interval of plate.csv [time units].
    #[arg(long, default_value_t = 0.1)]
    pub sample_every: f64,
    /// Sampling interval of seismogram.csv (both plates' normal forces) [time units]; 0 for
    /// none. At most 1.
    #[arg(long, default_value_t = 0.01)]
    pub seismogram_every: f64,
    #[command(flatten)]
    pub perturb: PerturbArgs,
    /// Threads stepping the world: 1 to 64, a world using at most its shares (2 up to 3 071
    /// grains, one more per 1 024, at most 16; default 1; the trajectory is the same bits).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

pub(super) fn cmd_run(a: RunArgs) -> Result<()> {
    positive_time("--duration", a.duration)?;
    positive_time("--sample-every", a.sample_every)?;
    if !(a.seismogram_every.is_finite() && (0.0..=1.0).contains(&a.seismogram_every)) {
        anyhow::bail!(
            "--seismogram-every must be in [0, 1] time units (0: none; got {})",
            a.seismogram_every
        );
    }
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world, &a.start)?;
    let opts = RunOptions {
        duration: a.duration,
        sample_every: a.sample_every,
        out_dir: a.out.clone(),
        progress: true,
        threads: step_threads(Some(a.threads))?,
        seismogram_every: if a.seismogram_every > 0.0 {
            Some(a.seismogram_every)
        } else {
            None
        },
        ring: a.start.measured_ring(),
    };
    let summary = run(&mut world, &opts)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
