//! The contact law: Hookean spring-dashpot with tangential history and a Coulomb cap
//! (Silbert et al. 2001; LAMMPS `pair_style gran/hooke/history`), exactly as `SPEC.md` states.
//!
//! This file is pure: [`contact_force`] maps the geometry and kinematics of one touching pair
//! and its stored tangential displacement to the force and torques, and updates the
//! displacement. It knows nothing of neighbour lists or bodies.

use crate::engine::state::config::Config;
use crate::engine::state::particles::Vec3;

/// Parameters of the law, copied out of the configuration once per step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    /// Normal stiffness k_n [k_m].
    pub kn: f64,
    /// Tangential stiffness k_t [k_m].
    pub kt: f64,
    /// Normal damping per unit effective mass γ_n [1/time].
    pub gamma_n: f64,
    /// Tangential damping per unit effective mass γ_t [1/time].
    pub gamma_t: f64,
    /// Friction coefficient μ.
    pub mu: f64,
    /// Clip a net attractive normal force to zero.
    pub clip_attractive: bool,
    /// Rescale the rotated tangential displacement to its former length.
    pub history_rescale: bool,
    /// LAMMPS' set-up convention: a contact without history whose tangential force exceeds
    /// the Coulomb limit gets no tangential force (instead of the capped one). Used only for
    /// the set-up force pass of a state imported from LAMMPS.
    pub zero_capped_without_history: bool,
    /// Time over which a pass advances the histories, u_t += v_t dt [time]: the step dt,
    /// or 0 in a set-up pass (see [`Self::holding_history`]).
    pub dt: f64,
    /// Hertzian law (LAMMPS' `gran/hertz/history`): every force term scaled by
    /// sqrt(δ R_eff), R_eff = R_i R_j/(R_i + R_j); false: the Hookean law.
    pub hertz: bool,
}

impl ContactLaw {
    /// The law of a configuration.
    pub(crate) fn from_config(c: &Config) -> Self {
        Self {
            kn: c.contact.kn,
            kt: c.contact.kt(),
            gamma_n: c.contact.gamma_n,
            gamma_t: c.contact.gamma_t,
            mu: c.contact.mu,
            clip_attractive: c.contact.clip_attractive,
            history_rescale: c.contact.history_rescale,
            zero_capped_without_history: false,
            dt: c.integration.dt,
            hertz: c.contact.law == crate::engine::state::config::ContactModel::Hertz,
        }
    }

    /// The law of a set-up pass: forces at the current positions with every history held
    /// (its increment v_t dt is zero; the stored displacement is still rotated into the
    /// current tangent plane, as a step would), with LAMMPS' set-up convention for capped
    /// contacts without history when `lammps_setup`.
    pub(crate) fn holding_history(self, lammps_setup: bool) -> Self {
        Self {
            dt: 0.0,
            zero_capped_without_history: lammps_setup,
            ..self
        }
    }
}

/// One touching pair as seen by the law. `n` points from j to i.
#[derive(Debug, Clone, Copy)]
pub struct PairKinematics {
    /// Unit normal (x_i − x_j)/|x_i − x_j|.
    pub n: Vec3,
    /// Overlap δ = R_i + R_j − |x_i − x_j| > 0 [d].
    pub overlap: f64,
    /// Relative velocity v_i − v_j [d/time].
    pub v_rel: Vec3,
    /// R_i ω_i + R_j ω_j [d/time].
    pub spin_sum: Vec3,
    /// Effective mass m_i m_j/(m_i + m_j) [m] (m for a fixed partner).
    pub m_eff: f64,
    /// Effective radius R_i R_j/(R_i + R_j) [d] (used by the Hertzian law).
    pub r_eff: f64,
}

/// What the law returns for one pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairForce {
    /// Force on i [k_m d]; the force on j is its negative.
    pub force: Vec3,
    /// n × F_t: the torque on a sphere of radius R of the pair is −R (n × F_t).
    pub n_cross_ft: Vec3,
    /// Signed normal force magnitude actually applied (positive = repulsive) [k_m d].
    pub normal: f64,
}

