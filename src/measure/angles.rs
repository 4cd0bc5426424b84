//! Orientation of grain velocities: θ_i = arccos(|v_z|/|v|) ∈ [0°, 90°] (0° along z, 90° in
//! the x–y plane), its histogram P(θ), the paper's σ(t) = ⟨θ²⟩ − ⟨θ⟩² and the true standard
//! deviation sqrt(σ). Degrees throughout.

use crate::engine::Vec3;
use serde::{Deserialize, Serialize};

/// θ of one velocity [degrees]; `None` for a zero velocity.
pub(crate) fn theta_deg(v: &Vec3) -> Option<f64> {
    let n = v.norm();
    if n > 0.0 && n.is_finite() {
        Some((v.z.abs() / n).clamp(0.0, 1.0).acos().to_degrees())
    } else {
        None
    }
}

/// P(θ) and the moments of θ over a set of grains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AngleStats {
    /// Bin edges start at 0° with width `bin_deg`.
    pub bin_deg: f64,
    /// Probability density per degree in each bin (integrates to 1 over [0°, 90°]).
    #[schema(value_type = Vec<Option<f64>>)]
    pub p_theta: Vec<f64>,
    /// Mean θ [deg].
    #[schema(nullable)]
    pub mean: f64,
    /// The paper's σ = ⟨θ²⟩ − ⟨θ⟩² [deg²] (a variance, which the paper calls the standard deviation).
    #[schema(nullable)]
    pub sigma: f64,
    /// The true standard deviation sqrt(⟨θ²⟩ − ⟨θ⟩²) [deg].
    #[schema(nullable)]
    pub std_dev: f64,
    /// Grains counted.
    pub count: usize,
}

impl AngleStats {
    /// The P(θ) bins as one space-separated CSV field.
    pub(crate) fn p_theta_field(&self) -> String {
        self.p_theta
            .iter()
            .map(|v| format!("{v:.5}"))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// Angle statistics of the velocities, with `bins` bins over [0°, 90°].
pub(crate) fn angle_stats<'a>(
    velocities: impl IntoIterator<Item = &'a Vec3>,
    bins: usize,
) -> AngleStats {
    let bins = bins.max(1);
    let bin_deg = 90.0 / bins as f64;
    let mut hist = vec![0usize; bins];
    let (mut s1, mut s2, mut n) = (0.0, 0.0, 0usize);
    for v in velocities {
        if let Some(t) = theta_deg(v) {
            let b = ((t / bin_deg) as usize).min(bins - 1);
            hist[b] += 1;
            s1 += t;
            s2 += t * t;
            n += 1;
        }
    }
    let nf = n.max(1) as f64;
    let mean = s1 / nf;
    let sigma = (s2 / nf - mean * mean).max(0.0);
    AngleStats {
        bin_deg,
        p_theta: hist.iter().map(|&h| h as f64 / (nf * bin_deg)).collect(),
        mean,
        sigma,
        std_dev: sigma.sqrt(),
        count: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::state::rng::Rng;

    #[test]
    fn in_plane_velocities_give_ninety_degrees() {
        let v: Vec<Vec3> = (0..100)
            .map(|k| Vec3::new((k as f64).cos(), (k as f64).sin(), 0.0))
            .collect();
        let s = angle_stats(&v, 18);
        assert!((s.mean - 90.0).abs() < 1e-9);
        assert!(s.sigma < 1e-9);
        assert!((s.p_theta[17] * 5.0 - 1.0).abs() < 1e-12);
        assert_eq!(theta_deg(&Vec3::new(0.0, 0.0, -2.0)), Some(0.0));
    }

    /// Isotropic velocities: cos θ = |v_z|/|v| is uniform on [0, 1], so P(θ) = sin θ (per
    /// radian); with 200 000 samples each 5° bin is within a few standard errors (≈1 %).
    /// Moments: ⟨θ⟩ = 1 rad = 57.2958°, ⟨θ²⟩ = π − 2 rad², σ = π − 3 rad².
    #[test]
    fn isotropic_velocities_follow_the_sine_law() {
        let mut rng = Rng::new(4);
        let v: Vec<Vec3> = (0..200_000)
            .map(|_| Vec3::new(rng.normal(), rng.normal(), rng.normal()))
            .collect();
        let s = angle_stats(&v, 18);
        for (b, p) in s.p_theta.iter().enumerate() {
            let (a, c) = (
                (b as f64 * 5.0).to_radians(),
                ((b + 1) as f64 * 5.0).to_radians(),
            );
            let expect = (a.cos() - c.cos()) / 5.0; // per degree
            assert!(
                (p - expect).abs() < 0.04 * expect + 2e-4,
                "bin {b}: {p} vs {expect}"
            );
        }
        assert!((s.mean - 1f64.to_degrees()).abs() < 0.2, "mean {}", s.mean);
        let sigma = (std::f64::consts::PI - 3.0) * 1f64.to_degrees().powi(2);
        assert!(
            (s.sigma - sigma).abs() < 0.01 * sigma,
            "σ {} vs {sigma}",
            s.sigma
        );
        assert!((s.std_dev - sigma.sqrt()).abs() < 0.01 * sigma.sqrt());
    }
}
