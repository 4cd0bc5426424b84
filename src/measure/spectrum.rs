//! Velocity autocorrelation of replicas and its spectrum Ĉ(t, ω).
//!
//! At a time t the world is copied into a replica whose drive is stopped (V = 0: the spring's
//! far end stays where it is; the pressure and any perturbation stay on). The replica runs for
//! the window T_w, recording grain velocities (plates excluded) every `sample_dt`, giving
//!
//! `C(t, t+τ) = Σ_i v_i(t)·v_i(t+τ) / Σ_i v_i(t)·v_i(t)`  (so C(t,t) = 1).
//!
//! Its spectrum is the one-sided cosine transform with a taper w(τ):
//!
//! `S(ω) = (2/π) ∫₀^{T_w} C(τ) w(τ) cos(ωτ) dτ`, with ∫₀^∞ S dω = C(0) w(0) = 1,
//!
//! w(τ) = ½(1 + cos(πτ/T_w)) by default (or 1). The integral is the trapezoid rule on the
//! samples; it is evaluated with a real FFT of the weighted samples zero-padded to
//! `pad × (samples)`, i.e. on a grid δω = 2π/(M Δτ), many times finer than π/T_w. The bins are
//!
//! `Ĉ(t, ω_j) = ∫_{ω_j − dω/2}^{ω_j + dω/2} S(ω) dω`, ω_j = j dω (dω = 0.05π by default),
//!
//! summed over the fine grid with trapezoid end weights, so that the bins up to the Nyquist
//! frequency add up to C(0) = 1 exactly (the discrete identity Σ_j S_j δω = C(0) holds for
//! the zero-padded transform). Bins are reported up to `omega_max`.

use crate::engine::{Vec3, World};
use rustfft::{num_complex::Complex, FftPlanner};
use serde::{Deserialize, Serialize};

/// Highest bin centre a spectrum may ask for [rad/time].
pub(crate) const MAX_OMEGA: f64 = 1000.0;
/// Most bins of one spectrum.
pub(crate) const MAX_BINS: usize = 100_000;
/// Most points of one zero-padded transform (16 bytes each: 64 MiB; the default spectrum
/// needs 32 016).
pub(crate) const MAX_FFT_POINTS: usize = 4_194_304;

/// Taper of the correlation window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Taper {
    /// w(τ) = ½(1 + cos(πτ/T_w)).
    #[default]
    Hann,
    /// w(τ) = 1 (gives negative side-lobe bins).
    None,
}

/// Options of a replica spectrum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SpectrumOptions {
    /// Window T_w [time] (default 40: then π/T_w = 0.025π).
    #[schema(exclusive_minimum = 0.0, maximum = 10000.0)]
    pub window: f64,
    /// Bin width dω [rad/time] (default 0.05π).
    #[schema(exclusive_minimum = 0.0)]
    pub bin_width: f64,
    /// Sampling interval of the velocities [time] (default 0.02: Nyquist 50π).
    #[schema(exclusive_minimum = 0.0)]
    pub sample_dt: f64,
    /// Highest bin centre reported [rad/time] (default 8π).
    #[schema(exclusive_minimum = 0.0, maximum = 1000.0)]
    pub omega_max: f64,
    /// Zero-padding factor of the FFT (default 16).
    #[schema(minimum = 1, maximum = 256)]
    pub pad: usize,
    /// Taper (default hann).
    pub taper: Taper,
}

impl Default for SpectrumOptions {
    fn default() -> Self {
        Self {
            window: 40.0,
            bin_width: 0.05 * std::f64::consts::PI,
            sample_dt: 0.02,
            omega_max: 8.0 * std::f64::consts::PI,
            pad: 16,
            taper: Taper::Hann,
        }
    }
}

