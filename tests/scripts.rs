//! Every script in `scripts/` that the README or the docs name, run once with short
//! arguments: it exits 0 and prints what it promises. `lammps_crosscheck.sh` runs in
//! `tests/lammps.rs`, `slurm_single_node.sh` in `tests/slurm.rs`, `read_recording.py` and `recording_to_pandas.py` on a real recording
//! in `tests/recording.rs`, and `test.sh` is the suite
//! itself (CI runs it); the Python tables run on the study outputs kept in `docs/study/`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fault-lab-scripts-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `cmd` from the repository's root; its stdout, failing the test (with its stderr)
/// unless it exits 0.
fn ok(cmd: &mut Command) -> String {
    let o = cmd.current_dir(root()).output().expect("start the script");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    );
    assert!(o.status.success(), "{cmd:?}: {}\n{out}\n{err}", o.status);
    out
}

#[test]
fn the_python_tables_run_on_the_kept_study_outputs() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["scripts/cycle_table.py", "docs/study/cycle/spec-default"],
            "slips",
        ),
        (
            &[
                "scripts/song_table.py",
                "docs/study/song",
                "--earlier",
                "docs/study/song.md",
            ],
            "| task |",
        ),
        (
            &[
                "scripts/ring_reeval.py",
                "docs/study/ring",
                "--against",
                "docs/study/oscillations/summary.csv",
            ],
            "| task |",
        ),
        (
            &["scripts/resonance_table.py", "docs/study/ring"],
            "| point |",
        ),
        (
            &[
                "scripts/slip_classes.py",
                "docs/study/cycle/spec-default",
                "docs/study/slips/light-plate",
            ],
            "failures (Δμ ≥ 0.004, Δx ≥ 0.6 d): 19",
        ),
    ];
    for (args, says) in cases {
        let out = ok(Command::new("python3").args(*args));
        assert!(
            out.contains(says),
            "{args:?} does not print {says:?}: {out}"
        );
    }
}

