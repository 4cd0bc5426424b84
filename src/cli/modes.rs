//! `fault-lab modes`: the normal modes of a stuck state (the contact network linearised), the
//! modes a knock excites, and their density of states.

use super::StartArgs;
use crate::measure::acoustics::modes::{mode_shape, modes_near_of, modes_of, MODES_MEMORY_BUDGET};
use crate::measure::acoustics::ringdown::Knock;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::f64::consts::PI;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ModesArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Run this long first [time units] (the state must then be stuck).
    #[arg(long, default_value_t = 0.0)]
    pub after: f64,
    /// The knock whose response is projected on the modes (as `ringdown --kick`); `none`
    /// for the modes alone.
    #[arg(long, default_value = "plate-vz:0.01")]
    pub kick: String,
    /// Threads of the eigensolver (default 2, or 1 on one core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Memory the dense eigensolver (or, with --near, the sparse factor) may use [GB]
    /// (default 6; the shipped state's dense solve needs about 1.4).
    #[arg(long, default_value_t = MODES_MEMORY_BUDGET as f64 / 1e9)]
    pub memory_gb: f64,
    /// Only the modes nearest this ω [rad/time], by the sparse shift-and-invert solver
    /// (no n × n matrix: for states whose dense solve does not fit in memory); writes
    /// modes_near.json (each mode's ω, participation ratio, z and plate shares, and the
    /// solve's time) instead of the full report.
    #[arg(long)]
    pub near: Option<f64>,
    /// With --near: how many modes (1 to 200).
    #[arg(long, default_value_t = 20, requires = "near")]
    pub count: usize,
    /// Output directory (modes.json, vdos.png, mode.json, seismometer.csv and .png; or
    /// modes_near.json with --near).
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn cmd_modes(a: ModesArgs) -> Result<()> {
    let knock: Option<Knock> = match a.kick.as_str() {
        "none" => None,
        k => Some(
            k.parse()
                .map_err(|e: String| anyhow::anyhow!("--kick: {e}"))?,
        ),
    };
    if !(a.after.is_finite() && (0.0..=1e5).contains(&a.after)) {
        bail!(
            "--after must be in [0, 100000] time units (got {})",
            a.after
        );
    }
    if !(a.memory_gb.is_finite() && a.memory_gb > 0.0 && a.memory_gb <= 64.0) {
        bail!("--memory-gb must be in (0, 64] (got {})", a.memory_gb);
    }
    let threads = match a.threads {
        None => std::thread::available_parallelism().map_or(1, |n| n.get().min(2)),
        Some(n @ 1..=64) => n,
        Some(n) => bail!("--threads must be in 1 … 64 (got {n})"),
    };
    let mut world = a.start.world()?;
    if a.after > 0.0 {
        let n = (a.after / world.dt()).round() as u64;
        crate::engine::Stepper::new(1).step_n(&mut world, n);
    }
    // the modes are those of a stuck contact network: the first stick state from here (the
    // state itself when it is stuck, the end of the slip it is in otherwise), as the
    // ring-down takes its states
    let v = world.config().drive.velocity;
    let vx = world.top().vel.x;
    let t0 = world.time();
    let never = std::sync::atomic::AtomicBool::new(false);
    let mut states = crate::measure::scan::stick_states(&mut world, 1, 0.0, &never)?;
    let Some(world) = states.pop() else {
        bail!("no stick state found after t = {t0}");
    };
    if vx.abs() > 2.0 * v.abs() {
        eprintln!(
            "the state at t = {t0:.2} is sliding (the top plate's v_x = {vx:.3e} > 2V): the modes are those of the first stick state after it, at t = {:.2}",
            world.time()
        );
    }
    if let Some(near) = a.near {
        let found = modes_near_of(&world, near, a.count, (a.memory_gb * 1e9) as usize)?;
        // the output only once there is something to write: a refusal leaves nothing
        std::fs::create_dir_all(&a.out)
            .with_context(|| format!("cannot create {}", a.out.display()))?;
        std::fs::write(
            a.out.join("modes_near.json"),
            serde_json::to_string_pretty(&found)?,
        )?;
        eprintln!(
            "{} grains, {} dofs: {} modes nearest ω = {near} in {:.1} s (the network in {:.1} s; the dense solve would need {:.1} GB)",
            found.n_grains,
            found.dofs_solved,
            found.modes.len(),
            found.solve_s,
            found.network_s,
            found.dense_bytes as f64 / 1e9
        );
        for m in &found.modes {
            println!(
                "ω = {:.4}π ({:.4} rad/time), participation {:.3}, z share {:.3}, plate share {:.3}",
                m.omega / PI,
                m.omega,
                m.participation_ratio,
                m.z_polarisation,
                m.plate_participation
            );
        }
        return Ok(());
    }
    let budget = (a.memory_gb * 1e9) as usize;
    let (report, modes) = modes_of(&world, knock, threads, budget)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    std::fs::write(
        a.out.join("modes.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    if let Some(s) = &report.seismometer {
        let mut csv = String::from("t,synthesised,response,knocked\n");
        for (t, f, r, k) in &s.traces {
            csv.push_str(&format!("{t},{f},{r},{k}\n"));
        }
        std::fs::write(a.out.join("seismometer.csv"), csv)?;
        crate::studies::acoustics::plot_seismometer(
            s,
            report.omega_af_eq1,
            &a.out.join("seismometer.png"),
        )?;
    }
    let omega: Vec<f64> = report.modes.iter().map(|m| m.omega).collect();
    let plate: Vec<f64> = report.modes.iter().map(|m| m.plate_participation).collect();
    crate::studies::acoustics::plot_vdos(
        &omega,
        &plate,
        report.excited.as_ref().map(|m| m.omega),
        report.omega_af_eq1,
        &a.out.join("vdos.png"),
    )?;
    let shown = report
        .excited
        .as_ref()
        .or(report.plate_mode.as_ref())
        .map(|m| m.index);
    if let Some(k) = shown {
        let shape = mode_shape(&modes, k, world.n_grains())?;
        std::fs::write(a.out.join("mode.json"), serde_json::to_string(&shape)?)?;
    }
    eprintln!(
        "{} contacts ({} sliding, {} with a plate), {} dofs ({} solved), {} modes in {:.1} s ({}); {} unstable",
        report.census.contacts,
        report.census.sliding,
        report.census.plate_contacts,
        report.dofs,
        report.dofs_solved,
        report.modes.len(),
        report.solve_s,
        report.solver,
        report.unstable_modes
    );
    if let Some(m) = &report.plate_mode {
        println!(
            "plate mode: ω = {:.4}π ({:.4} rad/time), plate share {:.3}, Γ = {:.4}, ζ = {:.4}",
            m.omega / PI,
            m.omega,
            m.plate_participation,
            m.gamma,
            m.zeta
        );
    }
    if let Some(m) = &report.excited {
        println!(
            "excited mode: ω = {:.4}π ({:.4} rad/time), {:.1} % of the knock's response, plate share {:.3}, Γ = {:.4}, ζ = {:.4}; Eq. (1)'s ω_AF = {:.4}π",
            m.omega / PI,
            m.omega,
            100.0 * m.excitation,
            m.plate_participation,
            m.gamma,
            m.zeta,
            report.omega_af_eq1 / PI
        );
    }
    if let Some(s) = &report.seismometer {
        let pi = |x: Option<f64>| x.map_or("none".to_string(), |x| format!("{:.4}π", x / PI));
        let pct = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{:+.1} %", 100.0 * x));
        let g = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{x:.4}"));
        println!(
            "the seismometer: the modes play ω = {} (Γ = {}); the engine's response to the knock (knocked less calm) ω = {} (Γ = {}): {} apart; the knocked copy rings at ω = {} ({} from the modes'); the most excited mode is {} from the ring; {:.1e} of the wall's coupling in unstable modes (left out)",
            pi(s.omega),
            g(s.gamma),
            pi(s.response_omega),
            g(s.response_gamma),
            pct(s.omega_rel_diff),
            pi(s.ring_omega),
            pct(s.ring_rel_diff),
            pct(s.excited_rel_diff),
            s.unstable_coupling
        );
    }
    Ok(())
}
