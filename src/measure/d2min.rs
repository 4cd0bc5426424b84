//! D²_min of Falk & Langer (1998): the non-affine part of each grain's neighbourhood motion
//! over a lag.
//!
//! Neighbours of grain i are the grains within `cutoff` (default 1.4 d) of it in the
//! reference configuration, with the minimum image in x and y. With r⁰ the reference
//! separation (minimum image) and r = r⁰ + (u_j − u_i) the current one (u: unwrapped
//! displacements, so crossing a periodic edge changes nothing):
//! `X = Σ r r⁰ᵀ`, `Y = Σ r⁰ r⁰ᵀ`, `F = X Y⁻¹`, `D² = Σ |r − F r⁰|²`.
//! A grain whose neighbours do not span three dimensions (Y singular) has no D²_min (`None`).

use crate::engine::state::particles::PeriodicBox;
use crate::engine::Vec3;
use nalgebra::Matrix3;

/// Default neighbour cutoff [d].
pub(crate) const DEFAULT_CUTOFF: f64 = 1.4;

/// D²_min of every grain between reference positions `ref_pos` and current positions `cur_pos`
/// (both unwrapped or both wrapped consistently: only u = cur − ref and minimum-image
/// reference separations are used) [d²].
pub fn d2min(
    ref_pos: &[Vec3],
    cur_pos: &[Vec3],
    bx: &PeriodicBox,
    cutoff: f64,
) -> Vec<Option<f64>> {
    let n = ref_pos.len();
    let u: Vec<Vec3> = ref_pos.iter().zip(cur_pos).map(|(a, b)| b - a).collect();
    // neighbour search by cells in the reference configuration (brute force for small n)
    let cut2 = cutoff * cutoff;
    let cell = cutoff.max(1e-9);
    let (nx, ny) = (
        ((bx.lx / cell).floor() as i64).max(1),
        ((bx.ly / cell).floor() as i64).max(1),
    );
    let zmin = ref_pos.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let key = |p: &Vec3| -> (i64, i64, i64) {
        let x = p.x.rem_euclid(bx.lx);
        let y = p.y.rem_euclid(bx.ly);
        (
            ((x / bx.lx) * nx as f64) as i64 % nx,
            ((y / bx.ly) * ny as f64) as i64 % ny,
            ((p.z - zmin) / cell) as i64,
        )
    };
    let mut cells: std::collections::HashMap<(i64, i64, i64), Vec<usize>> = Default::default();
    for (i, p) in ref_pos.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i);
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let (cx, cy, cz) = key(&ref_pos[i]);
        let mut x = Matrix3::zeros();
        let mut y = Matrix3::zeros();
        let mut pairs: Vec<(Vec3, Vec3)> = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let k = ((cx + dx).rem_euclid(nx), (cy + dy).rem_euclid(ny), cz + dz);
                    let Some(list) = cells.get(&k) else { continue };
                    for &j in list {
                        if j == i || !seen.insert(j) {
                            continue;
                        }
                        let r0 = bx.min_image_any(ref_pos[j] - ref_pos[i]);
                        if r0.norm_squared() > cut2 {
                            continue;
                        }
                        let r = r0 + (u[j] - u[i]);
                        x += r * r0.transpose();
                        y += r0 * r0.transpose();
                        pairs.push((r, r0));
                    }
                }
            }
        }
        let value = y
            .try_inverse()
            .filter(|_| y.determinant().abs() > 1e-12)
            .map(|yi| {
                let f = x * yi;
                pairs
                    .iter()
                    .map(|(r, r0)| (r - f * r0).norm_squared())
                    .sum::<f64>()
            });
        out.push(value);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::state::rng::Rng;

    fn cubic_star(center: Vec3) -> Vec<Vec3> {
        let mut p = vec![center];
        for e in [
            Vec3::x(),
            -Vec3::x(),
            Vec3::y(),
            -Vec3::y(),
            Vec3::z(),
            -Vec3::z(),
        ] {
            p.push(center + e);
        }
        p
    }

    /// An affine deformation (shear plus stretch) gives D²_min = 0 for every grain with a
    /// full neighbourhood, also for a cluster that straddles the periodic x edge.
    #[test]
    fn affine_deformation_has_zero_d2min_even_across_the_edge() {
        let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
        let f = Matrix3::new(1.02, 0.0, 0.05, 0.01, 0.99, 0.0, 0.0, 0.0, 1.01);
        let mut rng = Rng::new(2);
        for center_x in [10.0, 0.2, 19.9] {
            let mut ref_pos = cubic_star(Vec3::new(center_x, 2.5, 5.0));
            for _ in 0..20 {
                ref_pos.push(Vec3::new(
                    center_x + rng.range(-1.0, 1.0),
                    2.5 + rng.range(-1.0, 1.0),
                    5.0 + rng.range(-1.0, 1.0),
                ));
            }
            let c0 = ref_pos[0];
            let cur: Vec<Vec3> = ref_pos
                .iter()
                .map(|p| c0 + f * (p - c0) + Vec3::new(0.3, 0.0, 0.0))
                .collect();
            // wrap the reference into the box, as a simulation stores it
            let wrapped: Vec<Vec3> = ref_pos
                .iter()
                .map(|p| Vec3::new(p.x.rem_euclid(20.0), p.y.rem_euclid(5.0), p.z))
                .collect();
            let cur_w: Vec<Vec3> = wrapped
                .iter()
                .zip(ref_pos.iter().zip(&cur))
                .map(|(w, (r, c))| w + (c - r))
                .collect();
            let d = d2min(&wrapped, &cur_w, &bx, 1.4);
            assert!(
                d[0].unwrap() < 1e-20,
                "centre at x = {center_x}: {:?}",
                d[0]
            );
        }
    }

    /// One of six neighbours at ±x, ±y, ±z displaced by δ ⊥ its bond: Y = 2I, F = I + δ x̂ᵀ/2,
    /// the residuals of the ±x neighbours are δ/2 each, so D²_min = |δ|²/2.
    #[test]
    fn one_displaced_neighbour_gives_half_its_squared_displacement() {
        let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
        let ref_pos = cubic_star(Vec3::new(10.0, 2.5, 5.0));
        let mut cur = ref_pos.clone();
        let d = 0.03;
        cur[1] += Vec3::new(0.0, d, 0.0);
        let v = d2min(&ref_pos, &cur, &bx, 1.4)[0].unwrap();
        assert!((v - d * d / 2.0).abs() < 1e-15, "{v} vs {}", d * d / 2.0);
    }
}
