//! The lab's twin faults: "Shake it — or leave it?" `POST /api/twins` forks the current state
//! into copies beside the running simulation — one shaken by the pressure perturbation at the
//! asked ω and A, one left alone, and optionally null twins (the chaos floor: one grain 10⁻⁹
//! d/time faster) — and follows them side by side, one plate sample each in turn on one
//! thread, to their next failure. They are `measure::trigger`'s copies (the same failure,
//! advance and null spread as `fault-lab trigger`). Their x and μ_eff are kept every
//! [`TWINS_SERIES_EVERY`] for the page; progress as `twins_progress` events, the end as
//! `twins_ended`; `GET /api/twins` shows the running or the last one, `DELETE /api/twins`
//! cancels it (seen within `measure::CANCEL_STEPS` steps). One at a time; its budget: every copy at most
//! [`MAX_TWINS_HORIZON`] time units, and a slip still open there followed to its end (at most
//! `measure::trigger::FAILURE_TAIL` more).
//!
//! Units: time in sqrt(m/k_m), x in d, ω in rad per time unit.

use super::{Job, JobBudget, JobInfo, JobReport, Lab, Report, Work};
use crate::engine::state::config::{PerturbationForm, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::World;
use crate::lab::error::CommandError;
use crate::lab::jobs::scan::shown;
use crate::measure::trigger::{
    BranchResult, CopyKind, CopyLimits, CopyOutcome, CopyRun, CopySpec, Shape, FAILURE_TAIL,
};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// Longest a copy is followed [time units]: beyond it, a copy without a failure is censored.
pub const MAX_TWINS_HORIZON: f64 = 3000.0;
/// Most null twins.
pub const MAX_NULL_TWINS: usize = 4;
/// Interval of the copies' x and μ_eff in the status [time units].
pub const TWINS_SERIES_EVERY: f64 = 0.5;
/// The message of a cancelled run.
pub const TWINS_CANCELLED: &str = "the twin faults were cancelled";

/// A twin-faults request; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TwinsRequest {
    /// The shaken copy's ω [rad/time] (default: the live perturbation's, else the lab's
    /// ω_ring, else Eq. (1)'s ω_AF).
    #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
    pub omega: Option<f64>,
    /// Its amplitude A, 0 < A ≤ 0.2 (default 0.05).
    #[schema(exclusive_minimum = 0.0, maximum = 0.2)]
    pub amplitude: f64,
    /// Its form (default compressive).
    pub form: PerturbationForm,
    /// Sustained (on until the failure) or transient (a train of `periods`, then off).
    pub shape: Shape,
    /// Periods of a transient train, 1–1000.
    #[schema(minimum = 1.0, maximum = 1000.0)]
    pub periods: f64,
    /// Null twins, 0–4 (default 2).
    #[schema(maximum = 4)]
    pub null_twins: usize,
    /// How long each copy is followed at most [time units], 10–3000 (default 1500).
    #[schema(minimum = 10.0, maximum = 3000.0)]
    pub horizon: f64,
}

crate::lab::shapes::echoed!(TwinsRequestEcho, TwinsRequest);

impl Default for TwinsRequest {
    fn default() -> Self {
        Self {
            omega: None,
            amplitude: 0.05,
            form: PerturbationForm::Compressive,
            shape: Shape::Sustained,
            periods: 10.0,
            null_twins: 2,
            horizon: 1500.0,
        }
    }
}

