//! Held against LAMMPS: the same start state run by both programs agrees on the top plate's
//! x, z, spring force and the grains' kinetic energy (scripts/lammps_crosscheck.sh), from the
//! reference deck's start and from prepared states of non-default configurations exported by
//! `fault-lab export-lammps`; the exported replica deck gives fault-lab's replica correlation.
//!
//! The reference start state is the repository's `tests/data/lammps`. Without `lmp` these tests fail, unless
//! `FAULT_LAB_ALLOW_SKIP=1` is set (then they say loudly that they did not run). `.ci/run`
//! installs lammps and never sets it.

mod common;
use common::prerequisite;
use fault_lab::engine::io::state_io;
use fault_lab::measure::spectrum::{correlation, grain_velocities};
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

fn have_lmp() -> bool {
    prerequisite(
        "lmp is not installed (apt-get install lammps)",
        Command::new("sh")
            .args(["-c", "command -v lmp"])
            .output()
            .is_ok_and(|o| o.status.success()),
    )
}

fn anchor() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/lammps")
}

/// The cross-check's last line as a lookup of its `key=value` numbers (∞ when missing).
struct Agreement(String);

impl Agreement {
    fn get(&self, key: &str) -> f64 {
        self.0
            .split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::INFINITY)
    }

    /// The full series was compared: every 0.1 over the 5 time units (51 samples), the last
    /// at t₀ + 5.
    fn assert_full_series(&self, t0: f64) {
        assert!(self.get("samples") >= 50.0, "too few samples: {}", self.0);
        assert!(
            (self.get("t_first") - t0).abs() < 1e-6
                && (self.get("t_last") - t0 - 5.0).abs() < 0.051,
            "series does not span {t0} … {}: {}",
            t0 + 5.0,
            self.0
        );
    }

    /// The bounds the reference start meets with the same equations in both programs
    /// (measured there: 5.0e-9 d, 4.8e-9 d, 4.9e-9, 2.8e-7 — the printed resolution of the
    /// outputs, 1e-8, over 5 time units), with room for another platform's rounding over a
    /// start-up slip; 10⁵ times tighter than LAMMPS against LIGGGHTS (0.02 d).
    fn assert_same_equations(&self, what: &str) {
        assert!(self.get("max_dx") < 1e-7, "{what}: max_dx {}", self.0);
        assert!(self.get("max_dz") < 1e-7, "{what}: max_dz {}", self.0);
        assert!(self.get("max_dF") < 1e-7, "{what}: max_dF {}", self.0);
        assert!(
            self.get("max_rel_dKE") < 1e-5,
            "{what}: max_rel_dKE {}",
            self.0
        );
    }
}

/// Run the cross-check script for 5 time units with the given environment.
fn cross_check(env: &[(&str, &str)]) -> Agreement {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lammps_crosscheck.sh");
    let mut cmd = Command::new("bash");
    cmd.arg(&script).env("FAULT_LAB", BIN).env("T", "5");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run the cross-check");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    eprintln!("{env:?}\n{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "cross-check failed ({env:?})");
    Agreement(text.lines().last().unwrap_or_default().to_string())
}

#[test]
fn same_start_same_trajectory_as_lammps() {
    let a = anchor();
    // the reference start state is part of the repository: missing, the checkout is broken
    assert!(
        a.join("shear_start.data").is_file() && a.join("shear_state.inc").is_file(),
        "tests/data/lammps holds no reference start state"
    );
    if !have_lmp() {
        return;
    }
    // the same equations (LAMMPS 2021's history rotation: projection only)
    let same = cross_check(&[("RESCALE", "false")]);
    same.assert_full_series(200.0);
    same.assert_same_equations("reference start");
    // SPEC's rotate-and-rescale, exported with --approximate-history: the two separate
    // during the start-up slip; measured max |Δx| = 4.5e-7 d, |Δz| = 1.2e-6 d, |ΔF| = 4.4e-7,
    // KE within 1.6e-4; bounds with a factor ~20 of room.
    let spec = cross_check(&[("RESCALE", "true")]);
    spec.assert_full_series(200.0);
    assert!(spec.get("max_dx") < 1e-5, "SPEC's rotation: max_dx");
    assert!(spec.get("max_dz") < 2e-5, "SPEC's rotation: max_dz");
    assert!(spec.get("max_dF") < 1e-5, "SPEC's rotation: max_dF");
    assert!(
        spec.get("max_rel_dKE") < 5e-3,
        "SPEC's rotation: max_rel_dKE"
    );
}

/// Prepare a state of 1100 grains with a short protocol (60 time units: compressed, settled
/// and sheared, a few seconds) and the given settings.
fn prepared(name: &str, sets: &[&str]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fault-lab-lmp-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join(format!("{name}.flstate"));
    let mut cmd = Command::new(BIN);
    cmd.args(["prepare", "--threads", "1", "--out"]).arg(&out);
    for s in [
        "preparation.drag_time=20",
        "preparation.settle_time=10",
        "preparation.preshear_time=30",
    ]
    .iter()
    .chain(sets)
    {
        cmd.args(["--set", s]);
    }
    assert!(cmd.status().unwrap().success(), "prepare {name}");
    out
}

