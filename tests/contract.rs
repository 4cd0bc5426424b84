//! The API contract, checked as a new user's fuzzer would: schemathesis (PyPI 3.39.16, the
//! venv `scripts/test.sh` makes; path in `FAULT_LAB_SCHEMATHESIS`) runs every operation of
//! `/api/openapi.json` against the release binary (`fault-lab serve --port 0`) with all its
//! checks: no 5xx, every status and content type documented, every body matching its schema,
//! schema-invalid input refused; then its stateful phase, which follows the document's links
//! (state → snapshot → restore, perturb → spectrum → cancel, presets → reset, …) through
//! sequences of calls. At least 1 000 cases in all. A fixed seed makes the run repeatable.

mod common;
use std::process::Command;

#[test]
fn schemathesis_finds_nothing_in_the_openapi_contract() {
    let st = std::env::var("FAULT_LAB_SCHEMATHESIS")
        .unwrap_or_else(|_| "/var/tmp/fault-lab-schemathesis-venv/bin/schemathesis".into());
    let present = Command::new(&st)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !common::prerequisite(
        &format!("schemathesis at {st} (scripts/test.sh installs it)"),
        present,
    ) {
        return;
    }
    let (mut server, base) = common::child::spawn_server(&[]);
    // Hypothesis keeps a cache in its working directory: give it one outside the repository
    let scratch = std::env::temp_dir().join("fault-lab-contract");
    std::fs::create_dir_all(&scratch).unwrap();
    let run = Command::new(&st)
        .current_dir(&scratch)
        .args(["run", &format!("{base}/api/openapi.json")])
        .args(["--checks", "all", "--hypothesis-max-examples", "100"])
        .args(["--hypothesis-seed", "1", "--exclude-path", "/api/ws"])
        // no example database: the cases follow from the seed alone
        .args(["--hypothesis-database", "none"])
        .args(["--stateful=links", "--experimental=stateful-test-runner"])
        .env("PYTHONWARNINGS", "ignore")
        .output()
        .unwrap();
    let _ = server.kill();
    let _ = server.wait();
    let report = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "schemathesis found problems:\n{report}"
    );
    assert!(report.contains("passed"), "{report}");
    assert!(
        !report.contains("failed") && !report.contains("errored"),
        "{report}"
    );
    assert!(
        report.contains("Stateful tests") && report.contains("Links"),
        "no stateful phase ran:\n{report}"
    );
    // "not_a_server_error   N / N passed": every case, unit and stateful
    let cases: u64 = report
        .lines()
        .find(|l| l.trim_start().starts_with("not_a_server_error"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(cases >= 1000, "only {cases} cases:\n{report}");
    let summary = report
        .lines()
        .rev()
        .find(|l| l.contains("passed"))
        .unwrap_or("");
    eprintln!(
        "schemathesis: {cases} cases without a server error; {}",
        summary.trim_matches(['=', ' '])
    );
}
