//! The ring-down: knock a stuck fault and listen. From a stick state, an exact copy with the
//! drive stopped (V = 0, the spring's far end held: the replica of Eq. (2)) is knocked — a
//! velocity impulse on the top plate along z or x, a step of the confining pressure, or a short
//! pressure pulse — and followed for a horizon. Recorded every `sample_every`: the bottom
//! plate's total normal force (its spheres' contacts and its back face: the fault's
//! seismometer), the top plate's, the top plate's z, v_z and x, and the grains' kinetic energy.
//! Each trace, from `fit_from` after the knock, is fitted as a sum of damped sinusoids
//! ([`super::fit`]); the dominant mode of the seismometer (of the modes above
//! [`MIN_RING_OMEGA`], the one that carries the most of the signal's energy over the fitted
//! span, [`dominant`]) is the state's ring, ω_ring. Over the states: mean ± standard error of
//! ω_ring and its decay rate Γ, and of the harmonics found.
//!
//! Beside the fit: the ring's Hann-windowed power spectrum, Eq. (2)'s Ĉ of the knocked replica
//! (C(τ) from the grains' velocities at `correlation_from` after the knock, accumulated as the
//! copy runs, so no velocity frames are kept), and how far the knock left the linear regime:
//! contacts that opened or closed and the share of contacts at their Coulomb cap, before and
//! at the end of the ring.
//!
//! Units: time in sqrt(m/k_m), forces in k_m d, ω in rad per time unit, Γ in 1 per time unit
//! (an amplitude decays as e^{−Γt}).

use super::fit::{fit_damped_sinusoids, FitOptions, Mode};
use crate::engine::{Stepper, Vec3, World};
use crate::measure::cores::Cores;
use crate::measure::scan::{mean_se, stick_states};
use crate::measure::spectrum::{spectrum_of_correlation, SpectrumOptions};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::atomic::AtomicBool;

/// Lowest angular frequency a ring may have [rad/time]: 0.15π, below it creep and slow
/// relaxation (the spectral figures' low band).
pub const MIN_RING_OMEGA: f64 = 0.15 * PI;
/// Largest horizon of one knocked copy [time units].
pub const MAX_HORIZON: f64 = 400.0;
/// Largest number of states of one ring-down.
pub const MAX_STATES: usize = 50;
/// Budget of one ring-down: states × horizon, and the run that collects the states, at most
/// this much simulated time [time units] (about 15 minutes of one core).
pub const MAX_STEPPING: f64 = 5_000.0;
/// Largest velocity impulse [d/time]: 100 times the drive's V.
pub const MAX_PLATE_KICK: f64 = 1.0;
/// Largest relative pressure step or pulse.
pub const MAX_PRESSURE_KICK: f64 = 0.5;
/// Length of a pressure pulse [time units]: short beside the ring's period (≈ 2).
pub const PULSE_DURATION: f64 = 0.05;

/// How the fault is knocked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "form", content = "size", rename_all = "kebab-case")]
pub enum Knock {
    /// The top plate's z velocity changed by this much [d/time] (negative: downwards).
    PlateVz(f64),
    /// The top plate's x velocity changed by this much [d/time].
    PlateVx(f64),
    /// The confining pressure multiplied by 1 + a from the knock on.
    PressureStep(f64),
    /// The confining pressure multiplied by 1 + a for [`PULSE_DURATION`].
    PressurePulse(f64),
}

impl Knock {
    /// Its size (the number after the colon).
    pub fn size(&self) -> f64 {
        match *self {
            Knock::PlateVz(a)
            | Knock::PlateVx(a)
            | Knock::PressureStep(a)
            | Knock::PressurePulse(a) => a,
        }
    }

    /// The same form with its size multiplied by `f`.
    pub fn scaled(&self, f: f64) -> Knock {
        match *self {
            Knock::PlateVz(a) => Knock::PlateVz(a * f),
            Knock::PlateVx(a) => Knock::PlateVx(a * f),
            Knock::PressureStep(a) => Knock::PressureStep(a * f),
            Knock::PressurePulse(a) => Knock::PressurePulse(a * f),
        }
    }

    /// Its name as the command line writes it (`plate-vz:0.01`).
    pub fn label(&self) -> String {
        let form = match self {
            Knock::PlateVz(_) => "plate-vz",
            Knock::PlateVx(_) => "plate-vx",
            Knock::PressureStep(_) => "pressure-step",
            Knock::PressurePulse(_) => "pressure-pulse",
        };
        format!("{form}:{}", self.size())
    }

