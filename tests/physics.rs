//! Physics of the engine against analytic results: binary collisions (contact time,
//! restitution), momentum conservation, the energy budget of a conservative system, the
//! contact history life cycle, and the top plate's response to its load.

mod common;
use common::*;
use fault_lab::engine::state::config::binary_contact;
use fault_lab::engine::{Vec3, World};

/// Overlap of spheres i and j (minimum image) [d].
fn overlap(w: &World, i: usize, j: usize) -> f64 {
    let p = &w.particles();
    p.radius[i] + p.radius[j] - w.periodic_box().min_image(p.pos[i] - p.pos[j]).norm()
}

/// Run until i and j have touched and separated again; return the contact time (crossings
/// of δ = 0 interpolated linearly between steps) and the normal relative velocity after.
fn collide(w: &mut World, i: usize, j: usize, n_hat: Vec3) -> (f64, f64, f64) {
    let dt = w.dt();
    let v_before = (w.particles().vel[i] - w.particles().vel[j]).dot(&n_hat);
    let mut prev = overlap(w, i, j);
    assert!(prev < 0.0);
    let (mut t_in, mut t_out) = (None, None);
    for _ in 0..200_000 {
        w.step();
        let now = overlap(w, i, j);
        let t = w.time();
        if t_in.is_none() && now > 0.0 {
            t_in = Some(t - dt + dt * prev / (prev - now));
        }
        if t_in.is_some() && now <= 0.0 {
            t_out = Some(t - dt + dt * prev / (prev - now));
            // one more step so both half-kicks of the last contact step are in
            w.step();
            break;
        }
        prev = now;
    }
    let v_after = (w.particles().vel[i] - w.particles().vel[j]).dot(&n_hat);
    (
        t_out.expect("separated") - t_in.expect("touched"),
        v_before,
        v_after,
    )
}

fn fine_config() -> fault_lab::Config {
    let mut c = free_config();
    // Velocity Verlet is second order for position-dependent forces only: the damping force
    // here is evaluated with a predicted half-step velocity, which makes the integration first
    // order in dt, errors of relative size ~ γ_n dt / 2 = 2.5e-3 at dt = 1e-4. The crossings
    // of δ = 0 are interpolated linearly, good to ~(ω dt)² = 3e-5. Measured at dt = 1e-4 (see
    // each test): t_c within 1.0e-3, halving with dt; e within 1.0e-3 for grain pairs (not
    // shrinking from 1e-4 to 5e-5) and 5.6e-3 against the fixed plate.
    c.integration.dt = 1e-4;
    c
}

/// Two grains head-on: t_c = π/sqrt(k_n/m_eff − γ_n²/4) ≈ 0.054 and e = exp(−γ_n t_c/2)
/// ≈ 0.26 with m_eff = m/2 (SPEC's derived numbers): t_c within 0.5 % with a first-order
/// error (halving dt halves it: ratio 2 within 25 %), e within 0.2 % at both steps (twice
/// the 1.0e-3 measured, which does not shrink with dt).
#[test]
fn grain_grain_collision_has_specs_contact_time_and_restitution() {
    let run = |dt: f64| {
        let mut c = fine_config();
        c.integration.dt = dt;
        let (tc, e) = binary_contact(c.contact.kn, c.contact.gamma_n, 0.5).unwrap();
        assert!(
            (tc - 0.054).abs() < 0.0005 && (e - 0.26).abs() < 0.005,
            "SPEC numbers {tc} {e}"
        );
        let g = vec![
            grain(Vec3::new(9.4, 2.5, 20.0), Vec3::new(0.5, 0.0, 0.0)),
            grain(Vec3::new(10.6, 2.5, 20.0), Vec3::new(-0.5, 0.0, 0.0)),
        ];
        let mut w = world_with(c, g, 40.0);
        let (t, vb, va) = collide(&mut w, 0, 1, Vec3::new(-1.0, 0.0, 0.0));
        // head-on: no tangential force, no spin
        assert!(w.particles().omega[0].norm() < 1e-14);
        ((t - tc) / tc, (-va / vb - e) / e)
    };
    let (dt_err, e_err) = run(1e-4);
    let (dt_err2, e_err2) = run(5e-5);
    eprintln!(
        "grain-grain: relative errors at dt = 1e-4: t_c {dt_err:.2e}, e {e_err:.2e}; \
         at dt/2: {dt_err2:.2e}, {e_err2:.2e}"
    );
    assert!(dt_err.abs() < 0.005, "contact time error {dt_err}");
    let ratio = dt_err / dt_err2;
    assert!(
        (1.5..2.5).contains(&ratio),
        "contact time not first order: {dt_err:e} → {dt_err2:e}"
    );
    assert!(
        e_err.abs() < 0.002 && e_err2.abs() < 0.002,
        "restitution errors {e_err:e}, {e_err2:e}"
    );
}

