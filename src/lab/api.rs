//! The lab's API types, in one place: what a client sends (perturbation and reset requests),
//! what it is answered (the state, its perturbation, preparation and configuration summary),
//! what streams to it (frames and events) and the worker's typed errors (which only the server
//! maps to HTTP statuses).

use crate::engine::state::config::PerturbationForm;
use crate::engine::World;
pub use crate::lab::error::{CommandError, ErrorKind};
pub use crate::lab::shapes::Row;
use crate::measure::angles::AngleStats;
use crate::measure::plate::PlateSample;
use crate::measure::rattlers::ClassStats;
use crate::measure::slips::Slip;
use crate::measure::spectrum::Spectrum;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A perturbation request (`POST /api/perturb`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PerturbRequest {
    /// Relative amplitude A in [0, 0.2].
    #[schema(minimum = 0.0, maximum = 0.2)]
    pub amplitude: f64,
    /// Angular frequency [rad/time]; default ω_AF from the current Lz.
    #[serde(default)]
    #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
    pub omega: Option<f64>,
    /// Form (default compressive).
    #[serde(default)]
    pub form: Option<PerturbationForm>,
}

/// A reset request (`POST /api/reset`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Prepare a new state with this seed (takes ~30 s of simulation) instead of restoring
    /// the start state.
    #[serde(default)]
    pub seed: Option<u64>,
    /// The configuration's changes (any part of it: `{"contact": {"mu": 0.1}}`), merged
    /// ([`Config::with_changes`](crate::engine::state::config::Config::with_changes)) onto the configuration of the state reset to (the preset's,
    /// or the start state's), or with a seed onto the current one to prepare anew.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub config: Option<serde_json::Value>,
    /// A shipped preset (`GET /api/presets`) to become the start state (with `config`: changed
    /// parameters applied to it); excludes `seed`.
    #[serde(default)]
    pub preset: Option<String>,
}

/// Perturbation as reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
#[schema(as = Perturbation)]
pub struct PerturbationInfo {
    /// On (target amplitude non-zero).
    pub enabled: bool,
    /// Form of the target.
    pub form: PerturbationForm,
    /// Target amplitude.
    pub amplitude: f64,
    /// Current (ramped) amplitudes of the two forms.
    pub amplitude_now: f64,
    /// Angular frequency [rad/time].
    pub omega: f64,
    /// ω in units of π.
    pub omega_over_pi: f64,
    /// p(t)/p₀ now.
    pub pressure_factor: f64,
}

impl PerturbationInfo {
    pub(crate) fn of(w: &World) -> Self {
        let p = &w.perturbation;
        let (form, amplitude) = p.target().unwrap_or((w.config.perturbation.form, 0.0));
        Self {
            enabled: p.target().is_some(),
            form,
            amplitude,
            amplitude_now: p.amp_sin + p.amp_comp,
            omega: p.omega,
            omega_over_pi: p.omega / std::f64::consts::PI,
            pressure_factor: p.factor(),
        }
    }
}