    /// Refused unless finite, non-zero and within its bound.
    pub fn validate(&self) -> Result<(), String> {
        let a = self.size();
        let (bound, unit) = match self {
            Knock::PlateVz(_) | Knock::PlateVx(_) => (MAX_PLATE_KICK, "d/time"),
            _ => (MAX_PRESSURE_KICK, "(relative to p₀)"),
        };
        if !a.is_finite() || a == 0.0 || a.abs() > bound {
            return Err(format!(
                "kick {}: the size must be a finite non-zero number with |a| ≤ {bound} {unit}",
                self.label()
            ));
        }
        Ok(())
    }

    /// Knock a world (a copy), at its current time.
    pub(crate) fn apply(&self, w: &mut World) {
        match *self {
            Knock::PlateVz(a) => w.top.vel.z += a,
            Knock::PlateVx(a) => w.top.vel.x += a,
            Knock::PressureStep(a) | Knock::PressurePulse(a) => {
                let p = w.pressure * (1.0 + a);
                w.set_pressure(p);
            }
        }
    }
}

impl std::str::FromStr for Knock {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (form, size) = s.split_once(':').ok_or_else(|| {
            format!("kick {s:?}: write FORM:SIZE, e.g. plate-vz:0.01 (forms: plate-vz, plate-vx, pressure-step, pressure-pulse)")
        })?;
        let a: f64 = size
            .parse()
            .map_err(|_| format!("kick {s:?}: {size:?} is not a number"))?;
        let k = match form {
            "plate-vz" => Knock::PlateVz(a),
            "plate-vx" => Knock::PlateVx(a),
            "pressure-step" => Knock::PressureStep(a),
            "pressure-pulse" => Knock::PressurePulse(a),
            f => {
                return Err(format!(
                    "kick {s:?}: unknown form {f:?} (plate-vz, plate-vx, pressure-step, pressure-pulse)"
                ))
            }
        };
        k.validate()?;
        Ok(k)
    }
}

/// What a ring-down does.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RingdownOptions {
    /// The knock.
    pub knock: Knock,
    /// Stick states K (from one run, at least `every` apart).
    pub states: usize,
    /// Least time between two states [time units] (≥ 10 keeps the states' rings independent).
    pub every: f64,
    /// How long each knocked copy is followed [time units].
    pub horizon: f64,
    /// Sampling interval of the traces [time units] (a multiple of dt).
    pub sample_every: f64,
    /// The fits start this long after the knock [time units] (the knock's own transient, the
    /// pulse and the contacts' fast oscillations, before it).
    pub fit_from: f64,
    /// Ĉ's C(τ) starts this long after the knock [time units].
    pub correlation_from: f64,
    /// The fitter's options.
    pub fit: FitOptions,
}

impl Default for RingdownOptions {
    fn default() -> Self {
        Self {
            knock: Knock::PlateVz(0.01),
            states: 5,
            every: 10.0,
            horizon: 40.0,
            sample_every: 0.005,
            fit_from: 0.5,
            correlation_from: 1.0,
            fit: FitOptions::default(),
        }
    }
}

impl RingdownOptions {
    /// Refused with the field named: a knock out of range, a horizon or a number of states
    /// beyond the budget, a sampling interval that is not a multiple of `dt`.
    pub fn validate(&self, dt: f64) -> Result<(), String> {
        self.knock.validate()?;
        if self.states == 0 || self.states > MAX_STATES {
            return Err(format!(
                "states: {} is not in 1 … {MAX_STATES}",
                self.states
            ));
        }
        let pos = |name: &str, v: f64, max: f64| -> Result<(), String> {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(format!("{name}: {v} is not in (0, {max}]"));
            }
            Ok(())
        };
        pos("horizon", self.horizon, MAX_HORIZON)?;
        pos("every", self.every, 1000.0)?;
        pos("sample_every", self.sample_every, 0.1)?;
        let k = (self.sample_every / dt).round();
        if k < 1.0 || (k * dt - self.sample_every).abs() > 1e-9 * self.sample_every.max(1.0) {
            return Err(format!(
                "sample_every: {} is not a multiple of the time step dt = {dt}",
                self.sample_every
            ));
        }
        if !(self.fit_from.is_finite()
            && self.fit_from >= 0.0
            && self.fit_from < self.horizon / 2.0)
        {
            return Err(format!(
                "fit_from: {} must be in [0, horizon/2 = {})",
                self.fit_from,
                self.horizon / 2.0
            ));
        }
        if !(self.correlation_from.is_finite()
            && self.correlation_from >= 0.0
            && self.correlation_from < self.horizon / 2.0)
        {
            return Err(format!(
                "correlation_from: {} must be in [0, horizon/2 = {})",
                self.correlation_from,
                self.horizon / 2.0
            ));
        }
        let stepping = self.states as f64 * (self.horizon + self.every);
        if stepping > MAX_STEPPING {
            return Err(format!(
                "states × (horizon + every) = {stepping:.0} time units of stepping is beyond the budget of {MAX_STEPPING:.0}"
            ));
        }
        Ok(())
    }
}

