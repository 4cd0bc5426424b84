//! Parameter studies: a study file (TOML) names a base configuration, the parameters to vary
//! and the measurement protocol; it expands into tasks (points × seeds), each of which
//! prepares its own state, runs it and measures it (`task`), written one folder per task;
//! `collect` turns the folders into tables, maps and a report.
//!
//! Layer: a study, on top of the engine (`sim`, `config`) and the measurements (`analysis`).
//! It may use plotters for its maps; it knows nothing of the lab (server, worker, recorder).
//!
//! A study file:
//!
//! ```toml
//! name = "oscillations"
//! seeds = [1, 2]                       # realizations per point (each prepares its own state)
//! [base]                               # overrides of SPEC's defaults (dotted keys)
//! "contact.gamma_t" = 25.0
//! [one_at_a_time]                      # each value alone around the base point
//! "system.top_plate_mass" = [0.1, 1.0, 10.0]
//! [grid]                               # the full grid over these keys
//! "system.top_plate_mass" = [0.1, 1.0]
//! "contact.gamma_t" = [0.0, 25.0]
//! [[points]]                           # given points
//! "contact.mu" = 0.3
//! [protocol]                           # see `Protocol`
//! run_time = 500.0
//! ```
//!
//! The points are the base point (when `one_at_a_time` is given), the one-at-a-time points,
//! the grid and the given points, in that order, without repeats. Unknown keys, empty lists,
//! and any task whose configuration does not validate are refused before anything runs,
//! naming the field and the task.

pub mod collect;
pub mod scan;
pub mod song;
pub mod task;

use crate::engine::state::config::Config;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Largest number of tasks a study may expand to.
pub(crate) const MAX_TASKS: usize = 10_000;

/// A point of a study: dotted configuration keys and their values.
pub(crate) type Point = BTreeMap<String, toml::Value>;

/// The study file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Study {
    /// Short name (used in the report).
    pub name: String,
    /// What the study asks (free text, copied into the report).
    #[serde(default)]
    pub description: String,
    /// A preset whose configuration the study starts from (default: SPEC's defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// Seeds: each point runs once per seed, preparing its own state (default [1]).
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    /// Overrides of SPEC's defaults for every task.
    #[serde(default)]
    pub base: Point,
    /// Each value of each key alone around the base point.
    #[serde(default)]
    pub one_at_a_time: BTreeMap<String, Vec<toml::Value>>,
    /// The full grid over these keys (on top of the base).
    #[serde(default)]
    pub grid: BTreeMap<String, Vec<toml::Value>>,
    /// Given points (on top of the base).
    #[serde(default)]
    pub points: Vec<Point>,
    /// What each task does.
    #[serde(default)]
    pub protocol: Protocol,
}

fn default_seeds() -> Vec<u64> {
    vec![1]
}

/// Replica variants that need their own replica run (the others are computed from the
/// velocities of the standard replica).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum ReplicaVariant {
    /// The drive spring removed (k = 0) in the replica, instead of kept with V = 0.
    SpringRemoved,
    /// The top plate frozen in the replica (neither moves nor feels forces).
    PlateFrozen,
}

impl ReplicaVariant {
    /// Name used in tables.
    pub fn name(&self) -> &'static str {
        match self {
            Self::SpringRemoved => "spring_removed",
            Self::PlateFrozen => "plate_frozen",
        }
    }
}

