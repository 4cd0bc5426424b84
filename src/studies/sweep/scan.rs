//! The resonance scan's figure (the scan itself is a measurement: `measure::scan`).

use crate::measure::scan::{MeanSe, ScanPoint, ScanResult};
use anyhow::Result;

/// The resonance curve as a PNG: time to the next slip, Δμ_eff, Δ⟨θ⟩, Δσ, the bottom plate's
/// normal-stress gain and its floor against ω/π for
/// each form (mean and mean ± standard error over the states), Eq. (1)'s ω_AF and the measured
/// ω_ring (when known) marked.
pub(crate) fn plot(r: &ScanResult, path: &std::path::Path) -> Result<()> {
    use crate::studies::figures::{line_panels, LinePanel, Series};
    let pi = std::f64::consts::PI;
    type Get = fn(&ScanPoint) -> MeanSe;
    let quantities: [(&str, &str, Get); 6] = [
        ("time to the next slip (censored)", "t", |p| p.time_to_slip),
        ("Δμ_eff (against unperturbed)", "Δμ", |p| p.d_mu),
        ("Δ⟨θ⟩ (backbone)", "deg", |p| p.d_theta),
        ("Δσ (backbone)", "deg²", |p| p.d_sigma),
        ("normal-stress gain at ω", "gain", |p| p.normal_gain),
        ("its floor (unperturbed copies)", "gain", |p| p.normal_floor),
    ];
    type Labelled = (String, Vec<(f64, f64)>);
    let mut data: Vec<Vec<Labelled>> = Vec::new();
    for (_, _, get) in quantities {
        let mut series = Vec::new();
        for form in &r.options.forms {
            let pts: Vec<&ScanPoint> = r.points.iter().filter(|p| p.form == *form).collect();
            let line = |s: f64| -> Vec<(f64, f64)> {
                pts.iter()
                    .map(|p| {
                        let m = get(p);
                        let se = if m.se.is_finite() { m.se } else { 0.0 };
                        (p.omega / pi, m.mean + s * se)
                    })
                    .collect()
            };
            series.push((format!("{form}"), line(0.0)));
            series.push((format!("{form} − se"), line(-1.0)));
            series.push((format!("{form} + se"), line(1.0)));
        }
        data.push(series);
    }
    let (marked, markers) = match r.omega_ring {
        Some(ring) => (
            format!(
                "dashed: ω_AF (Eq. 1) {:.2}π, ω_ring {:.2}π",
                r.omega_af / pi,
                ring / pi
            ),
            vec![r.omega_af / pi, ring / pi],
        ),
        None => (
            format!("dashed: ω_AF (Eq. 1) {:.2}π", r.omega_af / pi),
            vec![r.omega_af / pi],
        ),
    };
    let panels: Vec<LinePanel> = quantities
        .iter()
        .zip(&data)
        .map(|((title, unit, _), series)| LinePanel {
            title: format!("{title}; {marked}"),
            x_label: "ω / π".into(),
            y_label: (*unit).into(),
            series: series
                .iter()
                .map(|(label, points)| Series {
                    label: label.clone(),
                    points,
                })
                .collect(),
            markers: markers.clone(),
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        })
        .collect();
    line_panels(path, &panels, 2, (1200, 1200))
}
