//! The normal modes of a stuck state: the engine's contact list linearised into a network
//! ([`super::modes_la`]): every touching pair's normal spring k_n with its prestress term and
//! its tangential spring k_t (dropped at the Coulomb cap: a sliding contact has no tangential
//! incremental stiffness), the back faces' springs on the grains they push, the drive spring
//! k_m on the plate's x; grains' translations and rotations, the top plate's three
//! translations with its mass M, the bottom plate fixed. The dashpots (γ_n, γ_t) give each
//! mode's damping to first order.
//!
//! Which modes a knock excites: two copies of the state with the drive stopped, one knocked,
//! run side by side; their velocity difference (the knock's response, the creep both share
//! removed) projected on the modes at [`OVERLAP_SAMPLES`] instants over
//! [`OVERLAP_SPAN`] time units (about one ring period, so a mode's kinetic share is averaged
//! over its phase). The mode with the largest mean share above the ring floor is "the excited
//! mode" by kinetic energy.
//!
//! What the seismometer hears: the bottom plate's normal force after the same knock,
//! synthesised from the modes ([`super::synthesis`]: each mode's drive by the knock, its
//! modal damping and its coupling to the wall), sampled and fitted exactly as the ring-down
//! samples and fits its trace; beside it the state's own ring-down (a knocked copy stepped by
//! the engine). Their dominant ω is the comparison of the two measurements.
//!
//! Units: ω in rad per time unit, Γ in 1 per time unit, shapes mass-normalised (φᵀMφ = 1, in
//! d·m^{1/2}).

use super::fit::fit_damped_sinusoids;
use super::modes_la::{
    dense_bytes, modes_near, normal_modes_threads, Body, Component, ContactLink, Dof, Modes,
    Network, Other, Solver,
};
use super::ringdown::{
    bottom_normal_force, dominant, Knock, RingdownOptions, MIN_RING_OMEGA, PULSE_DURATION,
};
use super::synthesis::{modal_ring, Excitation};
use crate::engine::{Body as SphereBody, Stepper, World};
use anyhow::{bail, Result};
use serde::Serialize;

/// Largest memory the dense eigensolver may use [bytes] (the default state needs about
/// 0.8 GB: two 6 600 × 6 600 matrices).
pub const MODES_MEMORY_BUDGET: usize = 6 << 30;
/// Instants at which the knock's response is projected on the modes.
pub const OVERLAP_SAMPLES: usize = 16;
/// The time they span, starting [`OVERLAP_FROM`] after the knock [time units].
pub const OVERLAP_SPAN: f64 = 2.0;
/// When the projection starts after the knock [time units].
pub const OVERLAP_FROM: f64 = 0.5;

/// What went into the network.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Census {
    /// Touching contacts.
    pub contacts: usize,
    /// Of them, with the top plate and the bottom plate.
    pub plate_contacts: usize,
    /// Of them, at the Coulomb cap (tangential spring dropped).
    pub sliding: usize,
    /// Grains pushed by a back face.
    pub face_springs: usize,
    /// Grains with no contact at all (rattlers: zero-frequency modes).
    pub free_grains: usize,
}