/// The measurement protocol of each task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Protocol {
    /// Production run after preparation [time] (default 500).
    pub run_time: f64,
    /// First replica this long after the production start [time] (default 50).
    pub spectra_start: f64,
    /// Interval between replicas [time] (default 50). A replica is taken only in a stick
    /// phase (no slip open at its time).
    pub spectra_every: f64,
    /// Replica window T_w [time] (default 40).
    pub window: f64,
    /// Interval at which the replicas' and grain windows' velocities are recorded [time]
    /// (default 0.01; a multiple of the time step).
    pub record_dt: f64,
    /// Velocity sampling interval of Eq. (2) [time] (default 0.02: Nyquist 50π; a multiple
    /// of `record_dt`).
    pub sample_dt: f64,
    /// Coarser sampling intervals also reported (each a multiple of `record_dt`;
    /// default [0.25, 0.5, 1]). Above its Nyquist frequency a signal aliases.
    pub coarse_sample_dt: Vec<f64>,
    /// Replica variants with a run of their own (default none).
    pub replica_variants: Vec<ReplicaVariant>,
    /// Grain window recorded in the running world at each replica time [time] (default 10;
    /// 0 for none): the backbone velocity spectrum.
    pub grain_window: f64,
    /// Slab thickness of the mean velocity profile ⟨v⟩(z) removed in the `profile_removed`
    /// variant [d] (default 1).
    pub profile_slab: f64,
    /// Stick states rung after the run (`ringdown`; default 0: no ring-down): the task's
    /// measured ω_ring and Γ. (The ring-down's fields are written to a planned study only when
    /// they differ from their defaults.)
    #[serde(skip_serializing_if = "is_zero")]
    pub ringdown_states: usize,
    /// The ring-down's knock (default `plate-vz:0.01`).
    #[serde(skip_serializing_if = "is_default_kick")]
    pub ringdown_kick: String,
    /// The ring-down's horizon [time] (default 40).
    #[serde(skip_serializing_if = "is_default_horizon")]
    pub ringdown_horizon: f64,
    /// Least time between the ring-down's states [time] (default 10).
    #[serde(skip_serializing_if = "is_default_every")]
    pub ringdown_every: f64,
    /// The song figures (`song`): the run's seismogram around the task's ω_ring and the two
    /// criteria of [`song`] (default false; needs the ring-down).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub song: bool,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}
fn is_default_kick(v: &str) -> bool {
    v == "plate-vz:0.01"
}
fn is_default_horizon(v: &f64) -> bool {
    *v == 40.0
}
fn is_default_every(v: &f64) -> bool {
    *v == 10.0
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            run_time: 500.0,
            spectra_start: 50.0,
            spectra_every: 50.0,
            window: 40.0,
            record_dt: 0.01,
            sample_dt: 0.02,
            coarse_sample_dt: vec![0.25, 0.5, 1.0],
            replica_variants: Vec::new(),
            grain_window: 10.0,
            profile_slab: 1.0,
            ringdown_states: 0,
            ringdown_kick: "plate-vz:0.01".into(),
            ringdown_horizon: 40.0,
            ringdown_every: 10.0,
            song: false,
        }
    }
}

impl Protocol {
    /// The ring-down's options (when `ringdown_states` > 0), checked against `dt`.
    pub(crate) fn ringdown(
        &self,
        dt: f64,
    ) -> std::result::Result<crate::measure::acoustics::ringdown::RingdownOptions, String> {
        let opts = crate::measure::acoustics::ringdown::RingdownOptions {
            knock: self.ringdown_kick.parse()?,
            states: self.ringdown_states,
            every: self.ringdown_every,
            horizon: self.ringdown_horizon,
            ..Default::default()
        };
        opts.validate(dt)?;
        Ok(opts)
    }

