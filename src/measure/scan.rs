//! The resonance scan: from K stick states of one run (checkpoints at least `every` apart,
//! taken only when no slip is open), exact copies are perturbed at ω_1 … ω_n in each form
//! (amplitude A, ramped on over the configuration's ramp time) and one copy is left
//! unperturbed. Each copy runs until its next slip of either class (failure or micro-slip)
//! starts or for the horizon T (then it is censored at T): a short-horizon probe of the
//! response; the time to the next *failure*, which needs no horizon, is `measure::trigger`'s.
//! Per copy: the time to the next slip, and over its first `window` time units
//! the mean μ_eff and the backbone's mean ⟨θ⟩ and σ of the velocity angles (18 bins), taken
//! every 0.1. Per (form, ω): the mean over the K states of the difference to the same
//! state's unperturbed copy, with its standard error; for the time to slip the restricted
//! mean (of min(t, T)), its standard error and the number censored.
//!
//! Every copy is an independent world on one thread; `jobs` of them run side by side. A scan
//! runs on copies only (the world it starts from is a copy too, advanced to collect the
//! states), can be cancelled between two samples of any copy, and reports its progress.

use crate::engine::state::config::PerturbationForm;
use crate::engine::World;
use crate::measure::angles::angle_stats;
use crate::measure::probe::ANGLE_BINS;
use crate::measure::rattlers::{RattlerClassifier, RattlerRule};
use crate::measure::slips::{SlipDetector, SlipEvent, SlipThresholds};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

/// Mean and standard error of the finite values (NaN, NaN for none; NaN error for one).
pub(crate) fn mean_se(values: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = values.iter().cloned().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, f64::NAN);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

/// What to scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ScanOptions {
    /// Stick states K.
    pub states: usize,
    /// Least time between two states [time].
    pub every: f64,
    /// Angular frequencies [rad/time].
    pub omegas: Vec<f64>,
    /// Forms scanned.
    pub forms: Vec<PerturbationForm>,
    /// Relative amplitude A.
    pub amplitude: f64,
    /// Horizon T: a copy without a slip by then is censored [time].
    pub horizon: f64,
    /// Window of the μ_eff and angle averages [time].
    pub window: f64,
    /// Copies at a time.
    pub jobs: usize,
    /// The run that collects the stick states gives up after this long [time] (a world that
    /// slides all along has none): part of the scan's budget.
    #[serde(default = "default_search")]
    #[schema(required = true)]
    pub search_within: f64,
}

/// The stick-state search's default limit [time units].
pub const DEFAULT_SEARCH: f64 = 1e5;

fn default_search() -> f64 {
    DEFAULT_SEARCH
}

impl ScanOptions {
    /// Check the options; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if !(1..=100).contains(&self.states) {
            bail!("states must be in [1, 100] (got {})", self.states);
        }
        if self.omegas.is_empty() || self.omegas.len() > 200 {
            bail!(
                "omegas: between 1 and 200 values (got {})",
                self.omegas.len()
            );
        }
        if let Some(w) = self
            .omegas
            .iter()
            .find(|w| !(w.is_finite() && **w > 0.0 && **w <= 100.0))
        {
            bail!("omegas: {w} is not in (0, 100]");
        }
        if self.forms.is_empty() {
            bail!("forms: none given");
        }
        if !(0.0..=crate::engine::state::config::MAX_PERTURBATION_AMPLITUDE)
            .contains(&self.amplitude)
        {
            bail!("amplitude must be in [0, 0.2] (got {})", self.amplitude);
        }
        for (name, v, max) in [
            ("every", self.every, 1e5),
            ("horizon", self.horizon, 1e5),
            ("window", self.window, 1e5),
            ("search_within", self.search_within, 1e6),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                bail!("{name} must be in (0, {max}] (got {v})");
            }
        }
        if self.window > self.horizon {
            bail!(
                "window ({}) must not exceed horizon ({})",
                self.window,
                self.horizon
            );
        }
        if !(1..=256).contains(&self.jobs) {
            bail!("jobs must be in [1, 256] (got {})", self.jobs);
        }
        Ok(())
    }
}

