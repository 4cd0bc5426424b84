//! The fault's seismogram: a plate's total normal force sampled at a fine cadence, carried
//! with its time base and unit (as a seismological trace is: data, start time, sampling
//! interval, unit), its running spectrogram, and the two figures that say whether the fault
//! sings, defined once here:
//!
//! - **song share** of a window: the fraction of the detrended power above [`SONG_FLOOR`]
//!   (0.15π) that lies within ±[`SONG_HALF_WIDTH`] (0.15π) of ω_ring;
//! - **song amplitude**: the rms of that band [in units of the load p Lx Ly].
//!
//! A window's power: the samples' least-squares line removed (creep and slow relaxation are
//! not song), a Hann taper, an FFT zero-padded to [`PAD`] times the window, one-sided, scaled so
//! that the power over all bins is the detrended signal's variance (Parseval, corrected for the
//! taper's mean square): a band's power is then the variance the band carries, and its square
//! root the band's rms.
//!
//! Units: time in sqrt(m/k_m), forces in k_m d, ω in rad per time unit.

use crate::engine::World;
use rustfft::{num_complex::Complex, FftPlanner};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The bottom plate's total normal force [k_m d]: what its spheres and its back face take
/// from the grains, compressive positive (≈ p Lx Ly at rest). The fault's seismometer.
pub fn bottom_normal_force(w: &World) -> f64 {
    -(w.loads.bottom_contact.z + w.loads.bottom_face)
}

/// The grains' total normal force on the top plate [k_m d], upwards positive.
pub fn top_normal_force(w: &World) -> f64 {
    w.loads.top_contact.z + w.loads.top_face
}

/// Lower edge of the power a song is a share of [rad/time]: 0.15π.
pub const SONG_FLOOR: f64 = 0.15 * PI;
/// Half width of the song band around ω_ring [rad/time]: 0.15π.
pub const SONG_HALF_WIDTH: f64 = 0.15 * PI;
/// Zero-padding factor of a window's FFT.
pub const PAD: usize = 4;
/// Largest number of samples in one spectrogram window (a bound on memory and time).
pub const MAX_WINDOW_SAMPLES: usize = 1 << 16;

/// A sampled signal with its time base: sample k is at `t0 + k dt`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Seismogram {
    /// Time of the first sample [time units].
    pub t0: f64,
    /// Sampling interval [time units].
    pub dt: f64,
    /// What the samples are in (e.g. "k_m d").
    pub unit: String,
    /// The samples.
    pub data: Vec<f64>,
}

/// The power of one window on its frequency grid.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowPower {
    /// Bin spacing [rad/time].
    pub d_omega: f64,
    /// Power per bin k (ω_k = k d_omega, k = 0 … M/2), summing to the detrended variance.
    pub power: Vec<f64>,
}

impl WindowPower {
    /// Power in ω ∈ [lo, hi] [signal unit²].
    pub fn band(&self, lo: f64, hi: f64) -> f64 {
        self.power
            .iter()
            .enumerate()
            .filter(|(k, _)| {
                let w = *k as f64 * self.d_omega;
                w >= lo && w <= hi
            })
            .map(|(_, p)| p)
            .sum()
    }

    /// Power above ω = lo.
    pub fn above(&self, lo: f64) -> f64 {
        self.band(lo, f64::INFINITY)
    }
}

/// Remove the least-squares line of `x` (sample spacing 1).
pub fn detrend(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let nf = n as f64;
    let tm = (nf - 1.0) / 2.0;
    let xm = x.iter().sum::<f64>() / nf;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, &v) in x.iter().enumerate() {
        let dt = k as f64 - tm;
        sxy += dt * (v - xm);
        sxx += dt * dt;
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    x.iter()
        .enumerate()
        .map(|(k, &v)| v - xm - slope * (k as f64 - tm))
        .collect()
}