    /// Check the protocol against a task's time step; the error names the field.
    pub fn validate(&self, dt: f64) -> Result<()> {
        let pos = |name: &str, v: f64, max: f64| -> Result<()> {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                bail!("protocol.{name} must be a number in (0, {max}] (got {v})");
            }
            Ok(())
        };
        pos("run_time", self.run_time, 1e6)?;
        pos("spectra_every", self.spectra_every, 1e6)?;
        pos("window", self.window, 1000.0)?;
        pos("record_dt", self.record_dt, 10.0)?;
        pos("sample_dt", self.sample_dt, 10.0)?;
        pos("profile_slab", self.profile_slab, 100.0)?;
        if self.song && self.ringdown_states == 0 {
            bail!("protocol.song needs the task's ω_ring: set protocol.ringdown_states > 0");
        }
        if self.ringdown_states > 0 {
            self.ringdown(dt)
                .map_err(|e| anyhow::anyhow!("protocol.ringdown_*: {e}"))?;
        }
        if !(self.spectra_start.is_finite() && self.spectra_start >= 0.0) {
            bail!(
                "protocol.spectra_start must be ≥ 0 (got {})",
                self.spectra_start
            );
        }
        if !(self.grain_window.is_finite() && (0.0..=1000.0).contains(&self.grain_window)) {
            bail!(
                "protocol.grain_window must be in [0, 1000] (got {})",
                self.grain_window
            );
        }
        let multiple = |v: f64| {
            let k = v / dt;
            (k - k.round()).abs() < 1e-6 && k.round() >= 1.0
        };
        if !multiple(self.record_dt) {
            bail!(
                "protocol.record_dt = {} is not a multiple of the time step {dt}",
                self.record_dt
            );
        }
        let of_record = |v: f64| {
            let k = v / self.record_dt;
            v.is_finite() && v > 0.0 && (k - k.round()).abs() < 1e-6 && k.round() >= 1.0
        };
        if !of_record(self.sample_dt) {
            bail!(
                "protocol.sample_dt = {} is not a multiple of protocol.record_dt = {}",
                self.sample_dt,
                self.record_dt
            );
        }
        if self.window / self.record_dt > 100_000.0 {
            bail!("protocol.window / protocol.record_dt exceeds 100 000 samples");
        }
        for &c in &self.coarse_sample_dt {
            if !of_record(c) {
                bail!("protocol.coarse_sample_dt: {c} is not a multiple of record_dt");
            }
            if c * 4.0 > self.window {
                bail!("protocol.coarse_sample_dt: {c} leaves fewer than 4 samples in the window");
            }
        }
        Ok(())
    }

    /// Replica start times, relative to the production start [time].
    pub(crate) fn replica_times(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut t = self.spectra_start;
        while t <= self.run_time + 1e-9 && out.len() < 100_000 {
            out.push(t);
            t += self.spectra_every;
        }
        out
    }
}

/// One task of a study: a point and a seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    /// Index in the study's task list (0-based).
    pub index: usize,
    /// Index of its point.
    pub point_index: usize,
    /// The point's values (without the base).
    pub point: Point,
    /// Seed of its preparation.
    pub seed: u64,
}

impl TaskSpec {
    /// Folder name of the task, e.g. `task-0007`.
    pub fn folder(&self) -> String {
        format!("task-{:04}", self.index)
    }
    /// `key=value` list of the point, for messages.
    pub(crate) fn label(&self) -> String {
        let p: Vec<String> = self
            .point
            .iter()
            .map(|(k, v)| format!("{k}={}", value_text(v)))
            .collect();
        if p.is_empty() {
            format!("base point, seed {}", self.seed)
        } else {
            format!("{}, seed {}", p.join(" "), self.seed)
        }
    }
}

/// A value as it is written in an override.
pub(crate) fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    }
}

impl Study {
    /// Read and check a study file.
    pub(crate) fn from_file(path: &Path) -> Result<Self> {
        let text = crate::engine::io::read_text_capped(path)
            .map_err(|e| anyhow::anyhow!("cannot read study {e}"))?;
        Self::from_toml(&text).with_context(|| format!("study {}", path.display()))
    }

    /// Read a study file, its preset replaced by `preset` if given, and check it.
    pub(crate) fn from_file_with_preset(path: &Path, preset: Option<&str>) -> Result<Self> {
        let mut s = Self::from_file(path)?;
        if let Some(p) = preset {
            s.preset = Some(p.to_string());
            s.check()
                .with_context(|| format!("study {}", path.display()))?;
        }
        Ok(s)
    }

    /// Parse and check a study.
    pub fn from_toml(text: &str) -> Result<Self> {
        let s: Study = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
        s.check()?;
        Ok(s)
    }

