//! Trigger studies: does shaking the fault bring its failure forward? One TOML file names the
//! fault (a preset, or a state file with its ω_ring), the branching (cycles and phases) and
//! the copies of each branch state (null twins, the perturbations' ω grid in units of the
//! fault's ω_ring, amplitudes, forms and shapes, the cap), and optionally the sustained
//! weakening runs. It plans into a folder like a parameter study — the branching run once,
//! then one task per branch state and one per weakening point, each resumable copy by copy —
//! so that `sweep plan` turns it into a Slurm array and `sweep collect` gathers it
//! (`collect`), and `fault-lab trigger` runs it here.
//!
//! ```toml
//! name = "trigger-spec-default"
//! preset = "spec-default"
//! [trigger]
//! cycles = 6
//! phases = [0.8, 0.9, 0.95]
//! omega_over_ring = [0.5, 1.0, 2.0]
//! omega_af = true
//! amplitudes = [0.02, 0.05, 0.1]
//! [weakening]
//! omega_over_ring = [0.25, 0.5, 1.0, 2.0, 4.0]
//! amplitudes = [0.05]
//! failures = 20
//! ```
//!
//! Layer: a study (engine, measurements, plotters); nothing of the lab.

pub mod collect;
pub(crate) mod figures;
pub mod reuse;
pub mod status;
pub mod weakening;

use crate::engine::io::state_io;
use crate::engine::state::config::{PerturbationForm, MAX_PERTURBATION_AMPLITUDE};
use crate::engine::World;
use crate::measure::trigger::{
    branch_run, run_copy, Branch, BranchResult, CopyKind, CopyLimits, CopyOutcome, CopySpec, Shape,
};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// The study file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriggerStudy {
    /// Short name.
    pub name: String,
    /// What it asks (free text).
    #[serde(default)]
    pub description: String,
    /// The fault: a preset's shipped state…
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// …or a state file (then `trigger.omega_ring` is needed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<PathBuf>,
    /// The branches and their copies.
    pub trigger: TriggerProtocol,
    /// The sustained weakening runs, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weakening: Option<weakening::WeakeningProtocol>,
}

/// The branching and each branch's copies (defaults: the full grid).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriggerProtocol {
    /// Cycles of the unperturbed run to branch from (default 6).
    pub cycles: usize,
    /// Phases φ of each cycle (default 0.2, 0.5, 0.8, 0.9, 0.95).
    pub phases: Vec<f64>,
    /// Perturbation frequencies in units of the fault's ω_ring (default 0.25 … 3).
    pub omega_over_ring: Vec<f64>,
    /// Also perturb at Eq. (1)'s ω_AF of the branch state (default true).
    pub omega_af: bool,
    /// Relative amplitudes A of p₀ (default 0.005 … 0.1).
    pub amplitudes: Vec<f64>,
    /// Forms (default both).
    pub forms: Vec<PerturbationForm>,
    /// Shapes (default sustained and transient).
    pub shapes: Vec<Shape>,
    /// Periods of a transient train (default 10).
    pub periods: f64,
    /// Null twins per branch (default 4).
    pub null_twins: usize,
    /// A copy is censored at this multiple of the control's remaining time to failure…
    pub cap_factor: f64,
    /// …but never before this long after the branch [time] (default 50).
    pub min_cap: f64,
    /// Failures followed after the first (memory; default 2) by the control and the copies
    /// at `follow_omega_over_ring` × `follow_amplitudes` (every form and shape).
    pub follow: usize,
    /// See `follow` (default [1]: at ω_ring).
    pub follow_omega_over_ring: Vec<f64>,
    /// See `follow` (default: the largest amplitude).
    pub follow_amplitudes: Vec<f64>,
    /// A followed failure not seen within this multiple of the run's mean cycle is
    /// censored (default 3).
    pub follow_cap_cycles: f64,
    /// The fault's ω_ring [rad/time] (default: the preset's measured ring).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub omega_ring: Option<f64>,
    /// The branching run stops after this long without enough failures [time] (default
    /// 20 000).
    pub max_run: f64,
    /// Largest estimated cost of the copies [core-hours] (default 12); a grid beyond it is
    /// refused naming its cost.
    pub budget_core_hours: f64,
}

impl Default for TriggerProtocol {
    fn default() -> Self {
        Self {
            cycles: 6,
            phases: vec![0.2, 0.5, 0.8, 0.9, 0.95],
            omega_over_ring: vec![0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0],
            omega_af: true,
            amplitudes: vec![0.005, 0.01, 0.02, 0.05, 0.1],
            forms: vec![PerturbationForm::Compressive, PerturbationForm::Sin],
            shapes: vec![Shape::Sustained, Shape::Transient],
            periods: 10.0,
            null_twins: 4,
            cap_factor: 2.0,
            min_cap: 50.0,
            follow: 2,
            follow_omega_over_ring: vec![1.0],
            follow_amplitudes: Vec::new(),
            follow_cap_cycles: 3.0,
            omega_ring: None,
            max_run: 20_000.0,
            budget_core_hours: 12.0,
        }
    }
}

/// Largest number of branch states a study may plan.
const MAX_BRANCHES: usize = 2_000;
/// Largest number of copies per branch.
const MAX_COPIES: usize = 5_000;

