//! A trigger study's finished tasks, gathered: `trigger.csv` (one row per copy),
//! `trigger.json` (every branch, the aggregated points and the answers), the figures
//! (`advance_vs_omega.png`, `advance_vs_phase.png`, `threshold.png`, `weakening.png`) and
//! `trigger.md`. Every point is reported, censored and "no effect" ones included.
//!
//! The answers' criteria are fixed here, before any study ran:
//! - **advanced beyond chance**: [`crate::measure::trigger::beyond_null`] (earlier than the
//!   control and every null twin, by at least 2 null spreads);
//! - **triggered at (ω, A)**: beyond chance in at least half of the branch states of late
//!   phase (φ ≥ [`LATE_PHASE`]); the threshold A_c(ω) is the smallest such A;
//! - **selective at ω_ring** at an A: the advance at ω_ring exceeds that at ω_ring/2, 2 ω_ring
//!   and ω_AF, each by more than two standard errors of the paired difference over the late
//!   states.
//!
//! And for the sustained weakening runs (20 failures or more per point, each against the
//! unperturbed control run):
//! - **weakened at (ω, A)**: the mean friction at the failures' onsets, μ_s, lies below the
//!   control's by more than [`WEAKENED_SE`] standard errors of the difference (the two runs'
//!   standard errors over their failures, in quadrature); **failures sooner**: the mean
//!   recurrence time lies below the control's by as much;
//! - **weakening largest at ω_ring** at an A: μ_s at ω_ring lies below that at ω_ring/2,
//!   2 ω_ring and ω_AF, each by more than [`WEAKENED_SE`] standard errors of the difference
//!   (the two runs' in quadrature); not judged unless all four were run;
//! - **re-entrant** at an A: weakened at some ω ≥ 2 ω_ring while some ω between ω_ring and it
//!   (ω_AF included) is judged not weakened; a run without a standard error (fewer than two
//!   failures measured) is judged neither way;
//! - **phase-locked**: Schuster's p of the failures' onset phases below [`LOCKED_P`] (of n
//!   points, about n · [`LOCKED_P`] pass by chance).

use super::weakening::WeakeningResult;
use super::{Plan, TriggerStudy};
use crate::engine::state::config::PerturbationForm;
use crate::measure::scan::MeanSe;
use crate::measure::trigger::{
    advance_beyond_null_possible, delayed_beyond_null, BranchResult, CopyKind, Shape,
};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Branch states of at least this phase are "late in the cycle".
pub const LATE_PHASE: f64 = 0.8;
/// Share of late states beyond chance that makes (ω, A) "triggered".
pub const TRIGGERED_SHARE: f64 = 0.5;
/// Standard errors by which the advance at ω_ring must exceed the others' to be selective.
pub const SELECTIVE_SE: f64 = 2.0;
/// Standard errors by which a weakening run's μ_s (or recurrence) must lie below the
/// control's to count.
pub const WEAKENED_SE: f64 = 2.0;
/// Schuster's p below which a weakening run's failures are phase-locked.
pub const LOCKED_P: f64 = 0.05;

/// (e): one sustained weakening run against the control run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeakeningVerdict {
    pub omega: OmegaKey,
    pub omega_over_ring: f64,
    pub amplitude: f64,
    /// Mean μ_eff over the run minus the control's.
    pub d_mean_mu: f64,
    /// The run's own μ_s (mean and standard error over its failures).
    pub mu_s: MeanSe,
    /// μ_s minus the control's (standard errors in quadrature).
    pub d_mu_s: MeanSe,
    /// Δμ_s below −[`WEAKENED_SE`] standard errors (none: not judged, no standard error).
    pub weakened: Option<bool>,
    /// Mean recurrence time minus the control's [time].
    pub d_recurrence: MeanSe,
    /// Δ recurrence below −[`WEAKENED_SE`] standard errors (none: not judged).
    pub sooner: Option<bool>,
    /// Schuster's p below [`LOCKED_P`].
    pub locked: bool,
    /// The run stopped at its time cap with fewer failures than asked.
    pub short: bool,
}

/// (e): is the weakening largest at ω_ring, and does it come back at high ω, at one A?
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeakeningSelectivity {
    pub amplitude: f64,
    /// μ_s at ω minus μ_s at ω_ring, the two runs' standard errors in quadrature (positive:
    /// weaker at ω_ring), for ω_ring/2, 2 ω_ring and ω_AF (those run, with ω_ring).
    pub against: Vec<(OmegaKey, MeanSe)>,
    /// Every comparison above [`WEAKENED_SE`] standard errors (none: not judged, fewer than
    /// the three comparisons).
    pub largest_at_ring: Option<bool>,
    /// Weakened at some ω ≥ 2 ω_ring while judged not weakened at some ω between ω_ring and
    /// it.
    pub re_entrant: bool,
}

fn difference(a: &MeanSe, b: &MeanSe) -> MeanSe {
    MeanSe {
        mean: a.mean - b.mean,
        se: a.se.hypot(b.se),
    }
}

/// Whether `d` lies below zero by more than [`WEAKENED_SE`] standard errors (none without a
/// finite mean and standard error).
fn below(d: &MeanSe) -> Option<bool> {
    (d.mean.is_finite() && d.se.is_finite()).then(|| d.mean < -WEAKENED_SE * d.se)
}

