//! The CSV writers of the measurements (the plate's `plate.csv` rows are
//! [`super::plate::PlateSample::csv_row`]).

use super::slips::Slip;
use super::spectrum::Spectrum;
use anyhow::{Context, Result};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::Path;

/// Header of `slips.csv`, exactly.
pub(crate) const SLIPS_CSV_HEADER: &str =
    "t_start,t_end,duration,dx,d_force,d_mu,v_max,mu_start,class";

/// Write `slips.csv`.
pub(crate) fn write_slips(path: &Path, slips: &[Slip]) -> Result<()> {
    let mut out = String::from(SLIPS_CSV_HEADER);
    out.push('\n');
    for s in slips {
        out.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6e},{:.6},{}\n",
            s.t_start,
            s.t_end,
            s.duration,
            s.dx,
            s.d_force,
            s.d_mu,
            s.v_max,
            s.mu_start,
            s.class.name()
        ));
    }
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))
}

/// Write `spectrum.csv` (t, omega, c_hat, omega_over_pi) and the per-time summary.
pub(crate) fn write_spectra_csv(path: &Path, summary: &Path, spectra: &[Spectrum]) -> Result<()> {
    let mut s = String::from("t,omega,c_hat,omega_over_pi\n");
    let mut m = String::from(
        "t,bin_sum,omega_star,omega_star_over_pi,peak,omega_af,omega_af_over_pi,kinetic_energy\n",
    );
    for sp in spectra {
        for (w, c) in sp.omega.iter().zip(&sp.c_hat) {
            let _ = writeln!(s, "{:.3},{:.6},{:.6e},{:.4}", sp.t, w, c, w / PI);
        }
        let _ = writeln!(
            m,
            "{:.3},{:.6},{:.6},{:.4},{:.6e},{:.6},{:.4},{:.6e}",
            sp.t,
            sp.bin_sum,
            sp.omega_star,
            sp.omega_star / PI,
            sp.peak,
            sp.omega_af,
            sp.omega_af / PI,
            sp.kinetic_energy
        );
    }
    std::fs::write(path, s)?;
    std::fs::write(summary, m)?;
    Ok(())
}