/// The linearised network of a world's contacts (see the module doc).
pub(crate) fn network_of(w: &World) -> Result<(Network, Census)> {
    let law = &w.law;
    if law.hertz {
        bail!("modes: the linearisation is for the Hookean law (contact.law = \"hooke\"), not the Hertzian");
    }
    let p = &w.particles;
    let n = w.n_grains;
    let mut net = Network::new(
        p.mass[..n].to_vec(),
        p.radius[..n].to_vec(),
        Some(w.top.mass),
    )
    .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
    let nl = &w.neighbors;
    let mut census = Census {
        contacts: 0,
        plate_contacts: 0,
        sliding: 0,
        face_springs: 0,
        free_grains: 0,
    };
    let mut touched = vec![false; n];
    for k in 0..nl.len() {
        let (mut i, mut j) = (nl.pair_i[k] as usize, nl.pair_j[k] as usize);
        if p.body[i] != SphereBody::Grain {
            std::mem::swap(&mut i, &mut j);
        }
        if p.body[i] != SphereBody::Grain {
            continue;
        }
        let d = w.bx.min_image(p.pos[i] - p.pos[j]);
        let r = d.norm();
        let overlap = nl.radsum[k] - r;
        if overlap <= 0.0 || r <= 0.0 {
            continue;
        }
        let nrm = d / r;
        let other = match p.body[j] {
            SphereBody::Grain => Other::Grain(j),
            SphereBody::Top => Other::Plate,
            SphereBody::Bottom => Other::Fixed,
        };
        let f_n = law.kn * overlap;
        let sliding = law.kt * nl.shear[k].norm() >= (1.0 - 1e-6) * law.mu * f_n;
        census.contacts += 1;
        census.plate_contacts += usize::from(!matches!(other, Other::Grain(_)));
        census.sliding += usize::from(sliding);
        touched[i] = true;
        if let Other::Grain(j) = other {
            touched[j] = true;
        }
        net.add_contact(ContactLink {
            i,
            j: other,
            n: [nrm.x, nrm.y, nrm.z],
            r,
            r_i: p.radius[i],
            r_j: p.radius[j],
            f_n,
            k_n: law.kn,
            k_t: law.kt,
            m_eff: nl.m_eff[k],
            gamma_n: law.gamma_n,
            gamma_t: law.gamma_t,
            sliding,
        })
        .map_err(|e| anyhow::anyhow!("modes: contact {k}: {e}"))?;
    }
    let kf = w.config.contact.back_face_stiffness();
    let (zb, zt) = (w.bottom.face_z, w.top.face_z());
    for (g, touched_g) in touched.iter_mut().enumerate() {
        let (rg, z) = (p.radius[g], p.pos[g].z);
        if rg - (z - zb) > 0.0 {
            net.add_face_spring(g, false, kf)
                .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
            census.face_springs += 1;
            *touched_g = true;
        }
        if rg - (zt - z) > 0.0 {
            net.add_face_spring(g, true, kf)
                .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
            census.face_springs += 1;
            *touched_g = true;
        }
    }
    net.add_drive_spring(w.drive.spring_k)
        .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
    census.free_grains = touched.iter().filter(|t| !**t).count();
    Ok((net, census))
}

/// A world's generalised velocity on the network's rows: each grain's v and ω, then the top
/// plate's v.
pub fn velocity_field(w: &World) -> Vec<f64> {
    let n = w.n_grains;
    let p = &w.particles;
    let mut v = Vec::with_capacity(6 * n + 3);
    for g in 0..n {
        v.extend_from_slice(&[p.vel[g].x, p.vel[g].y, p.vel[g].z]);
        v.extend_from_slice(&[p.omega[g].x, p.omega[g].y, p.omega[g].z]);
    }
    v.extend_from_slice(&[w.top.vel.x, w.top.vel.y, w.top.vel.z]);
    v
}

/// One mode's figures.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ModeFigures {
    /// Index in ascending ω.
    pub index: usize,
    /// Angular frequency [rad/time].
    pub omega: f64,
    /// Participation ratio over the grains' translations (1: all alike, 1/N: one grain).
    #[schema(nullable)]
    pub participation_ratio: f64,
    /// Share of the grains' translational amplitude along z.
    #[schema(nullable)]
    pub z_polarisation: f64,
    /// Share of the mode's kinetic energy in the top plate.
    #[schema(nullable)]
    pub plate_participation: f64,
    /// Decay rate of its amplitude from the dashpots, Γ = φᵀCφ/2 [1/time].
    #[schema(nullable)]
    pub gamma: f64,
    /// Damping ratio ζ = Γ/ω.
    #[schema(nullable)]
    pub zeta: f64,
    /// Mean share of the knock's response kinetic energy in this mode (if a knock was given).
    #[schema(nullable)]
    pub excitation: f64,
}

