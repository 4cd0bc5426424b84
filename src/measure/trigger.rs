//! Dynamic triggering on twin copies, as in the laboratory's and DEM's triggering experiments:
//! from a stick state taken at a phase φ of a stick-slip cycle, exact copies are run to their
//! next **failure** (the slip classes of [`crate::measure::slips`]):
//!
//! - the **control**, left alone: the unperturbed continuation, bit for bit the run's;
//! - **null twins**: copies whose grain `g_k` has its x velocity changed by
//!   [`NULL_KICK`] d/time, far below anything a perturbation does (a stick phase's grains move
//!   at about 10⁻³ d/time). Rounding-level differences part trajectories within 10–20 time
//!   units, so their failure times measure the spread chance alone gives (the chaos floor);
//! - **perturbed copies**: the pressure perturbation at (form, ω, A), either **sustained** (on
//!   until the failure) or **transient** (a train of N periods, then off: a passing wave).
//!
//! Every copy runs until its failure has ended, with no horizon other than a cap (a multiple of
//! the control's remaining time to failure; a slip open at the cap is followed to its end, at
//! most [`FAILURE_TAIL`] more); a copy capped without a failure is censored and says so. Per copy: the failure's start time, μ_eff at its onset (μ_s), its size Δx, Δμ and
//! duration, whether it began while the perturbation was on or after (and the delay), the
//! micro-slips before it, and, when asked, the next failures (recurrence times and drops).
//!
//! [`branch_run`] finds the cycles of an unperturbed run and takes the branch states;
//! [`BranchResult`] turns one branch's copies into clock advances against the null spread.
//! The criteria of "advanced beyond chance" and "triggered" are fixed here ([`beyond_null`]),
//! before any study runs.
//!
//! Layer: a measurement on copies of a world (engine only); the study that plans and gathers
//! branches is `studies::trigger`.

use crate::engine::state::config::PerturbationForm;
use crate::engine::World;
use crate::measure::plate::PlateSample;
use crate::measure::probe::SAMPLE_EVERY;
use crate::measure::slips::{Slip, SlipDetector, SlipEvent, SlipThresholds};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The null twins' change: the x velocity of one grain [d/time].
pub const NULL_KICK: f64 = 1e-9;
/// Longest a failure under way at the cap is followed to its end [time units].
pub const FAILURE_TAIL: f64 = 500.0;
/// Message of a cancelled run.
pub const CANCELLED: &str = "the trigger run was cancelled";

/// How a perturbed copy is shaken.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    PartialOrd,
    Ord,
    Hash,
    utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// On from the branch until the failure.
    Sustained,
    /// A train of `periods` periods from the branch, then switched off (ramped down over the
    /// configuration's ramp time).
    Transient,
}

impl Shape {
    /// Its name in tables.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sustained => "sustained",
            Self::Transient => "transient",
        }
    }
}

impl std::str::FromStr for Shape {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sustained" => Ok(Self::Sustained),
            "transient" => Ok(Self::Transient),
            _ => Err(format!("{s:?}: a shape is `sustained` or `transient`")),
        }
    }
}

/// What a copy is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CopyKind {
    /// Left alone.
    Control,
    /// Null twin `twin` (0-based): grain [`null_grain`] has its x velocity raised by
    /// [`NULL_KICK`].
    Null { twin: usize },
    /// The confining pressure lowered by `delta` of p₀, linearly over `ramp` time units (0:
    /// at once) at the plate samples, and held: the known-answer case (Coulomb's threshold
    /// μ_s p A falls by μ_s δ p₀ A, which the spring reaches that much earlier).
    PressureStep { delta: f64, ramp: f64 },
    /// Shaken by the pressure perturbation.
    Perturbed {
        /// Form of the perturbation.
        form: PerturbationForm,
        /// Angular frequency [rad/time].
        omega: f64,
        /// Relative amplitude A (of p₀).
        amplitude: f64,
        /// Sustained or transient.
        shape: Shape,
    },
}

