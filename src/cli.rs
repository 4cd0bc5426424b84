//! The `fault-lab` command line: argument parsing and the subcommands. The binary's `main`
//! only calls [`main`].

use crate::config::{Config, PerturbationForm};
use crate::run::{progress_bar, run, RunOptions};
use crate::sim::lammps::{import_data, DeckState};
use crate::sim::prepare::prepare;
use crate::sim::{state_io, World};
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A 3D granular fault lab: stick-slip, acoustic fluidization, replicas, spectra.
/// Units: mass m, length d (grain diameter), time sqrt(m/k_m).
#[derive(Debug, Parser)]
#[command(name = "fault-lab", version, about, long_about = None)]
pub struct Cli {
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
    /// Start running at once (default: paused).
    #[arg(long)]
    pub running: bool,
    /// Simulation threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Directory of the UI files (default: the source tree's `static/`).
    #[arg(long)]
    pub static_dir: Option<PathBuf>,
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
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Where a run starts from.
#[derive(Debug, Args, Clone, Default)]
pub struct StartArgs {
    /// State file to start from (default: the shipped prepared state).
    #[arg(long, conflicts_with = "lammps_data")]
    pub state: Option<PathBuf>,
    /// LAMMPS data file (atom_style sphere; types 1 grains, 2 bottom, 3 top) to start from.
    #[arg(long)]
    pub lammps_data: Option<PathBuf>,
    /// The deck's tether/back-face values (`variable zbw|ztw0|zcr|t_r|xt_r equal …`).
    #[arg(long, requires = "lammps_data")]
    pub lammps_state: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl StartArgs {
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
            return Ok(World::new(cfg, layout)?);
        }
        let mut w =
            match &self.state {
                Some(p) => state_io::load(p)
                    .with_context(|| format!("cannot load state {}", p.display()))?,
                None => crate::shipped::default_world()
                    .context("the shipped default state is unusable")?,
            };
        if self.config.given() {
            let cfg = self.config.load(w.config.clone())?;
            w.apply_config(cfg)?;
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
    pub fn apply(&self, w: &mut World) -> Result<()> {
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
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Worker threads (default 1).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 20_000)]
    pub steps: u64,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 2_000)]
    pub warmup: u64,
    /// State to bench (default: the shipped state).
    #[arg(long)]
    pub state: Option<PathBuf>,
}

/// Run `f` on a rayon pool with `threads` threads (all cores when `None`).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        b = b.num_threads(n);
    }
    let pool = b.build().context("cannot start the thread pool")?;
    Ok(pool.install(f))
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
    }
}

fn cmd_serve(a: ServeArgs) -> Result<()> {
    let world = a.start.world()?;
    let recorder = match &a.record {
        Some(p) => Some(crate::record::Recorder::create(p)?),
        None => None,
    };
    let static_dir = a
        .static_dir
        .clone()
        .unwrap_or_else(crate::server::default_static_dir);
    if !static_dir.join("index.html").is_file() {
        bail!(
            "no UI at {} (index.html missing); pass --static-dir",
            static_dir.display()
        );
    }
    let (handle, join) = crate::worker::spawn(
        world,
        crate::worker::WorkerOptions {
            threads: a.threads,
            start_running: a.running,
            recorder,
        },
    )?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(crate::server::serve(
        handle,
        join,
        crate::server::ServeOptions {
            host: a.host.unwrap_or_else(|| "127.0.0.1".into()),
            port: a.port,
            static_dir,
        },
    ))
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
    let world = with_threads(a.threads, || {
        prepare(&cfg, |stage, done, n| {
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
    })??;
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
    };
    let summary = with_threads(a.threads, || run(&mut world, &opts))??;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn cmd_bench(a: BenchArgs) -> Result<()> {
    let mut world = match &a.state {
        Some(p) => state_io::load(p)?,
        None => crate::shipped::default_world()?,
    };
    let n = world.particles.len();
    let (warm, timed, builds) = with_threads(Some(a.threads), || {
        let c = Instant::now();
        world.step_n(a.warmup);
        let warm = c.elapsed().as_secs_f64();
        let b0 = world.neighbors.builds;
        let c = Instant::now();
        world.step_n(a.steps);
        (warm, c.elapsed().as_secs_f64(), world.neighbors.builds - b0)
    })?;
    let sps = a.steps as f64 / timed;
    println!(
        "bench: {} spheres ({} grains), {} threads, {} warm-up steps in {:.2} s, {} steps in {:.3} s, {} neighbour rebuilds",
        n, world.n_grains, a.threads, a.warmup, warm, a.steps, timed, builds
    );
    println!("timesteps_per_s={sps:.1}");
    println!("particle_steps_per_s={:.0}", sps * n as f64);
    Ok(())
}

/// Path helper: `DIR/final_state.flstate`.
pub fn final_state_path(dir: &Path) -> PathBuf {
    dir.join(format!("final_state.{}", state_io::EXTENSION))
}
