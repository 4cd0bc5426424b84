//! `fault-lab prepare`: a sheared fault from a loose lattice (compress, settle, pre-shear,
//! hand over), written as a state file.

use super::{step_threads, ConfigArgs};
use crate::engine::io::state_io;
use crate::engine::state::config::Config;
use crate::engine::state::prepare::prepare;
use crate::studies::run::progress_bar;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct PrepareArgs {
    /// Where to write the prepared state.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Random seed (plates, lattice jitter, initial velocities).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Threads stepping the world: 1 to 64, a world using at most its shares (default: every
    /// core, up to 16; the state is the same bits with any number).
    #[arg(long)]
    pub threads: Option<usize>,
}

pub(super) fn cmd_prepare(a: PrepareArgs) -> Result<()> {
    let mut cfg = a.config.load(Config::default())?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    let pr = &cfg.preparation;
    let total =
        ((pr.drag_time + pr.settle_time + pr.preshear_time) / cfg.integration.dt).round() as u64;
    let bar = progress_bar(true, total, "prepare");
    let clock = Instant::now();
    let mut offset = 0u64;
    let mut last_stage = None;
    let mut last_n = 0;
    let threads = step_threads(a.threads)?;
    let world = {
        prepare(&cfg, threads, |stage, done, n| {
            if last_stage != Some(stage) {
                if last_stage.is_some() {
                    offset += last_n;
                }
                last_stage = Some(stage);
                bar.set_message(stage.name());
            }
            last_n = n;
            bar.set_position(offset + done);
        })
    }?;
    bar.finish_and_clear();
    state_io::save(&world, &a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    eprintln!(
        "prepared {} grains in {:.1} s: t = {:.1}, Lz = {:.4}, μ_eff = {:.4}, {} contacts → {}",
        world.n_grains,
        clock.elapsed().as_secs_f64(),
        world.time(),
        world.lz(),
        world.mu_eff(),
        world.loads.contacts,
        a.out.display()
    );
    Ok(())
}