/// Force of j on i for a touching pair, updating the tangential displacement `u_t` (history).
///
/// - normal: F_n = (k_n δ − m_eff γ_n (v_ij·n)) n, optionally clipped at 0;
/// - history: the stored u_t is first rotated into the current tangent plane keeping its
///   length (LAMMPS' "rotate and rescale"; or only projected, as LAMMPS 2021, when
///   `history_rescale` is off), then u_t += v_t dt, with
///   v_t = v_ij − (v_ij·n) n − (R_i ω_i + R_j ω_j) × n;
/// - tangential: F_t = −k_t u_t − m_eff γ_t v_t, capped at μ|F_n|; when capped, u_t is reset
///   so that −k_t u_t − m_eff γ_t v_t equals the capped force.
///
/// The Hertzian law (`law.hertz`) scales the normal force and the tangential force
/// (spring and damping) by h = sqrt(δ R_eff), as LAMMPS' `gran/hertz/history`; when capped, u_t
/// is reset so that h (−k_t u_t − m_eff γ_t v_t) equals the capped force.
#[inline(always)]
pub fn contact_force(law: &ContactLaw, k: &PairKinematics, u_t: &mut Vec3) -> PairForce {
    let n = k.n;
    let vn = k.v_rel.dot(&n);
    let h = if law.hertz {
        (k.overlap * k.r_eff).sqrt()
    } else {
        1.0
    };
    let mut fn_mag = h * (law.kn * k.overlap - k.m_eff * law.gamma_n * vn);
    if law.clip_attractive && fn_mag < 0.0 {
        fn_mag = 0.0;
    }
    let v_t = k.v_rel - n * vn - k.spin_sum.cross(&n);

    // rotate the old displacement into the tangent plane, keeping its length
    let mut u = *u_t;
    let un = u.dot(&n);
    if un != 0.0 {
        let len2 = u.norm_squared();
        u -= n * un;
        let proj2 = u.norm_squared();
        if law.history_rescale {
            u *= if proj2 > 0.0 {
                (len2 / proj2).sqrt()
            } else {
                0.0
            };
        }
    }
    u += v_t * law.dt;

    let damp = k.m_eff * law.gamma_t;
    let mut ft = (-(u * law.kt) - v_t * damp) * h;
    let ft2 = ft.norm_squared();
    let f_crit = law.mu * fn_mag.abs();
    if ft2 > f_crit * f_crit {
        if law.zero_capped_without_history && u.norm_squared() == 0.0 {
            *u_t = u;
            return PairForce {
                force: n * fn_mag,
                n_cross_ft: Vec3::zeros(),
                normal: fn_mag,
            };
        }
        let ft_mag = ft2.sqrt();
        if ft_mag > 0.0 {
            ft *= f_crit / ft_mag;
        }
        if law.kt > 0.0 && h > 0.0 {
            u = -(ft * (1.0 / h) + v_t * damp) * (1.0 / law.kt);
        }
    }
    *u_t = u;
    PairForce {
        force: n * fn_mag + ft,
        n_cross_ft: n.cross(&ft),
        normal: fn_mag,
    }
}