/// The signals recorded, in the order of [`Traces::signals`].
pub const SIGNALS: [&str; 6] = [
    "bottom_normal",
    "top_normal",
    "top_z",
    "top_vz",
    "top_x",
    "kinetic_energy",
];

/// The traces of one knocked copy, sampled every `dt` from the knock (t = 0).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Traces {
    /// Sampling interval [time units].
    pub dt: f64,
    /// The bottom plate's total normal force (compressive positive) [k_m d].
    pub bottom_normal: Vec<f64>,
    /// The top plate's total normal force from the grains (upwards positive) [k_m d].
    pub top_normal: Vec<f64>,
    /// The top plate's z [d].
    pub top_z: Vec<f64>,
    /// The top plate's v_z [d/time].
    pub top_vz: Vec<f64>,
    /// The top plate's x [d].
    pub top_x: Vec<f64>,
    /// The grains' translational kinetic energy [k_m d²].
    pub kinetic_energy: Vec<f64>,
}

impl Traces {
    /// The signals by name, in the order of [`SIGNALS`].
    pub fn signals(&self) -> [&[f64]; 6] {
        [
            &self.bottom_normal,
            &self.top_normal,
            &self.top_z,
            &self.top_vz,
            &self.top_x,
            &self.kinetic_energy,
        ]
    }
}

pub use super::seismogram::{bottom_normal_force, top_normal_force};

/// One signal's fit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SignalFit {
    /// Which signal.
    pub signal: String,
    /// The modes, largest amplitude first.
    pub modes: Vec<Mode>,
    /// The model order the rule chose.
    pub order: usize,
    /// rms(signal − model) / rms(signal), over the fitted span.
    pub residual: f64,
    /// The signal's mean over the fitted span, removed before the fit (the model is this
    /// plus the modes).
    #[serde(default)]
    pub mean: f64,
    /// Why there is no fit, if there is none.
    pub error: Option<String>,
}

/// How far a knock took the contact network from where it was.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Linearity {
    /// Touching contacts at the knock.
    pub contacts_before: usize,
    /// Contacts touching at the knock and not at the end, plus those touching at the end and
    /// not at the knock.
    pub contacts_changed: usize,
    /// Share of the touching contacts at their Coulomb cap at the knock.
    #[schema(nullable)]
    pub sliding_before: f64,
    /// The same at the end of the ring.
    #[schema(nullable)]
    pub sliding_after: f64,
    /// Largest |Δ bottom normal force| over the ring, relative to its value at the knock.
    #[schema(nullable)]
    pub max_relative_force: f64,
}

/// One state's ring.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateRing {
    /// The state's time [time units].
    pub t: f64,
    /// Eq. (1)'s ω_AF of the state [rad/time].
    pub omega_af: f64,
    /// The state's gap Lz [d].
    pub lz: f64,
    /// The confining pressure p₀ [k_m/d].
    pub p0: f64,
    /// The grains' density m N/(Lx Ly Lz) [m/d³].
    pub rho: f64,
    /// The plates' area Lx Ly [d²].
    pub area: f64,
    /// The top plate's mass M [m].
    pub plate_mass: f64,
    /// The top plate's x velocity at the state [d/time] (stuck: ≪ V).
    pub plate_vx: f64,
    /// The fits, one per signal of [`SIGNALS`].
    pub fits: Vec<SignalFit>,
    /// The seismometer's dominant mode ([`dominant`] over the fitted span).
    pub ring: Option<Mode>,
    /// The knock's departure from the linear regime.
    pub linearity: Linearity,
    /// Ĉ(ω_j) of the knocked replica (Eq. (2), from `correlation_from` after the knock).
    pub c_hat: Vec<f64>,
    /// Its ω* (largest bin, bin 0 excluded) [rad/time].
    pub c_hat_omega_star: f64,
    /// The grains' velocities at `correlation_from` after the knock (for the overlap with
    /// the normal modes; not written to JSON).
    #[serde(skip)]
    pub velocities: Vec<Vec3>,
    /// The traces (not written to JSON: `ringdown.csv` has them).
    #[serde(skip)]
    pub traces: Option<Traces>,
}

