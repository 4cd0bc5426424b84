//! `fault-lab ringdown`: knock stuck copies of the fault and listen (the fault's own
//! frequency ω_ring, beside Eq. (1)'s ω_AF).

use super::StartArgs;
use crate::measure::acoustics::ringdown::{
    ring_states, traces_csv, Knock, Ringdown, RingdownOptions,
};
use crate::measure::cores::Cores;
use crate::measure::scan::stick_states;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use std::f64::consts::PI;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct RingdownArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Run this long before collecting the states [time units].
    #[arg(long, default_value_t = 0.0)]
    pub after: f64,
    /// Stick states K (from one run, at least --every apart).
    #[arg(long, default_value_t = 5)]
    pub states: usize,
    /// Least time between two states [time units].
    #[arg(long, default_value_t = 10.0)]
    pub every: f64,
    /// The knock: plate-vz:A or plate-vx:A (a velocity impulse on the top plate [d/time],
    /// |A| ≤ 1), pressure-step:A or pressure-pulse:A (p₀ × (1 + A), the pulse 0.05 long,
    /// |A| ≤ 0.5).
    #[arg(long, default_value = "plate-vz:0.01")]
    pub kick: String,
    /// How long each knocked copy is followed [time units] (≤ 400).
    #[arg(long, default_value_t = 40.0)]
    pub horizon: f64,
    /// Sampling interval of the traces [time units] (a multiple of dt).
    #[arg(long, default_value_t = 0.005)]
    pub sample_every: f64,
    /// The fits start this long after the knock [time units].
    #[arg(long, default_value_t = 0.5)]
    pub fit_from: f64,
    /// Also knock with the kick scaled by these factors (e.g. 0.5,2) and compare ω and Γ:
    /// the linear regime's check (written to linearity.json).
    #[arg(long, value_delimiter = ',')]
    pub linearity: Vec<f64>,
    /// Copies at a time (default: the number of cores; the results do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output directory (ringdown.json, ringdown.csv, ringdown.png).
    #[arg(long)]
    pub out: PathBuf,
}

/// One kick size of the linearity check.
#[derive(Debug, Serialize)]
struct LinearityRow {
    factor: f64,
    kick: Knock,
    omega: f64,
    omega_se: f64,
    gamma: f64,
    gamma_se: f64,
    rings_found: usize,
    /// mean over states of the contacts that opened or closed
    contacts_changed: f64,
    /// mean over states of the share at the Coulomb cap at the end of the ring
    sliding_after: f64,
    /// mean over states of the largest relative change of the bottom normal force
    max_relative_force: f64,
    /// |Δω| ≤ 2 se and |ΔΓ| ≤ 2 se against the base kick (the errors added in quadrature)
    same_as_base: bool,
}

fn row(factor: f64, r: &Ringdown, base: Option<&Ringdown>) -> LinearityRow {
    let n = r.states.len().max(1) as f64;
    let mean = |f: &dyn Fn(&crate::measure::acoustics::ringdown::StateRing) -> f64| {
        r.states.iter().map(f).sum::<f64>() / n
    };
    let same = base.is_none_or(|b| {
        let se_w = (r.omega_se.powi(2) + b.omega_se.powi(2)).sqrt();
        let se_g = (r.gamma_se.powi(2) + b.gamma_se.powi(2)).sqrt();
        (r.omega - b.omega).abs() <= 2.0 * se_w && (r.gamma - b.gamma).abs() <= 2.0 * se_g
    });
    LinearityRow {
        factor,
        kick: r.kick,
        omega: r.omega,
        omega_se: r.omega_se,
        gamma: r.gamma,
        gamma_se: r.gamma_se,
        rings_found: r.rings_found,
        contacts_changed: mean(&|s| s.linearity.contacts_changed as f64),
        sliding_after: mean(&|s| s.linearity.sliding_after),
        max_relative_force: mean(&|s| s.linearity.max_relative_force),
        same_as_base: same,
    }
}

