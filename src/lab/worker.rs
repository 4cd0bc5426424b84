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

use crate::engine::state::config::{Config, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::{io::state_io, Stepper, World};
use crate::lab::api::{
    AlongPoint, AlongSeries, CommandError, ConfigSummary, Event, Frame, PerturbRequest,
    PerturbationInfo, PreparationInfo, ResetRequest, SeismogramSample, StateInfo,
};
use crate::lab::knock::{KnockRequest, KnockResult, KnockStatus, LabKnock};
use crate::lab::mode::{LabMode, ModeRequest, ModeResult, ModeStatus};
use crate::lab::recorder::Recorder;
use crate::lab::scan::{LabScan, ScanRequest, ScanStatus};
use crate::lab::song::{LiveSong, SongView};
use crate::lab::twins::{TwinsProgress, TwinsRequest};
use crate::measure::angles::AngleStats;
use crate::measure::plate::PlateSample;
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::scan::ScanResult;
use crate::measure::slips::{Slip, SlipEvent};
use crate::measure::spectrum::{replica_spectrum_unless, Spectrum, SpectrumOptions};
use crate::measure::trigger::CopyOutcome;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// Sampling interval of the plate signals [time].
pub use crate::measure::probe::SAMPLE_EVERY;
/// Largest frame rate [1/s].
pub(crate) const MAX_FPS: f64 = 30.0;
/// Interval of the lab's seismogram (both plates' normal forces, in the frames and the
/// recording) [time units]; the stepping pauses for a sample this often (a multiple of dt,
/// else every sample interval of the plate).
pub const SEISMOGRAM_EVERY: f64 = 0.01;
/// Most seismogram samples waiting for the next frame (the latest kept): 50 time units.
pub const MAX_SEISMOGRAM_BACKLOG: usize = 5_000;
/// σ(t) points kept for a page that opens mid-run (one per published frame; at 30 frames a
/// second, the last 11 minutes).
pub(crate) const MAX_SIGMA_HISTORY: usize = 20_000;
/// What a scan running when a reset or a restore starts a new run ends with.
pub const SCAN_DROPPED: &str = "a new run (a reset or a restore) dropped the scan of the old one";
/// Longest kept plate history (samples).
pub(crate) const MAX_HISTORY: usize = 2_000_000;
/// What the worker measures at each sample: plate, slips and the grains' classes.
const PROBE: ProbeOptions = ProbeOptions {
    classes: true,
    sigma_every: None,
};
/// Completed slips listed in the state (the latest; all of them are events and recorded).
pub const STATE_SLIPS: usize = 50;
/// Largest preparation the lab runs, in grain-steps (grains × steps of the three stages):
/// the default preparation of 1 100 grains is 1.1 × 10⁸ (about 15 s on one core).
pub(crate) const MAX_PREPARATION_GRAIN_STEPS: f64 = 2e9;
/// Slowest real-time factor [time units per wall second]: a plate sample (0.1 time units)
/// every ten seconds; slower, the worker would sleep between steps longer than it answers.
pub(crate) const MIN_REAL_TIME_FACTOR: f64 = 0.01;
/// Spectra computed at once.
pub(crate) const MAX_SPECTRA_RUNNING: usize = 2;
/// Shortest and longest interval of the spectra along the run [time].
pub(crate) const MIN_AUTO_EVERY: f64 = 1.0;
pub(crate) const MAX_AUTO_EVERY: f64 = 1000.0;
/// Finished spectra kept for the series along the run (161 bins of f32 each: 3 MB).
pub(crate) const MAX_ALONG: usize = 5000;

/// What the series along the run keeps of one finished spectrum.
struct AlongSpectrum {
    t: f64,
    omega_star: f64,
    omega_af: f64,
    bin_width: f64,
    star_bin: usize,
    af_bin: usize,
    c_hat: Vec<f32>,
}

impl AlongSpectrum {
    fn of(s: &Spectrum) -> Self {
        let dw = s.omega.get(1).copied().unwrap_or(1.0);
        Self {
            t: s.t,
            omega_star: s.omega_star,
            omega_af: s.omega_af,
            bin_width: dw,
            star_bin: (s.omega_star / dw).round() as usize,
            af_bin: (s.omega_af / dw).round() as usize,
            c_hat: s.c_hat.iter().map(|&c| c as f32).collect(),
        }
    }

    /// Ĉ of bin j (NaN beyond the reported bins).
    fn at(&self, j: usize) -> f64 {
        self.c_hat.get(j).map_or(f64::NAN, |&c| c as f64)
    }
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
    /// Replace the state (validated first): the `.flstate` bytes and what they are (the event
    /// says "`what` restored").
    Restore(Vec<u8>, String),
    /// Compute a replica spectrum at the current time.
    Spectrum(SpectrumOptions),
    /// Stop the spectra in progress.
    CancelSpectra,
    /// Latest spectrum.
    LatestSpectrum,
    /// Spectra along the run every so much simulated time, or off.
    AutoSpectra(Option<f64>),
    /// The series of the finished spectra along the run.
    Along,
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
    /// Start a resonance scan on a copy of the world (one at a time).
    Scan(Box<ScanRequest>),
    /// Cancel the running scan.
    CancelScan,
    /// The scan's status (the running one, or the last one).
    ScanStatus,
    /// A scan finished (`Ok(None)`: cancelled) (internal).
    ScanDone(u64, Result<Option<Box<ScanResult>>, String>),
    /// Knock a copy of the world and fit its ring (one at a time).
    Knock(Box<KnockRequest>),
    /// Cancel the running knock.
    CancelKnock,
    /// The knock's status (the running one, or the last one).
    KnockStatus,
    /// A knock finished (`Ok(None)`: cancelled) (internal).
    KnockDone(u64, Result<Option<Box<KnockResult>>, String>),
    /// The live spectrogram's windows after a time [time units].
    Song { since: f64 },
    /// Compute the normal modes of a copy of the world and keep one mode's shape (one at a
    /// time).
    Mode(ModeRequest),
    /// Cancel the mode's computation (effective when its eigensolve returns).
    CancelMode,
    /// The mode's status (the running one, or the last one).
    ModeStatus,
    /// A mode's computation finished (`Ok(None)`: cancelled) (internal).
    ModeDone(u64, Result<Option<Box<ModeResult>>, String>),
    /// Fork the world into twin faults, shaken and left alone (one run at a time).
    Twins(Box<TwinsRequest>),
    /// Cancel the running twins.
    CancelTwins,
    /// The twins' status (the running ones, or the last ones).
    TwinsStatus,
    /// A piece of the twins' signals (internal).
    TwinsProgress(u64, Box<TwinsProgress>),
    /// The twins finished (`Ok(None)`: cancelled) (internal).
    TwinsDone(u64, Result<Option<Vec<CopyOutcome>>, String>),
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
    /// The spectra along the run.
    Along(AlongSeries),
    /// Plate history.
    History {
        from: usize,
        samples: Vec<PlateSample>,
        /// σ of the backbone [deg²] at the frames published within the samples' span, as
        /// `[t, σ]`.
        sigma: Vec<[f64; 2]>,
    },
    /// The recording file (flushed).
    Recording(Option<std::path::PathBuf>),
    /// Geometry (JSON).
    Geometry(Box<crate::lab::api::Geometry>),
    /// A resonance scan's status (`None`: no scan yet).
    Scan(Option<Box<ScanStatus>>),
    /// A knock's status (`None`: no knock yet).
    Knock(Option<Box<KnockStatus>>),
    /// The mode's status (`None`: none computed yet).
    Mode(Option<Box<ModeStatus>>),
    /// The twins' status (`None`: none forked yet).
    Twins(Option<Box<crate::lab::twins::TwinsStatus>>),
    /// The live spectrogram.
    Song(Box<SongView>),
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

struct Preparation {
    seed: u64,
    steps_total: u64,
    steps_done: Arc<std::sync::atomic::AtomicU64>,
    cancel: Arc<std::sync::atomic::AtomicBool>,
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
    /// Threads stepping the live world and a preparation (see [`Stepper::new`]).
    pub threads: usize,
    /// Start running immediately.
    pub start_running: bool,
    /// Recorder, if recording.
    pub recorder: Option<Recorder>,
    /// The preset the world is, if it is one (shown in the state and the recording).
    pub preset: Option<String>,
}

/// The name of the preset whose model `w` has, if one is (the state's `preset_model`).
fn model_of(w: &World) -> Option<String> {
    crate::engine::io::shipped::preset_of_model(&w.config).map(|p| p.name.to_string())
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
    state.stepper = Stepper::new(opts.threads);
    state.preset = opts.preset;
    state.preset_model = model_of(&state.world);
    if let (Some(r), Some(p)) = (
        &mut state.recorder,
        state
            .preset
            .as_deref()
            .and_then(|n| crate::engine::io::shipped::preset(n).ok()),
    ) {
        r.log_preset(p.name, p.summary);
    }
    let first = Arc::new(state.frame(Vec::new()));
    let (frame_tx, frame_rx) = watch::channel(first);
    let join = std::thread::Builder::new()
        .name("fault-lab-worker".into())
        .spawn(move || state.run(cmd_rx, frame_tx))?;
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
    probe: Probe,
    history: Vec<PlateSample>,
    last_frame_sample: usize,
    /// σ(t) of the backbone at each published frame since the run started, the latest
    /// [`MAX_SIGMA_HISTORY`] as `[t, σ]` (for a page that opens or reloads mid-run).
    sigma_history: std::collections::VecDeque<[f64; 2]>,
    /// Seismogram samples since the last frame.
    seismogram: std::collections::VecDeque<SeismogramSample>,
    seq: u64,
    recorder: Option<Recorder>,
    commands: mpsc::Sender<Envelope>,
    events: broadcast::Sender<Event>,
    real_time_factor: Option<f64>,
    sim_rate: f64,
    spectrum_id: u64,
    spectrum_done_id: u64,
    spectra_running: Vec<(u64, Arc<std::sync::atomic::AtomicBool>)>,
    /// The first spectrum id of this run: a replica of an earlier run that reports back
    /// later is dropped, not shown as this run's.
    run_first_spectrum: u64,
    latest_spectrum: Option<Arc<Spectrum>>,
    preparation: Option<Preparation>,
    /// Threads stepping the live world (and a preparation).
    threads: usize,
    /// What steps the live world (on `threads` threads).
    stepper: Stepper,
    /// Spectra along the run: every this much simulated time, if on.
    auto_every: Option<f64>,
    next_auto: f64,
    auto_running: Option<u64>,
    auto_skipped: u64,
    along: Vec<AlongSpectrum>,
    preset: Option<String>,
    /// The preset whose model (configuration, the seed aside) the world has: `preset` after a
    /// reset to one, the matching preset after a restore, none for another model.
    preset_model: Option<String>,
    /// The resonance scan running, or the last one of this run.
    scan: Option<LabScan>,
    /// Scans started so far (their ids; a new run drops the last scan, never its id).
    scans_started: u64,
    /// The knock running, or the last one.
    knock: Option<LabKnock>,
    /// ω_ring of the latest knock of this run that found a ring [rad/time].
    knocked_ring: Option<f64>,
    /// The mode being computed, or the last one.
    mode: Option<LabMode>,
    /// Runs started so far (a reset or a restore starts one).
    run: u64,
    /// The twin faults running, or the last ones.
    twins: Option<crate::lab::twins::LabTwins>,
    /// The response meter at the perturbation's ω.
    meter: crate::lab::meter::Meter,
    /// The seismogram's last 50 time units and its spectrogram.
    song: LiveSong,
    shutdown: bool,
}

impl Worker {
    fn new(
        world: World,
        recorder: Option<Recorder>,
        commands: mpsc::Sender<Envelope>,
        events: broadcast::Sender<Event>,
    ) -> Self {
        let start_state = state_io::to_bytes(&world);
        let mut w = Self {
            history: vec![PlateSample::of(&world)],
            probe: Probe::new(&world, PROBE),
            world,
            start_state,
            running: false,
            last_frame_sample: 0,
            sigma_history: std::collections::VecDeque::new(),
            seismogram: std::collections::VecDeque::new(),
            seq: 0,
            recorder,
            commands,
            events,
            real_time_factor: None,
            sim_rate: 0.0,
            spectrum_id: 0,
            spectrum_done_id: 0,
            spectra_running: Vec::new(),
            run_first_spectrum: 1,
            latest_spectrum: None,
            preparation: None,
            threads: 1,
            stepper: Stepper::new(1),
            auto_every: None,
            next_auto: 0.0,
            auto_running: None,
            auto_skipped: 0,
            along: Vec::new(),
            preset: None,
            preset_model: None,
            scan: None,
            scans_started: 0,
            knock: None,
            knocked_ring: None,
            mode: None,
            run: 0,
            song: LiveSong::new(SEISMOGRAM_EVERY),
            meter: crate::lab::meter::Meter::new(SEISMOGRAM_EVERY),
            twins: None,
            shutdown: false,
        };
        // the start state counts in the first classification window (it has no plate
        // sample: the slips start with the first step)
        w.probe.add_contacts(&w.world);
        if let Some(r) = &mut w.recorder {
            r.log_static_geometry(&w.world);
            r.log_text(w.world.time(), w.world.step, "session start");
            r.log_checkpoint(&w.world);
        }
        w
    }

    fn reset_tracking(&mut self) {
        let w = &self.world;
        self.probe = Probe::new(w, PROBE);
        self.meter.clear();
        // the series along the run, the latest spectrum and the resonance scan belong to
        // the run they came from: a replica or a scan still running on a copy of the old
        // state is cancelled, and one that reports back later is dropped
        self.along.clear();
        self.latest_spectrum = None;
        for (_, cancel) in &self.spectra_running {
            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        self.run_first_spectrum = self.spectrum_id + 1;
        // the cancelled replicas count against the lab's budget until they report back (they
        // still hold a core for the moment they take to see the cancel)
        if let Some(s) = self.scan.take() {
            s.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            // say so: a client holding the scan sees it end, not vanish
            let mut status = s.status();
            if status.running {
                status.running = false;
                status.ended = Some(SCAN_DROPPED.into());
                let _ = self.events.send(Event::ScanEnded {
                    status: Box::new(status),
                });
            }
        }
        self.auto_skipped = 0;
        self.next_auto = w.time();
        self.history = vec![PlateSample::of(w)];
        self.last_frame_sample = 0;
        self.sigma_history.clear();
        self.seismogram.clear();
        self.song.clear();
        // a ring measured on another run says nothing of this one
        self.knocked_ring = None;
        self.run += 1;
        self.probe.add_contacts(&self.world);
        if let Some(r) = &mut self.recorder {
            r.log_static_geometry(&self.world);
            r.log_checkpoint(&self.world);
        }
    }

    fn run(&mut self, mut rx: mpsc::Receiver<Envelope>, frames: watch::Sender<Arc<Frame>>) {
        let dt = self.world.dt();
        let chunk = ((SAMPLE_EVERY / dt).round() as u64).max(1);
        // the seismogram's steps: a divisor of the plate's (the trajectory does not depend on
        // how the steps are grouped)
        let seis_steps = match ((SEISMOGRAM_EVERY / dt).round() as u64).max(1) {
            s if chunk.is_multiple_of(s) => s,
            _ => chunk,
        };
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
            let mut samples = Vec::new();
            let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.stepper
                    .step_n_observed(&mut self.world, chunk, seis_steps, |w| {
                        samples.push((w.step, SeismogramSample::of(w)))
                    })
            }));
            for (step, s) in samples {
                self.seismogram_sample(step, s);
            }
            if let Err(panic) = stepped {
                self.recover_from_panic(panic.as_ref(), &frames);
                continue;
            }
            rate_sim += chunk as f64 * dt;
            self.after_sample();
            self.maybe_auto_spectrum();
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
        self.preset_model = model_of(&self.world);
        self.reset_tracking();
        let _ = self.events.send(Event::Error {
            message: msg.clone(),
        });
        // a new run, as a reset is: pages start again from it
        self.note("reset: recovered from a failed step");
        if let Some(r) = &mut self.recorder {
            r.log_text(self.world.time(), self.world.step, &msg);
        }
        self.publish(frames);
    }

    /// A seismogram sample of the live world: kept for the next frame and recorded.
    fn seismogram_sample(&mut self, step: u64, s: SeismogramSample) {
        if self.seismogram.len() == MAX_SEISMOGRAM_BACKLOG {
            self.seismogram.pop_front();
        }
        self.seismogram.push_back(s);
        self.meter.push(&self.world, s.t, s.bottom_normal);
        let load = self.world.pressure() * self.world.bx.lx * self.world.bx.ly;
        let ring = self.song_ring().map(|r| r.0);
        let d_omega = self.song.d_omega();
        let driven = self
            .world
            .perturbation
            .is_active()
            .then_some(self.world.perturbation.omega);
        let window = self.song.push(s.t, s.bottom_normal, ring, load, driven);
        if let Some(r) = &mut self.recorder {
            r.log_seismogram(step, &s);
            if let Some(w) = window {
                // at the window's centre, half a window back
                let back = ((s.t - w.t) / self.world.dt()).round().max(0.0) as u64;
                r.log_song_window(w, d_omega, step.saturating_sub(back));
            }
        }
    }

    /// The ω_ring the live song is taken around: the latest knock's, else the preset's.
    fn song_ring(&self) -> Option<(f64, &'static str)> {
        self.knocked_ring
            .map(|w| (w, "knock"))
            .or_else(|| self.measured_ring().map(|r| (r.omega, "preset")))
    }

    /// Knock a copy of the current state on its own thread (beside the running simulation);
    /// it reports back with [`Command::KnockDone`] whatever happens to it, and its progress
    /// as events.
    fn start_knock(&mut self, req: KnockRequest) -> Result<Reply, CommandError> {
        if self.knock.as_ref().is_some_and(|k| k.status.running) {
            return Err(CommandError::conflict(
                "a knock is already ringing; wait for it or cancel it (DELETE /api/knock)",
            ));
        }
        let opts = req.options(self.world.dt())?;
        let id = self.knock.as_ref().map_or(0, |k| k.status.id) + 1;
        let mut copy = self.world.clone();
        // the forcing is not the fault's ring: a perturbed world's copy is knocked with its
        // perturbation off (its pressure steps back to p₀ with the knock)
        let perturbation_removed = copy.perturbation.is_active().then(|| {
            let factor = copy.perturbation.factor();
            copy.perturbation = crate::engine::state::plates::Perturbation::off(
                copy.perturbation.omega,
                copy.perturbation.ramp_time,
            );
            let p0 = copy.pressure();
            copy.set_pressure(p0);
            factor
        });
        let slipping = self.slipping_now();
        let load = self.world.pressure() * self.world.bx.lx * self.world.bx.ly;
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let followed = Arc::new(std::sync::atomic::AtomicU64::new(0f64.to_bits()));
        let (stop, count, events) = (cancel.clone(), followed.clone(), self.events.clone());
        let horizon = opts.horizon;
        let work = move || {
            let mut told = 0.0;
            let mut progress = |t: f64| {
                count.store(t.to_bits(), std::sync::atomic::Ordering::Relaxed);
                if t - told >= 2.0 - 1e-9 {
                    told = t;
                    let _ = events.send(Event::KnockProgress {
                        id,
                        followed: t,
                        horizon,
                    });
                }
            };
            match crate::measure::acoustics::ringdown::ring_state_observed(
                &copy,
                &opts,
                &stop,
                &mut progress,
            ) {
                Ok(r) => Ok(Some(Box::new(KnockResult::of(
                    &r,
                    &opts,
                    load,
                    slipping,
                    perturbation_removed,
                )))),
                Err(_) if stop.load(std::sync::atomic::Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        };
        let report = move |r: Result<Result<Option<Box<KnockResult>>, String>, String>| {
            Command::KnockDone(id, r.and_then(|x| x))
        };
        spawn_reporting(format!("knock-{id}"), self.commands.clone(), work, report)
            .map_err(|e| CommandError::internal(format!("cannot start the knock: {e}")))?;
        let status = KnockStatus {
            id,
            running: true,
            followed: 0.0,
            horizon,
            started_at: self.world.time(),
            request: req,
            result: None,
            ended: None,
            current_run: true,
        };
        self.knock = Some(LabKnock {
            status: status.clone(),
            cancel,
            followed,
            run: self.run,
        });
        self.note(&format!(
            "knock {id} started ({}, followed for {horizon} time units)",
            status.request.knock().label()
        ));
        Ok(Reply::Knock(Some(Box::new(status))))
    }

    /// In a slip now: as the slip detector sees the run, or by the plate's own speed (a state
    /// restored or reset mid-slip, which the detector has not watched yet).
    fn slipping_now(&self) -> bool {
        let threshold = crate::measure::slips::SlipThresholds::new(
            &self.world.config.slips,
            self.world.drive.velocity,
        )
        .start;
        self.probe.slips().in_slip() || self.world.top.vel.x.abs() > threshold
    }

    /// Fork the world into twin faults on a thread of their own (see `lab::twins`); they
    /// report back with [`Command::TwinsDone`] whatever happens, their signals as they go.
    /// Refused while a slip is under way: the twins time the next failure from a stuck fault.
    fn start_twins(&mut self, req: TwinsRequest) -> Result<Reply, CommandError> {
        if self.twins.as_ref().is_some_and(|t| t.status.running) {
            return Err(CommandError::conflict(
                "twin faults are already running; wait for them or cancel them (DELETE /api/twins)",
            ));
        }
        let live = &self.world.perturbation;
        let omega = req.omega.unwrap_or_else(|| {
            if live.is_active() {
                live.omega
            } else {
                self.song_ring()
                    .map_or_else(|| self.world.omega_af(), |r| r.0)
            }
        });
        let (specs, limits) = req.copies(omega)?;
        // a fork mid-slip times the tail of that slip, which the copies' detectors (started
        // at the fork) class by its rest alone: the twins start from a stuck state
        if self.slipping_now() {
            return Err(CommandError::conflict(
                "a slip is under way (a failure or a micro-slip): twin faults time the next failure from a stuck fault; ask again in a stick phase (no FAILURE or slipping label)",
            ));
        }
        let id = self.twins.as_ref().map_or(0, |t| t.status.id) + 1;
        let mut copy = self.world.clone();
        // the copies start unperturbed whatever the live fault does: the shaken one gets
        // only its own perturbation
        if copy.perturbation.is_active() {
            copy.perturbation = crate::engine::state::plates::Perturbation::off(
                copy.perturbation.omega,
                copy.perturbation.ramp_time,
            );
            let p0 = copy.pressure();
            copy.set_pressure(p0);
        }
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (stop, tx) = (cancel.clone(), self.commands.clone());
        let (run_specs, run_limits) = (specs.clone(), limits);
        let work = move || {
            crate::lab::twins::run(&copy, &run_specs, &run_limits, &stop, 0.5, |p| {
                let _ = tx.blocking_send(Envelope {
                    command: Command::TwinsProgress(id, Box::new(p)),
                    reply: None,
                });
            })
        };
        let report = move |r: Result<Result<Option<Vec<CopyOutcome>>, String>, String>| {
            Command::TwinsDone(id, r.and_then(|x| x))
        };
        spawn_reporting(format!("twins-{id}"), self.commands.clone(), work, report)
            .map_err(|e| CommandError::internal(format!("cannot start the twins: {e}")))?;
        let status = crate::lab::twins::TwinsStatus {
            id,
            running: true,
            followed: 0.0,
            horizon: limits.cap,
            started_at: self.world.time(),
            request: req,
            omega,
            series: crate::lab::twins::series_names(&specs),
            result: None,
            current_run: true,
            ended: None,
        };
        self.twins = Some(crate::lab::twins::LabTwins {
            status: status.clone(),
            cancel,
            run: self.run,
        });
        self.note(&format!(
            "twin faults {id} forked at t = {:.1}: shaken at ω = {:.3}π, A = {}, and left alone, with {} null twins",
            status.started_at,
            omega / std::f64::consts::PI,
            status.request.amplitude,
            status.request.null_twins
        ));
        Ok(Reply::Twins(Some(Box::new(status))))
    }

    fn twins_done(
        &mut self,
        id: u64,
        result: Result<Option<Vec<CopyOutcome>>, String>,
    ) -> Result<Reply, CommandError> {
        let run = self.run;
        let Some(twins) = self.twins.as_mut().filter(|t| t.status.id == id) else {
            return Ok(Reply::Ok);
        };
        twins.finish(result);
        let status = twins.status(run);
        let text = match (&status.result, &status.ended) {
            (Some(r), _) => format!("twin faults {id}: {}", r.text),
            (None, Some(e)) => format!("twin faults {id}: {e}"),
            (None, None) => format!("twin faults {id} ended"),
        };
        if let Some(rec) = &mut self.recorder {
            rec.log_twins(&status, self.world.dt());
        }
        // the event says how they ended; the signals are in GET /api/twins
        let mut brief = status;
        brief.series.iter_mut().for_each(|s| {
            s.t.clear();
            s.x.clear();
            s.mu.clear();
        });
        let _ = self.events.send(Event::TwinsEnded {
            status: Box::new(brief),
        });
        self.note(&text);
        Ok(Reply::Ok)
    }

    fn knock_done(
        &mut self,
        id: u64,
        result: Result<Option<Box<KnockResult>>, String>,
    ) -> Result<Reply, CommandError> {
        let Some(knock) = self.knock.as_mut().filter(|k| k.status.id == id) else {
            return Ok(Reply::Ok);
        };
        let mut status = knock.status(self.run);
        status.running = false;
        status.followed = status.horizon;
        let pi = std::f64::consts::PI;
        let text = match result {
            Ok(Some(r)) => {
                let removed = r.perturbation_removed.map_or(String::new(), |_| {
                    " (a copy with the perturbation switched off at the knock)".into()
                });
                let text = match (r.omega_ring, r.q) {
                    (Some(w), q) if r.clean => format!(
                        "knock {id} rang at ω_ring = {:.3}π (Q = {}); Eq. (1)'s ω_AF = {:.3}π{}{removed}",
                        w / pi,
                        q.map_or("∞".into(), |q| format!("{q:.1}")),
                        r.omega_af / pi,
                        if r.slipping {
                            " (the state was slipping: the ring is the slip's)"
                        } else {
                            ""
                        }
                    ),
                    (Some(w), _) => format!(
                        "knock {id}: no clean ring (the fit's strongest mode at {:.3}π leaves {:.0} % of the signal unexplained{}){removed}; ω_ring is unchanged",
                        w / pi,
                        100.0 * r.residual,
                        if r.gamma.is_some_and(|g| g <= 0.0) {
                            ", and it does not decay"
                        } else {
                            ""
                        }
                    ),
                    (None, _) => format!("knock {id}: no ring above 0.15π found{removed}"),
                };
                // a knock of an earlier run (reset or restored since) says nothing of this
                // one, and only a clean ring stands for the fault's
                if r.omega_ring.is_some() && r.clean && knock.run == self.run {
                    self.knocked_ring = r.omega_ring;
                    if let (Some(rec), Some(w)) = (&mut self.recorder, r.omega_ring) {
                        rec.log_omega_ring(&format!(
                            "ω_ring = {w:.4} rad/time, measured by knock {id} of the session at t = {:.2}",
                            r.t
                        ));
                    }
                }
                if let Some(rec) = &mut self.recorder {
                    let (now, step) = (self.world.time(), self.world.step);
                    rec.log_knock(&r, r.t, step_at(now, step, r.t, self.world.dt()), now);
                }
                status.result = Some(Arc::from(r));
                text
            }
            Ok(None) => {
                status.ended = Some(crate::lab::knock::KNOCK_CANCELLED.into());
                status.followed = 0.0;
                format!("knock {id} cancelled")
            }
            Err(e) => {
                status.ended = Some(e.clone());
                let _ = self.events.send(Event::Error {
                    message: format!("knock {id} failed: {e}"),
                });
                format!("knock {id} failed: {e}")
            }
        };
        knock.status = status.clone();
        let _ = self.events.send(Event::KnockEnded {
            status: Box::new(status),
        });
        self.note(&text);
        Ok(Reply::Ok)
    }

    /// Compute the modes of a copy of the current state on its own thread (beside the running
    /// simulation); it reports back with [`Command::ModeDone`] whatever happens to it, and
    /// its phases as events.
    fn start_mode(&mut self, req: ModeRequest) -> Result<Reply, CommandError> {
        crate::lab::mode::refuse_while_running(self.mode.as_ref())?;
        let id = self.mode.as_ref().map_or(0, |m| m.status.id) + 1;
        let events = self.events.clone();
        let started = Instant::now();
        let report = move |phase| {
            let _ = events.send(Event::ModeProgress {
                id,
                phase,
                elapsed_s: started.elapsed().as_secs_f64(),
            });
        };
        let (job, work) = crate::lab::mode::mode_job(id, req, &self.world, self.run, report);
        let done = move |r: Result<Result<Option<Box<ModeResult>>, String>, String>| {
            Command::ModeDone(id, r.and_then(|x| x))
        };
        spawn_reporting(format!("mode-{id}"), self.commands.clone(), work, done)
            .map_err(|e| CommandError::internal(format!("cannot start the mode: {e}")))?;
        let status = job.status(self.run);
        self.mode = Some(job);
        self.note(&format!(
            "mode {id}: computing the normal modes of the state at t = {:.2}",
            status.started_at
        ));
        Ok(Reply::Mode(Some(Box::new(status))))
    }

    fn mode_done(
        &mut self,
        id: u64,
        result: Result<Option<Box<ModeResult>>, String>,
    ) -> Result<Reply, CommandError> {
        let run = self.run;
        let Some(job) = self.mode.as_mut().filter(|m| m.status.id == id) else {
            return Ok(Reply::Ok);
        };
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
            Err(e) => {
                let _ = self.events.send(Event::Error {
                    message: format!("mode {id} failed: {e}"),
                });
                format!("mode {id} failed: {e}")
            }
        };
        let result = result.map(|r| r.map(Arc::from));
        if let (Ok(Some(r)), Some(rec)) = (&result, &mut self.recorder) {
            if job.run == run {
                let (now, step) = (self.world.time(), self.world.step);
                rec.log_mode(r, r.t, step_at(now, step, r.t, self.world.dt()), now);
            }
        }
        job.finish(result);
        let status = job.status(run);
        let _ = self.events.send(Event::ModeEnded {
            status: Box::new(status),
        });
        self.note(&text);
        Ok(Reply::Ok)
    }

    fn after_sample(&mut self) {
        let o = match self.probe.observe(&self.world) {
            Ok(o) => o,
            Err(e) => {
                self.running = false;
                let t = self.world.time();
                let msg = format!("{e}; paused (reset or restore a snapshot)");
                let _ = self.events.send(Event::Error {
                    message: msg.clone(),
                });
                if let Some(r) = &mut self.recorder {
                    r.log_text(t, self.world.step, &msg);
                }
                return;
            }
        };
        let s = o.sample;
        if self.history.len() < MAX_HISTORY {
            self.history.push(s);
        }
        if let Some(ev) = o.slip {
            let (event, text) = match ev {
                SlipEvent::Started { t } => {
                    (Event::SlipStart { t }, format!("slip start t = {t:.2}"))
                }
                SlipEvent::Failing { t_start, t } => (
                    Event::FailureStart { t_start, t },
                    format!("failure under way at t = {t:.2} (the slip from t = {t_start:.2})"),
                ),
                SlipEvent::Ended(slip) => (
                    Event::SlipEnd { slip },
                    format!(
                        "{} end t = {:.2}: Δx = {:.3} d, Δμ = {:.4}, {:.1} time units",
                        if slip.is_failure() {
                            "failure"
                        } else {
                            "micro-slip"
                        },
                        slip.t_end,
                        slip.dx,
                        slip.d_mu,
                        slip.duration
                    ),
                ),
            };
            let _ = self.events.send(event);
            if let Some(r) = &mut self.recorder {
                r.log_text(s.t, self.world.step, &text);
            }
        }
        if let Some(r) = &mut self.recorder {
            r.log_sample(&self.world, &s, self.probe.rattlers());
            r.maybe_checkpoint(&self.world);
        }
    }

    /// Start a resonance scan on a copy of the current state, on its own thread (one copy
    /// after the other, beside the running simulation); it reports back with
    /// [`Command::ScanDone`] whatever happens to it, and its progress as events.
    fn start_scan(&mut self, req: ScanRequest) -> Result<Reply, CommandError> {
        if self.scan.as_ref().is_some_and(|s| s.status.running) {
            return Err(CommandError::conflict(
                "a resonance scan is already running; wait for it or cancel it (DELETE /api/scan)",
            ));
        }
        let opts = req.options()?;
        self.scans_started += 1;
        let id = self.scans_started;
        let mut copy = self.world.clone();
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let done = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let (stop, count, events) = (cancel.clone(), done.clone(), self.events.clone());
        let work = move || {
            let progress = |d: usize, total: usize| {
                count.store(d, std::sync::atomic::Ordering::Relaxed);
                let _ = events.send(Event::ScanProgress { id, done: d, total });
            };
            match crate::measure::scan::scan(&mut copy, &opts, progress, &stop) {
                Ok(r) => Ok(Some(Box::new(r))),
                Err(_) if stop.load(std::sync::atomic::Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        };
        let report = move |r: Result<Result<Option<Box<ScanResult>>, String>, String>| {
            Command::ScanDone(id, r.and_then(|x| x))
        };
        spawn_reporting(format!("scan-{id}"), self.commands.clone(), work, report)
            .map_err(|e| CommandError::internal(format!("cannot start the scan: {e}")))?;
        let status = ScanStatus {
            id,
            running: true,
            done: 0,
            total: req.copies(),
            started_at: self.world.time(),
            request: req,
            result: None,
            ended: None,
        };
        self.scan = Some(LabScan {
            status: status.clone(),
            cancel,
            done,
        });
        self.note(&format!(
            "resonance scan {id} started ({} copies)",
            status.total
        ));
        Ok(Reply::Scan(Some(Box::new(status))))
    }

    fn scan_done(
        &mut self,
        id: u64,
        result: Result<Option<Box<ScanResult>>, String>,
    ) -> Result<Reply, CommandError> {
        let ring = self.song_ring().map(|(w, _)| w);
        let Some(scan) = self.scan.as_mut().filter(|s| s.status.id == id) else {
            return Ok(Reply::Ok);
        };
        let mut status = scan.status();
        status.running = false;
        let text = match result {
            Ok(Some(mut r)) => {
                r.omega_ring = ring;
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
                if let Some(rec) = &mut self.recorder {
                    let (now, step) = (self.world.time(), self.world.step);
                    let from = status.started_at;
                    rec.log_scan(&r, from, step_at(now, step, from, self.world.dt()), now);
                }
                status.result = Some(Arc::from(r));
                text
            }
            Ok(None) => {
                status.ended = Some(crate::measure::scan::CANCELLED.into());
                format!("resonance scan {id} cancelled")
            }
            Err(e) => {
                status.ended = Some(e.clone());
                let _ = self.events.send(Event::Error {
                    message: format!("resonance scan {id} failed: {e}"),
                });
                format!("resonance scan {id} failed: {e}")
            }
        };
        scan.status = status.clone();
        let _ = self.events.send(Event::ScanEnded {
            status: Box::new(status),
        });
        self.note(&text);
        Ok(Reply::Ok)
    }

    /// Start a replica spectrum of the current state on its own thread; it reports back with
    /// [`Command::SpectrumDone`] whatever happens to it. `auto`: one of the spectra along the
    /// run.
    fn start_spectrum(
        &mut self,
        opts: SpectrumOptions,
        auto: bool,
    ) -> Result<(u64, f64), CommandError> {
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
        // replicas run side by side, one thread each
        let work = move || replica_spectrum_unless(&copy, &opts, |_, _| {}, &stop);
        let report = move |r: Result<Option<Spectrum>, String>| {
            Command::SpectrumDone(
                id,
                r.map(|s| s.map(Box::new))
                    .map_err(|why| format!("replica spectrum {id} failed: {why}")),
            )
        };
        spawn_reporting(format!("replica-{id}"), tx, work, report)
            .map_err(|e| CommandError::internal(format!("cannot start the replica: {e}")))?;
        self.spectra_running.push((id, cancel));
        if auto {
            self.auto_running = Some(id);
        }
        Ok((id, t))
    }

    /// The spectra along the run, when due: one every `auto_every` of simulated time, skipped
    /// (and counted) while the previous one still runs, never queued.
    fn maybe_auto_spectrum(&mut self) {
        let Some(every) = self.auto_every else {
            return;
        };
        let t = self.world.time();
        if t + 1e-9 < self.next_auto {
            return;
        }
        self.next_auto = t + every;
        if self.auto_running.is_some() || self.spectra_running.len() >= MAX_SPECTRA_RUNNING {
            self.auto_skipped += 1;
            return;
        }
        if let Err(e) = self.start_spectrum(SpectrumOptions::default(), true) {
            let _ = self.events.send(Event::Error { message: e.error });
        }
    }

    /// Ĉ(t, ω_j) of the finished spectra at the paper's j = 20, 28, 36, at each replica's ω_AF
    /// and at the modal ω* of them all.
    fn along_series(&self) -> AlongSeries {
        let mut count = std::collections::BTreeMap::new();
        for a in &self.along {
            *count.entry(a.star_bin).or_insert(0usize) += 1;
        }
        let modal = count.into_iter().max_by_key(|e| e.1).map_or(28, |e| e.0);
        AlongSeries {
            bin_width: self.along.first().map_or(0.0, |a| a.bin_width),
            bins: [20, 28, 36],
            modal_bin: modal,
            skipped: self.auto_skipped,
            points: self
                .along
                .iter()
                .map(|a| AlongPoint {
                    t: a.t,
                    omega_star: a.omega_star,
                    omega_af: a.omega_af,
                    c_hat: [a.at(20), a.at(28), a.at(36), a.at(a.af_bin), a.at(modal)],
                })
                .collect(),
        }
    }

    /// A new world in place of the current one: paused, tracking restarted, announced.
    fn replace_world(&mut self, w: World, what: &str, frames: &watch::Sender<Arc<Frame>>) {
        self.world = w;
        self.preset_model = model_of(&self.world);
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
        let steps_total = crate::engine::state::prepare::preparation_steps(&cfg);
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
        let work = move || {
            let mut before = 0;
            let mut stage = None;
            let progress = |s, d, _| {
                if stage != Some(s) {
                    stage = Some(s);
                    before = done.load(std::sync::atomic::Ordering::Relaxed);
                }
                done.store(before + d, std::sync::atomic::Ordering::Relaxed);
            };
            crate::engine::state::prepare::prepare_unless(&cfg, threads, progress, &stop)
        };
        type Prepared = Result<Option<World>, crate::engine::state::config::ConfigError>;
        let report = move |r: Result<Prepared, String>| {
            Command::Prepared(match r {
                Ok(Ok(w)) => Ok(w.map(Box::new)),
                Ok(Err(e)) => Err(format!("preparation of seed {seed} refused: {e}")),
                Err(why) => Err(format!("preparation of seed {seed} failed: {why}")),
            })
        };
        spawn_reporting(format!("prepare-{seed}"), tx, work, report)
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
        self.probe.angles(&self.world)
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
        // before the probe's first window of samples (5 time units of running) the grains
        // are classed by their contacts now, by the same rule on one sample: a grain with
        // fewer than its force-bearing minimum is a rattler (the frame says so)
        let classes_provisional = self.probe.class_stats().is_none();
        let classes: Vec<u8> = if classes_provisional {
            let rule = crate::measure::rattlers::RattlerRule::default();
            crate::measure::rattlers::contact_counts(w, rule.min_overlap)
                .iter()
                .map(|&c| u8::from(c < rule.min_contacts))
                .collect()
        } else {
            self.probe.rattlers().iter().map(|&r| r as u8).collect()
        };
        self.seq += 1;
        Frame {
            seq: self.seq,
            running: self.running,
            t: w.time(),
            step: w.step,
            plate: *self.history.last().unwrap_or(&PlateSample::of(w)),
            recent_from: self.last_frame_sample,
            recent,
            seismogram: self.seismogram.drain(..).collect(),
            perturbation: PerturbationInfo::of(w),
            response: self.meter.reading(w),
            omega_af: w.omega_af(),
            slipping: self.probe.slips().in_slip(),
            failing: self.probe.slips().failing_since().is_some(),
            angles: self.angles(),
            top_plate: [w.top.pos.x, w.top.pos.y, w.top.pos.z],
            positions,
            speeds,
            classes,
            classes_provisional,
            // the latest spectrum of this run (0: none since the latest reset or restore)
            spectrum_id: if self.latest_spectrum.is_some() {
                self.spectrum_done_id
            } else {
                0
            },
            sim_rate: if self.running { self.sim_rate } else { 0.0 },
            real_time_factor: self.real_time_factor,
            n: w.n_grains,
        }
    }

    fn publish(&mut self, frames: &watch::Sender<Arc<Frame>>) {
        let from = self.last_frame_sample.min(self.history.len());
        let recent = self.history[from..].to_vec();
        let f = self.frame(recent);
        let newest = self
            .sigma_history
            .back()
            .map_or(f64::NEG_INFINITY, |p| p[0]);
        if f.t > newest {
            if self.sigma_history.len() >= MAX_SIGMA_HISTORY {
                self.sigma_history.pop_front();
            }
            self.sigma_history.push_back([f.t, f.angles.sigma]);
        }
        self.last_frame_sample = self.history.len();
        let _ = frames.send(Arc::new(f));
    }

    /// The measured resonance of the preset the world is, if it is one and it was measured.
    fn measured_ring(&self) -> Option<crate::engine::io::shipped::MeasuredRing> {
        // the model's ring, measured on its shipped state: for the preset itself and for a
        // restored state of its model; none for a changed model
        let name = self.preset_model.as_deref()?;
        crate::engine::io::shipped::preset(name).ok()?.ring
    }

    fn info(&self) -> StateInfo {
        let w = &self.world;
        let omega_af = w.omega_af();
        let slips = &self.probe.slips().slips;
        StateInfo {
            running: self.running,
            t: w.time(),
            step: w.step,
            plate: PlateSample::of(w),
            perturbation: PerturbationInfo::of(w),
            omega_af,
            omega_af_over_pi: omega_af / std::f64::consts::PI,
            omega_ring: self.measured_ring().map(|r| r.omega),
            omega_ring_se: self.measured_ring().map(|r| r.omega_se),
            last_slip: slips.last().copied(),
            slip_in_progress_since: self.probe.slips().open_since(),
            slip_count: slips.len(),
            slips: slips[slips.len().saturating_sub(STATE_SLIPS)..].to_vec(),
            failure_count: self.probe.slips().failures().count(),
            failure_in_progress_since: self.probe.slips().failing_since(),
            failures: {
                let f: Vec<Slip> = self.probe.slips().failures().copied().collect();
                f[f.len().saturating_sub(STATE_SLIPS)..].to_vec()
            },
            preparation: self.preparation.as_ref().map(|p| PreparationInfo {
                seed: p.seed,
                steps_done: p.steps_done.load(std::sync::atomic::Ordering::Relaxed),
                steps_total: p.steps_total,
            }),
            recording: self
                .recorder
                .as_ref()
                .and_then(|r| r.path())
                .map(|p| p.display().to_string()),
            recording_checkpoints: self.recorder.as_ref().map_or(0, |r| r.checkpoints()),
            recording_errors: self.recorder.as_ref().map_or(0, |r| r.errors()),
            real_time_factor: self.real_time_factor,
            sim_rate: if self.running { self.sim_rate } else { 0.0 },
            spectra_running: self.spectra_running.len(),
            spectra_along_every: self.auto_every,
            preset: self.preset.clone(),
            preset_model: self.preset_model.clone(),
            spectra_along_skipped: self.auto_skipped,
            config: ConfigSummary::of(w),
            classes: self.probe.class_stats(),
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
        match command {
            Command::State => self.state_reply(),
            Command::Start => {
                if !self.running {
                    self.running = true;
                    self.note("start");
                }
                self.state_reply()
            }
            Command::Pause => {
                if self.running {
                    self.running = false;
                    self.note("pause");
                    self.publish(frames);
                    // a viewer watching sees the rows up to the pause
                    if let Some(r) = &mut self.recorder {
                        r.send_batch();
                    }
                }
                self.state_reply()
            }
            Command::Reset(req) => self.reset(*req, frames),
            Command::CancelPreparation => match &self.preparation {
                Some(p) if !p.cancel.load(std::sync::atomic::Ordering::Relaxed) => {
                    p.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    self.state_reply()
                }
                Some(_) => Err(CommandError::conflict(
                    "no preparation is running (the last one is being cancelled)",
                )),
                None => Err(CommandError::conflict("no preparation is running")),
            },
            Command::Prepared(result) => self.prepared(result, frames),
            Command::Perturb(req) => self.perturb(req),
            Command::StopPerturb => {
                self.world.perturbation.switch_off();
                self.note("perturbation off");
                self.state_reply()
            }
            Command::Snapshot => Ok(Reply::Snapshot(state_io::to_bytes(&self.world))),
            Command::Restore(bytes, what) => {
                let w = state_io::from_bytes(&bytes)
                    .map_err(|e| CommandError::bad(format!("{what} refused: {e}")))?;
                // a restored state is no longer the preset it may have come from
                self.preset = None;
                self.replace_world(w, &format!("{what} restored"), frames);
                self.state_reply()
            }
            Command::Spectrum(opts) => {
                let (id, t) = self.start_spectrum(opts, false)?;
                Ok(Reply::SpectrumStarted { id, t })
            }
            Command::AutoSpectra(every) => self.auto_spectra(every),
            Command::Along => Ok(Reply::Along(self.along_series())),
            Command::CancelSpectra => {
                if self.spectra_running.is_empty() {
                    return Err(CommandError::conflict("no spectrum is running"));
                }
                for (_, c) in &self.spectra_running {
                    c.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                self.state_reply()
            }
            Command::SpectrumDone(id, result) => self.spectrum_done(id, result),
            Command::Scan(req) => self.start_scan(*req),
            Command::CancelScan => match &self.scan {
                Some(s) if s.status.running => {
                    s.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    Ok(Reply::Scan(Some(Box::new(s.status()))))
                }
                _ => Err(CommandError::conflict("no resonance scan is running")),
            },
            Command::ScanStatus => Ok(Reply::Scan(
                self.scan.as_ref().map(|s| Box::new(s.status())),
            )),
            Command::ScanDone(id, result) => self.scan_done(id, result),
            Command::Knock(req) => self.start_knock(*req),
            Command::CancelKnock => match &self.knock {
                Some(k) if k.status.running => {
                    k.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    Ok(Reply::Knock(Some(Box::new(k.status(self.run)))))
                }
                _ => Err(CommandError::conflict("no knock is ringing")),
            },
            Command::KnockStatus => Ok(Reply::Knock(
                self.knock.as_ref().map(|k| Box::new(k.status(self.run))),
            )),
            Command::KnockDone(id, result) => self.knock_done(id, result),
            Command::Mode(req) => self.start_mode(req),
            Command::CancelMode => match &self.mode {
                Some(m) if m.status.running => {
                    m.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    Ok(Reply::Mode(Some(Box::new(m.status(self.run)))))
                }
                _ => Err(CommandError::conflict("no mode is being computed")),
            },
            Command::ModeStatus => Ok(Reply::Mode(
                self.mode.as_ref().map(|m| Box::new(m.status(self.run))),
            )),
            Command::ModeDone(id, result) => self.mode_done(id, result),
            Command::Twins(req) => self.start_twins(*req),
            Command::CancelTwins => match &self.twins {
                Some(t) if t.status.running => {
                    t.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    Ok(Reply::Twins(Some(Box::new(t.status(self.run)))))
                }
                _ => Err(CommandError::conflict("no twin faults are running")),
            },
            Command::TwinsStatus => Ok(Reply::Twins(
                self.twins.as_ref().map(|t| Box::new(t.status(self.run))),
            )),
            Command::TwinsProgress(id, p) => {
                if let Some(t) = self.twins.as_mut().filter(|t| t.status.id == id) {
                    t.add(*p);
                    let _ = self.events.send(Event::TwinsProgress {
                        id,
                        followed: t.status.followed,
                        horizon: t.status.horizon,
                    });
                }
                Ok(Reply::Ok)
            }
            Command::TwinsDone(id, result) => self.twins_done(id, result),
            Command::Song { since } => Ok(Reply::Song(Box::new(
                self.song.view(since, self.song_ring()),
            ))),
            Command::LatestSpectrum => Ok(Reply::Spectrum(self.latest_spectrum.clone())),
            Command::History { since, max } => {
                let from = since.min(self.history.len());
                let to = (from + max).min(self.history.len());
                let samples = &self.history[from..to];
                let sigma = match (samples.first(), samples.last()) {
                    (Some(a), Some(b)) => {
                        // the page's last sample is the newest frame's: its σ comes with it
                        let end = if to == self.history.len() {
                            f64::INFINITY
                        } else {
                            b.t
                        };
                        self.sigma_history
                            .iter()
                            .filter(|p| p[0] >= a.t && p[0] <= end)
                            .copied()
                            .collect()
                    }
                    _ => Vec::new(),
                };
                Ok(Reply::History {
                    from,
                    sigma,
                    samples: samples.to_vec(),
                })
            }
            Command::Speed(rtf) => self.speed(rtf, frames),
            Command::Geometry => self.geometry(),
            Command::FlushRecording => {
                let path = match &mut self.recorder {
                    Some(r) => {
                        r.flush();
                        r.path().map(Path::to_path_buf)
                    }
                    None => None,
                };
                Ok(Reply::Recording(path))
            }
            Command::Shutdown => {
                self.shutdown = true;
                self.running = false;
                // work beside the world stops with it
                for (_, cancel) in &self.spectra_running {
                    cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                if let Some(s) = &self.scan {
                    s.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                if let Some(k) = &self.knock {
                    k.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                if let Some(p) = &self.preparation {
                    p.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                Ok(Reply::Ok)
            }
        }
    }

    /// The reply of a command that answers with the state.
    fn state_reply(&self) -> Result<Reply, CommandError> {
        Ok(Reply::State(Box::new(self.info())))
    }

    /// `POST /api/reset`: a preset, a new preparation of a seed, or the start state again, each with
    /// an optional configuration.
    fn reset(
        &mut self,
        req: ResetRequest,
        frames: &watch::Sender<Arc<Frame>>,
    ) -> Result<Reply, CommandError> {
        match (req.seed, req.config, req.preset) {
            (Some(_), _, Some(_)) => Err(CommandError::bad(
                "seed and preset exclude each other: a preset is a prepared state (give \
                 seed, with or without config, to prepare a new one)",
            )),
            (None, cfg, Some(name)) => {
                let p = crate::engine::io::shipped::preset(&name).map_err(CommandError::bad)?;
                let mut w = p.world().map_err(|e| {
                    CommandError::internal(format!("preset {name}: state unusable: {e}"))
                })?;
                if let Some(changes) = cfg {
                    let cfg = w
                        .config
                        .with_changes(&changes)
                        .map_err(|e| CommandError::bad(e.to_string()))?;
                    w.apply_config(cfg)
                        .map_err(|e| CommandError::bad(e.to_string()))?;
                }
                self.start_state = p.state.to_vec();
                self.preset = Some(p.name.to_string());
                if let Some(r) = &mut self.recorder {
                    r.log_preset(p.name, p.summary);
                }
                self.replace_world(w, &format!("reset: preset {}", p.name), frames);
                self.state_reply()
            }
            (Some(seed), cfg, None) => {
                let mut cfg = match cfg {
                    Some(changes) => self
                        .world
                        .config
                        .with_changes(&changes)
                        .map_err(|e| CommandError::bad(e.to_string()))?,
                    None => self.world.config.clone(),
                };
                cfg.seed = seed;
                self.start_preparation(cfg)?;
                Ok(Reply::Preparing(Box::new(self.info())))
            }
            (None, cfg, None) => {
                let mut w = state_io::from_bytes(&self.start_state)
                    .map_err(|e| CommandError::internal(format!("start state unusable: {e}")))?;
                if let Some(changes) = cfg {
                    let cfg = w
                        .config
                        .with_changes(&changes)
                        .map_err(|e| CommandError::bad(e.to_string()))?;
                    w.apply_config(cfg)
                        .map_err(|e| CommandError::bad(e.to_string()))?;
                }
                self.replace_world(w, "reset", frames);
                self.state_reply()
            }
        }
    }

    /// A preparation has reported back: its world replaces the current one (or why not).
    fn prepared(
        &mut self,
        result: Result<Option<Box<World>>, String>,
        frames: &watch::Sender<Arc<Frame>>,
    ) -> Result<Reply, CommandError> {
        let seed = self.preparation.take().map(|p| p.seed).unwrap_or_default();
        match result {
            Ok(Some(w)) => {
                self.start_state = state_io::to_bytes(&w);
                self.preset = None;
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

    /// `POST /api/perturb`: the pressure perturbation, its amplitude and ω checked.
    fn perturb(&mut self, req: PerturbRequest) -> Result<Reply, CommandError> {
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
        self.state_reply()
    }

    /// `POST /api/spectra/auto`: a replica every `every` time units beside the run, or none.
    fn auto_spectra(&mut self, every: Option<f64>) -> Result<Reply, CommandError> {
        if let Some(e) = every {
            if !(e.is_finite() && (MIN_AUTO_EVERY..=MAX_AUTO_EVERY).contains(&e)) {
                return Err(CommandError::bad(format!(
                    "every must be in [{MIN_AUTO_EVERY}, {MAX_AUTO_EVERY}] time units, \
                     or null to switch off (got {e})"
                )));
            }
        }
        self.auto_every = every;
        self.next_auto = self.world.time();
        self.note(&match every {
            Some(e) => format!("spectra along the run: every {e} time units"),
            None => "spectra along the run: off".into(),
        });
        self.state_reply()
    }

    /// A replica has reported back: its spectrum recorded, kept and announced (or why not).
    fn spectrum_done(
        &mut self,
        id: u64,
        result: Result<Option<Box<Spectrum>>, String>,
    ) -> Result<Reply, CommandError> {
        self.spectra_running.retain(|(k, _)| *k != id);
        if self.auto_running == Some(id) {
            self.auto_running = None;
        }
        if id < self.run_first_spectrum {
            self.note(&format!("spectrum {id} was of an earlier run: dropped"));
            return Ok(Reply::Ok);
        }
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
        let joined = AlongSpectrum::of(&s);
        // the series along the run is of one bin width: a spectrum of another is kept as the
        // latest, not added to it
        let same_bins = self
            .along
            .first()
            .is_none_or(|a| (a.bin_width - joined.bin_width).abs() <= 1e-12 * a.bin_width.abs());
        if !same_bins {
            self.note(&format!(
                "spectrum {id} has bins of {} rad/time, the series along the run {}: not added to it",
                joined.bin_width,
                self.along.first().map_or(0.0, |a| a.bin_width)
            ));
        } else if self.along.len() < MAX_ALONG {
            self.along.push(joined);
        }
        self.spectrum_done_id = self.spectrum_done_id.max(id);
        let _ = self.events.send(Event::SpectrumDone { id, spectrum: s });
        Ok(Reply::Ok)
    }

    /// `POST /api/speed`: the real-time factor, or as fast as possible.
    fn speed(
        &mut self,
        rtf: Option<f64>,
        frames: &watch::Sender<Arc<Frame>>,
    ) -> Result<Reply, CommandError> {
        if let Some(r) = rtf {
            if !(r.is_finite() && (MIN_REAL_TIME_FACTOR..=1e4).contains(&r)) {
                return Err(CommandError::bad(format!(
                    "real_time_factor must be in [{MIN_REAL_TIME_FACTOR}, 10000] time units per second, or null (got {})",
                    crate::measure::shown(r)
                )));
            }
        }
        self.real_time_factor = rtf;
        // a paused lab publishes no frames: send one so every page shows the speed
        self.publish(frames);
        self.state_reply()
    }

    /// `GET /api/geometry`: what the UI draws that does not move with the grains.
    fn geometry(&self) -> Result<Reply, CommandError> {
        Ok(Reply::Geometry(Box::new(crate::lab::api::Geometry::of(
            &self.world,
        ))))
    }
}

/// Run `work` on its own named thread. Whatever becomes of it — a result or a panic (its message) — `report` turns into
/// the command sent back to the worker: nothing started this way can leave the worker waiting
/// for it or counting it as running.
fn spawn_reporting<T: Send + 'static>(
    name: String,
    commands: mpsc::Sender<Envelope>,
    work: impl FnOnce() -> T + Send + 'static,
    report: impl FnOnce(Result<T, String>) -> Command + Send + 'static,
) -> std::io::Result<()> {
    std::thread::Builder::new()
        .name(name)
        .spawn(move || {
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work))
                .map_err(|p| panic_message(p.as_ref()));
            let _ = commands.blocking_send(Envelope {
                command: report(result),
                reply: None,
            });
        })
        .map(|_| ())
}

/// The message of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}

/// The live world's step at an earlier time `t` [time units], from its time `now` and step
/// `step` now (a result is logged at the time of the state it describes).
fn step_at(now: f64, step: u64, t: f64, dt: f64) -> u64 {
    step.saturating_sub(((now - t).max(0.0) / dt).round() as u64)
}