/// A harmonic: modes found near n ω_ring.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Harmonic {
    /// The ratio to ω_ring it was looked for at (2, 3, …).
    pub n: u32,
    /// In how many states it was found (within ±8 % of n ω_ring, amplitude ≥ 5 % of the ring's).
    pub found_in: usize,
    /// Mean ω [rad/time] and its standard error.
    pub omega: f64,
    /// Standard error of `omega`.
    pub omega_se: f64,
    /// Mean decay rate [1/time].
    pub gamma: f64,
}

/// Everything a ring-down measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Ringdown {
    /// Eq. (1)'s ω_AF of the first state [rad/time].
    pub omega_af_eq1: f64,
    /// The signal the summary is of.
    pub signal: String,
    /// Mean ω_ring over the states with a ring [rad/time].
    pub omega: f64,
    /// Its standard error.
    pub omega_se: f64,
    /// Mean Γ [1/time].
    pub gamma: f64,
    /// Its standard error.
    pub gamma_se: f64,
    /// Q = ω/(2Γ) of the means.
    pub q: f64,
    /// States with a ring, of `states.len()`.
    pub rings_found: usize,
    /// Harmonics n = 2, 3 (and the odd-harmonic test n = 3 of a column free at one end).
    pub harmonics: Vec<Harmonic>,
    /// The knock.
    pub kick: Knock,
    /// The options.
    pub options: RingdownOptions,
    /// The ring's power spectrum (Hann, mean removed), averaged over the states: ω [rad/time].
    pub spectrum_omega: Vec<f64>,
    /// Its power (arbitrary units, the largest 1).
    pub spectrum_power: Vec<f64>,
    /// Ĉ's bin centres [rad/time].
    pub c_hat_omega: Vec<f64>,
    /// With a pressure step: the packing's P-wave modulus from the static compression, mean
    /// over the states [k_m/d] (see [`step_modulus`]).
    pub modulus: Option<f64>,
    /// With it, the lowest frequency of a column of that modulus fixed at the bottom, with the
    /// top plate's mass on its free top [rad/time] ([`column_omega`]).
    pub omega_column: Option<f64>,
    /// Each state.
    pub states: Vec<StateRing>,
}

/// The packing's P-wave modulus from a pressure step [k_m/d]: Δp over the gap's static
/// strain, the strain the mean Δz of the top plate over the last quarter of the ring (when the
/// ring has decayed) over Lz. None for other knocks or a strain that is not a compression.
pub fn step_modulus(knock: Knock, p0: f64, lz: f64, top_z: &[f64]) -> Option<f64> {
    let Knock::PressureStep(a) = knock else {
        return None;
    };
    let n = top_z.len();
    if n < 8 || lz <= 0.0 {
        return None;
    }
    let late = &top_z[3 * n / 4..];
    let dz = late.iter().sum::<f64>() / late.len() as f64 - top_z[0];
    let strain = -dz / lz;
    (strain * a.signum() > 0.0).then(|| a * p0 / strain)
}

/// The lowest angular frequency of an elastic column of height `lz` [d], P-wave modulus
/// `modulus` [k_m/d] and density `rho` [m/d³], fixed at the bottom and carrying a rigid mass
/// `m_end` on its free top, per unit area of `area` [d²] [rad/time]: ω = α c / Lz with
/// c = sqrt(modulus/ρ) and α tan α = m_column/m_end (α → π/2 for a weightless end: the column
/// free at the top; α → sqrt(m_column/m_end) for a heavy one: the end mass on the column's
/// spring).
pub fn column_omega(modulus: f64, rho: f64, lz: f64, area: f64, m_end: f64) -> f64 {
    let c = (modulus / rho).sqrt();
    let ratio = rho * area * lz / m_end.max(1e-300);
    // bisection on f(α) = α tan α − ratio over (0, π/2)
    let (mut lo, mut hi) = (0.0, std::f64::consts::FRAC_PI_2 - 1e-12);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid * mid.tan() < ratio {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi) * c / lz
}

/// The error of a cancelled ring-down.
pub const CANCELLED: &str = "the ring-down was cancelled";

/// Share of touching contacts at their Coulomb cap (|k_t u_t| ≥ (1 − 10⁻⁶) μ k_n δ), and the
/// set of touching pairs by sphere ids.
fn contact_census(w: &World) -> (usize, f64, std::collections::BTreeSet<(u32, u32)>) {
    let nl = &w.neighbors;
    let p = &w.particles;
    let law = &w.law;
    let mut touching = std::collections::BTreeSet::new();
    let mut capped = 0usize;
    for k in 0..nl.len() {
        let (i, j) = (nl.pair_i[k] as usize, nl.pair_j[k] as usize);
        let d = w.bx.min_image(p.pos[i] - p.pos[j]);
        let overlap = nl.radsum[k] - d.norm();
        if overlap <= 0.0 {
            continue;
        }
        let (a, b) = (p.id[i].min(p.id[j]), p.id[i].max(p.id[j]));
        touching.insert((a, b));
        if law.kt * nl.shear[k].norm() >= (1.0 - 1e-6) * law.mu * law.kn * overlap {
            capped += 1;
        }
    }
    let n = touching.len();
    (n, capped as f64 / n.max(1) as f64, touching)
}