/// A grain dropped head-on onto a sphere of the fixed bottom plate: m_eff = m, so
/// t_c ≈ 0.085, e ≈ 0.12 (SPEC), within 1 % (measured: 5.6e-3 for e, see `fine_config`).
#[test]
fn grain_fixed_plate_collision_has_specs_contact_time_and_restitution() {
    let c = fine_config();
    let (tc, e) = binary_contact(c.contact.kn, c.contact.gamma_n, 1.0).unwrap();
    assert!(
        (tc - 0.085).abs() < 0.0005 && (e - 0.12).abs() < 0.002,
        "SPEC numbers {tc} {e}"
    );
    let g = vec![grain(Vec3::new(0.5, 0.5, 1.2), Vec3::new(0.0, 0.0, -0.5))];
    let mut w = world_with(c, g, 40.0);
    let bottom0 = w.bottom_spheres().start;
    let (t, vb, va) = collide(&mut w, 0, bottom0, Vec3::z());
    assert!((t - tc).abs() < 0.01 * tc, "contact time {t} vs {tc}");
    assert!(
        (-va / vb - e).abs() < 0.01 * e,
        "restitution {} vs {e}",
        -va / vb
    );
}

/// A grain hitting the free top plate (M = 100) from below: m_eff = M m/(M + m); the
/// relative velocity is restituted with e(m_eff) and total momentum is conserved.
#[test]
fn grain_top_plate_collision_uses_the_plate_mass() {
    let c = fine_config();
    let m_eff = 100.0 / 101.0;
    let (tc, e) = binary_contact(c.contact.kn, c.contact.gamma_n, m_eff).unwrap();
    let g = vec![grain(Vec3::new(0.5, 0.5, 8.8), Vec3::new(0.0, 0.0, 0.5))];
    let mut w = world_with(c, g, 10.0);
    let top0 = w.top_spheres().start;
    let p0 = w.particles().vel[0].z + 100.0 * w.top().vel.z;
    let (t, vb, va) = collide(&mut w, 0, top0, Vec3::new(0.0, 0.0, -1.0));
    assert!((t - tc).abs() < 0.01 * tc, "contact time {t} vs {tc}");
    assert!(
        (-va / vb - e).abs() < 0.01 * e,
        "restitution {} vs {e}",
        -va / vb
    );
    let p1 = w.particles().vel[0].z + 100.0 * w.top().vel.z;
    assert!((p1 - p0).abs() < 1e-12, "momentum {p0} → {p1}");
}

/// Free grains in the periodic box (far from the plates), with friction, damping and
/// rotation: pair forces are equal and opposite, so the total momentum stays at its initial
/// value to round-off (1e-12 relative to Σ m|v|).
#[test]
fn momentum_is_conserved_for_free_grains() {
    let c = free_config();
    let g = gas(300, 12.0, 18.0, 0.5, 3);
    let mut w = world_with(c, g, 40.0);
    let mom = |w: &World| -> Vec3 {
        (0..w.n_grains())
            .map(|i| w.particles().vel[i] * w.particles().mass[i])
            .sum()
    };
    let scale: f64 = (0..w.n_grains()).map(|i| w.particles().vel[i].norm()).sum();
    let p0 = mom(&w);
    let e0 = w.grain_kinetic_energy() + w.grain_rotational_energy();
    let mut contact_steps = 0;
    for _ in 0..3000 {
        w.step();
        contact_steps += w.loads().contacts;
        // nobody reached a plate
        assert!(w.loads().bottom_contact.norm() == 0.0 && w.loads().top_contact.norm() == 0.0);
    }
    let p1 = mom(&w);
    // a binary collision lasts ~54 steps: demand several hundred collisions
    assert!(
        contact_steps > 54 * 300,
        "the gas must collide ({contact_steps} contact-steps)"
    );
    assert!(
        (p1 - p0).norm() < 1e-12 * scale,
        "Δp = {:e}",
        (p1 - p0).norm()
    );
    // and it dissipated energy: each collision keeps e² = 0.067 of the energy of the normal
    // relative motion, and the gas had several collisions per grain, so most of its kinetic
    // energy is gone (measured: E1/E0 = 0.316 over these 3 time units); half is a bound with room
    let e1 = w.grain_kinetic_energy() + w.grain_rotational_energy();
    eprintln!("kinetic energy {e0:.4} → {e1:.4} ({:.3})", e1 / e0);
    assert!(e1 < 0.5 * e0, "no dissipation: {e0} → {e1}");
}

