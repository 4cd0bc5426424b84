//! The API contract, checked as a new user's fuzzer would: schemathesis (PyPI 3.39.16, the
//! venv `scripts/test.sh` makes; path in `FAULT_LAB_SCHEMATHESIS`) runs every operation of
//! `/api/openapi.json` against the release binary (`fault-lab serve --port 0`) with all its
//! checks: no 5xx, every status and content type documented, every body matching its schema,
//! schema-invalid input refused; then its stateful phase, which follows the document's links
//! (state → snapshot, perturb → spectrum → cancel, presets → reset, …) through sequences of
//! calls. Beside it, schemathesis' default runner (which follows the same links after each
//! case, as a new user's first `schemathesis run` does) on two more seeds: nothing may depend
//! on the seed the stateful run happens to use. The three runs go side by side, each with a
//! server of its own; at least 1 000 cases in all. Fixed seeds fix the generated cases.

mod common;
use std::process::Command;

/// The schemathesis named by `FAULT_LAB_SCHEMATHESIS`, or none (the prerequisite check has
/// reported it missing).
fn schemathesis() -> Option<String> {
    let st = std::env::var("FAULT_LAB_SCHEMATHESIS")
        .unwrap_or_else(|_| "/var/tmp/fault-lab-schemathesis-venv/bin/schemathesis".into());
    let present = Command::new(&st)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    common::prerequisite(
        &format!("schemathesis at {st} (scripts/test.sh installs it)"),
        present,
    )
    .then_some(st)
}

/// One `schemathesis run` of every operation (but the WebSocket) against a fresh server with
/// all checks, `examples` cases per operation, the seed and no example database (the cases
/// follow from the seed alone), plus `extra` arguments. Asserts that nothing failed or
/// errored; returns the report and its case count.
fn run_against_a_server(
    st: &str,
    state: &std::path::Path,
    examples: u32,
    seed: u64,
    extra: &[&str],
) -> (String, u64) {
    let state = state.to_str().expect("a UTF-8 path");
    let (mut server, base) = common::child::spawn_server(&["--state", state]);
    // Hypothesis keeps a cache in its working directory: give it one outside the repository
    let scratch = std::env::temp_dir().join(format!("fault-lab-contract-{seed}"));
    std::fs::create_dir_all(&scratch).unwrap();
    let run = Command::new(st)
        .current_dir(&scratch)
        .args([
            "run",
            &format!("{base}/api/openapi.json"),
            "--checks",
            "all",
        ])
        .args(["--hypothesis-max-examples", &examples.to_string()])
        .args(["--hypothesis-seed", &seed.to_string()])
        .args(["--exclude-path", "/api/ws", "--hypothesis-database", "none"])
        .args(extra)
        .env("PYTHONWARNINGS", "ignore")
        .output()
        .unwrap();
    assert!(server.end(), "the server's process group outlived it");
    let report = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "schemathesis (seed {seed}) found problems:\n{report}"
    );
    assert!(report.contains("passed"), "{report}");
    assert!(
        !report.contains("failed") && !report.contains("errored"),
        "seed {seed}:\n{report}"
    );
    // "not_a_server_error   N / N passed": every case, unit and stateful
    let cases: u64 = report
        .lines()
        .find(|l| l.trim_start().starts_with("not_a_server_error"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    let summary = report
        .lines()
        .rev()
        .find(|l| l.contains("passed"))
        .unwrap_or("");
    eprintln!(
        "schemathesis seed {seed}: {cases} cases without a server error; {}",
        summary.trim_matches(['=', ' '])
    );
    (report, cases)
}

#[test]
fn schemathesis_finds_nothing_in_the_openapi_contract() {
    let Some(st) = schemathesis() else { return };
    // three runs side by side, each against a server of its own: the stateful runner on seed
    // 1, and the default runner on 29412 (the seed a new user's run met the snapshot link's
    // errors with) and 7. How many cases a run makes depends on what the server answers (a
    // knock or a preparation under way turns a case away early), so the floor is on all of
    // them together, 1 000, with each run above 300 to show it ran (about 1 000–1 400, 500 and
    // 500 here)
    let stateful = ["--stateful=links", "--experimental=stateful-test-runner"];
    // the servers start from a small fault (200 grains): the contract does not depend on the
    // state, and the work a case starts on a copy (a knock, a scan, the modes' eigensolve)
    // then costs seconds, not minutes, beside the three runs on two cores
    let dir = std::env::temp_dir().join(format!("fault-lab-contract-state-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let state = common::small_fault(&dir);
    let (first, runs) = std::thread::scope(|s| {
        let a = s.spawn(|| run_against_a_server(&st, &state, 50, 1, &stateful));
        let b = s.spawn(|| run_against_a_server(&st, &state, 25, 29412, &[]));
        let c = s.spawn(|| run_against_a_server(&st, &state, 25, 7, &[]));
        let first = a.join().unwrap();
        let runs = [b.join().unwrap(), c.join().unwrap()];
        (first, runs)
    });
    let (report, cases) = &first;
    assert!(
        report.contains("Stateful tests") && report.contains("Links"),
        "no stateful phase ran:\n{report}"
    );
    assert!(
        *cases > 300,
        "the stateful run made only {cases} cases:\n{report}"
    );
    for (report, cases) in &runs {
        assert!(
            *cases > 300,
            "a default run made only {cases} cases:\n{report}"
        );
    }
    let total = cases + runs.iter().map(|r| r.1).sum::<u64>();
    assert!(total >= 1000, "only {total} cases in all");
    eprintln!("schemathesis: {total} cases in all, none failed or errored");
    let _ = std::fs::remove_dir_all(&dir);
}