impl TwinsRequest {
    /// The copies and their limits, with `omega` [rad/time] the shaken copy's; bounds named.
    pub fn copies(&self, omega: f64) -> Result<(Vec<CopySpec>, CopyLimits), CommandError> {
        let bad = |m: String| Err(CommandError::bad(m));
        if !(omega.is_finite() && omega > 0.0 && omega <= 100.0) {
            return bad(format!(
                "omega must be in (0, 100] rad/time (got {})",
                shown(omega)
            ));
        }
        if !(self.amplitude.is_finite()
            && self.amplitude > 0.0
            && self.amplitude <= MAX_PERTURBATION_AMPLITUDE)
        {
            return bad(format!(
                "amplitude must be in (0, {MAX_PERTURBATION_AMPLITUDE}] (got {})",
                shown(self.amplitude)
            ));
        }
        if !(self.periods.is_finite() && (1.0..=1000.0).contains(&self.periods)) {
            return bad(format!(
                "periods must be in [1, 1000] (got {})",
                shown(self.periods)
            ));
        }
        if self.null_twins > MAX_NULL_TWINS {
            return bad(format!(
                "null_twins must be in [0, {MAX_NULL_TWINS}] (got {})",
                self.null_twins
            ));
        }
        if !(self.horizon.is_finite() && (10.0..=MAX_TWINS_HORIZON).contains(&self.horizon)) {
            return bad(format!(
                "horizon must be in [10, {MAX_TWINS_HORIZON}] time units (got {})",
                shown(self.horizon)
            ));
        }
        let mut specs = vec![
            CopySpec {
                kind: CopyKind::Perturbed {
                    form: self.form,
                    omega,
                    amplitude: self.amplitude,
                    shape: self.shape,
                },
                follow: 0,
            },
            CopySpec {
                kind: CopyKind::Control,
                follow: 0,
            },
        ];
        specs.extend((0..self.null_twins).map(|twin| CopySpec {
            kind: CopyKind::Null { twin },
            follow: 0,
        }));
        Ok((
            specs,
            CopyLimits {
                cap: self.horizon,
                periods: self.periods,
                follow_cap: self.horizon,
            },
        ))
    }
}

/// One copy's plate signals as they went.
#[derive(Debug, Clone, Default, Serialize, utoipa::ToSchema)]
pub struct TwinSeries {
    /// `shaken`, `left alone`, `null 1`, …
    pub name: String,
    /// Times [time units], x of the top plate [d], μ_eff.
    pub t: Vec<f64>,
    pub x: Vec<f64>,
    pub mu: Vec<f64>,
    /// Its failure's start, once seen [time units].
    #[schema(required = true)]
    pub failed_at: Option<f64>,
}

/// What the twins found.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct TwinsResult {
    /// The state's time [time units] and the shaken copy's ω [rad/time].
    pub t: f64,
    pub omega: f64,
    /// The shaken copy, the one left alone and the null twins.
    pub shaken: CopyOutcome,
    pub left_alone: CopyOutcome,
    pub nulls: Vec<CopyOutcome>,
    /// t_left_alone − t_shaken [time units] (null: one of them did not fail).
    #[schema(required = true)]
    pub advance: Option<f64>,
    /// The standard deviation of the unperturbed copies' failure times (null: fewer than
    /// two failed) [time units].
    #[schema(required = true)]
    pub null_spread: Option<f64>,
    /// `measure::trigger::beyond_null`: earlier than every unperturbed copy by at least two
    /// null spreads.
    pub beyond_null: bool,
    /// The answer in words.
    pub text: String,
}

impl TwinsResult {
    fn of(t: f64, omega: f64, outcomes: Vec<CopyOutcome>) -> Self {
        let shaken = outcomes[0].clone();
        let left_alone = outcomes[1].clone();
        let nulls = outcomes[2..].to_vec();
        let branch = crate::measure::trigger::Branch {
            cycle: 0,
            phase_target: f64::NAN,
            phase: f64::NAN,
            t,
            t_cycle_start: f64::NAN,
            t_failure: left_alone.failure.map_or(f64::NAN, |f| f.t_start),
        };
        let measured = BranchResult::of(branch, outcomes, 0.0).ok();
        let advance = measured
            .as_ref()
            .and_then(|m| m.perturbed.first())
            .filter(|a| !a.censored)
            .map(|a| a.advance);
        let spread = measured
            .as_ref()
            .map(|m| m.null_spread.sd)
            .filter(|s| s.is_finite());
        let beyond = measured
            .as_ref()
            .and_then(|m| m.perturbed.first())
            .is_some_and(|a| a.beyond_null);
        let chance = match spread {
            Some(s) => format!(
                "; chance alone moves it by ±{s:.1} ({} null twin{})",
                nulls.len(),
                if nulls.len() == 1 { "" } else { "s" }
            ),
            None if nulls.is_empty() => {
                "; without null twins, chance's share is not measured".into()
            }
            None => "; the null twins did not all fail, so chance's share is not measured".into(),
        };
        let text = match (shaken.failure, left_alone.failure) {
            (Some(s), Some(l)) => {
                let d = l.t_start - s.t_start;
                let way = if d > 0.0 {
                    format!("the shaken fault failed {d:.1} time units earlier")
                } else if d < 0.0 {
                    format!("the shaken fault failed {:.1} time units later", -d)
                } else {
                    "both failed at the same time".into()
                };
                format!(
                    "{way}{chance}{}",
                    if beyond {
                        ": beyond chance"
                    } else {
                        ": within what chance does"
                    }
                )
            }
            (None, Some(l)) => format!(
                "the fault left alone failed after {:.1} time units; the shaken one had not failed by {:.0}{chance}",
                l.after_branch, shaken.ran
            ),
            (Some(s), None) => format!(
                "the shaken fault failed after {:.1} time units; the one left alone had not failed by {:.0}{chance}",
                s.after_branch, left_alone.ran
            ),
            (None, None) => format!(
                "neither failed within {:.0} time units",
                shaken.ran.max(left_alone.ran)
            ),
        };
        Self {
            t,
            omega,
            shaken,
            left_alone,
            nulls,
            advance,
            null_spread: spread,
            beyond_null: beyond,
            text,
        }
    }
}