    /// The points, in order, without repeats.
    pub fn points(&self) -> Vec<Point> {
        let mut out: Vec<Point> = Vec::new();
        let mut add = |p: Point| {
            if !out.contains(&p) {
                out.push(p);
            }
        };
        if !self.one_at_a_time.is_empty() {
            add(Point::new());
        }
        for (k, vs) in &self.one_at_a_time {
            for v in vs {
                add(Point::from([(k.clone(), v.clone())]));
            }
        }
        if !self.grid.is_empty() {
            let mut grid = vec![Point::new()];
            for (k, vs) in &self.grid {
                grid = grid
                    .into_iter()
                    .flat_map(|p| {
                        vs.iter().map(move |v| {
                            let mut q = p.clone();
                            q.insert(k.clone(), v.clone());
                            q
                        })
                    })
                    .collect();
            }
            grid.into_iter().for_each(&mut add);
        }
        self.points.iter().cloned().for_each(add);
        if out.is_empty() {
            out.push(Point::new());
        }
        out
    }

    /// The tasks: every point with every seed.
    pub fn tasks(&self) -> Vec<TaskSpec> {
        let mut out = Vec::new();
        for (pi, p) in self.points().into_iter().enumerate() {
            for &seed in &self.seeds {
                out.push(TaskSpec {
                    index: out.len(),
                    point_index: pi,
                    point: p.clone(),
                    seed,
                });
            }
        }
        out
    }

    /// The varied keys, in order of first appearance.
    pub(crate) fn varied_keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = Vec::new();
        for p in self.points() {
            for k in p.keys() {
                if !keys.contains(k) {
                    keys.push(k.clone());
                }
            }
        }
        keys
    }

    /// The configuration of a task: SPEC's defaults, the base, the point, the seed.
    pub fn config(&self, task: &TaskSpec) -> Result<Config> {
        let mut c = match &self.preset {
            Some(name) => crate::engine::io::shipped::preset(name)
                .map_err(anyhow::Error::msg)?
                .config()
                .map_err(|e| anyhow::anyhow!("preset {name}: {e}"))?,
            None => Config::default(),
        };
        for (k, v) in self.base.iter().chain(&task.point) {
            c.apply_override(&format!("{k}={}", value_text(v)))
                .map_err(|e| anyhow::anyhow!("task {} ({}): {e}", task.index, task.label()))?;
        }
        c.seed = task.seed;
        c.validate()
            .map_err(|e| anyhow::anyhow!("task {} ({}): {e}", task.index, task.label()))?;
        self.protocol
            .validate(c.integration.dt)
            .map_err(|e| anyhow::anyhow!("task {} ({}): {e}", task.index, task.label()))?;
        Ok(c)
    }

    /// Every check that can be made before running: lists not empty, seeds given, the
    /// number of tasks bounded, every task's configuration valid.
    pub fn check(&self) -> Result<()> {
        if self.seeds.is_empty() {
            bail!("seeds: the list is empty");
        }
        for (section, m) in [("one_at_a_time", &self.one_at_a_time), ("grid", &self.grid)] {
            for (k, vs) in m {
                if vs.is_empty() {
                    bail!("{section}.`{k}`: the list is empty");
                }
            }
        }
        let n_points = self.points().len();
        if n_points.saturating_mul(self.seeds.len()) > MAX_TASKS {
            bail!(
                "the study expands to {} tasks, more than {MAX_TASKS}",
                n_points.saturating_mul(self.seeds.len())
            );
        }
        for t in self.tasks() {
            self.config(&t)?;
        }
        Ok(())
    }
}

/// A study's output folder: the study file, the task list, the task folders.
#[derive(Debug, Clone)]
pub struct StudyDir {
    /// The folder.
    pub root: PathBuf,
}