/// One copy to run from a branch state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CopySpec {
    /// What it is.
    #[serde(flatten)]
    pub kind: CopyKind,
    /// Failures to follow after the first (0: stop at the first failure's end).
    pub follow: usize,
}

/// How every copy of a branch runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CopyLimits {
    /// A copy without a failure this long after the branch is censored [time].
    pub cap: f64,
    /// Periods of a transient train.
    pub periods: f64,
    /// A followed failure not seen this long after the previous one is censored [time].
    pub follow_cap: f64,
}

/// A failure as a copy saw it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FailureSeen {
    /// Its start [time].
    pub t_start: f64,
    /// Its start after the branch [time].
    pub after_branch: f64,
    /// μ_eff at its onset (the static friction it gave way at).
    pub mu_start: f64,
    /// Size Δx [d].
    pub dx: f64,
    /// Friction drop Δμ.
    pub d_mu: f64,
    /// Duration [time].
    pub duration: f64,
    /// Micro-slips between the branch (or the previous failure) and this failure.
    pub micro_before: usize,
}

impl FailureSeen {
    fn of(s: &Slip, t_branch: f64, micro_before: usize) -> Self {
        Self {
            t_start: s.t_start,
            after_branch: s.t_start - t_branch,
            mu_start: s.mu_start,
            dx: s.dx,
            d_mu: s.d_mu,
            duration: s.duration,
            micro_before,
        }
    }
}

/// One copy's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CopyOutcome {
    /// The copy.
    pub spec: CopySpec,
    /// Its first failure after the branch (none: censored at the cap).
    #[schema(required = true)]
    pub failure: Option<FailureSeen>,
    /// Time after the branch at which a transient train was switched off [time].
    #[schema(required = true)]
    pub perturbation_end: Option<f64>,
    /// Whether the failure began while the perturbation was on (sustained: always; transient:
    /// before `perturbation_end`); none for unperturbed copies and censored ones.
    #[schema(required = true)]
    pub during_perturbation: Option<bool>,
    /// Transient: the failure's start after the train ended [time] (negative: during it).
    #[schema(required = true)]
    pub delay: Option<f64>,
    /// The failures followed after the first, in order (a censored one ends the list).
    pub next: Vec<FailureSeen>,
    /// Whether the followed failures stopped at the follow cap.
    pub next_censored: bool,
    /// Time run after the branch [time].
    pub ran: f64,
}

/// The grain a null twin changes: twins spread over the grain indices.
pub fn null_grain(twin: usize, twins: usize, n_grains: usize) -> usize {
    ((twin + 1) * n_grains / (twins + 1)).min(n_grains.saturating_sub(1))
}

/// Run one copy of `branch` (see the module doc). `twins` is the number of null twins of the
/// branch (it places each twin's grain). Cancel is checked at every plate sample.
pub fn run_copy(
    branch: &World,
    spec: CopySpec,
    twins: usize,
    limits: &CopyLimits,
    cancel: &AtomicBool,
) -> Result<CopyOutcome> {
    let mut run = CopyRun::new(branch, spec, twins, limits)?;
    loop {
        if cancel.load(Ordering::Relaxed) {
            bail!("{CANCELLED}");
        }
        if let Some(outcome) = run.advance()? {
            return Ok(outcome);
        }
    }
}

/// One copy of a branch, stepped a plate sample at a time (so that several can be followed
/// side by side and watched as they go): [`run_copy`] is its loop.
pub struct CopyRun {
    spec: CopySpec,
    limits: CopyLimits,
    walker: Walker,
    stepper: crate::engine::Stepper,
    t_branch: f64,
    p_branch: f64,
    train_end: Option<f64>,
    failures: Vec<FailureSeen>,
    micro: usize,
    switched_off: Option<f64>,
    last: PlateSample,
}

