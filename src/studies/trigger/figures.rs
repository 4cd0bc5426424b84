//! A trigger study's figures: the clock advance against ω/ω_ring (one panel per shape and
//! form, one curve per amplitude with its standard error over states as error bars, the null
//! spread as a shaded band), against the phase of the cycle (at ω_ring and off resonance), the threshold amplitude A_c(ω), and the sustained
//! weakening's figures against ω.

use super::collect::{OmegaKey, TriggerResult};
use super::Plan;
use crate::studies::figures::{line_panels, Band, LinePanel, Series};
use anyhow::Result;
use std::path::{Path, PathBuf};

type Labelled = (String, Vec<(f64, f64)>);

/// A curve with its error bars (± one standard error over states at each point).
type WithErrors = (String, Vec<(f64, f64)>, Vec<f64>);

/// A panel's title, curves and null band (x, low, high).
type AdvancePanel = (String, Vec<WithErrors>, Vec<(f64, f64, f64)>);

/// A panel of measured points joined by lines, `series` given as (label, points).
fn joined_panel<'a>(
    title: String,
    (x, y): (&str, &str),
    series: impl Iterator<Item = (&'a String, &'a [(f64, f64)])>,
    markers: Vec<f64>,
) -> LinePanel<'a> {
    LinePanel {
        title,
        x_label: x.into(),
        y_label: y.into(),
        series: series
            .map(|(label, points)| Series {
                label: label.clone(),
                points,
            })
            .collect(),
        markers,
        points: true,
        robust_y: false,
        joined: true,
        errors: Vec::new(),
        band: None,
    }
}

fn panel<'a>(
    title: String,
    x: &str,
    y: &str,
    series: &'a [Labelled],
    markers: Vec<f64>,
) -> LinePanel<'a> {
    joined_panel(
        title,
        (x, y),
        series.iter().map(|(l, p)| (l, p.as_slice())),
        markers,
    )
}

/// A panel of curves with error bars in front of the null spread's band (± one standard
/// deviation of the control's and null twins' failure times about no advance).
fn advance_panel<'a>(
    title: String,
    x: &str,
    series: &'a [WithErrors],
    band: &'a [(f64, f64, f64)],
    markers: Vec<f64>,
) -> LinePanel<'a> {
    let mut p = joined_panel(
        title,
        (x, "clock advance [time units]"),
        series.iter().map(|(l, p, _)| (l, p.as_slice())),
        markers,
    );
    p.errors = series.iter().map(|(_, _, e)| e.as_slice()).collect();
    p.band = Some(Band {
        label: "null spread (± 1 sd)".into(),
        points: band,
    });
    p
}

/// The null band from (x, sd) pairs: sorted, one per x.
fn null_band(mut sd: Vec<(f64, f64)>) -> Vec<(f64, f64, f64)> {
    sd.sort_by(|x, y| x.0.total_cmp(&y.0));
    sd.dedup_by(|x, y| (x.0 - y.0).abs() < 1e-9);
    sd.into_iter().map(|(x, d)| (x, -d, d)).collect()
}

