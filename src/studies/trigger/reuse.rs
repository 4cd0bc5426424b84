//! Copies shared between two planned trigger studies. A copy's outcome is fixed by its branch
//! state, its specification, the branch's limits and the number of null twins (which grain a
//! twin kicks), and the engine gives the same bits on any thread count; so where a second grid
//! branches the same states as a first — a finer ω grid, more amplitudes — the copies both
//! grids list need not be run twice. [`reuse_copies`] finds, for each unfinished branch task
//! of one folder, the other folder's branch whose state file holds the same bytes, checks that
//! the limits and the null twins agree, and appends that branch's finished copies which this
//! task also lists to the task's `copies.jsonl` (each line marked `reused_from`), so that
//! `sweep task` runs only the rest.
//!
//! The copies carry no build: the other folder must have been run by a build whose engine
//! gives the same bits on the same kind of machine (the same code and the same maths library:
//! the perturbation's sines and the configuration's powers come from the platform's), and
//! with the `study.toml` and plan it holds now. That is the caller's to know.
//!
//! Layer: a study (engine, measurements); nothing of the lab.

use super::{branch_limits, open_copies_locked, read_done, Task, TriggerDir};
use crate::engine::io::state_io;
use crate::measure::trigger::CopySpec;
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::io::Write;

/// What [`reuse_copies`] did for one branch task of the receiving folder.
#[derive(Debug, Clone)]
pub struct Reused {
    /// Its task index (`sweep task --index`).
    pub task: usize,
    /// Its branch.
    pub branch: usize,
    /// The other folder's branch with the same state, if one has it.
    pub from_branch: Option<usize>,
    /// The copies the task lists.
    pub copies: usize,
    /// Of those, finished in its `copies.jsonl` before.
    pub had: usize,
    /// Of those, taken from the other folder now.
    pub taken: usize,
    /// Why nothing was taken, where nothing could be.
    pub why_not: Option<String>,
}

fn content_hash(bytes: &[u8]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    bytes.hash(&mut h);
    h.finish()
}

fn state_bytes(dir: &TriggerDir, rel: &str) -> Result<Vec<u8>> {
    let path = dir.root.join(rel);
    state_io::read_file(&path).with_context(|| format!("branch state {}", path.display()))
}

/// Seed every unfinished branch task of `to` with the finished copies of `from` that it
/// lists (see the module's doc). Nothing is taken for a branch whose limits or number of null
/// twins differ, a finished task, or a task another process is running; a task that cannot be
/// read or written says why and the others go on. Returns one line per branch task, in task
/// order.
pub fn reuse_copies(to: &TriggerDir, from: &TriggerDir) -> Result<Vec<Reused>> {
    let same_folder = match (to.root.canonicalize(), from.root.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same_folder {
        bail!("a folder cannot take copies from itself");
    }
    let (to_study, to_plan) = (to.study()?, to.plan()?);
    let (from_study, from_plan) = (from.study()?, from.plan()?);
    // the source's states by content: a hash to find candidates, the bytes to decide
    let mut by_hash: HashMap<u64, Vec<usize>> = HashMap::new();
    let mut unreadable = 0;
    for (j, b) in from_plan.branches.iter().enumerate() {
        match state_bytes(from, &b.state) {
            Ok(bytes) => by_hash.entry(content_hash(&bytes)).or_default().push(j),
            Err(_) => unreadable += 1,
        }
    }
    let twins = (to_study.trigger.null_twins, from_study.trigger.null_twins);
    let from_root = from
        .root
        .canonicalize()
        .unwrap_or_else(|_| from.root.clone());
    let mut out = Vec::new();
    for (task, t) in TriggerDir::tasks(&to_plan).into_iter().enumerate() {
        let Task::Branch(k) = t else { continue };
        let copies = to_study
            .trigger
            .copies(to_plan.omega_ring, to_plan.branches[k].omega_af);
        let mut line = Reused {
            task,
            branch: k,
            from_branch: None,
            copies: copies.len(),
            had: 0,
            taken: 0,
            why_not: None,
        };
        let seeded = seed_task(SeedTask {
            to,
            to_study: &to_study,
            to_plan: &to_plan,
            k,
            copies: &copies,
            from,
            from_study: &from_study,
            from_plan: &from_plan,
            by_hash: &by_hash,
            unreadable,
            twins,
            from_root: &from_root,
            line: &mut line,
        });
        if let Err(e) = seeded {
            line.why_not = Some(format!("{e:#}"));
        }
        out.push(line);
    }
    Ok(out)
}

struct SeedTask<'a> {
    to: &'a TriggerDir,
    to_study: &'a super::TriggerStudy,
    to_plan: &'a super::Plan,
    k: usize,
    copies: &'a [CopySpec],
    from: &'a TriggerDir,
    from_study: &'a super::TriggerStudy,
    from_plan: &'a super::Plan,
    by_hash: &'a HashMap<u64, Vec<usize>>,
    unreadable: usize,
    twins: (usize, usize),
    from_root: &'a std::path::Path,
    line: &'a mut Reused,
}