/// A conservative fault (γ_n = γ_t = 0, μ = 0, V = 0, with the pressure and the spring on):
/// the mechanical energy E = kinetic + contacts + back faces + spring + p Lx Ly z_top is
/// conserved by velocity Verlet up to its O((ω₀ dt)²) error. The fastest contact is a grain
/// pair: ω₀ = sqrt(k_n/m_eff) = sqrt(2000/0.5), ω₀ dt = 0.063 at dt = 1e-3 (0.045 against a
/// plate, m_eff ≈ m). Verlet conserves a shadow energy in which each contact's elastic
/// energy carries the factor 1 − (ω₀dt)²/4, so E is off by at most (ω₀dt)²/4 = 1.0e-3 of
/// the energy held in contacts and back faces at that moment. Bound the excursion at twice
/// that, taken with the largest contact energy seen, and demand second order: halving dt
/// shrinks the worst excursion at least 2.5× (exactly 4× for a smooth potential).
#[test]
fn energy_of_a_conservative_fault_is_conserved_to_second_order() {
    let excursion = |dt: f64| -> (f64, f64, f64) {
        let mut c = free_config();
        c.contact.gamma_n = 0.0;
        c.contact.gamma_t = 0.0;
        c.contact.mu = 0.0;
        c.drive.pressure = 0.2;
        c.drive.spring_k = 1.0;
        c.integration.dt = dt;
        let g = gas(400, 1.5, 9.0, 0.3, 11);
        let mut w = world_with(c, g, 10.5);
        let e0 = w.mechanical_energy();
        let k0 = w.grain_kinetic_energy();
        let (mut worst, mut held): (f64, f64) = (0.0, 0.0);
        let steps = (3.0 / dt) as u64;
        let (mut contact_samples, mut top_touched) = (0, false);
        for _ in 0..steps / 10 {
            w.step_n(10);
            let e = w.mechanical_energy();
            worst = worst.max((e - e0).abs());
            // what E holds beyond the kinetic, spring and load terms: contacts and back faces
            let stretch = w.drive().tether_x(w.time()) - w.top().pos.x;
            let rest = w.grain_kinetic_energy()
                + w.grain_rotational_energy()
                + 0.5 * w.top().mass * w.top().vel.norm_squared()
                + 0.5 * w.drive().spring_k * stretch * stretch
                + w.pressure() * w.periodic_box().lx * w.periodic_box().ly * w.top().pos.z;
            held = held.max(e - rest);
            contact_samples += w.loads().contacts;
            top_touched |= w.loads().top_contact.norm() > 0.0;
        }
        assert!(
            contact_samples > 1000,
            "the gas must collide ({contact_samples})"
        );
        assert!(top_touched, "the top plate must take part");
        (worst / k0, held / k0, k0)
    };
    let (err1, held1, k0) = excursion(1e-3);
    let (err2, _, _) = excursion(5e-4);
    let omega_dt: f64 = (2000.0f64 / 0.5).sqrt() * 1e-3;
    let bound = 2.0 * omega_dt * omega_dt / 4.0 * held1;
    eprintln!(
        "energy excursion / K0: dt {err1:.3e}, dt/2 {err2:.3e}; contacts held at most \
         {held1:.3e} K0, bound {bound:.3e} (K0 = {k0:.3})"
    );
    assert!(held1 > 0.0, "the contacts must hold energy");
    assert!(
        err1 < bound,
        "relative energy excursion {err1:e} above {bound:e} (K0 = {k0})"
    );
    assert!(
        err2 * 2.5 < err1,
        "not second order: {err1:e} at dt, {err2:e} at dt/2"
    );
}

