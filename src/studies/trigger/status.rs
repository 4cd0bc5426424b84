//! Where a planned trigger study stands, task by task: finished, part-run (how many of its
//! copies are in its `copies.jsonl`) or not begun, the core time spent and the plan's estimate
//! of each — what `fault-lab sweep status` prints, so that a Slurm array or a queue of tasks can
//! be followed without reading the folders by hand.
//!
//! Layer: a study (measurements' types only); nothing of the lab.

use super::{read_done, task_label_in, Task, TriggerDir};
use anyhow::Result;

/// One task of a planned trigger study.
#[derive(Debug, Clone)]
pub struct TaskStatus {
    /// Its index (`sweep task --index`).
    pub task: usize,
    /// What it is (the branch and its phase, or the weakening point).
    pub label: String,
    /// Copies it lists (1 for a weakening point: its one run).
    pub copies: usize,
    /// Of those, finished.
    pub finished: usize,
    /// Whether its result is written.
    pub done: bool,
    /// Core time of its finished copies [s] (copies taken from another study count with the
    /// time they took there).
    pub core_s: f64,
    /// The plan's estimate for the whole task [core-hours].
    pub estimate_core_hours: f64,
}

/// Every task of the planned study in `dir`, in task order.
pub fn task_status(dir: &TriggerDir) -> Result<Vec<TaskStatus>> {
    let study = dir.study()?;
    let plan = dir.plan()?;
    let mut out = Vec::new();
    for (task, t) in TriggerDir::tasks(&plan).into_iter().enumerate() {
        let done = dir.result_file(t).is_file();
        let label = task_label_in(&plan, task);
        let line = match t {
            Task::Branch(k) => {
                let copies = study
                    .trigger
                    .copies(plan.omega_ring, plan.branches[k].omega_af);
                let have = read_done(&dir.task_dir(t).join("copies.jsonl"))?;
                // each listed copy once, as the task counts them
                let mut finished = 0;
                let mut core_s = 0.0;
                for c in &copies {
                    if let Some((_, wall)) = have.iter().find(|(o, _)| o.spec == *c) {
                        finished += 1;
                        core_s += wall;
                    }
                }
                TaskStatus {
                    task,
                    label,
                    copies: copies.len(),
                    finished,
                    done,
                    core_s,
                    estimate_core_hours: plan.branches[k].estimate_core_hours,
                }
            }
            Task::Weakening(_) => {
                let core_s = if done {
                    crate::engine::io::read_text_capped(&dir.result_file(t))
                        .ok()
                        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
                        .and_then(|v| v["wall_s"].as_f64())
                        .unwrap_or(f64::NAN)
                } else {
                    0.0
                };
                let per_point = study.weakening.as_ref().map_or(f64::NAN, |_| {
                    let branches: f64 = plan.branches.iter().map(|b| b.estimate_core_hours).sum();
                    (plan.estimate_core_hours - branches) / plan.weakening.len().max(1) as f64
                });
                TaskStatus {
                    task,
                    label,
                    copies: 1,
                    finished: done as usize,
                    done,
                    core_s,
                    estimate_core_hours: per_point,
                }
            }
        };
        out.push(line);
    }
    Ok(out)
}