/// The weakening criteria of the module doc, over the runs of a study whose grid of ω / ω_ring
/// is `ring_grid` (a run at any other ω is the one at ω_AF). Empty without a control run.
pub fn weakening_verdicts(
    ring_grid: &[f64],
    runs: &[WeakeningResult],
) -> (Vec<WeakeningVerdict>, Vec<WeakeningSelectivity>) {
    let Some(control) = runs.iter().find(|w| w.point.omega_over_ring.is_none()) else {
        return (Vec::new(), Vec::new());
    };
    let verdicts: Vec<WeakeningVerdict> = runs
        .iter()
        .filter_map(|w| {
            let m = w.point.omega_over_ring?;
            let d_mu_s = difference(&w.mu_start, &control.mu_start);
            let d_recurrence = difference(&w.recurrence, &control.recurrence);
            Some(WeakeningVerdict {
                omega: if ring_grid.contains(&m) {
                    OmegaKey::Ring(m)
                } else {
                    OmegaKey::Af
                },
                omega_over_ring: m,
                amplitude: w.point.amplitude,
                d_mean_mu: w.mean_mu - control.mean_mu,
                mu_s: w.mu_start,
                weakened: below(&d_mu_s),
                d_mu_s,
                sooner: below(&d_recurrence),
                d_recurrence,
                locked: w.schuster_p < LOCKED_P,
                short: w.short,
            })
        })
        .collect();
    let mut amplitudes: Vec<f64> = verdicts.iter().map(|v| v.amplitude).collect();
    amplitudes.sort_by(f64::total_cmp);
    amplitudes.dedup();
    let selectivity = amplitudes
        .into_iter()
        .map(|a| {
            let at_a: Vec<&WeakeningVerdict> =
                verdicts.iter().filter(|v| v.amplitude == a).collect();
            let find = |k: OmegaKey| at_a.iter().find(|v| v.omega == k).copied();
            let ring = find(OmegaKey::Ring(1.0));
            let against: Vec<(OmegaKey, MeanSe)> =
                [OmegaKey::Ring(0.5), OmegaKey::Ring(2.0), OmegaKey::Af]
                    .into_iter()
                    // the runs' own μ_s: the control cancels from the difference, its error too
                    .filter_map(|k| Some((k, difference(&find(k)?.mu_s, &ring?.mu_s))))
                    .collect();
            let largest_at_ring = (against.len() == 3
                && against
                    .iter()
                    .all(|(_, d)| d.mean.is_finite() && d.se.is_finite()))
            .then(|| against.iter().all(|(_, d)| d.mean > WEAKENED_SE * d.se));
            let re_entrant = at_a.iter().any(|hi| {
                hi.weakened == Some(true)
                    && hi.omega_over_ring >= 2.0
                    && at_a.iter().any(|mid| {
                        mid.weakened == Some(false)
                            && mid.omega_over_ring > 1.0
                            && mid.omega_over_ring < hi.omega_over_ring
                    })
            });
            WeakeningSelectivity {
                amplitude: a,
                against,
                largest_at_ring,
                re_entrant,
            }
        })
        .collect();
    (verdicts, selectivity)
}

/// Which ω a copy was at: a multiple of ω_ring, or Eq. (1)'s ω_AF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OmegaKey {
    /// ω = m ω_ring.
    Ring(f64),
    /// ω = ω_AF of the branch state.
    Af,
}

impl OmegaKey {
    fn label(&self) -> String {
        match self {
            Self::Ring(m) => format!("{m} ω_ring"),
            Self::Af => "ω_AF".into(),
        }
    }
}

/// One aggregated point: a perturbation over a group of branch states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Shape, form, ω and A.
    pub shape: Shape,
    pub form: PerturbationForm,
    pub omega: OmegaKey,
    /// Mean ω / ω_ring over the states (ω_AF varies a little with the state's L_z).
    pub omega_over_ring: f64,
    pub amplitude: f64,
    /// The states: a phase asked for, or `None` for every late one (φ ≥ [`LATE_PHASE`]).
    pub phase: Option<f64>,
    /// States.
    pub n: usize,
    /// Clock advance t_control − t_copy over the states [time] (censored copies at their
    /// cap: a lower bound of the delay).
    pub advance: MeanSe,
    /// The advance as a share of each state's cycle.
    pub advance_cycle: MeanSe,
    /// Copies censored at the cap.
    pub censored: usize,
    /// Copies advanced beyond chance.
    pub beyond: usize,
    /// Copies delayed beyond chance: the criterion's mirror ([`delayed_beyond_null`]), a
    /// diagnostic of how often the perturbation only scrambles the failure time.
    #[serde(default)]
    pub delayed: usize,
    /// The null spread of these states (mean of their standard deviations) [time].
    pub null_sd: f64,
    /// μ_s of the copy minus the control's (paired).
    pub d_mu_start: MeanSe,
    /// Copies whose failure began while the perturbation was on.
    pub during: usize,
}

/// A paired comparison over states: mean and standard error of the differences, and how
/// many of them are positive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    pub against: String,
    pub diff: MeanSe,
    pub n: usize,
    pub positive: usize,
}

/// (a): is the advance at ω_ring larger than elsewhere, at one (shape, form, A)?
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selectivity {
    pub shape: Shape,
    pub form: PerturbationForm,
    pub amplitude: f64,
    /// Against ω_ring/2, 2 ω_ring and ω_AF.
    pub against: Vec<Paired>,
    /// Every comparison's mean > [`SELECTIVE_SE`] standard errors and > 0.
    pub selective: bool,
}

/// (c): the threshold amplitude A_c(ω) of a (shape, form) (none: not triggered at any A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Threshold {
    pub shape: Shape,
    pub form: PerturbationForm,
    pub omega: OmegaKey,
    pub omega_over_ring: f64,
    pub a_c: Option<f64>,
}

/// (f): the next cycle after a followed copy's failure against the control's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    pub shape: Shape,
    pub form: PerturbationForm,
    pub omega: OmegaKey,
    pub amplitude: f64,
    /// Recurrence to the next failure, copy minus control (paired) [time].
    pub d_recurrence: MeanSe,
    /// The next failure's Δμ, copy minus control.
    pub d_next_drop: MeanSe,
    pub n: usize,
}