impl CopyRun {
    /// The copy of `branch` that `spec` says, before its first step.
    pub fn new(branch: &World, spec: CopySpec, twins: usize, limits: &CopyLimits) -> Result<Self> {
        let mut w = branch.clone();
        let mut train_end = None;
        match spec.kind {
            CopyKind::Control => {}
            CopyKind::Null { twin } => {
                let g = null_grain(twin, twins, w.n_grains);
                w.particles.vel[g].x += NULL_KICK;
            }
            CopyKind::PressureStep { delta, ramp } => {
                if !(delta.is_finite() && delta > 0.0 && delta < 1.0) {
                    bail!("a pressure step's δ must be in (0, 1) (got {delta})");
                }
                if !(ramp.is_finite() && (0.0..=1e4).contains(&ramp)) {
                    bail!("a pressure step's ramp must be in [0, 10⁴] time units (got {ramp})");
                }
                if ramp == 0.0 {
                    let p = w.pressure * (1.0 - delta);
                    w.set_pressure(p);
                }
            }
            CopyKind::Perturbed {
                form,
                omega,
                amplitude,
                shape,
            } => {
                w.perturbation
                    .set(form, amplitude, omega)
                    .map_err(|e| anyhow::anyhow!("perturbation: {e}"))?;
                if shape == Shape::Transient {
                    train_end = Some(limits.periods * std::f64::consts::TAU / omega);
                }
            }
        }
        Ok(Self {
            spec,
            limits: *limits,
            t_branch: branch.time(),
            p_branch: branch.pressure,
            last: PlateSample::of(&w),
            walker: Walker::new(&w),
            stepper: crate::engine::Stepper::new(1),
            train_end,
            failures: Vec::new(),
            micro: 0,
            switched_off: None,
        })
    }

    /// Look at `cancel` within every [`crate::measure::CANCEL_STEPS`] steps: once it is set,
    /// [`Self::advance`] ends in an error of [`CANCELLED`].
    pub fn cancelled_by(mut self, cancel: Arc<AtomicBool>) -> Self {
        self.walker.cancel = Some(cancel);
        self
    }

    /// The copy's world now.
    pub fn world(&self) -> &World {
        &self.walker.w
    }

    /// Its latest plate sample.
    pub fn sample(&self) -> &PlateSample {
        &self.last
    }

    /// What the copy is.
    pub fn spec(&self) -> &CopySpec {
        &self.spec
    }

    /// Step to the next plate sample; the outcome once the copy is done.
    pub fn advance(&mut self) -> Result<Option<CopyOutcome>> {
        let (s, ev) = self.walker.sample(&mut self.stepper)?;
        self.last = s;
        let t = s.t;
        let since = t - self.t_branch;
        if let CopyKind::PressureStep { delta, ramp } = self.spec.kind {
            if ramp > 0.0 && since <= ramp + 1e-9 {
                self.walker
                    .w
                    .set_pressure(self.p_branch * (1.0 - delta * (since / ramp).min(1.0)));
            }
        }
        if let (Some(end), None) = (self.train_end, self.switched_off) {
            if since >= end {
                self.walker.w.perturbation.switch_off();
                self.switched_off = Some(since);
            }
        }
        if let Some(SlipEvent::Ended(slip)) = ev {
            if slip.is_failure() {
                self.failures
                    .push(FailureSeen::of(&slip, self.t_branch, self.micro));
                self.micro = 0;
                if self.failures.len() > self.spec.follow {
                    return Ok(Some(self.outcome(false)));
                }
            } else {
                self.micro += 1;
            }
        }
        // the cap of the current wait: the first failure's, or the follow cap after the last
        let (waited, cap) = match self.failures.last() {
            None => (since, self.limits.cap),
            Some(f) => (t - f.t_start, self.limits.follow_cap),
        };
        // a slip open at the cap may still turn out a failure: it is followed to its end
        if waited >= cap && !self.walker.det.in_slip() {
            return Ok(Some(self.outcome(!self.failures.is_empty())));
        }
        if waited >= cap + FAILURE_TAIL {
            bail!(
                "a failure under way at the cap did not end within {FAILURE_TAIL} time units (t = {t})"
            );
        }
        Ok(None)
    }