impl StudyDir {
    /// The folder of the study's task results.
    pub fn tasks_dir(&self) -> PathBuf {
        self.root.join("tasks")
    }
    /// The study file kept in the folder.
    pub fn study_file(&self) -> PathBuf {
        self.root.join("study.toml")
    }
    /// The finished result of a task, if any.
    pub fn result_file(&self, t: &TaskSpec) -> PathBuf {
        self.tasks_dir().join(t.folder()).join("result.json")
    }
    /// Is this task finished (its folder complete)?
    pub fn is_done(&self, t: &TaskSpec) -> bool {
        self.result_file(t).is_file()
    }

    /// Write the study file, the task list and the Slurm array script into the folder. A
    /// folder that already holds a different study is refused (its results would mix).
    pub fn plan(&self, study: &Study, binary: &Path) -> Result<Vec<TaskSpec>> {
        std::fs::create_dir_all(self.tasks_dir())
            .with_context(|| format!("cannot create {}", self.tasks_dir().display()))?;
        let text = toml::to_string(study).context("cannot write the study as TOML")?;
        if let Ok(old) = std::fs::read_to_string(self.study_file()) {
            let old: Study = toml::from_str(&old)
                .map_err(|e| anyhow::anyhow!("{}: {}", self.study_file().display(), e.message()))?;
            if &old != study {
                bail!(
                    "{} holds another study; use a new --out folder",
                    self.root.display()
                );
            }
        }
        let tasks = study.tasks();
        write_atomic(&self.study_file(), text.as_bytes())?;
        write_atomic(
            &self.root.join("tasks.json"),
            serde_json::to_string_pretty(&tasks)?.as_bytes(),
        )?;
        let root = std::fs::canonicalize(&self.root).unwrap_or_else(|_| self.root.clone());
        let sbatch = format!(
            "#!/bin/bash\n\
             # Slurm array for the study `{name}`: one element per task, each on one core.\n\
             # Submit: sbatch {root}/sweep.sbatch ; then: fault-lab sweep collect {root}\n\
             #SBATCH --job-name=fault-lab-{name}\n\
             #SBATCH --array=0-{last}\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --output={root}/logs/task-%a.log\n\
             mkdir -p {root}/logs\n\
             exec {bin} sweep task {root} --index \"$SLURM_ARRAY_TASK_ID\"\n",
            name = study.name,
            root = root.display(),
            last = tasks.len().saturating_sub(1),
            bin = binary.display(),
        );
        std::fs::create_dir_all(self.root.join("logs"))?;
        write_atomic(&self.root.join("sweep.sbatch"), sbatch.as_bytes())?;
        Ok(tasks)
    }

    /// The study kept in the folder (written by `plan`).
    pub fn study(&self) -> Result<Study> {
        Study::from_file(&self.study_file())
            .with_context(|| format!("{} is not a planned study folder", self.root.display()))
    }
}

/// Write a file through a temporary name and a rename, so that it is either whole or absent.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Where `run_all` runs each task.
#[derive(Debug, Clone)]
pub enum Runner {
    /// On a thread of this process.
    InProcess,
    /// In a child process of this program (`BINARY sweep task DIR --index I`), one per task:
    /// the tasks share no address space, so one task's memory mapping and unmapping never
    /// stalls the other core (threads of one process measured 15–60 % slower per task here;
    /// separate processes run at full speed), and a crashing task cannot take the run down.
    Subprocess(PathBuf),
}