/// The twins as `GET /api/twins` shows them.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct TwinsStatus {
    /// Twin runs started so far (this one's number).
    pub id: u64,
    /// Running now.
    pub running: bool,
    /// Time the copies have been followed [time units], of `horizon`.
    pub followed: f64,
    pub horizon: f64,
    /// Live time when they were forked [time units].
    pub started_at: f64,
    /// What was asked, and the shaken copy's ω [rad/time].
    pub request: TwinsRequestEcho,
    pub omega: f64,
    /// The copies' plate signals so far.
    pub series: Vec<TwinSeries>,
    /// The result, once finished.
    #[schema(required = true)]
    pub result: Option<TwinsResult>,
    /// The forked state is of the lab's current run.
    pub current_run: bool,
    /// Why they ended without a result (cancelled, or an error).
    #[schema(required = true)]
    pub ended: Option<String>,
    /// Their budget.
    pub budget: JobBudget,
}

/// A piece of the copies' signals, sent back as they go.
#[derive(Debug, Clone)]
pub struct TwinsProgress {
    /// Per copy, in order: the new (t, x, μ) and the failure's start if it came.
    pub points: Vec<(Vec<[f64; 3]>, Option<f64>)>,
    /// Time followed [time units].
    pub followed: f64,
}

/// Follow the copies of `state` side by side, one plate sample each in turn, sending their
/// signals every `report_every` wall seconds through `progress`. `Ok(None)`: cancelled.
pub(crate) fn run(
    state: &World,
    specs: &[CopySpec],
    limits: &CopyLimits,
    cancel: &std::sync::Arc<AtomicBool>,
    report_every: f64,
    mut progress: impl FnMut(TwinsProgress),
) -> Result<Option<Vec<CopyOutcome>>, String> {
    let twins = specs
        .iter()
        .filter(|s| matches!(s.kind, CopyKind::Null { .. }))
        .count();
    let mut runs: Vec<CopyRun> = specs
        .iter()
        .map(|s| CopyRun::new(state, *s, twins, limits).map(|r| r.cancelled_by(cancel.clone())))
        .collect::<anyhow::Result<_>>()
        .map_err(|e| e.to_string())?;
    let t0 = state.time();
    let mut done: Vec<Option<CopyOutcome>> = vec![None; runs.len()];
    let mut pending: Vec<(Vec<[f64; 3]>, Option<f64>)> = vec![(Vec::new(), None); runs.len()];
    let mut next_point = vec![t0; runs.len()];
    let mut clock = std::time::Instant::now();
    while done.iter().any(Option::is_none) {
        for (k, run) in runs.iter_mut().enumerate() {
            if done[k].is_some() {
                continue;
            }
            if cancel.load(Ordering::Relaxed) {
                return Ok(None);
            }
            let finished = match run.advance() {
                Ok(f) => f,
                Err(_) if cancel.load(Ordering::Relaxed) => return Ok(None),
                Err(e) => return Err(e.to_string()),
            };
            let s = run.sample();
            if s.t >= next_point[k] - 1e-9 {
                pending[k].0.push([s.t, s.x_top, s.mu_eff]);
                next_point[k] = s.t + TWINS_SERIES_EVERY;
            }
            if let Some(o) = finished {
                pending[k].1 = o.failure.map(|f| f.t_start);
                done[k] = Some(o);
            }
        }
        if clock.elapsed().as_secs_f64() >= report_every || done.iter().all(Option::is_some) {
            clock = std::time::Instant::now();
            let followed = runs.iter().map(|r| r.sample().t - t0).fold(0.0, f64::max);
            progress(TwinsProgress {
                points: std::mem::replace(&mut pending, vec![(Vec::new(), None); runs.len()]),
                followed,
            });
        }
    }
    Ok(Some(done.into_iter().flatten().collect()))
}