/// `n` angular frequencies evenly spaced from `from_over_pi`·π to `to_over_pi`·π [rad/time]
/// (one: the first).
pub fn omega_grid(from_over_pi: f64, to_over_pi: f64, n: usize) -> Result<Vec<f64>> {
    if n == 0 || n > 200 {
        bail!("the number of ω must be in [1, 200] (got {n})");
    }
    if !(from_over_pi.is_finite()
        && to_over_pi.is_finite()
        && from_over_pi > 0.0
        && to_over_pi >= from_over_pi)
    {
        bail!(
            "the ω range must be numbers with 0 < from ≤ to (got {from_over_pi}π … {to_over_pi}π)"
        );
    }
    let pi = std::f64::consts::PI;
    Ok((0..n)
        .map(|k| {
            let f = if n > 1 {
                k as f64 / (n - 1) as f64
            } else {
                0.0
            };
            pi * (from_over_pi + f * (to_over_pi - from_over_pi))
        })
        .collect())
}

/// One perturbed (or unperturbed) copy's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = ScanCopyOutcome)]
pub struct CopyOutcome {
    /// Time to the next slip start, or the horizon when censored [time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub time_to_slip: f64,
    /// No slip within the horizon.
    pub censored: bool,
    /// Mean μ_eff over the window.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub mu: f64,
    /// Backbone mean θ over the window [deg].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub theta: f64,
    /// Backbone σ = ⟨θ²⟩ − ⟨θ⟩² over the window, mean of the samples' [deg²].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub sigma: f64,
    /// The bottom plate's normal force at the copy's ω (a lock-in over the copy's time to
    /// its slip or the horizon, mean removed) over the perturbation's oscillating force on
    /// the top plate: the fault's gain from the top's pressure to the bottom's normal stress
    /// (1 for a load carried quasi-statically). NaN for an unperturbed copy.
    #[serde(
        default = "nan",
        deserialize_with = "crate::measure::spectral_figures::nan_from_null"
    )]
    #[schema(nullable, required = true)]
    pub normal_gain: f64,
}

fn nan() -> f64 {
    f64::NAN
}

fn nan_mean_se() -> MeanSe {
    MeanSe {
        mean: f64::NAN,
        se: f64::NAN,
    }
}

/// Sampling interval of the bottom plate's normal force in a scan copy [time units].
pub const NORMAL_SAMPLE: f64 = 0.01;

/// The oscillating part of the pressure force on the top plate [k_m d]: A·p₀·Lx·Ly for
/// `sin`, half of it for `compressive` (p₀ A (1 − cos ωt)/2 swings by A p₀/2 about its mean).
pub fn oscillating_force(form: PerturbationForm, amplitude: f64, p0: f64, area: f64) -> f64 {
    match form {
        PerturbationForm::Sin => amplitude * p0 * area,
        PerturbationForm::Compressive => 0.5 * amplitude * p0 * area,
    }
}

/// A lock-in of a signal sampled every `dt` at ω: the amplitude of its component at ω over
/// the samples given, the mean removed (so a constant load does not leak into it over a
/// span that is not a whole number of periods).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LockIn {
    omega: f64,
    dt: f64,
    n: usize,
    sum: f64,
    sum_cos: f64,
    sum_sin: f64,
    f_cos: f64,
    f_sin: f64,
}

impl LockIn {
    pub(crate) fn new(omega: f64, dt: f64) -> Self {
        Self {
            omega,
            dt,
            n: 0,
            sum: 0.0,
            sum_cos: 0.0,
            sum_sin: 0.0,
            f_cos: 0.0,
            f_sin: 0.0,
        }
    }

    /// The sample taken at `k·dt` from the start (k = the number pushed so far).
    pub(crate) fn push(&mut self, f: f64) {
        let ph = self.omega * self.n as f64 * self.dt;
        let (s, c) = ph.sin_cos();
        self.n += 1;
        self.sum += f;
        self.sum_cos += c;
        self.sum_sin += s;
        self.f_cos += f * c;
        self.f_sin += f * s;
    }

