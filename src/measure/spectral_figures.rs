//! The spectral figures of a study: numbers that say whether the stick-phase replica spectra
//! Ĉ(t, ω) and the backbone's velocities peak at ω_AF, defined once here and used by the
//! sweep's tasks, its summary and its report.
//!
//! For one replica spectrum (bins ω_j, values Ĉ_j, ω_AF of that replica):
//! - `near_af`: Σ Ĉ_j over the bins with |ω_j − ω_AF| ≤ 0.1π (the weight at ω_AF);
//! - `high_peak`, `high_peak_omega`: the largest bin with ω_j > 0.5π and its ω_j;
//! - `low_weight`: Σ Ĉ_j over the bins with ω_j < 0.15π (slow relaxation and creep);
//! - `off_af_max`: the largest bin outside that band, bin 0 excluded (the paper's "every other
//!   bin below 0.01");
//! - `omega_star`: the centre of the largest bin, bin 0 excluded (as `Spectrum::omega_star`),
//!   and `star_near_af`: |ω* − ω_AF| ≤ 0.1π.
//!
//! Over the stick replicas of a task: the medians of `near_af`, `off_af_max`, `high_peak`,
//! `high_peak_omega` and `low_weight`, and the fraction of replicas with `star_near_af`.
//!
//! For a grain window (velocities of the running world every Δt): the backbone velocity
//! power spectrum, P(ω) = mean over backbone grains and components of |Σ_k w_k v(t_k)
//! e^{−iωt_k}|² Δt / Σ w_k² (Hann window w, each component's mean removed), its peak above
//! 0.5π (`psd_peak_omega`) and the peak's height over the median of P above 0.5π
//! (`psd_peak_contrast`: ≈ a few for a noise floor, ≫ 10 for a sharp line).

use crate::engine::Vec3;
use rustfft::{num_complex::Complex, FftPlanner};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Read a number written by serde_json, where NaN (no value) is written as `null`.
pub(crate) fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Half width of the band around ω_AF [rad/time]: 0.1π.
pub(crate) const AF_BAND: f64 = 0.1 * PI;
/// Lower edge of the "high" band [rad/time]: 0.5π.
pub(crate) const HIGH_BAND: f64 = 0.5 * PI;
/// Upper edge of the "low" band [rad/time]: 0.15π.
pub(crate) const LOW_BAND: f64 = 0.15 * PI;

/// The figures of one replica spectrum (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReplicaFigures {
    /// Σ Ĉ over |ω_j − ω_AF| ≤ 0.1π.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub near_af: f64,
    /// Largest Ĉ_j with |ω_j − ω_AF| > 0.1π, j ≥ 1.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub off_af_max: f64,
    /// Largest Ĉ_j with ω_j > 0.5π.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub high_peak: f64,
    /// Its ω_j [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub high_peak_omega: f64,
    /// Σ Ĉ over ω_j < 0.15π.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub low_weight: f64,
    /// Centre of the largest bin, bin 0 excluded [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_star: f64,
    /// |ω* − ω_AF| ≤ 0.1π.
    pub star_near_af: bool,
    /// ω_AF used [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_af: f64,
}

/// Σ Ĉ over the bins within [`AF_BAND`] (0.1π) of `centre` [rad/time]: the weight of a
/// spectrum near a frequency (ω_AF of Eq. (1), or the measured ω_ring).
pub fn band_sum(omega: &[f64], c_hat: &[f64], centre: f64) -> f64 {
    omega
        .iter()
        .zip(c_hat)
        .filter(|(w, _)| (**w - centre).abs() <= AF_BAND + 1e-12)
        .map(|(_, c)| c)
        .sum()
}

/// Figures of one spectrum given by its bin centres and values.
pub(crate) fn replica_figures(omega: &[f64], c_hat: &[f64], omega_af: f64) -> ReplicaFigures {
    let mut f = ReplicaFigures {
        near_af: 0.0,
        off_af_max: f64::NEG_INFINITY,
        high_peak: f64::NEG_INFINITY,
        high_peak_omega: f64::NAN,
        low_weight: 0.0,
        omega_star: f64::NAN,
        star_near_af: false,
        omega_af,
    };
    let mut star = f64::NEG_INFINITY;
    for (j, (&w, &c)) in omega.iter().zip(c_hat).enumerate() {
        if (w - omega_af).abs() <= AF_BAND + 1e-12 {
            f.near_af += c;
        } else if j >= 1 {
            f.off_af_max = f.off_af_max.max(c);
        }
        if w > HIGH_BAND + 1e-12 && c > f.high_peak {
            f.high_peak = c;
            f.high_peak_omega = w;
        }
        if w < LOW_BAND - 1e-12 {
            f.low_weight += c;
        }
        if j >= 1 && c > star {
            star = c;
            f.omega_star = w;
        }
    }
    f.star_near_af = (f.omega_star - omega_af).abs() <= AF_BAND + 1e-12;
    f
}

