//! Triggering on twin copies (`measure::trigger`), on SPEC's model from the shipped state:
//! the branching run takes a stick state late in the cycle; from it the control fails exactly
//! when the run failed (to the step), a null twin's trajectory parts from the control's, and a
//! static pressure drop advances the failure as Coulomb's threshold predicts. Then the whole
//! study through the command line: `trigger --plan-only`, `sweep task`, `sweep collect`.

use fault_lab::engine::io::shipped::default_world;
use fault_lab::measure::trigger::{
    branch_run, null_grain, run_copy, CopyKind, CopyLimits, CopySpec, NULL_KICK,
};
use std::process::Command;
use std::sync::atomic::AtomicBool;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

#[test]
fn control_null_twin_and_a_pressure_step_from_a_branch_state() {
    let start = default_world().unwrap();
    let never = AtomicBool::new(false);
    // late in the cycle, where chaos moves the failure by a few time units (half-way
    // through it, two realizations part by hundreds)
    let run = branch_run(&start, 1, &[0.8], 5000.0, &never).expect("branching run");
    assert_eq!(run.failures.len(), 2, "{:?}", run.failures);
    assert!(run.failures.iter().all(|f| f.is_failure()));
    let (b, state) = run.branches.first().expect("a branch state at φ = 0.8");
    assert!((b.phase - 0.8).abs() < 0.05, "{b:?}");
    assert_eq!(b.t_failure, run.failures[1].t_start);
    assert!((state.time() - b.t).abs() < 1e-9);
    let limits = CopyLimits {
        cap: 2.0 * b.remaining(),
        periods: 10.0,
        follow_cap: 2000.0,
    };
    let twins = 2;
    let copies = [
        CopyKind::Control,
        CopyKind::Null { twin: 0 },
        CopyKind::Null { twin: 1 },
        CopyKind::PressureStep {
            delta: 0.02,
            ramp: 20.0,
        },
        CopyKind::PressureStep {
            delta: 0.02,
            ramp: 0.0,
        },
    ];
    let (never, limits) = (&never, &limits);
    let outcomes: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = copies
            .iter()
            .map(|&kind| {
                s.spawn(move || {
                    run_copy(state, CopySpec { kind, follow: 0 }, twins, limits, never)
                        .unwrap()
                        .failure
                        .expect("every copy fails before its cap")
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let (control, nulls, ramped, sudden) = (outcomes[0], &outcomes[1..3], outcomes[3], outcomes[4]);
    // the control is the run's own continuation: the same failure, to the sample
    assert_eq!(
        control.t_start, b.t_failure,
        "control {control:?} vs run {b:?}"
    );
    assert_eq!(control.dx, run.failures[1].dx);
    // a null twin: the same state but one grain 10⁻⁹ d/time faster; its trajectory parts
    // from the control's (positions differ after 20 time units) by far less than a grain
    let g = null_grain(0, twins, state.n_grains());
    let (mut a, mut n) = (state.clone(), state.clone());
    n.particles_mut().vel[g].x += NULL_KICK;
    a.step_n(20_000);
    n.step_n(20_000);
    let apart = (0..a.n_grains())
        .map(|i| (a.particles().pos[i] - n.particles().pos[i]).norm())
        .fold(0.0, f64::max);
    assert!(apart > 0.0 && apart < 0.1, "null twin {apart} d apart");
    let chaos = nulls
        .iter()
        .map(|f| (f.t_start - control.t_start).abs())
        .fold(0.0, f64::max);
    // Coulomb: a pressure lowered quasi-statically (δ = 2 % over 20 time units, ten ring
    // periods) lowers the threshold μ_s p A, so the copy fails when the spring force reaches
    // (1 − δ(t)) of the control's at failure: where the control's own loading curve crosses
    // that falling threshold
    let c = start.config();
    let area = c.system.lx * c.system.ly;
    let f_fail = control.mu_start * c.drive.pressure * area;
    let (delta, ramp) = (0.02, 20.0);
    let mut w = state.clone();
    let crossing = loop {
        w.step_n(100);
        let since = w.time() - b.t;
        let threshold = (1.0 - delta * (since / ramp).min(1.0)) * f_fail;
        if w.spring_force() >= threshold || w.time() >= control.t_start {
            break w.time();
        }
    };
    let predicted = control.t_start - crossing;
    let advance = control.t_start - ramped.t_start;
    eprintln!(
        "control fails at {:.1} (μ_s {:.4}), null twins at {:.1} and {:.1} (μ_s {:.4}, {:.4}); δ = {delta} over {ramp}: at {:.1} (μ_s {:.4}, advance {advance:.1}, Coulomb on the control's loading curve {predicted:.1}, with the spring held fast {:.1}); δ at once: at {:.1} (μ_s {:.4}, advance {:.1})",
        control.t_start,
        control.mu_start,
        nulls[0].t_start,
        nulls[1].t_start,
        nulls[0].mu_start,
        nulls[1].mu_start,
        ramped.t_start,
        ramped.mu_start,
        control.mu_start * delta * c.drive.pressure * area / (c.drive.spring_k * c.drive.velocity),
        sudden.t_start,
        sudden.mu_start,
        control.t_start - sudden.t_start,
    );
    // tolerance: the threshold itself moves between realizations by the null twins' shift
    // (three of them allowed), and the lowered load relaxes the layer a little, which moves
    // its curve: a sixth of the prediction
    assert!(
        (advance - predicted).abs() <= predicted / 6.0 + 3.0 * chaos,
        "advance {advance:.1} vs {predicted:.1} (null shift {chaos:.1})"
    );
}

/// `trigger` planning one cycle's state at `phases` into `out`, with one ω (ω_ring), the
/// compressive transient form at `amplitudes`, one null twin and no failure followed.
fn one_state_grid<'a>(phases: &'a str, amplitudes: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "trigger",
        "--cycles",
        "1",
        "--phases",
        phases,
        "--omega-over-ring",
        "1",
        "--no-omega-af",
        "--amplitudes",
        amplitudes,
        "--forms",
        "compressive",
        "--shapes",
        "transient",
        "--null-twins",
        "1",
        "--follow",
        "0",
        "--plan-only",
        "--out",
        out,
    ]
}

/// The study through the command line on a one-cell grid (its phase asked twice, which is one
/// state): the plan writes the branch state, the task list and a Slurm array script; `sweep task` runs the copies; `sweep
/// collect` writes the tables, figures and report, the control's failure that of the plan's
/// run and every copy reported.
#[test]
fn a_trigger_study_plans_runs_and_collects_through_the_command_line() {
    let dir = std::env::temp_dir().join(format!("fault-lab-trigger-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |args: &[&str]| {
        let o = Command::new(BIN)
            .args(args)
            .output()
            .expect("run fault-lab");
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let d = dir.to_str().unwrap();
    // a phase asked twice is one state: branched once, the second listed as missing
    run(&one_state_grid("0.9,0.9", "0.1", d));
    for f in [
        "study.toml",
        "branches.json",
        "sweep.sbatch",
        "branches/branch-0000.flstate",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let sbatch = std::fs::read_to_string(dir.join("sweep.sbatch")).unwrap();
    assert!(sbatch.contains("#SBATCH --array=0-0"), "{sbatch}");
    // the folder resumes: planning again runs nothing and keeps the plan
    let plan = std::fs::read_to_string(dir.join("branches.json")).unwrap();
    run(&[
        "sweep",
        "plan",
        &dir.join("study.toml").to_string_lossy(),
        "--out",
        d,
    ]);
    assert_eq!(
        std::fs::read_to_string(dir.join("branches.json")).unwrap(),
        plan
    );
    let e = Command::new(BIN)
        .args(["sweep", "task", d, "--index", "1"])
        .output()
        .unwrap();
    assert_eq!(e.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&e.stderr).contains("out of range"));
    run(&["sweep", "task", d, "--index", "0", "--jobs", "2"]);
    run(&["sweep", "collect", d]);
    for f in [
        "trigger.csv",
        "trigger.json",
        "trigger.md",
        "advance_vs_omega.png",
        "advance_vs_phase.png",
        "threshold.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("trigger.json")).unwrap()).unwrap();
    let plan: serde_json::Value = serde_json::from_str(&plan).unwrap();
    assert_eq!(
        (
            plan["branches"].as_array().map(Vec::len),
            plan["missing"].as_array().map(Vec::len)
        ),
        (Some(1), Some(1)),
        "one state for the phase asked twice: {}",
        plan["missing"]
    );
    let b = &json["branches"][0];
    assert_eq!(
        b["control"]["failure"]["t_start"], plan["branches"][0]["branch"]["t_failure"],
        "{b}"
    );
    assert_eq!(b["nulls"].as_array().unwrap().len(), 1);
    assert_eq!(b["perturbed"].as_array().unwrap().len(), 1);
    let csv = std::fs::read_to_string(dir.join("trigger.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "{csv}");
    // the criterion's mirror, from the branch's own numbers: later than every realization
    // and by two spreads after the control
    let times: Vec<f64> = b["null_spread"]["times"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    let sd = b["null_spread"]["sd"].as_f64().unwrap_or(f64::NAN);
    let t_copy = times[0] - b["perturbed"][0]["advance"].as_f64().unwrap();
    let latest = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mirrored = b["null_spread"]["censored"] == 0
        && times.len() >= 2
        && t_copy > latest
        && t_copy - times[0] >= 2.0 * sd;
    let late = json["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["phase"].is_null())
        .unwrap();
    assert_eq!(late["delayed"], mirrored as u64, "{late}");
    assert_eq!(
        json["advance_possible"][1], 1,
        "{}",
        json["advance_possible"]
    );
    let md = std::fs::read_to_string(dir.join("trigger.md")).unwrap();
    assert!(
        md.contains(&format!(
            "compressive A = 0.1: of 1 late copies, {} advanced and {} delayed beyond chance",
            late["beyond"], late["delayed"]
        )),
        "{md}"
    );
    reuse_the_copies_of_a_shared_state(&dir, &run);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A second grid on the same state (a second amplitude) planned beside `first` (a finished
/// one-state study): `sweep reuse` takes the three copies the grids share — from a folder
/// where that state is another branch number, past a line a killed run cut short — refuses
/// folders whose limits, null twins or state differ, a plan that points outside its folder and
/// a task another process holds; the task then runs only the new copy, with a result
/// identical, copy for copy, to the same grid run from nothing.
fn reuse_the_copies_of_a_shared_state(first: &std::path::Path, run: &dyn Fn(&[&str]) -> String) {
    use std::path::{Path, PathBuf};
    let root = first.with_extension("reuse");
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let (seeded, fresh) = (root.join("seeded"), root.join("fresh"));
    let s = seeded.to_str().unwrap();
    let f = first.to_str().unwrap();
    run(&one_state_grid("0.9", "0.05,0.1", s));
    let state = "branches/branch-0000.flstate";
    // the same branching from the same start: the same state file, byte for byte
    assert_eq!(
        std::fs::read(seeded.join(state)).unwrap(),
        std::fs::read(first.join(state)).unwrap()
    );
    // copies of a plan, untouched by any task, changed by `edit`
    let copy_plan = |from: &Path, name: &str, edit: &dyn Fn(&Path)| -> PathBuf {
        let to = root.join(name);
        std::fs::create_dir_all(to.join("branches")).unwrap();
        for file in ["study.toml", "branches.json", state] {
            std::fs::copy(from.join(file), to.join(file)).unwrap();
        }
        edit(&to);
        to
    };
    let replace = |file: PathBuf, from: &str, to: &str| {
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.contains(from), "{from} not in {text}");
        std::fs::write(&file, text.replacen(from, to, 1)).unwrap();
    };
    let flip_last_byte = |file: PathBuf| {
        let mut bytes = std::fs::read(&file).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&file, bytes).unwrap();
    };
    copy_plan(&seeded, "fresh", &|_| {});
    let other_cap = copy_plan(&seeded, "other-cap", &|d| {
        replace(d.join("study.toml"), "cap_factor = 2.0", "cap_factor = 3.0")
    });
    let other_twins = copy_plan(&seeded, "other-twins", &|d| {
        replace(d.join("study.toml"), "null_twins = 1", "null_twins = 2")
    });
    let other_state = copy_plan(&seeded, "other-state", &|d| flip_last_byte(d.join(state)));
    let outside = copy_plan(&seeded, "outside", &|d| {
        replace(
            d.join("branches.json"),
            state,
            "../fresh/branches/branch-0000.flstate",
        )
    });
    // `first` with its state as branch 1, after a state of other bytes as branch 0
    let reordered = copy_plan(first, "reordered", &|d| {
        let plan_file = d.join("branches.json");
        let mut plan: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&plan_file).unwrap()).unwrap();
        let mut moved = plan["branches"][0].clone();
        moved["state"] = "branches/branch-0001.flstate".into();
        // the cheaper, so task 0 is branch 1
        plan["branches"][0]["estimate_core_hours"] = 2.0.into();
        moved["estimate_core_hours"] = 1.0.into();
        plan["branches"].as_array_mut().unwrap().push(moved);
        plan["estimate_core_hours"] = 3.0.into();
        std::fs::write(&plan_file, plan.to_string()).unwrap();
        std::fs::copy(d.join(state), d.join("branches/branch-0001.flstate")).unwrap();
        flip_last_byte(d.join(state));
        std::fs::create_dir_all(d.join("tasks/branch-0001")).unwrap();
        std::fs::copy(
            first.join("tasks/branch-0000/copies.jsonl"),
            d.join("tasks/branch-0001/copies.jsonl"),
        )
        .unwrap();
    });
    let taken = |err: &str| -> usize {
        let summary = err
            .lines()
            .find(|l| l.contains(" finished copies taken from "))
            .unwrap_or_else(|| panic!("no summary in {err}"));
        summary.split(' ').next().unwrap().parse().unwrap()
    };
    let copies_file = seeded.join("tasks/branch-0000/copies.jsonl");
    let parsed = |text: &str| {
        text.lines()
            .filter(|l| serde_json::from_str::<serde_json::Value>(l).is_ok())
            .count()
    };
    // the end of a line a killed run cut short
    std::fs::create_dir_all(copies_file.parent().unwrap()).unwrap();
    std::fs::write(&copies_file, "{\"outcome\":{\"delay\":nu").unwrap();

    let err = run(&["sweep", "reuse", s, "--from", reordered.to_str().unwrap()]);
    assert_eq!(taken(&err), 3, "{err}");
    assert!(err.contains("branch    0 <-    1)"), "{err}");
    let lines = std::fs::read_to_string(&copies_file).unwrap();
    assert_eq!((lines.lines().count(), parsed(&lines)), (4, 3), "{lines}");
    assert!(
        lines.lines().skip(1).all(|l| l.contains("reused_from")),
        "{lines}"
    );
    // a second pass, from the first folder, takes nothing more
    let again = run(&["sweep", "reuse", s, "--from", f]);
    assert_eq!(taken(&again), 0, "{again}");
    assert!(
        again.contains("no finished copy this task lacks"),
        "{again}"
    );
    for (spoiled, why) in [
        (&other_cap, "the limits differ"),
        (&other_twins, "the null twins differ"),
        (&other_state, "no branch state"),
    ] {
        let err = run(&["sweep", "reuse", spoiled.to_str().unwrap(), "--from", f]);
        assert!(taken(&err) == 0 && err.contains(why), "{err}");
        assert!(!spoiled.join("tasks/branch-0000/copies.jsonl").exists());
    }
    for (args, why) in [
        (["sweep", "reuse", s, "--from", s], "from itself"),
        (
            ["sweep", "reuse", outside.to_str().unwrap(), "--from", f],
            "not a path inside the study folder",
        ),
    ] {
        let o = Command::new(BIN).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(why), "{err}");
    }
    // a task held by another process: reuse leaves it, a second run of it is refused
    {
        let held = std::fs::OpenOptions::new()
            .append(true)
            .open(&copies_file)
            .unwrap();
        held.lock().unwrap();
        let err = run(&["sweep", "reuse", s, "--from", f]);
        assert!(err.contains("another process is running the task"), "{err}");
        let o = Command::new(BIN)
            .args(["sweep", "task", s, "--index", "0"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("being run by another process"), "{err}");
    }

    let status = |d: &str| {
        let o = Command::new(BIN)
            .args(["sweep", "status", d])
            .output()
            .unwrap();
        assert!(o.status.success(), "{o:?}");
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    // three of four copies, each priced alike: a quarter of the task's estimate is left
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seeded.join("branches.json")).unwrap())
            .unwrap();
    let estimate = plan["branches"][0]["estimate_core_hours"].as_f64().unwrap();
    let now = status(s);
    assert!(
        now.contains("part-run") && now.contains("0 of 1 tasks finished: 3 of 4 copies"),
        "{now}"
    );
    assert!(
        now.contains(&format!(
            "the plan estimates {:.2} core-hours for what is left",
            estimate / 4.0
        )),
        "{now}"
    );
    // an index is not a branch number: the cheaper branch 1 is task 0
    let other = status(reordered.to_str().unwrap());
    let rows: Vec<&str> = other.lines().collect();
    assert!(
        rows[0].starts_with("task    0 part-run") && rows[0].contains("branch 1,"),
        "{other}"
    );
    assert!(
        rows[1].starts_with("task    1 not begun") && rows[1].contains("branch 0,"),
        "{other}"
    );
    assert!(
        other.contains("3 of 6 copies") && other.contains("estimates 2.00 core-hours"),
        "{other}"
    );
    let err = run(&["sweep", "task", s, "--index", "0"]);
    assert!(err.contains("(branch 0, cycle 0 at φ = 0.9"), "{err}");
    let lines = std::fs::read_to_string(&copies_file).unwrap();
    assert_eq!(parsed(&lines), 4, "one copy run: {lines}");
    // finished: counted from its result, even without its copies file
    std::fs::remove_file(&copies_file).unwrap();
    let done = status(s);
    assert!(
        done.contains("1 of 1 tasks finished: 4 of 4 copies")
            && done.contains("estimates 0.00 core-hours for what is left"),
        "{done}"
    );
    std::fs::write(&copies_file, &lines).unwrap();
    let err = run(&["sweep", "reuse", s, "--from", f]);
    assert!(err.contains("the task is finished"), "{err}");
    run(&["sweep", "task", fresh.to_str().unwrap(), "--index", "0"]);
    let result = |d: &Path| {
        let mut v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.join("tasks/branch-0000/result.json")).unwrap(),
        )
        .unwrap();
        // the core time differs by run; every outcome must not
        v.as_object_mut().unwrap().remove("core_s");
        v
    };
    let (r, want) = (result(&seeded), result(&fresh));
    assert_eq!(r["perturbed"].as_array().map(Vec::len), Some(2), "{r}");
    assert_eq!(
        r, want,
        "the seeded task's result differs from the fresh one's"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A grid beyond its budget is refused naming its cost in core-hours, and writes no plan.
#[test]
fn a_grid_over_budget_is_refused_naming_its_cost() {
    let dir = std::env::temp_dir().join(format!("fault-lab-trigger-budget-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = Command::new(BIN)
        .args([
            "trigger",
            "--cycles",
            "1",
            "--phases",
            "0.5",
            "--budget-core-hours",
            "0.01",
            "--plan-only",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("core-hours") && err.contains("budget"),
        "{err}"
    );
    // the branching run is kept for a rerun with a larger budget; no copy is planned
    assert!(err.contains("the plan is kept"), "{err}");
    assert!(dir.join("branches.json").exists());
    assert!(!dir.join("tasks").exists(), "tasks planned over budget");
    // a run that shows no failure within the study's limit is refused, saying so
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("short.toml");
    std::fs::write(
        &study,
        "name = \"short\"\npreset = \"spec-default\"\n[trigger]\ncycles = 1\nmax_run = 5.0\n",
    )
    .unwrap();
    let o = Command::new(BIN)
        .args(["trigger", "--plan-only", "--study"])
        .arg(&study)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no cycle to branch from"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