/// The normal modes of a state and the modes a knock excites.
#[derive(Debug, Clone, Serialize)]
pub struct ModesReport {
    /// The state's time [time units].
    pub t: f64,
    /// Eq. (1)'s ω_AF [rad/time].
    pub omega_af_eq1: f64,
    /// The confining pressure [k_m/d] and the plates' area Lx·Ly [d²].
    pub pressure: f64,
    pub area: f64,
    /// What went into the network.
    pub census: Census,
    /// Degrees of freedom in all, and solved (after the free rows are dropped).
    pub dofs: usize,
    /// Rows solved.
    pub dofs_solved: usize,
    /// Rows dropped as free (zero-frequency modes).
    pub dofs_dropped: usize,
    /// Numerically zero eigenvalues among the solved.
    pub zero_modes: usize,
    /// Negative eigenvalues (from the prestress term), and the most negative λ.
    pub unstable_modes: usize,
    /// The most negative eigenvalue λ = ω² [1/time²], if any.
    pub most_negative_lambda: Option<f64>,
    /// Solver and time [s].
    pub solver: String,
    /// Wall-clock seconds of the eigensolve.
    pub solve_s: f64,
    /// The knock whose response was projected, if any.
    pub kick: Option<Knock>,
    /// Share of the response's energy in the free rows (not in any solved mode).
    pub excitation_outside: f64,
    /// Share of the response's energy in the solved modes of zero frequency.
    pub excitation_zero: f64,
    /// The excited mode (the largest mean excitation with ω above 0.15π).
    pub excited: Option<ModeFigures>,
    /// The 12 most excited modes, most first.
    pub most_excited: Vec<ModeFigures>,
    /// The mode with the largest plate participation (the plate bouncing on the packing).
    pub plate_mode: Option<ModeFigures>,
    /// The ring the modes play at the seismometer beside the state's own ring-down (if a
    /// knock was given).
    pub seismometer: Option<SeismometerRing>,
    /// Every mode with ω > 0, ascending (for the density of states).
    pub modes: Vec<ModeFigures>,
}

/// One mode's share of the synthesised seismogram.
#[derive(Debug, Clone, Serialize)]
pub struct LoudMode {
    /// Index in ascending ω.
    pub index: usize,
    /// Angular frequency [rad/time] and modal decay rate [1/time].
    pub omega: f64,
    pub gamma: f64,
    /// Its part's ∫F² over the fitted span, over the sum of all parts'.
    pub share: f64,
}

/// The bottom plate's normal force after the knock as the modes play it (modal synthesis) and
/// as the engine rings it (the state's ring-down), sampled, spanned and fitted alike.
#[derive(Debug, Clone, Serialize)]
pub struct SeismometerRing {
    /// Sampling interval [time units], the fitted span's start and end after the knock.
    pub sample_every: f64,
    pub fit_from: f64,
    pub horizon: f64,
    /// The synthesised trace's dominant fitted mode (the ring-down's rule): ω [rad/time],
    /// Γ [1/time], Q; `None` if the fit found no mode above the ring floor.
    pub omega: Option<f64>,
    pub gamma: Option<f64>,
    pub q: Option<f64>,
    /// rms(trace − model)/rms(trace) of that fit.
    pub residual: f64,
    /// The modes whose parts carry the most of the synthesised trace's energy, loudest first
    /// (12 at most).
    pub loudest: Vec<LoudMode>,
    /// Share of the wall's coupling Σ(β² + βc²) in the unstable modes and in the zero modes,
    /// both left out of the synthesis.
    pub unstable_coupling: f64,
    pub zero_coupling: f64,
    /// For a pressure step: the synthesis's limit at t → ∞ [k_m d] (statics says Δp·Lx·Ly:
    /// the packing carries the extra load to the bottom plate whole).
    pub static_limit: Option<f64>,
    /// The engine's response to the knock (a knocked copy's bottom normal force less a calm
    /// copy's), fitted alike: its dominant mode.
    pub response_omega: Option<f64>,
    pub response_gamma: Option<f64>,
    /// The knocked copy's own trace fitted alike (what `ringdown` fits): its dominant mode.
    pub ring_omega: Option<f64>,
    pub ring_gamma: Option<f64>,
    /// (ω_synthesis − ω_response)/ω_response: the agreement of the two measurements.
    pub omega_rel_diff: Option<f64>,
    /// Γ_synthesis/Γ_response.
    pub gamma_ratio: Option<f64>,
    /// (ω_synthesis − ω_ring)/ω_ring.
    pub ring_rel_diff: Option<f64>,
    /// (ω of the mode the knock excites most, by kinetic energy − ω_ring)/ω_ring.
    pub excited_rel_diff: Option<f64>,
    /// The traces from the knock, every `sample_every`: the synthesised δF, the engine's
    /// response (knocked less calm) and the knocked copy's force less its value at the
    /// knock [k_m d].
    #[serde(skip)]
    pub traces: Vec<(f64, f64, f64, f64)>,
}