/// The power of a window of samples spaced `dt` (see the module doc).
pub fn window_power(x: &[f64], dt: f64, planner: &mut FftPlanner<f64>) -> WindowPower {
    let n = x.len();
    let m = (n * PAD).max(2).next_multiple_of(2);
    if n < 4 {
        return WindowPower {
            d_omega: 2.0 * PI / (m as f64 * dt),
            power: vec![0.0; m / 2 + 1],
        };
    }
    let y = detrend(x);
    let w: Vec<f64> = (0..n)
        .map(|k| 0.5 * (1.0 - (2.0 * PI * (k as f64 + 0.5) / n as f64).cos()))
        .collect();
    let w2 = w.iter().map(|v| v * v).sum::<f64>() / n as f64;
    let mut buf: Vec<Complex<f64>> = vec![Complex::new(0.0, 0.0); m];
    for k in 0..n {
        buf[k] = Complex::new(y[k] * w[k], 0.0);
    }
    planner.plan_fft_forward(m).process(&mut buf);
    // Σ_k |X_k|² = m Σ_n |y_n w_n|²; the variance of y ≈ Σ|y w|² / (n w2)
    let scale = 1.0 / (m as f64 * n as f64 * w2);
    let power = (0..=m / 2)
        .map(|k| {
            let one_sided = if k == 0 || k == m / 2 { 1.0 } else { 2.0 };
            buf[k].norm_sqr() * scale * one_sided
        })
        .collect();
    WindowPower {
        d_omega: 2.0 * PI / (m as f64 * dt),
        power,
    }
}

/// The song figures of one window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Song {
    /// Centre time of the window [time units].
    pub t: f64,
    /// Share of the detrended power above 0.15π that lies within ±0.15π of ω_ring (NaN for a
    /// window without power above 0.15π).
    pub share: f64,
    /// rms of the band [in units of `load`].
    pub amplitude: f64,
}

/// The song figures of a power spectrum around `omega_ring`, the amplitude in units of `load`.
pub fn song_of(p: &WindowPower, omega_ring: f64, load: f64, t: f64) -> Song {
    let lo = (omega_ring - SONG_HALF_WIDTH).max(SONG_FLOOR);
    let band = p.band(lo, omega_ring + SONG_HALF_WIDTH);
    let above = p.above(SONG_FLOOR);
    Song {
        t,
        share: if above > 0.0 { band / above } else { f64::NAN },
        amplitude: band.sqrt() / load,
    }
}

/// A running spectrogram: windows of `window` time units every `hop`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Spectrogram {
    /// Centre time of each window [time units].
    pub t: Vec<f64>,
    /// The frequency grid [rad/time] (the windows' bins up to `omega_max`).
    pub omega: Vec<f64>,
    /// Power per window and bin [signal unit² per bin].
    pub power: Vec<Vec<f64>>,
    /// The song figures per window (around the ω_ring given).
    pub song: Vec<Song>,
    /// Window length and hop [time units].
    pub window: f64,
    /// Hop between windows [time units].
    pub hop: f64,
}

/// Spectrogram options, checked by [`spectrogram`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpectrogramOptions {
    /// Window length [time units] (default 10).
    pub window: f64,
    /// Hop [time units] (default 1).
    pub hop: f64,
    /// Highest ω kept [rad/time] (default 4π).
    pub omega_max: f64,
}

impl Default for SpectrogramOptions {
    fn default() -> Self {
        Self {
            window: 10.0,
            hop: 1.0,
            omega_max: 4.0 * PI,
        }
    }
}

