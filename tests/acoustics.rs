//! The fault's acoustics from the command line: `ringdown` and `modes` refuse bad input with
//! the field named and nothing written; on a small prepared fault the ring-down's frequency
//! and the normal modes' agree (two independent measurements of one resonance).

use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fault-lab-acoustics-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Each bad option is refused before anything runs: exit code non-zero, the option named in
/// the error, no output folder.
#[test]
fn ringdown_refuses_bad_input_and_writes_nothing() {
    let out = temp("bad");
    let o = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--kick", "plate-vz:5"], "|a| ≤ 1"),
        (&["--kick", "plate-vz:0"], "non-zero"),
        (&["--kick", "plate-vz:nan"], "non-zero"),
        (&["--kick", "pressure-step:0.9"], "|a| ≤ 0.5"),
        (&["--kick", "hammer:1"], "unknown form"),
        (&["--kick", "plate-vz"], "FORM:SIZE"),
        (&["--horizon", "1000"], "horizon"),
        (&["--horizon", "-1"], "horizon"),
        (&["--states", "0"], "states"),
        (&["--states", "500"], "states"),
        (&["--states", "50", "--horizon", "300"], "budget"),
        (&["--sample-every", "0.0015"], "multiple of the time step"),
        (&["--fit-from", "30"], "fit_from"),
        (&["--after", "-3"], "--after"),
        (&["--linearity", "100"], "--linearity 100"),
        (&["--threads", "0"], "--threads"),
    ];
    for (args, needle) in cases {
        let r = Command::new(BIN)
            .arg("ringdown")
            .args(*args)
            .args(["--out", o])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle),
            "{args:?}: error does not name {needle:?}: {err}"
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

/// A small fault, prepared here: 200 grains between plates of 6 × 6, the drive at rest (V = 0,
/// so the state stays stuck and both measurements see the same contact network).
fn small_fault(dir: &std::path::Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let state = dir.join("small.flstate");
    let r = Command::new(BIN)
        .args(["prepare", "--seed", "3", "--out"])
        .arg(&state)
        .args([
            "--set",
            "system.n_grains=200",
            "--set",
            "system.lx=6",
            "--set",
            "system.ly=6",
            "--set",
            "system.plate_spheres=36",
            "--set",
            "preparation.drag_time=10",
            "--set",
            "preparation.settle_time=20",
            "--set",
            "preparation.preshear_time=10",
            "--set",
            "drive.velocity=0",
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    state
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Two independent measurements of one resonance: the ring-down (a knocked copy stepped by the
/// engine, its bottom normal force fitted) and the normal modes (the contact network
/// linearised, its eigenproblem solved, the mode the same knock excites most). The issue's
/// agreement bound is 5 % in ω: the linearisation neglects the rotation of tangential
/// forces and the Coulomb cap's nonlinearity, and the fit's error on a ring of Q ≈ 5–20 over
/// 30 time units is below 1 %. The decay rate is compared within 30 % (first-order modal
/// damping of a network whose dashpots are not proportional to its springs).
#[test]
fn the_ring_and_the_normal_modes_agree_on_a_small_fault() {
    let dir = temp("agree");
    let state = small_fault(&dir);
    let ring = dir.join("ring");
    let r = Command::new(BIN)
        .args(["ringdown", "--states", "1", "--horizon", "30", "--state"])
        .arg(&state)
        .arg("--out")
        .arg(&ring)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let modes = dir.join("modes");
    let m = Command::new(BIN)
        .args(["modes", "--after", "0.1", "--state"])
        .arg(&state)
        .arg("--out")
        .arg(&modes)
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let rj = json(&ring.join("ringdown.json"));
    let mj = json(&modes.join("modes.json"));
    let w_ring = rj["omega"].as_f64().unwrap();
    let g_ring = rj["gamma"].as_f64().unwrap();
    let w_mode = mj["excited"]["omega"].as_f64().unwrap();
    let g_mode = mj["excited"]["gamma"].as_f64().unwrap();
    eprintln!("ring ω = {w_ring}, Γ = {g_ring}; excited mode ω = {w_mode}, Γ = {g_mode}");
    assert!(
        (w_ring - w_mode).abs() <= 0.05 * w_mode,
        "ω: ring {w_ring}, mode {w_mode}"
    );
    assert!(
        (g_ring - g_mode).abs() <= 0.3 * g_mode,
        "Γ: ring {g_ring}, mode {g_mode}"
    );
    for f in ["ringdown.csv", "ringdown.png"] {
        assert!(ring.join(f).is_file(), "no {f}");
    }
    for f in ["vdos.png", "mode.json"] {
        assert!(modes.join(f).is_file(), "no {f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `modes` refuses what it cannot do, with the reason and nothing written: a memory budget
/// below the dense solve's size, a bad kick, a bad thread count.
#[test]
fn modes_refuses_bad_input_and_writes_nothing() {
    let dir = temp("modes-bad");
    let state = small_fault(&dir);
    let out = dir.join("out");
    let cases: &[(&[&str], &str)] = &[
        (&["--memory-gb", "0.001"], "budget"),
        (&["--memory-gb", "-1"], "--memory-gb"),
        (&["--kick", "plate-vz:3"], "|a| ≤ 1"),
        (&["--threads", "0"], "--threads"),
        (&["--after", "nan"], "--after"),
    ];
    for (args, needle) in cases {
        let r = Command::new(BIN)
            .arg("modes")
            .arg("--state")
            .arg(&state)
            .args(*args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle),
            "{args:?}: error does not name {needle:?}: {err}"
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
