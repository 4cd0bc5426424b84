//! The `fault-lab` command line. This file holds the top-level [`Command`] enum and the
//! argument groups the subcommands share (configuration, start state, perturbation); each
//! subcommand, or family of them, has its own file with its arguments beside the function
//! that runs it. The binary's `main` only calls [`main`].

mod analyze;
mod bench;
mod cycle;
mod export;
mod modes;
mod prepare;
mod presets;
mod recording;
mod reproduce;
mod ringdown;
mod run;
mod scan;
mod serve;
mod spectrum;
mod sweep;
mod trigger;

pub use analyze::{AnalyzeCommand, WindowArgs};
pub use bench::BenchArgs;
pub use cycle::CycleArgs;
pub use export::ExportArgs;
pub use modes::ModesArgs;
pub use prepare::PrepareArgs;
pub use recording::RecordingCommand;
pub use reproduce::ReproduceArgs;
pub use ringdown::RingdownArgs;
pub use run::RunArgs;
pub use scan::ScanArgs;
pub use serve::ServeArgs;
pub use spectrum::SpectrumArgs;
pub use sweep::{SweepCollectArgs, SweepCommand, SweepPlanArgs, SweepRunArgs, SweepTaskArgs};
pub use trigger::TriggerArgs;

use crate::engine::io::lammps::{import_data, DeckState};
use crate::engine::state::config::{Config, PerturbationForm};
use crate::engine::{io::state_io, World};
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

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
    /// The fault's own frequency: knock stuck copies (drive stopped) and fit the ring of the
    /// bottom plate's normal force (ω_ring, Γ, Q), beside Eq. (1)'s ω_AF.
    Ringdown(RingdownArgs),
    /// The normal modes of a stuck state (the contact network linearised): frequencies,
    /// damping, participation, and the modes a knock excites.
    Modes(ModesArgs),
    /// The song along the stick-slip cycle: the seismogram's song share and amplitude and
    /// Eq. (2)'s Ĉ near ω_ring (as written, its fluctuation, its z-components) binned by the
    /// time to the next slip and since the last, mean ± se over slips.
    Cycle(CycleArgs),
    /// Dynamic triggering on twin copies: from stick states at phases of the cycle, the
    /// control, null twins (the chaos floor) and copies shaken over a grid of ω/ω_ring, A,
    /// forms and shapes, each run to its next failure; clock advances, thresholds,
    /// weakening (`--weakening`). Slurm-ready (`--plan-only`, or `sweep plan` of a study file).
    Trigger(TriggerArgs),
    /// Session recordings (.rrd): what they hold.
    #[command(subcommand)]
    Recording(RecordingCommand),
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
    /// Lay the start this many times end to end along x (1 to 100): a fault that many
    /// times longer at the same height, its contact histories at zero (see
    /// `World::tiled_along_x`). For timing and scaling runs, and for exporting a long fault.
    #[arg(long, default_value_t = 1)]
    pub tile: usize,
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

    /// The fault's measured resonance for this start: its preset's `ringdown` figure when the
    /// start is a preset's shipped state as shipped (a `--config` change or zeroed histories
    /// make another fault, which nobody has rung); none otherwise.
    pub(crate) fn measured_ring(&self) -> Option<crate::engine::io::shipped::MeasuredRing> {
        if self.config.given() || self.zero_histories || self.tile != 1 {
            return None;
        }
        crate::engine::io::shipped::preset(&self.preset_name()?)
            .ok()?
            .ring
    }

    /// Build the starting world.
    pub fn world(&self) -> Result<World> {
        self.world_with_origin().map(|(w, _)| w)
    }

    /// The starting world and where it comes from, in words (a recording's `origin`): the
    /// preset, the state or LAMMPS file, or the parent recording with the checkpoint's time,
    /// step and check sum; with the configuration changes given.
    pub(crate) fn world_with_origin(&self) -> Result<(World, String)> {
        let (w, mut origin) = self.start_world()?;
        if self.config.given() {
            origin.push_str(" with configuration changes (see the model)");
        }
        if self.zero_histories {
            origin.push_str(", contact histories zeroed");
        }
        if self.tile != 1 {
            origin.push_str(&format!(
                ", laid {} times along x (contact histories zeroed)",
                self.tile
            ));
        }
        Ok((w, origin))
    }

    fn start_world(&self) -> Result<(World, String)> {
        if let Some(data) = &self.lammps_data {
            let base = self.config.load(Config::default())?;
            let text = crate::engine::io::read_text_capped(data)
                .with_context(|| format!("cannot read {}", data.display()))?;
            let deck = match &self.lammps_state {
                Some(p) => Some(DeckState::parse(
                    &crate::engine::io::read_text_capped(p)
                        .with_context(|| format!("cannot read {}", p.display()))?,
                )?),
                None => None,
            };
            let (cfg, layout) = import_data(&text, &base, deck.as_ref())?;
            let mut w = World::new(cfg, layout)?;
            // ids stay the data file's order; indices go bottom-up (the fast layout)
            w.number_grains_by_height();
            return Ok((w, format!("LAMMPS data file {}", data.display())));
        }
        if let Some(at) = self.at {
            if !at.is_finite() || at.abs() > 1e12 {
                bail!("--at must be a time in time units with |at| ≤ 10¹² (the API's bound), not {at:e}");
            }
        }
        let (mut w, origin) = match (&self.from_recording, &self.state, &self.preset) {
            (Some(rec), _, _) => {
                let (w, c) = crate::lab::recording::resume_from(rec, self.at)?;
                eprintln!(
                    "continuing {} from checkpoint {} at t = {} (step {})",
                    rec.display(),
                    c.index,
                    c.t,
                    c.step
                );
                let name = rec.file_name().map_or_else(
                    || rec.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                );
                let origin = format!(
                    "continues recording {name}: checkpoint {} at t = {} (step {}, check sum {:016x})",
                    c.index, c.t, c.step, c.checksum
                );
                (w, origin)
            }
            (None, Some(p), _) => (
                state_io::load(p).with_context(|| format!("cannot load state {}", p.display()))?,
                format!("state file {}", p.display()),
            ),
            (None, None, Some(name)) => (preset_world(name)?, format!("preset {name}")),
            (None, None, None) => (
                crate::engine::io::shipped::default_world()
                    .context("the shipped default state is unusable")?,
                "preset spec-default".to_string(),
            ),
        };
        if self.config.given() {
            let cfg = self.config.load(w.config.clone())?;
            w.apply_config(cfg)?;
        }
        if self.zero_histories {
            w.forget_contact_histories();
        }
        if self.tile != 1 {
            w = w
                .tiled_along_x(self.tile)
                .map_err(|e| anyhow::anyhow!("--tile: {e}"))?;
        }
        Ok((w, origin))
    }
}

