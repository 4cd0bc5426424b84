//! The `fault-lab` command line: argument parsing and the subcommands. The binary's `main`
//! only calls [`main`].

use crate::engine::config::{Config, PerturbationForm};
use crate::engine::lammps::{import_data, DeckState};
use crate::engine::prepare::prepare;
use crate::engine::{state_io, World};
use crate::measure::cores::Cores;
use crate::studies::run::{progress_bar, run, RunOptions};
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A 3D granular fault lab: stick-slip, acoustic fluidization, replicas, spectra.
/// Units: mass m, length d (grain diameter), time sqrt(m/k_m).
#[derive(Debug, Parser)]
#[command(name = "fault-lab", version, about, long_about = None)]
pub(crate) struct Cli {
    /// Without a subcommand: `serve` with its defaults (the lab on http://127.0.0.1:8080).
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve the lab: simulation on a worker thread, REST + WebSocket API, browser UI.
    Serve(ServeArgs),
    /// Prepare a sheared fault from a loose lattice (compress, settle, pre-shear, hand over).
    Prepare(PrepareArgs),
    /// Run the fault headless and write plate.csv, slips.csv, summary.json, final_state.
    Run(RunArgs),
    /// Measure the speed of the default system (particle-steps per second).
    Bench(BenchArgs),
    /// Replica spectra Ĉ(t, ω) along a run (replicas beside the main run, which they never touch).
    Spectrum(SpectrumArgs),
    /// Grain-level measurements on a recorded window.
    #[command(subcommand)]
    Analyze(AnalyzeCommand),
    /// The paper's protocol end to end: data, PNG figures and report.md.
    Reproduce(ReproduceArgs),
    /// Write a LAMMPS data file and input deck equivalent to a state and configuration.
    ExportLammps(ExportArgs),
    /// Parameter studies: run on this machine, plan for Slurm, run one task, collect.
    #[command(subcommand)]
    Sweep(SweepCommand),
    /// The named presets: configuration, shipped state and what each shows.
    Presets,
    /// Resonance scan: copies of stick states perturbed at a range of ω, time to the next
    /// slip and the change of μ_eff, ⟨θ⟩ and σ against an unperturbed copy.
    Scan(ScanArgs),
    /// Session recordings (.rrd): what they hold.
    #[command(subcommand)]
    Recording(RecordingCommand),
}

#[derive(Debug, Subcommand)]
pub enum RecordingCommand {
    /// The checkpoints of a recording (each a full state to resume from with
    /// `serve --from-recording FILE --at T`), and whether each is intact.
    Info {
        /// The recording.
        path: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Args)]
pub struct ScanArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Stick states K (taken from the run at least --every apart).
    #[arg(long, default_value_t = 5)]
    pub states: usize,
    /// Least time between two states [time units].
    #[arg(long, default_value_t = 20.0)]
    pub every: f64,
    /// Lowest ω in units of π.
    #[arg(long, default_value_t = 0.25)]
    pub omega_from: f64,
    /// Highest ω in units of π.
    #[arg(long, default_value_t = 3.0)]
    pub omega_to: f64,
    /// Number of ω values (evenly spaced).
    #[arg(long, default_value_t = 12)]
    pub omegas: usize,
    /// Forms: compressive, sin or both.
    #[arg(long, default_value = "both")]
    pub forms: String,
    /// Relative amplitude A (0–0.2).
    #[arg(long, default_value_t = 0.05)]
    pub amplitude: f64,
    /// Horizon T: copies without a slip by then are censored [time units].
    #[arg(long, default_value_t = 50.0)]
    pub horizon: f64,
    /// Window of the μ_eff and angle averages [time units].
    #[arg(long, default_value_t = 10.0)]
    pub window: f64,
    /// Copies at a time (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory (scan.csv, scan.json, resonance.png).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Plan the study into DIR and run its unfinished tasks here, `--jobs` at a time.
    Run(SweepRunArgs),
    /// Write the task list and a Slurm array script (`sbatch DIR/sweep.sbatch`) into DIR.
    Plan(SweepPlanArgs),
    /// Run task `--index` of a planned study folder (what each Slurm array element runs).
    Task(SweepTaskArgs),
    /// Gather the finished tasks into summary.csv, points.csv, maps and study.md.
    Collect(SweepCollectArgs),
}

