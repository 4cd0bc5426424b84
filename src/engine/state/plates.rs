//! The plates and their loading: the top plate as one rigid body (translation only), the
//! fixed bottom plate, the flat frictionless back faces behind both, the drive spring and the
//! confining pressure with its periodic perturbation.
//!
//! Pure data plus small formulas; the world applies them in its force pass.

use crate::engine::state::config::{PerturbationForm, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::state::particles::Vec3;

/// The top plate: a rigid body of mass M translating in x, y, z.
#[derive(Debug, Clone, PartialEq)]
pub struct TopPlate {
    /// Centre of mass [d]; x is unwrapped (it grows with the drive).
    pub pos: Vec3,
    /// Velocity [d/time].
    pub vel: Vec3,
    /// Total force at the current positions (contacts, back face, spring, load) [k_m d].
    pub force: Vec3,
    /// Mass M [m].
    pub mass: f64,
    /// Offsets of its spheres from the centre of mass [d].
    pub offsets: Vec<Vec3>,
    /// Height of the top back face above the centre of mass [d].
    pub face_offset: f64,
    /// Hold y fixed.
    pub y_fixed: bool,
}

impl TopPlate {
    /// Height of the top back face [d].
    pub fn face_z(&self) -> f64 {
        self.pos.z + self.face_offset
    }
}

/// The fixed bottom plate's derived heights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BottomPlate {
    /// Mean height of its spheres [d] (Lz is measured from here).
    pub mean_z: f64,
    /// Height of its back face [d].
    pub face_z: f64,
}

/// The drive spring: stiffness k and far end (tether) at x_anchor + V (t − t_anchor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Spring stiffness [k_m].
    pub spring_k: f64,
    /// Tether velocity V [d/time].
    pub velocity: f64,
    /// Tether position at `anchor_t` [d].
    pub anchor_x: f64,
    /// Time at which the tether was at `anchor_x` [time].
    pub anchor_t: f64,
}

impl Drive {
    /// Tether position X_drive(t) [d].
    pub fn tether_x(&self, t: f64) -> f64 {
        self.anchor_x + self.velocity * (t - self.anchor_t)
    }
    /// Spring force on the plate along +x, k (X_drive(t) − x) [k_m d].
    pub fn spring_force(&self, t: f64, x_plate: f64) -> f64 {
        self.spring_k * (self.tether_x(t) - x_plate)
    }
    /// Change stiffness and velocity at time t, with the tether placed so that the spring
    /// force stays continuous.
    pub(crate) fn hand_over(&mut self, t: f64, x_plate: f64, spring_k: f64, velocity: f64) {
        let f = self.spring_force(t, x_plate);
        self.anchor_x = if spring_k > 0.0 {
            x_plate + f / spring_k
        } else {
            self.tether_x(t)
        };
        self.anchor_t = t;
        self.spring_k = spring_k;
        self.velocity = velocity;
    }
    /// Stop (V = 0) or restart the tether at time t without moving it.
    pub(crate) fn set_velocity(&mut self, t: f64, velocity: f64) {
        self.anchor_x = self.tether_x(t);
        self.anchor_t = t;
        self.velocity = velocity;
    }
}

/// Periodic pressure perturbation with ramped amplitudes and a continuous phase.
///
/// p(t) = p₀ (1 + a_sin(t) sin φ + a_comp(t) (1 − cos φ)/2), φ̇ = ω. Each form's amplitude
/// moves linearly towards its target over the ramp time, so switching on, off, changing the
/// amplitude or the form never makes p jump; changing ω keeps φ continuous.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Angular frequency ω [rad/time].
    pub omega: f64,
    /// Phase φ [rad], kept in [0, 2π).
    pub phase: f64,
    /// Current amplitude of the sin form.
    pub amp_sin: f64,
    /// Current amplitude of the compressive form.
    pub amp_comp: f64,
    /// Target amplitude of the sin form.
    pub target_sin: f64,
    /// Target amplitude of the compressive form.
    pub target_comp: f64,
    /// Ramp time for amplitude changes [time].
    pub ramp_time: f64,
    /// Amplitude change per unit time of each form, set when a target changes.
    pub rate_sin: f64,
    /// See `rate_sin`.
    pub rate_comp: f64,
}

impl Perturbation {
    /// Off, with ω = `omega`.
    pub fn off(omega: f64, ramp_time: f64) -> Self {
        Self {
            omega,
            phase: 0.0,
            amp_sin: 0.0,
            amp_comp: 0.0,
            target_sin: 0.0,
            target_comp: 0.0,
            ramp_time,
            rate_sin: 0.0,
            rate_comp: 0.0,
        }
    }

    /// True if any amplitude is (or is ramping) non-zero.
    pub(crate) fn is_active(&self) -> bool {
        self.amp_sin != 0.0
            || self.amp_comp != 0.0
            || self.target_sin != 0.0
            || self.target_comp != 0.0
    }

    /// The target form and amplitude (the form with the non-zero target), if on.
    pub fn target(&self) -> Option<(PerturbationForm, f64)> {
        if self.target_comp > 0.0 {
            Some((PerturbationForm::Compressive, self.target_comp))
        } else if self.target_sin > 0.0 {
            Some((PerturbationForm::Sin, self.target_sin))
        } else {
            None
        }
    }

