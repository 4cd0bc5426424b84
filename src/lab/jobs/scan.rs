//! The lab's resonance scan: `POST /api/scan` runs `measure::scan` on a copy of the live
//! world beside the running simulation (one at a time, on a thread of its own, one copy after
//! the other), reports its progress as events and in `GET /api/scan`, and can be cancelled
//! (`DELETE /api/scan`). The request's sizes are bounded by a budget of simulated time.

use super::{Job, JobBudget, JobInfo, JobReport, Lab, OnNewRun, Report, Work};
use crate::engine::state::config::PerturbationForm;
use crate::lab::error::CommandError;
use crate::measure::scan::{omega_grid, ScanOptions, ScanResult};
use serde::{Deserialize, Serialize};
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// What a scan running when a reset or a restore starts a new run ends with.
pub const SCAN_DROPPED: &str = "a new run (a reset or a restore) dropped the scan of the old one";

/// Largest simulated time a lab scan may step, copies and the run collecting the states
/// together [time units]: about 10 minutes of one core here.
pub const MAX_SCAN_TIME: f64 = 10_000.0;

/// How far past the asked states' spacing a scan searches for them [time units]: the presets'
/// mean cycles are 460–1 000 time units, most of each a stick phase, so a world with no stick
/// state within this is reported as having no stick phase.
pub const STICK_SEARCH: f64 = 1_000.0;

/// Lowest ω a lab scan starts from, in units of π (a period of 40 time units).
pub const MIN_OMEGA_OVER_PI: f64 = 0.05;

pub(crate) use crate::measure::shown;

/// A scan request (`POST /api/scan`); every field has a default (a classroom scan of about
/// a minute: 3 states, 6 ω from 0.5π to 3π, compressive, A = 0.05, T = 30).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ScanRequest {
    /// Stick states K, 1–10.
    #[schema(minimum = 1, maximum = 10)]
    pub states: usize,
    /// Least simulated time between two states [time units], 1–200.
    #[schema(minimum = 1.0, maximum = 200.0)]
    pub every: f64,
    /// Lowest ω scanned, in units of π.
    #[schema(minimum = 0.05, maximum = 20.0)]
    pub omega_from: f64,
    /// Highest ω scanned, in units of π (≤ 20).
    #[schema(exclusive_minimum = 0.0, maximum = 20.0)]
    pub omega_to: f64,
    /// Number of ω, 1–24.
    #[schema(minimum = 1, maximum = 24)]
    pub omegas: usize,
    /// Forms scanned (one or both).
    #[schema(min_items = 1, max_items = 2)]
    pub forms: Vec<PerturbationForm>,
    /// Relative amplitude A, 0 < A ≤ 0.2.
    #[schema(exclusive_minimum = 0.0, maximum = 0.2)]
    pub amplitude: f64,
    /// Horizon T [time units], 1–200: a copy without a slip by then is censored.
    #[schema(minimum = 1.0, maximum = 200.0)]
    pub horizon: f64,
    /// Window of the μ_eff and angle averages [time units], ≤ T.
    #[schema(exclusive_minimum = 0.0, maximum = 200.0)]
    pub window: f64,
}

crate::lab::shapes::echoed!(ScanRequestEcho, ScanRequest);

impl Default for ScanRequest {
    fn default() -> Self {
        Self {
            states: 3,
            every: 10.0,
            omega_from: 0.5,
            omega_to: 3.0,
            omegas: 6,
            forms: vec![PerturbationForm::Compressive],
            amplitude: 0.05,
            horizon: 30.0,
            window: 10.0,
        }
    }
}