impl TriggerProtocol {
    /// Check every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        let finite_in = |name: &str, v: f64, lo: f64, hi: f64, open_lo: bool| -> Result<()> {
            let ok = v.is_finite() && v <= hi && if open_lo { v > lo } else { v >= lo };
            if !ok {
                let l = if open_lo { "(" } else { "[" };
                bail!("trigger.{name}: {v} is not in {l}{lo}, {hi}]");
            }
            Ok(())
        };
        if !(1..=200).contains(&self.cycles) {
            bail!("trigger.cycles must be in [1, 200] (got {})", self.cycles);
        }
        if self.phases.is_empty() {
            bail!("trigger.phases: the list is empty");
        }
        for &p in &self.phases {
            if !(p.is_finite() && p > 0.0 && p < 1.0) {
                bail!("trigger.phases: {p} is not in (0, 1): a phase lies between the last failure's end (0) and the next failure's start (1)");
            }
        }
        if self.omega_over_ring.is_empty() && !self.omega_af {
            bail!("trigger.omega_over_ring: the list is empty and omega_af is false: no ω to perturb at");
        }
        for &w in self
            .omega_over_ring
            .iter()
            .chain(&self.follow_omega_over_ring)
        {
            finite_in("omega_over_ring", w, 0.0, 50.0, true)?;
        }
        if self.amplitudes.is_empty() {
            bail!("trigger.amplitudes: the list is empty");
        }
        for &a in self.amplitudes.iter().chain(&self.follow_amplitudes) {
            finite_in("amplitudes", a, 0.0, MAX_PERTURBATION_AMPLITUDE, true)?;
        }
        if self.forms.is_empty() || self.shapes.is_empty() {
            bail!("trigger.forms and trigger.shapes must not be empty");
        }
        finite_in("periods", self.periods, 0.0, 1000.0, true)?;
        if !(1..=32).contains(&self.null_twins) {
            bail!(
                "trigger.null_twins must be in [1, 32] (got {}): the chaos floor needs at least one",
                self.null_twins
            );
        }
        finite_in("cap_factor", self.cap_factor, 1.0, 20.0, false)?;
        finite_in("min_cap", self.min_cap, 0.0, 1e5, false)?;
        if self.follow > 10 {
            bail!("trigger.follow must be at most 10 (got {})", self.follow);
        }
        finite_in(
            "follow_cap_cycles",
            self.follow_cap_cycles,
            1.0,
            20.0,
            false,
        )?;
        if let Some(w) = self.omega_ring {
            finite_in("omega_ring", w, 0.0, 1000.0, true)?;
        }
        finite_in("max_run", self.max_run, 1.0, 1e6, false)?;
        finite_in("budget_core_hours", self.budget_core_hours, 0.0, 1e6, true)?;
        let copies = self.copies(1.0, 1.0).len();
        if copies > MAX_COPIES {
            bail!("the grid has {copies} copies per branch, more than {MAX_COPIES}");
        }
        Ok(())
    }

    /// The amplitudes the memory subset follows (the largest when none is given).
    fn follow_amplitudes(&self) -> Vec<f64> {
        if self.follow_amplitudes.is_empty() {
            let max = self.amplitudes.iter().copied().fold(f64::NAN, f64::max);
            vec![max]
        } else {
            self.follow_amplitudes.clone()
        }
    }

    /// The copies of a branch whose ω_ring and ω_AF are given [rad/time], in a fixed order:
    /// the control, the null twins, then the grid (ω, A, form, shape).
    pub fn copies(&self, omega_ring: f64, omega_af: f64) -> Vec<CopySpec> {
        let follow_a = self.follow_amplitudes();
        let mut out = vec![CopySpec {
            kind: CopyKind::Control,
            follow: self.follow,
        }];
        out.extend((0..self.null_twins).map(|twin| CopySpec {
            kind: CopyKind::Null { twin },
            follow: 0,
        }));
        let mut omegas: Vec<(f64, bool)> = self
            .omega_over_ring
            .iter()
            .map(|&m| (m * omega_ring, self.follow_omega_over_ring.contains(&m)))
            .collect();
        if self.omega_af {
            omegas.push((omega_af, false));
        }
        for &(omega, follow_w) in &omegas {
            for &amplitude in &self.amplitudes {
                for &form in &self.forms {
                    for &shape in &self.shapes {
                        let follow = follow_w && follow_a.contains(&amplitude);
                        out.push(CopySpec {
                            kind: CopyKind::Perturbed {
                                form,
                                omega,
                                amplitude,
                                shape,
                            },
                            follow: if follow { self.follow } else { 0 },
                        });
                    }
                }
            }
        }
        out
    }
}

impl TriggerStudy {
    /// Parse and check a study file's text.
    pub fn from_toml(text: &str) -> Result<Self> {
        let s: Self = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
        s.check()?;
        Ok(s)
    }

