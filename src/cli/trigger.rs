//! `fault-lab trigger`: does shaking the fault bring its failure forward? Twin copies from
//! stick states at phases of the cycle — the control, null twins, copies perturbed over a
//! grid of ω (in units of ω_ring), A, forms and shapes — each run to its next failure; a
//! study file or the options below say what; the folder resumes and is Slurm-ready
//! (`sweep plan` of the same study file).

use crate::engine::state::config::PerturbationForm;
use crate::measure::trigger::Shape;
use crate::studies::trigger::{collect, weakening::WeakeningProtocol};
use crate::studies::trigger::{TriggerDir, TriggerProtocol, TriggerStudy};
use anyhow::{bail, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct TriggerArgs {
    /// A trigger study file (TOML with a `[trigger]` table); the options below build one
    /// when it is not given.
    #[arg(long, conflicts_with_all = ["preset", "state"])]
    pub study: Option<PathBuf>,
    /// The fault: a preset's shipped state (default spec-default)…
    #[arg(long)]
    pub preset: Option<String>,
    /// …or a state file (with --omega-ring).
    #[arg(long, conflicts_with = "preset", requires = "omega_ring")]
    pub state: Option<PathBuf>,
    /// The fault's ω_ring [rad/time] (default: the preset's measured ring).
    #[arg(long)]
    pub omega_ring: Option<f64>,
    /// Cycles of the unperturbed run to branch from.
    #[arg(long, default_value_t = 6)]
    pub cycles: usize,
    /// Phases φ of each cycle (comma-separated, in (0, 1)).
    #[arg(long, value_delimiter = ',', default_values_t = [0.2, 0.5, 0.8, 0.9, 0.95])]
    pub phases: Vec<f64>,
    /// ω in units of ω_ring (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = [0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0])]
    pub omega_over_ring: Vec<f64>,
    /// Do not perturb at Eq. (1)'s ω_AF.
    #[arg(long)]
    pub no_omega_af: bool,
    /// Amplitudes A of p₀ (comma-separated, in (0, 0.2]).
    #[arg(long, value_delimiter = ',', default_values_t = [0.005, 0.01, 0.02, 0.05, 0.1])]
    pub amplitudes: Vec<f64>,
    /// Forms: compressive, sin or both.
    #[arg(long, default_value = "both")]
    pub forms: String,
    /// Shapes: sustained, transient or both.
    #[arg(long, default_value = "both")]
    pub shapes: String,
    /// Periods of a transient train.
    #[arg(long, default_value_t = 10.0)]
    pub periods: f64,
    /// Null twins per branch state.
    #[arg(long, default_value_t = 4)]
    pub null_twins: usize,
    /// Cap of a copy: this multiple of the control's remaining time to failure.
    #[arg(long, default_value_t = 2.0)]
    pub cap_factor: f64,
    /// Failures followed after the first by the control and the copies at ω_ring and the
    /// largest A (memory).
    #[arg(long, default_value_t = 2)]
    pub follow: usize,
    /// Largest estimated cost of the copies [core-hours].
    #[arg(long, default_value_t = 12.0)]
    pub budget_core_hours: f64,
    /// Add the sustained weakening runs (20 failures per point, ω = 0.25 … 4 ω_ring and ω_AF,
    /// A = 0.05 and 0.02, compressive).
    #[arg(long)]
    pub weakening: bool,
    /// Copies at a time (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Plan only: run the branching, write the states, the task list and the Slurm array
    /// script (`sbatch DIR/sweep.sbatch`), run no copies.
    #[arg(long)]
    pub plan_only: bool,
    /// Output folder (a rerun resumes it).
    #[arg(long)]
    pub out: PathBuf,
}

fn forms(s: &str) -> Result<Vec<PerturbationForm>> {
    Ok(match s {
        "both" => vec![PerturbationForm::Compressive, PerturbationForm::Sin],
        f => vec![f.parse::<PerturbationForm>()?],
    })
}

fn shapes(s: &str) -> Result<Vec<Shape>> {
    Ok(match s {
        "both" => vec![Shape::Sustained, Shape::Transient],
        f => vec![f.parse::<Shape>().map_err(anyhow::Error::msg)?],
    })
}

impl TriggerArgs {
    fn study(&self) -> Result<TriggerStudy> {
        if let Some(path) = &self.study {
            return TriggerStudy::from_file(path);
        }
        let preset = match (&self.preset, &self.state) {
            (Some(p), _) => Some(p.clone()),
            (None, None) => Some("spec-default".to_string()),
            (None, Some(_)) => None,
        };
        let s = TriggerStudy {
            name: format!("trigger-{}", preset.as_deref().unwrap_or("state")),
            description: String::new(),
            preset,
            state: self.state.clone(),
            trigger: TriggerProtocol {
                cycles: self.cycles,
                phases: self.phases.clone(),
                omega_over_ring: self.omega_over_ring.clone(),
                omega_af: !self.no_omega_af,
                amplitudes: self.amplitudes.clone(),
                forms: forms(&self.forms)?,
                shapes: shapes(&self.shapes)?,
                periods: self.periods,
                null_twins: self.null_twins,
                cap_factor: self.cap_factor,
                follow: self.follow,
                omega_ring: self.omega_ring,
                budget_core_hours: self.budget_core_hours,
                ..TriggerProtocol::default()
            },
            weakening: self.weakening.then(WeakeningProtocol::default),
        };
        s.check()?;
        Ok(s)
    }
}

/// Plan (or resume) the study in `dir`, run its unfinished tasks here unless `plan_only`,
/// and collect.
pub(super) fn run_trigger_study(
    study: &TriggerStudy,
    dir: &TriggerDir,
    jobs: usize,
    plan_only: bool,
) -> Result<()> {
    let binary = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("fault-lab"));
    let never = std::sync::atomic::AtomicBool::new(false);
    let clock = std::time::Instant::now();
    let plan = dir.make_plan(study, &binary, &never)?;
    let n = TriggerDir::tasks(&plan).len();
    eprintln!(
        "planned {} branch states ({} missing) and {} weakening points in {}: about {:.1} core-hours; the branching run saw {} failures in {:.0} time units ({:.0} s)",
        plan.branches.len(),
        plan.missing.len(),
        plan.weakening.len(),
        dir.root.display(),
        plan.estimate_core_hours,
        plan.failures.len(),
        plan.run_time,
        clock.elapsed().as_secs_f64()
    );
    if plan_only {
        eprintln!(
            "submit: sbatch {0}/sweep.sbatch (or: seq 0 {1} | parallel {2} sweep task {0} --index {{}}); then: {2} sweep collect {0}",
            dir.root.display(),
            n.saturating_sub(1),
            binary.display()
        );
        return Ok(());
    }
    let (ran, failed) = dir.run_all(jobs, Some(&binary), true, &never)?;
    for f in &failed {
        eprintln!("failed: {f}");
    }
    let c = collect(dir)?;
    eprintln!(
        "{ran} tasks run now ({} failed); {} of {} finished; {:.0} s; wrote {}",
        failed.len(),
        c.finished,
        c.tasks,
        clock.elapsed().as_secs_f64(),
        c.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    if !failed.is_empty() {
        bail!("{} tasks failed", failed.len());
    }
    Ok(())
}

pub(super) fn cmd_trigger(a: TriggerArgs) -> Result<()> {
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if !(1..=256).contains(&jobs) {
        bail!("--jobs must be in [1, 256] (got {jobs})");
    }
    let study = a.study()?;
    run_trigger_study(&study, &TriggerDir { root: a.out }, jobs, a.plan_only)
}