/// History life cycle in a real run: an oblique, sliding contact builds a tangential
/// displacement; it is dropped (zero) once the grains separate, while the pair is still
/// in the Verlet list.
#[test]
fn history_builds_in_contact_and_is_dropped_when_it_opens() {
    let c = free_config();
    // grazing impact: offset in y so the contact is oblique
    let g = vec![
        grain(Vec3::new(9.45, 2.3, 20.0), Vec3::new(0.3, 0.0, 0.0)),
        grain(Vec3::new(10.55, 2.7, 20.0), Vec3::new(-0.3, 0.0, 0.0)),
    ];
    let mut w = world_with(c, g, 40.0);
    let find = |w: &World| {
        (0..w.neighbors().len())
            .find(|&k| w.neighbors().pair_i[k] == 0 && w.neighbors().pair_j[k] == 1)
    };
    let mut saw_history = false;
    let mut dropped = false;
    for _ in 0..2000 {
        w.step();
        if let Some(k) = find(&w) {
            let touching = overlap(&w, 0, 1) > 0.0;
            let u = w.neighbors().shear[k];
            if touching && u.norm() > 0.0 {
                saw_history = true;
                // history lies in the tangent plane
                let n = w
                    .periodic_box()
                    .min_image(w.particles().pos[0] - w.particles().pos[1])
                    .normalize();
                assert!(u.dot(&n).abs() < 1e-9 * u.norm().max(1e-300) + 1e-15);
            }
            if saw_history && !touching {
                assert_eq!(
                    u,
                    Vec3::zeros(),
                    "history must be dropped when the contact opens"
                );
                dropped = true;
                break;
            }
        }
    }
    assert!(saw_history && dropped);
    // the friction spun both grains the same way about z (n × F_t has equal sign)
    assert!(w.particles().omega[0].z * w.particles().omega[1].z > 0.0);
}

/// The top plate under a load p Lx Ly resting on a layer: in mechanical equilibrium the
/// bottom plate and its back face carry the load (2 %: residual oscillation of a damped
/// layer after 20 time units is far below that).
#[test]
fn a_loaded_layer_transmits_the_load_to_the_bottom() {
    let mut c = free_config();
    c.drive.pressure = 1.0;
    let g = gas(400, 1.5, 9.0, 0.0, 5);
    let mut w = world_with(c, g, 10.5);
    w.step_n(15_000);
    let mut sum = 0.0;
    let n = 5000;
    for _ in 0..n {
        w.step();
        sum += -(w.loads().bottom_contact.z + w.loads().bottom_face);
    }
    let mean = sum / n as f64;
    assert!(
        (mean - 100.0).abs() < 2.0,
        "bottom carries {mean}, load 100"
    );
}

/// `contact.clip_attractive = true`: the normal force is clipped at zero where the damping
/// would pull the spheres together, so the contact ends when k δ + γ m_eff δ̇ first reaches 0
/// rather than when δ does. With β = γ_n/2, ω₀² = k_n/m_eff, ω_d² = ω₀² − β² and
/// δ(t) = (v₀/ω_d) e^{−βt} sin ω_d t, the force vanishes at tan ω_d t* = −2βω_d/(ω₀² − 2β²)
/// (ω_d t* in (π/2, π)); after it the spheres part at constant speed, so
/// e = −δ̇(t*)/v₀ = −e^{−βt*}(cos ω_d t* − (β/ω_d) sin ω_d t*) = 0.367 for two grains
/// (against 0.259 unclipped). 0.5 %: the first-order integration error of `fine_config`, plus
/// the clip's landing within one step of t* (measured together: 1.5e-3).
#[test]
fn clipped_attraction_gives_the_derived_restitution() {
    let mut c = fine_config();
    c.contact.clip_attractive = true;
    let (kn, gamma, m_eff) = (c.contact.kn, c.contact.gamma_n, 0.5);
    let (w0, b) = ((kn / m_eff).sqrt(), 0.5 * gamma);
    let wd = (w0 * w0 - b * b).sqrt();
    let ts = (std::f64::consts::PI - (2.0 * b * wd / (w0 * w0 - 2.0 * b * b)).atan()) / wd;
    let e_clip = -(-b * ts).exp() * ((wd * ts).cos() - (b / wd) * (wd * ts).sin());
    assert!((e_clip - 0.367).abs() < 0.001, "derived {e_clip}");
    let g = vec![
        grain(Vec3::new(9.4, 2.5, 20.0), Vec3::new(0.5, 0.0, 0.0)),
        grain(Vec3::new(10.6, 2.5, 20.0), Vec3::new(-0.5, 0.0, 0.0)),
    ];
    let mut w = world_with(c, g, 40.0);
    let (_, vb, va) = collide(&mut w, 0, 1, Vec3::new(-1.0, 0.0, 0.0));
    let e_meas = -va / vb;
    eprintln!("clipped restitution {e_meas:.5} vs derived {e_clip:.5}");
    assert!(
        (e_meas - e_clip).abs() < 0.005 * e_clip,
        "restitution {e_meas} vs {e_clip}"
    );
}