    /// Read and check a study file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = crate::engine::io::read_text_capped(path)
            .map_err(|e| anyhow::anyhow!("cannot read study {e}"))?;
        Self::from_toml(&text).with_context(|| format!("study {}", path.display()))
    }

    /// Every check that can be made before running.
    pub fn check(&self) -> Result<()> {
        match (&self.preset, &self.state) {
            (Some(_), Some(_)) => bail!("give a preset or a state, not both"),
            (None, None) => bail!("give the fault: preset = \"…\" or state = \"file.flstate\""),
            (Some(p), None) => {
                crate::engine::io::shipped::preset(p).map_err(anyhow::Error::msg)?;
            }
            (None, Some(_)) if self.trigger.omega_ring.is_none() => bail!(
                "trigger.omega_ring: a state file's ω_ring is not known; measure it (`fault-lab ringdown --state S`) and give it"
            ),
            _ => {}
        }
        self.trigger.validate()?;
        if let Some(w) = &self.weakening {
            w.validate()?;
        }
        Ok(())
    }

    /// The start state.
    pub fn world(&self) -> Result<World> {
        match (&self.preset, &self.state) {
            (Some(p), _) => crate::engine::io::shipped::preset(p)
                .map_err(anyhow::Error::msg)?
                .world()
                .with_context(|| format!("the shipped state of preset {p}")),
            (None, Some(s)) => state_io::load(s).with_context(|| format!("state {}", s.display())),
            (None, None) => bail!("the study names no fault"),
        }
    }

    /// The fault's ω_ring [rad/time] and where it comes from.
    pub fn omega_ring(&self) -> Result<(f64, String)> {
        if let Some(w) = self.trigger.omega_ring {
            return Ok((w, "given in the study".into()));
        }
        let name = self
            .preset
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("trigger.omega_ring is needed"))?;
        let p = crate::engine::io::shipped::preset(name).map_err(anyhow::Error::msg)?;
        match p.ring {
            Some(r) => Ok((r.omega, format!("preset {name}: {}", r.measured_with))),
            None => bail!("preset {name} has no measured ω_ring; give trigger.omega_ring"),
        }
    }
}

/// What the branching run found and what the study's tasks are: `branches.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The fault's ω_ring [rad/time].
    pub omega_ring: f64,
    /// Where it comes from.
    pub omega_ring_source: String,
    /// The run's failures: (start, end, Δx [d], Δμ) of each.
    pub failures: Vec<crate::measure::slips::Slip>,
    /// The branch states, in task order.
    pub branches: Vec<PlannedBranch>,
    /// (cycle, phase) asked for with no stick state before the cycle's failure.
    pub missing: Vec<(usize, f64)>,
    /// The branching run's time units and CPU seconds (wall seconds where CPU time cannot
    /// be read): its speed estimates the copies'.
    pub run_time: f64,
    /// See `run_time`.
    pub run_wall_s: f64,
    /// Estimated cost of every task [core-hours].
    pub estimate_core_hours: f64,
    /// Weakening points, in task order after the branches.
    pub weakening: Vec<weakening::WeakeningPoint>,
}

/// A planned branch state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedBranch {
    /// Its place in the run.
    pub branch: Branch,
    /// Eq. (1)'s ω_AF of the state [rad/time].
    pub omega_af: f64,
    /// Its state file, relative to the study folder.
    pub state: String,
    /// Copies.
    pub copies: usize,
    /// Estimated cost [core-hours].
    pub estimate_core_hours: f64,
}

/// A study folder: `study.toml`, `branches.json`, `branches/`, `tasks/branch-NNNN/`,
/// `tasks/weakening-NNNN/`, `sweep.sbatch`, and what `collect` writes.
#[derive(Debug, Clone)]
pub struct TriggerDir {
    /// The folder.
    pub root: PathBuf,
}

/// A task of a trigger study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// The copies of branch `k`.
    Branch(usize),
    /// Weakening point `k`.
    Weakening(usize),
}

impl TriggerDir {
    fn study_file(&self) -> PathBuf {
        self.root.join("study.toml")
    }
    fn plan_file(&self) -> PathBuf {
        self.root.join("branches.json")
    }
    /// The folder of a task.
    pub fn task_dir(&self, t: Task) -> PathBuf {
        self.root.join("tasks").join(match t {
            Task::Branch(k) => format!("branch-{k:04}"),
            Task::Weakening(k) => format!("weakening-{k:04}"),
        })
    }
    /// A task's finished result.
    pub fn result_file(&self, t: Task) -> PathBuf {
        self.task_dir(t).join("result.json")
    }

    /// The study kept in the folder.
    pub fn study(&self) -> Result<TriggerStudy> {
        TriggerStudy::from_file(&self.study_file())
            .with_context(|| format!("{} is not a planned trigger study", self.root.display()))
    }

    /// The plan kept in the folder, checked as any input (it may come from elsewhere): at most
    /// [`MAX_BRANCHES`] states, each a path inside the folder.
    pub fn plan(&self) -> Result<Plan> {
        let file = self.plan_file();
        let text = crate::engine::io::read_text_capped(&file)
            .map_err(|e| anyhow::anyhow!("cannot read the plan {e}"))?;
        let plan: Plan = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a trigger plan", file.display()))?;
        if plan.branches.len() > MAX_BRANCHES {
            bail!(
                "{}: {} branch states, more than {MAX_BRANCHES}",
                file.display(),
                plan.branches.len()
            );
        }
        let estimates = plan
            .branches
            .iter()
            .map(|b| b.estimate_core_hours)
            .chain([plan.estimate_core_hours]);
        for e in estimates {
            if !(e.is_finite() && e >= 0.0) {
                bail!(
                    "{}: an estimated cost of {e} core-hours: not a cost",
                    file.display()
                );
            }
        }
        for b in &plan.branches {
            let inside = std::path::Path::new(&b.state)
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            if !inside || b.state.is_empty() {
                bail!(
                    "{}: the branch state {:?} is not a path inside the study folder",
                    file.display(),
                    b.state
                );
            }
        }
        Ok(plan)
    }

