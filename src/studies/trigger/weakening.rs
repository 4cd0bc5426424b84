//! Sustained weakening: the perturbation left on over many stick-slip cycles (the companion
//! letter's "dynamic weakening"). Each point is one long run from the study's start state
//! with the perturbation on from the start (and one run without it, the control) until
//! `failures` + 1 failures; its figures are taken over the failures after the first (the
//! first cycle began unperturbed): mean μ_eff, the recurrence time between failure starts,
//! μ_eff at each failure's onset (μ_s), sizes Δx and Δμ, the micro-slip rate, and
//! Schuster's test of the perturbation's phase at the failures' onsets (do failures
//! phase-lock to the shaking?).

use crate::engine::state::config::{PerturbationForm, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::World;
use crate::measure::plate::PlateSample;
use crate::measure::probe::SAMPLE_EVERY;
use crate::measure::scan::MeanSe;
use crate::measure::slips::{Slip, SlipDetector, SlipEvent, SlipThresholds};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// The weakening runs of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeakeningProtocol {
    /// Frequencies in units of ω_ring (default 0.25 … 4).
    pub omega_over_ring: Vec<f64>,
    /// Also at Eq. (1)'s ω_AF of the start state (default true).
    pub omega_af: bool,
    /// Amplitudes (default 0.05 and 0.02).
    pub amplitudes: Vec<f64>,
    /// Form (default compressive).
    pub form: PerturbationForm,
    /// Failures measured per point, after the first (default 20).
    pub failures: usize,
    /// A run stops after this long even without them (then it says how many it saw)
    /// [time] (default 40 000).
    pub max_time: f64,
}

impl Default for WeakeningProtocol {
    fn default() -> Self {
        Self {
            omega_over_ring: vec![0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, 4.0],
            omega_af: true,
            amplitudes: vec![0.05, 0.02],
            form: PerturbationForm::Compressive,
            failures: 20,
            max_time: 40_000.0,
        }
    }
}

impl WeakeningProtocol {
    /// Check every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        if self.omega_over_ring.is_empty() && !self.omega_af {
            bail!("weakening.omega_over_ring: the list is empty and omega_af is false");
        }
        if let Some(w) = self
            .omega_over_ring
            .iter()
            .find(|w| !(w.is_finite() && **w > 0.0 && **w <= 50.0))
        {
            bail!("weakening.omega_over_ring: {w} is not in (0, 50]");
        }
        if self.amplitudes.is_empty() {
            bail!("weakening.amplitudes: the list is empty");
        }
        if let Some(a) = self
            .amplitudes
            .iter()
            .find(|a| !(a.is_finite() && **a > 0.0 && **a <= MAX_PERTURBATION_AMPLITUDE))
        {
            bail!("weakening.amplitudes: {a} is not in (0, {MAX_PERTURBATION_AMPLITUDE}]");
        }
        if !(2..=1000).contains(&self.failures) {
            bail!(
                "weakening.failures must be in [2, 1000] (got {})",
                self.failures
            );
        }
        if !(self.max_time.is_finite() && self.max_time > 0.0 && self.max_time <= 1e6) {
            bail!(
                "weakening.max_time must be in (0, 10⁶] (got {})",
                self.max_time
            );
        }
        Ok(())
    }

    /// The points: the control first, then every (A, ω).
    pub fn points(&self, omega_ring: f64, omega_af: f64) -> Vec<WeakeningPoint> {
        let mut out = vec![WeakeningPoint {
            omega: None,
            omega_over_ring: None,
            amplitude: 0.0,
        }];
        for &amplitude in &self.amplitudes {
            for &m in &self.omega_over_ring {
                out.push(WeakeningPoint {
                    omega: Some(m * omega_ring),
                    omega_over_ring: Some(m),
                    amplitude,
                });
            }
            if self.omega_af {
                out.push(WeakeningPoint {
                    omega: Some(omega_af),
                    omega_over_ring: Some(omega_af / omega_ring),
                    amplitude,
                });
            }
        }
        out
    }

    /// Time units one point runs for cycles of `cycle` time units (failure included).
    pub fn estimate_time(&self, cycle: f64) -> f64 {
        (self.failures as f64 + 1.5) * cycle
    }
}