/// Perturbation options.
#[derive(Debug, Args, Clone, Default)]
pub struct PerturbArgs {
    /// Relative amplitude A of the pressure perturbation (0–0.2); switches it on.
    #[arg(long)]
    pub perturb_amplitude: Option<f64>,
    /// Angular frequency ω: a number [rad/time], `af` (Eq. (1)'s ω_AF from the current Lz,
    /// the default) or `ring` (the preset's measured ω_ring, `fault-lab presets`).
    #[arg(long)]
    pub perturb_omega: Option<OmegaChoice>,
    /// Form: compressive (p₀(1 + A(1 − cos ωt)/2), default) or sin (p₀(1 + A sin ωt)).
    #[arg(long)]
    pub perturb_form: Option<PerturbationForm>,
}

impl PerturbArgs {
    /// Apply to a world (if an amplitude was given) built from `start`, whose measured ω_ring
    /// `ring` stands for.
    pub(crate) fn apply(&self, w: &mut World, start: &StartArgs) -> Result<()> {
        if self.perturb_amplitude.is_none()
            && (self.perturb_omega.is_some() || self.perturb_form.is_some())
        {
            bail!("--perturb-omega/--perturb-form need --perturb-amplitude");
        }
        if let Some(a) = self.perturb_amplitude {
            let omega = match self.perturb_omega {
                None | Some(OmegaChoice::Af) => w.omega_af(),
                Some(OmegaChoice::Value(v)) => v,
                Some(OmegaChoice::Ring) => ring_of(start)?,
            };
            let form = self.perturb_form.unwrap_or_default();
            w.perturbation
                .set(form, a, omega)
                .map_err(|e| anyhow::anyhow!("perturbation: {e}"))?;
        }
        Ok(())
    }
}

/// A perturbation's ω as the command line gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OmegaChoice {
    /// Eq. (1)'s ω_AF.
    Af,
    /// The preset's measured ω_ring.
    Ring,
    /// This many rad/time.
    Value(f64),
}

impl std::str::FromStr for OmegaChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "af" => Ok(Self::Af),
            "ring" => Ok(Self::Ring),
            v => v.parse().map(Self::Value).map_err(|_| {
                format!("{v:?}: give a number [rad/time], `af` (Eq. (1)) or `ring` (the measured ω_ring)")
            }),
        }
    }
}