    /// The tasks in order: branches (the cheapest first, so late phases report early), then
    /// the weakening points.
    pub fn tasks(plan: &Plan) -> Vec<Task> {
        let mut b: Vec<usize> = (0..plan.branches.len()).collect();
        b.sort_by(|&i, &j| {
            plan.branches[i]
                .estimate_core_hours
                .total_cmp(&plan.branches[j].estimate_core_hours)
        });
        b.into_iter()
            .map(Task::Branch)
            .chain((0..plan.weakening.len()).map(Task::Weakening))
            .collect()
    }

    /// Plan the study into the folder: run the branching once (skipped when the folder
    /// holds its plan already), write every branch state, the plan, the task list and the
    /// Slurm array script. A folder holding another study is refused; a grid whose
    /// estimated cost exceeds the budget is refused naming the cost.
    pub fn make_plan(
        &self,
        study: &TriggerStudy,
        binary: &Path,
        cancel: &AtomicBool,
    ) -> Result<Plan> {
        std::fs::create_dir_all(self.root.join("branches"))
            .with_context(|| format!("cannot create {}", self.root.display()))?;
        let text = toml::to_string(study).context("cannot write the study as TOML")?;
        if let Ok(old) = std::fs::read_to_string(self.study_file()) {
            let old: TriggerStudy = toml::from_str(&old)
                .map_err(|e| anyhow::anyhow!("{}: {}", self.study_file().display(), e.message()))?;
            // the same study but for its budget: the plan (the branching run) is kept
            let mut same = old.clone();
            same.trigger.budget_core_hours = study.trigger.budget_core_hours;
            if &same != study {
                bail!(
                    "{} holds another study; use a new --out folder",
                    self.root.display()
                );
            }
            if let Ok(plan) = self.plan() {
                crate::studies::sweep::write_atomic(&self.study_file(), text.as_bytes())?;
                within_budget(&plan, study.trigger.budget_core_hours)?;
                self.write_sbatch(study, &plan, binary)?;
                return Ok(plan);
            }
        }
        crate::studies::sweep::write_atomic(&self.study_file(), text.as_bytes())?;
        let (omega_ring, omega_ring_source) = study.omega_ring()?;
        let start = study.world()?;
        let p = &study.trigger;
        // the copies' cost is estimated from the branching run's speed in CPU time: on a
        // machine busy with other work, wall time would overstate it
        let cpu0 = crate::studies::cpu_seconds();
        let clock = std::time::Instant::now();
        let run = branch_run(&start, p.cycles, &p.phases, p.max_run, cancel)?;
        let run_wall_s = match (cpu0, crate::studies::cpu_seconds()) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => clock.elapsed().as_secs_f64(),
        };
        if run.failures.len() < 2 {
            bail!(
                "the unperturbed run had {} failure(s) in {:.0} time units (slips.failure_min_dmu = {}, slips.failure_min_dx = {} d): no cycle to branch from",
                run.failures.len(),
                run.ran,
                start.config.slips.failure_min_dmu,
                start.config.slips.failure_min_dx
            );
        }
        if run.branches.len() > MAX_BRANCHES {
            bail!(
                "{} branch states, more than {MAX_BRANCHES}",
                run.branches.len()
            );
        }
        let s_per_tu = run_wall_s / run.ran.max(1e-9);
        let mean_cycle = mean_cycle(&run.failures);
        let mean_duration =
            run.failures.iter().map(|f| f.duration).sum::<f64>() / run.failures.len() as f64;
        let mut branches = Vec::new();
        for (k, (b, w)) in run.branches.iter().enumerate() {
            let file = format!("branches/branch-{k:04}.{}", state_io::EXTENSION);
            state_io::save(w, &self.root.join(&file))
                .with_context(|| format!("cannot write {file}"))?;
            let copies = p.copies(omega_ring, w.omega_af());
            let tu: f64 = copies
                .iter()
                .map(|c| b.remaining() + mean_duration + c.follow as f64 * mean_cycle)
                .sum();
            branches.push(PlannedBranch {
                branch: *b,
                omega_af: w.omega_af(),
                state: file,
                copies: copies.len(),
                estimate_core_hours: tu * s_per_tu / 3600.0,
            });
        }
        let weakening = match &study.weakening {
            Some(wk) => wk.points(omega_ring, start.omega_af()),
            None => Vec::new(),
        };
        let weakening_tu: f64 = study
            .weakening
            .as_ref()
            .map_or(0.0, |wk| wk.estimate_time(mean_cycle + mean_duration))
            * weakening.len() as f64;
        let estimate = branches.iter().map(|b| b.estimate_core_hours).sum::<f64>()
            + weakening_tu * s_per_tu / 3600.0;
        let plan = Plan {
            omega_ring,
            omega_ring_source,
            failures: run.failures,
            branches,
            missing: run.missing,
            run_time: run.ran,
            run_wall_s,
            estimate_core_hours: estimate,
            weakening,
        };
        crate::studies::sweep::write_atomic(
            &self.plan_file(),
            serde_json::to_string_pretty(&plan)?.as_bytes(),
        )?;
        within_budget(&plan, p.budget_core_hours).with_context(|| {
            format!(
                "mean cycle {mean_cycle:.0} time units at {s_per_tu:.3} CPU s per time unit; the plan is kept in {}: a rerun with a larger budget uses it",
                self.root.display()
            )
        })?;
        self.write_sbatch(study, &plan, binary)?;
        Ok(plan)
    }

    fn write_sbatch(&self, study: &TriggerStudy, plan: &Plan, binary: &Path) -> Result<()> {
        let root = std::fs::canonicalize(&self.root).unwrap_or_else(|_| self.root.clone());
        let n = Self::tasks(plan).len();
        let sbatch = format!(
            "#!/bin/bash\n\
             # Slurm array for the trigger study `{name}`: one element per branch state or\n\
             # weakening point; each runs its copies on the cores it is given.\n\
             # Submit: sbatch {root}/sweep.sbatch ; then: fault-lab sweep collect {root}\n\
             #SBATCH --job-name=fault-lab-{name}\n\
             #SBATCH --array=0-{last}\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --output={root}/logs/task-%a.log\n\
             mkdir -p {root}/logs\n\
             exec {bin} sweep task {root} --index \"$SLURM_ARRAY_TASK_ID\" --jobs \"${{SLURM_CPUS_PER_TASK:-1}}\"\n",
            name = study.name,
            root = root.display(),
            last = n.saturating_sub(1),
            bin = binary.display(),
        );
        std::fs::create_dir_all(self.root.join("logs"))?;
        crate::studies::sweep::write_atomic(&self.root.join("sweep.sbatch"), sbatch.as_bytes())
    }

    /// What task `index` is: tasks run cheapest first, so an index is not a branch number.
    pub fn task_label(&self, index: usize) -> Result<String> {
        Ok(task_label_in(&self.plan()?, index))
    }

    /// Run task `index` of the planned study with `jobs` copies at a time (finished copies
    /// of an interrupted run are kept and skipped). Returns whether it was already done.
    pub fn run_task(&self, index: usize, jobs: usize, cancel: &AtomicBool) -> Result<bool> {
        let study = self.study()?;
        let plan = self.plan()?;
        let tasks = Self::tasks(&plan);
        let task = *tasks.get(index).ok_or_else(|| {
            anyhow::anyhow!(
                "--index {index} is out of range: the study has {} tasks (0 … {})",
                tasks.len(),
                tasks.len().saturating_sub(1)
            )
        })?;
        if self.result_file(task).is_file() {
            return Ok(true);
        }
        std::fs::create_dir_all(self.task_dir(task))?;
        match task {
            Task::Branch(k) => self.run_branch(&study, &plan, k, jobs, cancel)?,
            Task::Weakening(k) => {
                let wk = study
                    .weakening
                    .as_ref()
                    .ok_or_else(|| anyhow::anyhow!("the study has no weakening runs"))?;
                let r = weakening::run_point(&study.world()?, wk, &plan.weakening[k], cancel)?;
                crate::studies::sweep::write_atomic(
                    &self.result_file(task),
                    serde_json::to_string_pretty(&r)?.as_bytes(),
                )?;
            }
        }
        Ok(false)
    }

    fn run_branch(
        &self,
        study: &TriggerStudy,
        plan: &Plan,
        k: usize,
        jobs: usize,
        cancel: &AtomicBool,
    ) -> Result<()> {
        let pb = &plan.branches[k];
        let world = state_io::load(&self.root.join(&pb.state))
            .with_context(|| format!("branch state {}", pb.state))?;
        let p = &study.trigger;
        let copies = p.copies(plan.omega_ring, pb.omega_af);
        let limits = branch_limits(study, plan, k);
        let dir = self.task_dir(Task::Branch(k));
        let done_file = dir.join("copies.jsonl");
        // held until the task ends: a second `sweep task` of the same index, or
        // `sweep reuse`, is refused rather than interleaving its lines with this one's
        let file = open_copies_locked(&done_file)?.ok_or_else(|| {
            anyhow::anyhow!(
                "branch {k} is being run by another process ({} is locked)",
                done_file.display()
            )
        })?;
        let mut done: Vec<(CopyOutcome, f64)> = read_done(&done_file)?;
        done.retain(|(o, _)| copies.contains(&o.spec));
        let todo: Vec<CopySpec> = copies
            .iter()
            .filter(|c| !done.iter().any(|(o, _)| o.spec == **c))
            .copied()
            .collect();
        let out = std::sync::Mutex::new(file);
        let results = std::sync::Mutex::new(Vec::new());
        let next = std::sync::atomic::AtomicUsize::new(0);
        let failed = std::sync::Mutex::new(None::<anyhow::Error>);
        // the followed copies run longest: first
        let mut order = todo.clone();
        order.sort_by_key(|c| std::cmp::Reverse(c.follow));
        std::thread::scope(|s| {
            for _ in 0..jobs.clamp(1, 256).min(order.len().max(1)) {
                s.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(spec) = order.get(i) else { break };
                    let clock = std::time::Instant::now();
                    match run_copy(&world, *spec, p.null_twins, &limits, cancel) {
                        Ok(o) => {
                            let wall = clock.elapsed().as_secs_f64();
                            let mut line =
                                serde_json::json!({"outcome": o, "wall_s": wall}).to_string();
                            line.push('\n');
                            if let Ok(mut f) = out.lock() {
                                use std::io::Write;
                                // one write a line: a killed run cuts at most the last
                                let _ = f.write_all(line.as_bytes());
                                let _ = f.flush();
                            }
                            if let Ok(mut r) = results.lock() {
                                r.push((o, wall));
                            }
                        }
                        Err(e) => {
                            if let Ok(mut f) = failed.lock() {
                                f.get_or_insert(e);
                            }
                            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                            break;
                        }
                    }
                });
            }
        });
        if let Some(e) = failed.into_inner().ok().flatten() {
            return Err(e.context(format!("branch {k} at t = {}", pb.branch.t)));
        }
        done.extend(results.into_inner().unwrap_or_default());
        let core_s = done.iter().map(|(_, w)| w).sum();
        // the result lists copies in the plan's order, whatever order they finished in
        let mut ordered = Vec::with_capacity(copies.len());
        for c in &copies {
            match done.iter().find(|(o, _)| o.spec == *c) {
                Some((o, _)) => ordered.push(o.clone()),
                None => bail!("branch {k}: copy {c:?} did not finish"),
            }
        }
        let r = BranchResult::of(pb.branch, ordered, core_s)?;
        crate::studies::sweep::write_atomic(
            &self.result_file(Task::Branch(k)),
            serde_json::to_string_pretty(&r)?.as_bytes(),
        )
    }

    /// Run every unfinished task here, `jobs` at a time, each on one core: as a child
    /// process `BINARY sweep task DIR --index I` when `binary` is given (processes share no
    /// allocator, so one task never stalls another; a crash ends one task, not the run),
    /// else on a thread of this process. Returns the tasks run and the failures' messages.
    pub fn run_all(
        &self,
        jobs: usize,
        binary: Option<&Path>,
        progress: bool,
        cancel: &AtomicBool,
    ) -> Result<(usize, Vec<String>)> {
        let plan = self.plan()?;
        let tasks = Self::tasks(&plan);
        let todo: Vec<usize> = (0..tasks.len())
            .filter(|&i| !self.result_file(tasks[i]).is_file())
            .collect();
        let bar = crate::studies::run::progress_bar(progress, tasks.len() as u64, "tasks");
        bar.set_position((tasks.len() - todo.len()) as u64);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let failures = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|s| {
            for _ in 0..jobs.clamp(1, 256).min(todo.len().max(1)) {
                s.spawn(|| loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&i) = todo.get(k) else { break };
                    let outcome = match binary {
                        Some(b) => std::process::Command::new(b)
                            .args(["sweep", "task"])
                            .arg(&self.root)
                            .args(["--index", &i.to_string(), "--jobs", "1"])
                            .stdin(std::process::Stdio::null())
                            .stdout(std::process::Stdio::null())
                            .output()
                            .map_err(|e| format!("cannot start {}: {e}", b.display()))
                            .and_then(|o| {
                                if o.status.success() {
                                    Ok(())
                                } else {
                                    Err(String::from_utf8_lossy(&o.stderr).trim().to_string())
                                }
                            }),
                        None => self
                            .run_task(i, 1, cancel)
                            .map(|_| ())
                            .map_err(|e| format!("{e:#}")),
                    };
                    if let Err(e) = outcome {
                        if let Ok(mut f) = failures.lock() {
                            f.push(format!("task {i}: {e}"));
                        }
                    }
                    bar.inc(1);
                });
            }
        });
        bar.finish_and_clear();
        Ok((todo.len(), failures.into_inner().unwrap_or_default()))
    }
}

