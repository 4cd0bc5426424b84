//! `fault-lab sweep`: parameter studies (plan, run here, one Slurm task, collect).

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use std::time::Instant;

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
    /// Seed a planned trigger study's unfinished branch tasks with another folder's finished
    /// copies of the same states (same state bytes, limits and null twins), so that only the
    /// copies the other grid lacks are run.
    Reuse(SweepReuseArgs),
    /// How far a planned study has run (on stdout): a parameter study's finished tasks and the
    /// unfinished indices; a trigger study's tasks each finished, part-run or not begun, with
    /// its copies, core time (copies taken by `sweep reuse` count with the time they took where
    /// they ran) and the plan's estimate, and the estimate of what is left.
    Status(SweepCollectArgs),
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
    /// Copies at a time within a trigger study's task (default 1; a parameter study's task
    /// runs on one thread).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
}

#[derive(Debug, Args)]
pub struct SweepReuseArgs {
    /// The trigger study folder to seed (before its tasks run).
    pub dir: PathBuf,
    /// A trigger study folder whose copies to take (run by a build with the same engine).
    #[arg(long)]
    pub from: PathBuf,
}

#[derive(Debug, Args)]
pub struct SweepCollectArgs {
    /// A study folder.
    pub dir: PathBuf,
}

pub(super) fn cmd_sweep(cmd: SweepCommand) -> Result<()> {
    use crate::studies::sweep::{collect::collect, run_all, task::run_task, Study, StudyDir};
    let binary = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("fault-lab"));
    if let Some(done) = trigger_study(&cmd)? {
        return done;
    }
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
        SweepCommand::Reuse(a) => bail!(
            "{}: not a planned trigger study (no branches.json); sweep reuse seeds a trigger study's branch tasks",
            a.dir.display()
        ),
        SweepCommand::Status(a) => {
            if crate::engine::io::read_text_capped(&a.dir.join("study.toml"))
                .is_ok_and(|t| crate::studies::trigger::is_trigger_study(&t))
            {
                bail!(
                    "{}: a trigger study not planned yet (no branches.json: is its `sweep plan` still running its branching run?)",
                    a.dir.display()
                );
            }
            let dir = StudyDir { root: a.dir };
            let study = dir.study()?;
            let tasks = study.tasks();
            let left: Vec<usize> = tasks
                .iter()
                .filter(|t| !dir.is_done(t))
                .map(|t| t.index)
                .collect();
            println!(
                "{} of {} tasks finished in {}",
                tasks.len() - left.len(),
                tasks.len(),
                dir.root.display()
            );
            if !left.is_empty() {
                let shown: Vec<String> = left.iter().take(50).map(|i| i.to_string()).collect();
                println!(
                    "not finished: {}{}",
                    shown.join(" "),
                    if left.len() > 50 {
                        format!(" … ({} more)", left.len() - 50)
                    } else {
                        String::new()
                    }
                );
            }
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

/// A trigger study's sweep command (its file has a `[trigger]` table, its folder a
/// `branches.json`), run here; none for a parameter study.
fn trigger_study(cmd: &SweepCommand) -> Result<Option<Result<()>>> {
    use crate::studies::trigger::{collect, is_trigger_study, TriggerDir, TriggerStudy};
    let is_file = |p: &std::path::Path| -> Result<bool> {
        Ok(is_trigger_study(&crate::engine::io::read_text_capped(p)?))
    };
    let is_dir = |p: &std::path::Path| p.join("branches.json").is_file();
    Ok(Some(match cmd {
        SweepCommand::Plan(a) if is_file(&a.study)? => {
            if a.preset.is_some() {
                bail!("--preset: a trigger study names its fault in the file");
            }
            let study = TriggerStudy::from_file(&a.study)?;
            super::trigger::run_trigger_study(
                &study,
                &TriggerDir {
                    root: a.out.clone(),
                },
                1,
                true,
            )
        }
        SweepCommand::Run(a) if is_file(&a.study)? => {
            if a.preset.is_some() {
                bail!("--preset: a trigger study names its fault in the file");
            }
            let study = TriggerStudy::from_file(&a.study)?;
            let jobs = a
                .jobs
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            super::trigger::run_trigger_study(
                &study,
                &TriggerDir {
                    root: a.out.clone(),
                },
                jobs,
                false,
            )
        }
        SweepCommand::Task(a) if is_dir(&a.dir) => {
            let dir = TriggerDir {
                root: a.dir.clone(),
            };
            let clock = Instant::now();
            let never = std::sync::atomic::AtomicBool::new(false);
            let label = dir.task_label(a.index)?;
            eprintln!("task {} ({label}): begins", a.index);
            let was_done = dir.run_task(a.index, a.jobs, &never)?;
            eprintln!(
                "task {} ({label}): {} in {:.1} s",
                a.index,
                if was_done { "already finished" } else { "done" },
                clock.elapsed().as_secs_f64()
            );
            Ok(())
        }
        SweepCommand::Reuse(a) if is_dir(&a.dir) => {
            let (to, from) = (
                TriggerDir {
                    root: a.dir.clone(),
                },
                TriggerDir {
                    root: a.from.clone(),
                },
            );
            if !is_dir(&a.from) {
                bail!(
                    "--from {}: not a planned trigger study (no branches.json)",
                    a.from.display()
                );
            }
            let lines = crate::studies::trigger::reuse::reuse_copies(&to, &from)?;
            let taken: usize = lines.iter().map(|l| l.taken).sum();
            for l in &lines {
                let from_branch = l.from_branch.map_or("-".to_string(), |j| j.to_string());
                eprintln!(
                    "task {:>4} (branch {:>4} <- {from_branch:>4}): {:>4} copies, {:>4} finished before, {:>4} taken{}",
                    l.task,
                    l.branch,
                    l.copies,
                    l.had,
                    l.taken,
                    l.why_not.as_ref().map_or(String::new(), |w| format!("; {w}"))
                );
            }
            eprintln!(
                "{taken} finished copies taken from {} into {}",
                a.from.display(),
                a.dir.display()
            );
            Ok(())
        }
        SweepCommand::Status(a) if is_dir(&a.dir) => {
            let dir = TriggerDir {
                root: a.dir.clone(),
            };
            let lines = crate::studies::trigger::status::task_status(&dir)?;
            let hours = |h: f64| {
                if h.is_finite() {
                    format!("{h:.2}")
                } else {
                    "?".into()
                }
            };
            let (mut finished, mut copies, mut done_copies, mut points, mut done_points) =
                (0, 0, 0, 0, 0);
            let (mut core_s, mut left_h) = (0.0, 0.0);
            // the finished tasks' core time against their estimates [core-hours]
            let mut took = (0.0, 0.0);
            for l in &lines {
                let state = if l.done {
                    "finished"
                } else if l.unreadable.is_some() {
                    "unreadable"
                } else if l.finished > 0 {
                    "part-run"
                } else {
                    "not begun"
                };
                let what = if l.weakening { "run" } else { "copies" };
                println!(
                    "task {:>4} {state:<10} {:>5} of {:>5} {what:<6} {:>7} core-hours spent, estimate {:>6} core-hours: {}{}",
                    l.task,
                    l.finished,
                    l.copies,
                    hours(l.core_s / 3600.0),
                    hours(l.estimate_core_hours),
                    l.label,
                    l.unreadable.as_ref().map_or(String::new(), |e| format!(" ({e})"))
                );
                finished += l.done as usize;
                if l.weakening {
                    points += 1;
                    done_points += l.done as usize;
                } else {
                    copies += l.copies;
                    done_copies += l.finished;
                }
                if l.core_s.is_finite() {
                    core_s += l.core_s;
                    if l.done {
                        took.0 += l.core_s / 3600.0;
                        took.1 += l.estimate_core_hours;
                    }
                }
                left_h += l.left_core_hours;
            }
            println!(
                "{finished} of {} tasks finished: {done_copies} of {copies} copies, {done_points} of {points} weakening points; {:.2} core-hours spent (each copy's wall time on its core); the plan estimates {} core-hours for what is left{}",
                lines.len(),
                core_s / 3600.0,
                hours(left_h),
                if took.1 > 0.0 {
                    format!(
                        " (the finished tasks took {:.2} times their estimates)",
                        took.0 / took.1
                    )
                } else {
                    String::new()
                }
            );
            Ok(())
        }
        SweepCommand::Collect(a) if is_dir(&a.dir) => {
            let c = collect(&TriggerDir {
                root: a.dir.clone(),
            })?;
            for f in &c.files {
                eprintln!("wrote {}", f.display());
            }
            eprintln!("{} of {} tasks finished", c.finished, c.tasks);
            Ok(())
        }
        _ => return Ok(None),
    }))
}
