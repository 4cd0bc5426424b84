//! The fault's acoustics from the command line: `ringdown` and `modes` refuse bad input with
//! the field named and nothing written; on a small prepared fault the ring-down's frequency
//! and the normal modes' agree (two independent measurements of one resonance).

mod common;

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
    let cases: &[(&[&str], &str)] = &[
        (&["--kick", "plate-vz:5"], "|a| ≤ 1"),
        (&["--kick", "plate-vz:0"], "non-zero"),
        (&["--kick", "plate-vz:nan"], "non-zero"),
        (&["--kick", "pressure-step:0.9"], "|a| ≤ 0.5"),
        (&["--kick", "hammer:1"], "unknown form"),
        (&["--kick", "plate-vz"], "FORM:SIZE"),
        (&["--horizon", "1000"], "horizon"),
        (&["--horizon=-1"], "horizon"),
        (&["--states", "0"], "states"),
        (&["--states", "500"], "states"),
        (&["--states", "50", "--horizon", "300"], "budget"),
        (&["--sample-every", "0.0015"], "multiple of the time step"),
        (&["--fit-from", "30"], "fit_from"),
        (&["--after=-3"], "--after"),
        (&["--linearity", "1000"], "--linearity 1000"),
        (&["--threads", "0"], "--threads"),
    ];
    assert_refused(&["ringdown"], cases, &out);
}

/// Each case (`lead` then its arguments, `--out OUT`) exits non-zero with an error naming its
/// needle, and writes nothing.
fn assert_refused(lead: &[&str], cases: &[(&[&str], &str)], out: &std::path::Path) {
    for (args, needle) in cases {
        let r = Command::new(BIN)
            .args(lead)
            .args(*args)
            .arg("--out")
            .arg(out)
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

/// `fault-lab modes --state STATE ARGS --out OUT`, which must succeed.
fn run_modes(state: &std::path::Path, args: &[&str], out: &std::path::Path) {
    let m = Command::new(BIN)
        .arg("modes")
        .args(args)
        .arg("--state")
        .arg(state)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Both measurements of the resonance run on one small fault and take the same state (its
/// first stick state), and the knock's response, projected on the normal modes, keeps its
/// energy: the mean shares in the modes, in the zero-frequency modes and in the free rows add
/// up to 1 (Parseval through the linearised network: the modes are mass-normalised and
/// complete on the rows they span; rounding over ~1 200 rows leaves ≪ 10⁻⁶). The ring's ω and
/// the excited mode's are printed side by side; their agreement is the open question of
/// docs/study/resonance.md, not asserted here.
#[test]
fn the_ring_and_the_normal_modes_run_on_one_state_and_the_projection_keeps_the_energy() {
    let dir = temp("agree");
    let state = common::small_fault(&dir);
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
    run_modes(&state, &[], &modes);
    let rj = json(&ring.join("ringdown.json"));
    let mj = json(&modes.join("modes.json"));
    let t_ring = rj["states"][0]["t"].as_f64().unwrap();
    let t_modes = mj["t"].as_f64().unwrap();
    assert_eq!(t_ring, t_modes, "the two took different states");
    let shares: f64 = mj["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["excitation"].as_f64().unwrap())
        .sum::<f64>()
        + mj["excitation_zero"].as_f64().unwrap()
        + mj["excitation_outside"].as_f64().unwrap();
    assert!(
        (shares - 1.0).abs() < 1e-6,
        "the projection's shares add up to {shares}"
    );
    eprintln!(
        "ring ω = {}, Γ = {}; excited mode ω = {}, plate mode ω = {}",
        rj["omega"], rj["gamma"], mj["excited"]["omega"], mj["plate_mode"]["omega"]
    );
    for f in ["ringdown.csv", "ringdown.png"] {
        assert!(ring.join(f).is_file(), "no {f}");
    }
    for f in ["vdos.png", "mode.json"] {
        assert!(modes.join(f).is_file(), "no {f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The modes' seismometer checked against statics and the engine: a pressure step of 5 % on
/// the small fault. The packing carries the extra load Δp·Lx·Ly to the bottom plate whole (the
/// plate and the bottom are its only supports in z), so the synthesis's t → ∞ limit, the sum
/// over the modes of β_k f_k/ω_k², must equal it; it misses only the unstable and zero modes'
/// part, whose share of the wall's coupling is asserted below 10⁻³, so 1 % bounds it with the
/// rounding far below. The engine's own response (knocked copy less calm copy) must settle at
/// the same load: over the last 20 time units its mean is the load plus what is left of the
/// ring; a ring of amplitude at most the step itself, at ω ≥ 1 rad/time, averages over 20 to
/// at most 2/(ω·20) = 10 % of it, the tolerance. A wrong sign or scale of the wall's rows, or
/// a synthesis that dropped the step's static part, misses by 100 %.
#[test]
fn the_modes_and_the_engine_carry_a_pressure_step_to_the_bottom_whole() {
    let dir = temp("static");
    let state = common::small_fault(&dir);
    let modes = dir.join("modes");
    run_modes(&state, &["--kick", "pressure-step:0.05"], &modes);
    let mj = json(&modes.join("modes.json"));
    let load = 0.05 * mj["pressure"].as_f64().unwrap() * mj["area"].as_f64().unwrap();
    let s = &mj["seismometer"];
    let left_out = s["unstable_coupling"].as_f64().unwrap() + s["zero_coupling"].as_f64().unwrap();
    assert!(
        left_out < 1e-3,
        "coupling left out of the synthesis: {left_out}"
    );
    let limit = s["static_limit"].as_f64().unwrap();
    assert!(
        (limit - load).abs() < 0.01 * load,
        "the modes' static limit {limit}, the load {load}"
    );
    let csv = std::fs::read_to_string(modes.join("seismometer.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,synthesised,response,knocked"));
    let late: Vec<f64> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .filter(|v| v[0] >= 20.0)
        .map(|v| v[2])
        .collect();
    assert!(late.len() > 3000, "{} late samples", late.len());
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    assert!(
        (mean - load).abs() < 0.1 * load,
        "the engine's response settles at {mean}, the load is {load}"
    );
    eprintln!(
        "pressure step: load {load}, modes' limit {limit}, engine's late mean {mean}; ω modes {} response {}",
        s["omega"], s["response_omega"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `modes` refuses what it cannot do, with the reason and nothing written: a memory budget
/// below the dense solve's size, a bad kick, a bad thread count.
#[test]
fn modes_refuses_bad_input_and_writes_nothing() {
    let dir = temp("modes-bad");
    let state = common::small_fault(&dir);
    let out = dir.join("out");
    let cases: &[(&[&str], &str)] = &[
        (&["--memory-gb", "0.001"], "budget"),
        (&["--memory-gb=-1"], "--memory-gb"),
        (&["--kick", "plate-vz:3"], "|a| ≤ 1"),
        (&["--threads", "0"], "--threads"),
        (&["--after", "nan"], "--after"),
    ];
    let lead = ["modes", "--state", state.to_str().unwrap()];
    assert_refused(&lead, cases, &out);
    let _ = std::fs::remove_dir_all(&dir);
}