/// What [`collect`] wrote.
pub struct Collected {
    /// The files written.
    pub files: Vec<PathBuf>,
    /// Tasks finished, of `tasks`.
    pub finished: usize,
    pub tasks: usize,
}

/// Gather the folder's finished tasks (any subset) into its tables, figures and report.
pub fn collect(dir: &TriggerDir) -> Result<Collected> {
    use collect::{gather, report, rows_csv};
    let study = dir.study()?;
    let plan = dir.plan()?;
    let tasks = TriggerDir::tasks(&plan);
    let mut branches: Vec<BranchResult> = Vec::new();
    let mut af_of = Vec::new();
    let mut weakening = Vec::new();
    for t in &tasks {
        let Ok(text) = std::fs::read_to_string(dir.result_file(*t)) else {
            continue;
        };
        match t {
            Task::Branch(k) => {
                let r: BranchResult = serde_json::from_str(&text)?;
                // one state is one state: a plan that branched two phases of a cycle from the
                // same stick sample (the first one after both) counts it once
                if branches.iter().any(|b| same_state(&b.branch, &r.branch)) {
                    continue;
                }
                af_of.push(plan.branches[*k].omega_af);
                branches.push(r);
            }
            Task::Weakening(_) => {
                weakening.push(serde_json::from_str::<weakening::WeakeningResult>(&text)?)
            }
        }
    }
    let finished = branches.len() + weakening.len();
    let result = gather(&study, &plan, branches, &af_of, weakening, tasks.len());
    let mut files = Vec::new();
    let csv = dir.root.join("trigger.csv");
    std::fs::write(&csv, rows_csv(&result, &plan))?;
    files.push(csv);
    let json = dir.root.join("trigger.json");
    std::fs::write(&json, serde_json::to_string_pretty(&result)?)?;
    files.push(json);
    files.extend(figures::draw(&result, &plan, &dir.root)?);
    let md = dir.root.join("trigger.md");
    std::fs::write(&md, report(&result, &plan))?;
    files.push(md);
    Ok(Collected {
        files,
        finished,
        tasks: tasks.len(),
    })
}

