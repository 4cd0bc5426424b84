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
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lammps_crosscheck.sh");
    let out = Command::new("bash")
        .arg(&script)
        .env("FAULT_LAB", env!("CARGO_BIN_EXE_fault-lab"))
        .env("T", "5")
        .output()
        .expect("run the cross-check");
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "cross-check failed");
    let last = text.lines().last().unwrap_or_default();
    let val = |key: &str| -> f64 {
        last.split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::INFINITY)
    };
    // Measured here: max |Δx| = 4.5e-7 d, |Δz| = 1.2e-6 d, |ΔF| = 4.4e-7, KE within 1.6e-4
    // over 5 time units (LAMMPS and LIGGGHTS differ by 0.02 d). The bounds leave a factor
    // ~20 for other platforms' rounding, and are still 1000× tighter than LAMMPS–LIGGGHTS.
    assert!(val("max_dx") < 1e-5, "{last}");
    assert!(val("max_dz") < 2e-5, "{last}");
    assert!(val("max_dF") < 1e-5, "{last}");
    assert!(val("max_rel_dKE") < 5e-3, "{last}");
}