/// `GET /api/state`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct StateInfo {
    /// Running or paused.
    pub running: bool,
    /// Simulation time [time].
    pub t: f64,
    /// Step counter.
    pub step: u64,
    /// Latest plate signals.
    pub plate: PlateSample,
    /// Perturbation.
    pub perturbation: PerturbationInfo,
    /// ω_AF from the current Lz [rad/time] and in units of π.
    pub omega_af: f64,
    pub omega_af_over_pi: f64,
    /// The fault's own frequency ω_ring measured by `fault-lab ringdown` on the preset's
    /// shipped state [rad/time], and its standard error (none for a state that is no preset,
    /// or a preset not measured).
    #[schema(required = true)]
    pub omega_ring: Option<f64>,
    /// See `omega_ring`.
    #[schema(required = true)]
    pub omega_ring_se: Option<f64>,
    /// Last completed slip (of either class).
    #[schema(required = true)]
    pub last_slip: Option<Slip>,
    /// Start of the slip in progress (of either class).
    #[schema(required = true)]
    pub slip_in_progress_since: Option<f64>,
    /// Completed slips since the start (or the last reset/restore): failures and
    /// micro-slips.
    pub slip_count: usize,
    /// The latest completed slips of either class, at most [`STATE_SLIPS`], oldest first.
    pub slips: Vec<Slip>,
    /// Completed failures (macroscopic slips) since the start (or the last reset/restore).
    pub failure_count: usize,
    /// Start of the slip in progress if it has passed the failure thresholds.
    #[schema(required = true)]
    pub failure_in_progress_since: Option<f64>,
    /// The latest completed failures, at most [`STATE_SLIPS`], oldest first.
    pub failures: Vec<Slip>,
    /// The preparation running beside the simulation, if any.
    #[schema(required = true)]
    pub preparation: Option<PreparationInfo>,
    /// Recording path, if recording.
    #[schema(required = true)]
    pub recording: Option<String>,
    /// Checkpoints (full states) logged to the recording so far.
    pub recording_checkpoints: u64,
    /// Log calls to the recording that failed (the recording goes on).
    pub recording_errors: u64,
    /// Speed limit [time units per second], if any.
    #[schema(required = true)]
    pub real_time_factor: Option<f64>,
    /// Measured speed [time units per wall second].
    #[schema(nullable)]
    pub sim_rate: f64,
    /// Spectrum jobs running.
    pub spectra_running: usize,
    /// The shipped preset the run started from, if any.
    #[schema(required = true)]
    pub preset: Option<String>,
    /// The preset whose model (configuration, the seed aside) the state has, if any: the
    /// preset itself after a reset to it, the one a restored snapshot or recording was run
    /// with (its measured ring and slip interval are that model's, on its shipped state).
    #[schema(required = true)]
    pub preset_model: Option<String>,
    /// Spectra along the run: their interval [time], if on.
    #[schema(required = true)]
    pub spectra_along_every: Option<f64>,
    /// Spectra along the run skipped because the previous one still ran.
    pub spectra_along_skipped: u64,
    /// Summary of the configuration.
    pub config: ConfigSummary,
    /// Backbone/rattler statistics of the last window.
    #[schema(required = true)]
    pub classes: Option<ClassStats>,
}

/// A preparation in progress (`POST /api/reset {"seed": …}`).
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct PreparationInfo {
    /// Seed being prepared.
    pub seed: u64,
    /// Steps done of all three stages.
    pub steps_done: u64,
    /// Steps of all three stages.
    pub steps_total: u64,
}

/// The configuration fields a user looks at first.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ConfigSummary {
    pub n_grains: usize,
    pub lx: f64,
    pub ly: f64,
    pub kn: f64,
    pub mu: f64,
    pub gamma_n: f64,
    pub dt: f64,
    pub drive_velocity: f64,
    pub spring_k: f64,
    pub pressure: f64,
    pub seed: u64,
}

impl ConfigSummary {
    pub(crate) fn of(w: &World) -> Self {
        let c = &w.config;
        Self {
            n_grains: w.n_grains,
            lx: c.system.lx,
            ly: c.system.ly,
            kn: c.contact.kn,
            mu: c.contact.mu,
            gamma_n: c.contact.gamma_n,
            dt: c.integration.dt,
            drive_velocity: w.drive.velocity,
            spring_k: w.drive.spring_k,
            pressure: w.pressure,
            seed: c.seed,
        }
    }
}

/// One sample of the fault's seismogram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SeismogramSample {
    /// Time [time units].
    pub t: f64,
    /// The bottom plate's total normal force (its spheres and its back face), compressive
    /// positive [k_m d] (≈ p Lx Ly at rest).
    pub bottom_normal: f64,
    /// The grains' total normal force on the top plate, upwards positive [k_m d].
    pub top_normal: f64,
}

impl SeismogramSample {
    pub(crate) fn of(w: &crate::engine::World) -> Self {
        use crate::measure::acoustics::ringdown::{bottom_normal_force, top_normal_force};
        Self {
            t: w.time(),
            bottom_normal: bottom_normal_force(w),
            top_normal: top_normal_force(w),
        }
    }
}