/// One weakening run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WeakeningPoint {
    /// ω [rad/time] (none: the control).
    pub omega: Option<f64>,
    /// ω / ω_ring.
    pub omega_over_ring: Option<f64>,
    /// A (0: the control).
    pub amplitude: f64,
}

/// What a weakening run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeakeningResult {
    /// The point.
    pub point: WeakeningPoint,
    /// Every failure of the run (the first one's cycle began unperturbed).
    pub failures: Vec<Slip>,
    /// The perturbation's phase at each failure's onset [rad in [0, 2π)].
    pub onset_phases: Vec<f64>,
    /// Time measured over: from the first failure's end to the run's end [time].
    pub measured_time: f64,
    /// Failures measured (after the first).
    pub measured_failures: usize,
    /// Whether the run stopped at `max_time` with fewer failures than asked.
    pub short: bool,
    /// Mean μ_eff over the measured time.
    #[serde(with = "crate::measure::maybe_nan")]
    pub mean_mu: f64,
    /// Recurrence time between consecutive failure starts [time].
    pub recurrence: MeanSe,
    /// μ_eff at the failures' onsets.
    pub mu_start: MeanSe,
    /// Sizes Δx [d].
    pub dx: MeanSe,
    /// Friction drops Δμ.
    pub d_mu: MeanSe,
    /// Micro-slips per 1000 time units over the measured time.
    #[serde(with = "crate::measure::maybe_nan")]
    pub micro_per_1000: f64,
    /// Schuster's p-value of the onset phases, exp(−R²/N) with R = |Σ e^{iφ}| (NaN for the
    /// control); small p: the failures lock to the perturbation's phase. JSON writes NaN as
    /// `null`, read back as NaN.
    #[serde(with = "crate::measure::maybe_nan")]
    pub schuster_p: f64,
    /// Wall time [s].
    pub wall_s: f64,
}

/// Schuster's test: exp(−R²/N) for phases φ_k, R = |Σ e^{iφ_k}| (NaN for none).
pub fn schuster_p(phases: &[f64]) -> f64 {
    if phases.is_empty() {
        return f64::NAN;
    }
    let (c, s) = phases
        .iter()
        .fold((0.0, 0.0), |(c, s), p| (c + p.cos(), s + p.sin()));
    (-(c * c + s * s) / phases.len() as f64).exp()
}