    /// Set the target form, amplitude and frequency. Amplitude must be in [0, 0.2].
    pub fn set(
        &mut self,
        form: PerturbationForm,
        amplitude: f64,
        omega: f64,
    ) -> Result<(), String> {
        if !(0.0..=MAX_PERTURBATION_AMPLITUDE).contains(&amplitude) || !amplitude.is_finite() {
            return Err(format!(
                "amplitude must be in [0, {MAX_PERTURBATION_AMPLITUDE}] (got {amplitude})"
            ));
        }
        if !(omega.is_finite() && omega > 0.0) {
            return Err(format!("omega must be a finite number > 0 (got {omega})"));
        }
        self.omega = omega;
        let (ts, tc) = match form {
            PerturbationForm::Sin => (amplitude, 0.0),
            PerturbationForm::Compressive => (0.0, amplitude),
        };
        self.retarget(ts, tc);
        Ok(())
    }

    /// Ramp both forms to zero.
    pub(crate) fn switch_off(&mut self) {
        self.retarget(0.0, 0.0);
    }

    fn retarget(&mut self, ts: f64, tc: f64) {
        self.target_sin = ts;
        self.target_comp = tc;
        let rt = self.ramp_time;
        self.rate_sin = if rt > 0.0 {
            (ts - self.amp_sin).abs() / rt
        } else {
            f64::INFINITY
        };
        self.rate_comp = if rt > 0.0 {
            (tc - self.amp_comp).abs() / rt
        } else {
            f64::INFINITY
        };
        if rt <= 0.0 {
            self.amp_sin = ts;
            self.amp_comp = tc;
        }
    }

    /// Relative pressure factor p/p₀ at the current phase and amplitudes.
    #[inline]
    pub fn factor(&self) -> f64 {
        let (s, c) = self.phase.sin_cos();
        1.0 + self.amp_sin * s + self.amp_comp * 0.5 * (1.0 - c)
    }

    /// Advance phase and amplitudes by dt.
    #[inline]
    pub fn advance(&mut self, dt: f64) {
        if !self.is_active() {
            return;
        }
        self.phase += self.omega * dt;
        if self.phase >= std::f64::consts::TAU {
            self.phase -= std::f64::consts::TAU;
        }
        self.amp_sin = approach(self.amp_sin, self.target_sin, self.rate_sin * dt);
        self.amp_comp = approach(self.amp_comp, self.target_comp, self.rate_comp * dt);
    }
}

fn approach(x: f64, target: f64, step: f64) -> f64 {
    if (target - x).abs() <= step {
        target
    } else if target > x {
        x + step
    } else {
        x - step
    }
}

/// The acoustic-fluidization frequency ω_AF = (π/Lz) sqrt(k_n/(6 d ρ)) with
/// ρ = m N/(Lx Ly Lz) [rad/time].
pub fn omega_af(kn: f64, d: f64, grain_mass: f64, n: usize, lx: f64, ly: f64, lz: f64) -> f64 {
    let rho = grain_mass * n as f64 / (lx * ly * lz);
    std::f64::consts::PI / lz * (kn / (6.0 * d * rho)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbation_forms_and_continuity() {
        let dt = 1e-3;
        let mut p = Perturbation::off(4.4, 1.0);
        assert_eq!(p.factor(), 1.0);
        p.set(PerturbationForm::Compressive, 0.05, 4.4).unwrap();
        let mut prev = p.factor();
        let mut max_jump: f64 = 0.0;
        let mut min_f = f64::INFINITY;
        let mut max_f: f64 = 0.0;
        for k in 0..20_000 {
            if k == 5000 {
                p.set(PerturbationForm::Compressive, 0.1, 9.0).unwrap();
            }
            if k == 10_000 {
                p.set(PerturbationForm::Sin, 0.1, 9.0).unwrap();
            }
            if k == 15_000 {
                p.switch_off();
            }
            p.advance(dt);
            let f = p.factor();
            max_jump = max_jump.max((f - prev).abs());
            if k < 10_000 {
                min_f = min_f.min(f);
            }
            max_f = max_f.max(f);
            prev = f;
        }
        // the compressive form never goes below p0
        assert!(min_f >= 1.0 - 1e-15);
        assert!(max_f <= 1.1 + 1e-12);
        // largest per-step change: amplitude 0.1 at ω = 9 moves by ≤ A ω dt ≈ 9e-4, plus the
        // ramp 0.1/1 · dt = 1e-4 — a jump would be ≥ 0.01
        assert!(max_jump < 1.5e-3, "max jump {max_jump}");
        assert_eq!(p.factor(), 1.0);
        assert!(p.set(PerturbationForm::Sin, 0.5, 1.0).is_err());
        assert!(p.set(PerturbationForm::Sin, f64::NAN, 1.0).is_err());
        assert!(p.set(PerturbationForm::Sin, 0.1, -1.0).is_err());
    }

    #[test]
    fn omega_af_of_the_default_gap() {
        // N = 1100, Lz = 10.2: ρ = 1100/1020, ω = π sqrt(2000·100/(6·1100·10.2)) = 1.7237 π
        let w = omega_af(2000.0, 1.0, 1.0, 1100, 20.0, 5.0, 10.2);
        let expect = std::f64::consts::PI * (2000.0f64 * 100.0 / (6.0 * 1100.0 * 10.2)).sqrt();
        assert!((w - expect).abs() < 1e-12);
        assert!((w / std::f64::consts::PI - 1.7237).abs() < 1e-3);
    }
}
