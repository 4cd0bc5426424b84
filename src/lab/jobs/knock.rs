//! The lab's knock: `POST /api/knock` rings a copy of the live world beside the running
//! simulation, never pausing or touching it. The copy's drive is stopped (V = 0, the spring
//! held: the replica of Eq. (2)), the copy is knocked and followed for its horizon, and the
//! bottom plate's normal force (the fault's seismometer) is fitted with damped sinusoids by
//! `measure::acoustics::ringdown`, exactly as `fault-lab ringdown` does for one state. One knock
//! at a time, on a thread of its own; progress as `knock_progress` events, the end as
//! `knock_ended`; `GET /api/knock` shows the running or the last one, `DELETE /api/knock`
//! cancels it. Its budget: one copy of at most [`MAX_KNOCK_HORIZON`] time units.
//!
//! Units: time in sqrt(m/k_m), ω in rad per time unit, forces in units of the load p₀ Lx Ly.

use super::{Job, JobBudget, JobInfo, JobReport, Lab, Report, Work};
use crate::lab::error::CommandError;
use crate::lab::jobs::scan::shown;
use crate::measure::acoustics::ringdown::{
    hann_power, Knock, Linearity, RingdownOptions, StateRing, MAX_PLATE_KICK, MAX_PRESSURE_KICK,
};
use serde::{Deserialize, Serialize};
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// What a cancelled knock's status says it ended with.
pub const KNOCK_CANCELLED: &str = "the knock was cancelled";
/// Longest a lab knock follows its copy [time units]: about half a minute of one core for
/// the shipped state.
pub const MAX_KNOCK_HORIZON: f64 = 60.0;
/// Shortest horizon [time units]: ten periods of the ring (≈ 2 time units each). The fit
/// needs them to tell the ring from the plate's slower motion: followed for 10 time units,
/// the shipped state's dominant fitted mode is a 0.63π component, for 30 its ring at ≈ π.
pub const MIN_KNOCK_HORIZON: f64 = 20.0;
/// Sampling interval of the ring the status carries (the fit uses the finer 0.005) [time].
pub const KNOCK_TRACE_EVERY: f64 = 0.02;
/// The ring's spectrum in the status: ω from 0 to this [rad/time] (6π) …
pub const KNOCK_SPECTRUM_MAX: f64 = 6.0 * std::f64::consts::PI;
/// … on this many points.
pub const KNOCK_SPECTRUM_POINTS: usize = 301;

/// How the copy is knocked (`measure::acoustics::ringdown::Knock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum KnockForm {
    /// The top plate's z velocity changed by `size` [d/time].
    PlateVz,
    /// The top plate's x velocity changed by `size` [d/time].
    PlateVx,
    /// The pressure multiplied by 1 + `size` from the knock on.
    PressureStep,
    /// The pressure multiplied by 1 + `size` for 0.05 time units.
    PressurePulse,
}

/// A knock request (`POST /api/knock`); every field has a default: `plate-vz`, 0.01, 30.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct KnockRequest {
    /// The knock's form.
    pub form: KnockForm,
    /// Its size: a velocity [d/time] (|size| ≤ 1) or a relative pressure (|size| ≤ 0.5),
    /// non-zero.
    #[schema(minimum = -1.0, maximum = 1.0)]
    pub size: f64,
    /// How long the knocked copy is followed [time units], 20–60.
    #[schema(minimum = 20.0, maximum = 60.0)]
    pub horizon: f64,
}

crate::lab::shapes::echoed!(KnockRequestEcho, KnockRequest);

impl Default for KnockRequest {
    fn default() -> Self {
        Self {
            form: KnockForm::PlateVz,
            size: 0.01,
            horizon: 30.0,
        }
    }
}

impl KnockRequest {
    /// The knock itself.
    pub fn knock(&self) -> Knock {
        match self.form {
            KnockForm::PlateVz => Knock::PlateVz(self.size),
            KnockForm::PlateVx => Knock::PlateVx(self.size),
            KnockForm::PressureStep => Knock::PressureStep(self.size),
            KnockForm::PressurePulse => Knock::PressurePulse(self.size),
        }
    }