    fn outcome(&self, censored_next: bool) -> CopyOutcome {
        let ran = self.walker.w.time() - self.t_branch;
        let first = self.failures.first().copied();
        let perturbed = matches!(self.spec.kind, CopyKind::Perturbed { .. });
        let switched_off = self.switched_off;
        let (during, delay) = match (first, perturbed, self.train_end) {
            (Some(f), true, Some(end)) => (
                Some(f.after_branch < switched_off.unwrap_or(end)),
                Some(f.after_branch - switched_off.unwrap_or(end)),
            ),
            (Some(_), true, None) => (Some(true), None),
            _ => (None, None),
        };
        CopyOutcome {
            spec: self.spec,
            failure: first,
            perturbation_end: switched_off,
            during_perturbation: during,
            delay,
            next: self.failures.iter().skip(1).copied().collect(),
            next_censored: censored_next,
            ran,
        }
    }
}

/// A branch state's place in the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Branch {
    /// Cycle index (0: the cycle after the run's first failure).
    pub cycle: usize,
    /// The phase asked for.
    pub phase_target: f64,
    /// The phase of the state taken: (t − t_cycle_start) / (t_failure − t_cycle_start).
    pub phase: f64,
    /// The state's time [time].
    pub t: f64,
    /// The end of the failure before it [time].
    pub t_cycle_start: f64,
    /// The start of the run's next failure [time] (the control's, to the step).
    pub t_failure: f64,
}

impl Branch {
    /// The cycle's length from the last failure's end to the next failure's start [time].
    pub fn cycle_length(&self) -> f64 {
        self.t_failure - self.t_cycle_start
    }
    /// The control's time to failure from the branch [time].
    pub fn remaining(&self) -> f64 {
        self.t_failure - self.t
    }
}

/// A world stepped sample by sample, as every copy and the branching run step it, with its
/// slip detector: cloning one restarts the run bit for bit from that sample.
#[derive(Clone)]
struct Walker {
    w: World,
    det: SlipDetector,
    every: u64,
    /// Looked at every [`crate::measure::CANCEL_STEPS`] steps at most: once set, a sample
    /// ends in [`CANCELLED`].
    cancel: Option<Arc<AtomicBool>>,
}

impl Walker {
    fn new(start: &World) -> Self {
        let w = start.clone();
        Self {
            every: (SAMPLE_EVERY / w.dt()).round().max(1.0) as u64,
            cancel: None,
            det: SlipDetector::new(SlipThresholds::new(
                &w.config.slips,
                w.config.drive.velocity,
            )),
            w,
        }
    }

    /// Step to the next plate sample: the sample and the detector's event.
    fn sample(
        &mut self,
        stepper: &mut crate::engine::Stepper,
    ) -> Result<(PlateSample, Option<SlipEvent>)> {
        match &self.cancel {
            Some(c) => {
                if !stepper.step_n_cancellable(
                    &mut self.w,
                    self.every,
                    crate::measure::CANCEL_STEPS,
                    c,
                ) {
                    bail!("{CANCELLED}");
                }
            }
            None => stepper.step_n(&mut self.w, self.every),
        }
        let s = PlateSample::checked(&self.w)?;
        let ev = self
            .det
            .push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff);
        Ok((s, ev))
    }
}

/// Time between two snapshots of the branching run [time units]: a branch state is at most
/// this far from the snapshot it is replayed from.
pub const SNAPSHOT_EVERY: f64 = 10.0;

/// What the branching run found.
pub struct BranchRun {
    /// The run's failures, in order.
    pub failures: Vec<Slip>,
    /// The branch states with their places.
    pub branches: Vec<(Branch, World)>,
    /// (cycle, phase) asked for with no stick sample before the cycle's failure, or whose
    /// first stick sample is an earlier phase's branch state (one state is branched once).
    pub missing: Vec<(usize, f64)>,
    /// Time units run.
    pub ran: f64,
}