/// Two branches of one state: the same cycle and the same branch time.
fn same_state(a: &crate::measure::trigger::Branch, b: &crate::measure::trigger::Branch) -> bool {
    a.cycle == b.cycle && (a.t - b.t).abs() < 1e-9
}

/// What task `index` of `plan` is (see [`TriggerDir::task_label`]).
fn task_label_in(plan: &Plan, index: usize) -> String {
    TriggerDir::tasks(plan)
        .get(index)
        .map_or(format!("no task {index}"), |&t| label_of(plan, t))
}

/// What a task of `plan` is: its branch, cycle, phase and time, or its weakening point.
fn label_of(plan: &Plan, t: Task) -> String {
    match t {
        Task::Branch(k) => {
            let b = &plan.branches[k].branch;
            format!(
                "branch {k}, cycle {} at φ = {:.2}, t = {:.1}",
                b.cycle, b.phase, b.t
            )
        }
        Task::Weakening(k) => format!("weakening point {k}"),
    }
}

/// How every copy of branch `k` runs: the cap from the control's remaining time, the train's
/// periods, the follow cap from the branching run's mean cycle.
fn branch_limits(study: &TriggerStudy, plan: &Plan, k: usize) -> CopyLimits {
    let p = &study.trigger;
    CopyLimits {
        cap: (p.cap_factor * plan.branches[k].branch.remaining()).max(p.min_cap),
        periods: p.periods,
        follow_cap: p.follow_cap_cycles * mean_cycle(&plan.failures),
    }
}

