//! Held against LAMMPS: the same start state run by both programs agrees on the top plate's
//! x, z, spring force and the grains' kinetic energy (scripts/lammps_crosscheck.sh). Skipped
//! with a printed reason when `lmp` or the anchor data are absent; `.ci/run` installs lammps,
//! so in CI it runs (with `CI` set, a missing `lmp` fails the test).

use std::process::Command;

#[test]
fn same_start_same_trajectory_as_lammps() {
    let have_lmp = Command::new("sh")
        .args(["-c", "command -v lmp"])
        .output()
        .is_ok_and(|o| o.status.success());
    let anchor = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/anchors/lammps/state/shear_start.data");
    if !have_lmp || !anchor.is_file() {
        let why = if have_lmp {
            "no anchor data beside the repository"
        } else {
            "lmp not installed (apt-get install lammps)"
        };
        eprintln!("!!! LAMMPS CROSS-CHECK SKIPPED: {why} !!!");
        assert!(
            std::env::var_os("CI").is_none() || !anchor.is_file(),
            "in CI the cross-check must run: {why}"
        );
        return;
    }
    // the same equations (LAMMPS 2021's history rotation: projection only), then SPEC's
    // rotate-and-rescale, which fault-lab uses by default
    let same = cross_check("false");
    // Measured here: max |Δx| = 5.0e-9 d, |Δz| = 4.8e-9 d, |ΔF| = 4.9e-9 — the printed
    // resolution of the two programs' outputs (1e-8 d) — and grain KE within 2.8e-7 over 5 time
    // units (LAMMPS and LIGGGHTS differ by 0.02 d). The bounds allow a few printed digits more
    // for another platform's rounding over the start-up slip, and are 10⁵ times tighter than
    // LAMMPS–LIGGGHTS.
    assert!(same("max_dx") < 1e-7, "same equations: max_dx");
    assert!(same("max_dz") < 1e-7, "same equations: max_dz");
    assert!(same("max_dF") < 1e-7, "same equations: max_dF");
    assert!(same("max_rel_dKE") < 1e-5, "same equations: max_rel_dKE");
    let spec = cross_check("true");
    // With SPEC's rescaling (a different, length-keeping rotation of the history) the two
    // separate during the start-up slip: measured max |Δx| = 4.5e-7 d, |Δz| = 1.2e-6 d,
    // |ΔF| = 4.4e-7, KE within 1.6e-4; bounds with a factor ~20 of room.
    assert!(spec("max_dx") < 1e-5, "SPEC's rotation: max_dx");
    assert!(spec("max_dz") < 2e-5, "SPEC's rotation: max_dz");
    assert!(spec("max_dF") < 1e-5, "SPEC's rotation: max_dF");
    assert!(spec("max_rel_dKE") < 5e-3, "SPEC's rotation: max_rel_dKE");
}

/// Run the cross-check script over 5 time units with the given `contact.history_rescale`;
/// returns a lookup of its last line's `key=value` numbers (∞ when missing).
fn cross_check(rescale: &str) -> impl Fn(&str) -> f64 {
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lammps_crosscheck.sh");
    let out = Command::new("bash")
        .arg(&script)
        .env("FAULT_LAB", env!("CARGO_BIN_EXE_fault-lab"))
        .env("T", "5")
        .env("RESCALE", rescale)
        .output()
        .expect("run the cross-check");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    eprintln!(
        "RESCALE={rescale}\n{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "cross-check failed (RESCALE={rescale})"
    );
    let last = text.lines().last().unwrap_or_default().to_string();
    move |key: &str| -> f64 {
        last.split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::INFINITY)
    }
}
