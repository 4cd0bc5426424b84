//! The song along the stick-slip cycle, conditioned on slips: samples of a figure (the
//! seismogram's song share or amplitude per window, a replica's Ĉ near ω_ring) binned by the
//! time to the next slip's start (−40 … 0) and by the time since the last slip's end (0 … +20),
//! in bins of 2 time units; each slip's samples in a bin averaged first, then the mean ± the
//! standard error over slips. Also the replicas' three velocity correlations: Eq. (2) as
//! written, each grain's own mean velocity over the window removed (its fluctuation: a creep
//! that Eq. (2) counts as a zero-frequency correlation is gone), and the z-components alone
//! (the normal direction, along which acoustic fluidization acts).

use crate::engine::{Stepper, Vec3, World};
use crate::measure::slips::Slip;
use crate::measure::spectral_figures::band_sum;
use crate::measure::spectrum::SpectrumOptions;
use crate::measure::spectrum::{correlation, grain_velocities, spectrum_of_correlation};
use serde::{Deserialize, Serialize};

/// The bins before a slip: t − t_start of the next slip in [−40, 0) [time units].
pub const BEFORE: (f64, f64) = (-40.0, 0.0);
/// The bins after a slip: t − t_end of the last slip in [0, 20) [time units].
pub const AFTER: (f64, f64) = (0.0, 20.0);
/// Bin width [time units].
pub const BIN: f64 = 2.0;
/// Most velocity samples (grains × frames) one replica may hold: 24 bytes each, 480 MB.
pub const MAX_FRAME_VALUES: usize = 20_000_000;

/// Which side of a slip a sample is binned on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// By the time to the next slip's start (negative).
    Before,
    /// By the time since the last slip's end.
    After,
}

/// One bin: its centre [time units], the slips with a sample in it, and the mean ± standard
/// error over those slips of their mean sample (NaN with fewer than one, resp. two, slips).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BinStat {
    /// Centre of the bin on the side's axis [time units].
    pub centre: f64,
    /// Slips contributing.
    pub slips: usize,
    /// Mean over slips.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub mean: f64,
    /// Standard error of that mean.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub se: f64,
}

/// Bin `samples` (time [time units], value) on `side` of `slips` (ascending, completed). A
/// sample is binned before slip k when it lies between slip k − 1's end and slip k's start,
/// after slip k when between slip k's end and slip k + 1's start (or the end of the data);
/// samples in a slip or outside the span are not counted; non-finite values are skipped.
pub fn conditioned(samples: &[(f64, f64)], slips: &[Slip], side: Side) -> Vec<BinStat> {
    let (lo, hi) = match side {
        Side::Before => BEFORE,
        Side::After => AFTER,
    };
    let nbins = ((hi - lo) / BIN).round() as usize;
    // per slip and bin: sum and count
    let mut acc = vec![vec![(0.0, 0usize); nbins]; slips.len()];
    for &(t, v) in samples {
        if !v.is_finite() {
            continue;
        }
        let (k, u) = match side {
            Side::Before => {
                let Some(k) = slips.iter().position(|s| s.t_start > t) else {
                    continue;
                };
                if k > 0 && t < slips[k - 1].t_end {
                    continue;
                }
                (k, t - slips[k].t_start)
            }
            Side::After => {
                let Some(k) = slips.iter().rposition(|s| s.t_end <= t) else {
                    continue;
                };
                if slips.get(k + 1).is_some_and(|n| t >= n.t_start) {
                    continue;
                }
                (k, t - slips[k].t_end)
            }
        };
        if u < lo || u >= hi {
            continue;
        }
        let b = (((u - lo) / BIN).floor() as usize).min(nbins - 1);
        acc[k][b].0 += v;
        acc[k][b].1 += 1;
    }
    (0..nbins)
        .map(|b| {
            let means: Vec<f64> = acc
                .iter()
                .filter(|row| row[b].1 > 0)
                .map(|row| row[b].0 / row[b].1 as f64)
                .collect();
            let n = means.len();
            let mean = if n > 0 {
                means.iter().sum::<f64>() / n as f64
            } else {
                f64::NAN
            };
            let se = if n > 1 {
                let var = means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
                (var / n as f64).sqrt()
            } else {
                f64::NAN
            };
            BinStat {
                centre: lo + (b as f64 + 0.5) * BIN,
                slips: n,
                mean,
                se,
            }
        })
        .collect()
}