#[test]
fn the_study_and_screenshot_keepers_copy_what_they_say() {
    let d = scratch("keep");
    let out = ok(Command::new("bash")
        .arg("scripts/keep_study.sh")
        .arg("docs/study/song")
        .arg(d.join("kept")));
    assert!(out.contains("kept 82 finished tasks"), "{out}");
    assert!(d.join("kept/tasks.json").is_file());
    // the screenshot copier, from a folder of stand-in pictures into another folder
    let src = d.join("shots");
    std::fs::create_dir_all(&src).unwrap();
    let names: Vec<String> = (1..=7)
        .map(|k| format!("guide-{k}.png"))
        .chain(["ui-classroom.png", "ui-mode.png", "ui-e2e.png"].map(String::from))
        .collect();
    for n in &names {
        std::fs::write(src.join(n), n.as_bytes()).unwrap();
    }
    ok(Command::new("bash")
        .arg("scripts/renew_screenshots.sh")
        .env("SRC", &src)
        .env("DEST", d.join("docs")));
    assert_eq!(
        std::fs::read(d.join("docs/teaching/classroom.png")).unwrap(),
        b"ui-classroom.png"
    );
    assert!(d.join("docs/lab.png").is_file());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_benchmark_scripts_run_short() {
    let out = ok(Command::new("bash")
        .args(["scripts/bench_ab.sh", "1", BIN, BIN])
        .env("STEPS", "300"));
    // a line per binary with a measured rate (a failed bench ends the script with its error)
    let rates: Vec<f64> = out
        .lines()
        .filter_map(|l| l.split("max ").nth(1)?.split(',').next()?.parse().ok())
        .collect();
    assert!(!rates.is_empty() && rates.iter().all(|r| *r > 0.0), "{out}");
    // and a binary that cannot bench makes it fail, saying so
    let o = Command::new("bash")
        .args(["scripts/bench_ab.sh", "1", "/bin/false"])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        !o.status.success(),
        "bench_ab.sh exited 0 with a failing binary"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("bench failed"));
    let d = scratch("cores");
    let out = ok(Command::new("bash")
        .args(["scripts/bench_cores.sh", BIN, "smoke"])
        .env("QUICK", "1")
        .env("OUT", &d));
    assert!(out.contains("smoke run200 rc=0"), "{out}");
    assert!(out.contains("dense replicas efficiency"), "{out}");
    let _ = std::fs::remove_dir_all(&d);
    if common::prerequisite("LAMMPS (lmp)", which("lmp")) {
        let out = ok(Command::new("bash")
            .arg("scripts/bench_vs_lammps.sh")
            .env("FAULT_LAB", BIN)
            .env("STEPS", "300")
            .env("ROUNDS", "1"));
        let last = out.lines().last().unwrap_or_default();
        assert!(last.starts_with("ratio_1t="), "{out}");
    }
    // the scaling table, for the shipped state and twice its length (LAMMPS beside it when
    // it is installed, which `prerequisite` above has required)
    let lammps = if which("lmp") { "1" } else { "0" };
    let out = ok(Command::new("bash")
        .arg("scripts/bench_scaling.sh")
        .env("FAULT_LAB", BIN)
        .env("TILES", "1 2")
        .env("PSTEPS", "400000")
        .env("ROUNDS", "1")
        .env("LAMMPS", lammps)
        .env("COMPARE", BIN));
    assert!(
        out.contains("| 2200 | 2600 |"),
        "no row for the doubled fault: {out}"
    );
    // the same binary as its own COMPARE: a ratio per size and thread count, four positive
    // numbers (how near 1 they come says nothing in a smoke run: one round of 150–300 steps
    // beside the suite's other tests gave 0.76 … 2.1 for one binary against itself here)
    let last = out.lines().last().unwrap_or_default();
    let same: Vec<f64> = last
        .strip_prefix("after_before=")
        .unwrap_or_else(|| panic!("no after_before line: {out}"))
        .split_whitespace()
        .flat_map(|s| s.split(':').nth(1).unwrap_or_default().split('/'))
        .filter_map(|x| x.parse().ok())
        .collect();
    assert!(
        same.len() == 4 && same.iter().all(|r| r.is_finite() && *r > 0.0),
        "{out}"
    );
    assert!(out.contains("COMPARE, the same rounds:"), "{out}");
    let row = out
        .lines()
        .find(|l| l.starts_with("| 2200 | 2600 |"))
        .unwrap_or_default();
    // the per-particle ratios of the doubled fault's row: two positive numbers
    let ratios: Vec<f64> = row
        .rsplit('|')
        .nth(1)
        .unwrap_or_default()
        .split('/')
        .filter_map(|x| x.trim().parse().ok())
        .collect();
    assert!(
        ratios.len() == 2 && ratios.iter().all(|r| *r > 0.0),
        "{out}"
    );
}

/// scripts/recording_size.sh, short: a finalised recording of a few seconds, its size per time
/// unit printed from the file it measured (kept with OUT= to check it against the file), and
/// the lab it started gone afterwards (its process group ended).
#[test]
fn the_recording_size_script_runs_short() {
    let d = scratch("recsize");
    let rrd = d.join("s.rrd");
    let out = ok(Command::new("bash")
        .args(["scripts/recording_size.sh", "3", "4"])
        .env("FAULT_LAB", BIN)
        .env("OUT", &rrd));
    let bytes = std::fs::metadata(&rrd).expect("the kept recording").len();
    let mb: f64 = out
        .split(": ")
        .nth(1)
        .and_then(|r| r.split(" MB").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no size in {out}"));
    assert!(
        (mb - bytes as f64 / 1e6).abs() < 0.006,
        "{out} for {bytes} bytes"
    );
    assert!(out.contains("kB per time unit"), "{out}");
    let left = Command::new("sh")
        .args([
            "-c",
            &format!(
                "pgrep -f '[s]erve --port 0 --record {}' || true",
                rrd.display()
            ),
        ])
        .output()
        .unwrap();
    assert!(left.stdout.is_empty(), "the script left its lab running");
    let _ = std::fs::remove_dir_all(&d);
}

fn which(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd}")])
        .output()
        .is_ok_and(|o| o.status.success())
}