/// Ring one stick state: knock a copy with the drive stopped and follow it.
pub fn ring_state(start: &World, opts: &RingdownOptions, cancel: &AtomicBool) -> Result<StateRing> {
    ring_state_observed(start, opts, cancel, &mut |_| {})
}

/// [`ring_state`], telling `progress` the time followed since the knock [time units] every
/// 100 samples.
pub fn ring_state_observed(
    start: &World,
    opts: &RingdownOptions,
    cancel: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<StateRing> {
    let mut w = start.clone();
    w.set_drive_velocity(0.0);
    let dt = w.dt();
    let every = (opts.sample_every / dt).round().max(1.0) as u64;
    let n = (opts.horizon / opts.sample_every).round() as usize;
    let (contacts_before, sliding_before, before) = contact_census(&w);
    let f0 = bottom_normal_force(&w);
    let p0 = w.pressure;
    opts.knock.apply(&mut w);
    let pulse_end = (PULSE_DURATION / opts.sample_every).round().max(1.0) as usize;
    let corr_start = (opts.correlation_from / opts.sample_every).round() as usize;
    let mut tr = Traces {
        dt: opts.sample_every,
        bottom_normal: Vec::with_capacity(n + 1),
        top_normal: Vec::with_capacity(n + 1),
        top_z: Vec::with_capacity(n + 1),
        top_vz: Vec::with_capacity(n + 1),
        top_x: Vec::with_capacity(n + 1),
        kinetic_energy: Vec::with_capacity(n + 1),
    };
    let mut v0: Vec<Vec3> = Vec::new();
    let mut norm0 = 0.0;
    let mut corr = Vec::with_capacity(n + 1);
    let mut stepper = Stepper::new(1);
    for k in 0..=n {
        if k > 0 {
            if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                bail!("{CANCELLED}");
            }
            if !stepper.step_n_cancellable(&mut w, every, crate::measure::CANCEL_STEPS, cancel) {
                bail!("{CANCELLED}");
            }
            if !w.top.pos.z.is_finite() {
                bail!("the knocked copy of t = {} diverged", start.time());
            }
            if k % 100 == 0 {
                progress(k as f64 * opts.sample_every);
            }
        }
        if k == pulse_end && matches!(opts.knock, Knock::PressurePulse(_)) {
            w.set_pressure(p0);
        }
        tr.bottom_normal.push(bottom_normal_force(&w));
        tr.top_normal.push(top_normal_force(&w));
        tr.top_z.push(w.top.pos.z);
        tr.top_vz.push(w.top.vel.z);
        tr.top_x.push(w.top.pos.x);
        tr.kinetic_energy.push(w.grain_kinetic_energy());
        let v = &w.particles.vel[..w.n_grains];
        if k == corr_start {
            v0 = v.to_vec();
            norm0 = v0.iter().map(|x| x.norm_squared()).sum();
        }
        if k >= corr_start {
            let c: f64 = v.iter().zip(&v0).map(|(a, b)| a.dot(b)).sum();
            corr.push(if norm0 > 0.0 { c / norm0 } else { 0.0 });
        }
    }
    let (_, sliding_after, after) = contact_census(&w);
    let contacts_changed = before.symmetric_difference(&after).count();
    let max_relative_force = tr
        .bottom_normal
        .iter()
        .map(|f| (f - f0).abs() / f0.abs().max(1e-300))
        .fold(0.0, f64::max);
    let skip = (opts.fit_from / opts.sample_every).round() as usize;
    let fits: Vec<SignalFit> = SIGNALS
        .iter()
        .zip(tr.signals())
        .map(
            |(name, x)| match fit_damped_sinusoids(&x[skip..], opts.sample_every, &opts.fit) {
                Ok(f) => SignalFit {
                    signal: name.to_string(),
                    modes: f.modes,
                    order: f.order,
                    residual: f.residual,
                    mean: f.mean,
                    error: None,
                },
                Err(e) => SignalFit {
                    signal: name.to_string(),
                    modes: Vec::new(),
                    order: 0,
                    residual: f64::NAN,
                    mean: 0.0,
                    error: Some(e.to_string()),
                },
            },
        )
        .collect();
    let ring = dominant(&fits[0].modes, opts.horizon - opts.fit_from);
    let sopts = SpectrumOptions::default();
    let window = (sopts.window / opts.sample_every).round() as usize;
    let c = &corr[..corr.len().min(window + 1)];
    let (omega, c_hat, _) = spectrum_of_correlation(c, opts.sample_every, &sopts);
    let star = (1..c_hat.len())
        .max_by(|&a, &b| c_hat[a].total_cmp(&c_hat[b]))
        .map_or(f64::NAN, |j| omega[j]);
    Ok(StateRing {
        t: start.time(),
        omega_af: start.omega_af(),
        lz: start.lz(),
        p0,
        rho: start.particles.mass[..start.n_grains].iter().sum::<f64>()
            / (start.bx.lx * start.bx.ly * start.lz()),
        area: start.bx.lx * start.bx.ly,
        plate_mass: start.top.mass,
        plate_vx: start.top.vel.x,
        fits,
        ring,
        linearity: Linearity {
            contacts_before,
            contacts_changed,
            sliding_before,
            sliding_after,
            max_relative_force,
        },
        c_hat,
        c_hat_omega_star: star,
        velocities: v0,
        traces: Some(tr),
    })
}

