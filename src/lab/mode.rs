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

use crate::engine::World;
use crate::lab::error::CommandError;
use crate::measure::acoustics::modes::{
    mode_shape, modes_of_observed, ModeFigures, ModesPhase, MODES_CANCELLED,
};
use crate::measure::acoustics::ringdown::Knock;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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
    #[schema(min_items = 3, max_items = 3)]
    pub plate_shape: [f64; 3],
    #[schema(min_items = 3, max_items = 3)]
    pub plate_position: [f64; 3],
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
    pub request: ModeRequest,
    /// The result, once finished.
    #[schema(required = true)]
    pub result: Option<Arc<ModeResult>>,
    /// Why it ended without a result (cancelled, or an error).
    #[schema(required = true)]
    pub ended: Option<String>,
}

/// The phase as the job's counter holds it: 0 none yet, 1 network, 2 + dofs solving,
/// `u64::MAX − 1` finding the stick state, `u64::MAX` projecting.
fn phase_code(p: ModesPhase) -> u64 {
    match p {
        ModesPhase::FindingStick => u64::MAX - 1,
        ModesPhase::Network => 1,
        ModesPhase::Solving { dofs } => 2 + dofs as u64,
        ModesPhase::Projecting => u64::MAX,
    }
}

fn phase_of(code: u64) -> Option<ModesPhase> {
    match code {
        0 => None,
        1 => Some(ModesPhase::Network),
        u64::MAX => Some(ModesPhase::Projecting),
        c if c == u64::MAX - 1 => Some(ModesPhase::FindingStick),
        c => Some(ModesPhase::Solving {
            dofs: (c - 2) as usize,
        }),
    }
}

/// The mode job the worker keeps: the running one's flags, or the last one's outcome.
pub(crate) struct LabMode {
    pub(crate) status: ModeStatus,
    pub(crate) cancel: Arc<AtomicBool>,
    phase: Arc<AtomicU64>,
    started: std::time::Instant,
    /// The worker's run the state belongs to.
    pub(crate) run: u64,
}

impl LabMode {
    /// The status now, `run` the worker's current run.
    pub(crate) fn status(&self, run: u64) -> ModeStatus {
        let mut s = self.status.clone();
        if s.running {
            s.phase = phase_of(self.phase.load(Ordering::Relaxed));
            s.elapsed_s = self.started.elapsed().as_secs_f64();
            s.cancelling = self.cancel.load(Ordering::Relaxed);
        }
        s.current_run = self.run == run;
        s
    }

    /// The job has ended: its outcome recorded, `elapsed_s` what it took.
    pub(crate) fn finish(&mut self, result: Result<Option<Arc<ModeResult>>, String>) {
        self.status.running = false;
        self.status.cancelling = false;
        self.status.phase = None;
        self.status.elapsed_s = self.started.elapsed().as_secs_f64();
        match result {
            Ok(Some(r)) => self.status.result = Some(r),
            Ok(None) => self.status.ended = Some(MODE_CANCELLED.into()),
            Err(e) => self.status.ended = Some(e),
        }
    }
}

/// A mode job for a copy of the live world: its state kept by the worker, and the work to run
/// on its own thread (`report(phase)` told each phase as it starts).
pub(crate) fn mode_job(
    id: u64,
    req: ModeRequest,
    live: &World,
    run: u64,
    mut report: impl FnMut(ModesPhase) + Send + 'static,
) -> (
    LabMode,
    impl FnOnce() -> Result<Option<Box<ModeResult>>, String> + Send + 'static,
) {
    let cancel = Arc::new(AtomicBool::new(false));
    let phase = Arc::new(AtomicU64::new(0));
    let copy = live.clone();
    let job = LabMode {
        status: ModeStatus {
            id,
            running: true,
            cancelling: false,
            phase: None,
            elapsed_s: 0.0,
            started_at: live.time(),
            current_run: true,
            request: req,
            result: None,
            ended: None,
        },
        cancel: cancel.clone(),
        phase: phase.clone(),
        started: std::time::Instant::now(),
        run,
    };
    let work = move || {
        let mut progress = |p: ModesPhase| {
            phase.store(phase_code(p), Ordering::Relaxed);
            report(p);
        };
        match compute(copy, req, &cancel, &mut progress) {
            // a cancel that came during the last phase is a cancel all the same
            Ok(_) if cancel.load(Ordering::Relaxed) => Ok(None),
            Ok(r) => Ok(Some(Box::new(r))),
            Err(_) if cancel.load(Ordering::Relaxed) => Ok(None),
            Err(e) => Err(e.to_string()),
        }
    };
    (job, work)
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
        plate_shape: shape.plate,
        plate_position: [state.top.pos.x, state.top.pos.y, state.top.pos.z],
        mode: figures,
    })
}

/// The request checked (the body is its only input; nothing to bound beyond the enum), and
/// the worker's refusal while a job runs.
pub(crate) fn refuse_while_running(job: Option<&LabMode>) -> Result<(), CommandError> {
    match job {
        Some(j) if j.status.running && j.cancel.load(Ordering::Relaxed) => {
            Err(CommandError::conflict(
                "the cancelled mode's eigensolve is still finishing (it cannot be interrupted); try again when mode_ended arrives",
            ))
        }
        Some(j) if j.status.running => Err(CommandError::conflict(
            "the mode is already being computed; wait for it or cancel it (DELETE /api/mode)",
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every phase survives the job's counter, and the request's JSON takes its default and
    /// refuses what it does not know.
    #[test]
    fn phases_round_trip_and_the_request_is_strict() {
        for p in [
            ModesPhase::Network,
            ModesPhase::Solving { dofs: 0 },
            ModesPhase::Solving { dofs: 6603 },
            ModesPhase::Solving {
                dofs: u32::MAX as usize,
            },
            ModesPhase::Projecting,
            ModesPhase::FindingStick,
        ] {
            assert_eq!(phase_of(phase_code(p)), Some(p));
        }
        assert_eq!(phase_of(0), None);
        let r: ModeRequest = serde_json::from_str("{}").unwrap();
        assert_eq!(r.which, ModeWhich::Excited);
        let r: ModeRequest = serde_json::from_str(r#"{"which": "plate"}"#).unwrap();
        assert_eq!(r.which, ModeWhich::Plate);
        assert!(serde_json::from_str::<ModeRequest>(r#"{"which": "loudest"}"#).is_err());
        assert!(serde_json::from_str::<ModeRequest>(r#"{"wich": "plate"}"#).is_err());
    }
}
