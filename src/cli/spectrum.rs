//! `fault-lab spectrum`: replica spectra Ĉ(t, ω) along a run.

use super::{positive_time, PerturbArgs, StartArgs};
use crate::measure::cores::Cores;
use crate::measure::spectral_figures::band_sum;
use crate::studies::run::progress_bar;
use anyhow::{bail, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SpectrumArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Replica start times, comma separated [time units].
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["every", "until"])]
    pub times: Option<Vec<f64>>,
    /// Interval between replicas [time units] (with --until).
    #[arg(long, requires = "until")]
    pub every: Option<f64>,
    /// Last replica time [time units] (with --every).
    #[arg(long, requires = "every")]
    pub until: Option<f64>,
    /// Replica window T_w [time units].
    #[arg(long, default_value_t = 40.0)]
    pub window: f64,
    /// Taper: hann or none.
    #[arg(long, default_value = "hann")]
    pub taper: String,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perturb: PerturbArgs,
    /// Worlds stepping at once, the main run and replicas, each on one thread (default: all
    /// cores; the spectra do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Most replicas one command runs (each keeps its spectrum: about 3 kB).
const MAX_REPLICAS: usize = 100_000;
/// Longest main run a spectrum command steps [time units] (a week of one core here).
const MAX_RUN: f64 = 1e7;

pub(super) fn cmd_spectrum(a: SpectrumArgs) -> Result<()> {
    use crate::measure::spectrum::{SpectrumOptions, Taper};
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world, &a.start)?;
    let taper = match a.taper.as_str() {
        "hann" => Taper::Hann,
        "none" => Taper::None,
        t => bail!("--taper must be hann or none (got {t:?})"),
    };
    let opts = SpectrumOptions {
        window: a.window,
        taper,
        ..Default::default()
    };
    opts.validate()
        .map_err(|e| anyhow::anyhow!("spectrum: {e}"))?;
    let t0 = world.time();
    let times: Vec<f64> = match (&a.times, a.every, a.until) {
        (Some(t), _, _) => {
            if let Some(bad) = t.iter().find(|t| !t.is_finite()) {
                bail!("--times: {bad} is not a time");
            }
            if t.len() > MAX_REPLICAS {
                bail!("--times: {} replicas, more than {MAX_REPLICAS}", t.len());
            }
            t.clone()
        }
        (None, Some(e), Some(u)) => {
            positive_time("--every", e)?;
            if !u.is_finite() {
                bail!("--until must be a finite time (got {u})");
            }
            let n = ((u - t0) / e).floor() + 1.0;
            if n > MAX_REPLICAS as f64 {
                bail!("--every {e} --until {u} asks for {n:.0} replicas, more than {MAX_REPLICAS}");
            }
            (0..)
                .map(|k| t0 + k as f64 * e)
                .take_while(|&t| t <= u + 1e-9)
                .collect()
        }
        _ => bail!("give --times t1,t2,… or --every DT --until T"),
    };
    if let Some(last) = times.last() {
        if last - t0 > MAX_RUN {
            bail!(
                "the last replica at t = {last} is {:.0} time units after the start, more than {MAX_RUN:.0}",
                last - t0
            );
        }
    }
    if times.is_empty() || times.windows(2).any(|w| w[1] < w[0]) || times[0] < t0 - 1e-9 {
        bail!("times must be ascending and not before the state's time t = {t0}");
    }
    std::fs::create_dir_all(&a.out)?;
    let bar = progress_bar(true, times.len() as u64, "replicas");
    let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let spectra = crate::measure::replicas::spectra_along(
        &mut world,
        &times,
        &opts,
        &cores,
        100,
        |_| {},
        |d, _| bar.set_position(d as u64),
    )?;
    bar.finish_and_clear();
    crate::measure::csv::write_spectra_csv(
        &a.out.join("spectrum.csv"),
        &a.out.join("spectra_summary.csv"),
        &spectra,
    )?;
    // the weight near Eq. (1)'s ω_AF and near the measured ω_ring (±0.1π each), side by side
    let ring = a.start.measured_ring();
    let pi = std::f64::consts::PI;
    println!("t,bin_sum,omega_star/pi,omega_af/pi,peak,near_af,near_ring");
    for s in &spectra {
        let near_ring = ring.map_or(String::new(), |r| {
            format!("{:.4}", band_sum(&s.omega, &s.c_hat, r.omega))
        });
        println!(
            "{:.2},{:.4},{:.3},{:.3},{:.4},{:.4},{near_ring}",
            s.t,
            s.bin_sum,
            s.omega_star / pi,
            s.omega_af / pi,
            s.peak,
            band_sum(&s.omega, &s.c_hat, s.omega_af),
        );
    }
    match ring {
        Some(r) => eprintln!(
            "ω_AF is Eq. (1)'s (each replica's mean Lz); ω_ring = {:.3}π ± {:.3}π is the fault's \
             measured resonance ({}); near_*: Σ Ĉ within 0.1π of each",
            r.omega / pi,
            r.omega_se / pi,
            r.measured_with
        ),
        None => eprintln!(
            "ω_AF is Eq. (1)'s (each replica's mean Lz); this start's ω_ring is not measured \
             (`fault-lab ringdown` on it), so near_ring is empty"
        ),
    }
    Ok(())
}