/// One task of [`reuse_copies`]: fills `line` (a refusal in `why_not`), errors on i/o.
fn seed_task(s: SeedTask<'_>) -> Result<()> {
    let t = Task::Branch(s.k);
    let done_file = s.to.task_dir(t).join("copies.jsonl");
    let line = s.line;
    if s.to.result_file(t).is_file() {
        line.had = s.copies.len();
        line.why_not = Some("the task is finished".into());
        return Ok(());
    }
    let bytes = state_bytes(s.to, &s.to_plan.branches[s.k].state)?;
    let mut found = None;
    for &j in s.by_hash.get(&content_hash(&bytes)).into_iter().flatten() {
        if state_bytes(s.from, &s.from_plan.branches[j].state)? == bytes {
            found = Some(j);
            break;
        }
    }
    let Some(j) = found else {
        line.why_not = Some(format!(
            "no branch state of {} holds these bytes{}",
            s.from.root.display(),
            if s.unreadable > 0 {
                format!(" ({} of its states could not be read)", s.unreadable)
            } else {
                String::new()
            }
        ));
        return Ok(());
    };
    line.from_branch = Some(j);
    let (mine, theirs) = (
        branch_limits(s.to_study, s.to_plan, s.k),
        branch_limits(s.from_study, s.from_plan, j),
    );
    if mine != theirs {
        line.why_not = Some(format!(
            "the limits differ: cap {} / {} time units, periods {} / {}, follow cap {} / {} time units (here / there)",
            mine.cap, theirs.cap, mine.periods, theirs.periods, mine.follow_cap, theirs.follow_cap
        ));
        return Ok(());
    }
    if s.twins.0 != s.twins.1 {
        line.why_not = Some(format!(
            "the null twins differ ({} here, {} there): which grain a twin kicks depends on their number",
            s.twins.0, s.twins.1
        ));
        return Ok(());
    }
    std::fs::create_dir_all(s.to.task_dir(t))
        .with_context(|| format!("cannot create {}", s.to.task_dir(t).display()))?;
    // locked as a running task locks it: a task running now is left alone (it read its
    // finished copies when it began, so it would not use these)
    let Some(mut file) = open_copies_locked(&done_file)? else {
        line.why_not = Some("another process is running the task".into());
        return Ok(());
    };
    let have = read_done(&done_file)?;
    line.had = s
        .copies
        .iter()
        .filter(|c| have.iter().any(|(o, _)| o.spec == **c))
        .count();
    let src = s.from.task_dir(Task::Branch(j));
    let src_mark = s.from_root.join("tasks").join(
        src.file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default(),
    );
    let mut lines = String::new();
    let mut taken: Vec<CopySpec> = Vec::new();
    for (o, wall) in read_done(&src.join("copies.jsonl"))? {
        let wanted = s.copies.contains(&o.spec);
        let present = have.iter().any(|(h, _)| h.spec == o.spec) || taken.contains(&o.spec);
        if wanted && !present {
            taken.push(o.spec);
            let v = serde_json::json!({
                "outcome": o,
                "wall_s": wall,
                "reused_from": src_mark.display().to_string(),
            });
            lines.push_str(&v.to_string());
            lines.push('\n');
        }
    }
    if lines.is_empty() {
        line.why_not = Some("the other branch has no finished copy this task lacks".into());
        return Ok(());
    }
    file.write_all(lines.as_bytes())
        .and_then(|()| file.flush())
        .with_context(|| format!("cannot write {}", done_file.display()))?;
    line.taken = taken.len();
    Ok(())
}