#[test]
fn non_default_configurations_agree_with_lammps() {
    if !have_lmp() {
        return;
    }
    // a light plate (M = 2, the deck's type-3 spheres must carry it) without tangential damping
    let light = prepared("light", &["system.top_plate_mass=2", "contact.gamma_t=0"]);
    let bytes = std::fs::read(&light).unwrap();
    let w = state_io::from_bytes(&bytes).unwrap();
    assert_eq!(w.top().mass, 2.0);
    let dir = light.with_extension("export");
    let ok = Command::new(BIN)
        .args([
            "export-lammps",
            "--set",
            "contact.history_rescale=false",
            "--state",
        ])
        .arg(&light)
        .arg("--out")
        .arg(&dir)
        .status()
        .unwrap();
    assert!(ok.success());
    // the type-3 masses (density × π d³/6) add up to M
    let data = std::fs::read_to_string(dir.join("fault.data")).unwrap();
    let top_mass: f64 = data
        .lines()
        .skip_while(|l| !l.starts_with("Atoms"))
        .skip(2)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let w: Vec<f64> = l
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            (w.len() >= 4 && w[1] == 3.0).then(|| w[3] * std::f64::consts::PI / 6.0 * w[2].powi(3))
        })
        .sum();
    assert!((top_mass - 2.0).abs() < 1e-12, "type-3 mass {top_mass}");
    let t0 = w.time();
    let a = cross_check(&[("STATE", light.to_str().unwrap())]);
    a.assert_full_series(t0);
    a.assert_same_equations("M = 2, γ_t = 0");

    // μ = 0.3, polydisperse grains (each grain's own radius at the back faces), and the
    // compressive perturbation at ω_AF (5 %), ramped on over the first time unit
    let poly = prepared("poly", &["contact.mu=0.3", "system.polydispersity=0.1"]);
    let t0 = state_io::load(&poly).unwrap().time();
    let b = cross_check(&[
        ("STATE", poly.to_str().unwrap()),
        (
            "SETS",
            "perturbation.enabled=true perturbation.amplitude=0.05",
        ),
    ]);
    b.assert_full_series(t0);
    b.assert_same_equations("μ = 0.3, polydispersity 0.1, perturbation at ω_AF");
    // the perturbation was on: the pressure moved by its amplitude
    assert!(
        b.get("p_max") / b.get("p_min") > 1.04,
        "perturbation off? {}",
        b.0
    );

    // the Hertzian law, exported as gran/hertz/history
    let hertz = prepared("hertz", &["contact.law=\"hertz\""]);
    let t0 = state_io::load(&hertz).unwrap().time();
    let h = cross_check(&[("STATE", hertz.to_str().unwrap())]);
    h.assert_full_series(t0);
    h.assert_same_equations("Hertzian law");
    let _ = std::fs::remove_dir_all(hertz.parent().unwrap());
    let _ = std::fs::remove_dir_all(light.parent().unwrap());
    let _ = std::fs::remove_dir_all(poly.parent().unwrap());
}

#[test]
fn exported_replica_deck_gives_the_replica_correlation() {
    if !have_lmp() {
        return;
    }
    let state = prepared("replica", &[]);
    let dir = state.with_extension("replica");
    let ok = Command::new(BIN)
        .args([
            "export-lammps",
            "--replica",
            "--set",
            "contact.history_rescale=false",
            "--state",
        ])
        .arg(&state)
        .arg("--out")
        .arg(&dir)
        .status()
        .unwrap();
    assert!(ok.success());
    // LAMMPS: 1 time unit of the run, then the drive stopped and C(τ) for 2 time units
    let ok = Command::new("lmp")
        .args([
            "-in",
            "in.replica",
            "-var",
            "steps",
            "1000",
            "-var",
            "wsteps",
            "2000",
        ])
        .args(["-log", "log.lammps", "-screen", "none"])
        .env("OMP_NUM_THREADS", "1")
        .current_dir(&dir)
        .status()
        .unwrap();
    assert!(ok.success());
    let csv = std::fs::read_to_string(dir.join("replica_correlation.csv")).unwrap();
    let lmp: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(lmp.len(), 101, "C(τ) every 0.02 over 2 time units");
    // fault-lab: the same start (histories at zero), the same protocol
    let mut w = state_io::load(&state).unwrap();
    let mut cfg = w.config().clone();
    cfg.contact.history_rescale = false;
    w.apply_config(cfg).unwrap();
    w.forget_contact_histories();
    w.step_n(1000);
    w.set_drive_velocity(0.0);
    let mut frames = vec![grain_velocities(&w)];
    for _ in 0..100 {
        w.step_n(20);
        frames.push(grain_velocities(&w));
    }
    let ours = correlation(&frames);
    let max_diff = ours
        .iter()
        .zip(&lmp)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "replica C(τ): max |fault-lab − LAMMPS| = {max_diff:.3e}, C(2) = {:.4}",
        ours[100]
    );
    // C falls to about 0.8 over the 2 time units. The one difference between the two runs is
    // LAMMPS' set-up pass at the start of its replica run, which re-caps sliding contacts
    // with full-step velocities; measured 6.0e-5 here. The bound keeps a factor ~16 of room
    // and is 200 times below the change of C over the window.
    assert!(max_diff < 1e-3, "replica correlation differs by {max_diff}");
    assert!((ours[0] - 1.0).abs() < 1e-12 && ours[100] < 0.999);
    let _ = std::fs::remove_dir_all(state.parent().unwrap());
}

#[test]
fn every_shipped_preset_agrees_with_lammps() {
    if !have_lmp() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("fault-lab-lmp-presets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for p in fault_lab::engine::io::shipped::PRESETS {
        let path = dir.join(format!("{}.flstate", p.name));
        std::fs::write(&path, p.state).unwrap();
        let t0 = state_io::from_bytes(p.state).unwrap().time();
        let a = cross_check(&[("STATE", path.to_str().unwrap())]);
        a.assert_full_series(t0);
        a.assert_same_equations(p.name);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