/// The twins as the lab keeps them: their status (signals and outcome written in by the
/// slot).
pub struct TwinsJob {
    status: TwinsStatus,
}

/// The twins report their signals this often [wall seconds].
const TWINS_REPORT_EVERY: f64 = 0.5;

impl Job for TwinsJob {
    const KIND: &'static str = "twin faults";
    const NONE_RUNNING: &'static str = "no twin faults are running";
    type Request = TwinsRequest;
    type Progress = Box<TwinsProgress>;
    type Output = Vec<CopyOutcome>;
    type Status = TwinsStatus;
    /// Time followed, of the horizon [time units].
    type Tick = (f64, f64);
    /// The status without the signals (they are in `GET /api/twins`).
    type Ended = TwinsStatus;
    type Shelf = ();

    fn check(req: &TwinsRequest, lab: &Lab) -> Result<(), CommandError> {
        req.copies(omega_of(req, lab)).map(|_| ())
    }

    /// Refused while a slip is under way: the twins time the next failure from a stuck fault.
    fn start(
        req: TwinsRequest,
        id: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
        let w = lab.world;
        let omega = omega_of(&req, lab);
        let (specs, limits) = req.copies(omega)?;
        // a fork mid-slip times the tail of that slip, which the copies' detectors (started
        // at the fork) class by its rest alone: the twins start from a stuck state
        if lab.slipping {
            return Err(CommandError::conflict(
                "a slip is under way (a failure or a micro-slip): twin faults time the next failure from a stuck fault; ask again in a stick phase (no FAILURE or slipping label)",
            ));
        }
        // the copies start unperturbed whatever the live fault does: the shaken one gets
        // only its own perturbation
        let (copy, _) = super::unperturbed(w);
        let copies = specs.len();
        // a copy is followed to its cap, and a slip open there to its end (at most
        // FAILURE_TAIL more)
        let followed = limits.cap + FAILURE_TAIL;
        let budget = JobBudget {
            grain_steps: (copies * w.n_grains()) as f64 * (followed / w.dt()).ceil(),
            // the job's copy, the copies, and their signals
            memory_bytes: ((copies + 1) * super::copy_bytes(w)
                + copies * 3 * 8 * (followed / TWINS_SERIES_EVERY).ceil() as usize)
                as f64,
            threads: 1,
        };
        let (run_specs, run_limits) = (specs.clone(), limits);
        let work: Work<Self> = Box::new(move |cancel, progress| {
            run(
                &copy,
                &run_specs,
                &run_limits,
                cancel,
                TWINS_REPORT_EVERY,
                |p| progress(Box::new(p)),
            )
        });
        let status = TwinsStatus {
            id,
            running: true,
            followed: 0.0,
            horizon: limits.cap,
            started_at: w.time(),
            request: TwinsRequestEcho(req),
            omega,
            series: series_names(&specs),
            result: None,
            current_run: true,
            ended: None,
            budget,
        };
        Ok((Self { status }, budget, work))
    }

