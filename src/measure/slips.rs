//! Slip detection on the top-plate velocity, with hysteresis.
//!
//! Rule (SPEC): a slip starts when the plate's x velocity exceeds `start_factor · V` and ends
//! when it falls below `end_factor · V` (defaults 2V and V). A slip that starts again within
//! `merge_gap` (default 0.5 time units) of such an end is the same slip: a dip of a sample or
//! two in the noise of a fast plate does not cut one slip in two. A slip is reported once the
//! gap has passed without a new start; its end is the sample where it fell below. Each slip
//! records its start and end time, duration, size Δx, force drop ΔF = F(start) − F(end),
//! friction drop Δμ and peak speed. The same detector serves the headless run, the analysis
//! and the lab.
//!
//! Classes: a slip is a **failure** (a macroscopic slip of the stick-slip cycle) when its
//! friction drop Δμ and its size Δx both reach the configuration's `failure_min_dmu` and
//! `failure_min_dx`; every other slip is a **micro-slip**. The thresholds sit in the gap of
//! the presets' event distributions (docs/model.md shows the histograms). While a slip is
//! open, the detector says once when its running drop and displacement pass both thresholds
//! (`SlipEvent::Failing`); its class is final at its end.

use crate::engine::state::config::SlipConfig;
use serde::{Deserialize, Serialize};

/// Velocity thresholds of the detector [d/time].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipThresholds {
    /// A slip starts above this speed.
    pub start: f64,
    /// A slip ends below this speed…
    pub end: f64,
    /// …unless it starts again within this time [time].
    pub merge_gap: f64,
    /// A failure drops μ_eff by at least this much…
    pub failure_min_dmu: f64,
    /// …and moves the plate at least this far [d].
    pub failure_min_dx: f64,
}

impl SlipThresholds {
    /// Thresholds from the configuration and the drive velocity V.
    pub fn new(cfg: &SlipConfig, drive_velocity: f64) -> Self {
        let v = drive_velocity.abs();
        Self {
            start: cfg.start_factor * v,
            end: cfg.end_factor * v,
            merge_gap: cfg.merge_gap,
            failure_min_dmu: cfg.failure_min_dmu,
            failure_min_dx: cfg.failure_min_dx,
        }
    }

    /// The class of a slip of friction drop `d_mu` and size `dx` [d].
    pub fn class(&self, d_mu: f64, dx: f64) -> SlipClass {
        if d_mu >= self.failure_min_dmu && dx >= self.failure_min_dx {
            SlipClass::Failure
        } else {
            SlipClass::Micro
        }
    }
}

/// What kind of slip a slip is (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SlipClass {
    /// A macroscopic slip: Δμ and Δx above the failure thresholds.
    Failure,
    /// Any other slip the detector finds.
    Micro,
}

impl SlipClass {
    /// Its name in tables and messages.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Failure => "failure",
            Self::Micro => "micro",
        }
    }
}

/// One completed slip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Slip {
    /// Start time [time].
    pub t_start: f64,
    /// End time [time].
    pub t_end: f64,
    /// Duration [time].
    pub duration: f64,
    /// Size: plate displacement during the slip [d].
    pub dx: f64,
    /// Spring-force drop F(start) − F(end) [k_m d].
    pub d_force: f64,
    /// Friction drop μ(start) − μ(end).
    pub d_mu: f64,
    /// μ_eff at its start: the friction it gave way at.
    pub mu_start: f64,
    /// Largest plate velocity during the slip [d/time].
    pub v_max: f64,
    /// Failure or micro-slip.
    pub class: SlipClass,
}

impl Slip {
    /// Whether it is a failure.
    pub fn is_failure(&self) -> bool {
        self.class == SlipClass::Failure
    }
}

/// What a new sample changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SlipEvent {
    /// A slip started at this time.
    Started { t: f64 },
    /// The open slip that started at `t_start` has dropped μ_eff and moved the plate past
    /// the failure thresholds, at time `t`: a failure is under way.
    Failing { t_start: f64, t: f64 },
    /// A slip ended.
    Ended(Slip),
}