/// One published frame: what the UI draws.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = WsFrameHeader)]
pub struct Frame {
    /// Frame counter.
    pub seq: u64,
    /// Running or paused.
    pub running: bool,
    /// Simulation time and step.
    pub t: f64,
    pub step: u64,
    /// Latest plate signals.
    pub plate: PlateSample,
    /// Plate samples since the previous frame (index of the first in the history).
    pub recent_from: usize,
    pub recent: Vec<PlateSample>,
    /// The fault's seismogram since the previous frame: both plates' normal forces every
    /// [`SEISMOGRAM_EVERY`](crate::lab::worker::SEISMOGRAM_EVERY) (at most the latest
    /// [`MAX_SEISMOGRAM_BACKLOG`](crate::lab::worker::MAX_SEISMOGRAM_BACKLOG)).
    pub seismogram: Vec<SeismogramSample>,
    /// Perturbation state.
    pub perturbation: PerturbationInfo,
    /// The response meter's reading at the perturbation's ω (null while it is off).
    #[schema(required = true)]
    pub response: Option<crate::lab::meter::ResponseReading>,
    /// ω_AF [rad/time].
    pub omega_af: f64,
    /// A slip (of either class) in progress.
    pub slipping: bool,
    /// A failure under way: the slip in progress has passed the failure thresholds.
    pub failing: bool,
    /// P(θ) and σ of the backbone grains now.
    pub angles: AngleStats,
    /// Top-plate centre [d] and its back-face height; bottom face height.
    pub top_plate: Row<3>,
    /// Grain positions (x, y, z wrapped), 3 per grain [d].
    #[serde(skip)]
    pub positions: Vec<f32>,
    /// Grain speeds [d/time].
    #[serde(skip)]
    pub speeds: Vec<f32>,
    /// Grain classes: 0 backbone, 1 rattler.
    #[serde(skip)]
    pub classes: Vec<u8>,
    /// The classes are of this instant's contacts alone (the run has not yet been watched
    /// for a classification window, 5 time units): provisional.
    pub classes_provisional: bool,
    /// Id of the latest finished spectrum of this run (0: none since the latest reset or
    /// restore).
    pub spectrum_id: u64,
    /// Measured speed [time units per wall second].
    #[schema(nullable)]
    pub sim_rate: f64,
    /// Speed limit [time units per wall second], if any.
    #[schema(required = true)]
    pub real_time_factor: Option<f64>,
    /// Grains in the binary message after the header: 3n positions, n speeds, n classes.
    pub n: usize,
}

/// Events broadcast to every listener.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
#[schema(as = WsEvent)]
pub enum Event {
    /// A slip started (its class is known at its end).
    SlipStart { t: f64 },
    /// The slip that started at `t_start` passed the failure thresholds at `t`: a failure
    /// is under way.
    FailureStart { t_start: f64, t: f64 },
    /// A slip ended (its `class` says failure or micro-slip).
    SlipEnd { slip: Slip },
    /// A spectrum finished.
    SpectrumDone { id: u64, spectrum: Arc<Spectrum> },
    /// Started, paused, reset, restored, perturbation changed…
    State { what: String, t: f64 },
    /// Something went wrong (the worker goes on).
    Error { message: String },
    /// A copy of the resonance scan finished.
    ScanProgress { id: u64, done: usize, total: usize },
    /// The resonance scan ended: its result, or why not.
    ScanEnded {
        status: Box<crate::lab::jobs::scan::ScanStatus>,
    },
    /// The knocked copy has been followed this long [time units] (every 2).
    KnockProgress {
        id: u64,
        followed: f64,
        horizon: f64,
    },
    /// The knock ended: its ring and fit, or why not.
    KnockEnded {
        status: Box<crate::lab::jobs::knock::KnockStatus>,
    },
    /// The twin faults have been followed this long [time units] (every half second).
    TwinsProgress {
        id: u64,
        followed: f64,
        horizon: f64,
    },
    /// The twin faults ended: their result, or why not (their signals are in
    /// `GET /api/twins`).
    TwinsEnded {
        status: Box<crate::lab::jobs::twins::TwinsStatus>,
    },
    /// The mode's computation entered a phase (`elapsed_s` wall-clock seconds since it
    /// started).
    ModeProgress {
        id: u64,
        phase: crate::measure::acoustics::modes::ModesPhase,
        elapsed_s: f64,
    },
    /// The mode's computation ended: the mode's shape, or why not.
    ModeEnded {
        status: Box<crate::lab::jobs::mode::ModeStatus>,
    },
}

/// The spectra along the run (`GET /api/spectra/along`): the paper's Fig. 1 panels.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = SpectraAlong)]
pub struct AlongSeries {
    /// Bin width dω [rad/time].
    pub bin_width: f64,
    /// The paper's bins j (ω_j = j dω).
    #[schema(min_items = 3, max_items = 3)]
    pub bins: [usize; 3],
    /// The modal bin of ω* over the series.
    pub modal_bin: usize,
    /// Spectra skipped because the previous one still ran.
    pub skipped: u64,
    /// One point per finished spectrum, in order.
    pub points: Vec<AlongPoint>,
}

/// One finished spectrum of the series along the run.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct AlongPoint {
    /// Replica start time [time].
    pub t: f64,
    /// Its ω* and ω_AF [rad/time].
    #[schema(nullable)]
    pub omega_star: f64,
    pub omega_af: f64,
    /// Ĉ at j = 20, 28, 36, at the bin of its ω_AF and at the modal ω*.
    pub c_hat: Row<5, true>,
}