/// The dominant mode of a fit over a span of `span` time units: of the modes with ω above
/// [`MIN_RING_OMEGA`], the one that carries the most of the signal's energy over the span,
/// ∫₀^span (A e^{−Γt})² dt = A² (1 − e^{−2Γ·span}) / (2Γ) (A²·span for Γ ≤ 0, a mode that does
/// not decay counted as constant, never as growing). The largest amplitude at the fit's start
/// would pick a knock's short-lived transients (at small γ_n the fits hold modes at 4–5π with
/// Γ ≈ 0.7 and twice the amplitude of the ring at ≈ 1.1π that outlasts them by 50 times).
pub fn dominant(modes: &[Mode], span: f64) -> Option<Mode> {
    let energy = |m: &Mode| {
        let a2 = m.amplitude * m.amplitude;
        if m.gamma > 1e-12 {
            a2 * (1.0 - (-2.0 * m.gamma * span).exp()) / (2.0 * m.gamma)
        } else {
            a2 * span
        }
    };
    modes
        .iter()
        .filter(|m| m.omega > MIN_RING_OMEGA && m.gamma.is_finite())
        .max_by(|a, b| energy(a).total_cmp(&energy(b)))
        .cloned()
}

/// The Hann-windowed power spectrum of a trace (mean removed) on `omega` [rad/time].
pub fn hann_power(x: &[f64], dt: f64, omega: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; omega.len()];
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let w: Vec<f64> = (0..n)
        .map(|k| 0.5 * (1.0 - (2.0 * PI * k as f64 / (n - 1) as f64).cos()))
        .collect();
    omega
        .iter()
        .map(|&om| {
            let (mut re, mut im) = (0.0, 0.0);
            for (k, (&xk, &wk)) in x.iter().zip(&w).enumerate() {
                let ph = om * k as f64 * dt;
                re += wk * (xk - mean) * ph.cos();
                im -= wk * (xk - mean) * ph.sin();
            }
            re * re + im * im
        })
        .collect()
}

/// Ring `states` (already collected, each a stick state) on `cores`; `progress(done, total)`.
pub fn ring_states(
    states: &[World],
    opts: &RingdownOptions,
    cores: &Cores,
    cancel: &AtomicBool,
) -> Result<Ringdown> {
    let tasks: Vec<Box<dyn FnOnce() -> Result<StateRing> + Send + '_>> = states
        .iter()
        .map(|s| {
            let f: Box<dyn FnOnce() -> Result<StateRing> + Send + '_> =
                Box::new(move || ring_state(s, opts, cancel));
            f
        })
        .collect();
    let mut rings = Vec::with_capacity(states.len());
    for r in cores.map(tasks) {
        match r {
            Ok(Ok(s)) => rings.push(s),
            Ok(Err(e)) => return Err(e),
            Err(e) => bail!("a knocked copy failed: {e}"),
        }
    }
    Ok(summarize(rings, opts))
}