    fn progress(&mut self, _: &JobInfo, p: Box<TwinsProgress>, _: &Lab) -> Option<(f64, f64)> {
        self.status.followed = p.followed;
        for (series, (points, failed)) in self.status.series.iter_mut().zip(p.points) {
            for [t, x, mu] in points {
                series.t.push(t);
                series.x.push(x);
                series.mu.push(mu);
            }
            if failed.is_some() {
                series.failed_at = failed;
            }
        }
        Some((self.status.followed, self.status.horizon))
    }

    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Vec<CopyOutcome>>, String>,
        _: &mut (),
        _: &mut Lab,
    ) -> String {
        let id = info.id;
        self.status.running = false;
        match result {
            Ok(Some(outcomes)) => {
                self.status.result = Some(TwinsResult::of(
                    self.status.started_at,
                    self.status.omega,
                    outcomes,
                ))
            }
            Ok(None) => self.status.ended = Some(TWINS_CANCELLED.into()),
            Err(e) => self.status.ended = Some(e),
        }
        match (&self.status.result, &self.status.ended) {
            (Some(r), _) => format!("twin faults {id}: {}", r.text),
            (None, Some(e)) => format!("twin faults {id}: {e}"),
            (None, None) => format!("twin faults {id} ended"),
        }
    }

    fn ended(&self, info: &JobInfo) -> Option<TwinsStatus> {
        // the event says how they ended; the signals are in GET /api/twins
        let mut brief = self.status(info);
        brief.series.iter_mut().for_each(|s| {
            s.t.clear();
            s.x.clear();
            s.mu.clear();
        });
        Some(brief)
    }

    fn status(&self, info: &JobInfo) -> TwinsStatus {
        let mut s = self.status.clone();
        s.current_run = info.current_run;
        s
    }

    fn started_note(&self, info: &JobInfo) -> String {
        let s = &self.status;
        format!(
            "twin faults {} forked at t = {:.1}: shaken at ω = {:.3}π, A = {}, and left alone, with {} null twins",
            info.id,
            s.started_at,
            s.omega / std::f64::consts::PI,
            s.request.amplitude,
            s.request.null_twins
        )
    }

    fn busy(&self, _: &JobInfo) -> CommandError {
        CommandError::conflict(
            "twin faults are already running; wait for them or cancel them (DELETE /api/twins)",
        )
    }

    fn wrap(id: u64, report: Report<Self>) -> JobReport {
        JobReport::Twins(id, report)
    }
}

/// The shaken copy's ω [rad/time]: the request's, else the live perturbation's, else the
/// lab's ω_ring, else Eq. (1)'s ω_AF.
fn omega_of(req: &TwinsRequest, lab: &Lab) -> f64 {
    let w = lab.world;
    let live = &w.perturbation;
    req.omega.unwrap_or_else(|| {
        if live.is_active() {
            live.omega
        } else {
            lab.ring.map_or_else(|| w.omega_af(), |r| r.0)
        }
    })
}

/// The series' names for the copies of `specs`.
pub(crate) fn series_names(specs: &[CopySpec]) -> Vec<TwinSeries> {
    specs
        .iter()
        .map(|s| TwinSeries {
            name: match s.kind {
                CopyKind::Perturbed { .. } => "shaken".into(),
                CopyKind::Control => "left alone".into(),
                CopyKind::Null { twin } => format!("null {}", twin + 1),
                CopyKind::PressureStep { .. } => "pressure step".into(),
            },
            ..TwinSeries::default()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults are accepted; every bound names its field.
    #[test]
    fn the_default_twins_are_accepted_and_bounds_name_their_field() {
        let r = TwinsRequest::default();
        let (specs, limits) = r.copies(3.4).unwrap();
        assert_eq!(specs.len(), 4);
        assert_eq!(specs[1].kind, CopyKind::Control);
        assert_eq!(limits.cap, 1500.0);
        let e = |f: &dyn Fn(&mut TwinsRequest), omega: f64| {
            let mut r = TwinsRequest::default();
            f(&mut r);
            r.copies(omega).unwrap_err().error
        };
        assert!(e(&|_| {}, 0.0).contains("omega"));
        assert!(e(&|_| {}, f64::NAN).contains("omega"));
        assert!(e(&|r| r.amplitude = 0.0, 1.0).contains("amplitude"));
        assert!(e(&|r| r.amplitude = 0.3, 1.0).contains("amplitude"));
        assert!(e(&|r| r.null_twins = 5, 1.0).contains("null_twins"));
        assert!(e(&|r| r.horizon = 1e9, 1.0).contains("horizon"));
        assert!(e(&|r| r.periods = 0.5, 1.0).contains("periods"));
    }
}