/// Every error of `/api/`: what went wrong, in words.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = Error)]
pub struct ErrorBody {
    /// What went wrong and, where it helps, what to send instead.
    pub error: String,
}

/// `POST /api/spectrum` accepted: the spectrum's id, its replica's start and window.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct SpectrumStarted {
    /// Its id (the `spectrum_done` event and the frames' `spectrum_id` carry it).
    pub id: u64,
    /// The replica's start time [time units].
    pub t: f64,
    /// The window T_w [time units].
    pub window: f64,
    /// Its budget.
    pub budget: crate::lab::jobs::budget::JobBudget,
}

/// `GET /api/clock`: the latest published frame's time, step, number and run state.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct Clock {
    /// Simulation time of the frame [time units].
    pub t: f64,
    /// Its step.
    pub step: u64,
    /// Its number (the frames' `seq`).
    pub seq: u64,
    /// Running or paused.
    pub running: bool,
}

impl Clock {
    pub(crate) fn of(f: &Frame) -> Self {
        Self {
            t: f.t,
            step: f.step,
            seq: f.seq,
            running: f.running,
        }
    }
}

/// One shipped preset (`GET /api/presets`; `POST /api/reset {"preset": name}` starts from it).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct PresetInfo {
    /// Its name.
    pub name: String,
    /// What it shows.
    pub summary: String,
    /// The model's slip rate of either class in the oscillations study [per 1 000 time
    /// units], if measured.
    #[schema(required = true)]
    pub slips_per_1000: Option<f64>,
    /// Its failures' rate from the shipped state [per 1 000 time units] (docs/model.md), if
    /// measured.
    #[schema(required = true)]
    pub failures_per_1000: Option<f64>,
}

impl PresetInfo {
    /// Every shipped preset.
    pub(crate) fn all() -> Vec<Self> {
        crate::engine::io::shipped::PRESETS
            .iter()
            .map(|p| Self {
                name: p.name.into(),
                summary: p.summary.into(),
                slips_per_1000: p.slips_per_1000,
                failures_per_1000: p.failures_per_1000,
            })
            .collect()
    }
}

/// `GET /api/geometry`: what the page draws that does not move with the grains.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Geometry {
    /// Periodic box lengths [d].
    pub lx: f64,
    pub ly: f64,
    /// Grains.
    pub n_grains: usize,
    /// Each grain's radius [d].
    pub grain_radii: Vec<f64>,
    /// The plates' spheres' radius [d].
    pub plate_radius: f64,
    /// The bottom plate's spheres, x y z [d].
    #[schema(inline)]
    pub bottom: Vec<Row<3>>,
    /// The top plate's spheres relative to its centre, x y z [d].
    #[schema(inline)]
    pub top_offsets: Vec<Row<3>>,
    /// The bottom plate's back face height [d].
    pub bottom_face_z: f64,
    /// The top plate's back face above its centre [d].
    pub top_face_offset: f64,
}

impl Geometry {
    pub(crate) fn of(w: &World) -> Self {
        let p = &w.particles;
        let xyz = |k: usize| Row([p.pos[k].x, p.pos[k].y, p.pos[k].z]);
        Self {
            lx: w.bx.lx,
            ly: w.bx.ly,
            n_grains: w.n_grains,
            grain_radii: p.radius[..w.n_grains].to_vec(),
            plate_radius: p.radius.get(w.n_grains).copied().unwrap_or(0.5),
            bottom: w.bottom_spheres().map(xyz).collect(),
            top_offsets: w.top.offsets.iter().map(|o| Row([o.x, o.y, o.z])).collect(),
            bottom_face_z: w.bottom.face_z,
            top_face_offset: w.top.face_offset,
        }
    }
}

/// `GET /api/history`: plate samples from index `from`, and σ(t) of the backbone as
/// [t, σ] at the frames published within their span (the latest 20 000 frames of the run).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct History {
    /// Index of the first sample in the run's history.
    pub from: usize,
    /// Samples every 0.1 time units.
    pub samples: Vec<PlateSample>,
    /// [t [time units], σ [deg²]] pairs (σ null where undefined; the schema admits null in
    /// either place).
    #[schema(inline)]
    pub sigma: Vec<Row<2, true>>,
}

/// A file's bytes as they are (`application/octet-stream`): a state file or a recording.
#[derive(utoipa::ToSchema)]
#[schema(value_type = String, format = Binary)]
pub struct FileBytes(pub Vec<u8>);
