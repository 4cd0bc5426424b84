//! The lab's *Show the mode*: `POST /api/mode` computes the normal modes of a copy of the live
//! world beside the running simulation (never pausing or touching it) — the contact network
//! linearised and solved densely by `measure::acoustics::modes`, exactly as `fault-lab modes`
//! does — and hands the page one mode's shape on the grains to animate: the mode a small knock
//! of the top plate excites most (by the kinetic energy of its response, the default), or the
//! mode in which the top plate moves most. A state in a slip is first followed (on the copy)
//! to the end of the slip: modes are those of a stuck contact network.
//!
//! One at a time, on a thread of its own; its phases as `mode_progress` events, the end as
//! `mode_ended`; `GET /api/mode` shows the running or the last one, `DELETE /api/mode`
//! cancels it. The eigensolve itself cannot be interrupted: a cancel takes effect when it
//! returns, and a new computation is refused until then. Its budget: [`LAB_MODES_MEMORY`]
//! bytes for the eigensolver (checked before it allocates) and one core.
//!
//! Units: time in sqrt(m/k_m), ω in rad per time unit, Γ in 1 per time unit, positions in
//! grain diameters d; the shape is relative (its largest translation 1).

use super::{Job, JobBudget, JobInfo, JobReport, Lab, Report, Work};
use crate::engine::World;
use crate::lab::error::CommandError;
use crate::lab::shapes::Row;
use crate::measure::acoustics::modes::{
    mode_shape, modes_of_observed, ModeFigures, ModesPhase, MODES_CANCELLED, OVERLAP_FROM,
    OVERLAP_SAMPLES, OVERLAP_SPAN,
};
use crate::measure::acoustics::ringdown::Knock;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The eigensolver's memory budget in the lab [bytes]: the default state (1 100 grains,
/// about 6 600 degrees of freedom) needs about 0.8 GB.
pub const LAB_MODES_MEMORY: usize = 2 << 30;
/// Longest a slipping copy is followed to the end of its slip [time units]: the longest
/// slips of the shipped presets last under 100.
pub const MODE_STICK_WITHIN: f64 = 300.0;
/// The message of a cancelled computation.
pub const MODE_CANCELLED: &str = "the mode was cancelled";
/// The knock whose response picks "the excited mode": the lab's default knock, a kick of the
/// top plate's z velocity [d/time].
pub const MODE_KNOCK: Knock = Knock::PlateVz(0.01);

/// Which mode is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ModeWhich {
    /// The mode a knock of the top plate ([`MODE_KNOCK`]) excites most, above 0.15π.
    #[default]
    Excited,
    /// The mode with the largest share of its kinetic energy in the top plate.
    Plate,
}

/// A request for the mode (`POST /api/mode`); `{}` takes the excited mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ModeRequest {
    /// Which mode.
    pub which: ModeWhich,
}

crate::lab::shapes::echoed!(ModeRequestEcho, ModeRequest);

/// The mode shown, as the page animates it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ModeResult {
    /// Which mode this is.
    pub which: ModeWhich,
    /// Time of the state whose modes these are [time units] (later than the copied live
    /// time when that state was slipping: the end of its slip).
    pub t: f64,
    /// The live time the copy was taken at [time units].
    pub copied_at: f64,
    /// The mode's figures (index in ascending ω, ω [rad/time], participation, z share, plate
    /// share, modal Γ [1/time], ζ, share of the knock's response).
    pub mode: ModeFigures,
    /// Its quality factor ω/(2Γ) (null: undamped).
    #[schema(required = true)]
    pub q: Option<f64>,
    /// Eq. (1)'s ω_AF of the state [rad/time].
    pub omega_af: f64,
    /// Degrees of freedom solved, and of them zero-frequency and unstable modes.
    pub dofs_solved: usize,
    pub zero_modes: usize,
    pub unstable_modes: usize,
    /// Seconds the eigensolve took.
    pub solve_s: f64,
    /// The state's grain positions, x y z per grain in the state's order [d].
    pub positions: Vec<f32>,
    /// The mode's translation per grain, x y z in the same order (relative: the largest of
    /// the grains' and the plate's is 1).
    pub shape: Vec<f32>,
    /// The top plate's translation in the mode (relative, as `shape`), and its position [d].
    pub plate_shape: Row<3>,
    pub plate_position: Row<3>,
}