#[derive(Debug, Args)]
pub struct SweepRunArgs {
    /// The study file (TOML).
    pub study: PathBuf,
    /// Base the study on this preset's configuration (instead of the file's `preset`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Output folder (a rerun skips finished tasks).
    #[arg(long)]
    pub out: PathBuf,
    /// Tasks at a time, each on one thread (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

#[derive(Debug, Args)]
pub struct SweepPlanArgs {
    /// The study file (TOML).
    pub study: PathBuf,
    /// Base the study on this preset's configuration (instead of the file's `preset`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct SweepTaskArgs {
    /// A folder written by `sweep plan` or `sweep run`.
    pub dir: PathBuf,
    /// Task index (0-based; e.g. $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    pub index: usize,
}

#[derive(Debug, Args)]
pub struct SweepCollectArgs {
    /// A study folder.
    pub dir: PathBuf,
}

/// Configuration options shared by the subcommands.
#[derive(Debug, Args, Clone, Default)]
pub struct ConfigArgs {
    /// Configuration file (TOML, or JSON by extension); defaults are SPEC's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one field, e.g. `--set contact.mu=0.4` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl ConfigArgs {
    /// The configuration: file (or defaults), then overrides, validated.
    pub fn load(&self, base: Config) -> Result<Config> {
        let mut c = match &self.config {
            Some(p) => Config::from_file(p)?,
            None => base,
        };
        for o in &self.overrides {
            c.apply_override(o)?;
        }
        c.validate()?;
        Ok(c)
    }
    /// True if any configuration option was given.
    pub fn given(&self) -> bool {
        self.config.is_some() || !self.overrides.is_empty()
    }
}

#[derive(Debug, Args, Default)]
pub struct ServeArgs {
    /// Address to bind. Loopback by default; anything wider (e.g. 0.0.0.0) must be asked for.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: Option<String>,
    /// Port (0 picks a free one).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    #[command(flatten)]
    pub start: StartArgs,
    /// Record the session to this Rerun file (.rrd); finalised on Ctrl-C.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Also stream the recording live to a running Rerun viewer at this gRPC address
    /// (default: the viewer's own, rerun+http://127.0.0.1:9876/proxy); alone, without --record,
    /// the viewer is the only place it goes.
    #[arg(long, num_args = 0..=1, default_missing_value = rerun::DEFAULT_CONNECT_URL)]
    pub rerun_connect: Option<String>,
    /// Simulated time between two checkpoints (full states) in the recording [time units].
    #[arg(long, default_value_t = crate::lab::recorder::DEFAULT_CHECKPOINT_EVERY)]
    pub checkpoint_every: f64,
    /// Start running at once (default: paused).
    #[arg(long)]
    pub running: bool,
    /// Threads stepping the live world, 1 or 2 (default 1: on 2 cores the second is better
    /// spent on the web server, replicas and the browser; see docs/performance.md).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Directory of the UI files (default: the source tree's `static/`).
    #[arg(long)]
    pub static_dir: Option<PathBuf>,
    /// Token the API requires (at least 16 letters, digits or '-'). Off loopback one is
    /// generated when none is given; the printed address carries it to the browser.
    #[arg(long)]
    pub token: Option<String>,
    /// A further host name the lab answers to (repeatable), e.g. the machine's name on a
    /// classroom network; the loopback names and --host are always accepted.
    #[arg(long = "allow-host")]
    pub allow_hosts: Vec<String>,
}

#[derive(Debug, Args)]
pub struct PrepareArgs {
    /// Where to write the prepared state.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Random seed (plates, lattice jitter, initial velocities).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Threads stepping the world: 1 or 2 (default: 2 on a machine of 2 cores or more; the
    /// state is the same bits with either).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Where a run starts from.
#[derive(Debug, Args, Clone, Default)]
pub struct StartArgs {
    /// State file to start from (default: the shipped prepared state).
    #[arg(long, conflicts_with_all = ["lammps_data", "preset"])]
    pub state: Option<PathBuf>,
    /// Continue a recorded session: the recording's latest intact checkpoint (at or before
    /// --at, if given).
    #[arg(long, conflicts_with_all = ["state", "lammps_data", "preset"])]
    pub from_recording: Option<PathBuf>,
    /// With --from-recording: the latest checkpoint at or before this time [time units].
    #[arg(long, requires = "from_recording")]
    pub at: Option<f64>,
    /// Start from a named preset's shipped state (`fault-lab presets` lists them).
    #[arg(long, conflicts_with = "lammps_data")]
    pub preset: Option<String>,
    /// LAMMPS data file (atom_style sphere; types 1 grains, 2 bottom, 3 top) to start from.
    #[arg(long)]
    pub lammps_data: Option<PathBuf>,
    /// The deck's tether/back-face values (`variable zbw|ztw0|zcr|t_r|xt_r equal …`).
    #[arg(long, requires = "lammps_data")]
    pub lammps_state: Option<PathBuf>,
    /// Start with every contact history at zero and LAMMPS' set-up convention, as a deck
    /// written by `export-lammps` starts (for comparisons with LAMMPS).
    #[arg(long)]
    pub zero_histories: bool,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl StartArgs {
    /// The preset this start is: the one named, or `spec-default` when nothing else is
    /// given (the shipped state); none for a state file or a LAMMPS data file.
    pub(crate) fn preset_name(&self) -> Option<String> {
        if self.from_recording.is_some() {
            return None;
        }
        match (&self.state, &self.preset, &self.lammps_data) {
            (None, Some(p), None) => Some(p.clone()),
            (None, None, None) => Some("spec-default".into()),
            _ => None,
        }
    }

    /// Build the starting world.
    pub fn world(&self) -> Result<World> {
        if let Some(data) = &self.lammps_data {
            let base = self.config.load(Config::default())?;
            let text = std::fs::read_to_string(data)
                .with_context(|| format!("cannot read {}", data.display()))?;
            let deck = match &self.lammps_state {
                Some(p) => Some(DeckState::parse(
                    &std::fs::read_to_string(p)
                        .with_context(|| format!("cannot read {}", p.display()))?,
                )?),
                None => None,
            };
            let (cfg, layout) = import_data(&text, &base, deck.as_ref())?;
            let mut w = World::new(cfg, layout)?;
            // ids stay the data file's order; indices go bottom-up (the fast layout)
            w.number_grains_by_height();
            return Ok(w);
        }
        if let Some(at) = self.at {
            if !at.is_finite() {
                bail!("--at must be a time in time units, not {at}");
            }
        }
        let mut w = match (&self.from_recording, &self.state, &self.preset) {
            (Some(rec), _, _) => {
                let (w, c) = crate::lab::recording::resume_from(rec, self.at)?;
                eprintln!(
                    "continuing {} from checkpoint {} at t = {} (step {})",
                    rec.display(),
                    c.index,
                    c.t,
                    c.step
                );
                w
            }
            (None, Some(p), _) => {
                state_io::load(p).with_context(|| format!("cannot load state {}", p.display()))?
            }
            (None, None, Some(name)) => preset_world(name)?,
            (None, None, None) => crate::engine::shipped::default_world()
                .context("the shipped default state is unusable")?,
        };
        if self.config.given() {
            let cfg = self.config.load(w.config.clone())?;
            w.apply_config(cfg)?;
        }
        if self.zero_histories {
            w.forget_contact_histories();
        }
        Ok(w)
    }
}

/// Perturbation options.
#[derive(Debug, Args, Clone, Default)]
pub struct PerturbArgs {
    /// Relative amplitude A of the pressure perturbation (0–0.2); switches it on.
    #[arg(long)]
    pub perturb_amplitude: Option<f64>,
    /// Angular frequency ω [rad/time] (default ω_AF from the current Lz).
    #[arg(long)]
    pub perturb_omega: Option<f64>,
    /// Form: compressive (p₀(1 + A(1 − cos ωt)/2), default) or sin (p₀(1 + A sin ωt)).
    #[arg(long)]
    pub perturb_form: Option<PerturbationForm>,
}

impl PerturbArgs {
    /// Apply to a world (if an amplitude was given).
    pub(crate) fn apply(&self, w: &mut World) -> Result<()> {
        if self.perturb_amplitude.is_none()
            && (self.perturb_omega.is_some() || self.perturb_form.is_some())
        {
            bail!("--perturb-omega/--perturb-form need --perturb-amplitude");
        }
        if let Some(a) = self.perturb_amplitude {
            let omega = self.perturb_omega.unwrap_or_else(|| w.omega_af());
            let form = self.perturb_form.unwrap_or_default();
            w.perturbation
                .set(form, a, omega)
                .map_err(|e| anyhow::anyhow!("perturbation: {e}"))?;
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Simulated duration [time units].
    #[arg(long)]
    pub duration: f64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Sampling interval of plate.csv [time units].
    #[arg(long, default_value_t = 0.1)]
    pub sample_every: f64,
    #[command(flatten)]
    pub perturb: PerturbArgs,
    /// Threads stepping the world: 1 or 2 (default 1; the trajectory is the same bits).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Threads stepping the world: 1 or 2 (default 1; the trajectory is the same bits).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 20_000)]
    pub steps: u64,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 2_000)]
    pub warmup: u64,
    /// What to bench (default: the shipped state), with any configuration changes
    /// (e.g. `--set integration.skin=0.1`).
    #[command(flatten)]
    pub start: StartArgs,
}

#[derive(Debug, Args)]
pub struct SpectrumArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Replica start times, comma separated [time units].
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["every", "until"])]
    pub times: Option<Vec<f64>>,
    /// Interval between replicas [time units] (with --until).
    #[arg(long, requires = "until")]
    pub every: Option<f64>,
    /// Last replica time [time units] (with --every).
    #[arg(long, requires = "every")]
    pub until: Option<f64>,
    /// Replica window T_w [time units].
    #[arg(long, default_value_t = 40.0)]
    pub window: f64,
    /// Taper: hann or none.
    #[arg(long, default_value = "hann")]
    pub taper: String,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perturb: PerturbArgs,
    /// Worlds stepping at once, the main run and replicas, each on one thread (default: all
    /// cores; the spectra do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Subcommand)]
pub enum AnalyzeCommand {
    /// Record a window and write classes, trajectories, ellipses, position spectra, P(θ), σ, D²_min.
    Window(WindowArgs),
}

#[derive(Debug, Args)]
pub struct WindowArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Run this long before the window starts [time units].
    #[arg(long, default_value_t = 0.0)]
    pub skip: f64,
    /// Window length [time units].
    #[arg(long, default_value_t = 4.0)]
    pub duration: f64,
    /// Sampling interval [time units].
    #[arg(long, default_value_t = 0.01)]
    pub every: f64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Output directory (fault.data, in.fault-lab, and in.replica with --replica).
    #[arg(long)]
    pub out: PathBuf,
    /// Export a state with `contact.history_rescale = true` although LAMMPS'
    /// gran/hooke/history only projects the history (the deck's header says so).
    #[arg(long)]
    pub approximate_history: bool,
    /// Also write `in.replica`: run N steps, stop the drive, record grain velocities and
    /// their autocorrelation C(τ) for the replica window.
    #[arg(long)]
    pub replica: bool,
}

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory (a rerun reuses its finished phases).
    #[arg(long)]
    pub out: PathBuf,
    /// A demonstration-sized protocol (about a minute on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Reproduce from this preset's shipped state (default: spec-default).
    #[arg(long, default_value = "spec-default")]
    pub preset: String,
    /// Worlds stepping at once, each on one thread (default: all cores; the results do not
    /// depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The shipped prepared world of a named preset.