/// The mean time from one failure's end to the next one's start [time] (0 with fewer than
/// two failures).
fn mean_cycle(failures: &[crate::measure::slips::Slip]) -> f64 {
    let cycles: Vec<f64> = failures
        .windows(2)
        .map(|f| f[1].t_start - f[0].t_end)
        .collect();
    cycles.iter().sum::<f64>() / cycles.len().max(1) as f64
}

/// A plan whose estimated cost is within `budget` core-hours, or the error naming its cost.
fn within_budget(plan: &Plan, budget: f64) -> Result<()> {
    if plan.estimate_core_hours > budget {
        bail!(
            "the study would cost about {:.1} core-hours ({} branch states × {} copies, {} weakening points), more than trigger.budget_core_hours = {budget}: reduce the grid or raise the budget",
            plan.estimate_core_hours,
            plan.branches.len(),
            plan.branches.first().map_or(0, |b| b.copies),
            plan.weakening.len()
        );
    }
    Ok(())
}

/// Largest `copies.jsonl` read [bytes]: [`MAX_COPIES`] lines of a few kB, with room for
/// copies listed twice.
const MAX_COPIES_FILE: u64 = 64 << 20;

/// The finished copies of a task's `copies.jsonl` (none when there is no file) with their
/// wall times [s]. A line that does not parse — the end of a line a killed run cut short —
/// is passed over; a file that cannot be read, or is larger than any task writes, is an
/// error (not an empty list, which would run every copy again).
fn read_done(path: &Path) -> Result<Vec<(CopyOutcome, f64)>> {
    use std::io::Read;
    #[derive(Deserialize)]
    struct Line {
        outcome: CopyOutcome,
        wall_s: f64,
    }
    // looked at before it is opened: opening a pipe would wait for a writer
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => bail!("{} is not a regular file", path.display()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(anyhow::anyhow!("cannot read {}: {e}", path.display())),
    }
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(MAX_COPIES_FILE + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.len() as u64 > MAX_COPIES_FILE {
        bail!(
            "{} is larger than {} MB, more than any task writes",
            path.display(),
            MAX_COPIES_FILE >> 20
        );
    }
    Ok(bytes
        .split(|&b| b == b'\n')
        .filter_map(|l| serde_json::from_slice::<Line>(l).ok())
        .map(|l| (l.outcome, l.wall_s))
        .collect())
}

/// A task's `copies.jsonl` opened to append and locked for this process (a task and
/// `sweep reuse` never write it at once); `None` when another process holds it. A line cut
/// short by a killed run is ended first, so that it stays one bad line.
fn open_copies_locked(path: &Path) -> Result<Option<std::fs::File>> {
    use std::io::{Seek, SeekFrom, Write};
    if let Ok(m) = std::fs::metadata(path) {
        if !m.is_file() {
            bail!("{} is not a regular file", path.display());
        }
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .read(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => return Ok(None),
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(anyhow::anyhow!("cannot lock {}: {e}", path.display()))
        }
    }
    let len = f.metadata()?.len();
    if len > 0 {
        let mut last = [0u8; 1];
        f.seek(SeekFrom::Start(len - 1))?;
        std::io::Read::read_exact(&mut f, &mut last)?;
        if last[0] != b'\n' {
            f.write_all(b"\n")
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(Some(f))
}

/// Whether a study file's text is a trigger study (it has a `[trigger]` table).
pub fn is_trigger_study(text: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("trigger"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The full grid's copies: control, 4 nulls, (10 ω + ω_AF) × 5 A × 2 forms × 2 shapes =
    /// 225; the memory subset at ω_ring and the largest A follows 2 failures, as the control.
    #[test]
    fn the_default_grid_has_its_copies_and_memory_subset() {
        let p = TriggerProtocol::default();
        p.validate().unwrap();
        let c = p.copies(3.0, 5.0);
        assert_eq!(c.len(), 1 + 4 + 11 * 5 * 2 * 2);
        assert_eq!(c[0].kind, CopyKind::Control);
        assert_eq!(c[0].follow, 2);
        let followed: Vec<&CopySpec> = c.iter().skip(1).filter(|s| s.follow > 0).collect();
        assert_eq!(followed.len(), 4);
        assert!(followed.iter().all(|s| matches!(
            s.kind,
            CopyKind::Perturbed { omega, amplitude, .. } if omega == 3.0 && amplitude == 0.1
        )));
        assert!(c
            .iter()
            .any(|s| matches!(s.kind, CopyKind::Perturbed { omega, .. } if omega == 5.0)));
    }

    /// Bad grids are refused naming the field: ω ≤ 0, A outside (0, 0.2], φ outside (0, 1),
    /// no null twin, a state without its ω_ring, both a preset and a state.
    #[test]
    fn bad_trigger_studies_are_refused_naming_the_field() {
        let base = "name = \"t\"\npreset = \"spec-default\"\n[trigger]\n";
        let cases = [
            ("omega_over_ring = [0.0]", "omega_over_ring"),
            ("omega_over_ring = [-1.0]", "omega_over_ring"),
            ("amplitudes = [0.0]", "amplitudes"),
            ("amplitudes = [0.6]", "amplitudes"),
            ("phases = [1.0]", "phases"),
            ("phases = [0.0]", "phases"),
            ("phases = []", "phases"),
            ("null_twins = 0", "null_twins"),
            ("cycles = 0", "cycles"),
            ("budget_core_hours = 0.0", "budget_core_hours"),
            ("no_such_key = 1", "no_such_key"),
        ];
        for (line, says) in cases {
            let e = TriggerStudy::from_toml(&format!("{base}{line}\n")).unwrap_err();
            assert!(format!("{e:#}").contains(says), "{line}: {e:#}");
        }
        let e = TriggerStudy::from_toml("name = \"t\"\nstate = \"s.flstate\"\n[trigger]\n")
            .unwrap_err();
        assert!(e.to_string().contains("omega_ring"), "{e}");
        let e = TriggerStudy::from_toml(
            "name = \"t\"\npreset = \"spec-default\"\nstate = \"s\"\n[trigger]\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("not both"), "{e}");
        assert!(TriggerStudy::from_toml(base).is_ok());
        assert!(is_trigger_study(base));
        assert!(!is_trigger_study(
            "name = \"s\"\n[protocol]\nrun_time = 1.0\n"
        ));
    }

    /// Every trigger study file the docs name parses and validates; a full grid (a file named
    /// `…full.toml`) is the protocol's: five phases from 0.2, five amplitudes from 0.005, ten
    /// multiples of ω_ring and ω_AF, both forms and shapes, 6 cycles; every other grid is the
    /// reduced one: φ ≥ 0.8, A ∈ {0.02, 0.05, 0.1}, at least 8 ω with ω_ring, ω_ring/2 and
    /// 2 ω_ring, ω_AF, at least 6 cycles; a grid named `…amplitudes.toml` is the reduced one at
    /// the full grid's five amplitudes.
    #[test]
    fn the_shipped_trigger_studies_parse_and_their_grids_are_the_protocols() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/study");
        let (mut n, mut full) = (0, 0);
        for e in std::fs::read_dir(&dir).unwrap() {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if !(name.starts_with("trigger-") && name.ends_with(".toml")) {
                continue;
            }
            let s = TriggerStudy::from_file(&path).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            s.check().unwrap_or_else(|e| panic!("{name}: {e:#}"));
            n += 1;
            let p = &s.trigger;
            if name.ends_with("full.toml") {
                full += 1;
                assert_eq!(p.phases, vec![0.2, 0.5, 0.8, 0.9, 0.95], "{name}");
                assert_eq!(p.amplitudes, vec![0.005, 0.01, 0.02, 0.05, 0.1], "{name}");
                assert_eq!(p.omega_over_ring.len(), 10, "{name}");
                for w in [0.25, 0.5, 1.0, 2.0, 3.0] {
                    assert!(p.omega_over_ring.contains(&w), "{name}: {w}");
                }
                assert!(p.omega_af && p.cycles >= 6, "{name}");
                assert!(p.forms.len() == 2 && p.shapes.len() == 2, "{name}");
            } else {
                assert!(p.phases.iter().all(|&f| f >= 0.8), "{name}");
                let amplitudes = if name.ends_with("amplitudes.toml") {
                    vec![0.005, 0.01, 0.02, 0.05, 0.1]
                } else {
                    vec![0.02, 0.05, 0.1]
                };
                assert_eq!(p.amplitudes, amplitudes, "{name}");
                assert!(p.omega_over_ring.len() + p.omega_af as usize >= 8, "{name}");
                for w in [0.5, 1.0, 2.0] {
                    assert!(p.omega_over_ring.contains(&w), "{name}: {w}");
                }
                assert!(p.omega_af && p.cycles >= 6, "{name}");
            }
        }
        assert!(n >= 6, "{n} trigger study files in {}", dir.display());
        assert!(full >= 2, "{full} full grids in {}", dir.display());
    }
}