    /// The amplitude at ω: 2/n |Σ (f − f̄) e^{−iωt}| (a for f = a cos(ωt + φ) over whole
    /// periods); NaN before two samples.
    pub(crate) fn amplitude(&self) -> f64 {
        if self.n < 2 {
            return f64::NAN;
        }
        let n = self.n as f64;
        let mean = self.sum / n;
        let re = self.f_cos - mean * self.sum_cos;
        let im = self.f_sin - mean * self.sum_sin;
        2.0 / n * (re * re + im * im).sqrt()
    }
}

/// A mean with its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MeanSe {
    /// Mean.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub mean: f64,
    /// Standard error (NaN for one value).
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    #[schema(nullable)]
    pub se: f64,
}

impl MeanSe {
    /// Of finite values.
    pub fn of(v: &[f64]) -> Self {
        let (mean, se) = mean_se(v);
        Self { mean, se }
    }
}

/// One line of the resonance curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ScanPoint {
    /// Form.
    pub form: PerturbationForm,
    /// ω [rad/time].
    pub omega: f64,
    /// Restricted mean time to the next slip (of min(t, T)) [time].
    pub time_to_slip: MeanSe,
    /// Copies censored at T.
    pub censored: usize,
    /// Change of the mean μ_eff against the unperturbed copy.
    pub d_mu: MeanSe,
    /// Change of the backbone ⟨θ⟩ [deg].
    pub d_theta: MeanSe,
    /// Change of the backbone σ [deg²].
    pub d_sigma: MeanSe,
    /// The bottom plate's normal-stress gain at ω ([`CopyOutcome::normal_gain`]) over the
    /// states.
    #[serde(default = "nan_mean_se")]
    #[schema(required = true)]
    pub normal_gain: MeanSe,
    /// The same lock-in at ω on the unperturbed copies, over the same force: what the
    /// bottom's normal stress holds at ω without the perturbation (the gain's floor).
    #[serde(default = "nan_mean_se")]
    #[schema(required = true)]
    pub normal_floor: MeanSe,
}

/// Per (form, ω) statistics over the states from the copies' outcomes:
/// `perturbed[s][c]` is state s's copy for the c-th (form, ω), `reference[s]` its unperturbed
/// copy.
pub(crate) fn summarize(
    keys: &[(PerturbationForm, f64)],
    perturbed: &[Vec<CopyOutcome>],
    reference: &[CopyOutcome],
    floor: &[Vec<f64>],
) -> Vec<ScanPoint> {
    keys.iter()
        .enumerate()
        .map(|(c, &(form, omega))| {
            let col: Vec<(CopyOutcome, CopyOutcome)> = perturbed
                .iter()
                .zip(reference)
                .map(|(row, r)| (row[c], *r))
                .collect();
            let d = |f: fn(&CopyOutcome) -> f64| {
                MeanSe::of(&col.iter().map(|(p, r)| f(p) - f(r)).collect::<Vec<_>>())
            };
            ScanPoint {
                form,
                omega,
                time_to_slip: MeanSe::of(
                    &col.iter().map(|(p, _)| p.time_to_slip).collect::<Vec<_>>(),
                ),
                censored: col.iter().filter(|(p, _)| p.censored).count(),
                d_mu: d(|o| o.mu),
                d_theta: d(|o| o.theta),
                d_sigma: d(|o| o.sigma),
                normal_gain: MeanSe::of(
                    &col.iter().map(|(p, _)| p.normal_gain).collect::<Vec<_>>(),
                ),
                normal_floor: MeanSe::of(
                    &floor
                        .iter()
                        .filter_map(|f| f.get(c).copied())
                        .collect::<Vec<_>>(),
                ),
            }
        })
        .collect()
}