/// The shape of one mode on the grains, for the lab to animate: per grain the translation
/// (normalised so the largest is 1) and the plate's.
#[derive(Debug, Clone, Serialize)]
pub struct ModeShape {
    /// The mode's ω [rad/time].
    pub omega: f64,
    /// Per grain (in the state's order) the displacement [relative: the largest is 1].
    pub grains: Vec<[f64; 3]>,
    /// The top plate's.
    pub plate: [f64; 3],
}

/// A knocked copy of a state and a calm one, both with the drive stopped, stepped side by
/// side; a pressure pulse ends [`PULSE_DURATION`] after the knock, as the ring-down's does.
struct KnockedPair {
    hit: World,
    calm: World,
    p0: f64,
    /// Steps left until a pulse ends (`None`: no pulse, or it has ended).
    pulse_left: Option<u64>,
    stepper: Stepper,
}

impl KnockedPair {
    fn new(w: &World, knock: Knock) -> Self {
        let mut calm = w.clone();
        calm.set_drive_velocity(0.0);
        let mut hit = calm.clone();
        let p0 = hit.pressure;
        knock.apply(&mut hit);
        let pulse_left = matches!(knock, Knock::PressurePulse(_))
            .then(|| (PULSE_DURATION / w.dt()).round().max(1.0) as u64);
        Self {
            hit,
            calm,
            p0,
            pulse_left,
            stepper: Stepper::new(1),
        }
    }

    /// `n` steps of both (the knocked copy's split where its pulse ends).
    fn step(&mut self, n: u64) {
        let mut rest = n;
        if let Some(left) = self.pulse_left {
            let k = left.min(n);
            self.stepper.step_n(&mut self.hit, k);
            rest -= k;
            self.pulse_left = Some(left - k).filter(|&l| l > 0);
            if self.pulse_left.is_none() {
                self.hit.set_pressure(self.p0);
            }
        }
        self.stepper.step_n(&mut self.hit, rest);
        self.stepper.step_n(&mut self.calm, n);
    }
}

/// The response of a state to a knock: the velocity difference between a knocked copy and an
/// unknocked one (both with the drive stopped) at `OVERLAP_SAMPLES` instants.
fn knock_response(w: &World, knock: Knock) -> Vec<Vec<f64>> {
    let dt = w.dt();
    let first = (OVERLAP_FROM / dt).round() as u64;
    let gap = ((OVERLAP_SPAN / OVERLAP_SAMPLES as f64) / dt)
        .round()
        .max(1.0) as u64;
    let mut pair = KnockedPair::new(w, knock);
    pair.step(first);
    let mut out = Vec::with_capacity(OVERLAP_SAMPLES);
    for _ in 0..OVERLAP_SAMPLES {
        let (a, b) = (velocity_field(&pair.hit), velocity_field(&pair.calm));
        out.push(a.iter().zip(&b).map(|(x, y)| x - y).collect());
        pair.step(gap);
    }
    out
}