impl SpectrumOptions {
    /// Check the options; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.window) || self.window > 10_000.0 {
            return Err(format!(
                "window must be in (0, 10000] (got {})",
                self.window
            ));
        }
        if !ok(self.bin_width) || self.bin_width > self.omega_max {
            return Err(format!(
                "bin_width must be in (0, omega_max = {}] (got {})",
                self.omega_max,
                crate::measure::shown(self.bin_width)
            ));
        }
        if !ok(self.sample_dt) || self.sample_dt > self.window / 4.0 {
            return Err(format!(
                "sample_dt must be in (0, window/4] (got {})",
                self.sample_dt
            ));
        }
        if !ok(self.omega_max) || self.omega_max > MAX_OMEGA {
            return Err(format!(
                "omega_max must be in (0, {MAX_OMEGA}] (got {})",
                self.omega_max
            ));
        }
        if !(1..=256).contains(&self.pad) {
            return Err(format!("pad must be in [1, 256] (got {})", self.pad));
        }
        let bins = self.omega_max / self.bin_width;
        if bins > MAX_BINS as f64 {
            return Err(format!(
                "omega_max / bin_width = {bins:.0} bins, more than {MAX_BINS}"
            ));
        }
        let fft = (self.window / self.sample_dt + 1.0) * self.pad as f64;
        if fft > MAX_FFT_POINTS as f64 {
            return Err(format!(
                "window / sample_dt × pad = {fft:.0} transform points, more than {MAX_FFT_POINTS} \
                 (a budget of about {} MB)",
                MAX_FFT_POINTS * 16 / 1_000_000
            ));
        }
        Ok(())
    }
}

/// A binned spectrum Ĉ(t, ω_j).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Spectrum {
    /// Replica start time t [time].
    pub t: f64,
    /// Bin centres ω_j = j dω [rad/time].
    pub omega: Vec<f64>,
    /// Ĉ(t, ω_j): share of the modes' energy in each bin.
    #[schema(value_type = Vec<Option<f64>>)]
    pub c_hat: Vec<f64>,
    /// Sum of all bins up to the Nyquist frequency (≈ C(t,t) = 1).
    #[schema(nullable)]
    pub bin_sum: f64,
    /// Centre of the largest bin ω* [rad/time] (bin 0 excluded).
    #[schema(nullable)]
    pub omega_star: f64,
    /// Largest bin value.
    #[schema(nullable)]
    pub peak: f64,
    /// ω_AF from the replica's mean Lz [rad/time].
    pub omega_af: f64,
    /// The correlation C(τ) at the sample times (τ_k = k · sample_dt).
    #[schema(value_type = Vec<Option<f64>>)]
    pub correlation: Vec<f64>,
    /// Sampling interval of `correlation` [time].
    pub sample_dt: f64,
    /// Grain kinetic energy at t [k_m d²].
    #[schema(nullable)]
    pub kinetic_energy: f64,
}

impl Spectrum {
    /// Value of the bin containing ω.
    pub fn at(&self, omega: f64) -> f64 {
        let dw = self.omega.get(1).copied().unwrap_or(1.0);
        let j = (omega / dw).round() as usize;
        self.c_hat.get(j).copied().unwrap_or(0.0)
    }
}

/// The most frequent of `bins` (the modal ω* bin of a set of spectra; of equally frequent
/// bins the highest), or `None` for none.
pub(crate) fn modal_bin(bins: impl IntoIterator<Item = usize>) -> Option<usize> {
    let mut count = std::collections::BTreeMap::new();
    for j in bins {
        *count.entry(j).or_insert(0usize) += 1;
    }
    count.into_iter().max_by_key(|e| e.1).map(|e| e.0)
}

impl Spectrum {
    /// The bin of ω* (bin width from the bin centres).
    pub(crate) fn star_bin(&self) -> usize {
        let dw = self.omega.get(1).copied().unwrap_or(1.0);
        (self.omega_star / dw).round() as usize
    }
}

/// Bin a sampled correlation C(τ_k), k = 0..K (τ_K = T_w), into Ĉ(ω_j). See the module doc.
pub(crate) fn spectrum_of_correlation(
    c: &[f64],
    sample_dt: f64,
    opts: &SpectrumOptions,
) -> (Vec<f64>, Vec<f64>, f64) {
    let k_last = c.len().saturating_sub(1);
    let tw = k_last as f64 * sample_dt;
    let m = (c.len() * opts.pad).max(2).next_multiple_of(2);
    let mut buf: Vec<Complex<f64>> = vec![Complex::new(0.0, 0.0); m];
    for (k, &ck) in c.iter().enumerate() {
        let tau = k as f64 * sample_dt;
        let w = match opts.taper {
            Taper::Hann if tw > 0.0 => 0.5 * (1.0 + (std::f64::consts::PI * tau / tw).cos()),
            _ => 1.0,
        };
        let trap = if k == 0 || k == k_last { 0.5 } else { 1.0 };
        buf[k] = Complex::new(ck * w * trap, 0.0);
    }
    FftPlanner::new().plan_fft_forward(m).process(&mut buf);
    let d_omega = std::f64::consts::TAU / (m as f64 * sample_dt);
    let scale = 2.0 / std::f64::consts::PI * sample_dt;
    let nbins = ((opts.omega_max / opts.bin_width).floor() as usize) + 1;
    let mut bins = vec![0.0; nbins];
    let mut total = 0.0;
    for (j, z) in buf.iter().enumerate().take(m / 2 + 1) {
        let s = z.re * scale;
        let wj = if j == 0 || j == m / 2 { 0.5 } else { 1.0 };
        let contrib = s * wj * d_omega;
        total += contrib;
        let b = (j as f64 * d_omega / opts.bin_width).round() as usize;
        if b < nbins {
            bins[b] += contrib;
        }
    }
    let omega = (0..nbins).map(|j| j as f64 * opts.bin_width).collect();
    (omega, bins, total)
}

