//! The sweep on a real scheduler: a single-node Slurm (Debian's slurm-wlm with munge, brought
//! up by `scripts/slurm_single_node.sh`) runs the Slurm array that `fault-lab sweep plan`
//! writes; every task finishes, and each result equals the same task run in-process.
//!
//! Without slurm-wlm and munge the test fails, unless `FAULT_LAB_ALLOW_SKIP=1` is set.

mod common;
use common::physics_of;
use fault_lab::studies::sweep::{run_all, Runner, Study, StudyDir};
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

fn tiny() -> String {
    common::tiny_study(
        "tiny-slurm",
        "[1, 2]",
        r#"[protocol]
run_time = 10.0
spectra_start = 2.0
spectra_every = 4.0
window = 2.0
grain_window = 1.0
coarse_sample_dt = [0.1]
"#,
    )
}

/// The daemons of one single-node Slurm, shut down when dropped.
struct Slurm {
    home: String,
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm_single_node.sh");
        let _ = Command::new("bash")
            .arg(script)
            .args(["stop", &self.home])
            .status();
    }
}

fn installed(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn a_slurm_array_runs_the_study() {
    if !common::prerequisite(
        "slurm-wlm and munge are not installed (apt-get install slurm-wlm munge)",
        ["slurmctld", "slurmd", "sbatch", "munged"]
            .iter()
            .all(|c| installed(c) || Path::new(&format!("/usr/sbin/{c}")).exists()),
    ) {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm_single_node.sh");
    let up = Command::new("bash")
        .arg(&script)
        .arg("start")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&up.stdout).to_string();
    assert!(
        up.status.success(),
        "Slurm did not come up: {text}{}",
        String::from_utf8_lossy(&up.stderr)
    );
    let home = text
        .lines()
        .find_map(|l| l.strip_prefix("SLURM_HOME="))
        .expect("SLURM_HOME line")
        .to_string();
    let slurm = Slurm { home };
    let conf = format!("{}/slurm.conf", slurm.home);

    let root = std::env::temp_dir().join(format!("fault-lab-slurm-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let study_file = root.join("tiny.toml");
    std::fs::write(&study_file, tiny()).unwrap();
    let out = root.join("planned");
    assert!(Command::new(BIN)
        .args(["sweep", "plan"])
        .arg(&study_file)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap()
        .success());
    let job = Command::new("sbatch")
        .arg("--wait")
        .arg(out.join("sweep.sbatch"))
        .env("SLURM_CONF", &conf)
        .output()
        .unwrap();
    assert!(
        job.status.success(),
        "sbatch --wait: {}{}",
        String::from_utf8_lossy(&job.stdout),
        String::from_utf8_lossy(&job.stderr)
    );
    let study = Study::from_toml(&tiny()).unwrap();
    let dir = StudyDir { root: out.clone() };
    for t in study.tasks() {
        assert!(
            dir.is_done(&t),
            "task {} not finished by the array",
            t.index
        );
        let log = std::fs::read_to_string(out.join(format!("logs/task-{}.log", t.index))).unwrap();
        assert!(log.contains("done in"), "task {} log: {log}", t.index);
    }
    // the same tasks in-process give the same physics
    let local = StudyDir {
        root: root.join("local"),
    };
    local.plan(&study, Path::new(BIN)).unwrap();
    let r = run_all(&local, &study, 2, false, &Runner::InProcess).unwrap();
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    for t in study.tasks() {
        assert_eq!(
            physics_of(&dir.result_file(&t)),
            physics_of(&local.result_file(&t))
        );
    }
    assert!(Command::new(BIN)
        .args(["sweep", "collect"])
        .arg(&out)
        .status()
        .unwrap()
        .success());
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 3, "{summary}");
    drop(slurm);
    let _ = std::fs::remove_dir_all(&root);
}