/// Where a computation of the modes is ([`modes_of_observed`]'s progress).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum ModesPhase {
    /// Following a copy of a slipping state to the end of its slip (the lab's).
    FindingStick,
    /// Linearising the contact network.
    Network,
    /// The dense eigensolve of this many degrees of freedom (it cannot be interrupted).
    Solving { dofs: usize },
    /// Projecting the knock's response on the modes, and (if asked) the seismometer's ring.
    Projecting,
}

/// One of the modes nearest a frequency ([`modes_near_of`]).
#[derive(Debug, Clone, Serialize)]
pub struct NearMode {
    /// Angular frequency [rad/time].
    pub omega: f64,
    /// Participation ratio (of the grains' kinetic energy; 1/N for one grain alone, about
    /// 1 for all alike).
    pub participation_ratio: f64,
    /// Share of the mode's kinetic energy in z motion.
    pub z_polarisation: f64,
    /// Share of the mode's kinetic energy in the top plate.
    pub plate_participation: f64,
}

/// What [`modes_near_of`] found and what it cost.
#[derive(Debug, Clone, Serialize)]
pub struct NearModes {
    /// The frequency looked near [rad/time].
    pub omega_near: f64,
    /// Grains of the state.
    pub n_grains: usize,
    /// Degrees of freedom solved (after the empty rows are dropped).
    pub dofs_solved: usize,
    /// The modes, ascending in ω.
    pub modes: Vec<NearMode>,
    /// Wall time of the linearisation [s].
    pub network_s: f64,
    /// Wall time of the factorisation and the eigensolve [s].
    pub solve_s: f64,
    /// Bytes the dense solve of the same problem would need at its peak (faer, 2 threads).
    pub dense_bytes: usize,
}

/// The `count` normal modes of the stuck state `w` nearest `omega_near` [rad/time], by the
/// sparse shift-and-invert solver ([`super::modes_la::modes_near`]) within `budget` bytes of
/// factor: for states whose dense solve ([`modes_of`]) would not fit in memory.
pub(crate) fn modes_near_of(
    w: &World,
    omega_near: f64,
    count: usize,
    budget: usize,
) -> Result<NearModes> {
    let clock = std::time::Instant::now();
    let (net, _) = network_of(w)?;
    let network_s = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let modes =
        modes_near(&net, omega_near, count, budget).map_err(|e| anyhow::anyhow!("modes: {e}"))?;
    let solve_s = clock.elapsed().as_secs_f64();
    let figures = |k: usize| -> Result<NearMode> {
        let f = |r: Result<f64, _>| r.map_err(|e| anyhow::anyhow!("modes: {e}"));
        Ok(NearMode {
            omega: modes.omega[k],
            participation_ratio: f(modes.participation_ratio(k))?,
            z_polarisation: f(modes.z_polarisation(k))?,
            plate_participation: f(modes.plate_participation(k))?,
        })
    };
    Ok(NearModes {
        omega_near,
        n_grains: w.n_grains(),
        dofs_solved: modes.dofs.len(),
        modes: (0..modes.len()).map(figures).collect::<Result<_>>()?,
        network_s,
        solve_s,
        dense_bytes: dense_bytes(modes.dofs.len(), Solver::Faer, Some(2)),
    })
}

/// The message of a computation of the modes stopped by its cancel flag.
pub const MODES_CANCELLED: &str = "cancelled";

/// The normal modes of `w` with their figures, and the modes `knock` excites (if given), with
/// the seismometer's ring beside the state's own ring-down. `threads`: the eigensolver's
/// (faer's) threads.
pub(crate) fn modes_of(
    w: &World,
    knock: Option<Knock>,
    threads: usize,
    budget: usize,
) -> Result<(ModesReport, Modes)> {
    let never = std::sync::atomic::AtomicBool::new(false);
    modes_of_observed(w, knock, true, threads, budget, &never, &mut |_| {})
}

