//! The ring the normal modes play at the seismometer: the bottom plate's normal force after a
//! knock, summed over the modes of the linearised network (a modal synthesis). This is what
//! makes the ring-down and the modes comparable: the ring-down hears the modes through the
//! wall's contacts, each mode weighted by how hard the knock drives it *and* by how much it
//! moves the wall, so the mode the knock excites most (by kinetic energy) need not be the one
//! the seismometer hears.
//!
//! # Method
//!
//! With mass-normalised shapes φ_k (φᵀMφ = 1), modal damping Γ_k = φ_kᵀCφ_k/2 (first order:
//! the damping's coupling between modes is neglected) and the wall's rows `b`, `b_c`
//! ([`super::modes_la::Network::wall_normal_force_rows`]), each vibration obeys
//! `η̈ + 2Γη̇ + ω²η = φᵀF(t)` and adds `β_k η_k + βc_k η̇_k` to the wall's force, with
//! `β_k = bᵀφ_k`, `βc_k = b_cᵀφ_k`. The roots `s± = −Γ ± sqrt(Γ² − ω²)` give the impulse
//! response `h(t) = (e^{s+t} − e^{s−t})/(s+ − s−)` and the step response
//! `S(t) = ∫₀ᵗ h`, in closed form for under-, over- and (nudged) critically damped modes.
//!
//! * A velocity knock `v₀` (the top plate's v_z or v_x): `η_k = (φ_kᵀMv₀) h(t)`.
//! * A force step `F` (a pressure step, `−ΔP·Lx·Ly` on the plate's z) from 0, lasting
//!   `τ` for a pulse: `η_k = (φ_kᵀF) (S(t) − S(t − τ))` (the second term from `τ` on).
//!
//! Zero modes (rattlers, free rows) and modes the prestress term makes unstable (λ < 0) are
//! left out: their share of the wall's coupling is reported beside the trace.
//!
//! Units: time in the model's time unit, forces in k_m d.

use super::modes_la::Modes;
use nalgebra::Complex;

/// What drives the network at t = 0.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Excitation<'a> {
    /// A velocity impulse: the generalised velocity field given at t = 0 on every row
    /// [d/time, rad/time].
    Velocity(&'a [f64]),
    /// A generalised force switched on at t = 0 [k_m d], off again after `duration` if given.
    Force {
        force: &'a [f64],
        duration: Option<f64>,
    },
}

/// One vibration's part of the synthesised trace.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ModeTerm {
    /// Index of the mode in [`Modes`] (ascending ω).
    pub(crate) index: usize,
    /// Its ω [rad/time] and modal Γ [1/time].
    pub(crate) omega: f64,
    pub(crate) gamma: f64,
    /// ∫ (its part of the trace)² dt over the span asked for [(k_m d)² time].
    pub(crate) energy: f64,
}

/// The synthesised wall force and what went into it.
#[derive(Debug, Clone)]
pub(crate) struct ModalRing {
    /// δF at t = m·dt, m = 0 … n−1 [k_m d] (the force's change from the state's own).
    pub(crate) trace: Vec<f64>,
    /// Every vibration with a non-zero part, by index.
    pub(crate) terms: Vec<ModeTerm>,
    /// Share of Σ_k (β_k² + βc_k²) (the wall's coupling to the modes) in the unstable modes
    /// and in the zero modes, both left out.
    pub(crate) unstable_coupling: f64,
    pub(crate) zero_coupling: f64,
    /// For a force step that stays on: the trace's limit at t → ∞, Σ_k β_k (φ_kᵀF)/ω_k² over
    /// the vibrations (bᵀK⁻¹F without the modes left out) [k_m d].
    pub(crate) static_limit: Option<f64>,
}

/// The roots of one mode, nudged off the double root of critical damping.
fn roots(omega: f64, gamma: f64) -> (Complex<f64>, Complex<f64>) {
    let disc = Complex::new(gamma * gamma - omega * omega, 0.0).sqrt();
    let disc = if disc.norm() < 1e-9 * omega.max(gamma) {
        Complex::new(1e-9 * omega.max(gamma), 0.0)
    } else {
        disc
    };
    (
        Complex::new(-gamma, 0.0) + disc,
        Complex::new(-gamma, 0.0) - disc,
    )
}

/// `(h(t), h'(t), S(t))` of a mode with roots `(a, b)` at times `t ≥ 0` (zero before).
fn responses(a: Complex<f64>, b: Complex<f64>, t: f64) -> (f64, f64, f64) {
    if t < 0.0 {
        return (0.0, 0.0, 0.0);
    }
    let (ea, eb) = ((a * t).exp(), (b * t).exp());
    let d = a - b;
    let h = (ea - eb) / d;
    let dh = (a * ea - b * eb) / d;
    let s = ((ea - 1.0) / a - (eb - 1.0) / b) / d;
    (h.re, dh.re, s.re)
}