#[derive(Debug, Clone, Copy)]
struct Open {
    t: f64,
    x: f64,
    force: f64,
    mu: f64,
    v_max: f64,
    /// Whether its running drop and displacement have passed the failure thresholds.
    failing: bool,
    /// Where it fell below the end speed, if it did: (t, x, force, μ); it is over once
    /// `merge_gap` passes without a new start.
    ended: Option<(f64, f64, f64, f64)>,
}

/// Whether a window of `window` time units centred on `t` overlaps one of `slips` [time].
pub(crate) fn overlaps_a_slip(t: f64, window: f64, slips: &[Slip]) -> bool {
    let (a, b) = (t - window / 2.0, t + window / 2.0);
    slips.iter().any(|s| s.t_start <= b && s.t_end >= a)
}

/// A slip from `t_start` to `t_end` with fixed small sizes, for tests of what is binned or
/// flagged by slip times.
#[cfg(test)]
pub(crate) fn slip_between(t_start: f64, t_end: f64) -> Slip {
    Slip {
        t_start,
        t_end,
        duration: t_end - t_start,
        dx: 0.1,
        d_force: 0.1,
        d_mu: 0.01,
        mu_start: 0.35,
        v_max: 0.1,
        class: SlipClass::Failure,
    }
}

/// Streaming slip detector: feed it plate samples in time order.
#[derive(Debug, Clone)]
pub struct SlipDetector {
    thresholds: SlipThresholds,
    open: Option<Open>,
    /// Completed slips, in order.
    pub slips: Vec<Slip>,
}

impl SlipDetector {
    /// A detector with the given thresholds.
    pub fn new(thresholds: SlipThresholds) -> Self {
        Self {
            thresholds,
            open: None,
            slips: Vec::new(),
        }
    }

    /// True while a slip is in progress (also within `merge_gap` after it fell below the end
    /// speed, while it may still go on).
    pub fn in_slip(&self) -> bool {
        self.open.is_some()
    }

    /// Start time of the slip in progress.
    pub(crate) fn open_since(&self) -> Option<f64> {
        self.open.map(|o| o.t)
    }

    /// Start time of the slip in progress if it has passed the failure thresholds.
    pub fn failing_since(&self) -> Option<f64> {
        self.open.filter(|o| o.failing).map(|o| o.t)
    }

    /// The thresholds.
    pub fn thresholds(&self) -> &SlipThresholds {
        &self.thresholds
    }

    /// The failures so far.
    pub fn failures(&self) -> impl Iterator<Item = &Slip> {
        self.slips.iter().filter(|s| s.is_failure())
    }

