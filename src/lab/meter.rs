//! The lab's response meter: the bottom plate's normal-stress response at the current
//! perturbation's ω, measured live on the running fault as the scan's `normal_gain` (1 = the
//! load carried quasi-statically; `measure::response`), over the last [`METER_PERIODS`]
//! whole periods, with its standard error and the floor: the same lock-in at the same ω over
//! the last [`FLOOR_SPAN`] time units the fault ran unperturbed. Samples count only once the
//! perturbation has settled: its amplitude at its target and [`SETTLE_PERIODS`] periods
//! after any change of form, ω or A (the fault's ring-down takes a few time units). Every
//! frame carries the reading.

use crate::engine::state::config::PerturbationForm;
use crate::engine::World;
use crate::measure::response::lock_in_periods;
use crate::measure::scan::oscillating_force;
use serde::Serialize;
use std::collections::VecDeque;

/// Periods of the meter's lock-in.
pub const METER_PERIODS: usize = 10;
/// Periods after a change before samples count.
pub const SETTLE_PERIODS: f64 = 2.0;
/// How much unperturbed seismogram the floor is taken from [time units].
pub const FLOOR_SPAN: f64 = 60.0;

/// The meter's reading, in every frame while the perturbation is on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ResponseReading {
    /// The perturbation's ω [rad/time], form and amplitude A.
    pub omega: f64,
    pub form: PerturbationForm,
    pub amplitude: f64,
    /// Whole periods in the lock-in so far, of [`METER_PERIODS`].
    pub periods: usize,
    /// See `periods`.
    pub periods_wanted: usize,
    /// The normal-stress gain at ω (null until a whole period has settled).
    #[schema(required = true)]
    pub gain: Option<f64>,
    /// Its standard error over the periods (null with fewer than two).
    #[schema(required = true)]
    pub gain_se: Option<f64>,
    /// The floor: the same lock-in on the unperturbed stretch, over the same force (null
    /// until the fault has run a period unperturbed).
    #[schema(required = true)]
    pub floor: Option<f64>,
    /// Periods of the floor's lock-in.
    pub floor_periods: usize,
    /// The perturbation is ramping or settling: no sample counts yet.
    pub settling: bool,
}

type Key = (PerturbationForm, u64, u64);

/// The samples the meter keeps.
pub(crate) struct Meter {
    dt: f64,
    driven: VecDeque<(f64, f64)>,
    quiet: VecDeque<(f64, f64)>,
    key: Option<Key>,
    /// When the current key's perturbation was last seen ramping (or first seen).
    unsettled_at: f64,
}

impl Meter {
    /// A meter of samples every `dt` [time units].
    pub(crate) fn new(dt: f64) -> Self {
        Self {
            dt,
            driven: VecDeque::new(),
            quiet: VecDeque::new(),
            key: None,
            unsettled_at: f64::NEG_INFINITY,
        }
    }

    /// Forget every sample (a new run).
    pub(crate) fn clear(&mut self) {
        self.driven.clear();
        self.quiet.clear();
        self.key = None;
    }

    /// A seismogram sample (t, the bottom plate's normal force) of `w`.
    pub(crate) fn push(&mut self, w: &World, t: f64, force: f64) {
        let p = &w.perturbation;
        let Some((form, amplitude)) = p.target() else {
            self.key = None;
            self.driven.clear();
            if !p.is_active() {
                self.quiet.push_back((t, force));
                let keep = (FLOOR_SPAN / self.dt).round() as usize;
                while self.quiet.len() > keep {
                    self.quiet.pop_front();
                }
            }
            return;
        };
        let key = (form, p.omega.to_bits(), amplitude.to_bits());
        let ramping = p.amp_sin != p.target_sin || p.amp_comp != p.target_comp;
        if self.key != Some(key) || ramping {
            self.key = Some(key);
            self.driven.clear();
            self.unsettled_at = t;
            return;
        }
        let period = std::f64::consts::TAU / p.omega;
        if t - self.unsettled_at < SETTLE_PERIODS * period {
            return;
        }
        self.driven.push_back((t, force));
        let keep = ((METER_PERIODS as f64 + 1.0) * period / self.dt).ceil() as usize;
        while self.driven.len() > keep {
            self.driven.pop_front();
        }
    }

    /// The reading for `w` (none while the perturbation is off).
    pub(crate) fn reading(&self, w: &World) -> Option<ResponseReading> {
        let p = &w.perturbation;
        let (form, amplitude) = p.target()?;
        let force = oscillating_force(form, amplitude, w.pressure(), w.bx.lx * w.bx.ly);
        let samples = |q: &VecDeque<(f64, f64)>| q.iter().copied().collect::<Vec<_>>();
        let driven = lock_in_periods(&samples(&self.driven), p.omega, METER_PERIODS);
        let floor = lock_in_periods(&samples(&self.quiet), p.omega, METER_PERIODS);
        let finite = |v: f64| v.is_finite().then_some(v);
        Some(ResponseReading {
            omega: p.omega,
            form,
            amplitude,
            periods: driven.map_or(0, |d| d.periods),
            periods_wanted: METER_PERIODS,
            gain: driven.and_then(|d| finite(d.amplitude / force)),
            gain_se: driven.and_then(|d| finite(d.se / force)),
            floor: floor.and_then(|f| finite(f.amplitude / force)),
            floor_periods: floor.map_or(0, |f| f.periods),
            settling: self.driven.is_empty(),
        })
    }
}
