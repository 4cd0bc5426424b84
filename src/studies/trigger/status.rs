//! Where a planned trigger study stands, task by task: finished, part-run (how many of its
//! copies are in its `copies.jsonl`) or not begun, the core time spent and the plan's estimate
//! of each and of what is left — what `fault-lab sweep status` prints, so that a Slurm array or
//! a queue of tasks can be followed without reading the folders by hand.
//!
//! Layer: a study (measurements' types only); nothing of the lab.

use super::{label_of, mean_cycle, read_done, Task, TriggerDir};
use anyhow::Result;
use std::collections::HashSet;

/// One task of a planned trigger study.
#[derive(Debug, Clone)]
pub struct TaskStatus {
    /// Its index (`sweep task --index`).
    pub task: usize,
    /// What it is (the branch and its phase, or the weakening point).
    pub label: String,
    /// A weakening point (one run) rather than a branch's copies.
    pub weakening: bool,
    /// Copies it lists (1 for a weakening point: its one run).
    pub copies: usize,
    /// Of those, finished.
    pub finished: usize,
    /// Whether its result is written.
    pub done: bool,
    /// Wall time of its finished copies, each on one core [s] (copies taken from another
    /// study count with the time they took there; NaN where a result does not say).
    pub core_s: f64,
    /// The plan's estimate for the whole task [core-hours].
    pub estimate_core_hours: f64,
    /// The plan's estimate for its unfinished copies, each priced as the plan prices it
    /// (its control's remaining time, a failure, and a cycle per failure followed)
    /// [core-hours].
    pub left_core_hours: f64,
    /// Why the task's files could not be read, if they could not (the others are reported).
    pub unreadable: Option<String>,
}

/// Every task of the planned study in `dir`, in task order.
pub fn task_status(dir: &TriggerDir) -> Result<Vec<TaskStatus>> {
    let study = dir.study()?;
    let plan = dir.plan()?;
    let cycle = mean_cycle(&plan.failures);
    let duration =
        plan.failures.iter().map(|f| f.duration).sum::<f64>() / plan.failures.len().max(1) as f64;
    let weakening_each = {
        let branches: f64 = plan.branches.iter().map(|b| b.estimate_core_hours).sum();
        (plan.estimate_core_hours - branches).max(0.0) / plan.weakening.len().max(1) as f64
    };
    let mut out = Vec::new();
    for (task, t) in TriggerDir::tasks(&plan).into_iter().enumerate() {
        let done = dir.result_file(t).is_file();
        let weakening = matches!(t, Task::Weakening(_));
        let mut line = TaskStatus {
            task,
            label: label_of(&plan, t),
            weakening,
            copies: 1,
            finished: 0,
            done,
            core_s: 0.0,
            estimate_core_hours: weakening_each,
            left_core_hours: if done { 0.0 } else { weakening_each },
            unreadable: None,
        };
        // a finished task is read from its result; a part-run one from its copies
        let result_core_s = || {
            crate::engine::io::read_text_capped(&dir.result_file(t))
                .ok()
                .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
                .and_then(|v| v[if weakening { "wall_s" } else { "core_s" }].as_f64())
                .unwrap_or(f64::NAN)
        };
        match t {
            Task::Weakening(_) => {
                line.finished = done as usize;
                if done {
                    line.core_s = result_core_s();
                }
            }
            Task::Branch(k) => {
                let pb = &plan.branches[k];
                let copies = study.trigger.copies(plan.omega_ring, pb.omega_af);
                line.copies = copies.len();
                line.estimate_core_hours = pb.estimate_core_hours;
                if done {
                    line.finished = copies.len();
                    line.core_s = result_core_s();
                } else {
                    match read_done(&dir.task_dir(t).join("copies.jsonl")) {
                        Ok(have) => {
                            // each listed copy once, as the task counts them
                            let mut seen = HashSet::new();
                            let mut walls = std::collections::HashMap::new();
                            for (o, wall) in &have {
                                let key = serde_json::to_string(&o.spec).unwrap_or_default();
                                if seen.insert(key.clone()) {
                                    walls.insert(key, *wall);
                                }
                            }
                            let price = |follow: usize| {
                                pb.branch.remaining() + duration + follow as f64 * cycle
                            };
                            let (mut all, mut left) = (0.0, 0.0);
                            for c in &copies {
                                let key = serde_json::to_string(c).unwrap_or_default();
                                all += price(c.follow);
                                match walls.get(&key) {
                                    Some(w) => {
                                        line.finished += 1;
                                        line.core_s += w;
                                    }
                                    None => left += price(c.follow),
                                }
                            }
                            line.left_core_hours = if all > 0.0 {
                                pb.estimate_core_hours * left / all
                            } else {
                                pb.estimate_core_hours
                            };
                        }
                        Err(e) => {
                            line.left_core_hours = pb.estimate_core_hours;
                            line.unreadable = Some(format!("{e:#}"));
                        }
                    }
                }
            }
        }
        out.push(line);
    }
    Ok(out)
}
