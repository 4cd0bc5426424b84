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
    AlongSeries, CommandError, ConfigSummary, Event, Frame, PerturbRequest, PerturbationInfo,
    PreparationInfo, ResetRequest, SeismogramSample, StateInfo,
};
use crate::lab::jobs::knock::{KnockJob, KnockRequest, KnockStatus};
use crate::lab::jobs::mode::{ModeJob, ModeRequest, ModeStatus};
use crate::lab::jobs::scan::{ScanJob, ScanRequest, ScanStatus};
use crate::lab::jobs::spectrum::{SpectrumJob, SpectrumRequest, MAX_AUTO_EVERY, MIN_AUTO_EVERY};
use crate::lab::jobs::twins::{TwinsJob, TwinsRequest};
use crate::lab::jobs::{panic_message, JobReport, Lab, Reports, Slot};
use crate::lab::recorder::Recorder;
use crate::lab::song::{LiveSong, SongView};
use crate::measure::angles::AngleStats;
use crate::measure::plate::PlateSample;
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::slips::{Slip, SlipEvent};
use crate::measure::spectrum::{Spectrum, SpectrumOptions};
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
    /// A job's progress or end (internal).
    Report(JobReport),
    /// A preparation finished (`Ok(None)`: cancelled) (internal).
    Prepared(Result<Option<Box<World>>, String>),
    /// Start a resonance scan on a copy of the world (one at a time).
    Scan(Box<ScanRequest>),
    /// Cancel the running scan.
    CancelScan,
    /// The scan's status (the running one, or the last one).
    ScanStatus,
    /// Knock a copy of the world and fit its ring (one at a time).
    Knock(Box<KnockRequest>),
    /// Cancel the running knock.
    CancelKnock,
    /// The knock's status (the running one, or the last one).
    KnockStatus,
    /// The live spectrogram's windows after a time [time units].
    Song { since: f64 },
    /// Compute the normal modes of a copy of the world and keep one mode's shape (one at a
    /// time).
    Mode(ModeRequest),
    /// Cancel the mode's computation (effective when its eigensolve returns).
    CancelMode,
    /// The mode's status (the running one, or the last one).
    ModeStatus,
    /// Fork the world into twin faults, shaken and left alone (one run at a time).
    Twins(Box<TwinsRequest>),
    /// Cancel the running twins.
    CancelTwins,
    /// The twins' status (the running ones, or the last ones).
    TwinsStatus,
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
    SpectrumStarted {
        id: u64,
        t: f64,
        budget: crate::lab::jobs::JobBudget,
    },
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
    Twins(Option<Box<crate::lab::jobs::twins::TwinsStatus>>),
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

/// What a job sees of the lab (`lab::jobs::Lab`), from the worker's fields borrowed one by
/// one, so that a slot can be borrowed beside it.
macro_rules! lab {
    ($w:ident, $name:ident) => {
        let ring = $w.song_ring();
        let slipping = $w.slipping_now();
        #[allow(unused_mut)]
        let mut $name = Lab {
            world: &$w.world,
            run: $w.run,
            events: &$w.events,
            recorder: $w.recorder.as_mut(),
            slipping,
            ring,
        };
    };
}