/// The rate at which a figure decays after a slip: minus the least-squares slope of ln(mean)
/// against the bin centre over `bins` with a positive finite mean [1/time units] (an rms
/// amplitude ringing down at Γ decays at Γ); NaN with fewer than three such bins.
pub fn decay_rate(bins: &[BinStat]) -> f64 {
    let pts: Vec<(f64, f64)> = bins
        .iter()
        .filter(|b| b.mean.is_finite() && b.mean > 0.0)
        .map(|b| (b.centre, b.mean.ln()))
        .collect();
    if pts.len() < 3 {
        return f64::NAN;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    -sxy / sxx
}

/// The grains' motion at ω_ring, followed as the run goes: a lock-in amplifier per grain and
/// axis, z ← z + (dt/τ)(v e^{−iω_ring t} − z), whose |z| is half the amplitude of the
/// velocity's component within about 1/τ of ω_ring (a one-pole low-pass of the demodulated
/// signal). Its energy Σ_i m_i |z_i|² is the mean kinetic energy of the grains' motion at the
/// fault's frequency: the mode's energy without a mode (the normal modes spread a knock over
/// many modes, none holding more than a few per cent, so a projection on one is unstable).
#[derive(Debug, Clone)]
pub struct LockIn {
    omega: f64,
    tau: f64,
    z: Vec<[(f64, f64); 3]>,
}

impl LockIn {
    /// Follow `n_grains` at `omega` [rad/time] with the time constant `tau` [time units].
    pub fn new(n_grains: usize, omega: f64, tau: f64) -> Self {
        Self {
            omega,
            tau,
            z: vec![[(0.0, 0.0); 3]; n_grains],
        }
    }

    /// Feed the velocities `v` [d/time] at time `t`, `dt` after the last.
    pub fn push(&mut self, t: f64, dt: f64, v: &[Vec3]) {
        let a = (dt / self.tau).min(1.0);
        let (s, c) = (self.omega * t).sin_cos();
        for (z, v) in self.z.iter_mut().zip(v) {
            for (k, zk) in z.iter_mut().enumerate() {
                // v e^{−iωt} = v cos ωt − i v sin ωt
                zk.0 += a * (v[k] * c - zk.0);
                zk.1 += a * (-v[k] * s - zk.1);
            }
        }
    }

    /// The mean kinetic energy at ω_ring of the grains with `mass` [k_m d²]: Σ m_i |z_i|² over
    /// grains and axes (a velocity A cos ωt has |z| = A/2 and mean kinetic energy m A²/4).
    pub fn energy(&self, mass: &[f64]) -> f64 {
        self.z
            .iter()
            .zip(mass)
            .map(|(z, m)| m * z.iter().map(|(re, im)| re * re + im * im).sum::<f64>())
            .sum()
    }
}

/// A replica's weight near ω_ring (Σ Ĉ within 0.1π) under the three correlations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReplicaVariants {
    /// Replica start time [time units].
    pub t: f64,
    /// Eq. (2) as written.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub eq2: f64,
    /// Each grain's mean velocity over the window removed.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub fluctuation: f64,
    /// The z-components alone.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub z_only: f64,
}