/// The mode job, as `GET /api/mode` shows it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ModeStatus {
    /// Computations started so far (this one's number).
    pub id: u64,
    /// Running now (a cancelled one runs until its eigensolve returns).
    pub running: bool,
    /// Cancel asked; it takes effect when the eigensolve returns.
    pub cancelling: bool,
    /// The phase it is in (while running): `network`, `solving` (with `dofs`), `projecting`;
    /// null before the first.
    #[schema(required = true)]
    pub phase: Option<ModesPhase>,
    /// Wall-clock seconds since it started (while running), or that it took.
    pub elapsed_s: f64,
    /// Live time when it started [time units].
    pub started_at: f64,
    /// The mode belongs to the run now going (false after a reset or a restore).
    pub current_run: bool,
    /// What was asked.
    pub request: ModeRequestEcho,
    /// The result, once finished.
    #[schema(required = true)]
    pub result: Option<Arc<ModeResult>>,
    /// Why it ended without a result (cancelled, or an error).
    #[schema(required = true)]
    pub ended: Option<String>,
    /// Its budget.
    pub budget: JobBudget,
}

/// The mode job as the lab keeps it: its status (phases and outcome written in by the slot).
pub struct ModeJob {
    status: ModeStatus,
}

impl Job for ModeJob {
    const KIND: &'static str = "mode";
    const NONE_RUNNING: &'static str = "no mode is being computed";
    type Request = ModeRequest;
    /// The phase begun, and the wall-clock seconds since the start then.
    type Progress = (ModesPhase, f64);
    type Output = Box<ModeResult>;
    type Status = ModeStatus;
    /// The phase begun, and the wall-clock seconds since the start.
    type Tick = (ModesPhase, f64);
    type Ended = ModeStatus;
    type Shelf = ();

    fn check(_: &ModeRequest, _: &Lab) -> Result<(), CommandError> {
        // the body is its only input and serde has checked it
        Ok(())
    }