/// The summary over the states' rings.
pub(crate) fn summarize(states: Vec<StateRing>, opts: &RingdownOptions) -> Ringdown {
    let rings: Vec<&Mode> = states.iter().filter_map(|s| s.ring.as_ref()).collect();
    let om: Vec<f64> = rings.iter().map(|m| m.omega).collect();
    let ga: Vec<f64> = rings.iter().map(|m| m.gamma).collect();
    let (omega, omega_se) = mean_se(&om);
    let (gamma, gamma_se) = mean_se(&ga);
    let mut harmonics = Vec::new();
    for n in [2u32, 3] {
        let mut ho = Vec::new();
        let mut hg = Vec::new();
        for s in &states {
            let (Some(r), Some(fit)) = (&s.ring, s.fits.first()) else {
                continue;
            };
            let target = n as f64 * r.omega;
            if let Some(m) = fit
                .modes
                .iter()
                .filter(|m| {
                    (m.omega - target).abs() <= 0.08 * target && m.amplitude >= 0.05 * r.amplitude
                })
                .max_by(|a, b| a.amplitude.total_cmp(&b.amplitude))
            {
                ho.push(m.omega);
                hg.push(m.gamma);
            }
        }
        let (o, ose) = mean_se(&ho);
        let (g, _) = mean_se(&hg);
        harmonics.push(Harmonic {
            n,
            found_in: ho.len(),
            omega: o,
            omega_se: ose,
            gamma: g,
        });
    }
    let spectrum_omega: Vec<f64> = (0..=400).map(|k| k as f64 * 0.02 * PI).collect();
    let skip = (opts.fit_from / opts.sample_every).round() as usize;
    let mut power = vec![0.0; spectrum_omega.len()];
    for s in &states {
        if let Some(tr) = &s.traces {
            let p = hann_power(
                &tr.bottom_normal[skip.min(tr.bottom_normal.len())..],
                tr.dt,
                &spectrum_omega,
            );
            for (a, b) in power.iter_mut().zip(p) {
                *a += b;
            }
        }
    }
    let top = power.iter().cloned().fold(0.0, f64::max);
    if top > 0.0 {
        power.iter_mut().for_each(|p| *p /= top);
    }
    let sopts = SpectrumOptions::default();
    let nbins = ((sopts.omega_max / sopts.bin_width).floor() as usize) + 1;
    let moduli: Vec<f64> = states
        .iter()
        .filter_map(|s| {
            let tr = s.traces.as_ref()?;
            step_modulus(opts.knock, s.p0, s.lz, &tr.top_z)
        })
        .collect();
    let modulus = (!moduli.is_empty()).then(|| moduli.iter().sum::<f64>() / moduli.len() as f64);
    let omega_column = modulus.and_then(|m| {
        let s = states.first()?;
        Some(column_omega(m, s.rho, s.lz, s.area, s.plate_mass))
    });
    Ringdown {
        omega_af_eq1: states.first().map_or(f64::NAN, |s| s.omega_af),
        signal: SIGNALS[0].to_string(),
        omega,
        omega_se,
        gamma,
        gamma_se,
        q: if gamma > 0.0 {
            omega / (2.0 * gamma)
        } else {
            f64::INFINITY
        },
        rings_found: rings.len(),
        harmonics,
        kick: opts.knock,
        options: opts.clone(),
        spectrum_omega,
        spectrum_power: power,
        c_hat_omega: (0..nbins).map(|j| j as f64 * sopts.bin_width).collect(),
        modulus,
        omega_column,
        states,
    }
}

/// Collect the stick states of a ring-down from `world` (advanced by the run that collects
/// them) and ring them.
pub fn ringdown(
    world: &mut World,
    opts: &RingdownOptions,
    cores: &Cores,
    cancel: &AtomicBool,
) -> Result<Ringdown> {
    opts.validate(world.dt()).map_err(anyhow::Error::msg)?;
    let states = stick_states(world, opts.states, opts.every, cancel)?;
    ring_states(&states, opts, cores, cancel)
}