/// Check that a replica of `n_grains` under `opts` fits [`MAX_FRAME_VALUES`].
pub fn check_replica_budget(n_grains: usize, opts: &SpectrumOptions) -> Result<(), String> {
    opts.validate()?;
    let frames = (opts.window / opts.sample_dt).round() as usize + 1;
    if frames.saturating_mul(n_grains) > MAX_FRAME_VALUES {
        return Err(format!(
            "a replica of {n_grains} grains over window / sample_dt = {frames} frames holds more \
             than {MAX_FRAME_VALUES} velocities (480 MB): shorten the window or sample less often"
        ));
    }
    Ok(())
}

/// Run a replica of `world` (a copy, drive stopped, as Eq. (2)'s) for the window, keep its
/// grains' velocity frames, and return the three correlations' weights near `omega_ring`.
/// Eq. (2)'s is the same number [`replica_spectrum`](crate::measure::spectrum::replica_spectrum)
/// gives (the same sums in the same order).
pub fn replica_variants(world: &World, opts: &SpectrumOptions, omega_ring: f64) -> ReplicaVariants {
    let mut replica = world.clone();
    replica.set_drive_velocity(0.0);
    let dt = replica.dt();
    let every = ((opts.sample_dt / dt).round() as u64).max(1);
    let n_samples = (opts.window / (every as f64 * dt)).round() as usize;
    let mut frames: Vec<Vec<Vec3>> = Vec::with_capacity(n_samples + 1);
    frames.push(grain_velocities(&replica));
    let mut stepper = Stepper::new(1);
    for _ in 0..n_samples {
        stepper.step_n(&mut replica, every);
        frames.push(grain_velocities(&replica));
    }
    variants_of_frames(world.time(), &frames, every as f64 * dt, opts, omega_ring)
}