    fn start(
        req: ModeRequest,
        id: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
        let w = lab.world;
        let copy = w.clone();
        // the stick search (one plate sample past its bound at most), then the knocked and
        // the calm copy of the knock's response: OVERLAP_FROM, then OVERLAP_SAMPLES gaps
        let knock_time = OVERLAP_FROM + OVERLAP_SPAN * (1.0 + 1.0 / OVERLAP_SAMPLES as f64);
        let time = MODE_STICK_WITHIN + crate::measure::probe::SAMPLE_EVERY + 2.0 * knock_time;
        let budget = JobBudget {
            grain_steps: w.n_grains() as f64 * (time / w.dt()).ceil(),
            // the eigensolver's bound, and four copies: the job's, the stick state, the
            // knocked and the calm one
            memory_bytes: (LAB_MODES_MEMORY + 4 * super::copy_bytes(w)) as f64,
            threads: 1,
        };
        let work: Work<Self> = Box::new(move |cancel, progress| {
            let started = std::time::Instant::now();
            let mut phase = |p: ModesPhase| progress((p, started.elapsed().as_secs_f64()));
            match compute(copy, req, cancel, &mut phase) {
                // a cancel that came during the last phase is a cancel all the same
                Ok(_) if cancel.load(Ordering::Relaxed) => Ok(None),
                Ok(r) => Ok(Some(Box::new(r))),
                Err(_) if cancel.load(Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        });
        let status = ModeStatus {
            id,
            running: true,
            cancelling: false,
            phase: None,
            elapsed_s: 0.0,
            started_at: w.time(),
            current_run: true,
            request: ModeRequestEcho(req),
            result: None,
            ended: None,
            budget,
        };
        Ok((Self { status }, budget, work))
    }

    fn progress(
        &mut self,
        _: &JobInfo,
        p: (ModesPhase, f64),
        _: &Lab,
    ) -> Option<(ModesPhase, f64)> {
        self.status.phase = Some(p.0);
        Some(p)
    }

    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Box<ModeResult>>, String>,
        _: &mut (),
        _: &mut Lab,
    ) -> String {
        let id = info.id;
        let pi = std::f64::consts::PI;
        let text = match &result {
            Ok(Some(r)) => format!(
                "mode {id}: ω = {:.3}π (Q = {}), {:.0} % of a knock's response, plate share {:.2}, of the state at t = {:.2}; solved in {:.1} s",
                r.mode.omega / pi,
                r.q.map_or("∞".into(), |q| format!("{q:.1}")),
                100.0 * r.mode.excitation,
                r.mode.plate_participation,
                r.t,
                r.solve_s
            ),
            Ok(None) => format!("mode {id} cancelled"),
            Err(e) => format!("mode {id} failed: {e}"),
        };
        let s = &mut self.status;
        s.running = false;
        s.cancelling = false;
        s.phase = None;
        s.elapsed_s = info.elapsed_s;
        match result {
            Ok(Some(r)) => s.result = Some(Arc::from(r)),
            Ok(None) => s.ended = Some(MODE_CANCELLED.into()),
            Err(e) => s.ended = Some(e),
        }
        text
    }

    fn ended(&self, info: &JobInfo) -> Option<ModeStatus> {
        Some(self.status(info))
    }

    fn status(&self, info: &JobInfo) -> ModeStatus {
        let mut s = self.status.clone();
        if s.running {
            s.elapsed_s = info.elapsed_s;
            s.cancelling = info.cancelling;
        }
        s.current_run = info.current_run;
        s
    }

    fn started_note(&self, info: &JobInfo) -> String {
        format!(
            "mode {}: computing the normal modes of the state at t = {:.2}",
            info.id, self.status.started_at
        )
    }

    fn busy(&self, info: &JobInfo) -> CommandError {
        if info.cancelling {
            CommandError::conflict(
                "the cancelled mode's eigensolve is still finishing (it cannot be interrupted); try again when mode_ended arrives",
            )
        } else {
            CommandError::conflict(
                "the mode is already being computed; wait for it or cancel it (DELETE /api/mode)",
            )
        }
    }

    fn wrap(id: u64, report: Report<Self>) -> JobReport {
        JobReport::Mode(id, report)
    }
}

/// The modes of `live`'s first stick state (itself when stuck) and the asked mode's shape.
fn compute(
    mut live: World,
    req: ModeRequest,
    cancel: &AtomicBool,
    progress: &mut dyn FnMut(ModesPhase),
) -> anyhow::Result<ModeResult> {
    let copied_at = live.time();
    progress(ModesPhase::FindingStick);
    let state =
        crate::measure::scan::stick_states_within(&mut live, 1, 0.0, MODE_STICK_WITHIN, cancel)?
            .pop()
            .ok_or_else(|| anyhow::anyhow!("no stick state found after t = {copied_at:.2}"))?;
    if cancel.load(Ordering::Relaxed) {
        anyhow::bail!(MODES_CANCELLED);
    }
    let knock = (req.which == ModeWhich::Excited).then_some(MODE_KNOCK);
    let (report, modes) =
        modes_of_observed(&state, knock, false, 1, LAB_MODES_MEMORY, cancel, progress)?;
    let figures = match req.which {
        ModeWhich::Excited => report.excited.clone().ok_or_else(|| {
            anyhow::anyhow!("no mode above 0.15π took the knock's response (a free state?)")
        })?,
        ModeWhich::Plate => report
            .plate_mode
            .clone()
            .ok_or_else(|| anyhow::anyhow!("the state has no vibration mode"))?,
    };
    let shape = mode_shape(&modes, figures.index, state.n_grains())?;
    let p = &state.particles;
    let mut positions = Vec::with_capacity(3 * state.n_grains());
    for g in 0..state.n_grains() {
        positions.extend([p.pos[g].x as f32, p.pos[g].y as f32, p.pos[g].z as f32]);
    }
    let q = (figures.gamma > 0.0).then(|| figures.omega / (2.0 * figures.gamma));
    Ok(ModeResult {
        which: req.which,
        t: state.time(),
        copied_at,
        q,
        omega_af: report.omega_af_eq1,
        dofs_solved: report.dofs_solved,
        zero_modes: report.zero_modes,
        unstable_modes: report.unstable_modes,
        solve_s: report.solve_s,
        positions,
        shape: shape.grains.iter().flatten().map(|&x| x as f32).collect(),
        plate_shape: Row(shape.plate),
        plate_position: Row([state.top.pos.x, state.top.pos.y, state.top.pos.z]),
        mode: figures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The request's JSON takes its default and refuses what it does not know.
    #[test]
    fn the_request_is_strict() {
        let r: ModeRequest = serde_json::from_str("{}").unwrap();
        assert_eq!(r.which, ModeWhich::Excited);
        let r: ModeRequest = serde_json::from_str(r#"{"which": "plate"}"#).unwrap();
        assert_eq!(r.which, ModeWhich::Plate);
        assert!(serde_json::from_str::<ModeRequest>(r#"{"which": "loudest"}"#).is_err());
        assert!(serde_json::from_str::<ModeRequest>(r#"{"wich": "plate"}"#).is_err());
    }
}