/// The measured ω_ring of a start [rad/time], or why there is none.
fn ring_of(start: &StartArgs) -> Result<f64> {
    if let Some(r) = start.measured_ring() {
        return Ok(r.omega);
    }
    match start.preset_name() {
        None => bail!(
            "--perturb-omega ring: this start is no preset, so its ω_ring is not known; measure it \
             (`fault-lab ringdown --state S --out DIR`) and give the number"
        ),
        Some(name) if start.config.given() || start.zero_histories => bail!(
            "--perturb-omega ring: preset {name}'s ω_ring was measured on its configuration as \
             shipped; with --config/--set or --zero-histories it is another fault: measure it \
             (`fault-lab ringdown`) and give the number"
        ),
        Some(name) => bail!(
            "--perturb-omega ring: preset {name} has no measured ω_ring yet (`fault-lab ringdown --preset {name}`)"
        ),
    }
}

/// The shipped prepared world of a named preset.
fn preset_world(name: &str) -> Result<World> {
    crate::engine::io::shipped::preset(name)
        .map_err(anyhow::Error::msg)?
        .world()
        .with_context(|| format!("the shipped state of preset {name} is unusable"))
}

/// Threads that step one world (`--threads`): 1 to 64, of which a world uses at most its
/// shares (2 up to 3 071 grains, one more per 1 024 grains, at most 16); every core this
/// process may use, up to 16, when not given.
fn step_threads(threads: Option<usize>) -> Result<usize> {
    use crate::engine::step::shares::MAX_SHARES;
    use crate::engine::step::stepper::MAX_STEP_THREADS;
    match threads {
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get().min(MAX_SHARES))),
        Some(n @ 1..=MAX_STEP_THREADS) => Ok(n),
        Some(n) => bail!(
            "--threads must be 1 to {MAX_STEP_THREADS} (a world steps on at most its shares: 2 up to 3 071 grains, at most {MAX_SHARES}; got {n})"
        ),
    }
}

/// Longest time any command-line option may ask for [time units]: 10⁷, about a week of one
/// core's stepping here.
pub(crate) const MAX_CLI_TIME: f64 = 1e7;

fn positive_time(name: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0 && v <= MAX_CLI_TIME) {
        bail!(
            "{name} must be a number in (0, {MAX_CLI_TIME:e}] time units (got {})",
            crate::measure::shown(v)
        );
    }
    Ok(())
}

/// The command a command line asks for. Without a subcommand it is `serve`, parsed by clap
/// from the same line with `serve` inserted, so the bare binary and `fault-lab serve` share
/// one definition of every default.
pub(crate) fn parse_command<I, T>(args: I) -> Result<Command, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(Into::into).collect();
    if let Some(command) = Cli::try_parse_from(&args)?.command {
        return Ok(command);
    }
    let mut serve = args;
    serve.insert(serve.len().min(1), "serve".into());
    match Cli::try_parse_from(serve)?.command {
        Some(command) => Ok(command),
        None => Err(clap::Error::raw(
            clap::error::ErrorKind::MissingSubcommand,
            "no subcommand",
        )),
    }
}

/// Entry point of the binary.
pub fn main() -> Result<()> {
    let command = parse_command(std::env::args_os()).unwrap_or_else(|e| e.exit());
    match command {
        Command::Serve(a) => serve::cmd_serve(a),
        Command::Prepare(a) => prepare::cmd_prepare(a),
        Command::Run(a) => run::cmd_run(a),
        Command::Bench(a) => bench::cmd_bench(a),
        Command::Spectrum(a) => spectrum::cmd_spectrum(a),
        Command::Analyze(AnalyzeCommand::Window(a)) => analyze::cmd_window(a),
        Command::ExportLammps(a) => export::cmd_export(a),
        Command::Sweep(s) => sweep::cmd_sweep(s),
        Command::Presets => presets::cmd_presets(),
        Command::Scan(a) => scan::cmd_scan(a),
        Command::Recording(RecordingCommand::Info { path, json }) => {
            recording::recording_info(&path, json)
        }
        Command::Reproduce(a) => reproduce::cmd_reproduce(a),
        Command::Ringdown(a) => ringdown::cmd_ringdown(a),
        Command::Cycle(a) => cycle::cmd_cycle(a),
        Command::Modes(a) => modes::cmd_modes(a),
        Command::Trigger(a) => trigger::cmd_trigger(a),
    }
}

#[cfg(test)]
mod tests {
    use super::parse_command;

    /// The bare binary is `fault-lab serve`, every argument clap defaults included (the
    /// default port 8080, host 127.0.0.1, one stepping thread, the checkpoint interval).
    #[test]
    fn the_bare_command_is_serve_with_its_defaults() {
        let bare = parse_command(["fault-lab"]).expect("bare");
        let serve = parse_command(["fault-lab", "serve"]).expect("serve");
        assert_eq!(format!("{bare:?}"), format!("{serve:?}"));
        let super::Command::Serve(a) = bare else {
            panic!("not serve: {bare:?}")
        };
        assert_eq!(
            (a.host.as_deref(), a.port, a.threads, a.running),
            (Some("127.0.0.1"), 8080, 1, false)
        );
        assert!(a.checkpoint_every > 0.0);
    }
}