/// Draw the figures into `root`; the files written.
pub(crate) fn draw(r: &TriggerResult, plan: &Plan, root: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let af = plan.branches.first().map_or(f64::NAN, |b| b.omega_af) / r.omega_ring;
    let late: Vec<_> = r.points.iter().filter(|p| p.phase.is_none()).collect();
    let mut groups = Vec::new();
    for p in &late {
        if !groups.contains(&(p.shape, p.form)) {
            groups.push((p.shape, p.form));
        }
    }
    let mut amps: Vec<f64> = late.iter().map(|p| p.amplitude).collect();
    amps.sort_by(f64::total_cmp);
    amps.dedup();
    if late.is_empty() {
        return Ok(files);
    }
    // advance against ω
    let mut data: Vec<AdvancePanel> = Vec::new();
    for &(shape, form) in &groups {
        let mut series = Vec::new();
        for &a in &amps {
            let mut pts: Vec<(f64, f64, f64)> = late
                .iter()
                .filter(|p| (p.shape, p.form, p.amplitude) == (shape, form, a) && p.n > 0)
                .map(|p| (p.omega_over_ring, p.advance.mean, p.advance.se))
                .collect();
            pts.sort_by(|x, y| x.0.total_cmp(&y.0));
            series.push((
                format!("A = {a}"),
                pts.iter().map(|q| (q.0, q.1)).collect(),
                pts.iter().map(|q| q.2).collect(),
            ));
        }
        let band = null_band(
            late.iter()
                .filter(|p| (p.shape, p.form) == (shape, form))
                .map(|p| (p.omega_over_ring, p.null_sd))
                .collect(),
        );
        data.push((
            format!(
                "{} {form}: advance at φ ≥ 0.8 (dashed: ω_ring, ω_AF)",
                shape.name()
            ),
            series,
            band,
        ));
    }
    let panels: Vec<LinePanel> = data
        .iter()
        .map(|(t, s, b)| advance_panel(t.clone(), "ω / ω_ring", s, b, vec![1.0, af]))
        .collect();
    let path = root.join("advance_vs_omega.png");
    line_panels(
        &path,
        &panels,
        2,
        (1400, 500 * groups.len().div_ceil(2) as u32),
    )?;
    files.push(path);
    // advance against phase at ω_ring, ω_ring/2 and 2 ω_ring, the largest amplitude
    let a_max = *amps.last().unwrap_or(&f64::NAN);
    let mut data: Vec<AdvancePanel> = Vec::new();
    for &(shape, form) in &groups {
        let mut series = Vec::new();
        for m in [1.0, 0.5, 2.0] {
            let mut pts: Vec<(f64, f64, f64)> = r
                .points
                .iter()
                .filter(|p| {
                    (p.shape, p.form, p.amplitude, p.omega)
                        == (shape, form, a_max, OmegaKey::Ring(m))
                        && p.n > 0
                })
                .filter_map(|p| Some((p.phase?, p.advance.mean, p.advance.se)))
                .collect();
            pts.sort_by(|x, y| x.0.total_cmp(&y.0));
            series.push((
                format!("{m} ω_ring"),
                pts.iter().map(|q| (q.0, q.1)).collect(),
                pts.iter().map(|q| q.2).collect(),
            ));
        }
        let band = null_band(
            r.points
                .iter()
                .filter(|p| (p.shape, p.form) == (shape, form) && p.n > 0)
                .filter_map(|p| Some((p.phase?, p.null_sd)))
                .collect(),
        );
        data.push((
            format!("{} {form}: advance against φ at A = {a_max}", shape.name()),
            series,
            band,
        ));
    }
    let panels: Vec<LinePanel> = data
        .iter()
        .map(|(t, s, b)| advance_panel(t.clone(), "phase of the cycle φ", s, b, vec![]))
        .collect();
    let path = root.join("advance_vs_phase.png");
    line_panels(
        &path,
        &panels,
        2,
        (1400, 500 * groups.len().div_ceil(2) as u32),
    )?;
    files.push(path);
    // thresholds
    let mut series: Vec<Labelled> = Vec::new();
    for &(shape, form) in &groups {
        let mut pts: Vec<(f64, f64)> = r
            .thresholds
            .iter()
            .filter(|t| (t.shape, t.form) == (shape, form))
            // not triggered at any A: a gap in the curve, not a point
            .map(|t| (t.omega_over_ring, t.a_c.unwrap_or(f64::NAN)))
            .collect();
        pts.sort_by(|x, y| x.0.total_cmp(&y.0));
        series.push((format!("{} {form}", shape.name()), pts));
    }
    let untriggered = r.thresholds.iter().filter(|t| t.a_c.is_none()).count();
    let panels = vec![panel(
        format!(
            "threshold A_c(ω) at φ ≥ 0.8 ({untriggered} of {} (shape, form, ω) not triggered at any A: not drawn)",
            r.thresholds.len()
        ),
        "ω / ω_ring",
        "A_c (of p₀)",
        &series,
        vec![1.0, af],
    )];
    let path = root.join("threshold.png");
    line_panels(&path, &panels, 1, (1000, 500))?;
    files.push(path);
    if !r.weakening.is_empty() {
        let control = r.weakening.iter().find(|w| w.point.omega.is_none());
        let mut wamps: Vec<f64> = r
            .weakening
            .iter()
            .filter(|w| w.point.omega.is_some())
            .map(|w| w.point.amplitude)
            .collect();
        wamps.sort_by(f64::total_cmp);
        wamps.dedup();
        type Get = fn(&super::weakening::WeakeningResult) -> f64;
        // each panel's quantity, and its standard error over the run's failures where it has one
        // (the control's ± 2 standard errors drawn as its band)
        let figs: [(&str, &str, Get, Option<Get>); 4] = [
            ("mean μ_eff", "μ_eff", |w| w.mean_mu, None),
            (
                "recurrence time",
                "time units",
                |w| w.recurrence.mean,
                Some(|w| w.recurrence.se),
            ),
            (
                "μ_eff at failure onset (μ_s)",
                "μ_s",
                |w| w.mu_start.mean,
                Some(|w| w.mu_start.se),
            ),
            (
                "micro-slips per 1000 time units",
                "count",
                |w| w.micro_per_1000,
                None,
            ),
        ];
        let mut data: Vec<(String, Vec<Labelled>)> = Vec::new();
        let xs: Vec<f64> = r
            .weakening
            .iter()
            .filter_map(|w| w.point.omega_over_ring)
            .collect();
        let (x0, x1) = (
            xs.iter().copied().fold(f64::INFINITY, f64::min),
            xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        for (title, _, get, se) in figs {
            let mut series = Vec::new();
            for &a in &wamps {
                let mut pts: Vec<(f64, f64)> = r
                    .weakening
                    .iter()
                    .filter(|w| w.point.amplitude == a)
                    .filter_map(|w| Some((w.point.omega_over_ring?, get(w))))
                    .collect();
                pts.sort_by(|x, y| x.0.total_cmp(&y.0));
                series.push((format!("A = {a}"), pts));
            }
            if let Some(c) = control {
                series.push(("unperturbed".into(), vec![(x0, get(c)), (x1, get(c))]));
                if let Some(se) = se {
                    let (m, e) = (get(c), 2.0 * se(c));
                    if e.is_finite() {
                        // the control's own error; the criterion adds the run's in quadrature
                        series.push((
                            "unperturbed ± 2 se (its own)".into(),
                            vec![
                                (x0, m + e),
                                (x1, m + e),
                                (f64::NAN, f64::NAN),
                                (x0, m - e),
                                (x1, m - e),
                            ],
                        ));
                    }
                }
            }
            data.push((format!("{title} with the perturbation on"), series));
        }
        let panels: Vec<LinePanel> = data
            .iter()
            .zip(figs)
            .map(|((t, s), (_, unit, _, _))| panel(t.clone(), "ω / ω_ring", unit, s, vec![1.0, af]))
            .collect();
        let path = root.join("weakening.png");
        line_panels(&path, &panels, 2, (1400, 1000))?;
        files.push(path);
    }
    Ok(files)
}