/// Run `start` unperturbed until `cycles` + 1 failures have ended (or `max_time` has passed)
/// and take, for each cycle (from a failure's end to the next failure's start) and each
/// phase φ, the branch state: the first plate sample at or after t_cycle_start +
/// φ (t_failure − t_cycle_start) at which no slip is open, if it comes before the cycle's
/// failure. The next failure is only known when it comes, so the run keeps a snapshot every
/// [`SNAPSHOT_EVERY`] time units since the last failure's end and replays from the one
/// before each target: a branch state is the run's own state at that sample, bit for bit.
pub fn branch_run(
    start: &World,
    cycles: usize,
    phases: &[f64],
    max_time: f64,
    cancel: &AtomicBool,
) -> Result<BranchRun> {
    let mut stepper = crate::engine::Stepper::new(1);
    let mut walker = Walker::new(start);
    let t0 = walker.w.time();
    let mut failures: Vec<Slip> = Vec::new();
    let mut snapshots: Vec<Walker> = Vec::new();
    let mut last_snapshot = f64::NEG_INFINITY;
    let mut branches = Vec::new();
    let mut missing = Vec::new();
    while failures.len() <= cycles && walker.w.time() - t0 < max_time {
        if cancel.load(Ordering::Relaxed) {
            bail!("{CANCELLED}");
        }
        let (s, ev) = walker.sample(&mut stepper)?;
        let t = s.t;
        if !failures.is_empty()
            && !walker.det.in_slip()
            && t - last_snapshot >= SNAPSHOT_EVERY - 1e-9
        {
            snapshots.push(walker.clone());
            last_snapshot = t;
        }
        let Some(SlipEvent::Ended(slip)) = ev else {
            continue;
        };
        if !slip.is_failure() {
            continue;
        }
        if let Some(prev) = failures.last() {
            let cycle = failures.len() - 1;
            let (c0, c1) = (prev.t_end, slip.t_start);
            for &phase in phases {
                let target = c0 + phase * (c1 - c0);
                match replay_to(&snapshots, target, c1, &mut stepper, cancel)? {
                    Some((t, _))
                        if branches.last().is_some_and(|(b, _): &(Branch, World)| {
                            b.cycle == cycle && b.t == t
                        }) =>
                    {
                        missing.push((cycle, phase))
                    }
                    Some((t, w)) => branches.push((
                        Branch {
                            cycle,
                            phase_target: phase,
                            phase: (t - c0) / (c1 - c0),
                            t,
                            t_cycle_start: c0,
                            t_failure: c1,
                        },
                        w,
                    )),
                    None => missing.push((cycle, phase)),
                }
            }
        }
        failures.push(slip);
        snapshots.clear();
        last_snapshot = f64::NEG_INFINITY;
    }
    Ok(BranchRun {
        failures,
        branches,
        missing,
        ran: walker.w.time() - t0,
    })
}

/// From the latest snapshot at or before `target`, the first sample at or after it with no
/// slip open and before `until`: its time and world.
fn replay_to(
    snapshots: &[Walker],
    target: f64,
    until: f64,
    stepper: &mut crate::engine::Stepper,
    cancel: &AtomicBool,
) -> Result<Option<(f64, World)>> {
    let eps = 1e-9;
    // a target before the first snapshot (a phase near 0) starts from the first one
    let before = snapshots.iter().rev().find(|s| s.w.time() <= target + eps);
    let Some(from) = before.or(snapshots.first()) else {
        return Ok(None);
    };
    let mut r = from.clone();
    loop {
        let t = r.w.time();
        if t >= until - eps {
            return Ok(None);
        }
        if t + eps >= target && !r.det.in_slip() {
            return Ok(Some((t, r.w)));
        }
        if cancel.load(Ordering::Relaxed) {
            bail!("{CANCELLED}");
        }
        r.sample(stepper)?;
    }
}

