//! The acoustics' figures (the measurements themselves are `measure::acoustics`): the
//! ring-down's traces and spectrum with ω_ring and Eq. (1)'s ω_AF marked, and the normal
//! modes' density of states.

use crate::measure::acoustics::ringdown::Ringdown;
use crate::studies::figures::{line_panels, LinePanel, Series};
use anyhow::Result;
use std::f64::consts::PI;
use std::path::Path;

/// `ringdown.png`: the seismometer's trace after the knock for each state (its value at the
/// knock subtracted), the top plate's z, and the ring's power spectrum against ω/π with
/// ω_ring (and its harmonics 2 and 3) and Eq. (1)'s ω_AF marked.
pub(crate) fn plot_ringdown(r: &Ringdown, path: &Path) -> Result<()> {
    let mut force: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let mut z: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for (k, s) in r.states.iter().enumerate().take(6) {
        let Some(tr) = &s.traces else { continue };
        let f0 = tr.bottom_normal.first().copied().unwrap_or(0.0);
        let z0 = tr.top_z.first().copied().unwrap_or(0.0);
        let stride = (tr.bottom_normal.len() / 2000).max(1);
        let t = |i: usize| i as f64 * tr.dt;
        force.push((
            format!("state {k} (t = {:.0})", s.t),
            (0..tr.bottom_normal.len())
                .step_by(stride)
                .map(|i| (t(i), tr.bottom_normal[i] - f0))
                .collect(),
        ));
        z.push((
            format!("state {k}"),
            (0..tr.top_z.len())
                .step_by(stride)
                .map(|i| (t(i), tr.top_z[i] - z0))
                .collect(),
        ));
    }
    let spec: Vec<(f64, f64)> = r
        .spectrum_omega
        .iter()
        .zip(&r.spectrum_power)
        .map(|(w, p)| (w / PI, *p))
        .collect();
    let mut markers = vec![r.omega_af_eq1 / PI];
    if r.omega.is_finite() {
        markers.push(r.omega / PI);
        markers.push(2.0 * r.omega / PI);
        markers.push(3.0 * r.omega / PI);
    }
    let panels = vec![
        LinePanel {
            title: format!(
                "bottom plate's normal force after the knock ({})",
                r.kick.label()
            ),
            x_label: "time after the knock".into(),
            y_label: "ΔN [k_m d]".into(),
            series: series(&force),
            markers: vec![r.options.fit_from],
            points: false,
            robust_y: false,
        },
        LinePanel {
            title: "top plate's height after the knock".into(),
            x_label: "time after the knock".into(),
            y_label: "Δz [d]".into(),
            series: series(&z),
            markers: vec![],
            points: false,
            robust_y: false,
        },
        LinePanel {
            title: format!(
                "ring spectrum (Hann): ω_AF (Eq. 1) = {:.2}π, ω_ring = {:.3}π ± {:.3}π, 2ω_ring, 3ω_ring dashed",
                r.omega_af_eq1 / PI,
                r.omega / PI,
                r.omega_se / PI
            ),
            x_label: "ω / π".into(),
            y_label: "power (largest = 1)".into(),
            series: vec![Series {
                label: "mean over states".into(),
                points: &spec,
            }],
            markers,
            points: false,
            robust_y: false,
        },
    ];
    line_panels(path, &panels, 1, (1100, 1200))
}

/// Labelled point lists as a panel's series.
fn series(v: &[(String, Vec<(f64, f64)>)]) -> Vec<Series<'_>> {
    v.iter()
        .map(|(label, points)| Series {
            label: label.clone(),
            points,
        })
        .collect()
}

/// `vdos.png`: the density of states (modes per unit ω) against ω/π, the ring's ω and Eq. (1)'s
/// ω_AF marked, and each mode's plate participation against ω/π.
pub(crate) fn plot_vdos(
    omega: &[f64],
    plate_participation: &[f64],
    omega_ring: Option<f64>,
    omega_af: f64,
    path: &Path,
) -> Result<()> {
    let top = omega.iter().cloned().fold(0.0, f64::max).max(1e-9);
    let bins = 120;
    let width = top / bins as f64;
    let mut h = vec![0.0; bins];
    for &w in omega {
        let b = ((w / width) as usize).min(bins - 1);
        h[b] += 1.0 / width;
    }
    let vdos: Vec<(f64, f64)> = h
        .iter()
        .enumerate()
        .map(|(b, v)| (((b as f64 + 0.5) * width) / PI, *v))
        .collect();
    let part: Vec<(f64, f64)> = omega
        .iter()
        .zip(plate_participation)
        .map(|(w, p)| (w / PI, *p))
        .collect();
    let mut markers = vec![omega_af / PI];
    if let Some(w) = omega_ring {
        markers.push(w / PI);
    }
    let panels = vec![
        LinePanel {
            title: format!(
                "density of states of the linearised contact network; ω_AF (Eq. 1) = {:.2}π{}",
                omega_af / PI,
                omega_ring.map_or(String::new(), |w| format!(", ω_ring = {:.3}π", w / PI))
            ),
            x_label: "ω / π".into(),
            y_label: "modes per unit ω".into(),
            series: vec![Series {
                label: "D(ω)".into(),
                points: &vdos,
            }],
            markers: markers.clone(),
            points: false,
            robust_y: false,
        },
        LinePanel {
            title: "share of each mode's kinetic energy in the top plate".into(),
            x_label: "ω / π".into(),
            y_label: "plate participation".into(),
            series: vec![Series {
                label: "modes".into(),
                points: &part,
            }],
            markers,
            points: true,
            robust_y: false,
        },
    ];
    line_panels(path, &panels, 1, (1100, 900))
}