/// Start a job in the worker's slot `$slot` (`lab::jobs::Slot::start`), the lab it sees
/// borrowed field by field beside the slot (nothing is taken out, so a panic leaves the slot
/// as it was); noted as its kind says. Its id and budget.
macro_rules! start_job {
    ($w:ident, $slot:ident, $req:expr) => {{
        let started = {
            lab!($w, lab);
            $w.$slot.start($req, &lab, &$w.reports)
        };
        started.map(|(note, id, budget)| {
            if let Some(n) = note {
                $w.note(&n);
            }
            (id, budget)
        })
    }};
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
    /// How a job's thread reports back (through `commands`).
    reports: Reports,
    preparation: Option<Preparation>,
    /// Threads stepping the live world (and a preparation).
    threads: usize,
    /// What steps the live world (on `threads` threads).
    stepper: Stepper,
    preset: Option<String>,
    /// The preset whose model (configuration, the seed aside) the world has: `preset` after a
    /// reset to one, the matching preset after a restore, none for another model.
    preset_model: Option<String>,
    /// The background work on copies of the world, one slot per kind (`lab::jobs`): the
    /// replica spectra (and the series along the run), the resonance scan (of this run),
    /// the knock (and the ring it measured), the normal mode and the twin faults.
    spectra: Slot<SpectrumJob>,
    scan: Slot<ScanJob>,
    knock: Slot<KnockJob>,
    mode: Slot<ModeJob>,
    twins: Slot<TwinsJob>,
    /// Runs started so far (a reset or a restore starts one).
    run: u64,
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
        let to_worker = commands.clone();
        let reports: Reports = Arc::new(move |report| {
            let _ = to_worker.blocking_send(Envelope {
                command: Command::Report(report),
                reply: None,
            });
        });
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
            reports,
            preparation: None,
            threads: 1,
            stepper: Stepper::new(1),
            preset: None,
            preset_model: None,
            spectra: Slot::default(),
            scan: Slot::default(),
            knock: Slot::default(),
            mode: Slot::default(),
            twins: Slot::default(),
            run: 0,
            song: LiveSong::new(SEISMOGRAM_EVERY),
            meter: crate::lab::meter::Meter::new(SEISMOGRAM_EVERY),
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
        self.history = vec![PlateSample::of(w)];
        self.last_frame_sample = 0;
        self.sigma_history.clear();
        self.seismogram.clear();
        self.song.clear();
        self.run += 1;
        // each kind of background work decides what a new run does to it (`lab::jobs`):
        // spectra and the scan of the old state are cancelled and dropped, a knock's ring
        // forgotten, the others marked as of an earlier run
        lab!(self, lab);
        self.spectra.new_run(&lab);
        self.scan.new_run(&lab);
        self.knock.new_run(&lab);
        self.mode.new_run(&lab);
        self.twins.new_run(&lab);
        let (every, now) = (self.spectra.shelf.auto_every, self.world.time());
        self.spectra.shelf.schedule(every, now);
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
        self.knock
            .shelf
            .ring
            .map(|w| (w, "knock"))
            .or_else(|| self.measured_ring().map(|r| (r.omega, "preset")))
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

    /// A job's report, routed to its kind's slot; its end noted.
    fn job_report(&mut self, report: JobReport) -> Result<Reply, CommandError> {
        lab!(self, lab);
        let note = match report {
            JobReport::Spectrum(id, r) => self.spectra.report(id, r, &mut lab),
            JobReport::Scan(id, r) => self.scan.report(id, r, &mut lab),
            JobReport::Knock(id, r) => self.knock.report(id, r, &mut lab),
            JobReport::Mode(id, r) => self.mode.report(id, r, &mut lab),
            JobReport::Twins(id, r) => self.twins.report(id, r, &mut lab),
            #[cfg(test)]
            JobReport::Probe(..) => None,
        };
        if let Some(n) = note {
            self.note(&n);
        }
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

    /// The spectra along the run, when due: one every `spectra_along_every` of simulated
    /// time, skipped (and counted) while the previous one still runs, never queued.
    fn maybe_auto_spectrum(&mut self) {
        if !self
            .spectra
            .shelf
            .auto_due(self.world.time(), self.spectra.running())
        {
            return;
        }
        let req = SpectrumRequest {
            options: SpectrumOptions::default(),
            auto: true,
        };
        if let Err(e) = start_job!(self, spectra, req) {
            self.spectra.shelf.auto_failed();
            let _ = self.events.send(Event::Error { message: e.error });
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
            top_plate: crate::lab::shapes::Row([w.top.pos.x, w.top.pos.y, w.top.pos.z]),
            positions,
            speeds,
            classes,
            classes_provisional,
            // the latest spectrum of this run (0: none since the latest reset or restore)
            spectrum_id: if self.spectra.shelf.latest.is_some() {
                self.spectra.shelf.latest_id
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
            spectra_running: self.spectra.running(),
            spectra_along_every: self.spectra.shelf.auto_every,
            preset: self.preset.clone(),
            preset_model: self.preset_model.clone(),
            spectra_along_skipped: self.spectra.shelf.auto_skipped,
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
            Command::Spectrum(options) => {
                let req = SpectrumRequest {
                    options,
                    auto: false,
                };
                let (id, budget) = start_job!(self, spectra, req)?;
                let t = self.world.time();
                Ok(Reply::SpectrumStarted { id, t, budget })
            }
            Command::AutoSpectra(every) => self.auto_spectra(every),
            Command::Along => Ok(Reply::Along(self.spectra.shelf.along_series())),
            Command::CancelSpectra => {
                self.spectra.cancel(self.run)?;
                self.state_reply()
            }
            Command::Report(report) => self.job_report(report),
            Command::Scan(req) => {
                start_job!(self, scan, *req)?;
                Ok(Reply::Scan(self.scan.status(self.run).map(Box::new)))
            }
            Command::CancelScan => Ok(Reply::Scan(Some(Box::new(self.scan.cancel(self.run)?)))),
            Command::ScanStatus => Ok(Reply::Scan(self.scan.status(self.run).map(Box::new))),
            Command::Knock(req) => {
                start_job!(self, knock, *req)?;
                Ok(Reply::Knock(self.knock.status(self.run).map(Box::new)))
            }
            Command::CancelKnock => Ok(Reply::Knock(Some(Box::new(self.knock.cancel(self.run)?)))),
            Command::KnockStatus => Ok(Reply::Knock(self.knock.status(self.run).map(Box::new))),
            Command::Mode(req) => {
                start_job!(self, mode, req)?;
                Ok(Reply::Mode(self.mode.status(self.run).map(Box::new)))
            }
            Command::CancelMode => Ok(Reply::Mode(Some(Box::new(self.mode.cancel(self.run)?)))),
            Command::ModeStatus => Ok(Reply::Mode(self.mode.status(self.run).map(Box::new))),
            Command::Twins(req) => {
                start_job!(self, twins, *req)?;
                Ok(Reply::Twins(self.twins.status(self.run).map(Box::new)))
            }
            Command::CancelTwins => Ok(Reply::Twins(Some(Box::new(self.twins.cancel(self.run)?)))),
            Command::TwinsStatus => Ok(Reply::Twins(self.twins.status(self.run).map(Box::new))),
            Command::Song { since } => Ok(Reply::Song(Box::new(
                self.song.view(since, self.song_ring()),
            ))),
            Command::LatestSpectrum => Ok(Reply::Spectrum(self.spectra.shelf.latest.clone())),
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
                self.spectra.cancel_all();
                self.scan.cancel_all();
                self.knock.cancel_all();
                self.mode.cancel_all();
                self.twins.cancel_all();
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
        self.spectra.shelf.schedule(every, self.world.time());
        self.note(&match every {
            Some(e) => format!("spectra along the run: every {e} time units"),
            None => "spectra along the run: off".into(),
        });
        self.state_reply()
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