/// C(τ) from recorded velocity frames: frame 0 is v_i(t).
pub fn correlation(frames: &[Vec<Vec3>]) -> Vec<f64> {
    let Some(v0) = frames.first() else {
        return Vec::new();
    };
    let norm: f64 = v0.iter().map(|v| v.norm_squared()).sum();
    frames
        .iter()
        .map(|f| {
            if norm > 0.0 {
                f.iter().zip(v0).map(|(a, b)| a.dot(b)).sum::<f64>() / norm
            } else {
                0.0
            }
        })
        .collect()
}

/// Grain velocities of a world.
pub fn grain_velocities(w: &World) -> Vec<Vec3> {
    w.particles.vel[..w.n_grains].to_vec()
}

/// Run a replica of `world` (a copy; the original is untouched) with the drive stopped for the
/// window and return its spectrum. `progress(done, total)` is called as it goes.
pub fn replica_spectrum(
    world: &World,
    opts: &SpectrumOptions,
    progress: impl FnMut(u64, u64),
) -> Spectrum {
    let never = std::sync::atomic::AtomicBool::new(false);
    // without a cancel flag the replica always runs to its end
    replica_spectrum_unless(world, opts, progress, &never).unwrap_or_else(|| unreachable!())
}

/// [`replica_spectrum`] that gives up (`None`) as soon as `cancel` is set, checked at least
/// every [`CANCEL_STEPS`](crate::measure::CANCEL_STEPS) steps. Memory is that of one velocity frame and the correlation: C(τ_k) is accumulated as
/// the replica runs, with the same sums in the same order as [`correlation`] of the frames.
pub fn replica_spectrum_unless(
    world: &World,
    opts: &SpectrumOptions,
    mut progress: impl FnMut(u64, u64),
    cancel: &std::sync::atomic::AtomicBool,
) -> Option<Spectrum> {
    let mut replica = world.clone();
    replica.set_drive_velocity(0.0);
    let dt = replica.dt();
    let every = ((opts.sample_dt / dt).round() as u64).max(1);
    let n_samples = (opts.window / (every as f64 * dt)).round() as u64;
    let v0 = grain_velocities(&replica);
    let norm: f64 = v0.iter().map(|v| v.norm_squared()).sum();
    let c_of = |w: &World| {
        if norm > 0.0 {
            let v = &w.particles.vel[..w.n_grains];
            v.iter().zip(&v0).map(|(a, b)| a.dot(b)).sum::<f64>() / norm
        } else {
            0.0
        }
    };
    let mut c = Vec::with_capacity(n_samples as usize + 1);
    let mut stepper = crate::engine::Stepper::new(1);
    c.push(c_of(&replica));
    let ke = replica.grain_kinetic_energy();
    let mut lz_sum = replica.lz();
    for k in 0..n_samples {
        // replicas run side by side on their own pool: one thread each; a long sampling
        // interval is stepped in pieces so that a cancel is seen within CANCEL_STEPS steps
        let mut left = every;
        while left > 0 {
            let n = left.min(crate::measure::CANCEL_STEPS);
            stepper.step_n(&mut replica, n);
            left -= n;
            if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                return None;
            }
        }
        c.push(c_of(&replica));
        lz_sum += replica.lz();
        progress(k + 1, n_samples);
    }
    let sample_dt = every as f64 * dt;
    let (omega, c_hat, bin_sum) = spectrum_of_correlation(&c, sample_dt, opts);
    let (mut jstar, mut peak) = (1usize, f64::NEG_INFINITY);
    for (j, &v) in c_hat.iter().enumerate().skip(1) {
        if v > peak {
            peak = v;
            jstar = j;
        }
    }
    let lz = lz_sum / (n_samples + 1) as f64;
    Some(Spectrum {
        t: world.time(),
        omega_star: omega.get(jstar).copied().unwrap_or(0.0),
        peak,
        omega,
        c_hat,
        bin_sum,
        omega_af: world.omega_af_at(lz),
        correlation: c,
        sample_dt,
        kinetic_energy: ke,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn synthetic(tau_d: f64, taper: Taper) -> (Vec<f64>, Vec<f64>, f64) {
        let opts = SpectrumOptions {
            taper,
            ..Default::default()
        };
        let k = (opts.window / opts.sample_dt).round() as usize;
        let c: Vec<f64> = (0..=k)
            .map(|i| {
                let t = i as f64 * opts.sample_dt;
                (1.4 * PI * t).cos() * (-t / tau_d).exp()
            })
            .collect();
        spectrum_of_correlation(&c, opts.sample_dt, &opts)
    }

    /// SPEC's check: C = cos(1.4πτ) e^{−τ/τ_d}, T_w = 40: bins sum to 1.00 ± 0.01, the peak is
    /// in the 1.4π bin, heights ≈ 0.81, 0.53, 0.14 with the taper and ≈ 1.16, 0.65, 0.15
    /// without (SPEC quotes two digits: tolerance ±0.01 plus rounding).
    #[test]
    fn damped_cosine_matches_spec_numbers() {
        for (taper, expect) in [
            (Taper::Hann, [0.81, 0.53, 0.14]),
            (Taper::None, [1.16, 0.65, 0.15]),
        ] {
            for (tau_d, h) in [1000.0, 20.0, 3.0].into_iter().zip(expect) {
                let (omega, bins, total) = synthetic(tau_d, taper);
                let sum: f64 = bins.iter().sum();
                // bins reach 8π; the Nyquist total includes the far tail
                assert!(
                    (total - 1.0).abs() < 1e-9,
                    "{taper:?} τd={tau_d}: Nyquist total {total}"
                );
                assert!(
                    (sum - 1.0).abs() < 0.01,
                    "{taper:?} τd={tau_d}: bin sum {sum}"
                );
                let (jmax, vmax) = bins
                    .iter()
                    .enumerate()
                    .skip(1)
                    .fold((0, f64::MIN), |a, (j, &v)| if v > a.1 { (j, v) } else { a });
                assert!(
                    (omega[jmax] - 1.4 * PI).abs() < 1e-9,
                    "{taper:?} τd={tau_d}: peak at {}",
                    omega[jmax] / PI
                );
                assert!(
                    (vmax - h).abs() < 0.015,
                    "{taper:?} τd={tau_d}: height {vmax} vs {h}"
                );
            }
        }
    }

    /// C(t, t) = 1 and a constant velocity field gives C ≡ 1.
    /// The requests that once exhausted memory are refused, naming the field; the defaults
    /// pass.
    #[test]
    fn options_have_resource_budgets() {
        SpectrumOptions::default().validate().unwrap();
        let with = |f: &dyn Fn(&mut SpectrumOptions)| {
            let mut o = SpectrumOptions::default();
            f(&mut o);
            o.validate().unwrap_err()
        };
        let e = with(&|o| {
            o.window = 0.1;
            o.omega_max = 1e12;
            o.bin_width = 1.0;
        });
        assert!(e.contains("omega_max"), "{e}");
        assert!(with(&|o| o.bin_width = 1e-6).contains("bins"));
        let e = with(&|o| {
            o.window = 10_000.0;
            o.pad = 256;
        });
        assert!(e.contains("transform points"), "{e}");
    }

    #[test]
    fn correlation_is_normalised() {
        let v0 = vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(-1.0, 0.5, 0.0)];
        let v1: Vec<Vec3> = v0.iter().map(|v| -v * 0.5).collect();
        let c = correlation(&[v0.clone(), v0.clone(), v1]);
        assert_eq!(c[0], 1.0);
        assert!((c[1] - 1.0).abs() < 1e-15);
        assert!((c[2] + 0.5).abs() < 1e-15);
    }
}