/// Synthesise the wall's normal force for `n` samples `dt` apart, and each vibration's
/// energy over `[from, n·dt)`. `mass`: the network's mass diagonal; `gamma`: each mode's
/// modal Γ; `(b, b_c)`: the wall's rows; all on the network's full rows.
#[allow(clippy::too_many_arguments)]
pub(crate) fn modal_ring(
    modes: &Modes,
    gamma: &[f64],
    mass: &[f64],
    (b, b_c): (&[f64], &[f64]),
    drive: Excitation<'_>,
    dt: f64,
    n: usize,
    from: f64,
) -> Result<ModalRing, String> {
    if gamma.len() != modes.len() {
        return Err(format!(
            "modal damping for {} modes, {} given",
            modes.len(),
            gamma.len()
        ));
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(format!("sampling interval {dt} is not positive"));
    }
    let beta = modes.project(b).map_err(|e| e.to_string())?;
    let beta_c = modes.project(b_c).map_err(|e| e.to_string())?;
    let (drive_k, pulse) = match drive {
        Excitation::Velocity(v) => {
            let mv: Vec<f64> = v.iter().zip(mass).map(|(x, m)| x * m).collect();
            if mv.len() != b.len() {
                return Err("velocity field and rows differ in length".into());
            }
            (modes.project(&mv).map_err(|e| e.to_string())?, None)
        }
        Excitation::Force { force, duration } => (
            modes.project(force).map_err(|e| e.to_string())?,
            Some(duration),
        ),
    };
    let mut trace = vec![0.0; n];
    let mut terms = Vec::new();
    let (mut all, mut unstable, mut zero) = (0.0, 0.0, 0.0);
    let mut static_limit = 0.0;
    let first = ((from / dt).ceil().max(0.0) as usize).min(n);
    for k in 0..modes.len() {
        let coupling = beta[k] * beta[k] + beta_c[k] * beta_c[k];
        all += coupling;
        if !modes.is_vibration(k) {
            if modes.lambda[k] < 0.0 {
                unstable += coupling;
            } else {
                zero += coupling;
            }
            continue;
        }
        let q = drive_k[k];
        if q == 0.0 || coupling == 0.0 {
            continue;
        }
        let (omega, g) = (modes.omega[k], gamma[k]);
        static_limit += beta[k] * q / modes.lambda[k];
        let (ra, rb) = roots(omega, g);
        let mut energy = 0.0;
        for (m, x) in trace.iter_mut().enumerate() {
            let t = m as f64 * dt;
            let (eta, eta_dot) = match pulse {
                None => {
                    let (h, dh, _) = responses(ra, rb, t);
                    (q * h, q * dh)
                }
                Some(duration) => {
                    let (h, _, s) = responses(ra, rb, t);
                    let (h2, _, s2) = match duration {
                        Some(tau) => responses(ra, rb, t - tau),
                        None => (0.0, 0.0, 0.0),
                    };
                    (q * (s - s2), q * (h - h2))
                }
            };
            let f = beta[k] * eta + beta_c[k] * eta_dot;
            *x += f;
            if m >= first {
                energy += f * f * dt;
            }
        }
        terms.push(ModeTerm {
            index: k,
            omega,
            gamma: g,
            energy,
        });
    }
    let share = |x: f64| if all > 0.0 { x / all } else { 0.0 };
    Ok(ModalRing {
        trace,
        terms,
        unstable_coupling: share(unstable),
        zero_coupling: share(zero),
        static_limit: matches!(pulse, Some(None)).then_some(static_limit),
    })
}

#[cfg(test)]
mod tests {
    use super::super::modes_la::{normal_modes, ContactLink, Network, Other, Solver};
    use super::*;

    /// A column of `n` grains along z between the fixed wall and the plate (mass `mp`),
    /// normal springs `k`, dashpots `gamma_n` (m_eff 1), no tangential stiffness: only the
    /// u_z survive, a fixed–free chain with the plate as its last mass.
    fn column(n: usize, k: f64, gamma_n: f64, mp: f64) -> Network {
        let mut net = Network::new(vec![1.0; n], vec![0.5; n], Some(mp)).expect("net");
        let link = |i: usize, j: Other| ContactLink {
            i,
            j,
            n: [0.0, 0.0, 1.0],
            r: 1.0,
            r_i: 0.5,
            r_j: 0.5,
            f_n: 0.0,
            k_n: k,
            k_t: 0.0,
            m_eff: 1.0,
            gamma_n,
            gamma_t: 0.0,
            sliding: false,
        };
        net.add_contact(link(0, Other::Fixed)).expect("wall");
        for g in 1..n {
            net.add_contact(link(g, Other::Grain(g - 1))).expect("bond");
        }
        // the plate sits on the last grain (its normal from the plate to the grain: −z)
        let mut top = link(n - 1, Other::Plate);
        top.n = [0.0, 0.0, -1.0];
        net.add_contact(top).expect("plate");
        net
    }