/// Everything gathered.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TriggerResult {
    pub name: String,
    pub omega_ring: f64,
    pub omega_ring_source: String,
    pub tasks: usize,
    pub finished_branches: usize,
    pub planned_branches: usize,
    /// The cost of every finished task: the twin copies' and the weakening runs' [core-hours]
    pub core_hours: f64,
    pub points: Vec<Point>,
    pub selectivity: Vec<Selectivity>,
    pub thresholds: Vec<Threshold>,
    /// (c): the coefficient of variation over ω of A_c, A_c·ω and A_c² (the smallest
    /// collapses the thresholds best), per (shape, form) with at least two thresholds.
    pub collapse: Vec<(Shape, PerturbationForm, f64, f64, f64)>,
    /// (d): transient copies beyond chance: how many began after the train ended, and the
    /// median delay [time].
    pub delayed: Vec<(PerturbationForm, usize, usize, f64)>,
    /// (g): failures beyond chance against their controls: Δx and Δμ, copy minus control.
    pub triggered_size: (MeanSe, MeanSe, usize),
    /// The late states in which an advance beyond chance can be seen at all
    /// ([`advance_beyond_null_possible`]), and the late states.
    #[serde(default)]
    pub advance_possible: (usize, usize),
    pub memory: Vec<Memory>,
    pub weakening: Vec<WeakeningResult>,
    /// (e) by the weakening criteria (module doc).
    pub weakening_verdicts: Vec<WeakeningVerdict>,
    pub weakening_selectivity: Vec<WeakeningSelectivity>,
    pub branches: Vec<BranchResult>,
}