/// Run a copy from `start` (perturbed as given, or not) for the horizon or until a slip.
/// `lock`: the (form, ω) at which the bottom plate's normal force is locked in, each divided
/// by that form's oscillating force at `amplitude` (the perturbed copy's own key, or every key
/// for the unperturbed copy: the floor); the second value returned holds them in order.
pub(crate) fn run_copy(
    start: &World,
    perturb: Option<(PerturbationForm, f64, f64)>,
    lock: &[(PerturbationForm, f64)],
    amplitude: f64,
    horizon: f64,
    window: f64,
    cancel: &AtomicBool,
) -> Result<(CopyOutcome, Vec<f64>)> {
    let mut w = start.clone();
    let area = w.bx.lx * w.bx.ly;
    let p0 = w.pressure;
    if let Some((form, amplitude, omega)) = perturb {
        w.perturbation
            .set(form, amplitude, omega)
            .map_err(|e| anyhow::anyhow!("perturbation: {e}"))?;
    }
    let dt = w.dt();
    let every = (0.1 / dt).round().max(1.0) as u64;
    let t0 = w.time();
    let mut det = SlipDetector::new(SlipThresholds::new(
        &w.config.slips,
        w.config.drive.velocity,
    ));
    let mut classes = RattlerClassifier::new(w.n_grains, RattlerRule::default());
    let (mut mu, mut n_mu) = (0.0, 0usize);
    let mut angles = Vec::new();
    let n = (horizon / (every as f64 * dt)).round() as usize;
    let mut stepper = crate::engine::Stepper::new(1);
    let fine = (NORMAL_SAMPLE / dt).round().max(1.0) as u64;
    let mut locks: Vec<LockIn> = lock
        .iter()
        .map(|&(_, omega)| LockIn::new(omega, fine as f64 * dt))
        .collect();
    let gains = |locks: &[LockIn]| -> Vec<f64> {
        locks
            .iter()
            .zip(lock)
            .map(|(l, &(form, _))| l.amplitude() / oscillating_force(form, amplitude, p0, area))
            .collect()
    };
    let done = |out: CopyOutcome, locks: &[LockIn]| {
        let g = gains(locks);
        let normal_gain = if perturb.is_some() {
            g.first().copied().unwrap_or(f64::NAN)
        } else {
            f64::NAN
        };
        Ok((CopyOutcome { normal_gain, ..out }, g))
    };
    for _ in 0..n {
        if cancel.load(Ordering::Relaxed) {
            bail!("{CANCELLED}");
        }
        let stepped = stepper.step_n_observed_cancellable(
            &mut w,
            every,
            fine,
            crate::measure::CANCEL_STEPS,
            cancel,
            |w| {
                let f = crate::measure::acoustics::seismogram::bottom_normal_force(w);
                locks.iter_mut().for_each(|l| l.push(f));
            },
        );
        if !stepped {
            bail!("{CANCELLED}");
        }
        let t = w.time() - t0;
        if !w.top.pos.z.is_finite() {
            bail!("a scan copy diverged at t = {}", w.time());
        }
        if t <= window + 1e-9 {
            mu += w.mu_eff();
            n_mu += 1;
            classes.push(&w);
            angles.push(w.particles.vel[..w.n_grains].to_vec());
        }
        let ev = det.push(
            w.time(),
            w.top.pos.x,
            w.top.vel.x,
            w.spring_force(),
            w.mu_eff(),
        );
        if let Some(SlipEvent::Started { t: ts }) = ev {
            // a slip inside the window ends the window's averages there too
            return done(finish(ts - t0, false, mu, n_mu, &classes, &angles), &locks);
        }
    }
    done(finish(horizon, true, mu, n_mu, &classes, &angles), &locks)
}