/// [`modes_of`], telling `progress` each phase as it starts and stopping (with
/// [`MODES_CANCELLED`]) at the next phase once `cancel` is set; `seismometer: false` leaves
/// out the seismometer's ring (a ring-down of the state and the modal synthesis).
pub(crate) fn modes_of_observed(
    w: &World,
    knock: Option<Knock>,
    seismometer: bool,
    threads: usize,
    budget: usize,
    cancel: &std::sync::atomic::AtomicBool,
    progress: &mut dyn FnMut(ModesPhase),
) -> Result<(ModesReport, Modes)> {
    let stopped = || cancel.load(std::sync::atomic::Ordering::Relaxed);
    progress(ModesPhase::Network);
    let (net, census) = network_of(w)?;
    if stopped() {
        bail!(MODES_CANCELLED);
    }
    progress(ModesPhase::Solving { dofs: net.dofs() });
    let clock = std::time::Instant::now();
    let modes = normal_modes_threads(&net, Solver::Faer, budget, Some(threads.max(1)))
        .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
    let solve_s = clock.elapsed().as_secs_f64();
    if stopped() {
        bail!(MODES_CANCELLED);
    }
    progress(ModesPhase::Projecting);
    let damping = net.damping();
    let mut excitation = vec![0.0; modes.len()];
    let mut outside = 0.0;
    if let Some(k) = knock {
        let samples = knock_response(w, k);
        let mass = net.mass_diagonal();
        for v in &samples {
            let e: f64 = v.iter().zip(&mass).map(|(x, m)| m * x * x).sum();
            if e <= 0.0 {
                continue;
            }
            let c = modes
                .overlap(v)
                .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
            for (x, ck) in excitation.iter_mut().zip(&c) {
                *x += ck * ck / e / samples.len() as f64;
            }
            // the free rows' share computed on its own (not as what the modes leave), so that
            // the shares adding up to 1 checks the projection
            let free = modes
                .dropped_energy(&net, v)
                .map_err(|e| anyhow::anyhow!("modes: {e}"))?;
            outside += free / e / samples.len() as f64;
        }
    }
    let mut modal = Vec::with_capacity(modes.len());
    for k in 0..modes.len() {
        modal.push(if modes.omega[k] > 0.0 {
            Some(
                modes
                    .modal_damping(k, &damping)
                    .map_err(|e| anyhow::anyhow!("modes: {e}"))?,
            )
        } else {
            None
        });
    }
    let mut figures = Vec::new();
    let mut excitation_zero = 0.0;
    for (k, &share) in excitation.iter().enumerate() {
        let w_k = modes.omega[k];
        let Some(md) = modal[k].filter(|_| w_k > 0.0) else {
            excitation_zero += share;
            continue;
        };
        let get = |r: Result<f64, _>| r.unwrap_or(f64::NAN);
        figures.push(ModeFigures {
            index: k,
            omega: w_k,
            participation_ratio: get(modes.participation_ratio(k)),
            z_polarisation: get(modes.z_polarisation(k)),
            plate_participation: get(modes.plate_participation(k)),
            gamma: md.gamma,
            zeta: md.zeta.unwrap_or(f64::NAN),
            excitation: share,
        });
    }
    let mut by_excitation: Vec<&ModeFigures> = figures.iter().collect();
    by_excitation.sort_by(|a, b| b.excitation.total_cmp(&a.excitation));
    let excited = knock.and_then(|_| {
        by_excitation
            .iter()
            .find(|m| m.omega > MIN_RING_OMEGA)
            .map(|m| (*m).clone())
    });
    let most_excited = if knock.is_some() {
        by_excitation
            .iter()
            .take(12)
            .map(|m| (*m).clone())
            .collect()
    } else {
        Vec::new()
    };
    let plate_mode = figures
        .iter()
        .max_by(|a, b| a.plate_participation.total_cmp(&b.plate_participation))
        .cloned();
    let seismometer = match knock.filter(|_| seismometer) {
        Some(k) => {
            let gamma: Vec<f64> = modal
                .iter()
                .map(|m| m.as_ref().map_or(0.0, |m| m.gamma))
                .collect();
            let mut s = seismometer_ring(w, &net, &modes, &gamma, k)?;
            s.excited_rel_diff = match (&excited, s.ring_omega) {
                (Some(m), Some(r)) => Some((m.omega - r) / r),
                _ => None,
            };
            Some(s)
        }
        None => None,
    };
    let report = ModesReport {
        t: w.time(),
        omega_af_eq1: w.omega_af(),
        pressure: w.pressure,
        area: w.bx.lx * w.bx.ly,
        census,
        dofs: net.dofs(),
        dofs_solved: modes.dofs.len(),
        dofs_dropped: modes.dropped.len(),
        zero_modes: modes.n_zero,
        unstable_modes: modes.n_unstable,
        most_negative_lambda: modes.most_negative,
        solver: format!("faer dense self-adjoint eigendecomposition, {threads} threads"),
        solve_s,
        kick: knock,
        excitation_outside: outside,
        excitation_zero,
        excited,
        most_excited,
        plate_mode,
        seismometer,
        modes: figures,
    };
    Ok((report, modes))
}