    /// Feed one sample: time, plate x, plate x velocity, spring force, μ_eff.
    pub fn push(&mut self, t: f64, x: f64, v: f64, force: f64, mu: f64) -> Option<SlipEvent> {
        match &mut self.open {
            None => {
                if v > self.thresholds.start {
                    self.open = Some(Open {
                        t,
                        x,
                        force,
                        mu,
                        v_max: v,
                        failing: false,
                        ended: None,
                    });
                    return Some(SlipEvent::Started { t });
                }
                None
            }
            Some(o) => {
                let th = self.thresholds;
                match o.ended {
                    // started again within the gap: the same slip goes on
                    Some(_) if v > th.start => o.ended = None,
                    Some(_) => {}
                    None if v < th.end => o.ended = Some((t, x, force, mu)),
                    None => {}
                }
                if o.ended.is_none() {
                    o.v_max = o.v_max.max(v);
                }
                if !o.failing && th.class(o.mu - mu, x - o.x) == SlipClass::Failure {
                    o.failing = true;
                    return Some(SlipEvent::Failing { t_start: o.t, t });
                }
                let (te, xe, fe, me) = o.ended?;
                if t - te >= th.merge_gap {
                    let (dx, d_mu) = (xe - o.x, o.mu - me);
                    let s = Slip {
                        t_start: o.t,
                        t_end: te,
                        duration: te - o.t,
                        dx,
                        d_force: o.force - fe,
                        d_mu,
                        mu_start: o.mu,
                        v_max: o.v_max,
                        class: th.class(d_mu, dx),
                    };
                    self.open = None;
                    self.slips.push(s);
                    return Some(SlipEvent::Ended(s));
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic stick-slip signal: the plate sticks, then moves with a half-sine velocity
    /// pulse of known duration and size; noise below the thresholds must not trigger.
    #[test]
    fn detects_a_synthetic_slip_with_hysteresis() {
        let vdrive = 0.01;
        let th = SlipThresholds::new(&SlipConfig::default(), vdrive);
        let mut det = SlipDetector::new(th);
        let dt = 0.01;
        let (t0, dur, vpk) = (10.0, 5.0, 1.0);
        let mut x = 0.0;
        let mut events = Vec::new();
        for k in 0..3000 {
            let t = k as f64 * dt;
            // jitter of ±1.5 V while stuck: above the end threshold, below the start one
            let mut v = 0.015 * (7.0 * t).sin();
            if t > t0 && t < t0 + dur {
                v = vpk * (std::f64::consts::PI * (t - t0) / dur).sin();
            }
            x += v * dt;
            let f = 30.0
                - if t > t0 {
                    2.0 * ((t - t0) / dur).min(1.0)
                } else {
                    0.0
                };
            if let Some(e) = det.push(t, x, v, f, f / 100.0) {
                events.push(e);
            }
        }
        assert_eq!(det.slips.len(), 1, "{events:?}");
        let s = det.slips[0];
        // start: v crosses 2V = 0.02 at asin(0.02)/π·5 ≈ 0.032 after t0 → within 2 samples
        assert!((s.t_start - t0).abs() < 0.05, "{s:?}");
        // end: v falls below V = 0.01 about 0.016 before t0 + dur
        assert!((s.t_end - (t0 + dur)).abs() < 0.05, "{s:?}");
        // size: ∫ half-sine = 2 vpk dur/π ≈ 3.183, minus the bits outside the thresholds
        assert!(
            (s.dx - 2.0 * vpk * dur / std::f64::consts::PI).abs() < 0.01,
            "{s:?}"
        );
        assert!((s.d_force - 2.0).abs() < 0.05);
        assert!((s.v_max - vpk).abs() < 1e-3);
        assert!(matches!(events[0], SlipEvent::Started { .. }));
    }

    /// Two velocity pulses: a gap shorter than `merge_gap` between them makes one slip (from
    /// the first start to the second end, its size the sum), a longer one two slips.
    #[test]
    fn a_short_gap_merges_two_pulses_into_one_slip() {
        let cfg = SlipConfig::default();
        for (gap, slips) in [(0.3, 1usize), (2.0, 2)] {
            let mut det = SlipDetector::new(SlipThresholds::new(&cfg, 0.01));
            let dt = 0.1;
            let mut x = 0.0;
            for k in 0..200 {
                let t = k as f64 * dt;
                let in_pulse = |a: f64| t >= a && t < a + 1.0;
                let v = if in_pulse(5.0) || in_pulse(6.0 + gap) {
                    0.5
                } else {
                    0.0
                };
                x += v * dt;
                det.push(t, x, v, 0.0, 0.0);
            }
            assert_eq!(det.slips.len(), slips, "gap {gap}: {:?}", det.slips);
            // each slip's size runs from its first sample (which already moved 0.5 dt) to
            // the plate's rest: together, all of the motion but one 0.05 per slip
            let total: f64 = det.slips.iter().map(|s| s.dx).sum();
            let expect = x - 0.05 * slips as f64;
            assert!(
                (total - expect).abs() < 1e-9,
                "gap {gap}: size {total} vs {expect}"
            );
            assert!((det.slips[0].t_start - 5.0).abs() < 1e-9);
            let last = det.slips.last().unwrap();
            assert!((last.t_end - (7.0 + gap)).abs() < 0.1 + 1e-9, "{last:?}");
        }
    }
}
