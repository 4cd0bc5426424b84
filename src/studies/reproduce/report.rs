//! `report.md`: each statement of the paper beside the measured number and a verdict.

use super::*;

/// The report: the protocol, the slips, then a table of the paper's statements, each beside
/// the measured number and a verdict.
pub(super) fn report_text(
    findings: &Findings<'_>,
    median_map_peak: f64,
    waf_mean: f64,
    stick: &[&Spectrum],
    song_share: f64,
) -> String {
    let mut r = String::new();
    header(&mut r, findings);
    let _ = writeln!(r, "| paper | measured | verdict |\n|---|---|---|");
    spectrum_rows(&mut r, findings, waf_mean, stick);
    song_row(&mut r, findings.ring.is_some(), song_share);
    grain_rows(&mut r, findings, median_map_peak, waf_mean);
    angle_rows(&mut r, findings.angles);
    sigma_row(&mut r, findings);
    let _ = writeln!(
        r,
        "\nWhere a row disagrees: the model is the paper's as SPEC fixes it (N = 1100, back faces, γ_t = 25), measured as it is, with no parameter tuned. ω_AF of Eq. (1) with the measured Lz ≈ 10.3 is {:.2}π, above the paper's 1.4π (the paper's Lz and N are not given); the replicas' energy sits where this model puts it. In a stick phase the backbone's kinetic energy is ~1e-9 per grain, so single windows are noisy: the numbers above are means over replicas and windows.",
        waf_mean / PI
    );
    let _ = writeln!(r, "\nFigures: `figures/fig1_plate_spectra_sigma.png`, `figures/fig1b_mean_stick_spectrum.png`, `figures/fig2_trajectories_far.png`, `figures/fig2_trajectories_near.png`, `figures/fig3_grain_omega_map.png`, `figures/fig4_p_theta.png`, `figures/spectrogram.png`. Data in `data/`.");
    r
}

/// The protocol, the slips detected and the target slip.
fn header(r: &mut String, findings: &Findings<'_>) {
    let &Findings {
        proto,
        main,
        target,
        t_s,
        wall,
        ..
    } = findings;
    let _ = writeln!(
        r,
        "# fault-lab reproduce — the paper's statements beside the measured numbers\n"
    );
    let _ = writeln!(
        r,
        "Protocol: shipped state (N = 1100, t = 200), main run of {} time units with a replica every {} (T_w = {}, dω = 0.05π); grain windows of {} at t_s − 20 and t_s − 5; P(θ) averaged over {} time unit at t_s − 40, 20, 10, 5, 2, without and with the compressive perturbation (A = 5 %, ω = ω_AF, on from 10 time units before). Wall time {:.0} s (main run {:.0} s).\n",
        proto.duration, proto.spectrum_every, proto.window, proto.grain_window, proto.angle_window, wall, main.wall_s
    );
    let failures = main.slips.iter().filter(|s| s.is_failure()).count();
    let _ = writeln!(
        r,
        "Slips detected: {} ({failures} failures, {} micro-slips)",
        main.slips.len(),
        main.slips.len() - failures
    );
    for s in &main.slips {
        let _ = writeln!(
            r,
            "- {}: t = {:.1} … {:.1}: Δx = {:.2} d, Δμ = {:.4}",
            s.class.name(),
            s.t_start,
            s.t_end,
            s.dx,
            s.d_mu
        );
    }
    let _ = writeln!(
        r,
        "\nTarget failure: t_s = {:.1}{}.\n",
        t_s,
        if target.is_none() {
            " (no failure after the start-up relaxation: end of run used)"
        } else {
            ""
        }
    );
}

