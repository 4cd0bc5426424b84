//! Grain-level measurements on a recorded window: positions (unwrapped), velocities and
//! force-bearing contact counts of every grain every Δt, recorded from a copy of the world.
//!
//! On a window: backbone/rattler classes ([`super::rattlers`]), trajectories relative to their
//! window mean, the principal axes of each grain's displacement covariance (its "ellipse",
//! with the angle of the major axis to z), per-grain position spectra Ĉ_{x_i}(ω) (a grain × ω
//! map), P(θ) and σ per frame ([`super::angles`]) and D²_min over the window
//! ([`super::d2min`]). Linear drift (the slow shear of the layer) is removed by a least-squares
//! line per coordinate before ellipses and spectra: over a few periods it is far larger than
//! the oscillation.

use super::angles::{angle_stats, AngleStats};
use super::rattlers::{contact_counts, RattlerClassifier, RattlerRule};
use crate::engine::{Vec3, World};
use nalgebra::{Matrix3, SymmetricEigen};
use rustfft::{num_complex::Complex, FftPlanner};
use serde::Serialize;

/// A recorded window.
#[derive(Debug, Clone)]
pub(crate) struct WindowRecord {
    /// Frame times [time].
    pub t: Vec<f64>,
    /// Unwrapped grain positions per frame [d].
    pub pos: Vec<Vec<Vec3>>,
    /// Grain velocities per frame [d/time].
    pub vel: Vec<Vec<Vec3>>,
    /// Force-bearing contact counts per frame.
    pub contacts: Vec<Vec<u32>>,
    /// Box lengths [d].
    pub lx: f64,
    pub ly: f64,
}

/// Advance `world` (pass a copy) for `duration`, recording every `every` [time].
pub(crate) fn record_window(
    world: &mut World,
    duration: f64,
    every: f64,
    mut progress: impl FnMut(usize, usize),
) -> WindowRecord {
    let dt = world.dt();
    let k = ((every / dt).round() as u64).max(1);
    let n = (duration / (k as f64 * dt)).round() as usize;
    let rule = RattlerRule::default();
    let mut rec = WindowRecord {
        t: Vec::with_capacity(n + 1),
        pos: Vec::with_capacity(n + 1),
        vel: Vec::with_capacity(n + 1),
        contacts: Vec::with_capacity(n + 1),
        lx: world.bx.lx,
        ly: world.bx.ly,
    };
    let push = |w: &World, rec: &mut WindowRecord| {
        rec.t.push(w.time());
        rec.pos
            .push((0..w.n_grains).map(|i| w.unwrapped(i)).collect());
        rec.vel.push(w.particles.vel[..w.n_grains].to_vec());
        rec.contacts.push(contact_counts(w, rule.min_overlap));
    };
    push(world, &mut rec);
    let mut stepper = crate::engine::Stepper::new(1);
    for f in 0..n {
        stepper.step_n(world, k);
        push(world, &mut rec);
        progress(f + 1, n);
    }
    rec
}

/// One grain's ellipse: principal axes of its displacement covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Ellipse {
    /// Grain index.
    pub grain: usize,
    /// Standard deviations along the three principal axes, largest first [d].
    pub axes: [f64; 3],
    /// Direction of the major axis (unit vector).
    pub major: [f64; 3],
    /// Angle between the major axis and z [deg]: 0 along z, 90 in the x–y plane.
    pub angle_to_z_deg: f64,
    /// Angle between the minor axis and z [deg] (the normal of the orbit's plane).
    pub normal_angle_to_z_deg: f64,
}

