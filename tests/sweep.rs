//! Parameter studies end to end on a tiny study (48 grains in a 4 × 4 box, short
//! preparation and run): running with two jobs, resuming after `kill -9`, covering the tasks
//! with `sweep task --index`, collecting constructed results with known figures, refusing bad
//! study files before anything is written.

mod common;
use common::physics_of;
use fault_lab::measure::spectral_figures::SpectralFigures;
use fault_lab::studies::sweep::collect::collect;
use fault_lab::studies::sweep::task::TaskResult;
use fault_lab::studies::sweep::{run_all, Runner, Study, StudyDir};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fault-lab");

/// A study of 2 points × 2 seeds that runs in a fraction of a second per task.
fn tiny() -> String {
    common::tiny_study(
        "tiny",
        "[1, 2]",
        r#"[grid]
"contact.mu" = [0.3, 0.5]
[protocol]
run_time = 40.0
spectra_start = 2.0
spectra_every = 4.0
window = 2.0
grain_window = 1.0
coarse_sample_dt = [0.1]
replica_variants = ["spring_removed", "plate_frozen"]
"#,
    )
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fault-lab-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_tiny_study_runs_collects_and_resumes_after_kill() {
    let root = temp_dir("run");
    let study_file = root.join("tiny.toml");
    let text = tiny();
    std::fs::write(&study_file, &text).unwrap();
    let study = Study::from_toml(&text).unwrap();
    assert_eq!(study.tasks().len(), 4);

    // reference: all four tasks, two at a time
    let reference = StudyDir {
        root: root.join("reference"),
    };
    reference.plan(&study, Path::new(BIN)).unwrap();
    let r = run_all(&reference, &study, 2, false, &Runner::InProcess).unwrap();
    assert_eq!(
        (r.ran, r.skipped, r.failures.len()),
        (4, 0, 0),
        "{:?}",
        r.failures
    );
    let c = collect(&reference, &study).unwrap();
    assert_eq!(c.finished, 4);
    let summary = std::fs::read_to_string(reference.root.join("summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 5, "{summary}");
    assert!(summary.lines().next().unwrap().contains("contact.mu,seed"));
    let mut replicas = 0;
    for t in study.tasks() {
        let res: TaskResult =
            serde_json::from_str(&std::fs::read_to_string(reference.result_file(&t)).unwrap())
                .unwrap();
        // every measurement variant has its entry, computed on the same stick replicas
        let n = res.spectra["eq2"].replicas;
        replicas += n;
        assert_eq!(
            n + res.replicas_skipped_in_slip,
            10,
            "replica times 2, 6, …, 38"
        );
        for v in [
            "eq2",
            "coarse_0.1",
            "backbone",
            "profile_removed",
            "spring_removed",
            "plate_frozen",
        ] {
            let f = res.spectra.get(v).unwrap_or_else(|| panic!("{v} missing"));
            assert_eq!(f.replicas, n, "{v}");
        }
        // the Eq. (2) replicas' bins add up to C(0) = 1 (the spectrum's own identity)
        let rows =
            std::fs::read_to_string(reference.tasks_dir().join(t.folder()).join("replicas.csv"))
                .unwrap();
        for l in rows.lines().skip(1).filter(|l| l.contains(",eq2,")) {
            let bin_sum: f64 = l.rsplit(',').next().unwrap().parse().unwrap();
            assert!((bin_sum - 1.0).abs() < 1e-9, "{l}");
        }
    }
    assert!(
        replicas >= 4,
        "too few stick replicas in the whole study: {replicas}"
    );
    // a rerun finds everything done
    let again = run_all(&reference, &study, 2, false, &Runner::InProcess).unwrap();
    assert_eq!((again.ran, again.skipped), (0, 4));

    // interrupted: kill -9 the CLI and its task processes (its process group, as Ctrl-C
    // reaches them) once the first task is in place, then run again
    let out = root.join("killed");
    let mut child = common::child::Group::spawn(
        Command::new(BIN)
            .args(["sweep", "run"])
            .arg(&study_file)
            .arg("--out")
            .arg(&out)
            .args(["--jobs", "1"]),
    )
    .unwrap();
    let dir = StudyDir { root: out.clone() };
    let tasks = study.tasks();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while !dir.is_done(&tasks[0]) {
        assert!(std::time::Instant::now() < deadline, "no task finished");
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.end_and_check();
    let first = std::fs::read(dir.result_file(&tasks[0])).unwrap();
    let finished_before: Vec<bool> = tasks.iter().map(|t| dir.is_done(t)).collect();
    assert!(
        finished_before.iter().filter(|&&d| d).count() < 4,
        "killed too late"
    );
    let status = Command::new(BIN)
        .args(["sweep", "run"])
        .arg(&study_file)
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "2"])
        .status()
        .unwrap();
    assert!(status.success());
    // the finished task was not redone (same bytes, wall times included); the rest equal the
    // uninterrupted run's
    assert_eq!(std::fs::read(dir.result_file(&tasks[0])).unwrap(), first);
    for t in &tasks {
        assert_eq!(
            physics_of(&dir.result_file(t)),
            physics_of(&reference.result_file(t)),
            "task {}",
            t.index
        );
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir.tasks_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    // an interrupted task's temporary folder may stay (it never counts); finished ones do not
    assert!(leftovers.len() <= 1, "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn sweep_task_covers_every_task_exactly_once() {
    let root = temp_dir("task");
    let study_file = root.join("tiny.toml");
    // one seed, two points, a shorter run
    let text = tiny().replace("seeds = [1, 2]", "seeds = [3]").replace(
        "replica_variants = [\"spring_removed\", \"plate_frozen\"]",
        "replica_variants = []",
    );
    std::fs::write(&study_file, &text).unwrap();
    let out = root.join("planned");
    let ok = Command::new(BIN)
        .args(["sweep", "plan"])
        .arg(&study_file)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(ok.success());
    let sbatch = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    assert!(sbatch.contains("#SBATCH --array=0-1"), "{sbatch}");
    assert!(sbatch.contains("sweep task") && sbatch.contains("$SLURM_ARRAY_TASK_ID"));
    let listed: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("tasks.json")).unwrap()).unwrap();
    assert_eq!(listed.len(), 2);
    let status = || {
        let o = Command::new(BIN)
            .args(["sweep", "status"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{o:?}");
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let before = status();
    assert!(
        before.contains("0 of 2 tasks finished") && before.contains("not finished: 0 1"),
        "{before}"
    );
    for i in 0..2 {
        let ok = Command::new(BIN)
            .args(["sweep", "task"])
            .arg(&out)
            .args(["--index", &i.to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
    }
    let bad = Command::new(BIN)
        .args(["sweep", "task"])
        .arg(&out)
        .args(["--index", "2"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("out of range"));
    let after = status();
    assert!(
        after.contains("2 of 2 tasks finished") && !after.contains("not finished"),
        "{after}"
    );
    let mut folders: Vec<String> = std::fs::read_dir(out.join("tasks"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    folders.sort();
    assert_eq!(folders, ["task-0000", "task-0001"]);
    let study = Study::from_toml(&text).unwrap();
    for t in study.tasks() {
        let r: TaskResult = serde_json::from_str(
            &std::fs::read_to_string(out.join("tasks").join(t.folder()).join("result.json"))
                .unwrap(),
        )
        .unwrap();
        assert_eq!(r.task, t);
    }
    let _ = std::fs::remove_dir_all(&root);
}

fn figures(near_af: f64, off: f64, star: f64) -> SpectralFigures {
    SpectralFigures {
        replicas: 4,
        near_af,
        off_af_max: off,
        high_peak: near_af,
        high_peak_omega: 1.4 * std::f64::consts::PI,
        low_weight: 0.1,
        star_near_af_fraction: star,
    }
}

#[test]
fn collect_on_constructed_results() {
    let root = temp_dir("collect");
    let text = r#"
name = "constructed"
seeds = [1, 2]
[grid]
"contact.mu" = [0.3, 0.5]
"contact.gamma_t" = [0.0, 25.0]
"#;
    let study = Study::from_toml(text).unwrap();
    let dir = StudyDir { root: root.clone() };
    dir.plan(&study, Path::new(BIN)).unwrap();
    // point 3 (μ 0.5, γ_t 25) meets the criterion with both seeds; the others do not. Seed 1
    // and seed 2 give near_af = a and a + 0.2: mean a + 0.1, standard error 0.1.
    for t in study.tasks() {
        let base = 0.1 * t.point_index as f64 + if t.seed == 2 { 0.2 } else { 0.0 };
        let good = t.point_index == 3;
        let mut spectra = BTreeMap::new();
        spectra.insert(
            "eq2".to_string(),
            figures(
                base,
                if good { 0.005 } else { 0.2 },
                if good { 0.75 } else { 0.0 },
            ),
        );
        let r = TaskResult {
            task: t.clone(),
            n_grains: 1100,
            duration: 1000.0,
            slips: 2,
            slips_per_1000: 2.0,
            failures: Some(1),
            failures_per_1000: Some(1.0),
            failure_duration_median: Some(60.0),
            failure_size_median: Some(2.0),
            slip_duration_median: if good { 1.5 } else { 60.0 },
            slip_duration_max: 80.0,
            slip_size_median: 1.0,
            slip_size_max: 2.0,
            stuck_fraction: 0.8,
            mean_mu: 0.35,
            mean_lz: 10.3,
            omega_af: 1.7 * std::f64::consts::PI,
            replicas_skipped_in_slip: 0,
            spectra,
            psd_peak_omega_far: f64::NAN,
            psd_peak_contrast_far: f64::NAN,
            psd_peak_omega_near: f64::NAN,
            psd_peak_contrast_near: f64::NAN,
            windows_far: 0,
            windows_near: 0,
            prepare_s: 1.0,
            measure_s: 1.0,
            version: "test".into(),
            ring: None,
            song: None,
        };
        let folder = dir.tasks_dir().join(t.folder());
        std::fs::create_dir_all(&folder).unwrap();
        std::fs::write(
            folder.join("result.json"),
            serde_json::to_string(&r).unwrap(),
        )
        .unwrap();
    }
    let c = collect(&dir, &study).unwrap();
    assert_eq!(c.finished, 8);
    assert_eq!(c.regime, vec![3]);
    assert_eq!(c.closest, Some(3));
    let points = std::fs::read_to_string(root.join("points.csv")).unwrap();
    let header: Vec<&str> = points.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let row2: Vec<&str> = points.lines().nth(3).unwrap().split(',').collect();
    assert_eq!(row2[0], "2");
    let near: f64 = row2[col("near_af")].parse().unwrap();
    let se: f64 = row2[col("near_af_se")].parse().unwrap();
    assert!(
        (near - 0.3).abs() < 1e-9 && (se - 0.1).abs() < 1e-9,
        "{near} {se}"
    );
    let md = std::fs::read_to_string(root.join("study.md")).unwrap();
    assert!(md.contains("Points meeting the criterion: [3]"), "{md}");
    // one map per figure with data over the grid's pair
    assert!(
        root.join("map_contact-gamma_t_contact-mu_near_af.png")
            .is_file()
            || root
                .join("map_contact-mu_contact-gamma_t_near_af.png")
                .is_file()
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_study_files_are_refused_and_nothing_is_written() {
    let root = temp_dir("bad");
    let cases = [
        ("name = \"x\"\nunknown_key = 1\n", "unknown_key"),
        (
            "name = \"x\"\n[grid]\n\"contact.mu\" = []\n",
            "grid.`contact.mu`",
        ),
        (
            "name = \"x\"\n[[points]]\n\"contact.mu\" = nan\n",
            "contact.mu",
        ),
        // k_n = 2e6 makes the contact time 100 times shorter: dt = 1e-3 is then too large
        (
            "name = \"x\"\n[[points]]\n\"contact.kn\" = 2e6\n",
            "integration.dt",
        ),
        // a plate of 0.01 grain masses: the grain–plate contact time bounds dt
        (
            "name = \"x\"\n[[points]]\n\"system.top_plate_mass\" = 0.01\n",
            "integration.dt",
        ),
    ];
    for (k, (text, field)) in cases.iter().enumerate() {
        let f = root.join(format!("bad{k}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = root.join(format!("out{k}"));
        let o = Command::new(BIN)
            .args(["sweep", "run"])
            .arg(&f)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "case {k} accepted");
        assert!(err.contains(field), "case {k}: {err}");
        assert!(!out.exists(), "case {k} wrote {}", out.display());
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_tiny_scan_writes_its_curve() {
    let root = temp_dir("scan");
    let state = root.join("tiny.flstate");
    let mut prep = Command::new(BIN);
    prep.args(["prepare", "--threads", "1", "--out"])
        .arg(&state);
    for s in [
        "system.n_grains=48",
        "system.lx=4",
        "system.ly=4",
        "system.plate_spheres=16",
        "preparation.drag_time=4",
        "preparation.settle_time=3",
        "preparation.preshear_time=3",
    ] {
        prep.args(["--set", s]);
    }
    assert!(prep.status().unwrap().success());
    let out = root.join("scan");
    let o = Command::new(BIN)
        .args(["scan", "--state"])
        .arg(&state)
        .args([
            "--states",
            "2",
            "--every",
            "1",
            "--omegas",
            "3",
            "--horizon",
            "3",
        ])
        .args(["--window", "1", "--jobs", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("scan.csv")).unwrap();
    // 3 ω × 2 forms, each over the 2 states
    assert_eq!(csv.lines().count(), 7, "{csv}");
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let t: f64 = f[3].parse().unwrap();
        let censored: usize = f[5].parse().unwrap();
        assert!(t > 0.0 && t <= 3.0 + 1e-9, "{l}");
        assert!(censored <= 2 && f[6] == "2", "{l}");
    }
    assert!(out.join("resonance.png").is_file() && out.join("scan.json").is_file());
    // --replot draws the figure again from scan.json alone, and names what it cannot read
    std::fs::remove_file(out.join("resonance.png")).unwrap();
    let replot = Command::new(BIN)
        .args(["scan", "--replot", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        replot.status.success(),
        "{}",
        String::from_utf8_lossy(&replot.stderr)
    );
    let png = std::fs::read(out.join("resonance.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    std::fs::write(root.join("scan.json"), "{\"points\": 3}").unwrap();
    let bad = Command::new(BIN)
        .args(["scan", "--replot", "--out"])
        .arg(&root)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a scan's result"));
    assert!(!root.join("resonance.png").exists());
    // a bad amplitude is refused before anything runs
    let bad = Command::new(BIN)
        .args(["scan", "--state"])
        .arg(&state)
        .args(["--amplitude", "0.5", "--out"])
        .arg(root.join("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("amplitude"));
    assert!(!root.join("bad").exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// Every study file the docs ship parses and passes every check a run makes before it starts
/// (each task's configuration valid), and the re-evaluation at ω_ring is the oscillations
/// study itself, task for task, with only what comes after the run added: the figures it
/// reports around ω_ring are of the same runs as docs/study/report.md's around ω_AF.
#[test]
fn the_shipped_study_files_are_valid_and_the_ring_study_reruns_the_oscillations_study() {
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/study");
    let mut studies = BTreeMap::new();
    for entry in std::fs::read_dir(&docs).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).unwrap();
            // a trigger study (a `[trigger]` table) is read by `fault-lab trigger`, and its
            // files are checked by the trigger study's own test
            if text.lines().any(|l| l.trim() == "[trigger]") {
                continue;
            }
            let study =
                Study::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            studies.insert(
                path.file_stem().unwrap().to_string_lossy().to_string(),
                study,
            );
        }
    }
    for name in ["study", "study-ring", "song", "resonance"] {
        assert!(
            studies.contains_key(name),
            "docs/study/{name}.toml is missing"
        );
    }
    let (old, ring) = (&studies["study"], &studies["study-ring"]);
    assert_eq!(old.tasks(), ring.tasks());
    assert_eq!(old.tasks().len(), 44);
    for t in old.tasks() {
        assert_eq!(old.config(&t).unwrap(), ring.config(&t).unwrap());
    }
    let (mut a, mut b) = (old.protocol.clone(), ring.protocol.clone());
    assert!(b.song && b.ringdown_states == 3 && a.ringdown_states == 0 && !a.song);
    (
        b.song,
        b.ringdown_states,
        b.ringdown_every,
        b.ringdown_horizon,
    ) = (
        a.song,
        a.ringdown_states,
        a.ringdown_every,
        a.ringdown_horizon,
    );
    a.ringdown_kick.clear();
    b.ringdown_kick.clear();
    assert_eq!(
        a, b,
        "the ring study's run protocol differs from the oscillations study's"
    );
    assert_eq!(studies["song"].tasks().len(), 100);
}
