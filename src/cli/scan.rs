//! `fault-lab scan`: the resonance scan on copies of stick states (time to the next slip and
//! the change of μ_eff, ⟨θ⟩ and σ against an unperturbed copy, over a grid of ω).

use super::StartArgs;
use crate::engine::state::config::PerturbationForm;
use crate::studies::run::progress_bar;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct ScanArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Stick states K (taken from the run at least --every apart).
    #[arg(long, default_value_t = 5)]
    pub states: usize,
    /// Least time between two states [time units].
    #[arg(long, default_value_t = 20.0)]
    pub every: f64,
    /// Lowest ω in units of π.
    #[arg(long, default_value_t = 0.25)]
    pub omega_from: f64,
    /// Highest ω in units of π.
    #[arg(long, default_value_t = 3.0)]
    pub omega_to: f64,
    /// Number of ω values (evenly spaced).
    #[arg(long, default_value_t = 12)]
    pub omegas: usize,
    /// Forms: compressive, sin or both.
    #[arg(long, default_value = "both")]
    pub forms: String,
    /// Relative amplitude A (0–0.2).
    #[arg(long, default_value_t = 0.05)]
    pub amplitude: f64,
    /// Horizon T: copies without a slip by then are censored [time units].
    #[arg(long, default_value_t = 50.0)]
    pub horizon: f64,
    /// Window of the μ_eff and angle averages [time units].
    #[arg(long, default_value_t = 10.0)]
    pub window: f64,
    /// Copies at a time (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory (scan.csv, scan.json, resonance.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Draw resonance.png again from the scan.json in --out (a finished scan), run nothing.
    #[arg(long)]
    pub replot: bool,
}

pub(super) fn cmd_scan(a: ScanArgs) -> Result<()> {
    use crate::measure::scan::{scan, scan_csv, ScanOptions, ScanResult};
    if a.replot {
        let path = a.out.join("scan.json");
        let text = crate::engine::io::read_text_capped(&path)
            .with_context(|| format!("--replot: cannot read {}", path.display()))?;
        let r: ScanResult = serde_json::from_str(&text)
            .with_context(|| format!("--replot: {} is not a scan's result", path.display()))?;
        crate::studies::sweep::scan::plot(&r, &a.out.join("resonance.png"))?;
        println!("{}", a.out.join("resonance.png").display());
        return Ok(());
    }
    let forms = match a.forms.as_str() {
        "both" => vec![PerturbationForm::Compressive, PerturbationForm::Sin],
        f => vec![f.parse::<PerturbationForm>()?],
    };
    let pi = std::f64::consts::PI;
    let omegas = crate::measure::scan::omega_grid(a.omega_from, a.omega_to, a.omegas)
        .map_err(|e| anyhow::anyhow!("--omegas/--omega-from/--omega-to: {e}"))?;
    let opts = ScanOptions {
        states: a.states,
        every: a.every,
        omegas,
        forms,
        amplitude: a.amplitude,
        horizon: a.horizon,
        window: a.window,
        jobs: a
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        search_within: crate::measure::scan::DEFAULT_SEARCH,
    };
    opts.validate()?;
    let mut world = a.start.world()?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let n_copies = opts.states * (1 + opts.omegas.len() * opts.forms.len());
    let bar = progress_bar(true, n_copies as u64, "scan");
    let clock = Instant::now();
    let never = std::sync::atomic::AtomicBool::new(false);
    let mut r = scan(&mut world, &opts, |d, _| bar.set_position(d as u64), &never)?;
    r.omega_ring = a.start.measured_ring().map(|g| g.omega);
    bar.finish_and_clear();
    std::fs::write(a.out.join("scan.csv"), scan_csv(&r))?;
    std::fs::write(a.out.join("scan.json"), serde_json::to_string_pretty(&r)?)?;
    crate::studies::sweep::scan::plot(&r, &a.out.join("resonance.png"))?;
    let ring = r
        .omega_ring
        .map_or("not measured for this start".into(), |w| {
            format!("{:.3}π", w / pi)
        });
    eprintln!(
        "scanned {} copies from {} stick states in {:.0} s; ω_AF (Eq. 1) = {:.3}π, ω_ring \
         (measured) = {ring} → {}",
        n_copies,
        r.state_times.len(),
        clock.elapsed().as_secs_f64(),
        r.omega_af / pi,
        a.out.display()
    );
    Ok(())
}
