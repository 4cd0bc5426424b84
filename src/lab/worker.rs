//! The simulation worker: one OS thread that owns the `World` (no mutex around it) and talks
//! to the rest of the program only through channels:
//!
//! - commands in: `mpsc` of [`Envelope`]s, each with a `oneshot` reply;
//! - the latest frame out: `watch` (slow readers skip frames);
//! - events out: `broadcast` (slips, spectra, errors, state changes; readers handle `Lagged`).
//!
//! While running it advances the world in chunks of one sampling interval (0.1 time units),
//! feeds the slip detector, the rattler classifier and the recorder, and publishes a frame at
//! most 30 times per wall-clock second. Replica spectra run on copies on a separate thread and
//! report back through the command channel, so they never pause the simulation.

use crate::engine::config::{Config, PerturbationForm, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::{state_io, World};
use crate::lab::recorder::Recorder;
use crate::measure::angles::{angle_stats, AngleStats};
use crate::measure::plate::PlateSample;
use crate::measure::rattlers::{class_stats, ClassStats, RattlerClassifier, RattlerRule};
use crate::measure::slips::{Slip, SlipDetector, SlipEvent, SlipThresholds};
use crate::measure::spectrum::{replica_spectrum_unless, Spectrum, SpectrumOptions};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// Sampling interval of the plate signals [time].
pub const SAMPLE_EVERY: f64 = 0.1;
/// Largest frame rate [1/s].
pub const MAX_FPS: f64 = 30.0;
/// Longest kept plate history (samples).
pub const MAX_HISTORY: usize = 2_000_000;
/// Samples per rattler-classification window (5 time units).
pub const CLASS_WINDOW: u32 = 50;
/// Completed slips listed in the state (the latest; all of them are events and recorded).
pub const STATE_SLIPS: usize = 50;
/// Largest preparation the lab runs, in grain-steps (grains × steps of the three stages):
/// the default preparation of 1 100 grains is 1.1 × 10⁸ (about 15 s on one core).
pub const MAX_PREPARATION_GRAIN_STEPS: f64 = 2e9;
/// Spectra computed at once.
pub const MAX_SPECTRA_RUNNING: usize = 2;

/// Why a command was refused or failed (the server maps each kind to its HTTP status).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// The request itself is wrong (a value out of range, a state file refused).
    BadInput,
    /// The request is fine but conflicts with what is going on (two spectra running, nothing
    /// to cancel, a preparation already running).
    Conflict,
    /// Handling the command failed inside the program; the worker goes on.
    Internal,
    /// The worker is gone.
    Stopped,
}

/// An error answered to a command: its kind and a message naming the field.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandError {
    /// What sort of error.
    pub kind: ErrorKind,
    /// What is wrong.
    pub error: String,
}

impl CommandError {
    /// A bad-input error.
    pub fn bad(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::BadInput,
            error: msg.into(),
        }
    }
    fn conflict(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Conflict,
            error: msg.into(),
        }
    }
    fn internal(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Internal,
            error: msg.into(),
        }
    }
    fn stopped(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Stopped,
            error: msg.into(),
        }
    }
}

/// A perturbation request (`POST /api/perturb`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbRequest {
    /// Relative amplitude A in [0, 0.2].
    pub amplitude: f64,
    /// Angular frequency [rad/time]; default ω_AF from the current Lz.
    #[serde(default)]
    pub omega: Option<f64>,
    /// Form (default compressive).
    #[serde(default)]
    pub form: Option<PerturbationForm>,
}

/// A reset request (`POST /api/reset`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Prepare a new state with this seed (takes ~30 s of simulation) instead of restoring
    /// the start state.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Configuration to prepare with, or (without seed) to apply to the start state.
    #[serde(default)]
    pub config: Option<Config>,
}