/// Run one weakening point from `start` (cancel checked at every plate sample).
pub fn run_point(
    start: &World,
    protocol: &WeakeningProtocol,
    point: &WeakeningPoint,
    cancel: &AtomicBool,
) -> Result<WeakeningResult> {
    let clock = std::time::Instant::now();
    let mut w = start.clone();
    if let Some(omega) = point.omega {
        w.perturbation
            .set(protocol.form, point.amplitude, omega)
            .map_err(|e| anyhow::anyhow!("perturbation: {e}"))?;
    }
    let every = (SAMPLE_EVERY / w.dt()).round().max(1.0) as u64;
    let mut det = SlipDetector::new(SlipThresholds::new(
        &w.config.slips,
        w.config.drive.velocity,
    ));
    let mut stepper = crate::engine::Stepper::new(1);
    let t0 = w.time();
    let mut starts: Vec<(f64, f64)> = Vec::new();
    let mut failures = Vec::new();
    let mut micro_after_first = 0usize;
    let (mut mu_sum, mut mu_n) = (0.0, 0usize);
    while failures.len() <= protocol.failures && w.time() - t0 < protocol.max_time {
        if cancel.load(Ordering::Relaxed) {
            bail!("the weakening run was cancelled");
        }
        stepper.step_n(&mut w, every);
        let s = PlateSample::checked(&w)?;
        if !failures.is_empty() {
            mu_sum += s.mu_eff;
            mu_n += 1;
        }
        match det.push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff) {
            Some(SlipEvent::Started { t }) => starts.push((t, w.perturbation.phase)),
            Some(SlipEvent::Ended(slip)) if slip.is_failure() => failures.push(slip),
            Some(SlipEvent::Ended(_)) if !failures.is_empty() => micro_after_first += 1,
            _ => {}
        }
    }
    let onset_phases: Vec<f64> = failures
        .iter()
        .filter_map(|f| {
            starts
                .iter()
                .find(|(t, _)| (*t - f.t_start).abs() < 1e-9)
                .map(|(_, p)| *p)
        })
        .collect();
    let measured: &[Slip] = failures.get(1..).unwrap_or(&[]);
    let measured_time = failures.first().map_or(0.0, |f| w.time() - f.t_end);
    let rec: Vec<f64> = failures
        .windows(2)
        .map(|p| p[1].t_start - p[0].t_start)
        .collect();
    let of = |f: fn(&Slip) -> f64| MeanSe::of(&measured.iter().map(f).collect::<Vec<_>>());
    Ok(WeakeningResult {
        point: *point,
        measured_failures: measured.len(),
        short: measured.len() < protocol.failures,
        mean_mu: if mu_n > 0 {
            mu_sum / mu_n as f64
        } else {
            f64::NAN
        },
        recurrence: MeanSe::of(&rec),
        mu_start: of(|f| f.mu_start),
        dx: of(|f| f.dx),
        d_mu: of(|f| f.d_mu),
        micro_per_1000: if measured_time > 0.0 {
            micro_after_first as f64 * 1000.0 / measured_time
        } else {
            f64::NAN
        },
        schuster_p: if point.omega.is_some() {
            schuster_p(onset_phases.get(1..).unwrap_or(&[]))
        } else {
            f64::NAN
        },
        onset_phases,
        measured_time,
        failures,
        wall_s: clock.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The control's result (no perturbation: Schuster's p is NaN, written `null`) reads back
    /// from its `result.json`, as `sweep collect` reads it.
    #[test]
    fn a_result_with_undefined_figures_reads_back() {
        let nan_se = MeanSe {
            mean: f64::NAN,
            se: f64::NAN,
        };
        let r = WeakeningResult {
            point: WeakeningPoint {
                omega: None,
                omega_over_ring: None,
                amplitude: 0.0,
            },
            failures: Vec::new(),
            onset_phases: Vec::new(),
            measured_time: 0.0,
            measured_failures: 0,
            short: true,
            mean_mu: f64::NAN,
            recurrence: nan_se,
            mu_start: nan_se,
            dx: nan_se,
            d_mu: nan_se,
            micro_per_1000: f64::NAN,
            schuster_p: f64::NAN,
            wall_s: 1.0,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"schuster_p\":null"), "{text}");
        let back: WeakeningResult = serde_json::from_str(&text).unwrap();
        assert!(back.schuster_p.is_nan() && back.mean_mu.is_nan() && back.micro_per_1000.is_nan());
        assert_eq!(back.wall_s, 1.0);
    }

    /// Schuster's p on phases of known answer: all equal gives exp(−N) (R = N), evenly
    /// spread gives 1 (R = 0), one phase gives exp(−1).
    #[test]
    fn schuster_p_of_known_phase_sets() {
        let n = 20;
        let locked = vec![1.3; n];
        assert!((schuster_p(&locked) - (-(n as f64)).exp()).abs() < 1e-12);
        let spread: Vec<f64> = (0..n)
            .map(|k| k as f64 * std::f64::consts::TAU / n as f64)
            .collect();
        assert!((schuster_p(&spread) - 1.0).abs() < 1e-12);
        assert!((schuster_p(&[0.4]) - (-1.0f64).exp()).abs() < 1e-12);
        assert!(schuster_p(&[]).is_nan());
    }

    #[test]
    fn points_are_the_control_then_each_amplitude_s_omegas() {
        let p = WeakeningProtocol::default();
        p.validate().unwrap();
        let pts = p.points(3.0, 5.0);
        assert_eq!(pts.len(), 1 + 2 * 10);
        assert_eq!(pts[0].omega, None);
        assert_eq!(pts[4].omega, Some(3.0));
        assert_eq!(pts[10].omega, Some(5.0));
    }
}