/// The rows on the replica spectra: ω*, the off-peak bins, the bin sum, Ĉ(ω*) before slips.
fn spectrum_rows(r: &mut String, findings: &Findings<'_>, waf_mean: f64, stick: &[&Spectrum]) {
    let (main, t_s) = (findings.main, findings.t_s);
    let in_band = stick
        .iter()
        .filter(|s| s.omega_star >= 1.3 * PI - 1e-9 && s.omega_star <= 1.5 * PI + 1e-9)
        .count();
    let mut stars: Vec<f64> = stick.iter().map(|s| s.omega_star / PI).collect();
    stars.sort_by(f64::total_cmp);
    let med_star = stars.get(stars.len() / 2).copied().unwrap_or(f64::NAN);
    let off_peak: Vec<f64> = stick
        .iter()
        .map(|s| {
            let dw = s.omega[1];
            let js = (s.omega_star / dw).round() as i64;
            s.c_hat
                .iter()
                .enumerate()
                .filter(|(j, _)| (*j as i64 - js).abs() > 1 && *j > 0)
                .map(|(_, v)| *v)
                .fold(0.0, f64::max)
        })
        .collect();
    let max_off = off_peak.iter().cloned().fold(0.0, f64::max);
    let mean_sum = stick.iter().map(|s| s.bin_sum).sum::<f64>() / stick.len().max(1) as f64;
    let near_slip: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| s.t < t_s && s.t >= t_s - 20.0)
        .collect();
    let far_slip: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| s.t < t_s - 40.0 && !in_slip(s.t, &main.slips))
        .collect();
    let at =
        |v: &[&Spectrum], w: f64| v.iter().map(|s| s.at(w)).sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(
        r,
        "| ω* ≈ 1.4π ≈ ω_AF | median ω* of {} stick replicas = {:.2}π; ω_AF (Eq. 1, measured Lz) = {:.3}π; {} of {} replicas have ω* in (1.3π, 1.5π) | {} |",
        stick.len(),
        med_star,
        waf_mean / PI,
        in_band,
        stick.len(),
        verdict((med_star - waf_mean / PI).abs() < 0.15, "ω* near ω_AF", "ω* is not at ω_AF: see below")
    );
    ring_row(r, findings.ring, waf_mean, stick);
    let _ = writeln!(
        r,
        "| Ĉ < 0.01 away from the peak | largest off-peak bin (beyond ±1 bin of ω*) over stick replicas = {:.3} | {} |",
        max_off,
        verdict(max_off < 0.01, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| ∫Ĉ dω ≈ 1 | mean bin sum = {:.4} | {} |",
        mean_sum,
        verdict((mean_sum - 1.0).abs() < 0.02, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| Ĉ(ω*) grows as t → t_s | mean Ĉ(1.4π) at t_s − 20 … t_s: {:.4} ({} replicas); far from the slip: {:.4} ({} replicas); mean Ĉ(ω_AF) {:.4} vs {:.4} | {} |",
        at(&near_slip, 1.4 * PI),
        near_slip.len(),
        at(&far_slip, 1.4 * PI),
        far_slip.len(),
        at(&near_slip, waf_mean),
        at(&far_slip, waf_mean),
        verdict(at(&near_slip, 1.4 * PI) > at(&far_slip, 1.4 * PI), "grows", "does not grow")
    );
}

/// The row on the fault's measured resonance (not in the paper, which has only Eq. (1)): how
/// many stick replicas peak within 0.1π of ω_ring, and the mean weight near it beside the
/// mean weight near ω_AF.
fn ring_row(r: &mut String, ring: Option<MeasuredRing>, waf_mean: f64, stick: &[&Spectrum]) {
    use crate::measure::spectral_figures::{band_sum, AF_BAND};
    let Some(g) = ring else {
        let _ = writeln!(
            r,
            "| (the fault's own resonance) | ω_ring not measured for this start (`fault-lab ringdown`) | — |"
        );
        return;
    };
    let n = stick.len().max(1) as f64;
    let at_ring = stick
        .iter()
        .filter(|s| (s.omega_star - g.omega).abs() <= AF_BAND + 1e-12)
        .count();
    let near = |s: &Spectrum, w: f64| band_sum(&s.omega, &s.c_hat, w);
    let near_ring = stick.iter().map(|s| near(s, g.omega)).sum::<f64>() / n;
    let near_af = stick.iter().map(|s| near(s, s.omega_af)).sum::<f64>() / n;
    let _ = writeln!(
        r,
        "| (the fault's own resonance) ω* at the measured ω_ring | ω_ring = {:.3}π ± {:.3}π (`{}`), Eq. (1)'s ω_AF = {:.3}π; {} of {} stick replicas have ω* within 0.1π of ω_ring; mean Σ Ĉ within 0.1π: {:.3} near ω_ring, {:.3} near ω_AF | {} |",
        g.omega / PI,
        g.omega_se / PI,
        g.measured_with,
        waf_mean / PI,
        at_ring,
        stick.len(),
        near_ring,
        near_af,
        verdict(2 * at_ring >= stick.len() && !stick.is_empty(), "ω* at ω_ring", "ω* is not at ω_ring")
    );
}

/// The row on the seismogram's song: the median share, over the stick windows, of the
/// bottom plate's normal-force power above 0.15π within ±0.15π of ω_ring (of ω_AF where the
/// ring is not measured), against the song study's criterion.
fn song_row(r: &mut String, ring_known: bool, share: f64) {
    use crate::studies::sweep::song::SINGS_SHARE;
    let centre = if ring_known {
        "the measured ω_ring"
    } else {
        "Eq. (1)'s ω_AF (this start's ω_ring is not measured)"
    };
    let _ = writeln!(
        r,
        "| oscillations at the fault's frequency through the stick phase (acoustic fluidization acts through the normal stress) | median song share of the bottom plate's normal force in stick windows of 10 around {centre}: {share:.3} (`data/spectrogram.csv`, `figures/spectrogram.png`) | {} |",
        verdict(share >= SINGS_SHARE, "the normal stress carries the line (share ≥ 0.5)", "no line dominates the normal stress (share < 0.5)")
    );
}

/// The rows on the grain windows: rattlers, their kinetic energy and D²_min, the backbone's
/// frequency, the ellipses' tilt.
fn grain_rows(r: &mut String, findings: &Findings<'_>, median_map_peak: f64, waf_mean: f64) {
    let (far, near) = (findings.far, findings.near);
    let (fw, _) = far;
    let (nw, _) = near;
    let _ = writeln!(
        r,
        "| rattlers < 10 % of the grains | {:.1} % far from the slip, {:.1} % near it (rule: fewer than 2 force-bearing contacts in more than half of the window) | {} |",
        100.0 * fw.rattler_fraction,
        100.0 * nw.rattler_fraction,
        verdict(fw.rattler_fraction < 0.1, "agrees", "disagrees")
    );
    let ratio = fw.rattler_ke / fw.backbone_ke.max(1e-300);
    let _ = writeln!(
        r,
        "| rattlers' kinetic energy an order of magnitude above the backbone's | ratio {:.1} (backbone {:.2e}, rattlers {:.2e} per grain) | {} |",
        ratio,
        fw.backbone_ke,
        fw.rattler_ke,
        verdict(ratio > 5.0, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| rattlers are where D²_min is large | mean D²_min over the window: rattlers {:.2e}, backbone {:.2e} | {} |",
        fw.d2min_rattler_mean,
        fw.d2min_backbone_mean,
        verdict(fw.d2min_rattler_mean > fw.d2min_backbone_mean, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| backbone grains oscillate at ω ≈ ω_AF (Fig. 3) | median peak of the backbone grains' x spectra = {:.2}π | {} |",
        median_map_peak,
        verdict((median_map_peak - waf_mean / PI).abs() < 0.3, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| ellipses lie in the plane far from a slip, tilt to z near it | mean angle of the backbone's major axes with z: {:.1}° at t_s − 20, {:.1}° at t_s − 5 | {} |",
        fw.mean_angle_to_z,
        nw.mean_angle_to_z,
        verdict(fw.mean_angle_to_z > nw.mean_angle_to_z, "tilts toward z", "does not tilt")
    );
}

/// The rows on P(θ) before the slip, unperturbed and perturbed.
fn angle_rows(r: &mut String, angles: &[AngleResult]) {
    if let (Some(a_far), Some(a_near)) = (angles.first(), angles.last()) {
        let peak = |a: &AngleStats| {
            let (b, _) = a
                .p_theta
                .iter()
                .enumerate()
                .fold((0, f64::MIN), |m, (b, &v)| if v > m.1 { (b, v) } else { m });
            (b as f64 + 0.5) * a.bin_deg
        };
        let _ = writeln!(
            r,
            "| far from slips P(θ) peaks near 90° | P(θ) peak at {:.1}° (t_s − {:.0}), mean θ = {:.1}° | {} |",
            peak(&a_far.unperturbed),
            a_far.dt_to_slip,
            a_far.unperturbed.mean,
            verdict(peak(&a_far.unperturbed) > 75.0, "agrees", "disagrees")
        );
        let _ = writeln!(
            r,
            "| near a slip P(θ) spreads toward 0°, σ grows | mean θ {:.1}° → {:.1}°, σ {:.0} → {:.0} deg² (t_s − {:.0} → t_s − {:.0}) | {} |",
            a_far.unperturbed.mean,
            a_near.unperturbed.mean,
            a_far.unperturbed.sigma,
            a_near.unperturbed.sigma,
            a_far.dt_to_slip,
            a_near.dt_to_slip,
            verdict(a_near.unperturbed.sigma > a_far.unperturbed.sigma, "agrees", "disagrees")
        );
        let shift_far = a_far.perturbed.mean - a_far.unperturbed.mean;
        let shift_near = a_near.perturbed.mean - a_near.unperturbed.mean;
        let _ = writeln!(
            r,
            "| the perturbation at ω_AF moves P(θ) to smaller θ far from the slip, little near it | Δ⟨θ⟩ = {:+.1}° at t_s − {:.0}, {:+.1}° at t_s − {:.0} | {} |",
            shift_far,
            a_far.dt_to_slip,
            shift_near,
            a_near.dt_to_slip,
            verdict(shift_far < 0.0 && shift_far.abs() > shift_near.abs(), "agrees", "disagrees")
        );
    }
}

/// The row on σ(t) before and after the target slip.
fn sigma_row(r: &mut String, findings: &Findings<'_>) {
    let (main, target, t_s) = (findings.main, findings.target, findings.t_s);
    let before: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= t_s - 10.0 && s.0 < t_s)
        .map(|s| s.1)
        .collect();
    let earlier: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= t_s - 60.0 && s.0 < t_s - 20.0)
        .map(|s| s.1)
        .collect();
    let after_end = target.map(|s| s.t_end).unwrap_or(t_s);
    let after: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= after_end && s.0 < after_end + 20.0)
        .map(|s| s.1)
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(
        r,
        "| σ(t) increases before slips and decays after | mean σ: {:.0} deg² in [t_s − 60, t_s − 20], {:.0} in [t_s − 10, t_s], {:.0} in the 20 after the slip | {} |",
        mean(&earlier),
        mean(&before),
        mean(&after),
        verdict(mean(&before) > mean(&earlier), "increases", "does not increase")
    );
}

pub(super) fn verdict(ok: bool, yes: &str, no: &str) -> String {
    if ok {
        yes.to_string()
    } else {
        format!("**{no}**")
    }
}