fn finish(
    time_to_slip: f64,
    censored: bool,
    mu: f64,
    n_mu: usize,
    classes: &RattlerClassifier,
    frames: &[Vec<crate::engine::Vec3>],
) -> CopyOutcome {
    let rattler = classes.rattlers();
    let (mut th, mut sg, mut k) = (0.0, 0.0, 0usize);
    for f in frames {
        let a = angle_stats(
            f.iter().zip(&rattler).filter(|(_, &r)| !r).map(|(v, _)| v),
            ANGLE_BINS,
        );
        if a.count > 0 {
            th += a.mean;
            sg += a.sigma;
            k += 1;
        }
    }
    CopyOutcome {
        time_to_slip,
        censored,
        mu: mu / n_mu.max(1) as f64,
        theta: if k > 0 { th / k as f64 } else { f64::NAN },
        sigma: if k > 0 { sg / k as f64 } else { f64::NAN },
        normal_gain: f64::NAN,
    }
}

/// Collect K stick states from a run of `world`, at least `every` apart.
pub(crate) fn stick_states(
    world: &mut World,
    states: usize,
    every: f64,
    cancel: &AtomicBool,
) -> Result<Vec<World>> {
    stick_states_within(world, states, every, 1e5, cancel)
}

/// [`stick_states`] that gives up once `within` time units have passed without them.
pub(crate) fn stick_states_within(
    world: &mut World,
    states: usize,
    every: f64,
    within: f64,
    cancel: &AtomicBool,
) -> Result<Vec<World>> {
    let dt = world.dt();
    let step = (0.1 / dt).round().max(1.0) as u64;
    let mut det = SlipDetector::new(SlipThresholds::new(
        &world.config.slips,
        world.config.drive.velocity,
    ));
    let mut out = Vec::new();
    let mut last = f64::NEG_INFINITY;
    let limit = world.time() + within;
    let mut stepper = crate::engine::Stepper::new(1);
    while out.len() < states {
        if cancel.load(Ordering::Relaxed) {
            bail!("{CANCELLED}");
        }
        if !stepper.step_n_cancellable(world, step, crate::measure::CANCEL_STEPS, cancel) {
            bail!("{CANCELLED}");
        }
        let t = world.time();
        if t > limit || !world.top.pos.z.is_finite() {
            bail!("no stick phase: {} of {states} stick states found within {within} time units (the run diverged, or slid all along)", out.len());
        }
        det.push(
            t,
            world.top.pos.x,
            world.top.vel.x,
            world.spring_force(),
            world.mu_eff(),
        );
        if !det.in_slip() && t - last >= every {
            out.push(world.clone());
            last = t;
        }
    }
    Ok(out)
}

/// Everything a scan measured.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ScanResult {
    /// Options used.
    pub options: ScanOptions,
    /// Times of the stick states [time].
    pub state_times: Vec<f64>,
    /// ω_AF of the first state (Eq. (1)) [rad/time].
    pub omega_af: f64,
    /// The fault's measured resonance ω_ring [rad/time], when the caller knows it (a preset's
    /// `ringdown`, the lab's knock); the scan itself does not measure it.
    #[serde(default)]
    #[schema(required = true)]
    pub omega_ring: Option<f64>,
    /// The unperturbed copies.
    pub reference: Vec<CopyOutcome>,
    /// The resonance curve.
    pub points: Vec<ScanPoint>,
}

/// The error of a cancelled scan.
pub const CANCELLED: &str = "the scan was cancelled";

