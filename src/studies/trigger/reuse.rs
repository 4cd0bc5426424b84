//! Copies shared between two planned trigger studies: a copy's outcome is fixed by its branch
//! state, its specification and the branch's limits (and the engine gives the same bits on any
//! thread count), so where a second grid branches the same states as a first — a finer ω grid,
//! more amplitudes — the copies both grids list need not be run twice. [`reuse_copies`] finds,
//! for each unfinished branch task of one folder, the other folder's branch whose state file
//! holds the same bytes, checks that the limits and the number of null twins agree, and
//! appends that branch's finished copies which this task also lists to the task's
//! `copies.jsonl` (each line marked `reused_from`), so that `sweep task` runs only the rest.
//!
//! Both folders must have been run by builds whose engine gives the same bits: the copies
//! carry no version, so this is the caller's to know.
//!
//! Layer: a study (engine, measurements); nothing of the lab.

use super::{branch_limits, read_done, Task, TriggerDir};
use crate::measure::trigger::CopySpec;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::io::Write;

/// What [`reuse_copies`] did for one branch task of the receiving folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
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

fn read_state_bytes(dir: &TriggerDir, rel: &str) -> Result<Vec<u8>> {
    // a branch state is written by this program; a folder from elsewhere may hold anything,
    // so a file larger than any state is refused before it is read
    const MAX_STATE_BYTES: u64 = 1 << 30;
    let path = dir.root.join(rel);
    let len = std::fs::metadata(&path)
        .with_context(|| format!("cannot read {}", path.display()))?
        .len();
    if len > MAX_STATE_BYTES {
        bail!(
            "{} is {len} bytes, more than any branch state",
            path.display()
        );
    }
    std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))
}

/// Seed every unfinished branch task of `to` with the finished copies of `from` that it
/// lists (see the module's doc). Nothing is taken from a branch whose limits or number of
/// null twins differ; a finished task is left alone. Returns one line per branch task, in
/// task order.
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
    for (j, b) in from_plan.branches.iter().enumerate() {
        let bytes = read_state_bytes(from, &b.state)?;
        by_hash.entry(content_hash(&bytes)).or_default().push(j);
    }
    let twins = (to_study.trigger.null_twins, from_study.trigger.null_twins);
    let mut out = Vec::new();
    for (task, t) in TriggerDir::tasks(&to_plan).into_iter().enumerate() {
        let Task::Branch(k) = t else { continue };
        let pb = &to_plan.branches[k];
        let copies: Vec<CopySpec> = to_study.trigger.copies(to_plan.omega_ring, pb.omega_af);
        let done_file = to.task_dir(t).join("copies.jsonl");
        let have = read_done(&done_file);
        let had = copies
            .iter()
            .filter(|c| have.iter().any(|(o, _)| o.spec == **c))
            .count();
        let mut line = Reused {
            task,
            branch: k,
            from_branch: None,
            copies: copies.len(),
            had,
            taken: 0,
            why_not: None,
        };
        if to.result_file(t).is_file() {
            line.why_not = Some("the task is finished".into());
            out.push(line);
            continue;
        }
        let bytes = read_state_bytes(to, &pb.state)?;
        let mut found = None;
        for &j in by_hash.get(&content_hash(&bytes)).into_iter().flatten() {
            if read_state_bytes(from, &from_plan.branches[j].state)? == bytes {
                found = Some(j);
                break;
            }
        }
        let Some(j) = found else {
            line.why_not = Some(format!(
                "no branch state of {} holds these bytes",
                from.root.display()
            ));
            out.push(line);
            continue;
        };
        line.from_branch = Some(j);
        let (mine, theirs) = (
            branch_limits(&to_study, &to_plan, k),
            branch_limits(&from_study, &from_plan, j),
        );
        if mine != theirs {
            line.why_not = Some(format!(
                "the limits differ: cap {} / {} time units, periods {} / {}, follow cap {} / {} time units (here / there)",
                mine.cap, theirs.cap, mine.periods, theirs.periods, mine.follow_cap, theirs.follow_cap
            ));
            out.push(line);
            continue;
        }
        if twins.0 != twins.1 {
            line.why_not = Some(format!(
                "the null twins differ ({} here, {} there): which grain a twin kicks depends on their number",
                twins.0, twins.1
            ));
            out.push(line);
            continue;
        }
        let src = from.task_dir(Task::Branch(j));
        let mut lines = String::new();
        let mut taken: Vec<CopySpec> = Vec::new();
        for (o, wall) in read_done(&src.join("copies.jsonl")) {
            let wanted = copies.contains(&o.spec);
            let present = have.iter().any(|(h, _)| h.spec == o.spec) || taken.contains(&o.spec);
            if wanted && !present {
                taken.push(o.spec);
                let v = serde_json::json!({
                    "outcome": o,
                    "wall_s": wall,
                    "reused_from": src.display().to_string(),
                });
                lines.push_str(&v.to_string());
                lines.push('\n');
            }
        }
        line.taken = taken.len();
        if !lines.is_empty() {
            std::fs::create_dir_all(to.task_dir(t))?;
            // appended, as `sweep task` appends: a task running meanwhile loses nothing (at
            // worst it runs a copy that is also taken here, and the first line counts)
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&done_file)
                .with_context(|| format!("cannot write {}", done_file.display()))?;
            let ends_in_newline = std::fs::read(&done_file)
                .map(|b| b.last().is_none_or(|&c| c == b'\n'))
                .unwrap_or(true);
            if !ends_in_newline {
                // a line cut short by a killed run stays one bad line, not two
                lines.insert(0, '\n');
            }
            f.write_all(lines.as_bytes())
                .and_then(|()| f.flush())
                .with_context(|| format!("cannot write {}", done_file.display()))?;
        } else {
            line.why_not = Some("the other branch has no finished copy this task lacks".into());
        }
        out.push(line);
    }
    Ok(out)
}