    /// The ring-down's options for one state of time step `dt`, checked against the lab's
    /// bounds (the field named in the error).
    pub fn options(&self, dt: f64) -> Result<RingdownOptions, CommandError> {
        let bound = match self.form {
            KnockForm::PlateVz | KnockForm::PlateVx => MAX_PLATE_KICK,
            _ => MAX_PRESSURE_KICK,
        };
        if !(self.size.is_finite() && self.size != 0.0 && self.size.abs() <= bound) {
            return Err(CommandError::bad(format!(
                "size must be a non-zero number with |size| ≤ {bound} for {} (got {})",
                self.knock().label().split(':').next().unwrap_or("the form"),
                shown(self.size)
            )));
        }
        if !(self.horizon.is_finite()
            && (MIN_KNOCK_HORIZON..=MAX_KNOCK_HORIZON).contains(&self.horizon))
        {
            return Err(CommandError::bad(format!(
                "horizon must be in [{MIN_KNOCK_HORIZON}, {MAX_KNOCK_HORIZON}] time units (got {})",
                shown(self.horizon)
            )));
        }
        let base = RingdownOptions::default();
        let opts = RingdownOptions {
            knock: self.knock(),
            states: 1,
            horizon: self.horizon,
            sample_every: (base.sample_every / dt).round().max(1.0) * dt,
            ..base
        };
        opts.validate(dt).map_err(CommandError::bad)?;
        Ok(opts)
    }
}

/// What a finished knock measured, as the page draws it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct KnockResult {
    /// Live time of the state that was copied [time units].
    pub t: f64,
    /// The knock, as the command line writes it (`plate-vz:0.01`).
    pub knock: String,
    /// The state was in a slip when copied: its ring is the slip's, not a stick state's.
    pub slipping: bool,
    /// Eq. (1)'s ω_AF of the state [rad/time].
    pub omega_af: f64,
    /// The fitted ring of the bottom plate's normal force: ω_ring [rad/time] (null: no ring
    /// above 0.15π found).
    #[schema(required = true)]
    pub omega_ring: Option<f64>,
    /// Its decay rate Γ [1/time].
    #[schema(required = true)]
    pub gamma: Option<f64>,
    /// Its quality factor Q = ω/(2Γ).
    #[schema(required = true)]
    pub q: Option<f64>,
    /// Its amplitude at the start of the fit [load].
    #[schema(required = true)]
    pub amplitude: Option<f64>,
    /// rms(signal − model)/rms(signal) of the fit.
    #[schema(nullable)]
    pub residual: f64,
    /// The fit starts this long after the knock [time units].
    pub fit_from: f64,
    /// The load p₀ Lx Ly the forces are in units of [k_m d].
    pub load: f64,
    /// Sampling interval of `ring` [time units].
    pub ring_every: f64,
    /// The bottom plate's normal force after the knock, minus its value at the knock [load].
    #[schema(value_type = Vec<Option<f64>>)]
    pub ring: Vec<f64>,
    /// The ring's Hann-windowed power spectrum from `fit_from` on: ω [rad/time] …
    pub spectrum_omega: Vec<f64>,
    /// … and its power (the largest 1).
    #[schema(value_type = Vec<Option<f64>>)]
    pub spectrum_power: Vec<f64>,
    /// The fitted model (the sum of the fit's damped sinusoids) at the ring's samples from
    /// `fit_from` on, in the ring's units (for the recording: the page draws the fit from its
    /// figures) …
    #[serde(skip)]
    pub fit: Vec<f64>,
    /// … at these times since the knock [time units].
    #[serde(skip)]
    pub fit_times: Vec<f64>,
    /// How far the knock took the contact network (contacts opened or closed, sliding).
    pub linearity: Linearity,
    /// Whether the fit is a clean ring: a decaying mode (Γ > 0) that leaves at most
    /// [`CLEAN_RESIDUAL`] of the signal's rms unexplained. Only a clean ring stands for the
    /// lab's ω_ring.
    pub clean: bool,
    /// The live world's pressure factor p/p₀ when the perturbation was on: the knocked copy
    /// had it switched off at the knock (its pressure stepped to p₀), so that the forcing is
    /// not fitted as the fault's ring. None: the perturbation was off.
    #[schema(required = true)]
    pub perturbation_removed: Option<f64>,
}