/// What the worker can be asked.
#[derive(Debug)]
pub enum Command {
    /// Report the state.
    State,
    /// Run.
    Start,
    /// Pause.
    Pause,
    /// Back to the start state (optionally reconfigured), or a new preparation started beside
    /// the running simulation (with a seed).
    Reset(Box<ResetRequest>),
    /// Stop the preparation in progress (the current world stays).
    CancelPreparation,
    /// Switch the perturbation on or change it.
    Perturb(PerturbRequest),
    /// Switch the perturbation off.
    StopPerturb,
    /// The full state, in the CLI's format.
    Snapshot,
    /// Replace the state (validated first).
    Restore(Vec<u8>),
    /// Compute a replica spectrum at the current time.
    Spectrum(SpectrumOptions),
    /// Stop the spectra in progress.
    CancelSpectra,
    /// Latest spectrum.
    LatestSpectrum,
    /// Plate history since sample index.
    History { since: usize, max: usize },
    /// Simulation speed: `None` as fast as possible, or time units per wall second.
    Speed(Option<f64>),
    /// Fixed geometry for drawing: box, radii, bottom spheres, top-plate offsets.
    Geometry,
    /// Flush the recording and report its path.
    FlushRecording,
    /// Stop the worker (finalises the recording).
    Shutdown,
    /// A replica finished (`Ok(None)`: cancelled) (internal).
    SpectrumDone(u64, Result<Option<Box<Spectrum>>, String>),
    /// A preparation finished (`Ok(None)`: cancelled) (internal).
    Prepared(Result<Option<Box<World>>, String>),
}

/// Replies.
#[derive(Debug)]
pub enum Reply {
    /// The state.
    State(Box<StateInfo>),
    /// A preparation was started; the state shows its progress.
    Preparing(Box<StateInfo>),
    /// Snapshot bytes.
    Snapshot(Vec<u8>),
    /// A spectrum job was accepted.
    SpectrumStarted { id: u64, t: f64 },
    /// The latest spectrum, if any.
    Spectrum(Option<Arc<Spectrum>>),
    /// Plate history.
    History {
        from: usize,
        samples: Vec<PlateSample>,
    },
    /// The recording file (flushed).
    Recording(Option<std::path::PathBuf>),
    /// Geometry (JSON).
    Geometry(serde_json::Value),
    /// Done.
    Ok,
}

/// A command with its reply channel.
pub struct Envelope {
    /// The command.
    pub command: Command,
    /// Where the answer goes.
    pub reply: Option<oneshot::Sender<Result<Reply, CommandError>>>,
}

/// Perturbation as reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
    fn of(w: &World) -> Self {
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
#[derive(Debug, Clone, Serialize)]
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
    /// Last completed slip.
    pub last_slip: Option<Slip>,
    /// Start of the slip in progress.
    pub slip_in_progress_since: Option<f64>,
    /// Completed slips since the start (or the last reset/restore).
    pub slip_count: usize,
    /// The latest completed slips, at most [`STATE_SLIPS`], oldest first.
    pub slips: Vec<Slip>,
    /// The preparation running beside the simulation, if any.
    pub preparation: Option<PreparationInfo>,
    /// Recording path, if recording.
    pub recording: Option<String>,
    /// Speed limit [time units per second], if any.
    pub real_time_factor: Option<f64>,
    /// Measured speed [time units per wall second].
    pub sim_rate: f64,
    /// Spectrum jobs running.
    pub spectra_running: usize,
    /// Summary of the configuration.
    pub config: ConfigSummary,
    /// Backbone/rattler statistics of the last window.
    pub classes: Option<ClassStats>,
}

/// A preparation in progress (`POST /api/reset {"seed": …}`).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PreparationInfo {
    /// Seed being prepared.
    pub seed: u64,
    /// Steps done of all three stages.
    pub steps_done: u64,
    /// Steps of all three stages.
    pub steps_total: u64,
}

struct Preparation {
    seed: u64,
    steps_total: u64,
    steps_done: Arc<std::sync::atomic::AtomicU64>,
    cancel: Arc<std::sync::atomic::AtomicBool>,
}

/// The configuration fields a user looks at first.
#[derive(Debug, Clone, Serialize)]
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
    fn of(w: &World) -> Self {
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

/// One published frame: what the UI draws.
#[derive(Debug, Clone, Serialize)]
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
    /// Perturbation state.
    pub perturbation: PerturbationInfo,
    /// ω_AF [rad/time].
    pub omega_af: f64,
    /// Slip in progress.
    pub slipping: bool,
    /// P(θ) and σ of the backbone grains now.
    pub angles: AngleStats,
    /// Top-plate centre [d] and its back-face height; bottom face height.
    pub top_plate: [f64; 3],
    /// Grain positions (x, y, z wrapped), 3 per grain [d].
    #[serde(skip)]
    pub positions: Vec<f32>,
    /// Grain speeds [d/time].
    #[serde(skip)]
    pub speeds: Vec<f32>,
    /// Grain classes: 0 backbone, 1 rattler.
    #[serde(skip)]
    pub classes: Vec<u8>,
    /// Id of the latest finished spectrum (0: none yet).
    pub spectrum_id: u64,
    /// Measured speed [time units per wall second].
    pub sim_rate: f64,
    /// Speed limit [time units per wall second], if any.
    pub real_time_factor: Option<f64>,
}