/// Run the scan from `world` (advanced to collect the states). `progress(done, total)` after
/// each copy; once `cancel` is set, the scan stops within one sample of every running copy
/// with the error [`CANCELLED`].
pub fn scan(
    world: &mut World,
    opts: &ScanOptions,
    mut progress: impl FnMut(usize, usize),
    cancel: &AtomicBool,
) -> Result<ScanResult> {
    opts.validate()?;
    let states = stick_states_within(world, opts.states, opts.every, opts.search_within, cancel)?;
    let keys: Vec<(PerturbationForm, f64)> = opts
        .forms
        .iter()
        .flat_map(|&f| opts.omegas.iter().map(move |&w| (f, w)))
        .collect();
    // jobs: (state, None) for the reference, (state, Some(c)) for the c-th key
    let jobs: Vec<(usize, Option<usize>)> = (0..states.len())
        .flat_map(|s| std::iter::once((s, None)).chain((0..keys.len()).map(move |c| (s, Some(c)))))
        .collect();
    let results = std::sync::Mutex::new(vec![None; jobs.len()]);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<usize>();
    std::thread::scope(|sc| {
        for _ in 0..opts.jobs.min(jobs.len()) {
            let tx = tx.clone();
            sc.spawn(|| {
                let tx = tx;
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(s, c)) = jobs.get(k) else { break };
                    let perturb = c.map(|c| (keys[c].0, opts.amplitude, keys[c].1));
                    let lock = match c {
                        Some(c) => &keys[c..=c],
                        None => &keys[..],
                    };
                    let r = run_copy(
                        &states[s],
                        perturb,
                        lock,
                        opts.amplitude,
                        opts.horizon,
                        opts.window,
                        cancel,
                    );
                    if let Ok(mut v) = results.lock() {
                        v[k] = Some(r.map_err(|e| e.to_string()));
                    }
                    let _ = tx.send(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                }
            });
        }
        drop(tx);
        for d in rx {
            progress(d, jobs.len());
        }
    });
    let results = results.into_inner().unwrap_or_default();
    let mut reference = vec![None; states.len()];
    let mut floor = vec![Vec::new(); states.len()];
    let mut perturbed = vec![vec![None; keys.len()]; states.len()];
    for (k, r) in results.into_iter().enumerate() {
        let r = match r {
            Some(Ok(r)) => r,
            Some(Err(e)) => bail!("{e}"),
            None => bail!("a scan copy did not report"),
        };
        match jobs[k] {
            (s, None) => {
                reference[s] = Some(r.0);
                floor[s] = r.1;
            }
            (s, Some(c)) => perturbed[s][c] = Some(r.0),
        }
    }
    let reference: Vec<CopyOutcome> = reference.into_iter().flatten().collect();
    let perturbed: Vec<Vec<CopyOutcome>> = perturbed
        .into_iter()
        .map(|row| row.into_iter().flatten().collect())
        .collect();
    Ok(ScanResult {
        options: opts.clone(),
        state_times: states.iter().map(|w| w.time()).collect(),
        omega_af: states.first().map_or(f64::NAN, |w| w.omega_af()),
        omega_ring: None,
        points: summarize(&keys, &perturbed, &reference, &floor),
        reference,
    })
}