/// Mean and sample standard deviation of finite values (NaN when fewer than one/two).
pub(crate) fn mean_sd(v: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (m, f64::NAN);
    }
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt(),
    )
}

/// The chaos floor of a branch: the failure times of its unperturbed realizations (the
/// control and every null twin that failed before its cap).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NullSpread {
    /// Failure start times of the control and the null twins [time].
    pub times: Vec<f64>,
    /// Their standard deviation [time] (NaN with fewer than two).
    #[serde(with = "crate::measure::maybe_nan")]
    pub sd: f64,
    /// Null twins censored at the cap.
    pub censored: usize,
}

/// Least z = advance / null spread of an advance "beyond chance".
pub const BEYOND_NULL_Z: f64 = 2.0;

/// The criterion of an advance beyond chance, fixed before any study: the copy failed
/// earlier than every unperturbed realization of its branch (control and null twins, none
/// censored) and by at least [`BEYOND_NULL_Z`] times their spread.
pub fn beyond_null(t_copy: f64, null: &NullSpread) -> bool {
    let earliest = null.times.iter().copied().fold(f64::INFINITY, f64::min);
    null.censored == 0
        && null.times.len() >= 2
        && null.sd.is_finite()
        && t_copy < earliest
        && (null.times[0] - t_copy) >= BEYOND_NULL_Z * null.sd
}

/// The criterion's mirror, a diagnostic and not a criterion of triggering: the copy failed
/// later than every unperturbed realization of its branch (none censored) and by at least
/// [`BEYOND_NULL_Z`] times their spread after the control. A perturbation that only scrambles
/// the failure time, without bringing it forward, is as often delayed beyond chance as
/// advanced; `t_copy` of a copy censored at its cap is the cap's time (it failed later still).
pub fn delayed_beyond_null(t_copy: f64, null: &NullSpread) -> bool {
    let latest = null.times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    null.censored == 0
        && null.times.len() >= 2
        && null.sd.is_finite()
        && t_copy > latest
        && (t_copy - null.times[0]) >= BEYOND_NULL_Z * null.sd
}

/// Whether [`beyond_null`] can be met at all from a branch `remaining` time units before its
/// control's failure: its null twins none censored, at least two realizations, and the time
/// left at least [`BEYOND_NULL_Z`] spreads (no copy fails before the branch).
pub fn advance_beyond_null_possible(remaining: f64, null: &NullSpread) -> bool {
    null.censored == 0
        && null.times.len() >= 2
        && null.sd.is_finite()
        && remaining >= BEYOND_NULL_Z * null.sd
}

/// One perturbed copy against its branch's control and null twins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Advance {
    /// The copy's outcome.
    pub outcome: CopyOutcome,
    /// Clock advance t_control − t_copy [time] (a censored copy: t_control − the cap's time,
    /// a lower bound of the delay, flagged by `censored`).
    pub advance: f64,
    /// The advance as a share of the branch's cycle.
    pub advance_cycle: f64,
    /// The advance over the null spread (NaN over a spread of zero or none).
    #[serde(with = "crate::measure::maybe_nan")]
    pub z: f64,
    /// Unperturbed realizations (control, nulls) that failed earlier than the copy.
    pub rank: usize,
    /// The copy had no failure before the cap.
    pub censored: bool,
    /// [`beyond_null`].
    pub beyond_null: bool,
}

/// A branch's copies, measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BranchResult {
    /// The branch.
    pub branch: Branch,
    /// The control's outcome.
    pub control: CopyOutcome,
    /// The null twins' outcomes.
    pub nulls: Vec<CopyOutcome>,
    /// The chaos floor.
    pub null_spread: NullSpread,
    /// Every perturbed copy against the floor.
    pub perturbed: Vec<Advance>,
    /// Wall time of the branch's copies [s] (the sum over copies: core-seconds; a copy taken
    /// from another study of the same state counts with the time it took there).
    pub core_s: f64,
}