/// Events broadcast to every listener.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// A slip started.
    SlipStart { t: f64 },
    /// A slip ended.
    SlipEnd { slip: Slip },
    /// A spectrum finished.
    SpectrumDone { id: u64, spectrum: Arc<Spectrum> },
    /// Started, paused, reset, restored, perturbation changed…
    State { what: String, t: f64 },
    /// Something went wrong (the worker goes on).
    Error { message: String },
}

/// Handles to a running worker.
#[derive(Clone)]
pub struct WorkerHandle {
    /// Commands in.
    pub commands: mpsc::Sender<Envelope>,
    /// Latest frame.
    pub frames: watch::Receiver<Arc<Frame>>,
    /// Events.
    pub events: broadcast::Sender<Event>,
}

impl WorkerHandle {
    /// Send a command and wait for its reply.
    pub async fn ask(&self, command: Command) -> Result<Reply, CommandError> {
        let (tx, rx) = oneshot::channel();
        self.commands
            .send(Envelope {
                command,
                reply: Some(tx),
            })
            .await
            .map_err(|_| CommandError::stopped("the simulation worker has stopped"))?;
        rx.await
            .map_err(|_| CommandError::stopped("the simulation worker stopped before answering"))?
    }
}

/// Options of the worker.
pub struct WorkerOptions {
    /// Rayon threads for the simulation (None: all cores).
    pub threads: Option<usize>,
    /// Start running immediately.
    pub start_running: bool,
    /// Recorder, if recording.
    pub recorder: Option<Recorder>,
}

/// Start the worker thread on a world. Returns the handle and the thread's join handle (which
/// returns once `Shutdown` was handled or every command sender is gone).
pub fn spawn(
    world: World,
    opts: WorkerOptions,
) -> std::io::Result<(WorkerHandle, std::thread::JoinHandle<()>)> {
    let (cmd_tx, cmd_rx) = mpsc::channel(256);
    let (ev_tx, _) = broadcast::channel(256);
    let mut state = Worker::new(world, opts.recorder, cmd_tx.clone(), ev_tx.clone());
    state.running = opts.start_running;
    state.threads = opts.threads;
    let first = Arc::new(state.frame(Vec::new()));
    let (frame_tx, frame_rx) = watch::channel(first);
    let threads = opts.threads;
    let join = std::thread::Builder::new()
        .name("fault-lab-worker".into())
        .spawn(move || {
            let pool = match threads {
                Some(n) => rayon::ThreadPoolBuilder::new().num_threads(n).build(),
                None => rayon::ThreadPoolBuilder::new().build(),
            };
            match pool {
                Ok(pool) => pool.install(|| state.run(cmd_rx, frame_tx)),
                Err(e) => {
                    let _ = state.events.send(Event::Error {
                        message: format!("cannot start the thread pool: {e}"),
                    });
                    state.run(cmd_rx, frame_tx)
                }
            }
        })?;
    Ok((
        WorkerHandle {
            commands: cmd_tx,
            frames: frame_rx,
            events: ev_tx,
        },
        join,
    ))
}

struct Worker {
    world: World,
    start_state: Vec<u8>,
    running: bool,
    slips: SlipDetector,
    classes: RattlerClassifier,
    rattlers: Vec<bool>,
    class_stats: Option<ClassStats>,
    history: Vec<PlateSample>,
    last_frame_sample: usize,
    seq: u64,
    recorder: Option<Recorder>,
    commands: mpsc::Sender<Envelope>,
    events: broadcast::Sender<Event>,
    real_time_factor: Option<f64>,
    sim_rate: f64,
    spectrum_id: u64,
    spectrum_done_id: u64,
    spectra_running: Vec<(u64, Arc<std::sync::atomic::AtomicBool>)>,
    latest_spectrum: Option<Arc<Spectrum>>,
    preparation: Option<Preparation>,
    threads: Option<usize>,
    shutdown: bool,
}

