//! The fault's response at the perturbation's ω, measured on a recorded stretch of the
//! seismogram (the bottom plate's normal force): a lock-in over whole periods. Each period
//! k gives the complex amplitude a_k = (2/n) Σ (f − f̄_k) e^{−iωt} over its n samples
//! (absolute time t, so the periods' phases agree); the response is |ā|, the mean over the
//! last N periods, with the standard error √(Σ|a_k − ā|² / (N(N − 1))). Divided by the
//! perturbation's oscillating force (`measure::scan::oscillating_force`) it is the scan's
//! normal-stress gain: 1 for a load carried quasi-statically. The same lock-in on a stretch
//! without the perturbation is the floor: what the fault holds at ω by itself.

use serde::Serialize;

/// The lock-in over whole periods of one stretch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LockedIn {
    /// |ā| [the samples' unit].
    pub amplitude: f64,
    /// Its standard error (NaN with one period).
    pub se: f64,
    /// Periods used.
    pub periods: usize,
}

/// The lock-in at `omega` [rad/time] of the last at most `max_periods` whole periods of
/// `samples` ((t, f), evenly spaced, oldest first); none with less than one whole period.
pub fn lock_in_periods(samples: &[(f64, f64)], omega: f64, max_periods: usize) -> Option<LockedIn> {
    if samples.len() < 4 || !(omega.is_finite() && omega > 0.0) || max_periods == 0 {
        return None;
    }
    let dt = (samples[samples.len() - 1].0 - samples[0].0) / (samples.len() - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        return None;
    }
    let per = (std::f64::consts::TAU / omega / dt).round() as usize;
    if per < 4 {
        return None;
    }
    let whole = (samples.len() / per).min(max_periods);
    if whole == 0 {
        return None;
    }
    let from = samples.len() - whole * per;
    let a: Vec<(f64, f64)> = samples[from..]
        .chunks_exact(per)
        .map(|p| {
            let mean = p.iter().map(|s| s.1).sum::<f64>() / per as f64;
            let (re, im) = p.iter().fold((0.0, 0.0), |(re, im), &(t, f)| {
                let (s, c) = (omega * t).sin_cos();
                (re + (f - mean) * c, im - (f - mean) * s)
            });
            (2.0 * re / per as f64, 2.0 * im / per as f64)
        })
        .collect();
    let n = a.len() as f64;
    let (mr, mi) = a
        .iter()
        .fold((0.0, 0.0), |(r, i), &(x, y)| (r + x / n, i + y / n));
    let se = if a.len() > 1 {
        (a.iter()
            .map(|&(x, y)| (x - mr).powi(2) + (y - mi).powi(2))
            .sum::<f64>()
            / (n * (n - 1.0)))
            .sqrt()
    } else {
        f64::NAN
    };
    Some(LockedIn {
        amplitude: (mr * mr + mi * mi).sqrt(),
        se,
        periods: a.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line of amplitude 0.3 at ω = 1.1π on a load of 100 with a slow drift: the lock-in
    /// gives 0.3 to 1e-3 (the drift within a period leaks a little into the mean removal),
    /// over the whole periods asked for; a second line at 2ω does not leak into it.
    #[test]
    fn a_known_line_is_locked_in() {
        let w = 1.1 * std::f64::consts::PI;
        let dt = 0.01;
        let s: Vec<(f64, f64)> = (0..20_000)
            .map(|k| {
                let t = 3.7 + k as f64 * dt;
                (
                    t,
                    100.0 + 0.001 * t + 0.3 * (w * t + 0.4).cos() + 0.2 * (2.0 * w * t).sin(),
                )
            })
            .collect();
        let r = lock_in_periods(&s, w, 10).unwrap();
        assert_eq!(r.periods, 10);
        assert!((r.amplitude - 0.3).abs() < 1e-3, "{r:?}");
        // every period sees the same line: the spread over periods is rounding and leak
        assert!(r.se < 1e-3, "{r:?}");
        assert!(lock_in_periods(&s[..100], w, 10).is_none());
    }

    /// Noise of rms σ = 1 and no line: each component of ā has variance 2/(nN) for N periods
    /// of n samples, so |ā| is about √(π/(nN)) (a Rayleigh mean) — within a factor of 3 here
    /// — and falls with N; its standard error is of the same size.
    #[test]
    fn the_floor_of_noise_falls_with_the_periods() {
        let w = 3.0;
        let dt = 0.01;
        let mut state = 12345u64;
        let mut noise = || {
            // a sum of 12 uniforms, minus 6: about normal, σ = 1
            (0..12)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let s: Vec<(f64, f64)> = (0..50_000).map(|k| (k as f64 * dt, noise())).collect();
        let n = (std::f64::consts::TAU / w / dt).round();
        for periods in [4usize, 16] {
            let r = lock_in_periods(&s, w, periods).unwrap();
            // the mean |ā| of a complex normal of variance 2/(nN) per component (Rayleigh)
            let expect = (2.0 / (n * periods as f64)).sqrt() * (std::f64::consts::PI / 2.0).sqrt();
            assert!(
                r.amplitude < 3.0 * expect && r.amplitude > expect / 10.0,
                "{periods}: {r:?} vs {expect}"
            );
            assert!(
                r.se > expect / 3.0 && r.se < 3.0 * expect,
                "{periods}: {r:?}"
            );
        }
    }
}