fn key_of(
    kind: &CopyKind,
    omega_ring: f64,
    omega_af: f64,
) -> Option<(Shape, PerturbationForm, OmegaKey, f64)> {
    let CopyKind::Perturbed {
        form,
        omega,
        amplitude,
        shape,
    } = *kind
    else {
        return None;
    };
    let key = if (omega - omega_af).abs() <= 1e-12 * omega_af.abs() {
        OmegaKey::Af
    } else {
        // the grid's multiple, to the digits a study file gives it
        OmegaKey::Ring((omega / omega_ring * 1e9).round() / 1e9)
    };
    Some((shape, form, key, amplitude))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The aggregation behind `collect` (see the module doc for the criteria).
pub fn gather(
    study: &TriggerStudy,
    plan: &Plan,
    branches: Vec<BranchResult>,
    omega_af: &[f64],
    weakening: Vec<WeakeningResult>,
    tasks: usize,
) -> TriggerResult {
    let ring = plan.omega_ring;
    // every (key, branch index, advance row) of the perturbed copies
    struct Row {
        key: (Shape, PerturbationForm, OmegaKey, f64),
        omega_over_ring: f64,
        branch: usize,
        phase: f64,
        phase_target: f64,
        advance: f64,
        advance_cycle: f64,
        censored: bool,
        beyond: bool,
        delayed: bool,
        d_mu_start: f64,
        during: bool,
        d_dx: f64,
        d_dmu: f64,
        delay: Option<f64>,
        d_rec: Option<f64>,
        d_next_drop: Option<f64>,
    }
    let mut rows = Vec::new();
    for (b, r) in branches.iter().enumerate() {
        let cf = r.control.failure;
        let control_next = r.control.next.first().copied();
        for a in &r.perturbed {
            let Some((key, omega)) = key_of(&a.outcome.spec.kind, ring, omega_af[b]).map(|k| {
                let CopyKind::Perturbed { omega, .. } = a.outcome.spec.kind else {
                    unreachable!()
                };
                (k, omega)
            }) else {
                continue;
            };
            let f = a.outcome.failure;
            let next = a.outcome.next.first().copied();
            rows.push(Row {
                key,
                omega_over_ring: omega / ring,
                branch: b,
                phase: r.branch.phase,
                phase_target: r.branch.phase_target,
                advance: a.advance,
                advance_cycle: a.advance_cycle,
                censored: a.censored,
                beyond: a.beyond_null,
                delayed: r
                    .null_spread
                    .times
                    .first()
                    .is_some_and(|t0| delayed_beyond_null(t0 - a.advance, &r.null_spread)),
                d_mu_start: match (f, cf) {
                    (Some(f), Some(c)) => f.mu_start - c.mu_start,
                    _ => f64::NAN,
                },
                during: a.outcome.during_perturbation == Some(true),
                d_dx: match (f, cf) {
                    (Some(f), Some(c)) => f.dx - c.dx,
                    _ => f64::NAN,
                },
                d_dmu: match (f, cf) {
                    (Some(f), Some(c)) => f.d_mu - c.d_mu,
                    _ => f64::NAN,
                },
                delay: a.outcome.delay,
                d_rec: match (f, next, cf, control_next) {
                    (Some(f), Some(n), Some(c), Some(cn)) => {
                        Some((n.t_start - f.t_start) - (cn.t_start - c.t_start))
                    }
                    _ => None,
                },
                d_next_drop: match (next, control_next) {
                    (Some(n), Some(cn)) => Some(n.d_mu - cn.d_mu),
                    _ => None,
                },
            });
        }
    }
    let mut keys: Vec<(Shape, PerturbationForm, OmegaKey, f64)> = Vec::new();
    for r in &rows {
        if !keys.contains(&r.key) {
            keys.push(r.key);
        }
    }
    let null_sd_of = |b: usize| branches[b].null_spread.sd;
    let point = |key: (Shape, PerturbationForm, OmegaKey, f64), phase: Option<f64>| {
        let sel: Vec<&Row> = rows
            .iter()
            .filter(|r| {
                r.key == key
                    && match phase {
                        Some(p) => r.phase_target == p,
                        None => r.phase >= LATE_PHASE,
                    }
            })
            .collect();
        let v = |f: fn(&Row) -> f64| MeanSe::of(&sel.iter().map(|r| f(r)).collect::<Vec<_>>());
        let sds: Vec<f64> = sel
            .iter()
            .map(|r| null_sd_of(r.branch))
            .filter(|x| x.is_finite())
            .collect();
        Point {
            shape: key.0,
            form: key.1,
            omega: key.2,
            omega_over_ring: v(|r| r.omega_over_ring).mean,
            amplitude: key.3,
            phase,
            n: sel.len(),
            advance: v(|r| r.advance),
            advance_cycle: v(|r| r.advance_cycle),
            censored: sel.iter().filter(|r| r.censored).count(),
            beyond: sel.iter().filter(|r| r.beyond).count(),
            delayed: sel.iter().filter(|r| r.delayed).count(),
            null_sd: if sds.is_empty() {
                f64::NAN
            } else {
                sds.iter().sum::<f64>() / sds.len() as f64
            },
            d_mu_start: v(|r| r.d_mu_start),
            during: sel.iter().filter(|r| r.during).count(),
        }
    };
    let mut points = Vec::new();
    let phases = &study.trigger.phases;
    for &k in &keys {
        points.push(point(k, None));
        for &p in phases {
            points.push(point(k, Some(p)));
        }
    }
    // (a) selectivity, paired by branch at late phases
    let mut selectivity = Vec::new();
    let mut groups: Vec<(Shape, PerturbationForm, f64)> = Vec::new();
    for k in &keys {
        if !groups.contains(&(k.0, k.1, k.3)) {
            groups.push((k.0, k.1, k.3));
        }
    }
    let adv_at = |g: (Shape, PerturbationForm, f64), w: OmegaKey, b: usize| {
        rows.iter()
            .find(|r| r.key == (g.0, g.1, w, g.2) && r.branch == b)
            .map(|r| r.advance)
    };
    let late: Vec<usize> = (0..branches.len())
        .filter(|&b| branches[b].branch.phase >= LATE_PHASE)
        .collect();
    for &g in &groups {
        if !keys.contains(&(g.0, g.1, OmegaKey::Ring(1.0), g.2)) {
            continue;
        }
        let mut against = Vec::new();
        for other in [OmegaKey::Ring(0.5), OmegaKey::Ring(2.0), OmegaKey::Af] {
            let d: Vec<f64> = late
                .iter()
                .filter_map(|&b| Some(adv_at(g, OmegaKey::Ring(1.0), b)? - adv_at(g, other, b)?))
                .collect();
            if d.is_empty() {
                continue;
            }
            against.push(Paired {
                against: other.label(),
                diff: MeanSe::of(&d),
                n: d.len(),
                positive: d.iter().filter(|x| **x > 0.0).count(),
            });
        }
        let selective = against.len() == 3
            && against
                .iter()
                .all(|p| p.diff.mean > 0.0 && p.diff.mean > SELECTIVE_SE * p.diff.se);
        selectivity.push(Selectivity {
            shape: g.0,
            form: g.1,
            amplitude: g.2,
            against,
            selective,
        });
    }
    // (c) thresholds at late phases
    let mut thresholds = Vec::new();
    let mut sfw: Vec<(Shape, PerturbationForm, OmegaKey)> = Vec::new();
    for k in &keys {
        if !sfw.contains(&(k.0, k.1, k.2)) {
            sfw.push((k.0, k.1, k.2));
        }
    }
    let mut amps: Vec<f64> = keys.iter().map(|k| k.3).collect();
    amps.sort_by(f64::total_cmp);
    amps.dedup();
    for &(shape, form, w) in &sfw {
        let mut a_c = None;
        let mut wr = f64::NAN;
        for &a in &amps {
            let p = points.iter().find(|p| {
                p.phase.is_none() && (p.shape, p.form, p.omega, p.amplitude) == (shape, form, w, a)
            });
            if let Some(p) = p {
                wr = p.omega_over_ring;
                if p.n > 0 && p.beyond as f64 >= TRIGGERED_SHARE * p.n as f64 {
                    a_c = Some(a);
                    break;
                }
            }
        }
        thresholds.push(Threshold {
            shape,
            form,
            omega: w,
            omega_over_ring: wr,
            a_c,
        });
    }
    let cv = |v: &[f64]| {
        let m = MeanSe::of(v);
        m.se * (v.len() as f64).sqrt() / m.mean
    };
    let mut collapse = Vec::new();
    let mut sf: Vec<(Shape, PerturbationForm)> = Vec::new();
    for t in &thresholds {
        if !sf.contains(&(t.shape, t.form)) {
            sf.push((t.shape, t.form));
        }
    }
    for &(shape, form) in &sf {
        let th: Vec<(f64, f64)> = thresholds
            .iter()
            .filter(|t| (t.shape, t.form) == (shape, form))
            .filter_map(|t| Some((t.a_c?, t.omega_over_ring * ring)))
            .collect();
        if th.len() >= 2 {
            let a: Vec<f64> = th.iter().map(|x| x.0).collect();
            let aw: Vec<f64> = th.iter().map(|x| x.0 * x.1).collect();
            let a2: Vec<f64> = th.iter().map(|x| x.0 * x.0).collect();
            collapse.push((shape, form, cv(&a), cv(&aw), cv(&a2)));
        }
    }
    // (d) delayed triggering of transient trains
    let mut delayed = Vec::new();
    for &form in &study.trigger.forms {
        let b: Vec<&Row> = rows
            .iter()
            .filter(|r| r.key.0 == Shape::Transient && r.key.1 == form && r.beyond)
            .collect();
        let after = b.iter().filter(|r| !r.during).count();
        delayed.push((
            form,
            b.len(),
            after,
            // the delay of those that began after the train ended (a failure during it has
            // none: its "delay" would be negative)
            median(
                b.iter()
                    .filter(|r| !r.during)
                    .filter_map(|r| r.delay)
                    .collect(),
            ),
        ));
    }
    // (g) sizes of failures beyond chance against their controls
    let big: Vec<&Row> = rows.iter().filter(|r| r.beyond).collect();
    let triggered_size = (
        MeanSe::of(&big.iter().map(|r| r.d_dx).collect::<Vec<_>>()),
        MeanSe::of(&big.iter().map(|r| r.d_dmu).collect::<Vec<_>>()),
        big.len(),
    );
    // (f) memory of the followed copies
    let mut memory = Vec::new();
    for &k in &keys {
        let f: Vec<&Row> = rows
            .iter()
            .filter(|r| r.key == k && r.d_rec.is_some())
            .collect();
        if f.is_empty() {
            continue;
        }
        memory.push(Memory {
            shape: k.0,
            form: k.1,
            omega: k.2,
            amplitude: k.3,
            d_recurrence: MeanSe::of(&f.iter().filter_map(|r| r.d_rec).collect::<Vec<_>>()),
            d_next_drop: MeanSe::of(&f.iter().filter_map(|r| r.d_next_drop).collect::<Vec<_>>()),
            n: f.len(),
        });
    }
    let core_hours = copies_core_hours(&branches) + weakening_core_hours(&weakening);
    let ring_grid = study
        .weakening
        .as_ref()
        .map_or(&[][..], |wk| &wk.omega_over_ring[..]);
    let (weakening_verdicts, weakening_selectivity) = weakening_verdicts(ring_grid, &weakening);
    TriggerResult {
        name: study.name.clone(),
        omega_ring: ring,
        omega_ring_source: plan.omega_ring_source.clone(),
        tasks,
        finished_branches: branches.len(),
        planned_branches: plan.branches.len(),
        core_hours,
        points,
        selectivity,
        thresholds,
        collapse,
        delayed,
        triggered_size,
        advance_possible: {
            let late: Vec<&BranchResult> = branches
                .iter()
                .filter(|b| b.branch.phase >= LATE_PHASE)
                .collect();
            let possible = late
                .iter()
                .filter(|b| advance_beyond_null_possible(b.branch.remaining(), &b.null_spread))
                .count();
            (possible, late.len())
        },
        memory,
        weakening,
        weakening_verdicts,
        weakening_selectivity,
        branches,
    }
}

fn f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6e}")
    } else {
        String::new()
    }
}