impl Worker {
    fn new(
        world: World,
        recorder: Option<Recorder>,
        commands: mpsc::Sender<Envelope>,
        events: broadcast::Sender<Event>,
    ) -> Self {
        let n = world.n_grains;
        let start_state = state_io::to_bytes(&world);
        let slips = SlipDetector::new(SlipThresholds::new(
            &world.config.slips,
            world.config.drive.velocity,
        ));
        let mut w = Self {
            history: vec![PlateSample::of(&world)],
            world,
            start_state,
            running: false,
            slips,
            classes: RattlerClassifier::new(n, RattlerRule::default()),
            rattlers: vec![false; n],
            class_stats: None,
            last_frame_sample: 0,
            seq: 0,
            recorder,
            commands,
            events,
            real_time_factor: None,
            sim_rate: 0.0,
            spectrum_id: 0,
            spectrum_done_id: 0,
            spectra_running: Vec::new(),
            latest_spectrum: None,
            preparation: None,
            threads: None,
            shutdown: false,
        };
        w.classes.push(&w.world);
        if let Some(r) = &mut w.recorder {
            r.log_static_geometry(&w.world);
            r.log_text(w.world.time(), w.world.step, "session start");
        }
        w
    }

    fn reset_tracking(&mut self) {
        let w = &self.world;
        self.slips = SlipDetector::new(SlipThresholds::new(
            &w.config.slips,
            w.config.drive.velocity,
        ));
        self.classes = RattlerClassifier::new(w.n_grains, RattlerRule::default());
        self.rattlers = vec![false; w.n_grains];
        self.class_stats = None;
        self.history = vec![PlateSample::of(w)];
        self.last_frame_sample = 0;
        self.classes.push(&self.world);
        if let Some(r) = &mut self.recorder {
            r.log_static_geometry(&self.world);
        }
    }