/// Polydisperse grains: diameters 0.8 and 1.2 have masses d³ = 0.512 and 1.728, so
/// m_eff = 0.395; they touch at R₁ + R₂ = 1.0 and their collision has the contact time and
/// restitution of that m_eff (1 %, as against the plates), with momentum conserved to
/// round-off.
#[test]
fn polydisperse_grains_collide_with_their_own_radii_and_masses() {
    let c = fine_config();
    let (m1, m2) = (0.512, 1.728);
    let m_eff = m1 * m2 / (m1 + m2);
    let (tc, e) = binary_contact(c.contact.kn, c.contact.gamma_n, m_eff).unwrap();
    let mut a = grain(Vec3::new(9.4, 2.5, 20.0), Vec3::new(0.5, 0.0, 0.0));
    a.diameter = 0.8;
    let mut b = grain(Vec3::new(10.65, 2.5, 20.0), Vec3::new(-0.5, 0.0, 0.0));
    b.diameter = 1.2;
    let mut w = world_with(c, vec![a, b], 40.0);
    assert!(
        (w.particles().mass[0] - m1).abs() < 1e-12 && (w.particles().mass[1] - m2).abs() < 1e-12
    );
    let p0 = m1 * w.particles().vel[0].x + m2 * w.particles().vel[1].x;
    // the first touch comes when the gap of 0.25 d has closed at the relative speed 1
    let (t, vb, va) = collide(&mut w, 0, 1, Vec3::new(-1.0, 0.0, 0.0));
    assert!((t - tc).abs() < 0.01 * tc, "contact time {t} vs {tc}");
    assert!(
        (-va / vb - e).abs() < 0.01 * e,
        "restitution {} vs {e}",
        -va / vb
    );
    let p1 = m1 * w.particles().vel[0].x + m2 * w.particles().vel[1].x;
    assert!((p1 - p0).abs() < 1e-12, "momentum {p0} → {p1}");
}

/// A non-default top-plate mass M = 2 enters the plate's equation of motion: with no grain
/// touching it, the load p Lx Ly = 1 accelerates it downward at 1/M (velocity Verlet is exact
/// for a constant force: 1e-9 is round-off), and the spring k = 1 makes x oscillate with the
/// period 2π sqrt(M/k) = 8.886 (Verlet's period error is (ωdt)²/24 ~ 2e-8 here; the zero
/// crossings are interpolated linearly, good to ~1e-6 of the period: 1e-4 has room).
#[test]
fn the_top_plate_moves_with_its_configured_mass() {
    let plate_world = |pressure: f64, spring_k: f64| {
        let mut c = free_config();
        c.integration.dt = 1e-3;
        c.system.top_plate_mass = Some(2.0);
        c.drive.pressure = pressure;
        c.drive.spring_k = spring_k;
        // one grain resting far from both plates
        let g = vec![grain(Vec3::new(10.0, 2.5, 3.0), Vec3::zeros())];
        world_with(c, g, 12.0)
    };
    // free fall under the load for 2 time units (1 d: the grain is 8 d below)
    let mut w = plate_world(0.01, 0.0);
    assert_eq!(w.top().mass, 2.0);
    let load = w.pressure() * w.periodic_box().lx * w.periodic_box().ly;
    let (z0, t0) = (w.top().pos.z, w.time());
    w.step_n(2000);
    let tf = w.time() - t0;
    let expect = z0 - 0.5 * load / 2.0 * tf * tf;
    assert!(
        (w.top().pos.z - expect).abs() < 1e-9,
        "free fall {} vs {expect}",
        w.top().pos.z
    );
    assert_eq!(
        w.loads().top_contact.norm(),
        0.0,
        "nothing may touch the plate"
    );
    // the spring alone: x oscillates about the tether
    let mut w = plate_world(0.0, 1.0);
    w.top_mut().pos.x += 0.1;
    let t0 = w.time();
    let mut crossings = Vec::new();
    let mut prev = w.spring_force();
    while w.time() < t0 + 30.0 {
        w.step();
        let f = w.spring_force();
        if prev * f < 0.0 {
            crossings.push(w.time() - w.dt() * f / (f - prev));
        }
        prev = f;
        assert_eq!(
            w.loads().top_contact.norm(),
            0.0,
            "nothing may touch the plate"
        );
    }
    assert!(crossings.len() >= 6, "{crossings:?}");
    let half_periods: Vec<f64> = crossings.windows(2).map(|p| p[1] - p[0]).collect();
    let period = 2.0 * half_periods.iter().sum::<f64>() / half_periods.len() as f64;
    let expect = 2.0 * std::f64::consts::PI * 2.0f64.sqrt();
    assert!(
        (period - expect).abs() < 1e-4 * expect,
        "period {period} vs {expect}"
    );
}