impl BranchResult {
    /// Measure a branch from its copies' outcomes (the control first, then the nulls, then
    /// the perturbed copies, in any order within each).
    pub fn of(branch: Branch, outcomes: Vec<CopyOutcome>, core_s: f64) -> Result<Self> {
        let mut control = None;
        let mut nulls = Vec::new();
        let mut perturbed = Vec::new();
        for o in outcomes {
            match o.spec.kind {
                CopyKind::Control => control = Some(o),
                CopyKind::Null { .. } => nulls.push(o),
                CopyKind::Perturbed { .. } | CopyKind::PressureStep { .. } => perturbed.push(o),
            }
        }
        let Some(control) = control else {
            bail!("branch at t = {} has no control", branch.t);
        };
        let Some(cf) = control.failure else {
            bail!(
                "the control of the branch at t = {} did not fail within its cap",
                branch.t
            );
        };
        let mut times = vec![cf.t_start];
        times.extend(nulls.iter().filter_map(|n| n.failure.map(|f| f.t_start)));
        let censored = nulls.iter().filter(|n| n.failure.is_none()).count();
        let (_, sd) = mean_sd(&times);
        let null_spread = NullSpread {
            times,
            sd,
            censored,
        };
        let perturbed = perturbed
            .into_iter()
            .map(|o| {
                let (t_copy, censored) = match o.failure {
                    Some(f) => (f.t_start, false),
                    None => (branch.t + o.ran, true),
                };
                let advance = cf.t_start - t_copy;
                Advance {
                    advance,
                    advance_cycle: advance / branch.cycle_length(),
                    z: advance / null_spread.sd,
                    rank: null_spread.times.iter().filter(|&&t| t < t_copy).count(),
                    censored,
                    beyond_null: !censored && beyond_null(t_copy, &null_spread),
                    outcome: o,
                }
            })
            .collect();
        Ok(Self {
            branch,
            control,
            nulls,
            null_spread,
            perturbed,
            core_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(kind: CopyKind, t: Option<f64>) -> CopyOutcome {
        CopyOutcome {
            spec: CopySpec { kind, follow: 0 },
            failure: t.map(|t_start| FailureSeen {
                t_start,
                after_branch: t_start - 100.0,
                mu_start: 0.37,
                dx: 5.0,
                d_mu: 0.05,
                duration: 80.0,
                micro_before: 0,
            }),
            perturbation_end: None,
            during_perturbation: None,
            delay: None,
            next: Vec::new(),
            next_censored: false,
            ran: t.map_or(300.0, |t| t - 100.0 + 80.0),
        }
    }

    /// Advances, z-scores, ranks and the criterion on hand-made outcomes: control at 200,
    /// nulls at 198, 201, 203 (sd of the four 2.08), copies at 190 (beyond: earlier than all,
    /// z = 4.8), 197 (earlier than all but z = 1.44 < 2), 205 (later) and one censored.
    #[test]
    fn a_result_with_nan_reads_back() {
        let null = NullSpread {
            times: vec![10.0],
            sd: f64::NAN,
            censored: 0,
        };
        let text = serde_json::to_string(&null).unwrap();
        assert!(text.contains("\"sd\":null"), "{text}");
        let back: NullSpread = serde_json::from_str(&text).unwrap();
        assert!(back.sd.is_nan() && back.times == null.times);
    }

    #[test]
    fn advances_are_measured_against_the_null_spread() {
        let p = |omega: f64| CopyKind::Perturbed {
            form: PerturbationForm::Compressive,
            omega,
            amplitude: 0.05,
            shape: Shape::Sustained,
        };
        let branch = Branch {
            cycle: 0,
            phase_target: 0.8,
            phase: 0.8,
            t: 100.0,
            t_cycle_start: -300.0,
            t_failure: 200.0,
        };
        let outs = vec![
            outcome(p(1.0), Some(190.0)),
            outcome(CopyKind::Control, Some(200.0)),
            outcome(CopyKind::Null { twin: 0 }, Some(198.0)),
            outcome(CopyKind::Null { twin: 1 }, Some(201.0)),
            outcome(CopyKind::Null { twin: 2 }, Some(203.0)),
            outcome(p(2.0), Some(197.0)),
            outcome(p(3.0), Some(205.0)),
            outcome(p(4.0), None),
        ];
        let r = BranchResult::of(branch, outs, 1.0).unwrap();
        // sd of 200, 198, 201, 203: mean 200.5, squares 0.25+6.25+0.25+6.25 = 13, /3
        let sd = (13.0f64 / 3.0).sqrt();
        assert!((r.null_spread.sd - sd).abs() < 1e-12);
        let a = &r.perturbed;
        assert_eq!(a[0].advance, 10.0);
        assert!((a[0].advance_cycle - 10.0 / 500.0).abs() < 1e-15);
        assert!((a[0].z - 10.0 / sd).abs() < 1e-12);
        assert_eq!((a[0].rank, a[0].beyond_null), (0, true));
        assert_eq!((a[1].rank, a[1].beyond_null), (0, false));
        assert_eq!(
            (a[2].advance, a[2].rank, a[2].beyond_null),
            (-5.0, 4, false)
        );
        // censored: ran 300 from t = 100, so it had not failed by 400: advance ≤ −200
        assert!(a[3].censored && !a[3].beyond_null);
        assert_eq!(a[3].advance, -200.0);
        // the mirror: 205 is later than every realization (203 the latest) but only 5 after
        // the control, 2.40 spreads: delayed beyond chance; 204 is 1.92 spreads after: not;
        // the censored copy (its cap at 400) is
        let ns = &r.null_spread;
        assert!(delayed_beyond_null(205.0, ns));
        assert!(!delayed_beyond_null(204.0, ns));
        assert!(delayed_beyond_null(200.0 - a[3].advance, ns));
        assert!(!delayed_beyond_null(190.0, ns));
        // 100 time units left against 2 spreads of 2.08: an advance beyond chance is possible;
        // with 4 left it is not, nor with a censored twin
        assert!(advance_beyond_null_possible(100.0, ns));
        assert!(!advance_beyond_null_possible(4.0, ns));
        let censored = NullSpread {
            censored: 1,
            ..ns.clone()
        };
        assert!(!advance_beyond_null_possible(100.0, &censored));
    }

    /// A branch whose control never failed cannot be measured; a censored null twin makes
    /// every advance of its branch not beyond chance.
    #[test]
    fn a_censored_control_or_null_is_refused_or_disqualifies() {
        let branch = Branch {
            cycle: 0,
            phase_target: 0.5,
            phase: 0.5,
            t: 100.0,
            t_cycle_start: 0.0,
            t_failure: 200.0,
        };
        assert!(BranchResult::of(branch, vec![outcome(CopyKind::Control, None)], 0.0).is_err());
        let p = CopyKind::Perturbed {
            form: PerturbationForm::Sin,
            omega: 1.0,
            amplitude: 0.1,
            shape: Shape::Transient,
        };
        let r = BranchResult::of(
            branch,
            vec![
                outcome(CopyKind::Control, Some(200.0)),
                outcome(CopyKind::Null { twin: 0 }, Some(199.0)),
                outcome(CopyKind::Null { twin: 1 }, None),
                outcome(p, Some(150.0)),
            ],
            0.0,
        )
        .unwrap();
        assert_eq!(r.null_spread.censored, 1);
        assert!(!r.perturbed[0].beyond_null);
    }

    #[test]
    fn null_twins_change_different_grains() {
        let g: Vec<usize> = (0..4).map(|k| null_grain(k, 4, 1100)).collect();
        assert_eq!(g, vec![220, 440, 660, 880]);
    }
}