    fn run(&mut self, mut rx: mpsc::Receiver<Envelope>, frames: watch::Sender<Arc<Frame>>) {
        let dt = self.world.dt();
        let chunk = ((SAMPLE_EVERY / dt).round() as u64).max(1);
        let mut last_frame = Instant::now();
        let mut rate_clock = Instant::now();
        let mut rate_sim = 0.0;
        let mut paced_since: Option<(Instant, f64)> = None;
        loop {
            if self.running {
                while let Ok(env) = rx.try_recv() {
                    self.handle(env, &frames);
                }
            } else {
                match rx.blocking_recv() {
                    Some(env) => self.handle(env, &frames),
                    None => break,
                }
                paced_since = None;
            }
            if self.shutdown {
                break;
            }
            if !self.running {
                continue;
            }
            let stepped =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.world.step_n(chunk)));
            if let Err(panic) = stepped {
                self.recover_from_panic(panic.as_ref(), &frames);
                continue;
            }
            rate_sim += chunk as f64 * dt;
            self.after_sample();
            let el = rate_clock.elapsed().as_secs_f64();
            if el > 0.5 {
                self.sim_rate = rate_sim / el;
                rate_clock = Instant::now();
                rate_sim = 0.0;
            }
            if let Some(rtf) = self.real_time_factor {
                let (t0, s0) = *paced_since.get_or_insert((Instant::now(), self.world.time()));
                let ahead = (self.world.time() - s0) / rtf - t0.elapsed().as_secs_f64();
                if ahead > 0.0 {
                    std::thread::sleep(Duration::from_secs_f64(ahead.min(0.5)));
                }
            } else {
                paced_since = None;
            }
            if last_frame.elapsed().as_secs_f64() >= 1.0 / MAX_FPS {
                last_frame = Instant::now();
                self.publish(&frames);
            }
        }
        self.publish(&frames);
        if let Some(r) = &mut self.recorder {
            r.log_text(self.world.time(), self.world.step, "session end");
            r.finish();
        }
    }

    /// A panic inside the simulation step must not kill the worker silently: report it, go
    /// back to the start state (the world may be half-updated) and pause.
    fn recover_from_panic(
        &mut self,
        panic: &(dyn std::any::Any + Send),
        frames: &watch::Sender<Arc<Frame>>,
    ) {
        let what = panic_message(panic);
        let msg = format!("the simulation step failed ({what}); back to the start state, paused");
        match state_io::from_bytes(&self.start_state) {
            Ok(w) => self.world = w,
            Err(e) => {
                let _ = self.events.send(Event::Error {
                    message: format!("{msg}; start state unusable: {e}"),
                });
            }
        }
        self.running = false;
        self.reset_tracking();
        let _ = self.events.send(Event::Error {
            message: msg.clone(),
        });
        if let Some(r) = &mut self.recorder {
            r.log_text(self.world.time(), self.world.step, &msg);
        }
        self.publish(frames);
    }

    fn after_sample(&mut self) {
        let s = PlateSample::of(&self.world);
        if !s.x_top.is_finite() || !s.kinetic_energy.is_finite() {
            self.running = false;
            let msg = format!(
                "the simulation diverged at t = {:.3}; paused (reset or restore a snapshot)",
                s.t
            );
            let _ = self.events.send(Event::Error {
                message: msg.clone(),
            });
            if let Some(r) = &mut self.recorder {
                r.log_text(s.t, self.world.step, &msg);
            }
            return;
        }
        if self.history.len() < MAX_HISTORY {
            self.history.push(s);
        }
        if let Some(ev) = self
            .slips
            .push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff)
        {
            let (event, text) = match ev {
                SlipEvent::Started { t } => {
                    (Event::SlipStart { t }, format!("slip start t = {t:.2}"))
                }
                SlipEvent::Ended(slip) => (
                    Event::SlipEnd { slip },
                    format!(
                        "slip end t = {:.2}: Δx = {:.3} d, Δμ = {:.4}, {:.1} time units",
                        slip.t_end, slip.dx, slip.d_mu, slip.duration
                    ),
                ),
            };
            let _ = self.events.send(event);
            if let Some(r) = &mut self.recorder {
                r.log_text(s.t, self.world.step, &text);
            }
        }
        self.classes.push(&self.world);
        if self.classes.samples() >= CLASS_WINDOW {
            self.rattlers = self.classes.rattlers();
            self.class_stats = Some(class_stats(&self.world, &self.rattlers));
            self.classes.reset();
        }
        if let Some(r) = &mut self.recorder {
            r.log_sample(&self.world, &s, &self.rattlers);
        }
    }

    /// A new world in place of the current one: paused, tracking restarted, announced.
    fn replace_world(&mut self, w: World, what: &str, frames: &watch::Sender<Arc<Frame>>) {
        self.world = w;
        self.running = false;
        self.reset_tracking();
        self.note(what);
        self.publish(frames);
    }

    /// Prepare a new state from `cfg` on its own thread, beside the running simulation; it
    /// reports back with [`Command::Prepared`] (also when it fails or is cancelled).
    fn start_preparation(&mut self, cfg: Config) -> Result<(), CommandError> {
        if self.preparation.is_some() {
            return Err(CommandError::conflict(
                "a preparation is already running; cancel it first (DELETE /api/reset)",
            ));
        }
        cfg.validate()
            .map_err(|e| CommandError::bad(e.to_string()))?;
        let steps_total = crate::engine::prepare::preparation_steps(&cfg);
        let grain_steps = steps_total as f64 * cfg.system.n_grains as f64;
        if grain_steps > MAX_PREPARATION_GRAIN_STEPS {
            return Err(CommandError::bad(format!(
                "preparation: {} grains × {steps_total} steps = {grain_steps:.2e} grain-steps, \
                 more than the lab's budget of {MAX_PREPARATION_GRAIN_STEPS:.0e} \
                 (shorten preparation.*_time or prepare with `fault-lab prepare`)",
                cfg.system.n_grains
            )));
        }
        let steps_done = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (done, stop, tx, threads) = (
            steps_done.clone(),
            cancel.clone(),
            self.commands.clone(),
            self.threads,
        );
        let seed = cfg.seed;
        std::thread::Builder::new()
            .name(format!("prepare-{seed}"))
            .spawn(move || {
                // always reports back, with the world, the cancellation or the failure
                let run = std::panic::AssertUnwindSafe(|| {
                    let mut before = 0;
                    let mut stage = None;
                    let progress = |s, d, _| {
                        if stage != Some(s) {
                            stage = Some(s);
                            before = done.load(std::sync::atomic::Ordering::Relaxed);
                        }
                        done.store(before + d, std::sync::atomic::Ordering::Relaxed);
                    };
                    let prepare = || crate::engine::prepare::prepare_unless(&cfg, progress, &stop);
                    let pool = match threads {
                        Some(n) => rayon::ThreadPoolBuilder::new().num_threads(n).build(),
                        None => rayon::ThreadPoolBuilder::new().build(),
                    };
                    match pool {
                        Ok(p) => p.install(prepare),
                        Err(_) => prepare(),
                    }
                });
                let result = match std::panic::catch_unwind(run) {
                    Ok(Ok(w)) => Ok(w.map(Box::new)),
                    Ok(Err(e)) => Err(format!("preparation of seed {seed} refused: {e}")),
                    Err(p) => Err(format!(
                        "preparation of seed {seed} failed: {}",
                        panic_message(p.as_ref())
                    )),
                };
                let _ = tx.blocking_send(Envelope {
                    command: Command::Prepared(result),
                    reply: None,
                });
            })
            .map_err(|e| CommandError::internal(format!("cannot start the preparation: {e}")))?;
        self.preparation = Some(Preparation {
            seed,
            steps_total,
            steps_done,
            cancel,
        });
        self.note(&format!("preparing seed {seed}: {steps_total} steps"));
        Ok(())
    }

    fn angles(&self) -> AngleStats {
        let p = &self.world.particles;
        angle_stats(
            (0..self.world.n_grains)
                .filter(|&i| !self.rattlers[i])
                .map(|i| &p.vel[i]),
            18,
        )
    }

    fn frame(&mut self, recent: Vec<PlateSample>) -> Frame {
        let w = &self.world;
        let p = &w.particles;
        let mut positions = Vec::with_capacity(3 * w.n_grains);
        let mut speeds = Vec::with_capacity(w.n_grains);
        for i in 0..w.n_grains {
            positions.extend([p.pos[i].x as f32, p.pos[i].y as f32, p.pos[i].z as f32]);
            speeds.push(p.vel[i].norm() as f32);
        }
        self.seq += 1;
        Frame {
            seq: self.seq,
            running: self.running,
            t: w.time(),
            step: w.step,
            plate: *self.history.last().unwrap_or(&PlateSample::of(w)),
            recent_from: self.last_frame_sample,
            recent,
            perturbation: PerturbationInfo::of(w),
            omega_af: w.omega_af(),
            slipping: self.slips.in_slip(),
            angles: self.angles(),
            top_plate: [w.top.pos.x, w.top.pos.y, w.top.pos.z],
            positions,
            speeds,
            classes: self.rattlers.iter().map(|&r| r as u8).collect(),
            spectrum_id: self.spectrum_done_id,
            sim_rate: if self.running { self.sim_rate } else { 0.0 },
            real_time_factor: self.real_time_factor,
        }
    }

    fn publish(&mut self, frames: &watch::Sender<Arc<Frame>>) {
        let from = self.last_frame_sample.min(self.history.len());
        let recent = self.history[from..].to_vec();
        let f = self.frame(recent);
        self.last_frame_sample = self.history.len();
        let _ = frames.send(Arc::new(f));
    }

    fn info(&self) -> StateInfo {
        let w = &self.world;
        let omega_af = w.omega_af();
        StateInfo {
            running: self.running,
            t: w.time(),
            step: w.step,
            plate: PlateSample::of(w),
            perturbation: PerturbationInfo::of(w),
            omega_af,
            omega_af_over_pi: omega_af / std::f64::consts::PI,
            last_slip: self.slips.slips.last().copied(),
            slip_in_progress_since: self.slips.open_since(),
            slip_count: self.slips.slips.len(),
            slips: self.slips.slips[self.slips.slips.len().saturating_sub(STATE_SLIPS)..].to_vec(),
            preparation: self.preparation.as_ref().map(|p| PreparationInfo {
                seed: p.seed,
                steps_done: p.steps_done.load(std::sync::atomic::Ordering::Relaxed),
                steps_total: p.steps_total,
            }),
            recording: self
                .recorder
                .as_ref()
                .map(|r| r.path().display().to_string()),
            real_time_factor: self.real_time_factor,
            sim_rate: if self.running { self.sim_rate } else { 0.0 },
            spectra_running: self.spectra_running.len(),
            config: ConfigSummary::of(w),
            classes: self.class_stats,
        }
    }

    fn note(&mut self, what: &str) {
        let t = self.world.time();
        let _ = self.events.send(Event::State {
            what: what.to_string(),
            t,
        });
        if let Some(r) = &mut self.recorder {
            r.log_text(t, self.world.step, what);
        }
    }

    /// Execute one command; a panic inside it is answered as an internal error and reported,
    /// and the worker goes on with the world as the command left it (every command checks its
    /// input before it changes the world).
    fn handle(&mut self, env: Envelope, frames: &watch::Sender<Arc<Frame>>) {
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.execute(env.command, frames)
        }))
        .unwrap_or_else(|panic| {
            let message = format!("the command failed: {}", panic_message(panic.as_ref()));
            let _ = self.events.send(Event::Error {
                message: message.clone(),
            });
            Err(CommandError::internal(message))
        });
        if let Some(tx) = env.reply {
            let _ = tx.send(result);
        }
    }

    fn execute(
        &mut self,
        command: Command,
        frames: &watch::Sender<Arc<Frame>>,
    ) -> Result<Reply, CommandError> {
        let state = |w: &Self| Ok(Reply::State(Box::new(w.info())));
        match command {
            Command::State => state(self),
            Command::Start => {
                if !self.running {
                    self.running = true;
                    self.note("start");
                }
                state(self)
            }
            Command::Pause => {
                if self.running {
                    self.running = false;
                    self.note("pause");
                    self.publish(frames);
                }
                state(self)
            }
            Command::Reset(req) => match (req.seed, req.config) {
                (Some(seed), cfg) => {
                    let mut cfg = cfg.unwrap_or_else(|| self.world.config.clone());
                    cfg.seed = seed;
                    self.start_preparation(cfg)?;
                    Ok(Reply::Preparing(Box::new(self.info())))
                }
                (None, cfg) => {
                    let mut w = state_io::from_bytes(&self.start_state).map_err(|e| {
                        CommandError::internal(format!("start state unusable: {e}"))
                    })?;
                    if let Some(cfg) = cfg {
                        w.apply_config(cfg)
                            .map_err(|e| CommandError::bad(e.to_string()))?;
                    }
                    self.replace_world(w, "reset", frames);
                    state(self)
                }
            },
            Command::CancelPreparation => match &self.preparation {
                Some(p) => {
                    p.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    state(self)
                }
                None => Err(CommandError::conflict("no preparation is running")),
            },
            Command::Prepared(result) => {
                let seed = self.preparation.take().map(|p| p.seed).unwrap_or_default();
                match result {
                    Ok(Some(w)) => {
                        self.start_state = state_io::to_bytes(&w);
                        self.replace_world(*w, &format!("reset: prepared seed {seed}"), frames);
                    }
                    Ok(None) => self.note(&format!("preparation of seed {seed} cancelled")),
                    Err(message) => {
                        self.note(&message);
                        let _ = self.events.send(Event::Error { message });
                    }
                }
                Ok(Reply::Ok)
            }
            Command::Perturb(req) => {
                if !(req.amplitude.is_finite()
                    && (0.0..=MAX_PERTURBATION_AMPLITUDE).contains(&req.amplitude))
                {
                    return Err(CommandError::bad(format!(
                        "amplitude must be a number in [0, {MAX_PERTURBATION_AMPLITUDE}] (got {})",
                        req.amplitude
                    )));
                }
                let omega = req.omega.unwrap_or_else(|| self.world.omega_af());
                if !(omega.is_finite() && omega > 0.0 && omega <= 100.0) {
                    return Err(CommandError::bad(format!(
                        "omega must be a number in (0, 100] rad/time (got {omega})"
                    )));
                }
                let form = req.form.unwrap_or_default();
                self.world
                    .perturbation
                    .set(form, req.amplitude, omega)
                    .map_err(CommandError::bad)?;
                let text = format!(
                    "perturbation {form}: A = {:.3}, ω = {:.4} ({:.3}π)",
                    req.amplitude,
                    omega,
                    omega / std::f64::consts::PI
                );
                self.note(&text);
                state(self)
            }
            Command::StopPerturb => {
                self.world.perturbation.switch_off();
                self.note("perturbation off");
                state(self)
            }
            Command::Snapshot => Ok(Reply::Snapshot(state_io::to_bytes(&self.world))),
            Command::Restore(bytes) => {
                let w = state_io::from_bytes(&bytes)
                    .map_err(|e| CommandError::bad(format!("snapshot refused: {e}")))?;
                self.replace_world(w, "snapshot restored", frames);
                state(self)
            }
            Command::Spectrum(opts) => {
                opts.validate().map_err(CommandError::bad)?;
                if self.spectra_running.len() >= MAX_SPECTRA_RUNNING {
                    return Err(CommandError::conflict(format!(
                        "{MAX_SPECTRA_RUNNING} spectra are already running; wait for one to \
                         finish or cancel them (DELETE /api/spectrum)"
                    )));
                }
                self.spectrum_id += 1;
                let id = self.spectrum_id;
                let copy = self.world.clone();
                let tx = self.commands.clone();
                let t = copy.time();
                let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
                let stop = cancel.clone();
                let spawned = std::thread::Builder::new()
                    .name(format!("replica-{id}"))
                    .spawn(move || {
                        // the replica always reports back, with its spectrum or its failure,
                        // so the count of running spectra cannot stay up
                        let run = std::panic::AssertUnwindSafe(|| {
                            let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build();
                            match pool {
                                Ok(p) => p.install(|| {
                                    replica_spectrum_unless(&copy, &opts, |_, _| {}, &stop)
                                }),
                                Err(_) => replica_spectrum_unless(&copy, &opts, |_, _| {}, &stop),
                            }
                        });
                        let result = std::panic::catch_unwind(run)
                            .map(|s| s.map(Box::new))
                            .map_err(|p| {
                                format!(
                                    "replica spectrum {id} failed: {}",
                                    panic_message(p.as_ref())
                                )
                            });
                        let _ = tx.blocking_send(Envelope {
                            command: Command::SpectrumDone(id, result),
                            reply: None,
                        });
                    });
                if let Err(e) = spawned {
                    return Err(CommandError::internal(format!(
                        "cannot start the replica: {e}"
                    )));
                }
                self.spectra_running.push((id, cancel));
                Ok(Reply::SpectrumStarted { id, t })
            }
            Command::CancelSpectra => {
                if self.spectra_running.is_empty() {
                    return Err(CommandError::conflict("no spectrum is running"));
                }
                for (_, c) in &self.spectra_running {
                    c.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                state(self)
            }
            Command::SpectrumDone(id, result) => {
                self.spectra_running.retain(|(k, _)| *k != id);
                let s: Arc<Spectrum> = match result {
                    Ok(Some(s)) => Arc::from(s),
                    Ok(None) => {
                        self.note(&format!("spectrum {id} cancelled"));
                        return Ok(Reply::Ok);
                    }
                    Err(message) => {
                        self.note(&message);
                        let _ = self.events.send(Event::Error { message });
                        return Ok(Reply::Ok);
                    }
                };
                if let Some(r) = &mut self.recorder {
                    r.log_spectrum(&s, self.world.step);
                }
                self.latest_spectrum = Some(s.clone());
                self.spectrum_done_id = self.spectrum_done_id.max(id);
                let _ = self.events.send(Event::SpectrumDone { id, spectrum: s });
                Ok(Reply::Ok)
            }
            Command::LatestSpectrum => Ok(Reply::Spectrum(self.latest_spectrum.clone())),
            Command::History { since, max } => {
                let from = since.min(self.history.len());
                let to = (from + max).min(self.history.len());
                Ok(Reply::History {
                    from,
                    samples: self.history[from..to].to_vec(),
                })
            }
            Command::Speed(rtf) => {
                if let Some(r) = rtf {
                    if !(r.is_finite() && r > 0.0 && r <= 1e4) {
                        return Err(CommandError::bad(format!(
                            "real_time_factor must be in (0, 10000] time units per second, or null (got {r})"
                        )));
                    }
                }
                self.real_time_factor = rtf;
                state(self)
            }
            Command::Geometry => {
                let w = &self.world;
                let p = &w.particles;
                let xyz = |k: usize| [p.pos[k].x, p.pos[k].y, p.pos[k].z];
                Ok(Reply::Geometry(serde_json::json!({
                    "lx": w.bx.lx,
                    "ly": w.bx.ly,
                    "n_grains": w.n_grains,
                    "grain_radii": &p.radius[..w.n_grains],
                    "plate_radius": p.radius.get(w.n_grains).copied().unwrap_or(0.5),
                    "bottom": w.bottom_spheres().map(xyz).collect::<Vec<_>>(),
                    "top_offsets": w.top.offsets.iter().map(|o| [o.x, o.y, o.z]).collect::<Vec<_>>(),
                    "bottom_face_z": w.bottom.face_z,
                    "top_face_offset": w.top.face_offset,
                })))
            }
            Command::FlushRecording => {
                let path = match &mut self.recorder {
                    Some(r) => {
                        r.flush();
                        Some(r.path().to_path_buf())
                    }
                    None => None,
                };
                Ok(Reply::Recording(path))
            }
            Command::Shutdown => {
                self.shutdown = true;
                self.running = false;
                Ok(Reply::Ok)
            }
        }
    }
}

/// The message of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}