fn preset_world(name: &str) -> Result<World> {
    crate::engine::shipped::preset(name)
        .map_err(anyhow::Error::msg)?
        .world()
        .with_context(|| format!("the shipped state of preset {name} is unusable"))
}

/// Threads that step one world (`--threads`): 1 or 2, the step's two shares (both cores, up
/// to 2, when not given).
fn step_threads(threads: Option<usize>) -> Result<usize> {
    match threads {
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get().min(2))),
        Some(n @ 1..=2) => Ok(n),
        Some(n) => bail!("--threads must be 1 or 2: the step has two shares (got {n})"),
    }
}

fn positive_time(name: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        bail!("{name} must be a finite number > 0 (got {v})");
    }
    Ok(())
}

/// Entry point of the binary.
pub fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command.unwrap_or_else(|| {
        Command::Serve(ServeArgs {
            port: 8080,
            ..Default::default()
        })
    }) {
        Command::Serve(a) => cmd_serve(a),
        Command::Prepare(a) => cmd_prepare(a),
        Command::Run(a) => cmd_run(a),
        Command::Bench(a) => cmd_bench(a),
        Command::Spectrum(a) => cmd_spectrum(a),
        Command::Analyze(AnalyzeCommand::Window(a)) => cmd_window(a),
        Command::ExportLammps(a) => {
            let w = a.start.world()?;
            let opts = crate::engine::lammps_export::ExportOptions {
                approximate_history: a.approximate_history,
                replica: a.replica,
            };
            crate::engine::lammps_export::export(&w, &a.out, &opts)?;
            eprintln!(
                "wrote {0}/fault.data and {0}/in.fault-lab{2} (t = {1}); run: cd {0} && lmp -in in.fault-lab -var steps N",
                a.out.display(),
                w.time(),
                if a.replica { " and in.replica" } else { "" }
            );
            Ok(())
        }
        Command::Sweep(s) => cmd_sweep(s),
        Command::Presets => {
            for p in crate::engine::shipped::PRESETS {
                println!("{:<14} {}", p.name, p.summary);
                let o = if p.overrides.is_empty() {
                    "SPEC's defaults".to_string()
                } else {
                    p.overrides.join(" ")
                };
                println!("{:<14} config: {o}; state made with `{}`", "", p.made_with);
            }
            Ok(())
        }
        Command::Scan(a) => cmd_scan(a),
        Command::Recording(RecordingCommand::Info { path, json }) => recording_info(&path, json),
        Command::Reproduce(a) => {
            let start = preset_world(&a.preset)?;
            let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
            let report = crate::studies::reproduce::reproduce(&a.out, a.quick, &start, &cores)?;
            println!("{}", std::fs::read_to_string(&report)?);
            eprintln!("report: {}", report.display());
            Ok(())
        }
    }
}