/// Largest rms residual of a clean ring's fit (a fit leaving more than half the signal's rms
/// unexplained says little of the ring).
pub const CLEAN_RESIDUAL: f64 = 0.5;

impl KnockResult {
    /// The result of one state's ring (`load` the state's p₀ Lx Ly).
    pub(crate) fn of(
        ring: &StateRing,
        opts: &RingdownOptions,
        load: f64,
        slipping: bool,
        perturbation_removed: Option<f64>,
    ) -> Self {
        let fit = ring.fits.first();
        let (trace, dt) = match &ring.traces {
            Some(tr) => (tr.bottom_normal.as_slice(), tr.dt),
            None => (&[][..], opts.sample_every),
        };
        let f0 = trace.first().copied().unwrap_or(0.0);
        let stride = ((KNOCK_TRACE_EVERY / dt).round() as usize).max(1);
        let ring_trace = trace
            .iter()
            .step_by(stride)
            .map(|f| (f - f0) / load)
            .collect();
        let spectrum_omega: Vec<f64> = (0..KNOCK_SPECTRUM_POINTS)
            .map(|k| k as f64 * KNOCK_SPECTRUM_MAX / (KNOCK_SPECTRUM_POINTS - 1) as f64)
            .collect();
        let skip = ((opts.fit_from / dt).round() as usize).min(trace.len());
        let mut power = hann_power(&trace[skip..], dt, &spectrum_omega);
        let top = power.iter().cloned().fold(0.0, f64::max);
        if top > 0.0 {
            power.iter_mut().for_each(|p| *p /= top);
        }
        let (mut fit_curve, mut fit_times) = (Vec::new(), Vec::new());
        if let Some(f) = fit {
            let model = crate::measure::acoustics::fit::evaluate(&f.modes, trace.len() - skip, dt);
            for k in (0..trace.len()).step_by(stride).filter(|&k| k >= skip) {
                fit_curve.push((f.mean + model[k - skip] - f0) / load);
                fit_times.push(k as f64 * dt);
            }
        }
        let m = ring.ring.as_ref();
        let residual = fit.map_or(f64::NAN, |f| f.residual);
        Self {
            clean: m.is_some_and(|m| m.gamma > 0.0) && residual <= CLEAN_RESIDUAL,
            perturbation_removed,
            t: ring.t,
            knock: opts.knock.label(),
            slipping,
            omega_af: ring.omega_af,
            omega_ring: m.map(|m| m.omega),
            gamma: m.map(|m| m.gamma),
            q: m.map(|m| m.q).filter(|q| q.is_finite()),
            amplitude: m.map(|m| m.amplitude / load),
            residual,
            fit_from: opts.fit_from,
            load,
            ring_every: dt * stride as f64,
            ring: ring_trace,
            spectrum_omega,
            spectrum_power: power,
            fit: fit_curve,
            fit_times,
            linearity: ring.linearity,
        }
    }
}

/// The lab's knock, as `GET /api/knock` shows it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct KnockStatus {
    /// Knocks started so far (this one's number).
    pub id: u64,
    /// Running now.
    pub running: bool,
    /// Time followed since the knock [time units], of `horizon`.
    pub followed: f64,
    /// See `followed`.
    pub horizon: f64,
    /// Live time when the knock started [time units].
    pub started_at: f64,
    /// What was asked.
    pub request: KnockRequestEcho,
    /// The result, once finished.
    #[schema(required = true)]
    pub result: Option<Arc<KnockResult>>,
    /// The knocked state is of the lab's current run (false once a reset or a restore has
    /// started another: its ring says nothing of the new state).
    pub current_run: bool,
    /// Why it ended without a result (cancelled, or an error).
    #[schema(required = true)]
    pub ended: Option<String>,
    /// Its budget.
    pub budget: JobBudget,
}

/// The knock as the lab keeps it: its status (progress and outcome written in by the slot).
pub struct KnockJob {
    status: KnockStatus,
    /// Time followed when the last progress was announced [time units].
    told: f64,
}