pub(super) fn cmd_ringdown(a: RingdownArgs) -> Result<()> {
    let knock: Knock = a
        .kick
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--kick: {e}"))?;
    if !(a.after.is_finite() && (0.0..=1e5).contains(&a.after)) {
        bail!(
            "--after must be in [0, 100000] time units (got {})",
            a.after
        );
    }
    for f in &a.linearity {
        if !(f.is_finite() && *f > 0.0) {
            bail!("--linearity: the factors must be finite and > 0 (got {f})");
        }
        knock
            .scaled(*f)
            .validate()
            .map_err(|e| anyhow::anyhow!("--linearity {f}: {e}"))?;
    }
    if a.linearity.len() > 6 {
        bail!("--linearity: at most 6 factors (got {})", a.linearity.len());
    }
    let opts = RingdownOptions {
        knock,
        states: a.states,
        every: a.every,
        horizon: a.horizon,
        sample_every: a.sample_every,
        fit_from: a.fit_from,
        ..Default::default()
    };
    let mut world = a.start.world()?;
    opts.validate(world.dt())
        .map_err(|e| anyhow::anyhow!("ringdown: {e}"))?;
    let budget = (1 + a.linearity.len()) as f64 * a.states as f64 * a.horizon;
    if budget > crate::measure::acoustics::ringdown::MAX_STEPPING {
        bail!(
            "ringdown: {budget:.0} time units of knocked copies (with --linearity) is beyond the budget of {:.0}",
            crate::measure::acoustics::ringdown::MAX_STEPPING
        );
    }
    let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let v = world.config().drive.velocity;
    if world.top().vel.x.abs() > 2.0 * v.abs().max(1e-12) {
        eprintln!(
            "the start state is sliding (v_x = {:.3e} > 2V): states are taken in the stick phases after it",
            world.top().vel.x
        );
    }
    let clock = Instant::now();
    if a.after > 0.0 {
        let n = (a.after / world.dt()).round() as u64;
        crate::engine::Stepper::new(1).step_n(&mut world, n);
    }
    let never = std::sync::atomic::AtomicBool::new(false);
    let states = stick_states(&mut world, opts.states, opts.every, &never)?;
    let r = ring_states(&states, &opts, &cores, &never)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    std::fs::write(
        a.out.join("ringdown.json"),
        serde_json::to_string_pretty(&r)?,
    )?;
    std::fs::write(a.out.join("ringdown.csv"), traces_csv(&r))?;
    crate::studies::acoustics::plot_ringdown(&r, &a.out.join("ringdown.png"))?;
    if !a.linearity.is_empty() {
        let mut rows = vec![row(1.0, &r, None)];
        for &f in &a.linearity {
            let o = RingdownOptions {
                knock: knock.scaled(f),
                ..opts.clone()
            };
            let rf = ring_states(&states, &o, &cores, &never)?;
            rows.push(row(f, &rf, Some(&r)));
        }
        std::fs::write(
            a.out.join("linearity.json"),
            serde_json::to_string_pretty(&rows)?,
        )?;
        for x in &rows {
            eprintln!(
                "kick × {:<5} ω = {:.4}π ± {:.4}π, Γ = {:.4} ± {:.4}, contacts changed {:.1}, at the cap after {:.3}, max |ΔN|/N {:.2e}: {}",
                x.factor,
                x.omega / PI,
                x.omega_se / PI,
                x.gamma,
                x.gamma_se,
                x.contacts_changed,
                x.sliding_after,
                x.max_relative_force,
                if x.same_as_base { "same ω and Γ within 2 se" } else { "ω or Γ differ beyond 2 se" }
            );
        }
    }
    println!(
        "ω_ring = {:.4}π ± {:.4}π ({:.4} ± {:.4} rad/time), Γ = {:.4} ± {:.4}, Q = {:.1}, rings in {} of {} states; Eq. (1)'s ω_AF = {:.4}π ({:.2} × ω_ring)",
        r.omega / PI,
        r.omega_se / PI,
        r.omega,
        r.omega_se,
        r.gamma,
        r.gamma_se,
        r.q,
        r.rings_found,
        r.states.len(),
        r.omega_af_eq1 / PI,
        r.omega_af_eq1 / r.omega
    );
    eprintln!(
        "{} states rung in {:.1} s → {}",
        r.states.len(),
        clock.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
