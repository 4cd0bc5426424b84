//! `fault-lab cycle`: the song along the stick-slip cycle, conditioned on slips.

use super::StartArgs;
use crate::measure::cores::Cores;
use crate::studies::cycle::{cycle, CycleOptions};
use anyhow::{bail, Result};
use clap::Args;
use std::f64::consts::PI;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct CycleArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Simulated duration [time units] (≤ 20 000): long enough for the slips wanted.
    #[arg(long, default_value_t = 800.0)]
    pub duration: f64,
    /// Interval between Eq. (2)'s replicas [time units] (at most 5 000 replicas).
    #[arg(long, default_value_t = 4.0)]
    pub replica_every: f64,
    /// The replicas' window T_w [time units] (π/T_w = 0.05π at 20).
    #[arg(long, default_value_t = 20.0)]
    pub window: f64,
    /// ω_ring [rad/time] (default: the preset's measured one; required for any other start).
    #[arg(long)]
    pub omega_ring: Option<f64>,
    /// Worlds stepping at once, the run and replicas (default: all cores; the results do not
    /// depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output directory (cycle.json, cycle.csv, replicas.csv, cycle.png).
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn cmd_cycle(a: CycleArgs) -> Result<()> {
    let measured = a.start.measured_ring();
    let (omega_ring, gamma_ring) = match (a.omega_ring, measured) {
        (Some(w), _) => (w, None),
        (None, Some(r)) => (r.omega, Some(r.gamma)),
        (None, None) => bail!(
            "--omega-ring: this start's ω_ring is not measured (a preset's state as shipped has \
             it); measure it with `fault-lab ringdown` and give the number"
        ),
    };
    let opts = CycleOptions {
        duration: a.duration,
        replica_every: a.replica_every,
        window: a.window,
        omega_ring,
        gamma_ring,
    };
    let mut world = a.start.world()?;
    crate::studies::cycle::validate(&opts, world.n_grains)?;
    let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let r = cycle(&mut world, &opts, &cores, &a.out)?;
    eprintln!(
        "{} slips in t = {:.0} … {:.0} ({:.0} s); around ω_ring = {:.3}π: song share {:.3} in deep \
         stick (−40 … −10), {:.3} near slips (−10 … 0); song amplitude decays after slips at \
         {:.3}/time (the ring's Γ: {}), the grains' energy at ω_ring at {:.3}/time (2Γ for a \
         ring), near slips {:.2} × deep stick; Ĉ near ω_ring near slips over deep stick: Eq. (2) \
         {:.2}, fluctuation {:.2}, z {:.2} → {}",
        r.slips.len(),
        r.t_start,
        r.t_end,
        r.wall_s,
        omega_ring / PI,
        r.song_share_deep_stick,
        r.song_share_near_slip,
        r.song_amplitude_decay_after,
        gamma_ring.map_or("not measured".into(), |g| format!("{g:.3}")),
        r.band_energy_decay_after,
        r.band_energy_rise,
        r.eq2_rise,
        r.fluctuation_rise,
        r.z_only_rise,
        a.out.display()
    );
    Ok(())
}