/// What the knock kind keeps between knocks.
#[derive(Default)]
pub struct KnockShelf {
    /// ω_ring of the latest knock of this run that found a clean ring [rad/time].
    pub ring: Option<f64>,
}

/// Progress is reported every this much followed time [time units].
const KNOCK_PROGRESS_EVERY: f64 = 2.0;

impl Job for KnockJob {
    const KIND: &'static str = "knock";
    const NONE_RUNNING: &'static str = "no knock is ringing";
    type Request = KnockRequest;
    /// Time followed [time units].
    type Progress = f64;
    type Output = Box<KnockResult>;
    type Status = KnockStatus;
    /// Time followed, of the horizon [time units].
    type Tick = (f64, f64);
    type Ended = KnockStatus;
    type Shelf = KnockShelf;

    fn check(req: &KnockRequest, lab: &Lab) -> Result<(), CommandError> {
        req.options(lab.world.dt()).map(|_| ())
    }

    fn start(
        req: KnockRequest,
        id: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
        let w = lab.world;
        let opts = req.options(w.dt())?;
        // the forcing is not the fault's ring: a perturbed world's copy is knocked with its
        // perturbation off (its pressure steps back to p₀ with the knock)
        let (copy, perturbation_removed) = super::unperturbed(w);
        let slipping = lab.slipping;
        let load = w.pressure() * w.bx.lx * w.bx.ly;
        let horizon = opts.horizon;
        let budget = JobBudget {
            grain_steps: w.n_grains() as f64 * (horizon / w.dt()).ceil(),
            // the job's copy and the knocked one the ring-down steps
            memory_bytes: (2 * super::copy_bytes(w) + traces_bytes(horizon, opts.sample_every))
                as f64,
            threads: 1,
        };
        let work: Work<Self> = Box::new(move |cancel, progress| {
            let mut followed = |t: f64| progress(t);
            match crate::measure::acoustics::ringdown::ring_state_observed(
                &copy,
                &opts,
                cancel,
                &mut followed,
            ) {
                Ok(r) => Ok(Some(Box::new(KnockResult::of(
                    &r,
                    &opts,
                    load,
                    slipping,
                    perturbation_removed,
                )))),
                Err(_) if cancel.load(Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        });
        let status = KnockStatus {
            id,
            running: true,
            followed: 0.0,
            horizon,
            started_at: w.time(),
            request: KnockRequestEcho(req),
            result: None,
            ended: None,
            current_run: true,
            budget,
        };
        Ok((Self { status, told: 0.0 }, budget, work))
    }

    fn progress(&mut self, _: &JobInfo, followed: f64, _: &Lab) -> Option<(f64, f64)> {
        // the status follows every report; the event every KNOCK_PROGRESS_EVERY
        self.status.followed = followed;
        if followed - self.told < KNOCK_PROGRESS_EVERY - 1e-9 {
            return None;
        }
        self.told = followed;
        Some((followed, self.status.horizon))
    }

    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Box<KnockResult>>, String>,
        shelf: &mut KnockShelf,
        _: &mut Lab,
    ) -> String {
        let id = info.id;
        let status = &mut self.status;
        status.running = false;
        status.followed = status.horizon;
        let pi = std::f64::consts::PI;
        let text = match result {
            Ok(Some(r)) => {
                let removed = r.perturbation_removed.map_or(String::new(), |_| {
                    " (a copy with the perturbation switched off at the knock)".into()
                });
                let text = match (r.omega_ring, r.q) {
                    (Some(w), q) if r.clean => format!(
                        "knock {id} rang at ω_ring = {:.3}π (Q = {}); Eq. (1)'s ω_AF = {:.3}π{}{removed}",
                        w / pi,
                        q.map_or("∞".into(), |q| format!("{q:.1}")),
                        r.omega_af / pi,
                        if r.slipping {
                            " (the state was slipping: the ring is the slip's)"
                        } else {
                            ""
                        }
                    ),
                    (Some(w), _) => format!(
                        "knock {id}: no clean ring (the fit's strongest mode at {:.3}π leaves {:.0} % of the signal unexplained{}){removed}; ω_ring is unchanged",
                        w / pi,
                        100.0 * r.residual,
                        if r.gamma.is_some_and(|g| g <= 0.0) {
                            ", and it does not decay"
                        } else {
                            ""
                        }
                    ),
                    (None, _) => format!("knock {id}: no ring above 0.15π found{removed}"),
                };
                // a knock of an earlier run (reset or restored since) says nothing of this
                // one, and only a clean ring stands for the fault's
                if r.omega_ring.is_some() && r.clean && info.current_run {
                    shelf.ring = r.omega_ring;
                }
                status.result = Some(Arc::from(r));
                text
            }
            Ok(None) => {
                status.ended = Some(KNOCK_CANCELLED.into());
                status.followed = 0.0;
                format!("knock {id} cancelled")
            }
            Err(e) => {
                let text = format!("knock {id} failed: {e}");
                status.ended = Some(e);
                text
            }
        };
        text
    }

    fn ended(&self, info: &JobInfo) -> Option<KnockStatus> {
        Some(self.status(info))
    }

    fn status(&self, info: &JobInfo) -> KnockStatus {
        let mut s = self.status.clone();
        s.current_run = info.current_run;
        s
    }

    fn started_note(&self, info: &JobInfo) -> String {
        format!(
            "knock {} started ({}, followed for {} time units)",
            info.id,
            self.status.request.knock().label(),
            self.status.horizon
        )
    }

    fn busy(&self, _: &JobInfo) -> CommandError {
        CommandError::conflict(
            "a knock is already ringing; wait for it or cancel it (DELETE /api/knock)",
        )
    }

    fn wrap(id: u64, report: Report<Self>) -> JobReport {
        JobReport::Knock(id, report)
    }

    fn new_run(shelf: &mut KnockShelf, _: Option<(&Self, &JobInfo)>) -> Option<KnockStatus> {
        // a ring measured on another run says nothing of this one
        shelf.ring = None;
        None
    }
}

/// Memory of a knock's kept traces: a few signals sampled every `every` for `horizon`
/// [bytes].
fn traces_bytes(horizon: f64, every: f64) -> usize {
    const SIGNALS: usize = 8;
    SIGNALS * std::mem::size_of::<f64>() * ((horizon / every).ceil() as usize + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults are accepted and every bound names its field: a size of zero, beyond
    /// its form's bound or not a number; a horizon outside [20, 60].
    #[test]
    fn the_default_knock_is_accepted_and_bounds_name_their_field() {
        let dt = 0.0025;
        let o = KnockRequest::default().options(dt).unwrap();
        assert_eq!(o.states, 1);
        assert!((o.sample_every - 0.005).abs() < 1e-12);
        let e = |f: &dyn Fn(&mut KnockRequest)| {
            let mut r = KnockRequest::default();
            f(&mut r);
            r.options(dt).unwrap_err().error
        };
        assert!(e(&|r| r.size = 0.0).contains("size"));
        assert!(e(&|r| r.size = f64::NAN).contains("size"));
        assert!(e(&|r| r.size = 1.5).contains("size"));
        // a pressure knock's bound is 0.5, a velocity's 1
        let mut ok = KnockRequest {
            form: KnockForm::PressureStep,
            size: 0.4,
            horizon: 30.0,
        };
        assert!(ok.options(dt).is_ok());
        ok.size = 0.6;
        assert!(ok.options(dt).unwrap_err().error.contains("0.5"));
        assert!(e(&|r| r.horizon = 19.0).contains("horizon"));
        assert!(e(&|r| r.horizon = 61.0).contains("horizon"));
        assert!(e(&|r| r.horizon = f64::INFINITY).contains("horizon"));
        // unknown fields are refused by the JSON reader, a partial body takes the defaults
        assert!(serde_json::from_str::<KnockRequest>(r#"{"sise": 0.1}"#).is_err());
        let partial: KnockRequest = serde_json::from_str(r#"{"size": -0.02}"#).unwrap();
        assert_eq!(partial.form, KnockForm::PlateVz);
        assert_eq!(partial.horizon, 30.0);
    }
}