    /// The wall's row of a column is −k on the first grain's u_z and −m_eff γ_n on its
    /// velocity, nothing else: a grain pressed 1 d into the wall adds k to the force.
    #[test]
    fn the_wall_rows_of_a_column_are_its_first_spring() {
        let net = column(4, 2.5, 0.3, 7.0);
        let (b, bc) = net.wall_normal_force_rows();
        for (r, (&x, &y)) in b.iter().zip(&bc).enumerate() {
            let (want_b, want_c) = if r == 2 { (-2.5, -0.3) } else { (0.0, 0.0) };
            assert_eq!((x, y), (want_b, want_c), "row {r}");
        }
    }

    /// Direct integration of M ü + C u̇ + K u = F(t) on the full rows (dense, RK4 with a step
    /// 1/200 of the fastest period, so its error, O((ω dt)⁴) per period, is below 1e-8) and the
    /// wall force bᵀu + b_cᵀu̇ sampled like the synthesis.
    fn integrate(
        net: &Network,
        v0: &[f64],
        force: &[f64],
        tau: Option<f64>,
        dt: f64,
        n: usize,
    ) -> Vec<f64> {
        let k = net.stiffness().to_dense();
        let c = net.damping().to_dense();
        let m = net.mass_diagonal();
        let (b, bc) = net.wall_normal_force_rows();
        let dim = m.len();
        let sub = 100usize;
        let h = dt / sub as f64;
        let accel = |t: f64, u: &[f64], v: &[f64]| -> Vec<f64> {
            let on = tau.is_none_or(|tau| t < tau);
            (0..dim)
                .map(|r| {
                    let mut f = if on { force[r] } else { 0.0 };
                    for col in 0..dim {
                        f -= k[(r, col)] * u[col] + c[(r, col)] * v[col];
                    }
                    f / m[r]
                })
                .collect()
        };
        let (mut u, mut v) = (vec![0.0; dim], v0.to_vec());
        let mut out = Vec::with_capacity(n);
        let mut t = 0.0;
        let add = |x: &[f64], y: &[f64], s: f64| -> Vec<f64> {
            x.iter().zip(y).map(|(a, b)| a + s * b).collect()
        };
        for _ in 0..n {
            out.push(
                b.iter().zip(&u).map(|(x, y)| x * y).sum::<f64>()
                    + bc.iter().zip(&v).map(|(x, y)| x * y).sum::<f64>(),
            );
            for _ in 0..sub {
                let a1 = accel(t, &u, &v);
                let (u2, v2) = (add(&u, &v, h / 2.0), add(&v, &a1, h / 2.0));
                let a2 = accel(t + h / 2.0, &u2, &v2);
                let (u3, v3) = (add(&u, &v2, h / 2.0), add(&v, &a2, h / 2.0));
                let a3 = accel(t + h / 2.0, &u3, &v3);
                let (u4, v4) = (add(&u, &v3, h), add(&v, &a3, h));
                let a4 = accel(t + h, &u4, &v4);
                for r in 0..dim {
                    u[r] += h / 6.0 * (v[r] + 2.0 * v2[r] + 2.0 * v3[r] + v4[r]);
                    v[r] += h / 6.0 * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r]);
                }
                t += h;
            }
        }
        out
    }

    fn synthesise(net: &Network, drive: Excitation<'_>, dt: f64, n: usize) -> ModalRing {
        let modes = normal_modes(net, Solver::Nalgebra, 1 << 30).expect("modes");
        let c = net.damping();
        let gamma: Vec<f64> = (0..modes.len())
            .map(|k| modes.modal_damping(k, &c).expect("damping").gamma)
            .collect();
        let (b, bc) = net.wall_normal_force_rows();
        modal_ring(
            &modes,
            &gamma,
            &net.mass_diagonal(),
            (&b, &bc),
            drive,
            dt,
            n,
            0.0,
        )
        .expect("synthesis")
    }

    fn rms(x: &[f64]) -> f64 {
        (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
    }

    /// Without damping the modes decouple exactly, so the synthesis of a plate knock on a
    /// column must equal the direct integration to the integrator's error: 1e-7 of the trace's
    /// rms (the RK4 error is below 1e-8; the eigensolver's ~1e-13).
    #[test]
    fn an_undamped_column_rings_as_its_direct_integration() {
        let net = column(5, 3.0, 0.0, 20.0);
        let mut v0 = vec![0.0; net.dofs()];
        v0[net.dofs() - 1] = -0.01; // the plate's v_z, downwards
        let (dt, n) = (0.05, 400);
        let ring = synthesise(&net, Excitation::Velocity(&v0), dt, n);
        let direct = integrate(&net, &v0, &vec![0.0; net.dofs()], None, dt, n);
        let diff: Vec<f64> = ring.trace.iter().zip(&direct).map(|(a, b)| a - b).collect();
        assert!(rms(&direct) > 1e-4, "the knock reaches the wall");
        assert!(
            rms(&diff) < 1e-7 * rms(&direct),
            "{} vs {}",
            rms(&diff),
            rms(&direct)
        );
        assert_eq!((ring.unstable_coupling, ring.zero_coupling), (0.0, 0.0));
    }

    /// A force step F on the plate, undamped: the same agreement with the direct integration.
    /// Damped hard (γ_n = 5: the fast modes overdamped, the slowest with Γ ≈ 0.1), the step
    /// response settles where statics puts it: a column carries the plate's load to the wall
    /// whole, so after 1 000 time units (e^{−ΓT} < 1e-40) the wall's extra force is F to
    /// rounding (1e-9 relative: the modal sum Σ β_k f_k/ω_k² over five modes).
    #[test]
    fn a_pressure_step_reaches_the_wall_whole() {
        let mut f = vec![0.0; column(4, 3.0, 0.0, 20.0).dofs()];
        let load = 0.05;
        let plate_z = f.len() - 1;
        f[plate_z] = -load;
        let net = column(4, 3.0, 0.0, 20.0);
        let (dt, n) = (0.05, 400);
        let ring = synthesise(
            &net,
            Excitation::Force {
                force: &f,
                duration: None,
            },
            dt,
            n,
        );
        let direct = integrate(&net, &vec![0.0; net.dofs()], &f, None, dt, n);
        let diff: Vec<f64> = ring.trace.iter().zip(&direct).map(|(a, b)| a - b).collect();
        assert!(
            rms(&diff) < 1e-7 * rms(&direct),
            "{} vs {}",
            rms(&diff),
            rms(&direct)
        );
        let stiff = column(4, 3.0, 5.0, 2.0);
        let settled = synthesise(
            &stiff,
            Excitation::Force {
                force: &f,
                duration: None,
            },
            1.0,
            1001,
        );
        let last = settled.trace[1000];
        assert!(
            (last - load).abs() < 1e-9 * load,
            "settles at {last}, the load is {load}"
        );
        let limit = settled.static_limit.expect("a step has a limit");
        assert!((limit - load).abs() < 1e-9 * load, "the limit {limit}");
    }

    /// With dashpots the modal synthesis keeps each mode's own damping and drops the
    /// damping's coupling between modes. To first order in C the frequencies and decay rates
    /// are exact and the shapes change by ~ C_kl ω/(ω_k² − ω_l²) ≈ ζ for well-separated modes,
    /// so the trace's error is of order ζ_max relative to its rms: bounded here by 2 ζ_max,
    /// while the damping itself (the undamped integration against the damped) must matter
    /// five times more than that error, or the test would not tell a right synthesis from one
    /// that ignores the damping. A pulse (the force on for 0.5) checks the switch-off.
    #[test]
    fn a_damped_column_rings_as_its_direct_integration_to_order_zeta() {
        let net = column(4, 3.0, 0.3, 2.0);
        let mut f = vec![0.0; net.dofs()];
        f[net.dofs() - 1] = -0.05;
        let (dt, n) = (0.05, 2000);
        let drive = Excitation::Force {
            force: &f,
            duration: Some(0.5),
        };
        let ring = synthesise(&net, drive, dt, n);
        let zeta = ring
            .terms
            .iter()
            .map(|t| t.gamma / t.omega)
            .fold(0.0, f64::max);
        assert!(zeta > 0.0 && zeta < 0.2, "light damping: ζ_max = {zeta}");
        let direct = integrate(&net, &vec![0.0; net.dofs()], &f, Some(0.5), dt, n);
        let diff: Vec<f64> = ring.trace.iter().zip(&direct).map(|(a, b)| a - b).collect();
        let (err, scale) = (rms(&diff), rms(&direct));
        assert!(err < 2.0 * zeta * scale, "{err} vs {scale}, ζ_max = {zeta}");
        let net0 = column(4, 3.0, 0.0, 2.0);
        let undamped = integrate(&net0, &vec![0.0; net0.dofs()], &f, Some(0.5), dt, n);
        let off: Vec<f64> = undamped.iter().zip(&direct).map(|(a, b)| a - b).collect();
        assert!(
            rms(&off) > 5.0 * err,
            "the damping matters here: {} against {err}",
            rms(&off)
        );
    }
}
