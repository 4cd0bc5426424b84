//! The command line as a user meets it: bad input gives a clear error naming what is wrong,
//! a non-zero exit and no output; `run`'s outputs agree with each other (every slip in
//! `slips.csv` is a move of `x_top` in `plate.csv`, `summary.json` counts the same slips) and
//! its final state continues bit-identically.

mod common;

use std::io::{BufRead, Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fault-lab-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn bad_input_is_refused_with_its_reason_and_writes_nothing() {
    let root = temp("bad");
    std::fs::create_dir_all(&root).unwrap();
    let out = root.join("out");
    let o = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["run", "--duration", "0", "--out", o], "--duration"),
        (&["run", "--duration", "NaN", "--out", o], "--duration"),
        (&["run", "--duration", "-1", "--out", o], "-1"),
        (
            &["run", "--duration", "1", "--threads", "0", "--out", o],
            "--threads",
        ),
        (
            &["run", "--duration", "1", "--sample-every", "0", "--out", o],
            "--sample-every",
        ),
        (
            &[
                "run",
                "--duration",
                "1",
                "--perturb-amplitude",
                "0.05",
                "--perturb-omega",
                "ring",
                "--set",
                "contact.mu=0.4",
                "--out",
                o,
            ],
            "another fault",
        ),
        (
            &["cycle", "--state", "no-such.flstate", "--out", o],
            "--omega-ring",
        ),
        (&["cycle", "--duration", "30000", "--out", o], "--duration"),
        (
            &["cycle", "--replica-every", "0.001", "--out", o],
            "--replica-every",
        ),
        (&["cycle", "--window", "400", "--out", o], "--window"),
        (
            &["cycle", "--omega-ring", "NaN", "--out", o],
            "--omega-ring",
        ),
        (&["spectrum", "--times", "230,210", "--out", o], "ascending"),
        // sizes and times from the command line are bounded before anything runs
        (
            &["spectrum", "--every", "1", "--until", "1e12", "--out", o],
            "replicas, more than",
        ),
        (
            &["spectrum", "--every", "1e-9", "--until", "300", "--out", o],
            "replicas, more than",
        ),
        (
            &["spectrum", "--every", "1", "--until", "inf", "--out", o],
            "--until must be a finite",
        ),
        (&["spectrum", "--times", "NaN", "--out", o], "not a time"),
        (&["spectrum", "--times", "inf", "--out", o], "not a time"),
        (&["run", "--duration", "1e12", "--out", o], "--duration"),
        (
            &["run", "--state", "/dev/zero", "--duration", "1", "--out", o],
            "not a regular file",
        ),
        (
            &[
                "run",
                "--config",
                "/dev/zero",
                "--duration",
                "1",
                "--out",
                o,
            ],
            "larger than",
        ),
        (
            &[
                "run",
                "--lammps-data",
                "/dev/zero",
                "--duration",
                "1",
                "--out",
                o,
            ],
            "larger than",
        ),
        (
            &[
                "analyze",
                "window",
                "--duration",
                "1e6",
                "--every",
                "0.001",
                "--out",
                o,
            ],
            "frames",
        ),
        (
            &["spectrum", "--every", "-5", "--until", "300", "--out", o],
            "-5",
        ),
        (
            &[
                "run",
                "--duration",
                "1",
                "--set",
                "contact.bogus=1",
                "--out",
                o,
            ],
            "contact.bogus",
        ),
        (
            &[
                "run",
                "--duration",
                "1",
                "--set",
                "contact.mu=-1",
                "--out",
                o,
            ],
            "contact.mu",
        ),
        (
            &[
                "run",
                "--duration",
                "1",
                "--set",
                "system.lx=30",
                "--out",
                o,
            ],
            "geometry",
        ),
        (
            &[
                "run",
                "--state",
                "/nonexistent.flstate",
                "--duration",
                "1",
                "--out",
                o,
            ],
            "cannot load state",
        ),
        (
            &[
                "run",
                "--config",
                "/nonexistent.toml",
                "--duration",
                "1",
                "--out",
                o,
            ],
            "cannot read config",
        ),
        (
            &["run", "--preset", "nope", "--duration", "1", "--out", o],
            "no preset",
        ),
        (
            &[
                "run",
                "--duration",
                "1",
                "--perturb-amplitude",
                "0.5",
                "--out",
                o,
            ],
            "amplitude",
        ),
        (
            &["analyze", "window", "--duration", "0", "--out", o],
            "--duration",
        ),
        (
            &["prepare", "--out", o, "--set", "system.n_grains=0"],
            "system.n_grains",
        ),
        (&["export-lammps", "--out", o], "contact.history_rescale"),
        (
            &[
                "export-lammps",
                "--set",
                "contact.clip_attractive=true",
                "--out",
                o,
            ],
            "contact.clip_attractive",
        ),
        (&["scan", "--omegas", "0", "--out", o], "--omegas"),
    ];
    for (args, needle) in cases {
        let r = Command::new(BIN).args(*args).output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle),
            "{args:?}: error does not name {needle:?}: {err}"
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // an unreadable state file is refused the same way
    let junk = root.join("junk.flstate");
    std::fs::write(&junk, b"not a state").unwrap();
    let r = Command::new(BIN)
        .args(["run", "--duration", "1", "--out", o, "--state"])
        .arg(&junk)
        .output()
        .unwrap();
    assert!(
        !r.status.success() && String::from_utf8_lossy(&r.stderr).contains("cannot load state")
    );
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// Rows of a CSV as (header index lookup, rows of fields).
fn csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