impl ScanRequest {
    /// The scan's options (one copy at a time), checked against the lab's bounds and budget.
    pub fn options(&self) -> Result<ScanOptions, CommandError> {
        let bad = |m: String| Err(CommandError::bad(m));
        if !(1..=10).contains(&self.states) {
            return bad(format!("states must be in [1, 10] (got {})", self.states));
        }
        if !(1..=24).contains(&self.omegas) {
            return bad(format!("omegas must be in [1, 24] (got {})", self.omegas));
        }
        if !(self.omega_to.is_finite() && self.omega_to <= 20.0) {
            return bad(format!(
                "omega_to must be ≤ 20 (π) (got {})",
                shown(self.omega_to)
            ));
        }
        if !(self.omega_from.is_finite() && self.omega_from >= MIN_OMEGA_OVER_PI) {
            return bad(format!(
                "omega_from must be ≥ {MIN_OMEGA_OVER_PI} (π): a lower ω has a period longer than any horizon (got {})",
                shown(self.omega_from)
            ));
        }
        if self.omegas > 1 && self.omega_to <= self.omega_from {
            return bad(format!(
                "the ω range: with {} ω, omega_to must be above omega_from (got {} … {}): the same ω twice is one point",
                self.omegas,
                shown(self.omega_from),
                shown(self.omega_to)
            ));
        }
        if !(self.amplitude.is_finite() && self.amplitude > 0.0) {
            return bad(format!(
                "amplitude must be in (0, 0.2]: a scan at A = 0 is the unperturbed copy (got {})",
                shown(self.amplitude)
            ));
        }
        if !(self.every.is_finite() && (1.0..=200.0).contains(&self.every)) {
            return bad(format!(
                "every must be in [1, 200] (got {})",
                shown(self.every)
            ));
        }
        if !(self.horizon.is_finite() && (1.0..=200.0).contains(&self.horizon)) {
            return bad(format!(
                "horizon must be in [1, 200] (got {})",
                shown(self.horizon)
            ));
        }
        let mut forms = self.forms.clone();
        forms.dedup();
        if forms.is_empty() || forms.len() > 2 || forms.len() != self.forms.len() {
            return bad("forms: one or both of compressive and sin, each once".into());
        }
        let omegas = omega_grid(self.omega_from, self.omega_to, self.omegas)
            .map_err(|e| CommandError::bad(e.to_string()))?;
        let opts = ScanOptions {
            states: self.states,
            every: self.every,
            omegas,
            forms,
            amplitude: self.amplitude,
            horizon: self.horizon,
            window: self.window,
            jobs: 1,
            search_within: 0.0,
        };
        let budget = self.stepping();
        if budget > MAX_SCAN_TIME {
            return bad(format!(
                "a scan of {budget:.0} time units of stepping is beyond the lab's {MAX_SCAN_TIME:.0} \
                 (fewer states, ω or forms, or a shorter horizon; `fault-lab scan` has no bound)"
            ));
        }
        // the search for stick states is part of the budget (what the copies leave of it), and
        // at most STICK_SEARCH beyond the states' spacing: a stick phase of any preset comes
        // within a cycle
        let spacing = self.states as f64 * self.every;
        let opts = ScanOptions {
            search_within: (MAX_SCAN_TIME - self.copies() as f64 * self.horizon)
                .min(spacing + STICK_SEARCH)
                .max(spacing),
            ..opts
        };
        opts.validate()
            .map_err(|e| CommandError::bad(e.to_string()))?;
        Ok(opts)
    }

    /// The copies the scan runs: per state one unperturbed and one per (form, ω).
    pub fn copies(&self) -> usize {
        self.states * (1 + self.omegas * self.forms.len())
    }

    /// The least simulated time the scan steps [time units]: every copy to its horizon, and
    /// the run that collects the states at least `every` apart. The search for the states
    /// may take longer (a world that slides for a while); it stops [`STICK_SEARCH`] past the
    /// states' spacing, or where the lab's budget [`MAX_SCAN_TIME`] is spent, and the scan
    /// ends saying the world found no stick phase.
    pub fn stepping(&self) -> f64 {
        self.copies() as f64 * self.horizon + self.states as f64 * self.every
    }
}

/// The lab's scan, as `GET /api/scan` shows it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ScanStatus {
    /// Scans started so far (this one's number).
    pub id: u64,
    /// Running now.
    pub running: bool,
    /// Copies finished, of `total`.
    pub done: usize,
    /// Copies of the scan.
    pub total: usize,
    /// Simulated time of the live world when the scan started [time units].
    pub started_at: f64,
    /// What was asked.
    pub request: ScanRequestEcho,
    /// The result, once finished.
    #[schema(required = true)]
    pub result: Option<Arc<ScanResult>>,
    /// Why it ended without a result (cancelled, or an error).
    #[schema(required = true)]
    pub ended: Option<String>,
    /// Its budget.
    pub budget: JobBudget,
}

/// The scan as the lab keeps it: its status (progress and outcome written in by the slot).
pub struct ScanJob {
    status: ScanStatus,
}