/// The curve as CSV.
pub fn scan_csv(r: &ScanResult) -> String {
    let mut s = String::from(
        "form,omega,omega_over_pi,time_to_slip,time_to_slip_se,censored,states,d_mu,d_mu_se,d_theta,d_theta_se,d_sigma,d_sigma_se,normal_gain,normal_gain_se,normal_floor,normal_floor_se\n",
    );
    for p in &r.points {
        let _ = writeln!(
            s,
            "{},{:.6},{:.4},{:.4},{:.4},{},{},{:.6e},{:.6e},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            p.form,
            p.omega,
            p.omega / std::f64::consts::PI,
            p.time_to_slip.mean,
            p.time_to_slip.se,
            p.censored,
            r.reference.len(),
            p.d_mu.mean,
            p.d_mu.se,
            p.d_theta.mean,
            p.d_theta.se,
            p.d_sigma.mean,
            p.d_sigma.se,
            p.normal_gain.mean,
            p.normal_gain.se,
            p.normal_floor.mean,
            p.normal_floor.se
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(t: f64, censored: bool, mu: f64, theta: f64) -> CopyOutcome {
        CopyOutcome {
            time_to_slip: t,
            censored,
            mu,
            theta,
            sigma: 2.0 * theta,
            normal_gain: 2.0 * mu,
        }
    }

    /// The lock-in on known signals: a cosine of amplitude 3 at ω on a load of 100 gives 3
    /// over whole periods (to 0.01: the last sample's part of a period). Over p = 2.3 periods
    /// each component leaks into the reading at most its amplitude/(π p) (the image at −ω and
    /// a neighbour at 2ω sum phasors over a non-whole number of turns: at most one turn's
    /// worth, half a turn on average, and the mean's removal at most doubles it), so the
    /// cosine with a 0.5 neighbour at 2ω reads within (3 + 0.5)/(π p) of 3 and the neighbour
    /// alone below 0.5/(π p). The load of 100 leaks nothing (without the mean's removal it
    /// would leak ~100/(π p) ≈ 14).
    #[test]
    fn the_lock_in_reads_the_amplitude_at_its_frequency() {
        let (omega, dt) = (3.0_f64, 0.01);
        let period = 2.0 * std::f64::consts::PI / omega;
        let run = |periods: f64, f: &dyn Fn(f64) -> f64| {
            let mut l = LockIn::new(omega, dt);
            let n = (periods * period / dt).round() as usize;
            (0..n).for_each(|k| l.push(f(k as f64 * dt)));
            l.amplitude()
        };
        let whole = run(10.0, &|t| 100.0 + 3.0 * (omega * t + 0.4).cos());
        assert!((whole - 3.0).abs() < 0.01, "{whole}");
        let p = 2.3;
        let leak = |a: f64| a / (std::f64::consts::PI * p);
        let part = run(p, &|t| {
            100.0 + 3.0 * (omega * t + 0.4).cos() + 0.5 * (2.0 * omega * t).sin()
        });
        assert!((part - 3.0).abs() < leak(3.5), "{part}");
        let other = run(p, &|t| 100.0 + 0.5 * (2.0 * omega * t).sin());
        assert!(other < leak(0.5), "{other}");
        assert!(LockIn::new(omega, dt).amplitude().is_nan());
        assert_eq!(
            oscillating_force(PerturbationForm::Compressive, 0.05, 1.0, 100.0),
            2.5
        );
    }

    #[test]
    fn censoring_and_error_bars_on_a_synthetic_case() {
        // three states; one (form, ω). Times 10, 30 and censored at the horizon 50: the
        // restricted mean is 30, its standard error sqrt(((20² + 0 + 20²)/2)/3) = 11.547;
        // one censored. Δθ = (1, 2, 3) − 0: mean 2, se sqrt(1/3) = 0.5774.
        let keys = [(PerturbationForm::Compressive, 4.4)];
        let reference = [
            o(40.0, false, 0.3, 80.0),
            o(40.0, false, 0.4, 80.0),
            o(50.0, true, 0.5, 80.0),
        ];
        let perturbed = vec![
            vec![o(10.0, false, 0.31, 81.0)],
            vec![o(30.0, false, 0.41, 82.0)],
            vec![o(50.0, true, 0.51, 83.0)],
        ];
        let p = &summarize(&keys, &perturbed, &reference, &[])[0];
        assert!((p.time_to_slip.mean - 30.0).abs() < 1e-12);
        assert!((p.time_to_slip.se - (800.0f64 / 2.0 / 3.0).sqrt()).abs() < 1e-9);
        assert_eq!(p.censored, 1);
        assert!((p.d_theta.mean - 2.0).abs() < 1e-12);
        assert!((p.d_theta.se - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((p.d_sigma.mean - 4.0).abs() < 1e-12);
        assert!((p.d_mu.mean - 0.01).abs() < 1e-12);
        assert!(p.d_mu.se < 1e-12);
    }

    #[test]
    fn options_are_checked() {
        let ok = ScanOptions {
            states: 5,
            every: 20.0,
            omegas: vec![1.0],
            forms: vec![PerturbationForm::Compressive],
            amplitude: 0.05,
            horizon: 50.0,
            window: 10.0,
            jobs: 2,
            search_within: DEFAULT_SEARCH,
        };
        assert!(ok.validate().is_ok());
        let e = |f: &dyn Fn(&mut ScanOptions)| {
            let mut o = ok.clone();
            f(&mut o);
            o.validate().unwrap_err().to_string()
        };
        assert!(e(&|o| o.amplitude = 0.5).contains("amplitude"));
        assert!(e(&|o| o.omegas = vec![f64::NAN]).contains("omegas"));
        assert!(e(&|o| o.states = 0).contains("states"));
        assert!(e(&|o| o.window = 60.0).contains("window"));
    }
}