/// The three correlations' weights near `omega_ring` of velocity frames `frames[k][i]` (grain
/// i at τ_k = k `sample_dt`) of a replica started at `t`.
pub(crate) fn variants_of_frames(
    t: f64,
    frames: &[Vec<Vec3>],
    sample_dt: f64,
    opts: &SpectrumOptions,
    omega_ring: f64,
) -> ReplicaVariants {
    let near = |c: &[f64]| {
        let (omega, c_hat, _) = spectrum_of_correlation(c, sample_dt, opts);
        band_sum(&omega, &c_hat, omega_ring)
    };
    let eq2 = near(&correlation(frames));
    let n = frames.first().map_or(0, Vec::len);
    let k = frames.len().max(1) as f64;
    let mut mean = vec![Vec3::zeros(); n];
    for f in frames {
        for (m, v) in mean.iter_mut().zip(f) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= k);
    let fluct: Vec<Vec<Vec3>> = frames
        .iter()
        .map(|f| f.iter().zip(&mean).map(|(v, m)| v - m).collect())
        .collect();
    let fluctuation = near(&correlation(&fluct));
    drop(fluct);
    let z: Vec<Vec<Vec3>> = frames
        .iter()
        .map(|f| f.iter().map(|v| Vec3::new(0.0, 0.0, v.z)).collect())
        .collect();
    let z_only = near(&correlation(&z));
    ReplicaVariants {
        t,
        eq2,
        fluctuation,
        z_only,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn slip(a: f64, b: f64) -> Slip {
        crate::measure::slips::slip_between(a, b)
    }

    #[test]
    fn samples_bin_by_the_time_to_and_since_their_own_slips() {
        // slips at 100–104 and 160–163; a sample every 0.5 whose value is its time to the next
        // slip's start (before) and its time since the last slip's end (after): each bin's
        // mean is then the mean of its own axis over the bin, i.e. its centre (the samples lie
        // evenly in it), whatever slip they belong to
        let slips = [slip(100.0, 104.0), slip(160.0, 163.0)];
        let ts: Vec<f64> = (0..440).map(|k| k as f64 * 0.5).collect();
        let to_next: Vec<(f64, f64)> = ts
            .iter()
            .filter_map(|&t| {
                slips
                    .iter()
                    .find(|s| s.t_start > t)
                    .map(|s| (t, t - s.t_start))
            })
            .collect();
        let before = conditioned(&to_next, &slips, Side::Before);
        assert_eq!(before.len(), 20);
        for b in &before {
            // samples at centre − 1, −0.5, 0, +0.5: their mean is centre − 0.25
            assert!((b.mean - (b.centre - 0.25)).abs() < 1e-12, "{b:?}");
        }
        // slip 1's stick phase is 104 … 160 (56 long: all of −40 … 0), slip 0's 0 … 100
        assert!(before.iter().all(|b| b.slips == 2));
        // two slips with the same value: no spread
        assert!(before.iter().all(|b| b.se.abs() < 1e-12));
        let since: Vec<(f64, f64)> = ts
            .iter()
            .filter_map(|&t| {
                slips
                    .iter()
                    .rev()
                    .find(|s| s.t_end <= t)
                    .map(|s| (t, t - s.t_end))
            })
            .collect();
        let after = conditioned(&since, &slips, Side::After);
        assert_eq!(after.len(), 10);
        for b in &after {
            assert!((b.mean - (b.centre - 0.25)).abs() < 1e-12, "{b:?}");
            assert_eq!(b.slips, 2);
        }
        // a sample inside a slip counts nowhere; one before the first slip's stick phase is
        // binned before it only if within 40
        let inside = conditioned(&[(102.0, 1.0)], &slips, Side::Before);
        assert!(inside.iter().all(|b| b.slips == 0));
        let inside = conditioned(&[(102.0, 1.0)], &slips, Side::After);
        assert!(inside.iter().all(|b| b.slips == 0));
        // the standard error over slips: values 1 and 3 in one bin → mean 2, se 1
        let two = conditioned(&[(90.5, 1.0), (150.5, 3.0)], &slips, Side::Before);
        let b = two.iter().find(|b| b.slips > 0).unwrap();
        assert_eq!(b.centre, -9.0);
        assert!(
            (b.mean - 2.0).abs() < 1e-12 && (b.se - 1.0).abs() < 1e-12,
            "{b:?}"
        );
    }

    #[test]
    fn a_ring_after_slips_decays_at_its_rate() {
        // an amplitude A e^{−Γ t} after each slip, Γ = 0.15: the bins' means are A e^{−Γ t}
        // averaged over a bin of 2, a constant factor per bin, so the slope is exactly −Γ
        let slips = [slip(100.0, 104.0), slip(160.0, 163.0)];
        let mut samples = Vec::new();
        for s in &slips {
            for k in 0..400 {
                // half a step off the bin edges, so no rounding moves a sample across one
                let u = (k as f64 + 0.5) * 0.05;
                samples.push((s.t_end + u, 0.02 * (-0.15 * u).exp()));
            }
        }
        let after = conditioned(&samples, &slips, Side::After);
        assert!(
            (decay_rate(&after) - 0.15).abs() < 1e-9,
            "{}",
            decay_rate(&after)
        );
        assert!(decay_rate(&after[..2]).is_nan());
    }

    #[test]
    fn a_creep_hides_the_line_from_eq2_but_not_from_its_fluctuation() {
        // 50 grains creeping along x at 0.1 (each its own speed) and oscillating along z at
        // ω = 1.1π with amplitude 0.01 (in phase or in antiphase, so that every correlation's
        // oscillating part is a pure cos ωτ), window 20 sampled every 0.02: Eq. (2)'s C(τ) is the
        // creep's constant plus 1 % of cos ωτ, so at most ~1 % of Ĉ lies near ω; removing each
        // grain's mean over the window (the mean of cos over 22π is 0) or taking z alone
        // leaves cos ωτ, whose Hann-tapered transform over 20 has its main lobe within
        // ±2π/20 = ±0.1π of ω: the band (bins within 0.1π, each 0.05π wide) holds nearly
        // all of it, up to the side lobes' few per mille
        let (w, dt) = (1.1 * PI, 0.02);
        let opts = SpectrumOptions {
            window: 20.0,
            ..Default::default()
        };
        let frames: Vec<Vec<Vec3>> = (0..=1000)
            .map(|k| {
                let t = k as f64 * dt;
                (0..50)
                    .map(|i| {
                        let phase = (i % 2) as f64 * PI;
                        Vec3::new(
                            0.1 * (1.0 + 0.01 * i as f64),
                            0.0,
                            0.01 * (w * t + phase).cos(),
                        )
                    })
                    .collect()
            })
            .collect();
        let v = variants_of_frames(0.0, &frames, dt, &opts, w);
        assert!(v.eq2 < 0.02, "{v:?}");
        assert!(v.fluctuation > 0.95, "{v:?}");
        assert!(v.z_only > 0.95, "{v:?}");
        // far from the line, nothing
        let off = variants_of_frames(0.0, &frames, dt, &opts, 2.5 * PI);
        assert!(
            off.fluctuation.abs() < 0.01 && off.z_only.abs() < 0.01,
            "{off:?}"
        );
    }

    #[test]
    fn eq2_from_kept_frames_is_the_replica_spectrum_s() {
        // two code paths to Eq. (2): the replica spectrum accumulates C(τ) as it runs, the
        // variants keep the frames and correlate them afterwards; the same sums in the same
        // order must give the same bits
        let world = crate::engine::io::shipped::default_world().unwrap();
        let opts = SpectrumOptions {
            window: 2.0,
            ..Default::default()
        };
        let ring = 1.1 * PI;
        let v = replica_variants(&world, &opts, ring);
        let s = crate::measure::spectrum::replica_spectrum(&world, &opts, |_, _| {});
        assert_eq!(v.eq2, band_sum(&s.omega, &s.c_hat, ring));
        assert_eq!(v.t, world.time());
        assert!(v.fluctuation.is_finite() && v.z_only.is_finite());
    }

    #[test]
    fn the_lock_in_hears_its_frequency_and_not_another() {
        // one grain moving along x at 0.02 cos(1.1π t) and along y at 0.02 cos(2.2π t), mass
        // 2: after 10 time constants the x lock-in holds |z| = 0.01 (the one-pole filter's
        // transient e^{−10} gone; its ripple at 2ω is a/(2ω τ) ≈ 2 % of it, averaged out over
        // a period below), the y one only the filter's leak of a line 1.1π away: |H| =
        // 1/|1 + iΔω τ| ≈ 1/(3.46 · 5) ≈ 6 % of its 0.01
        let (w, dt, tau) = (1.1 * PI, 0.01, 5.0);
        let mut l = LockIn::new(1, w, tau);
        let mut samples = Vec::new();
        for k in 0..20_000 {
            let t = k as f64 * dt;
            l.push(
                t,
                dt,
                &[Vec3::new(
                    0.02 * (w * t).cos(),
                    0.02 * (2.0 * w * t).cos(),
                    0.0,
                )],
            );
            if k >= 18_000 {
                samples.push(l.z[0]);
            }
        }
        let mean_abs = |axis: usize| {
            samples
                .iter()
                .map(|z| (z[axis].0.powi(2) + z[axis].1.powi(2)).sqrt())
                .sum::<f64>()
                / samples.len() as f64
        };
        assert!((mean_abs(0) - 0.01).abs() < 2e-4, "x: {}", mean_abs(0));
        assert!(mean_abs(1) < 0.1 * 0.01, "y: {}", mean_abs(1));
        // the energy at the last instant: m · |z|² summed over axes ≈ 2 · 1e-4 (x), give or
        // take the x ripple's ±2 · 2.9 % and the y leak's < 1 %
        let e = l.energy(&[2.0]);
        assert!((e - 2e-4).abs() < 0.08 * 2e-4, "{e}");
    }
}