/// The running spectrogram of `s` with the song figures around `omega_ring` (amplitudes in
/// units of `load`).
pub fn spectrogram(
    s: &Seismogram,
    opts: &SpectrogramOptions,
    omega_ring: f64,
    load: f64,
) -> Result<Spectrogram, String> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !(ok(s.dt) && ok(opts.window) && ok(opts.hop) && ok(opts.omega_max)) {
        return Err("spectrogram: dt, window, hop and omega_max must be finite and > 0".into());
    }
    if !(ok(omega_ring) && ok(load)) {
        return Err(format!(
            "spectrogram: ω_ring ({omega_ring}) and the load ({load}) must be finite and > 0"
        ));
    }
    let n = (opts.window / s.dt).round() as usize;
    if !(8..=MAX_WINDOW_SAMPLES).contains(&n) {
        return Err(format!(
            "spectrogram: a window of {n} samples is not in 8 … {MAX_WINDOW_SAMPLES}"
        ));
    }
    let hop = ((opts.hop / s.dt).round() as usize).max(1);
    let mut planner = FftPlanner::new();
    let (mut t, mut power, mut song) = (Vec::new(), Vec::new(), Vec::new());
    let mut omega = Vec::new();
    let mut start = 0;
    while start + n <= s.data.len() {
        let p = window_power(&s.data[start..start + n], s.dt, &mut planner);
        let centre = s.t0 + (start as f64 + (n - 1) as f64 / 2.0) * s.dt;
        let keep = ((opts.omega_max / p.d_omega).floor() as usize + 1).min(p.power.len());
        if omega.is_empty() {
            omega = (0..keep).map(|k| k as f64 * p.d_omega).collect();
        }
        song.push(song_of(&p, omega_ring, load, centre));
        power.push(p.power[..keep].to_vec());
        t.push(centre);
        start += hop;
    }
    Ok(Spectrogram {
        t,
        omega,
        power,
        song,
        window: opts.window,
        hop: opts.hop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test signal as a seismogram from t = 0.
    fn trace(dt: f64, data: Vec<f64>) -> Seismogram {
        Seismogram {
            t0: 0.0,
            dt,
            unit: "k_m d".into(),
            data,
        }
    }

    fn noise(n: usize, rms: f64, seed: u64) -> Vec<f64> {
        // xorshift64*, Box–Muller
        let mut x = seed | 1;
        let mut u = || {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            ((x.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| rms * (-2.0 * u().ln()).sqrt() * (2.0 * PI * u()).cos())
            .collect()
    }

    /// Parseval: a sinusoid of amplitude a has variance a²/2, and the band around it carries
    /// it. Over a window of 20 time units the Hann taper's main lobe is ±2·2π/20 = ±0.2π; the
    /// test takes ±0.45π, beyond which Hann's side lobes hold far less than 0.1 %.
    #[test]
    fn a_window_power_sums_to_the_variance() {
        let dt = 0.01;
        let x: Vec<f64> = (0..2000)
            .map(|k| 3.0 * (2.7 * k as f64 * dt).cos())
            .collect();
        let mut pl = FftPlanner::new();
        let p = window_power(&x, dt, &mut pl);
        let total: f64 = p.power.iter().sum();
        // the variance of 3 cos over 20 time units (8.6 periods) is 4.5 within 1 %; the
        // taper-corrected estimate agrees with it within 2 %
        assert!((total - 4.5).abs() < 0.09, "total power {total}");
        let band = p.band(2.7 - 0.45 * PI, 2.7 + 0.45 * PI);
        assert!(band / total > 0.999, "band share {}", band / total);
    }

    /// A damped sinusoid at ω_ring in noise sings: share near 1 while it rings, its amplitude
    /// the ring's rms.
    #[test]
    fn a_damped_sinusoid_in_noise_is_song() {
        let dt = 0.01;
        let w = 3.2;
        let n = 6000; // 60 time units
        let nz = noise(n, 0.02, 7);
        let x: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                100.0 + 1.0 * (-0.02 * t).exp() * (w * t).cos() + nz[k]
            })
            .collect();
        let s = trace(dt, x);
        let sg = spectrogram(&s, &SpectrogramOptions::default(), w, 100.0).unwrap();
        assert_eq!(sg.t.len(), 51);
        // a window of 10 time units resolves ω no finer than its Hann main lobe, ±2·2π/10 =
        // ±0.4π, wider than the band (±0.15π): a pure tone keeps about 80 % of its power in
        // the band. White noise of rms 0.02 spreads over 0 … π/dt = 314 rad/time, about
        // 0.3 % of its variance in the band, against the ring's ≥ 0.15 (amplitude ≥ 0.55 at
        // t = 50): the share stays above 0.75 and below the pure tone's 0.85
        for g in &sg.song {
            assert!(
                g.share > 0.75 && g.share < 0.85,
                "share {} at t = {}",
                g.share,
                g.t
            );
        }
        // the first window's band rms: the ring's rms (amplitude ≈ e^{−0.02·5} = 0.905 at the
        // window's centre, over √2) times the square root of the share the band holds, per
        // unit load 100; within 5 % (the decay over the window, the taper's weighting)
        let (a0, s0) = (sg.song[0].amplitude, sg.song[0].share);
        let want = s0.sqrt() * 0.905 / 2f64.sqrt() / 100.0;
        assert!(
            (a0 - want).abs() < 0.05 * want,
            "amplitude {a0}, expected {want}"
        );
        // and the amplitude decays as e^{−Γ t}: over 50 time units by e^{−1} within 10 %
        let ratio = sg.song[50].amplitude / sg.song[0].amplitude;
        assert!(
            (ratio - (-1.0f64).exp()).abs() < 0.04,
            "decay ratio {ratio}"
        );
    }

    /// A chirp through ω_ring sings only while it passes: the share is high in the windows
    /// whose mean frequency is within the band and low far from it.
    #[test]
    fn a_chirp_sings_only_near_the_ring() {
        let dt = 0.01;
        let n = 10_000; // 100 time units, ω from 1 to 9
        let x: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                (1.0 * t + 0.04 * t * t).sin()
            })
            .collect();
        let s = trace(dt, x);
        let w_ring = 5.0;
        let sg = spectrogram(&s, &SpectrogramOptions::default(), w_ring, 1.0).unwrap();
        for g in &sg.song {
            // the chirp's frequency at the window's centre; the window sweeps 0.8 rad/time:
            // with the band ±0.47 a window centred on the ring keeps most of its power, one
            // 2 rad/time away almost none
            let inst = 1.0 + 0.08 * g.t;
            if (inst - w_ring).abs() < 0.1 {
                assert!(g.share > 0.6, "share {} at ω {inst}", g.share);
            }
            if (inst - w_ring).abs() > 2.0 {
                assert!(g.share < 0.05, "share {} at ω {inst}", g.share);
            }
        }
    }

    /// Creep is not song: a linear drift with a slow exponential relaxation and a little
    /// noise gives a small share and an amplitude near the noise's in-band rms.
    #[test]
    fn a_creeping_drift_does_not_count_as_song() {
        let dt = 0.01;
        let n = 4000;
        let nz = noise(n, 1e-3, 11);
        let x: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                100.0 + 0.05 * t + 2.0 * (-t / 15.0).exp() + nz[k]
            })
            .collect();
        let s = trace(dt, x);
        let sg = spectrogram(&s, &SpectrogramOptions::default(), 3.2, 100.0).unwrap();
        for g in &sg.song {
            // the drift's curvature leaks below 0.15π only (detrended, the residual
            // curvature of e^{−t/15} over 10 time units is a slow bow); white noise puts
            // 0.3π / (π/dt − 0.15π) ≈ 0.3 % of its power in the band: the share stays
            // well below 0.05, the amplitude near 1e-3·√0.003/100 ≈ 5e-7
            assert!(g.share < 0.05, "share {} at t = {}", g.share, g.t);
            assert!(
                g.amplitude < 5e-6,
                "amplitude {} at t = {}",
                g.amplitude,
                g.t
            );
        }
    }

    #[test]
    fn bad_spectrogram_input_is_refused() {
        let s = Seismogram {
            t0: 0.0,
            dt: 0.01,
            unit: "".into(),
            data: vec![0.0; 100],
        };
        let o = SpectrogramOptions::default();
        assert!(spectrogram(&s, &o, f64::NAN, 1.0).is_err());
        assert!(spectrogram(&s, &o, 3.0, 0.0).is_err());
        assert!(spectrogram(&s, &SpectrogramOptions { window: 0.01, ..o }, 3.0, 1.0).is_err());
        assert!(spectrogram(&s, &SpectrogramOptions { window: 1e9, ..o }, 3.0, 1.0).is_err());
        assert!(spectrogram(&s, &SpectrogramOptions { hop: -1.0, ..o }, 3.0, 1.0).is_err());
        // a signal shorter than one window: no windows, no error
        assert!(spectrogram(&s, &o, 3.0, 1.0).unwrap().t.is_empty());
    }
}