/// Medians over the stick replicas of a task (NaN when there are none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpectralFigures {
    /// Replicas counted.
    pub replicas: usize,
    /// Median of `near_af`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub near_af: f64,
    /// Median of `off_af_max`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub off_af_max: f64,
    /// Median of `high_peak`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub high_peak: f64,
    /// Median of `high_peak_omega` [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub high_peak_omega: f64,
    /// Median of `low_weight`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub low_weight: f64,
    /// Fraction of replicas whose ω* is within 0.1π of ω_AF.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub star_near_af_fraction: f64,
}

/// Median of finite values (NaN if none).
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The task's figures from its replicas' figures.
pub fn spectral_figures(list: &[ReplicaFigures]) -> SpectralFigures {
    let n = list.len();
    SpectralFigures {
        replicas: n,
        near_af: median(list.iter().map(|f| f.near_af)),
        off_af_max: median(list.iter().map(|f| f.off_af_max)),
        high_peak: median(list.iter().map(|f| f.high_peak)),
        high_peak_omega: median(list.iter().map(|f| f.high_peak_omega)),
        low_weight: median(list.iter().map(|f| f.low_weight)),
        star_near_af_fraction: if n == 0 {
            f64::NAN
        } else {
            list.iter().filter(|f| f.star_near_af).count() as f64 / n as f64
        },
    }
}

/// The backbone velocity power spectrum of a grain window and its peak above 0.5π.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct VelocityPsd {
    /// Angular frequencies [rad/time], 0 … Nyquist.
    pub omega: Vec<f64>,
    /// P(ω) [d² /time] (see the module doc).
    pub power: Vec<f64>,
    /// ω of the largest P above 0.5π [rad/time] (NaN without such bins).
    pub peak_omega: f64,
    /// That P over the median of P above 0.5π.
    pub peak_contrast: f64,
}

/// Backbone velocity PSD of frames `frames[k][i]` (grain i at t_k = k Δt) over the grains
/// with `include[i]`.
pub(crate) fn velocity_psd(frames: &[Vec<Vec3>], sample_dt: f64, include: &[bool]) -> VelocityPsd {
    let n = frames.len();
    let grains: Vec<usize> = (0..include.len()).filter(|&i| include[i]).collect();
    let mut power = vec![0.0; n / 2 + 1];
    if n >= 4 && !grains.is_empty() {
        let w: Vec<f64> = (0..n)
            .map(|k| 0.5 * (1.0 - (2.0 * PI * k as f64 / (n - 1) as f64).cos()))
            .collect();
        let w2: f64 = w.iter().map(|x| x * x).sum();
        let fft = FftPlanner::new().plan_fft_forward(n);
        let mut buf = vec![Complex::new(0.0, 0.0); n];
        for &i in &grains {
            for c in 0..3 {
                let mean = frames.iter().map(|f| f[i][c]).sum::<f64>() / n as f64;
                for (k, b) in buf.iter_mut().enumerate() {
                    *b = Complex::new((frames[k][i][c] - mean) * w[k], 0.0);
                }
                fft.process(&mut buf);
                for (p, z) in power.iter_mut().zip(&buf) {
                    *p += z.norm_sqr() * sample_dt / w2;
                }
            }
        }
        let norm = 1.0 / (3 * grains.len()) as f64;
        power.iter_mut().for_each(|p| *p *= norm);
    }
    let omega: Vec<f64> = (0..power.len())
        .map(|j| 2.0 * PI * j as f64 / (n.max(1) as f64 * sample_dt))
        .collect();
    let (mut peak_omega, mut peak) = (f64::NAN, f64::NEG_INFINITY);
    for (&o, &p) in omega.iter().zip(&power) {
        if o > HIGH_BAND && p > peak {
            peak = p;
            peak_omega = o;
        }
    }
    let floor = median(
        omega
            .iter()
            .zip(&power)
            .filter(|(o, _)| **o > HIGH_BAND)
            .map(|(_, p)| *p),
    );
    VelocityPsd {
        peak_omega,
        peak_contrast: if floor > 0.0 { peak / floor } else { f64::NAN },
        omega,
        power,
    }
}