/// Run the tasks not yet done, `jobs` at a time (each on one core), with a progress bar.
/// A task interrupted before it finished leaves no result and is redone by the next run.
pub fn run_all(
    dir: &StudyDir,
    study: &Study,
    jobs: usize,
    progress: bool,
    runner: &Runner,
) -> Result<RunReport> {
    if jobs == 0 || jobs > 256 {
        bail!("--jobs must be in [1, 256] (got {jobs})");
    }
    let tasks = study.tasks();
    let todo: Vec<&TaskSpec> = tasks.iter().filter(|t| !dir.is_done(t)).collect();
    let skipped = tasks.len() - todo.len();
    let bar = crate::studies::run::progress_bar(progress, tasks.len() as u64, "tasks");
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg:>6} {pos}/{len} tasks [{elapsed_precise}] {wide_bar} eta {eta}",
    ) {
        bar.set_style(style);
    }
    bar.set_position(skipped as u64);
    bar.reset_eta();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::<String>::new());
    let clock = std::time::Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len().max(1)) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(t) = todo.get(k) else { break };
                let outcome = match runner {
                    Runner::InProcess => {
                        task::run_task(dir, study, t).map_err(|e| format!("{e:#}"))
                    }
                    Runner::Subprocess(binary) => run_child(binary, dir, t.index),
                };
                if let Err(e) = outcome {
                    if let Ok(mut f) = failures.lock() {
                        f.push(format!("task {} ({}): {e}", t.index, t.label()));
                    }
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let failures = failures.into_inner().unwrap_or_default();
    Ok(RunReport {
        tasks: tasks.len(),
        ran: todo.len(),
        skipped,
        failures,
        wall_s: clock.elapsed().as_secs_f64(),
    })
}

/// Run one task as `binary sweep task DIR --index I`; its error output is the failure.
fn run_child(binary: &Path, dir: &StudyDir, index: usize) -> Result<(), String> {
    let out = std::process::Command::new(binary)
        .args(["sweep", "task"])
        .arg(&dir.root)
        .args(["--index", &index.to_string()])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .output()
        .map_err(|e| format!("cannot start {}: {e}", binary.display()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

/// What `run_all` did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Tasks in the study.
    pub tasks: usize,
    /// Tasks run now.
    pub ran: usize,
    /// Tasks found finished.
    pub skipped: usize,
    /// Failed tasks with their errors.
    pub failures: Vec<String>,
    /// Wall time [s].
    pub wall_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const STUDY: &str = r#"
name = "t"
seeds = [1, 2]
[one_at_a_time]
"contact.mu" = [0.3, 0.7]
[grid]
"contact.mu" = [0.3, 0.4]
"contact.gamma_t" = [0.0, 25.0]
[[points]]
"contact.mu" = 0.3
"#;

    #[test]
    fn points_are_base_one_at_a_time_grid_and_given_without_repeats() {
        let s = Study::from_toml(STUDY).unwrap();
        let p = s.points();
        // base, mu 0.3, mu 0.7, then the grid's 4 (none equal to a one-key point), the given
        // point repeats the one-at-a-time one
        assert_eq!(p.len(), 7);
        assert!(p[0].is_empty());
        assert_eq!(s.tasks().len(), 14);
        let idx: Vec<usize> = s.tasks().iter().map(|t| t.index).collect();
        assert_eq!(idx, (0..14).collect::<Vec<_>>());
    }

    #[test]
    fn bad_studies_are_refused_naming_field_and_task() {
        let err = |t: &str| format!("{:#}", Study::from_toml(t).unwrap_err());
        assert!(err("name = \"x\"\nbogus = 1").contains("bogus"));
        let e = err("name = \"x\"\n[grid]\n\"contact.mu\" = []");
        assert!(
            e.contains("grid.`contact.mu`") && e.contains("empty"),
            "{e}"
        );
        let e = err("name = \"x\"\n[[points]]\n\"contact.mu\" = nan");
        assert!(e.contains("contact.mu") && e.contains("task 0"), "{e}");
        let e = err("name = \"x\"\n[[points]]\n\"contact.kn\" = 2e6");
        assert!(e.contains("integration.dt") && e.contains("task 0"), "{e}");
        let e = err("name = \"x\"\n[[points]]\n\"contact.bogus\" = 1");
        assert!(e.contains("bogus"), "{e}");
        let e = err("name = \"x\"\n[protocol]\nrecord_dt = 0.0015");
        assert!(e.contains("protocol.record_dt"), "{e}");
        let e = err("name = \"x\"\n[protocol]\nsample_dt = 0.025");
        assert!(e.contains("protocol.sample_dt"), "{e}");
        let e = err("name = \"x\"\nseeds = []");
        assert!(e.contains("seeds"), "{e}");
    }
}