fn recording_info(path: &std::path::Path, json: bool) -> Result<()> {
    use crate::lab::recording;
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot open recording {}", path.display()))?;
    let found = recording::scan(std::io::BufReader::new(file), |_, _| false)?;
    let (first, last) = (found.plate_span.map(|s| s.0), found.plate_span.map(|s| s.1));
    if json {
        let doc = serde_json::json!({
            "path": path.display().to_string(),
            "messages": found.messages,
            "finalised": found.finalised,
            "stopped": found.stopped,
            "plate_samples": found.plate_samples,
            "sim_time_first": first.map(|n| n as f64 * 1e-9),
            "sim_time_last": last.map(|n| n as f64 * 1e-9),
            "checkpoints": found.checkpoints,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!("{}: {} messages", path.display(), found.messages);
    match (&found.stopped, found.finalised) {
        (Some(why), _) => println!("corrupt: decoding stopped ({why}); what came before is usable"),
        (None, true) => println!("finalised: decoded to its footer"),
        (None, false) => println!(
            "not finalised: no footer (cut short, or still being written); every complete \
             message decoded"
        ),
    }
    if let (Some(a), Some(b)) = (first, last) {
        println!(
            "{} plate samples, sim_time {:.3} … {:.3}",
            found.plate_samples,
            a as f64 * 1e-9,
            b as f64 * 1e-9
        );
    }
    println!("{} checkpoints:", found.checkpoints.len());
    println!(
        "{:>5} {:>12} {:>10} {:>10} {:>18}  intact",
        "k", "t", "step", "bytes", "checksum"
    );
    for c in &found.checkpoints {
        println!(
            "{:>5} {:>12.3} {:>10} {:>10} {:>18}  {}",
            c.index,
            c.t,
            c.step,
            c.bytes,
            format!("{:016x}", c.checksum),
            if c.intact { "yes" } else { "NO" }
        );
    }
    Ok(())
}

fn cmd_serve(a: ServeArgs) -> Result<()> {
    let world = a.start.world()?;
    let recorder = if a.record.is_some() || a.rerun_connect.is_some() {
        Some(crate::lab::recorder::Recorder::open(
            &crate::lab::recorder::RecordTargets {
                file: a.record.clone(),
                connect: a.rerun_connect.clone(),
                checkpoint_every: a.checkpoint_every,
            },
        )?)
    } else {
        None
    };
    let static_dir = a
        .static_dir
        .clone()
        .unwrap_or_else(crate::lab::server::default_static_dir);
    if !static_dir.join("index.html").is_file() {
        bail!(
            "no UI at {} (index.html missing); pass --static-dir",
            static_dir.display()
        );
    }
    let (handle, join) = crate::lab::worker::spawn(
        world,
        crate::lab::worker::WorkerOptions {
            threads: step_threads(Some(a.threads))?,
            start_running: a.running,
            recorder,
            preset: a.start.preset_name(),
        },
    )?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let served = rt.block_on(crate::lab::server::serve(
        handle,
        join,
        crate::lab::server::ServeOptions {
            host: a.host.unwrap_or_else(|| "127.0.0.1".into()),
            port: a.port,
            static_dir,
            token: a.token,
            allow_hosts: a.allow_hosts,
        },
    ));
    // a worker that did not stop in time is left behind, not waited for
    rt.shutdown_timeout(Duration::from_secs(1));
    served
}

fn cmd_prepare(a: PrepareArgs) -> Result<()> {
    let mut cfg = a.config.load(Config::default())?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    let pr = &cfg.preparation;
    let total =
        ((pr.drag_time + pr.settle_time + pr.preshear_time) / cfg.integration.dt).round() as u64;
    let bar = progress_bar(true, total, "prepare");
    let clock = Instant::now();
    let mut offset = 0u64;
    let mut last_stage = None;
    let mut last_n = 0;
    let threads = step_threads(a.threads)?;
    let world = {
        prepare(&cfg, threads, |stage, done, n| {
            if last_stage != Some(stage) {
                if last_stage.is_some() {
                    offset += last_n;
                }
                last_stage = Some(stage);
                bar.set_message(stage.name());
            }
            last_n = n;
            bar.set_position(offset + done);
        })
    }?;
    bar.finish_and_clear();
    state_io::save(&world, &a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    eprintln!(
        "prepared {} grains in {:.1} s: t = {:.1}, Lz = {:.4}, μ_eff = {:.4}, {} contacts → {}",
        world.n_grains,
        clock.elapsed().as_secs_f64(),
        world.time(),
        world.lz(),
        world.mu_eff(),
        world.loads.contacts,
        a.out.display()
    );
    Ok(())
}

fn cmd_run(a: RunArgs) -> Result<()> {
    positive_time("--duration", a.duration)?;
    positive_time("--sample-every", a.sample_every)?;
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world)?;
    let opts = RunOptions {
        duration: a.duration,
        sample_every: a.sample_every,
        out_dir: a.out.clone(),
        progress: true,
        threads: step_threads(Some(a.threads))?,
    };
    let summary = run(&mut world, &opts)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn cmd_bench(a: BenchArgs) -> Result<()> {
    let mut world = a.start.world()?;
    let n = world.particles.len();
    let mut stepper = crate::engine::Stepper::new(step_threads(Some(a.threads))?);
    let (warm, timed, builds) = {
        let c = Instant::now();
        stepper.step_n(&mut world, a.warmup);
        let warm = c.elapsed().as_secs_f64();
        let (b0, r0) = (world.neighbors.builds, world.neighbors.refreshes);
        let c = Instant::now();
        stepper.step_n(&mut world, a.steps);
        let nl = &world.neighbors;
        (
            warm,
            c.elapsed().as_secs_f64(),
            (nl.builds - b0, nl.refreshes - r0),
        )
    };
    let sps = a.steps as f64 / timed;
    println!(
        "bench: {} spheres ({} grains), {} threads, {} warm-up steps in {:.2} s, {} steps in {:.3} s, {} neighbour rebuilds (skin {} d) and {} refreshes (inner skin {} d), {} listed pairs, {} touching",
        n,
        world.n_grains,
        a.threads,
        a.warmup,
        warm,
        a.steps,
        timed,
        builds.0,
        world.neighbors.skin,
        builds.1,
        world.neighbors.inner_skin,
        world.neighbors.len(),
        world.loads.contacts
    );
    println!("timesteps_per_s={sps:.1}");
    println!("particle_steps_per_s={:.0}", sps * n as f64);
    Ok(())
}

fn cmd_spectrum(a: SpectrumArgs) -> Result<()> {
    use crate::measure::spectrum::{SpectrumOptions, Taper};
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world)?;
    let taper = match a.taper.as_str() {
        "hann" => Taper::Hann,
        "none" => Taper::None,
        t => bail!("--taper must be hann or none (got {t:?})"),
    };
    let opts = SpectrumOptions {
        window: a.window,
        taper,
        ..Default::default()
    };
    opts.validate()
        .map_err(|e| anyhow::anyhow!("spectrum: {e}"))?;
    let t0 = world.time();
    let times: Vec<f64> = match (&a.times, a.every, a.until) {
        (Some(t), _, _) => t.clone(),
        (None, Some(e), Some(u)) => {
            positive_time("--every", e)?;
            (0..)
                .map(|k| t0 + k as f64 * e)
                .take_while(|&t| t <= u + 1e-9)
                .collect()
        }
        _ => bail!("give --times t1,t2,… or --every DT --until T"),
    };
    if times.is_empty() || times.windows(2).any(|w| w[1] < w[0]) || times[0] < t0 - 1e-9 {
        bail!("times must be ascending and not before the state's time t = {t0}");
    }
    std::fs::create_dir_all(&a.out)?;
    let bar = progress_bar(true, times.len() as u64, "replicas");
    let cores = Cores::new(a.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let spectra = crate::measure::replicas::spectra_along(
        &mut world,
        &times,
        &opts,
        &cores,
        100,
        |_| {},
        |d, _| bar.set_position(d as u64),
    )?;
    bar.finish_and_clear();
    crate::measure::csv::write_spectra_csv(
        &a.out.join("spectrum.csv"),
        &a.out.join("spectra_summary.csv"),
        &spectra,
    )?;
    println!("t,bin_sum,omega_star/pi,omega_af/pi,peak");
    for s in &spectra {
        println!(
            "{:.2},{:.4},{:.3},{:.3},{:.4}",
            s.t,
            s.bin_sum,
            s.omega_star / std::f64::consts::PI,
            s.omega_af / std::f64::consts::PI,
            s.peak
        );
    }
    Ok(())
}

fn cmd_window(a: WindowArgs) -> Result<()> {
    use crate::measure::rattlers::RattlerRule;
    use std::fmt::Write as _;
    positive_time("--duration", a.duration)?;
    positive_time("--every", a.every)?;
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world)?;
    world.step_n((a.skip / world.dt()).round() as u64);
    std::fs::create_dir_all(&a.out)?;
    let rec = crate::measure::window::record_window(&mut world, a.duration, a.every, |_, _| {});
    let ratt = rec.rattlers(RattlerRule::default());
    let ke = rec.mean_kinetic();
    let mc = rec.mean_contacts();
    let bx = world.bx;
    let d2 = crate::measure::d2min::d2min(
        &rec.pos[0],
        &rec.pos[rec.pos.len() - 1],
        &bx,
        crate::measure::d2min::DEFAULT_CUTOFF,
    );
    let mut g = String::from(
        "grain,class,mean_contacts,kinetic_energy,axis1,axis2,axis3,angle_to_z_deg,d2min\n",
    );
    for i in 0..rec.n_grains() {
        let e = rec.ellipse(i);
        let _ = writeln!(
            g,
            "{i},{},{:.3},{:.4e},{:.4e},{:.4e},{:.4e},{:.2},{}",
            if ratt[i] { "rattler" } else { "backbone" },
            mc[i],
            ke[i],
            e.axes[0],
            e.axes[1],
            e.axes[2],
            e.angle_to_z_deg,
            d2[i].map_or(String::new(), |v| format!("{v:.4e}"))
        );
    }
    std::fs::write(a.out.join("grains.csv"), g)?;
    let mut tr = String::from("grain,t,dx,dy,dz\n");
    for i in 0..rec.n_grains() {
        for (f, d) in rec.relative_trajectory(i).iter().enumerate() {
            let _ = writeln!(
                tr,
                "{i},{:.3},{:.5e},{:.5e},{:.5e}",
                rec.t[f], d.x, d.y, d.z
            );
        }
    }
    std::fs::write(a.out.join("trajectories.csv"), tr)?;
    let (omega, rows) = rec.position_spectra(0);
    let mut mp = String::from("grain,omega,omega_over_pi,power\n");
    for (i, r) in rows.iter().enumerate() {
        for (k, v) in r.iter().enumerate() {
            let _ = writeln!(
                mp,
                "{i},{:.5},{:.5},{:.5e}",
                omega[k],
                omega[k] / std::f64::consts::PI,
                v
            );
        }
    }
    std::fs::write(a.out.join("position_spectra.csv"), mp)?;
    let mut an = String::from("t,mean_deg,sigma_deg2,std_dev_deg,p_theta_5deg_bins\n");
    for f in 0..rec.t.len() {
        let s = rec.angles_at(f, &ratt, 18);
        let _ = writeln!(
            an,
            "{:.3},{:.3},{:.3},{:.3},\"{}\"",
            rec.t[f],
            s.mean,
            s.sigma,
            s.std_dev,
            s.p_theta_field()
        );
    }
    std::fs::write(a.out.join("angles.csv"), an)?;
    let nr = ratt.iter().filter(|r| **r).count();
    let mean_ke = |want: bool| {
        let v: Vec<f64> = (0..ke.len())
            .filter(|&i| ratt[i] == want)
            .map(|i| ke[i])
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let summary = serde_json::json!({
        "t_start": rec.t[0], "t_end": rec.t[rec.t.len() - 1], "frames": rec.t.len(),
        "rattler_rule": RattlerRule::default(),
        "rattler_fraction": nr as f64 / ratt.len().max(1) as f64,
        "backbone_kinetic_energy": mean_ke(false), "rattler_kinetic_energy": mean_ke(true),
    });
    std::fs::write(
        a.out.join("classes.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn cmd_sweep(cmd: SweepCommand) -> Result<()> {
    use crate::studies::sweep::{collect::collect, run_all, task::run_task, Study, StudyDir};
    let binary = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("fault-lab"));
    match cmd {
        SweepCommand::Plan(a) => {
            let study = Study::from_file_with_preset(&a.study, a.preset.as_deref())?;
            let dir = StudyDir { root: a.out };
            let tasks = dir.plan(&study, &binary)?;
            eprintln!(
                "planned {0} tasks in {1}; submit: sbatch {1}/sweep.sbatch (or: seq 0 {2} | parallel {3} sweep task {1} --index {{}})",
                tasks.len(),
                dir.root.display(),
                tasks.len().saturating_sub(1),
                binary.display()
            );
            Ok(())
        }
        SweepCommand::Run(a) => {
            let study = Study::from_file_with_preset(&a.study, a.preset.as_deref())?;
            let dir = StudyDir { root: a.out };
            dir.plan(&study, &binary)?;
            let jobs = a
                .jobs
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let runner = crate::studies::sweep::Runner::Subprocess(binary.clone());
            let r = run_all(&dir, &study, jobs, true, &runner)?;
            eprintln!(
                "{} tasks: {} run now, {} already finished, {} failed; {:.1} s with {jobs} jobs",
                r.tasks,
                r.ran,
                r.skipped,
                r.failures.len(),
                r.wall_s
            );
            for f in &r.failures {
                eprintln!("failed: {f}");
            }
            let c = collect(&dir, &study)?;
            eprintln!(
                "collected {} of {} tasks into {}",
                c.finished,
                c.tasks,
                dir.root.display()
            );
            if !r.failures.is_empty() {
                bail!("{} tasks failed", r.failures.len());
            }
            Ok(())
        }
        SweepCommand::Task(a) => {
            let dir = StudyDir { root: a.dir };
            let study = dir.study()?;
            let tasks = study.tasks();
            let t = tasks.get(a.index).ok_or_else(|| {
                anyhow::anyhow!(
                    "--index {} is out of range: the study has {} tasks (0 … {})",
                    a.index,
                    tasks.len(),
                    tasks.len().saturating_sub(1)
                )
            })?;
            let clock = Instant::now();
            let was_done = dir.is_done(t);
            run_task(&dir, &study, t)?;
            eprintln!(
                "task {} ({}): {} in {:.1} s",
                t.index,
                t.label(),
                if was_done { "already finished" } else { "done" },
                clock.elapsed().as_secs_f64()
            );
            Ok(())
        }
        SweepCommand::Collect(a) => {
            let dir = StudyDir { root: a.dir };
            let study = dir.study()?;
            let c = collect(&dir, &study)?;
            for f in &c.files {
                eprintln!("wrote {}", f.display());
            }
            eprintln!(
                "{} of {} tasks finished; points meeting the regime criterion: {:?}",
                c.finished, c.tasks, c.regime
            );
            Ok(())
        }
    }
}

fn cmd_scan(a: ScanArgs) -> Result<()> {
    use crate::measure::scan::{scan, scan_csv, ScanOptions};
    let forms = match a.forms.as_str() {
        "both" => vec![PerturbationForm::Compressive, PerturbationForm::Sin],
        f => vec![f.parse::<PerturbationForm>()?],
    };
    let pi = std::f64::consts::PI;
    let omegas = crate::measure::scan::omega_grid(a.omega_from, a.omega_to, a.omegas)
        .map_err(|e| anyhow::anyhow!("--omegas/--omega-from/--omega-to: {e}"))?;
    let opts = ScanOptions {
        states: a.states,
        every: a.every,
        omegas,
        forms,
        amplitude: a.amplitude,
        horizon: a.horizon,
        window: a.window,
        jobs: a
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    };
    opts.validate()?;
    let mut world = a.start.world()?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let n_copies = opts.states * (1 + opts.omegas.len() * opts.forms.len());
    let bar = progress_bar(true, n_copies as u64, "scan");
    let clock = Instant::now();
    let never = std::sync::atomic::AtomicBool::new(false);
    let r = scan(&mut world, &opts, |d, _| bar.set_position(d as u64), &never)?;
    bar.finish_and_clear();
    std::fs::write(a.out.join("scan.csv"), scan_csv(&r))?;
    std::fs::write(a.out.join("scan.json"), serde_json::to_string_pretty(&r)?)?;
    crate::studies::sweep::scan::plot(&r, &a.out.join("resonance.png"))?;
    eprintln!(
        "scanned {} copies from {} stick states in {:.0} s; ω_AF = {:.3}π → {}",
        n_copies,
        r.state_times.len(),
        clock.elapsed().as_secs_f64(),
        r.omega_af / pi,
        a.out.display()
    );
    Ok(())
}