/// The knock as the linear network takes it: a velocity on the plate's row, or the pressure
/// change's force on the plate's z (−Δp·Lx·Ly, downwards for a rise), with its duration.
fn knock_drive(w: &World, net: &Network, knock: Knock) -> Result<(Vec<f64>, Option<Option<f64>>)> {
    let row = |c: Component| {
        net.dof_index(Dof {
            body: Body::Plate,
            component: c,
        })
        .map_err(|e| anyhow::anyhow!("modes: {e}"))
    };
    let mut x = vec![0.0; net.dofs()];
    let area = w.bx.lx * w.bx.ly;
    Ok(match knock {
        Knock::PlateVz(a) => {
            x[row(Component::Uz)?] = a;
            (x, None)
        }
        Knock::PlateVx(a) => {
            x[row(Component::Ux)?] = a;
            (x, None)
        }
        Knock::PressureStep(a) => {
            x[row(Component::Uz)?] = -a * w.pressure * area;
            (x, Some(None))
        }
        Knock::PressurePulse(a) => {
            x[row(Component::Uz)?] = -a * w.pressure * area;
            (x, Some(Some(PULSE_DURATION)))
        }
    })
}

/// The synthesised seismogram of `knock` on `w`'s modes beside the state's own ring-down.
fn seismometer_ring(
    w: &World,
    net: &Network,
    modes: &Modes,
    gamma: &[f64],
    knock: Knock,
) -> Result<SeismometerRing> {
    let opts = RingdownOptions {
        knock,
        states: 1,
        ..RingdownOptions::default()
    };
    let dt = opts.sample_every;
    let n = (opts.horizon / dt).round() as usize;
    let (b, b_c) = net.wall_normal_force_rows();
    let (x, force) = knock_drive(w, net, knock)?;
    let drive = match force {
        None => Excitation::Velocity(&x),
        Some(duration) => Excitation::Force {
            force: &x,
            duration,
        },
    };
    let mass = net.mass_diagonal();
    let synth = modal_ring(modes, gamma, &mass, (&b, &b_c), drive, dt, n, opts.fit_from)
        .map_err(|e| anyhow::anyhow!("modes: synthesis: {e}"))?;
    let skip = (opts.fit_from / dt).round() as usize;
    let span = opts.horizon - opts.fit_from;
    let (fitted, residual) = match fit_damped_sinusoids(&synth.trace[skip..], dt, &opts.fit) {
        Ok(f) => (dominant(&f.modes, span), f.residual),
        Err(_) => (None, f64::NAN),
    };
    let total: f64 = synth.terms.iter().map(|t| t.energy).sum();
    let mut terms = synth.terms.clone();
    terms.sort_by(|a, b| b.energy.total_cmp(&a.energy));
    let loudest = terms
        .iter()
        .take(12)
        .map(|t| LoudMode {
            index: t.index,
            omega: t.omega,
            gamma: t.gamma,
            share: if total > 0.0 { t.energy / total } else { 0.0 },
        })
        .collect();
    // the engine's answer to the same knock: a knocked copy and a calm one (both with the
    // drive stopped); the knocked one's trace is what the ring-down fits, their difference is
    // the knock's response without what the state does by itself (a state just out of a slip
    // still rings from it, as loud as the knock's response)
    let (hit, calm) = knocked_and_calm(w, knock, dt, n);
    let response: Vec<f64> = hit.iter().zip(&calm).map(|(a, b)| a - b).collect();
    let fit_of = |x: &[f64]| {
        fit_damped_sinusoids(&x[skip.min(x.len())..], dt, &opts.fit)
            .ok()
            .and_then(|f| dominant(&f.modes, span))
    };
    let ring = fit_of(&hit);
    let answer = fit_of(&response);
    let f0 = hit.first().copied().unwrap_or(0.0);
    let traces = synth
        .trace
        .iter()
        .enumerate()
        .map(|(m, &f)| {
            let at = |x: &[f64], base: f64| x.get(m).map_or(f64::NAN, |v| v - base);
            (m as f64 * dt, f, at(&response, 0.0), at(&hit, f0))
        })
        .collect();
    let rel = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if b != 0.0 => Some((a - b) / b),
        _ => None,
    };
    let omega = fitted.as_ref().map(|m| m.omega);
    let gamma = fitted.as_ref().map(|m| m.gamma);
    let response_omega = answer.as_ref().map(|m| m.omega);
    let response_gamma = answer.as_ref().map(|m| m.gamma);
    Ok(SeismometerRing {
        sample_every: dt,
        fit_from: opts.fit_from,
        horizon: opts.horizon,
        omega,
        gamma,
        q: fitted.as_ref().map(|m| m.q),
        residual,
        loudest,
        unstable_coupling: synth.unstable_coupling,
        zero_coupling: synth.zero_coupling,
        static_limit: synth.static_limit,
        response_omega,
        response_gamma,
        ring_omega: ring.as_ref().map(|m| m.omega),
        ring_gamma: ring.as_ref().map(|m| m.gamma),
        omega_rel_diff: rel(omega, response_omega),
        gamma_ratio: match (gamma, response_gamma) {
            (Some(a), Some(b)) if b != 0.0 => Some(a / b),
            _ => None,
        },
        ring_rel_diff: rel(omega, ring.as_ref().map(|m| m.omega)),
        excited_rel_diff: None,
        traces,
    })
}