/// `trigger.csv`: one row per copy of every finished branch.
pub(crate) fn rows_csv(r: &TriggerResult, plan: &Plan) -> String {
    let mut out = String::from(
        "cycle,phase_target,phase,t_branch,remaining,cycle_length,null_sd,kind,twin,form,shape,omega,omega_over_ring,amplitude,failed,t_failure,advance,advance_cycle,z,rank,beyond_null,mu_start,dx,d_mu,duration,micro_before,during_perturbation,delay,next_recurrence,next_d_mu,ran\n",
    );
    for b in &r.branches {
        let br = &b.branch;
        let control_t = b.control.failure.map(|f| f.t_start);
        let mut line = |o: &crate::measure::trigger::CopyOutcome,
                        adv: Option<&crate::measure::trigger::Advance>| {
            let (kind, twin, form, shape, omega, amp) = match o.spec.kind {
                CopyKind::Control => (
                    "control",
                    String::new(),
                    String::new(),
                    String::new(),
                    f64::NAN,
                    f64::NAN,
                ),
                CopyKind::Null { twin } => (
                    "null",
                    twin.to_string(),
                    String::new(),
                    String::new(),
                    f64::NAN,
                    f64::NAN,
                ),
                CopyKind::Perturbed {
                    form,
                    omega,
                    amplitude,
                    shape,
                } => (
                    "perturbed",
                    String::new(),
                    form.to_string(),
                    shape.name().to_string(),
                    omega,
                    amplitude,
                ),
                CopyKind::PressureStep { delta, .. } => (
                    "pressure_step",
                    String::new(),
                    String::new(),
                    String::new(),
                    f64::NAN,
                    delta,
                ),
            };
            let fl = o.failure;
            let advance = adv.map_or_else(
                || match (control_t, fl) {
                    (Some(c), Some(x)) => c - x.t_start,
                    _ => f64::NAN,
                },
                |a| a.advance,
            );
            let next = o
                .next
                .first()
                .zip(fl)
                .map(|(n, x)| (n.t_start - x.t_start, n.d_mu));
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{kind},{twin},{form},{shape},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                br.cycle,
                br.phase_target,
                f(br.phase),
                f(br.t),
                f(br.remaining()),
                f(br.cycle_length()),
                f(b.null_spread.sd),
                f(omega),
                f(omega / plan.omega_ring),
                f(amp),
                fl.is_some(),
                f(fl.map_or(f64::NAN, |x| x.t_start)),
                f(advance),
                f(advance / br.cycle_length()),
                adv.map_or(String::new(), |a| f(a.z)),
                adv.map_or(String::new(), |a| a.rank.to_string()),
                adv.is_some_and(|a| a.beyond_null),
                f(fl.map_or(f64::NAN, |x| x.mu_start)),
                f(fl.map_or(f64::NAN, |x| x.dx)),
                f(fl.map_or(f64::NAN, |x| x.d_mu)),
                f(fl.map_or(f64::NAN, |x| x.duration)),
                fl.map_or(String::new(), |x| x.micro_before.to_string()),
                o.during_perturbation.map_or(String::new(), |d| d.to_string()),
                f(o.delay.unwrap_or(f64::NAN)),
                f(next.map_or(f64::NAN, |n| n.0)),
                f(next.map_or(f64::NAN, |n| n.1)),
                f(o.ran),
            );
        };
        line(&b.control, None);
        for n in &b.nulls {
            line(n, None);
        }
        for a in &b.perturbed {
            line(&a.outcome, Some(a));
        }
    }
    out
}

/// What the twin copies of the finished branch states cost [core-hours].
fn copies_core_hours(branches: &[BranchResult]) -> f64 {
    branches.iter().fold(0.0, |h, b| h + b.core_s) / 3600.0
}

/// What the finished weakening runs cost (their wall time on one core each) [core-hours].
fn weakening_core_hours(runs: &[WeakeningResult]) -> f64 {
    runs.iter().fold(0.0, |h, w| h + w.wall_s) / 3600.0
}

/// [`ms`] with the mean's sign written also when positive (a difference).
fn signed_ms(m: &MeanSe, digits: usize) -> String {
    if m.mean.is_finite() && m.mean >= 0.0 {
        format!("+{}", ms(m, digits))
    } else {
        ms(m, digits)
    }
}

fn ms(m: &MeanSe, digits: usize) -> String {
    if !m.mean.is_finite() {
        return "—".into();
    }
    if m.se.is_finite() {
        format!("{:.*} ± {:.*}", digits, m.mean, digits, m.se)
    } else {
        format!("{:.*}", digits, m.mean)
    }
}