/// The traces of every state as CSV: `state,t_state,t,` then the signals.
pub fn traces_csv(r: &Ringdown) -> String {
    use std::fmt::Write as _;
    let mut s = format!("state,t_state,t,{}\n", SIGNALS.join(","));
    for (k, st) in r.states.iter().enumerate() {
        let Some(tr) = &st.traces else { continue };
        for i in 0..tr.bottom_normal.len() {
            let _ = write!(s, "{k},{:.3},{:.4}", st.t, i as f64 * tr.dt);
            for x in tr.signals() {
                let _ = write!(s, ",{:.9e}", x[i]);
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(omega: f64, gamma: f64, amplitude: f64) -> Mode {
        Mode {
            omega,
            gamma,
            q: omega / (2.0 * gamma),
            amplitude,
            phase: 0.0,
            error: 0.0,
        }
    }

    /// The dominant mode is the one with the most energy over the span, not the largest at
    /// its start. The numbers of a fit at γ_n = 2 (song study, task 4): a transient at 5.34π,
    /// Γ = 0.72, A = 0.0118, beside a ring at 1.10π, Γ = 0.014, A = 0.0024. Over 39.5 time
    /// units the transient carries A²/2Γ = 9.7e-5, the ring A²(1 − e^{−1.1})/2Γ = 1.4e-4:
    /// the ring. Over 2 time units the transient's 9.1e-5 beats the ring's 1.1e-5. Equal
    /// decay: the larger amplitude; a mode below 0.15π (creep) is never the ring.
    #[test]
    fn the_dominant_mode_carries_the_most_energy() {
        let transient = mode(5.34 * PI, 0.72, 0.0118);
        let ring = mode(1.10 * PI, 0.014, 0.0024);
        let creep = mode(0.05 * PI, 0.001, 1.0);
        let modes = [transient.clone(), ring.clone(), creep];
        assert_eq!(dominant(&modes, 39.5).unwrap().omega, ring.omega);
        assert_eq!(dominant(&modes, 2.0).unwrap().omega, transient.omega);
        let a = mode(1.0 * PI, 0.1, 1.0);
        let b = mode(2.0 * PI, 0.1, 1.5);
        assert_eq!(dominant(&[a, b.clone()], 40.0).unwrap().omega, b.omega);
        // a mode fitted as growing counts as constant: it does not win by its growth
        let growing = mode(3.0 * PI, -0.5, 0.001);
        assert_eq!(
            dominant(&[growing, ring.clone()], 39.5).unwrap().omega,
            ring.omega
        );
        assert!(dominant(&[mode(0.1 * PI, 0.01, 5.0)], 40.0).is_none());
    }

    /// The column's two limits: a weightless end gives the quarter-wave column, ω = (π/2) c/Lz;
    /// a heavy end the end mass on the column's spring, ω = sqrt(modulus·A/(Lz M)). Bisection to
    /// 2⁻²⁰⁰ of the bracket leaves only rounding; the limits themselves are approached to
    /// first order in the mass ratio (10⁻⁶ here), hence 10⁻⁵ relative.
    #[test]
    fn a_column_rings_at_its_two_limits() {
        let (modulus, rho, lz, area): (f64, f64, f64, f64) = (300.0, 1.1, 10.0, 100.0);
        let c = (modulus / rho).sqrt();
        let light = column_omega(modulus, rho, lz, area, 1e-6 * rho * area * lz);
        assert!((light / (0.5 * PI * c / lz) - 1.0).abs() < 1e-5, "{light}");
        let heavy_m = 1e6 * rho * area * lz;
        let heavy = column_omega(modulus, rho, lz, area, heavy_m);
        let spring = (modulus * area / (lz * heavy_m)).sqrt();
        assert!((heavy / spring - 1.0).abs() < 1e-5, "{heavy} vs {spring}");
    }

    /// A pressure step that shortens the gap by 0.1 % at p₀ = 1, A = 0.05 means a modulus of
    /// 50: the late mean of z is read after the ring (the first three quarters skipped).
    #[test]
    fn the_step_modulus_is_the_pressure_over_the_strain() {
        let lz = 10.0;
        let z: Vec<f64> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.1;
                20.0 - 0.01 * (1.0 - (-t / 2.0).exp()) + 1e-3 * (-t / 2.0).exp() * (3.0 * t).sin()
            })
            .collect();
        let m = step_modulus(Knock::PressureStep(0.05), 1.0, lz, &z).unwrap();
        // the transient's remainder e^{−15} is 3·10⁻⁷ of the step: the modulus within 10⁻⁴
        assert!((m - 50.0).abs() < 5e-3, "{m}");
        assert!(step_modulus(Knock::PlateVz(0.01), 1.0, lz, &z).is_none());
        // a "compression" that lengthens the gap is no modulus
        let up: Vec<f64> = z.iter().map(|v| 40.0 - v).collect();
        assert!(step_modulus(Knock::PressureStep(0.05), 1.0, lz, &up).is_none());
    }

    #[test]
    fn knocks_parse_and_are_bounded() {
        assert_eq!("plate-vz:0.01".parse::<Knock>(), Ok(Knock::PlateVz(0.01)));
        assert_eq!(
            "pressure-pulse:-0.1".parse::<Knock>(),
            Ok(Knock::PressurePulse(-0.1))
        );
        assert_eq!(Knock::PlateVx(0.02).label(), "plate-vx:0.02");
        assert_eq!(Knock::PlateVz(0.01).scaled(2.0), Knock::PlateVz(0.02));
        for bad in [
            "plate-vz:2",
            "pressure-step:0.6",
            "plate-vz:0",
            "plate-vz:inf",
            "x:1",
            "plate-vz",
        ] {
            assert!(bad.parse::<Knock>().is_err(), "{bad} accepted");
        }
    }
}