/// The bottom plate's normal force of a knocked copy of `w` and of a calm one (both with the
/// drive stopped), `n + 1` samples `every` apart from the knock, as the ring-down records it.
fn knocked_and_calm(w: &World, knock: Knock, every: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let steps = (every / w.dt()).round().max(1.0) as u64;
    let mut pair = KnockedPair::new(w, knock);
    let (mut a, mut b) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
    for k in 0..=n {
        if k > 0 {
            pair.step(steps);
        }
        a.push(bottom_normal_force(&pair.hit));
        b.push(bottom_normal_force(&pair.calm));
    }
    (a, b)
}

/// Mode `k`'s shape on the grains and the plate (translations, the largest 1).
pub(crate) fn mode_shape(modes: &Modes, k: usize, n_grains: usize) -> Result<ModeShape> {
    let mut grains = vec![[0.0; 3]; n_grains];
    let mut plate = [0.0; 3];
    let col = modes.shapes.column(k);
    for (d, x) in modes.dofs.iter().zip(col.iter()) {
        if !d.component.is_translation() {
            continue;
        }
        let a = d.component.axis();
        match d.body {
            Body::Grain(g) if g < n_grains => grains[g][a] = *x,
            Body::Plate => plate[a] = *x,
            _ => {}
        }
    }
    let top = grains
        .iter()
        .chain(std::iter::once(&plate))
        .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
        .fold(0.0, f64::max);
    if top > 0.0 {
        for v in grains.iter_mut().chain(std::iter::once(&mut plate)) {
            v.iter_mut().for_each(|x| *x /= top);
        }
    }
    Ok(ModeShape {
        omega: modes.omega.get(k).copied().unwrap_or(f64::NAN),
        grains,
        plate,
    })
}