/// `trigger.md`: what the study measured, every late point, and the answers.
pub(crate) fn report(r: &TriggerResult, plan: &Plan) -> String {
    let pi = std::f64::consts::PI;
    let mut s = String::new();
    let _ = writeln!(s, "# Trigger study `{}`\n", r.name);
    let _ = writeln!(
        s,
        "ω_ring = {:.4}π ({}). {} distinct branch states finished of {} planned entries ({} tasks in all); {:.2} core-hours in all, {:.2} of twin copies and {:.2} of sustained weakening runs. The branching run: {} failures in {:.0} time units; {} (cycle, phase) asked for had no stick state of their own before the cycle's failure (none, or the previous phase's).\n",
        r.omega_ring / pi,
        r.omega_ring_source,
        r.finished_branches,
        r.planned_branches,
        r.tasks,
        r.core_hours,
        copies_core_hours(&r.branches),
        weakening_core_hours(&r.weakening),
        plan.failures.len(),
        plan.run_time,
        plan.missing.len()
    );
    let repeated = plan
        .branches
        .iter()
        .enumerate()
        .filter(|(k, b)| {
            plan.branches[..*k]
                .iter()
                .any(|e| e.branch.cycle == b.branch.cycle && (e.branch.t - b.branch.t).abs() < 1e-9)
        })
        .count();
    if repeated > 0 {
        let _ = writeln!(
            s,
            "{repeated} planned branch state(s) repeat an earlier phase's state of the same cycle (its first stick sample came after both phases): each state is counted once.\n"
        );
    }
    let _ = writeln!(
        s,
        "Criteria (fixed in `src/studies/trigger/collect.rs` and `src/measure/trigger.rs` before the runs): advanced beyond chance = earlier than the control and every null twin by at least 2 null spreads; triggered at (ω, A) = beyond chance in at least half of the late states (φ ≥ {LATE_PHASE}); selective at ω_ring = the advance at ω_ring exceeds those at ω_ring/2, 2 ω_ring and ω_AF by more than {SELECTIVE_SE} standard errors of the paired difference.\n"
    );
    let null: Vec<f64> = r.branches.iter().map(|b| b.null_spread.sd).collect();
    let _ = writeln!(
        s,
        "Null spread (standard deviation of the control's and null twins' failure times) per branch: median {:.2} time units, range {:.2} … {:.2}.\n",
        median(null.clone()),
        null.iter().copied().filter(|x| x.is_finite()).fold(f64::INFINITY, f64::min),
        null.iter().copied().filter(|x| x.is_finite()).fold(f64::NEG_INFINITY, f64::max)
    );
    let _ = writeln!(
        s,
        "An advance beyond chance can be seen at all in {} of the {} late states (its null twins none censored and at least 2 null spreads of time left before the control's failure: no copy fails before its branch). The column \"delayed beyond chance\" is the criterion's mirror (later than every unperturbed realization, by 2 null spreads after the control): a perturbation that only scrambles the failure time is delayed beyond chance as often as it is advanced.\n",
        r.advance_possible.0, r.advance_possible.1
    );
    let _ = writeln!(s, "## Every point at late phases (φ ≥ {LATE_PHASE})\n");
    let _ = writeln!(
        s,
        "| shape | form | ω | A | states | advance [t] | advance/cycle | censored | beyond chance | delayed beyond chance | null sd | Δμ_s | began during |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for p in r.points.iter().filter(|p| p.phase.is_none()) {
        let _ = writeln!(
            s,
            "| {} | {} | {} ({:.3}) | {} | {} | {} | {} | {} | {} | {} | {:.2} | {} | {} |",
            p.shape.name(),
            p.form,
            p.omega.label(),
            p.omega_over_ring,
            p.amplitude,
            p.n,
            ms(&p.advance, 1),
            ms(&p.advance_cycle, 3),
            p.censored,
            p.beyond,
            p.delayed,
            p.null_sd,
            ms(&p.d_mu_start, 4),
            p.during
        );
    }
    let _ = writeln!(s, "\n## (a) Selective at ω_ring?\n");
    for x in &r.selectivity {
        let parts: Vec<String> = x
            .against
            .iter()
            .map(|p| {
                format!(
                    "vs {}: {} ({} of {} positive)",
                    p.against,
                    ms(&p.diff, 1),
                    p.positive,
                    p.n
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "- {} {} A = {}: {} → {}",
            x.shape.name(),
            x.form,
            x.amplitude,
            parts.join("; "),
            if x.selective {
                "selective"
            } else {
                "not selective"
            }
        );
    }
    let _ = writeln!(s, "\n## (b) Advance against the phase of the cycle\n");
    let _ = writeln!(s, "| shape | form | ω | A | φ | states | advance [t] | beyond chance | null sd |\n|---|---|---|---|---|---|---|---|---|");
    for p in r.points.iter().filter(|p| {
        p.phase.is_some()
            && matches!(p.omega, OmegaKey::Ring(m) if m == 1.0 || m == 2.0 || m == 0.5)
    }) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.2} |",
            p.shape.name(),
            p.form,
            p.omega.label(),
            p.amplitude,
            p.phase.unwrap_or(f64::NAN),
            p.n,
            ms(&p.advance, 1),
            p.beyond,
            p.null_sd
        );
    }
    let _ = writeln!(s, "\n## (c) Threshold amplitudes A_c(ω) at late phases\n");
    // every late copy of a form and amplitude, over ω and shape: advanced against delayed
    let mut tally: Vec<(PerturbationForm, f64, usize, usize, usize)> = Vec::new();
    for p in r.points.iter().filter(|p| p.phase.is_none()) {
        match tally
            .iter_mut()
            .find(|t| t.0 == p.form && t.1 == p.amplitude)
        {
            Some(t) => {
                t.2 += p.n;
                t.3 += p.beyond;
                t.4 += p.delayed;
            }
            None => tally.push((p.form, p.amplitude, p.n, p.beyond, p.delayed)),
        }
    }
    tally.sort_by(|a, b| {
        (a.0.to_string(), a.1)
            .partial_cmp(&(b.0.to_string(), b.1))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    for (form, a, n, beyond, delayed) in &tally {
        let _ = writeln!(
            s,
            "- {form} A = {a}: of {n} late copies, {beyond} advanced and {delayed} delayed beyond chance"
        );
    }
    let _ = writeln!(s);
    for t in &r.thresholds {
        let _ = writeln!(
            s,
            "- {} {} {} ({:.3} ω_ring): {}",
            t.shape.name(),
            t.form,
            t.omega.label(),
            t.omega_over_ring,
            t.a_c
                .map_or("not triggered at any amplitude".into(), |a| format!(
                    "A_c = {a}"
                ))
        );
    }
    for (shape, form, a, aw, a2) in &r.collapse {
        let _ = writeln!(
            s,
            "- collapse over ω ({} {}): coefficient of variation of A_c {a:.2}, of A_c·ω {aw:.2}, of A_c² {a2:.2}",
            shape.name(),
            form
        );
    }
    let _ = writeln!(s, "\n## (d) Immediate or delayed?\n");
    for (form, n, after, delay) in &r.delayed {
        let _ = writeln!(
            s,
            "- transient {form}: {n} copies beyond chance, {after} of them began after the train ended (median delay {delay:.1} time units)"
        );
    }
    let (dx, dmu, n) = &r.triggered_size;
    let _ = writeln!(s, "\n## (g) Sizes of the failures beyond chance\n");
    let _ = writeln!(
        s,
        "{n} failures beyond chance; against their controls Δx {} d, Δμ {}.",
        ms(dx, 2),
        ms(dmu, 4)
    );
    let _ = writeln!(s, "\n## (f) Memory: the next cycle\n");
    for m in &r.memory {
        let _ = writeln!(
            s,
            "- {} {} {} A = {}: recurrence to the next failure {} time units against the control's, its Δμ {} ({} states)",
            m.shape.name(),
            m.form,
            m.omega.label(),
            m.amplitude,
            ms(&m.d_recurrence, 1),
            ms(&m.d_next_drop, 4),
            m.n
        );
    }
    if !r.weakening.is_empty() {
        let _ = writeln!(s, "\n## (e) Sustained weakening over many cycles\n");
        let _ = writeln!(s, "| ω / ω_ring | A | failures | mean μ_eff | recurrence [t] | μ_s | Δx [d] | Δμ | micro-slips / 1000 | Schuster p |\n|---|---|---|---|---|---|---|---|---|---|");
        for w in &r.weakening {
            let _ = writeln!(
                s,
                "| {} | {} | {}{} | {:.4} | {} | {} | {} | {} | {:.1} | {} |",
                w.point
                    .omega_over_ring
                    .map_or("control".into(), |m| format!("{m:.3}")),
                w.point.amplitude,
                w.measured_failures,
                if w.short { " (short)" } else { "" },
                w.mean_mu,
                ms(&w.recurrence, 1),
                ms(&w.mu_start, 4),
                ms(&w.dx, 2),
                ms(&w.d_mu, 4),
                w.micro_per_1000,
                if w.schuster_p.is_finite() {
                    format!("{:.3}", w.schuster_p)
                } else {
                    "—".into()
                }
            );
        }
    }
    if !r.weakening_verdicts.is_empty() {
        let tested = r
            .weakening
            .iter()
            .filter(|w| w.schuster_p.is_finite())
            .count();
        let _ = writeln!(
            s,
            "\nAgainst the control run, by the fixed criteria (weakened: Δμ_s below −{WEAKENED_SE} standard errors of the difference; sooner: the recurrence likewise; —: not judged; locked: Schuster p < {LOCKED_P}, which about {:.1} of the {tested} points with a p pass by chance):\n",
            LOCKED_P * tested as f64,
        );
        let _ = writeln!(s, "| ω | A | Δ mean μ_eff | Δμ_s | weakened | Δ recurrence [t] | sooner | phase-locked |\n|---|---|---|---|---|---|---|---|");
        let yes = |b: bool| if b { "yes" } else { "no" };
        let judged = |b: Option<bool>| b.map_or("—", yes);
        for v in &r.weakening_verdicts {
            let _ = writeln!(
                s,
                "| {}{} | {} | {} | {} | {} | {} | {} | {} |",
                match v.omega {
                    OmegaKey::Ring(_) => v.omega.label(),
                    OmegaKey::Af => format!("ω_AF ({:.3} ω_ring)", v.omega_over_ring),
                },
                if v.short { " (short run)" } else { "" },
                v.amplitude,
                if v.d_mean_mu.is_finite() {
                    format!("{:+.4}", v.d_mean_mu)
                } else {
                    "—".into()
                },
                signed_ms(&v.d_mu_s, 4),
                judged(v.weakened),
                signed_ms(&v.d_recurrence, 1),
                judged(v.sooner),
                yes(v.locked)
            );
        }
        let _ = writeln!(s);
        for x in &r.weakening_selectivity {
            let against: Vec<String> = x
                .against
                .iter()
                .map(|(k, d)| format!("{}: {}", k.label(), signed_ms(d, 4)))
                .collect();
            let _ = writeln!(
                s,
                "- A = {}: μ_s elsewhere minus at ω_ring {} → weakening largest at ω_ring: **{}**; re-entrant at high ω: **{}**",
                x.amplitude,
                if against.is_empty() {
                    "(not run)".into()
                } else {
                    against.join(", ")
                },
                x.largest_at_ring.map_or_else(
                    || format!("not judged ({} of 3 comparisons run)", x.against.len()),
                    |b| yes(b).to_string()
                ),
                yes(x.re_entrant)
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::studies::trigger::weakening::WeakeningPoint;

    /// A run whose failures' μ_s and recurrence have the given means and standard errors.
    fn run(m: Option<f64>, a: f64, mu_s: (f64, f64), rec: (f64, f64), p: f64) -> WeakeningResult {
        WeakeningResult {
            point: WeakeningPoint {
                omega: m,
                omega_over_ring: m,
                amplitude: a,
            },
            failures: vec![],
            onset_phases: vec![],
            measured_time: 1.0,
            measured_failures: 20,
            short: false,
            mean_mu: mu_s.0 - 0.02,
            recurrence: MeanSe {
                mean: rec.0,
                se: rec.1,
            },
            mu_start: MeanSe {
                mean: mu_s.0,
                se: mu_s.1,
            },
            dx: MeanSe { mean: 1.0, se: 0.1 },
            d_mu: MeanSe {
                mean: 0.05,
                se: 0.01,
            },
            micro_per_1000: 0.5,
            schuster_p: p,
            wall_s: 1.0,
        }
    }

    /// Known answers: the control at μ_s = 0.390 ± 0.003. With standard errors 0.003 and 0.004
    /// the difference's is 0.005, so −0.011 is weakened (−2.2 SE) and −0.009 is not
    /// (−1.8 SE); the comparison with ω_ring uses the two runs' errors alone (0.004 each:
    /// 0.00566, not 0.0071 with the control's counted twice), so ω_ring/2 at −0.009 is 0.002
    /// above ω_ring (−0.011) — not beyond chance — and the weakening is not "largest at
    /// ω_ring" at that amplitude; at A = 0.1 every other ω lies above ω_ring by ≥ 0.025
    /// (> 4 SE): largest there; at A = 0.2 the three lie 0.013 above (2.3 SE of the runs'
    /// difference, 1.8 of one that counted the control twice): largest, which only the right
    /// error gives. 1.5 ω_ring not weakened and 3 ω_ring weakened make A = 0.05 re-entrant;
    /// a run of one failure (no standard error) is judged neither way and makes nothing
    /// re-entrant.
    #[test]
    fn weakening_criteria_give_their_known_answers() {
        let grid = [0.5, 1.0, 1.5, 2.0, 3.0];
        let af = 1.0 / 0.6;
        let runs = vec![
            run(None, 0.0, (0.390, 0.003), (600.0, 20.0), f64::NAN),
            run(Some(0.5), 0.05, (0.381, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.0), 0.05, (0.379, 0.004), (540.0, 20.0), 0.01),
            run(Some(1.5), 0.05, (0.389, 0.004), (600.0, 20.0), 0.5),
            run(Some(2.0), 0.05, (0.389, 0.004), (600.0, 20.0), 0.5),
            run(Some(3.0), 0.05, (0.370, 0.004), (600.0, 20.0), 0.5),
            run(Some(af), 0.05, (0.389, 0.004), (600.0, 20.0), 0.5),
            run(Some(0.5), 0.1, (0.390, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.0), 0.1, (0.360, 0.004), (600.0, 20.0), 0.5),
            run(Some(2.0), 0.1, (0.385, 0.004), (600.0, 20.0), 0.5),
            run(Some(af), 0.1, (0.390, 0.004), (600.0, 20.0), 0.5),
            run(Some(0.5), 0.2, (0.390, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.0), 0.2, (0.377, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.5), 0.2, (0.380, f64::NAN), (600.0, f64::NAN), 0.5),
            run(Some(2.0), 0.2, (0.390, 0.004), (600.0, 20.0), 0.5),
            run(Some(3.0), 0.2, (0.370, 0.004), (600.0, 20.0), 0.5),
            run(Some(af), 0.2, (0.390, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.0), 0.3, (0.370, 0.004), (600.0, 20.0), 0.5),
            run(Some(1.5), 0.3, (0.380, f64::NAN), (600.0, f64::NAN), 0.5),
            run(Some(2.0), 0.3, (0.370, 0.004), (600.0, 20.0), 0.5),
        ];
        let (v, sel) = weakening_verdicts(&grid, &runs);
        assert_eq!(v.len(), 19, "every run but the control");
        let at = |m: f64, a: f64| {
            v.iter()
                .find(|x| x.omega_over_ring == m && x.amplitude == a)
                .expect("a verdict per run")
        };
        assert_eq!(at(1.0, 0.05).weakened, Some(true));
        assert_eq!(at(0.5, 0.05).weakened, Some(false));
        assert_eq!(at(1.5, 0.2).weakened, None, "no standard error: not judged");
        assert!((at(0.5, 0.05).d_mu_s.se - 0.005).abs() < 1e-12);
        // 540 against 600 ± 28.3: −2.1 SE
        assert_eq!(at(1.0, 0.05).sooner, Some(true));
        assert_eq!(at(0.5, 0.05).sooner, Some(false));
        assert!(at(1.0, 0.05).locked && !at(0.5, 0.05).locked);
        assert_eq!(at(af, 0.05).omega, OmegaKey::Af);
        assert_eq!(at(2.0, 0.05).omega, OmegaKey::Ring(2.0));
        assert!((at(1.0, 0.05).d_mean_mu - (-0.011)).abs() < 1e-12);
        let s05 = sel.iter().find(|x| x.amplitude == 0.05).expect("A = 0.05");
        let s10 = sel.iter().find(|x| x.amplitude == 0.1).expect("A = 0.1");
        let s20 = sel.iter().find(|x| x.amplitude == 0.2).expect("A = 0.2");
        assert_eq!(s05.against.len(), 3);
        for (_, d) in &s05.against {
            assert!(
                (d.se - 0.004 * 2f64.sqrt()).abs() < 1e-12,
                "the runs' errors alone"
            );
        }
        assert_eq!(s05.largest_at_ring, Some(false));
        assert_eq!(s10.largest_at_ring, Some(true));
        assert_eq!(s20.largest_at_ring, Some(true));
        assert!(s05.re_entrant && !s10.re_entrant);
        // at A = 0.2 the only ω between ω_ring and 3 ω_ring judged is 2 ω_ring (weakened? no:
        // 0.390) and ω_AF (no): re-entrant through them, not through the unjudged 1.5
        assert!(s20.re_entrant);
        // at A = 0.3 the only ω between ω_ring and 2 ω_ring is unjudged: not re-entrant
        let s30 = sel.iter().find(|x| x.amplitude == 0.3).expect("A = 0.3");
        assert!(!s30.re_entrant);
        assert_eq!(s30.largest_at_ring, None, "one comparison of three");
        // ω_ring missing: nothing to compare with
        let without_ring: Vec<WeakeningResult> = runs
            .iter()
            .filter(|w| w.point.omega_over_ring != Some(1.0))
            .cloned()
            .collect();
        let (_, sel) = weakening_verdicts(&grid, &without_ring);
        assert!(sel.iter().all(|x| x.largest_at_ring.is_none()));
        // without a control run there is nothing to judge against
        let (v, sel) = weakening_verdicts(&grid, &runs[1..]);
        assert!(v.is_empty() && sel.is_empty());
    }
}