/// Velocities with the window's mean velocity profile ⟨v⟩(z) removed: grains are put in
/// slabs of `slab` d by their height in the first frame, and each slab's mean velocity over
/// all frames and its grains is subtracted from its grains (steady creep goes, collective
/// oscillations stay).
pub(crate) fn remove_mean_profile(frames: &[Vec<Vec3>], z0: &[f64], slab: f64) -> Vec<Vec<Vec3>> {
    if frames.is_empty() || z0.is_empty() {
        return frames.to_vec();
    }
    let zmin = z0.iter().cloned().fold(f64::INFINITY, f64::min);
    let slab_of: Vec<usize> = z0
        .iter()
        .map(|z| ((z - zmin) / slab).floor() as usize)
        .collect();
    let ns = slab_of.iter().max().map_or(0, |m| m + 1);
    let mut sum = vec![Vec3::zeros(); ns];
    let mut count = vec![0usize; ns];
    for f in frames {
        for (v, &s) in f.iter().zip(&slab_of) {
            sum[s] += v;
            count[s] += 1;
        }
    }
    let mean: Vec<Vec3> = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { Vec3::zeros() })
        .collect();
    frames
        .iter()
        .map(|f| f.iter().zip(&slab_of).map(|(v, &s)| v - mean[s]).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_of_a_constructed_spectrum() {
        // bins every 0.05π up to 4π; weight 0.5 at 0.05π, 0.3 at 1.4π, 0.1 at 1.5π, 0.02 at 3π
        let omega: Vec<f64> = (0..=80).map(|j| j as f64 * 0.05 * PI).collect();
        let mut c = vec![0.0; omega.len()];
        c[1] = 0.5;
        c[28] = 0.3;
        c[30] = 0.1;
        c[60] = 0.02;
        let f = replica_figures(&omega, &c, 1.4 * PI);
        // band 1.3π … 1.5π holds bins 26…30: 0.3 + 0.1
        assert!((f.near_af - 0.4).abs() < 1e-12);
        // outside the band: the 0.5 at 0.05π is the largest
        assert!((f.off_af_max - 0.5).abs() < 1e-12);
        assert!((f.high_peak - 0.3).abs() < 1e-12);
        assert!((f.high_peak_omega - 1.4 * PI).abs() < 1e-12);
        // below 0.15π: bins 0, 1, 2
        assert!((f.low_weight - 0.5).abs() < 1e-12);
        // ω* is bin 1 (0.05π), far from ω_AF
        assert!((f.omega_star - 0.05 * PI).abs() < 1e-12);
        assert!(!f.star_near_af);
        c[1] = 0.0;
        let g = replica_figures(&omega, &c, 1.4 * PI);
        assert!(g.star_near_af);
        let s = spectral_figures(&[f, g, g]);
        assert_eq!(s.replicas, 3);
        assert!((s.star_near_af_fraction - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.low_weight - 0.0).abs() < 1e-12);
        assert!(spectral_figures(&[]).near_af.is_nan());
        // the band sum is the same weight near any centre: near_af at ω_AF, 0.02 near 3π,
        // nothing between bins
        assert_eq!(band_sum(&omega, &c, 1.4 * PI), g.near_af);
        assert!((band_sum(&omega, &c, 3.0 * PI) - 0.02).abs() < 1e-15);
        assert_eq!(band_sum(&omega, &c, 2.2 * PI), 0.0);
    }

    #[test]
    fn psd_finds_a_line_and_its_contrast() {
        // 500 frames at 0.02 of v = sin(1.4π t) on every grain plus a slow drift: the peak
        // above 0.5π is within one frequency step (2π/10 = 0.2π) of 1.4π and stands far above
        // the Hann window's side lobes
        let dt = 0.02;
        let frames: Vec<Vec<Vec3>> = (0..500)
            .map(|k| {
                let t = k as f64 * dt;
                vec![Vec3::new((1.4 * PI * t).sin() + 0.01 * t, 0.0, 0.0); 3]
            })
            .collect();
        let p = velocity_psd(&frames, dt, &[true, true, false]);
        assert!(
            (p.peak_omega - 1.4 * PI).abs() <= 0.2 * PI,
            "{}",
            p.peak_omega
        );
        assert!(p.peak_contrast > 100.0, "{}", p.peak_contrast);
    }

    #[test]
    fn profile_removal_keeps_oscillations_and_drops_creep() {
        // two slabs creeping at 0.1 and 0.3 with a common oscillation: after removal the
        // creep is gone and the oscillation is untouched
        let z0 = [0.2, 0.4, 1.5];
        let frames: Vec<Vec<Vec3>> = (0..100)
            .map(|k| {
                let s = (2.0 * PI * k as f64 / 100.0).sin();
                vec![
                    Vec3::new(0.1 + s, 0.0, 0.0),
                    Vec3::new(0.1 + s, 0.0, 0.0),
                    Vec3::new(0.3 + s, 0.0, 0.0),
                ]
            })
            .collect();
        let r = remove_mean_profile(&frames, &z0, 1.0);
        for (k, f) in r.iter().enumerate() {
            let s = (2.0 * PI * k as f64 / 100.0).sin();
            for v in f {
                assert!((v.x - s).abs() < 1e-12);
            }
        }
    }
}