impl Job for ScanJob {
    const KIND: &'static str = "resonance scan";
    const NONE_RUNNING: &'static str = "no resonance scan is running";
    // the scan belongs to the run it came from: a new run drops it at once (so a new scan
    // can start), and what it reports later is dropped
    const ON_NEW_RUN: OnNewRun = OnNewRun::Forget;
    type Request = ScanRequest;
    /// Copies finished, of all.
    type Progress = (usize, usize);
    type Output = Box<ScanResult>;
    type Status = ScanStatus;
    /// Copies finished, of all.
    type Tick = (usize, usize);
    type Ended = ScanStatus;
    type Shelf = ();

    fn check(req: &ScanRequest, _: &Lab) -> Result<(), CommandError> {
        req.options().map(|_| ())
    }

    fn start(
        req: ScanRequest,
        id: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
        let opts = req.options()?;
        let w = lab.world;
        let mut copy = w.clone();
        let n = w.n_grains();
        // the search for the stick states, then every copy to its horizon
        let stepping = opts.search_within + req.copies() as f64 * req.horizon;
        // the job's copy, the one collecting the states, the states, the copy perturbed
        // now, and its grains' velocities every 0.1 time units over the angle window
        let frames = (req.window / 0.1).ceil() as usize * n * 24;
        let budget = JobBudget {
            grain_steps: n as f64 * (stepping / w.dt()).ceil(),
            memory_bytes: ((3 + req.states) * super::copy_bytes(w) + frames) as f64,
            threads: 1,
        };
        let work: Work<Self> = Box::new(move |cancel, progress| {
            let mut told = |d: usize, total: usize| progress((d, total));
            match crate::measure::scan::scan(&mut copy, &opts, &mut told, cancel) {
                Ok(r) => Ok(Some(Box::new(r))),
                Err(_) if cancel.load(Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        });
        let status = ScanStatus {
            id,
            running: true,
            done: 0,
            total: req.copies(),
            started_at: w.time(),
            request: ScanRequestEcho(req),
            result: None,
            ended: None,
            budget,
        };
        Ok((Self { status }, budget, work))
    }

    fn progress(&mut self, _: &JobInfo, p: (usize, usize), _: &Lab) -> Option<(usize, usize)> {
        self.status.done = p.0;
        Some(p)
    }

    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Box<ScanResult>>, String>,
        _: &mut (),
        lab: &mut Lab,
    ) -> String {
        let id = info.id;
        let status = &mut self.status;
        status.running = false;
        let text = match result {
            Ok(Some(mut r)) => {
                r.omega_ring = lab.ring.map(|(w, _)| w);
                let pi = std::f64::consts::PI;
                let best = r
                    .points
                    .iter()
                    .filter(|p| p.time_to_slip.mean.is_finite())
                    .min_by(|a, b| a.time_to_slip.mean.total_cmp(&b.time_to_slip.mean));
                let text = match best {
                    Some(b) => format!(
                        "resonance scan {id} done: the shortest time to the next slip, {:.2}, at ω = {:.2}π ({}); ω_AF (Eq. 1) = {:.2}π{}",
                        b.time_to_slip.mean,
                        b.omega / pi,
                        b.form,
                        r.omega_af / pi,
                        r.omega_ring.map_or(String::new(), |w| format!(", ω_ring (measured) = {:.2}π", w / pi))
                    ),
                    None => format!("resonance scan {id} done"),
                };
                status.result = Some(Arc::from(r));
                text
            }
            Ok(None) => {
                status.ended = Some(crate::measure::scan::CANCELLED.into());
                format!("resonance scan {id} cancelled")
            }
            Err(e) => {
                let text = format!("resonance scan {id} failed: {e}");
                status.ended = Some(e);
                text
            }
        };
        text
    }

    fn ended(&self, _: &JobInfo) -> Option<ScanStatus> {
        Some(self.status.clone())
    }

    fn status(&self, _: &JobInfo) -> ScanStatus {
        self.status.clone()
    }

    fn started_note(&self, info: &JobInfo) -> String {
        format!(
            "resonance scan {} started ({} copies)",
            info.id, self.status.total
        )
    }

    fn busy(&self, _: &JobInfo) -> CommandError {
        CommandError::conflict(
            "a resonance scan is already running; wait for it or cancel it (DELETE /api/scan)",
        )
    }

    fn wrap(id: u64, report: Report<Self>) -> JobReport {
        JobReport::Scan(id, report)
    }

    fn new_run(_: &mut (), forgotten: Option<(&Self, &JobInfo)>) -> Option<ScanStatus> {
        // say so: a client holding the scan sees it end, not vanish
        forgotten.map(|(job, _)| {
            let mut status = job.status.clone();
            status.running = false;
            status.ended = Some(SCAN_DROPPED.into());
            status
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_scan_fits_the_budget_and_sizes_are_bounded() {
        let d = ScanRequest::default();
        let o = d.options().unwrap();
        assert_eq!(o.omegas.len(), 6);
        assert_eq!(d.copies(), 3 * 7);
        assert!((d.stepping() - (21.0 * 30.0 + 30.0)).abs() < 1e-9);
        let e = |f: &dyn Fn(&mut ScanRequest)| {
            let mut r = ScanRequest::default();
            f(&mut r);
            r.options().unwrap_err().error
        };
        assert!(e(&|r| r.states = 11).contains("states"));
        assert!(e(&|r| r.omegas = 0).contains("omegas"));
        assert!(e(&|r| r.omega_to = f64::NAN).contains("omega_to"));
        assert!(e(&|r| r.omega_from = 4.0).contains("ω range"));
        assert!(e(&|r| r.horizon = 500.0).contains("horizon"));
        assert!(e(&|r| r.amplitude = 0.5).contains("amplitude"));
        assert!(e(&|r| r.forms = vec![]).contains("forms"));
        assert!(e(&|r| r.window = 40.0).contains("window"));
        // 10 states × (1 + 24 × 2) copies × 200 = 98 000 time units: beyond the budget
        let err = e(&|r| {
            r.states = 10;
            r.omegas = 24;
            r.forms = vec![PerturbationForm::Compressive, PerturbationForm::Sin];
            r.horizon = 200.0;
            r.window = 10.0;
        });
        assert!(err.contains("beyond the lab's"), "{err}");
    }

    /// The search for stick states is bounded by the request: the review's scan of one state
    /// and one ω at a horizon of 1 (3 time units of copies) searches at most STICK_SEARCH past
    /// its spacing (it searched up to 10⁵ time units), and never more than the budget leaves.
    #[test]
    fn the_stick_search_is_bounded_by_the_request() {
        let small = ScanRequest {
            states: 1,
            omegas: 1,
            horizon: 1.0,
            every: 1.0,
            window: 1.0,
            ..ScanRequest::default()
        };
        let o = small.options().unwrap();
        assert!(
            (o.search_within - (1.0 + STICK_SEARCH)).abs() < 1e-9,
            "{}",
            o.search_within
        );
        let big = ScanRequest {
            states: 10,
            omegas: 24,
            horizon: 38.0,
            window: 10.0,
            ..ScanRequest::default()
        };
        let o = big.options().unwrap();
        let left = MAX_SCAN_TIME - big.copies() as f64 * big.horizon;
        assert!(
            left < STICK_SEARCH,
            "the case must leave less than STICK_SEARCH: {left}"
        );
        assert!(
            (o.search_within - left.max(10.0 * big.every)).abs() < 1e-9,
            "{}",
            o.search_within
        );
    }

    /// A world that never sticks (the review's: a fast drive and thresholds that hold every
    /// moment a slip) is reported as having no stick phase once the search's time is spent,
    /// with the time it searched.
    #[test]
    fn a_world_that_never_sticks_is_reported_as_such() {
        let mut w = crate::engine::io::shipped::default_world().unwrap();
        let cfg = w
            .config
            .with_changes(&serde_json::json!({"drive": {"velocity": 10},
                "slips": {"start_factor": 1e-6, "end_factor": 1e-9}}))
            .unwrap();
        w.apply_config(cfg).unwrap();
        let t0 = w.time();
        let never = std::sync::atomic::AtomicBool::new(false);
        let err = crate::measure::scan::stick_states_within(&mut w, 1, 1.0, 3.0, &never)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no stick phase"), "{err}");
        // it stopped at its limit: within one look (0.1 time units) past 3
        let searched = w.time() - t0;
        assert!((3.0..3.2).contains(&searched), "searched {searched}");
    }
}