/// Elastic energy stored in a contact [k_m d²]: ½ k_n δ² + ½ k_t |u_t|² (Hookean), or
/// (2/5) k_n sqrt(R_eff) δ^{5/2} + ½ h k_t |u_t|² with h = sqrt(δ R_eff) (Hertzian: the normal
/// force's potential exactly, the tangential spring's at the current stiffness).
pub(crate) fn contact_energy(law: &ContactLaw, overlap: f64, r_eff: f64, u_t: &Vec3) -> f64 {
    if law.hertz {
        let h = (overlap * r_eff).sqrt();
        0.4 * law.kn * h * overlap * overlap + 0.5 * h * law.kt * u_t.norm_squared()
    } else {
        0.5 * law.kn * overlap * overlap + 0.5 * law.kt * u_t.norm_squared()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> ContactLaw {
        ContactLaw::from_config(&Config::default())
    }

    /// A pair held at a fixed overlap and sliding at a constant tangential velocity: the
    /// tangential force is −k_t v t − m γ_t v (elastic loading) until it reaches μ F_n, then
    /// stays exactly at μ F_n (sliding). Analytic, so tolerances are round-off.
    #[test]
    fn sliding_caps_at_coulomb_and_loads_elastically_before() {
        let law = law();
        let m_eff = 1.0;
        let overlap = 0.01; // F_n = k_n δ = 20
        let v = 0.05;
        let k = PairKinematics {
            n: Vec3::z(),
            overlap,
            v_rel: Vec3::new(v, 0.0, 0.0),
            spin_sum: Vec3::zeros(),
            m_eff,
            r_eff: 0.25,
        };
        let fn_expected = law.kn * overlap;
        let mut u = Vec3::zeros();
        let mut capped_at = None;
        for step in 1..=2000 {
            let f = contact_force(&law, &k, &mut u);
            assert!((f.force.z - fn_expected).abs() < 1e-12);
            let ft = f.force.x;
            let elastic = -(law.kt * v * law.dt * step as f64) - m_eff * law.gamma_t * v;
            if elastic.abs() <= law.mu * fn_expected {
                assert!(
                    (ft - elastic).abs() < 1e-9,
                    "step {step}: {ft} vs {elastic}"
                );
            } else {
                capped_at.get_or_insert(step);
                assert!((ft.abs() - law.mu * fn_expected).abs() < 1e-9);
                assert!(ft < 0.0, "friction opposes sliding");
                // u_t reset so that the spring alone would give the capped force minus damping
                let back = -(law.kt * u.x) - m_eff * law.gamma_t * v;
                assert!((back - ft).abs() < 1e-9);
            }
        }
        // it must have reached the cap: μF_n = 10 needs k_t v t + γ_t v ≈ 10 → t ≈ 0.31
        let s = capped_at.expect("never slid");
        assert!((300..=320).contains(&s), "cap reached at step {s}");
    }

    /// Below the threshold and at rest, the contact is an elastic spring: F_t = −k_t u_t,
    /// restoring, with the displacement kept when the motion stops.
    #[test]
    fn sticking_is_an_elastic_spring() {
        let law = law();
        let mut u = Vec3::zeros();
        let moving = PairKinematics {
            n: Vec3::z(),
            overlap: 0.01,
            v_rel: Vec3::new(0.0, 0.01, 0.0),
            spin_sum: Vec3::zeros(),
            m_eff: 0.5,
            r_eff: 0.25,
        };
        for _ in 0..100 {
            contact_force(&law, &moving, &mut u);
        }
        let at_rest = PairKinematics {
            v_rel: Vec3::zeros(),
            ..moving
        };
        let f = contact_force(&law, &at_rest, &mut u);
        let u_expected = 0.01 * 100.0 * law.dt; // 1e-3
        assert!((u.y - u_expected).abs() < 1e-15);
        assert!((f.force.y + law.kt * u_expected).abs() < 1e-12);
        assert!(f.force.y.abs() < law.mu * f.normal);
        // torque arm: n × F_t = z × (−k_t u ŷ) = +k_t u x̂
        assert!((f.n_cross_ft.x - law.kt * u_expected).abs() < 1e-12);
    }

    /// Rotating the normal by 90° about x turns the displacement into the new tangent plane
    /// without changing its length.
    #[test]
    fn history_is_rotated_with_its_length_kept() {
        let law = law().holding_history(false);
        let mut u = Vec3::new(0.0, 1e-3, 0.0);
        let k = PairKinematics {
            n: Vec3::new(0.0, 1.0, 1.0).normalize(),
            overlap: 0.01,
            v_rel: Vec3::zeros(),
            spin_sum: Vec3::zeros(),
            m_eff: 0.5,
            r_eff: 0.25,
        };
        contact_force(&law, &k, &mut u);
        assert!(u.dot(&k.n).abs() < 1e-18);
        assert!((u.norm() - 1e-3).abs() < 1e-16);
    }

    /// Rolling without slip (v_rel equal to the spin term) gives no tangential velocity.
    #[test]
    fn rolling_contact_has_no_tangential_velocity() {
        let law = law();
        let mut u = Vec3::zeros();
        // sphere i on top (n = +z), spinning about y with R ω = 0.1 moves its contact point
        // at −(Rω × n)... choose v_rel so that v_t = 0: v_rel = spin_sum × n.
        let spin_sum = Vec3::new(0.0, 0.1, 0.0);
        let n = Vec3::z();
        let k = PairKinematics {
            n,
            overlap: 0.01,
            v_rel: spin_sum.cross(&n),
            spin_sum,
            m_eff: 0.5,
            r_eff: 0.25,
        };
        let f = contact_force(&law, &k, &mut u);
        assert!(u.norm() < 1e-18);
        assert!(f.force.x.abs() < 1e-12 && f.force.y.abs() < 1e-12);
    }
    /// Hertzian head-on contact without damping, integrated by velocity Verlet on
    /// m_eff δ̈ = −F_n(δ), F_n = K δ^{3/2} with K = k_n sqrt(R_eff): the contact time is Hertz's
    /// t_c = 2.9432 δ_max/v = 2.9432 (25 m_eff²/(16 K² v))^{1/5}
    /// and the rebound speed equals the impact speed. With 4000 steps per contact the
    /// integrator's error is O((dt/t_c)²) ≈ 1e-7 in e and one step (2.5e-4 relative) in t_c;
    /// the bounds are 1e-5 and 1e-3.
    #[test]
    fn hertz_collision_has_hertz_contact_time_and_no_loss() {
        let law = ContactLaw {
            hertz: true,
            gamma_n: 0.0,
            gamma_t: 0.0,
            ..law()
        };
        let (m_eff, r_eff, v0) = (0.5, 0.25, 0.1);
        let tc = 2.9432 * (25.0 * m_eff * m_eff / (16.0 * law.kn * law.kn * r_eff * v0)).powf(0.2);
        let dt = tc / 4000.0;
        let (mut d, mut v) = (0.0_f64, v0);
        let force = |d: f64, v: f64| {
            let mut u = Vec3::zeros();
            let k = PairKinematics {
                n: Vec3::z(),
                overlap: d,
                v_rel: Vec3::new(0.0, 0.0, -v),
                spin_sum: Vec3::zeros(),
                m_eff,
                r_eff,
            };
            contact_force(&law, &k, &mut u).force.z
        };
        let mut a = 0.0;
        let mut t = 0.0;
        loop {
            v += 0.5 * dt * a;
            d += v * dt;
            t += dt;
            a = if d > 0.0 { -force(d, v) / m_eff } else { 0.0 };
            v += 0.5 * dt * a;
            if d <= 0.0 {
                break;
            }
        }
        assert!(((t - tc) / tc).abs() < 1e-3, "contact time {t} vs {tc}");
        assert!(((-v / v0) - 1.0).abs() < 1e-5, "restitution {}", -v / v0);
    }
}
