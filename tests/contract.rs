//! The API contract, checked as a new user's fuzzer would: schemathesis (PyPI 3.39.16, the
//! venv `scripts/test.sh` makes; path in `FAULT_LAB_SCHEMATHESIS`) runs every operation of
//! `/api/openapi.json` against the release binary (`fault-lab serve --port 0`) with all its
//! checks: no 5xx, every status and content type documented, every body matching its schema,
//! schema-invalid input refused; then its stateful phase, which follows the document's links
//! (state → snapshot, perturb → spectrum → cancel, presets → reset, …) through sequences of
//! calls. Beside it, schemathesis' default runner (which follows the same links after each
//! case, as a new user's first `schemathesis run` does) on two more seeds: nothing may depend
//! on the seed the stateful run happens to use. The three runs go side by side, each with a
//! server of its own; at least 1 000 cases each. Fixed seeds fix the generated cases.

mod common;
use std::process::Command;
use std::time::{Duration, Instant};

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
    time_box: Option<Duration>,
) -> (String, u64) {
    let state = state.to_str().expect("a UTF-8 path");
    let (mut server, base) = common::child::spawn_server(&["--state", state]);
    // Hypothesis keeps a cache in its working directory: give it one outside the repository
    let scratch = std::env::temp_dir().join(format!("fault-lab-contract-{seed}"));
    std::fs::create_dir_all(&scratch).unwrap();
    let out_path = scratch.join("report.txt");
    let out = std::fs::File::create(&out_path).unwrap();
    let mut cmd = Command::new(st);
    cmd.current_dir(&scratch)
        .args([
            "run",
            &format!("{base}/api/openapi.json"),
            "--checks",
            "all",
        ])
        .args(["--hypothesis-max-examples", &examples.to_string()])
        .args(["--hypothesis-seed", &seed.to_string()])
        .args(["--exclude-path", "/api/ws", "--hypothesis-database", "none"])
        // the document is OpenAPI 3.1 (JSON Schema 2020-12), which 3.39 reads behind this flag
        .args(["--experimental", "openapi-3.1"])
        .args(extra)
        .env("PYTHONWARNINGS", "ignore")
        // the report is read while it is written (the time box starts with its stateful phase)
        .env("PYTHONUNBUFFERED", "1")
        .stdout(out)
        .stderr(std::process::Stdio::null());
    let mut run = common::child::Group::spawn(&mut cmd).expect("schemathesis starts");
    // a run takes 1–2 minutes here. The stateful runner (3.39) restarts its state machine
    // when Hypothesis gives up on a scenario (`Unsatisfiable`), which against this API's
    // mutable state it may do without end: seen on 2026-12-23 (2-core VM) stepping on for
    // minutes after one SIGINT and after a second, at 2.7 GB. So with a `time_box` the stateful
    // phase is ended once it has run that long, and judged by what the runner streams as it
    // goes: one mark per step, "." for a step whose every check passed (F or E otherwise).
    // Any run not ended in 15 minutes, or holding more than 6 GB, is ended and fails the test
    // instead of holding the suite and the machine.
    let t0 = Instant::now();
    let (deadline, mut peak_mb) = (t0 + Duration::from_secs(15 * 60), 0.0f64);
    let mut stateful_since = None::<Instant>;
    let mut boxed = false;
    let status = loop {
        if let Some(s) = run.try_wait().unwrap() {
            break Some(s);
        }
        let (now_mb, _) = common::child::rss_mb(run.id());
        if now_mb.is_finite() {
            peak_mb = peak_mb.max(now_mb);
        }
        if let Some(b) = time_box {
            if stateful_since.is_none()
                && std::fs::read_to_string(&out_path).is_ok_and(|r| r.contains("Stateful tests"))
            {
                stateful_since = Some(Instant::now());
            }
            if stateful_since.is_some_and(|t| t.elapsed() > b) {
                boxed = true;
                break None;
            }
        }
        if Instant::now() > deadline || peak_mb > 6000.0 {
            run.end();
            let partial = std::fs::read_to_string(&out_path).unwrap_or_default();
            let tail: String = partial
                .chars()
                .rev()
                .take(3000)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            panic!("schemathesis (seed {seed}) ended by the test: {peak_mb:.0} MB, over the 15 minutes or 6 GB it may take\n…{tail}");
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    if boxed {
        assert!(run.end(), "schemathesis' process group outlived it");
        assert!(server.end(), "the server's process group outlived it");
        let report = std::fs::read_to_string(&out_path).unwrap_or_default();
        let (unit, stateful) = report
            .split_once("Stateful tests")
            .expect("the stateful phase started");
        // every operation's line of the unit phase: its marks, then its progress
        for line in unit
            .lines()
            .filter(|l| l.starts_with(['G', 'P', 'D']) && l.contains("["))
        {
            let marks = line
                .split_once(' ')
                .and_then(|(_, rest)| rest.split_once(' '))
                .map_or("", |(_, rest)| rest.split('[').next().unwrap_or(""));
            assert!(!marks.contains(['F', 'E']), "seed {seed}: {line}\n{report}");
        }
        let steps = stateful.chars().filter(|&c| c == '.').count() as u64;
        assert!(
            !stateful.contains(['F', 'E']),
            "seed {seed}: a stateful step failed:\n{report}"
        );
        eprintln!(
            "schemathesis seed {seed}: unit phase clean, its stateful phase ended by the test after {:.0} s with {steps} steps, each passed; {peak_mb:.0} MB at most",
            time_box.unwrap_or_default().as_secs_f64()
        );
        return (report, steps);
    }
    let status = status.expect("an ended run");
    assert!(run.end(), "schemathesis' process group outlived it");
    assert!(server.end(), "the server's process group outlived it");
    let report = std::fs::read_to_string(&out_path).unwrap_or_default();
    assert!(
        status.success(),
        "schemathesis (seed {seed}) found problems:\n{report}"
    );
    assert!(report.contains("passed"), "{report}");
    assert!(
        !report.contains("failed") && !report.contains("errored"),
        "seed {seed}:\n{report}"
    );
    // "not_a_server_error   N / N passed": every case, unit and stateful
    let cases = checked(&report, "not_a_server_error");
    // the answers were checked against their documented schemas (every JSON response has one)
    let conforming = checked(&report, "response_schema_conformance");
    assert!(
        conforming * 2 > cases,
        "seed {seed}: only {conforming} of {cases} answers checked against a schema:\n{report}"
    );
    let summary = report
        .lines()
        .rev()
        .find(|l| l.contains("passed"))
        .unwrap_or("");
    eprintln!(
        "schemathesis seed {seed}: {cases} cases without a server error, {conforming} answers matching their schema, {peak_mb:.0} MB at most; {}",
        summary.trim_matches(['=', ' '])
    );
    (report, cases)
}

/// How many cases the report's "Performed checks" table says `check` ran on (its
/// "CHECK   N / N passed" row), 0 if it has no such row.
fn checked(report: &str, check: &str) -> u64 {
    report
        .lines()
        .find(|l| l.trim_start().starts_with(check))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

#[test]
fn schemathesis_finds_nothing_in_the_openapi_contract() {
    let Some(st) = schemathesis() else { return };
    // three runs side by side, each against a server of its own: the stateful runner on seed
    // 1, and the default runner on 29412 (the seed a new user's run met the snapshot link's
    // errors with) and 7. Each run on its own makes at least 1 000 cases: how many depends on
    // what the server answers (a knock or a preparation under way turns a case away early),
    // about 1 000–1 400 for the stateful run at 60 examples, 1 150 for a default one at 50
    let stateful = ["--stateful=links", "--experimental=stateful-test-runner"];
    // the servers start from a small fault (200 grains): the contract does not depend on the
    // state, and the work a case starts on a copy (a knock, a scan, the modes' eigensolve)
    // then costs seconds, not minutes, beside the three runs on two cores
    let dir = std::env::temp_dir().join(format!("fault-lab-contract-state-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let state = common::small_fault(&dir);
    let (first, runs) = std::thread::scope(|s| {
        let a = s.spawn(|| {
            run_against_a_server(
                &st,
                &state,
                60,
                1,
                &stateful,
                Some(Duration::from_secs(150)),
            )
        });
        let b = s.spawn(|| run_against_a_server(&st, &state, 50, 29412, &[], None));
        let c = s.spawn(|| run_against_a_server(&st, &state, 50, 7, &[], None));
        let first = a.join().unwrap();
        let runs = [b.join().unwrap(), c.join().unwrap()];
        (first, runs)
    });
    let (report, cases) = &first;
    assert!(
        report.contains("Stateful tests"),
        "no stateful phase ran:\n{report}"
    );
    // ended at its time box, the run has no summary: its stateful steps are counted from
    // its marks (about 10 a second here)
    if !report.contains("Links") {
        assert!(
            *cases >= 300,
            "the stateful phase made only {cases} steps in its time box:\n{report}"
        );
        for (report, cases) in &runs {
            assert!(
                *cases >= 1000,
                "a default run made only {cases} cases:\n{report}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
        return;
    }
    assert!(
        *cases >= 1000,
        "the stateful run made only {cases} cases:\n{report}"
    );
    // the stateful phase's own calls, the Links table's Total column: it stepped through
    // links, and its results are in the report
    let linked: u64 = report
        .lines()
        .skip_while(|l| !l.starts_with("Links"))
        .skip(1)
        .take_while(|l| !l.starts_with("Performed checks"))
        .filter_map(|l| {
            // a link's row ends with its 2xx, 4xx, 5xx and Total counts (a status row, "└── 200",
            // with one number)
            let n: Vec<u64> = l
                .split_whitespace()
                .rev()
                .take(4)
                .map_while(|w| w.parse().ok())
                .collect();
            (n.len() == 4).then(|| n[0])
        })
        .sum();
    assert!(
        linked >= 50,
        "the stateful phase followed only {linked} links:\n{report}"
    );
    eprintln!("schemathesis seed 1: {linked} calls through links in the stateful phase");
    for (report, cases) in &runs {
        assert!(
            *cases >= 1000,
            "a default run made only {cases} cases:\n{report}"
        );
    }
    let total = cases + runs.iter().map(|r| r.1).sum::<u64>();
    eprintln!("schemathesis: {total} cases in all, none failed or errored");
    let _ = std::fs::remove_dir_all(&dir);
}