/// Remove the least-squares line a + b t from a series.
pub(crate) fn detrend(t: &[f64], x: &[f64]) -> Vec<f64> {
    let n = t.len() as f64;
    if t.len() < 2 {
        return x.iter().map(|_| 0.0).collect();
    }
    let tm = t.iter().sum::<f64>() / n;
    let xm = x.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (a, b) in t.iter().zip(x) {
        sxy += (a - tm) * (b - xm);
        sxx += (a - tm) * (a - tm);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    t.iter()
        .zip(x)
        .map(|(a, b)| b - xm - slope * (a - tm))
        .collect()
}

impl WindowRecord {
    /// Number of grains.
    pub fn n_grains(&self) -> usize {
        self.pos.first().map_or(0, |p| p.len())
    }

    /// Rattler flags from the window's contact counts.
    pub fn rattlers(&self, rule: RattlerRule) -> Vec<bool> {
        let mut c = RattlerClassifier::new(self.n_grains(), rule);
        for counts in &self.contacts {
            c.push_counts(counts);
        }
        c.rattlers()
    }

    /// Mean force-bearing contacts of each grain over the window.
    pub(crate) fn mean_contacts(&self) -> Vec<f64> {
        let n = self.n_grains();
        let mut m = vec![0.0; n];
        for c in &self.contacts {
            for (a, &b) in m.iter_mut().zip(c) {
                *a += b as f64;
            }
        }
        let f = self.contacts.len().max(1) as f64;
        m.iter_mut().for_each(|a| *a /= f);
        m
    }

    /// Mean translational kinetic energy of each grain over the window (unit mass) [k_m d²].
    pub(crate) fn mean_kinetic(&self) -> Vec<f64> {
        let n = self.n_grains();
        let mut k = vec![0.0; n];
        for v in &self.vel {
            for (a, b) in k.iter_mut().zip(v) {
                *a += 0.5 * b.norm_squared();
            }
        }
        let f = self.vel.len().max(1) as f64;
        k.iter_mut().for_each(|a| *a /= f);
        k
    }

    /// Trajectory of grain i relative to its window mean (not detrended) [d].
    pub(crate) fn relative_trajectory(&self, i: usize) -> Vec<Vec3> {
        let n = self.pos.len().max(1) as f64;
        let mean: Vec3 = self.pos.iter().map(|p| p[i]).sum::<Vec3>() / n;
        self.pos.iter().map(|p| p[i] - mean).collect()
    }

    /// Detrended displacement series of grain i (x, y, z each minus its least-squares line).
    pub(crate) fn detrended(&self, i: usize) -> [Vec<f64>; 3] {
        let c = |k: usize| -> Vec<f64> { self.pos.iter().map(|p| p[i][k]).collect() };
        [
            detrend(&self.t, &c(0)),
            detrend(&self.t, &c(1)),
            detrend(&self.t, &c(2)),
        ]
    }

    /// Ellipse of grain i from its detrended displacements.
    pub fn ellipse(&self, i: usize) -> Ellipse {
        let [x, y, z] = self.detrended(i);
        let n = x.len().max(1) as f64;
        let mut c = Matrix3::zeros();
        for k in 0..x.len() {
            let d = Vec3::new(x[k], y[k], z[k]);
            c += d * d.transpose();
        }
        c /= n;
        ellipse_of_covariance(i, &c)
    }

    /// Power spectrum of each grain's detrended x(t) (Hann window), normalised per grain to
    /// unit sum; returns (ω grid [rad/time], rows per grain).
    pub(crate) fn position_spectra(&self, component: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
        let m = self.t.len();
        if m < 4 {
            return (Vec::new(), Vec::new());
        }
        let dt = (self.t[m - 1] - self.t[0]) / (m - 1) as f64;
        let mut planner = FftPlanner::new();
        let fft = planner.plan_fft_forward(m);
        let nfreq = m / 2 + 1;
        let omega: Vec<f64> = (0..nfreq)
            .map(|k| std::f64::consts::TAU * k as f64 / (m as f64 * dt))
            .collect();
        let mut rows = Vec::with_capacity(self.n_grains());
        for i in 0..self.n_grains() {
            let series = self.detrended(i)[component].clone();
            let mut buf: Vec<Complex<f64>> = series
                .iter()
                .enumerate()
                .map(|(k, &v)| {
                    let w = 0.5 * (1.0 - (std::f64::consts::TAU * k as f64 / (m - 1) as f64).cos());
                    Complex::new(v * w, 0.0)
                })
                .collect();
            fft.process(&mut buf);
            let mut p: Vec<f64> = buf[..nfreq].iter().map(|z| z.norm_sqr()).collect();
            p[0] = 0.0;
            let s: f64 = p.iter().sum();
            if s > 0.0 {
                p.iter_mut().for_each(|v| *v /= s);
            }
            rows.push(p);
        }
        (omega, rows)
    }

    /// P(θ) and σ of the backbone grains at frame f.
    pub(crate) fn angles_at(&self, f: usize, rattler: &[bool], bins: usize) -> AngleStats {
        let v = &self.vel[f];
        angle_stats(
            (0..v.len())
                .filter(|&i| !rattler.get(i).copied().unwrap_or(false))
                .map(|i| &v[i]),
            bins,
        )
    }
}

/// Ellipse from a displacement covariance matrix.
pub(crate) fn ellipse_of_covariance(grain: usize, c: &Matrix3<f64>) -> Ellipse {
    let eig = SymmetricEigen::new(*c);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| {
        eig.eigenvalues[b]
            .partial_cmp(&eig.eigenvalues[a])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let axes = idx.map(|k| eig.eigenvalues[k].max(0.0).sqrt());
    let major = eig.eigenvectors.column(idx[0]).into_owned();
    let minor = eig.eigenvectors.column(idx[2]).into_owned();
    let ang = |v: &Vec3| v.z.abs().min(1.0).acos().to_degrees();
    Ellipse {
        grain,
        axes,
        major: [major.x, major.y, major.z],
        angle_to_z_deg: ang(&major),
        normal_angle_to_z_deg: ang(&minor),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic elliptic orbit in the plane spanned by x and z, tilted by 30° from x toward
    /// z, with semi-axes a = 2e-3, b = 0.5e-3 and a large drift: the principal standard
    /// deviations are a/√2 and b/√2 (those of a cos and a sin over whole periods), the third
    /// is 0, and the major axis makes 60° with z.
    #[test]
    fn ellipse_of_a_synthetic_tilted_orbit() {
        let (a, b, w) = (2e-3, 0.5e-3, 1.4 * std::f64::consts::PI);
        let tilt = 30f64.to_radians();
        let e1 = Vec3::new(tilt.cos(), 0.0, tilt.sin());
        let e2 = Vec3::new(-tilt.sin(), 0.0, tilt.cos());
        let period = std::f64::consts::TAU / w;
        let n = 4000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 5.0 * period / n as f64).collect();
        let pos: Vec<Vec<Vec3>> = t
            .iter()
            .map(|&s| {
                vec![
                    Vec3::new(5.0 + 0.01 * s, 2.0, 3.0)
                        + e1 * (a * (w * s).cos())
                        + e2 * (b * (w * s).sin()),
                ]
            })
            .collect();
        let rec = WindowRecord {
            vel: vec![vec![Vec3::zeros()]; n],
            contacts: vec![vec![4]; n],
            t,
            pos,
            lx: 20.0,
            ly: 5.0,
        };
        let e = rec.ellipse(0);
        // the drift fit over 5 periods leaves a residual of order a·(1/(ωT)) ≈ 3 % of a
        assert!((e.axes[0] - a / 2f64.sqrt()).abs() < 0.03 * a, "{e:?}");
        assert!((e.axes[1] - b / 2f64.sqrt()).abs() < 0.05 * a, "{e:?}");
        assert!(e.axes[2] < 1e-9, "{e:?}");
        assert!((e.angle_to_z_deg - 60.0).abs() < 2.0, "{e:?}");
        assert!(
            (e.normal_angle_to_z_deg - 90.0).abs() < 1e-6,
            "orbit plane contains z: {e:?}"
        );
        // position spectrum of x peaks at ω
        let (omega, rows) = rec.position_spectra(0);
        let (k, _) = rows[0]
            .iter()
            .enumerate()
            .fold((0, 0.0), |m, (k, &v)| if v > m.1 { (k, v) } else { m });
        assert!(
            (omega[k] - w).abs() < omega[1],
            "peak at {} vs {w}",
            omega[k]
        );
    }

    #[test]
    fn detrend_removes_a_line_exactly() {
        let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.1).collect();
        let x: Vec<f64> = t.iter().map(|s| 3.0 - 2.0 * s).collect();
        assert!(detrend(&t, &x).iter().all(|v| v.abs() < 1e-12));
    }
}