#[test]
fn run_outputs_agree_and_the_final_state_continues_bit_identically() {
    // the light plate slips often: 100 time units hold several slips
    let out = temp("run");
    let ok = Command::new(BIN)
        .args([
            "run",
            "--preset",
            "light-plate",
            "--duration",
            "100",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(ok.status.success());
    let (ph, plate) = csv(&out.join("plate.csv"));
    let col = |name: &str| ph.iter().position(|h| h == name).unwrap();
    let (t_i, x_i, v_i) = (col("t"), col("x_top"), col("v_top_x"));
    let at = |t: f64| {
        plate
            .iter()
            .find(|r| (r[t_i].parse::<f64>().unwrap() - t).abs() < 1e-6)
            .unwrap_or_else(|| panic!("no plate sample at t = {t}"))
    };
    let (_, slips) = csv(&out.join("slips.csv"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(slips.len() >= 3, "too few slips to check: {}", slips.len());
    assert_eq!(
        summary["slip_count"].as_u64().unwrap() as usize,
        slips.len()
    );
    let v = 0.01; // the preset's drive velocity V
    for (k, s) in slips.iter().enumerate() {
        let (t0, t1, dx): (f64, f64, f64) = (
            s[0].parse().unwrap(),
            s[1].parse().unwrap(),
            s[3].parse().unwrap(),
        );
        let (a, b) = (at(t0), at(t1));
        let moved = b[x_i].parse::<f64>().unwrap() - a[x_i].parse::<f64>().unwrap();
        // both files print the same samples (x to 1e-8, Δx to 1e-6)
        assert!(
            (moved - dx).abs() < 2e-6,
            "slip {k}: Δx {dx} against plate.csv {moved}"
        );
        // the detector's thresholds on the plate's velocity: above 2V at the start (the first
        // sample of the run may open a slip already under way), below V at the end
        let (va, vb): (f64, f64) = (a[v_i].parse().unwrap(), b[v_i].parse().unwrap());
        assert!(va > 2.0 * v || t0 == 200.0, "slip {k} starts at v = {va}");
        assert!(vb < v, "slip {k} ends at v = {vb}");
        let from_summary = summary["slips"][k]["dx"].as_f64().unwrap();
        assert!((from_summary - dx).abs() < 1e-6);
    }
    // the preset as shipped: its measured ω_ring (the number `fault-lab presets` prints)
    // beside Eq. (1)'s, and the seismogram's song around it
    let ring = summary["omega_ring"].as_f64().expect("a preset's ω_ring");
    assert!((ring - 3.4746740945532606).abs() < 1e-12, "{ring}");
    assert_eq!(summary["song_centre"], "omega_ring");
    // spectrogram.csv: windows of 10 every 1 over 100 time units; a window is marked as
    // overlapping a slip exactly when slips.csv says so, and the summary's share is the
    // median over the others
    let (sh, song) = csv(&out.join("spectrogram.csv"));
    assert_eq!(
        &sh[..4],
        [
            "t",
            "song_share_around_omega_ring",
            "song_amplitude_around_omega_ring",
            "overlaps_slip"
        ]
    );
    assert_eq!(song.len(), 91);
    let spans: Vec<(f64, f64)> = slips
        .iter()
        .map(|s| (s[0].parse().unwrap(), s[1].parse().unwrap()))
        .collect();
    let mut stick: Vec<f64> = Vec::new();
    for r in &song {
        let t: f64 = r[0].parse().unwrap();
        let across = spans.iter().any(|&(a, b)| a <= t + 5.0 && b >= t - 5.0);
        assert_eq!(r[3] == "1", across, "window at {t}");
        let share: f64 = r[1].parse().unwrap();
        if !across && share.is_finite() {
            stick.push(share);
        }
    }
    stick.sort_by(f64::total_cmp);
    if let Some(m) = summary["song_share_stick_median"].as_f64() {
        let n = stick.len();
        let median = if n % 2 == 1 {
            stick[n / 2]
        } else {
            0.5 * (stick[n / 2 - 1] + stick[n / 2])
        };
        // the CSV prints 6 decimals
        assert!((median - m).abs() < 1e-6, "median {median} against {m}");
    } else {
        assert!(
            stick.is_empty(),
            "a null share with {} stick windows",
            stick.len()
        );
    }
    // 100 time units in one run equal 60 and then 40 from the saved final state
    let first = temp("first");
    let second = temp("second");
    for (args, dir) in [
        (
            vec!["run", "--preset", "light-plate", "--duration", "60"],
            &first,
        ),
        (vec!["run", "--duration", "40"], &second),
    ] {
        let mut c = Command::new(BIN);
        c.args(&args).arg("--out").arg(dir);
        if dir == &second {
            c.arg("--state").arg(first.join("final_state.flstate"));
        }
        assert!(c.output().unwrap().status.success());
    }
    // a state file is no preset: its ω_ring is unknown, and the song is around ω_AF, named so
    let unmeasured: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(second.join("summary.json")).unwrap())
            .unwrap();
    assert!(unmeasured["omega_ring"].is_null());
    assert_eq!(unmeasured["song_centre"], "omega_af");
    let (_, continued) = csv(&second.join("plate.csv"));
    assert_eq!(
        continued.last(),
        plate.last(),
        "continuation is not bit-identical"
    );
    assert_eq!(
        std::fs::read(second.join("final_state.flstate")).unwrap(),
        std::fs::read(out.join("final_state.flstate")).unwrap()
    );
    for d in [&out, &first, &second] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn cycle_follows_the_run_s_trajectory_and_bins_every_slip() {
    // the same preset and duration through `run` and through `cycle` (which steps the run in
    // other chunks, between replicas): the same trajectory, so the same slips; and cycle's
    // first replica is the state `spectrum` copies at that time, so Eq. (2)'s weight near
    // ω_ring is the same number
    let (run_dir, cycle_dir, spec_dir) = (temp("cycle-run"), temp("cycle"), temp("cycle-spec"));
    let ok = |args: &[&str], out: &PathBuf| {
        let r = Command::new(BIN)
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(
            r.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        String::from_utf8_lossy(&r.stdout).into_owned()
    };
    ok(
        &["run", "--preset", "light-plate", "--duration", "120"],
        &run_dir,
    );
    ok(
        &[
            "cycle",
            "--preset",
            "light-plate",
            "--duration",
            "120",
            "--replica-every",
            "30",
            "--window",
            "4",
            "--threads",
            "1",
        ],
        &cycle_dir,
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cycle_dir.join("cycle.json")).unwrap())
            .unwrap();
    let (_, slips) = csv(&run_dir.join("slips.csv"));
    let cycle_slips = report["slips"].as_array().unwrap();
    assert!(slips.len() >= 2, "too few slips to bin: {}", slips.len());
    assert_eq!(cycle_slips.len(), slips.len());
    for (a, b) in slips.iter().zip(cycle_slips) {
        let t: f64 = a[0].parse().unwrap();
        // slips.csv prints 4 decimals
        assert!((t - b["t_start"].as_f64().unwrap()).abs() < 1e-4);
    }
    // six figures, each with 20 bins before and 10 after; cycle.csv a row per side and bin
    let figures = report["figures"].as_array().unwrap();
    assert_eq!(figures.len(), 6);
    for f in figures {
        assert_eq!(f["before"].as_array().unwrap().len(), 20);
        assert_eq!(f["after"].as_array().unwrap().len(), 10);
    }
    let (h, rows) = csv(&cycle_dir.join("cycle.csv"));
    assert_eq!(rows.len(), 30);
    assert_eq!(h.len(), 2 + 6 * 3);
    for (k, key) in [
        "song_share",
        "song_amplitude",
        "band_energy",
        "eq2",
        "fluctuation",
        "z_only",
    ]
    .iter()
    .enumerate()
    {
        assert_eq!(h[2 + 3 * k], format!("{key}_mean"));
    }
    assert!(rows.iter().all(|r| r.len() == h.len()));
    let (_, replicas) = csv(&cycle_dir.join("replicas.csv"));
    assert_eq!(replicas.len(), 4);
    let t1: f64 = replicas[0][0].parse().unwrap();
    let eq2: f64 = replicas[0][1].parse().unwrap();
    let out = ok(
        &[
            "spectrum",
            "--preset",
            "light-plate",
            "--times",
            &format!("{t1}"),
            "--window",
            "4",
            "--threads",
            "1",
        ],
        &spec_dir,
    );
    let row: Vec<&str> = out.lines().nth(1).unwrap().split(',').collect();
    let near_ring: f64 = row[6].parse().unwrap();
    // spectrum prints 4 decimals, replicas.csv 7 significant digits
    assert!(
        (near_ring - eq2).abs() < 1e-4,
        "spectrum {near_ring} against cycle {eq2}"
    );
    assert!(cycle_dir.join("cycle.png").is_file());
    for d in [&run_dir, &cycle_dir, &spec_dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A plain HTTP/1.0 GET of `path` on 127.0.0.1:`port`: the status code and the body.
fn http_get(port: u16, path: &str) -> (u16, String) {
    let mut c = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect");
    c.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    write!(c, "GET {path} HTTP/1.0\r\nHost: 127.0.0.1:{port}\r\n\r\n").unwrap();
    let mut r = String::new();
    c.read_to_string(&mut r).expect("read the answer");
    let code = r
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = r.split_once("\r\n\r\n").map_or("", |(_, b)| b).to_string();
    (code, body)
}

/// The README's first command: the binary with no arguments serves the lab on
/// 127.0.0.1:8080 (or on FAULT_LAB_PORT when 8080 is taken here), answers the page and the
/// state, and stops cleanly on SIGINT.
#[test]
fn the_bare_binary_serves_the_lab_on_loopback() {
    let mut cmd = Command::new(BIN);
    cmd.env_remove("FAULT_LAB_PORT")
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    let port = if std::net::TcpListener::bind("127.0.0.1:8080").is_ok() {
        8080
    } else {
        let p = common::child::free_port();
        eprintln!("8080 is taken here: FAULT_LAB_PORT={p}");
        cmd.env("FAULT_LAB_PORT", p.to_string());
        p
    };
    let mut server = common::child::Group::spawn(&mut cmd).expect("start the bare binary");
    let mut out = std::io::BufReader::new(server.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert!(
        line.contains(&format!("serving on http://127.0.0.1:{port}/")),
        "{line:?}"
    );
    let (code, page) = http_get(port, "/");
    assert_eq!(code, 200, "{page}");
    assert!(
        page.contains("<html") || page.contains("<!doctype"),
        "{page}"
    );
    let (code, state) = http_get(port, "/api/state");
    assert_eq!(code, 200, "{state}");
    let v: serde_json::Value = serde_json::from_str(&state).expect("state is JSON");
    assert!(v["t"].is_number() && v["running"] == false, "{v}");
    common::child::signal(&server, "-INT");
    let status = common::child::wait_exit(&mut server, Duration::from_secs(20))
        .expect("the lab did not stop within 20 s of SIGINT");
    assert!(status.success(), "{status}");
    server.end_and_check();
}

/// Every command's `--help` and its bare form, run once: help exits 0 with its usage; a
/// command that needs an argument exits 2 naming it, a group of commands lists them, and
/// the two that need none (`presets`, `bench`) run.
#[test]
fn every_command_answers_help_and_names_what_it_needs() {
    let needs: &[(&[&str], &[&str])] = &[
        (&["prepare"], &["--out"]),
        (&["run"], &["--duration", "--out"]),
        (&["spectrum"], &["--out"]),
        (&["analyze"], &["window"]),
        (&["analyze", "window"], &["--out"]),
        (&["reproduce"], &["--out"]),
        (&["export-lammps"], &["--out"]),
        (
            &["sweep"],
            &["run", "plan", "task", "collect", "reuse", "status"],
        ),
        (&["sweep", "run"], &["--out", "<STUDY>"]),
        (&["sweep", "plan"], &["--out", "<STUDY>"]),
        (&["sweep", "task"], &["--index", "<DIR>"]),
        (&["sweep", "collect"], &["<DIR>"]),
        (&["sweep", "reuse"], &["--from", "<DIR>"]),
        (&["sweep", "status"], &["<DIR>"]),
        (&["scan"], &["--out"]),
        (&["ringdown"], &["--out"]),
        (&["modes"], &["--out"]),
        (&["cycle"], &["--out"]),
        (&["recording"], &["info"]),
        (&["recording", "info"], &["<PATH>"]),
    ];
    let run = |args: &[&str]| {
        Command::new(BIN)
            .args(args)
            .env_remove("FAULT_LAB_PORT")
            .stdin(Stdio::null())
            .output()
            .expect("run fault-lab")
    };
    let mut commands: Vec<Vec<&str>> = needs.iter().map(|(a, _)| a.to_vec()).collect();
    commands.extend([vec!["serve"], vec!["presets"], vec!["bench"], vec![]]);
    for args in &commands {
        let mut help = args.clone();
        help.push("--help");
        let o = run(&help);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success() && text.contains("Usage: fault-lab"),
            "{help:?}: {} {text}",
            o.status
        );
    }
    for (args, named) in needs {
        let o = run(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for n in *named {
            assert!(err.contains(n), "{args:?} does not name {n}: {err}");
        }
    }
    let o = run(&["presets"]);
    assert!(o.status.success(), "presets: {o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("spec-default"));
    let o = run(&["bench"]);
    assert!(o.status.success(), "bench: {o:?}");
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("particle_steps_per_s="),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}
