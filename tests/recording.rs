//! Recordings that resume: every `.rrd` carries the full state at checkpoints, and a session
//! continued from one is the original session, bit for bit. Real servers (the release binary),
//! real files, Rerun's own decoder and the official `rerun` CLI of rerun-sdk 0.36.3 (the venv
//! `scripts/test.sh` makes; path in `FAULT_LAB_RERUN`).

mod common;

use common::child::{signal, spawn_server, wait_exit};
use fault_lab::engine::io::state_io;
use fault_lab::lab::recording::{self, CheckpointInfo, RecordingScan};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The scalar series compared between an original and a continued session.
const SERIES: [&str; 5] = [
    "plate/x",
    "plate/z",
    "spring/force",
    "friction/mu_eff",
    "grains/kinetic_energy",
];

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fault-lab-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scan_file(path: &Path) -> RecordingScan {
    let f = std::fs::File::open(path).unwrap();
    recording::scan(std::io::BufReader::new(f), |_, _| false).unwrap()
}

fn series(path: &Path, entity: &str) -> Vec<(i64, f64)> {
    series_of(path, entity, 0)
}

fn series_of(path: &Path, entity: &str, k: usize) -> Vec<(i64, f64)> {
    let f = std::fs::File::open(path).unwrap();
    recording::scalar_series_of(std::io::BufReader::new(f), entity, k).unwrap()
}

/// The series (`entity`, instance) of the continued recording `b`: at least `min` samples,
/// the first at `first` ns, every `every` ns if given (±1 ns of rounding), and each equal, bit
/// for bit, to the original `a`'s sample at the same time.
fn continued_equals_original(
    a: &Path,
    b: &Path,
    (entity, k): (&str, usize),
    min: usize,
    first: i64,
    every: Option<i64>,
) {
    let original: HashMap<i64, u64> = series_of(a, entity, k)
        .into_iter()
        .map(|(t, v)| (t, v.to_bits()))
        .collect();
    let continued = series_of(b, entity, k);
    assert!(
        continued.len() >= min,
        "{entity}: {} samples continued",
        continued.len()
    );
    assert_eq!(continued[0].0, first, "{entity}: first sample");
    if let Some(every) = every {
        assert!(
            continued
                .windows(2)
                .all(|w| (w[1].0 - w[0].0 - every).abs() <= 1),
            "{entity}: not every {every} ns"
        );
    }
    for (t, v) in &continued {
        let o = original
            .get(t)
            .unwrap_or_else(|| panic!("{entity}: no original sample at {t} ns"));
        assert_eq!(
            *o,
            v.to_bits(),
            "{entity} at t = {} differs",
            *t as f64 * 1e-9
        );
    }
    eprintln!(
        "{entity}: {} continued samples equal the original's bit for bit",
        continued.len()
    );
}

fn checkpoint_at(list: &[CheckpointInfo], t: f64) -> &CheckpointInfo {
    list.iter()
        .find(|c| (c.t - t).abs() < 1e-9)
        .unwrap_or_else(|| panic!("no checkpoint at t = {t} in {list:?}"))
}

/// The lab's simulated time, by `GET /api/state`.
async fn lab_time(http: &reqwest::Client, base: &str) -> Option<f64> {
    let r = http.get(format!("{base}/api/state")).send().await.ok()?;
    let v: serde_json::Value = r.json().await.ok()?;
    v["t"].as_f64()
}

/// Wait until the lab's time reaches `t` (at most two minutes).
async fn run_until(base: &str, t: f64) {
    let http = reqwest::Client::new();
    let t0 = Instant::now();
    loop {
        if let Some(now) = lab_time(&http, base).await {
            if now >= t {
                return;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the lab did not reach t = {t} within two minutes"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn stop(child: &mut std::process::Child) {
    signal(child, "-INT");
    let status = wait_exit(child, Duration::from_secs(30)).expect("server stops on Ctrl-C");
    assert!(status.success(), "{status:?}");
}

/// `fault-lab serve --running` with `args` until the lab's time reaches `t`, then Ctrl-C;
/// returns how long stopping took.
async fn serve_until(args: &[&str], t: f64) -> Duration {
    let mut all = vec!["--running"];
    all.extend_from_slice(args);
    let (mut server, base) = spawn_server(&all);
    run_until(&base, t).await;
    let t0 = Instant::now();
    stop(&mut server);
    t0.elapsed()
}

/// Record a session (checkpoints every 5 time units), continue it from the checkpoint at
/// t = 205 in a second server, and compare: the continued session's first checkpoint is the
/// recorded state re-serialised (same check sum: restoring loses nothing), its checkpoint five
/// time units later is the original's (the full state, bit for bit), and every plate sample it
/// recorded equals the original's at the same time, bit for bit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_continued_recording_is_the_original_run_bit_for_bit() {
    let dir = scratch("resume");
    let a = dir.join("a.rrd");
    let b = dir.join("b.rrd");
    serve_until(
        &["--record", a.to_str().unwrap(), "--checkpoint-every", "5"],
        216.5,
    )
    .await;

    let orig = scan_file(&a);
    assert!(
        orig.finalised,
        "a recording stopped by Ctrl-C ends with its footer"
    );
    assert!(orig.stopped.is_none());
    let times: Vec<f64> = orig.checkpoints.iter().map(|c| c.t).collect();
    for t in [200.0, 205.0, 210.0, 215.0] {
        assert!(times.contains(&t), "checkpoints at {times:?}");
    }
    assert!(orig.checkpoints.iter().all(|c| c.intact));

    // continue from the latest checkpoint at or before 208: the one at 205
    serve_until(
        &[
            "--from-recording",
            a.to_str().unwrap(),
            "--at",
            "208",
            "--record",
            b.to_str().unwrap(),
            "--checkpoint-every",
            "5",
        ],
        214.0,
    )
    .await;

    let cont = scan_file(&b);
    // the program's own reader gives the same properties (`recording info` prints them)
    let origin = cont.properties.iter().find(|(n, _)| n == "origin");
    assert!(
        origin
            .is_some_and(|(_, o)| o.contains("continues recording a.rrd") && o.contains("t = 205")),
        "{:?}",
        cont.properties
    );
    let first = &cont.checkpoints[0];
    assert_eq!(first.t, 205.0);
    assert_eq!(
        first.checksum,
        checkpoint_at(&orig.checkpoints, 205.0).checksum,
        "the restored state, written again, is not the recorded one"
    );
    assert_eq!(
        checkpoint_at(&cont.checkpoints, 210.0).checksum,
        checkpoint_at(&orig.checkpoints, 210.0).checksum,
        "five time units after the checkpoint the full state differs from the original's"
    );
    for entity in SERIES {
        continued_equals_original(&a, &b, (entity, 0), 85, 205_100_000_000, None);
    }
    // the fault's seismogram every 0.01, continued bit for bit as well
    for k in [0, 1] {
        continued_equals_original(
            &a,
            &b,
            (recording::SEISMOGRAM_ENTITY, k),
            850,
            205_010_000_000,
            Some(10_000_000),
        );
    }

    // the official tooling reads both as valid recordings
    if common::prerequisite(
        "the rerun CLI of rerun-sdk 0.36.3 (scripts/test.sh installs it)",
        common::rerun_cli().is_some(),
    ) {
        let cli = common::rerun_cli().unwrap();
        for f in [&a, &b] {
            let out = common::rerun_cmd(&cli, &dir)
                .args(["rrd", "verify"])
                .arg(f)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "rerun rrd verify {}: {}",
                f.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        // Rerun's own re-chunking (`rrd optimize` compacts and splits chunks, `rrd merge`
        // re-writes them) keeps every checkpoint readable: the same rows, the same check sums,
        // and a run continued from the rewritten file is the original, bit for bit
        let listed = |s: &RecordingScan| -> Vec<(u64, u64)> {
            let mut v: Vec<(u64, u64)> = s
                .checkpoints
                .iter()
                .map(|c| (c.t.to_bits(), c.checksum))
                .collect();
            v.sort();
            v
        };
        for (tool, out_name) in [("optimize", "a-optimized.rrd"), ("merge", "a-merged.rrd")] {
            let rewritten = dir.join(out_name);
            let out = common::rerun_cmd(&cli, &dir)
                .args(["rrd", tool])
                .arg(&a)
                .arg("-o")
                .arg(&rewritten)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "rerun rrd {tool}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let found = scan_file(&rewritten);
            assert_eq!(
                listed(&found),
                listed(&orig),
                "rerun rrd {tool}: the checkpoints read differ from the original's"
            );
            assert!(found.checkpoints.iter().all(|c| c.intact), "rrd {tool}");
            assert_eq!(found.checkpoints_incomplete, 0, "rrd {tool}");
        }
        // Rerun's own Python SDK reads what the session is and the layout it opens with
        // (scripts/read_recording.py): the properties of both sessions, the second naming its
        // parent and checkpoint; every view of the blueprint, each showing entities the
        // recording holds (or, for the work a session may not have done, entities the
        // recorder writes when it does)
        let python = cli.with_file_name("python");
        let read = |f: &Path| -> serde_json::Value {
            let out = std::process::Command::new(&python)
                .arg(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/scripts/read_recording.py"
                ))
                .arg(f)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "read_recording.py {}: {}",
                f.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            serde_json::from_slice(&out.stdout).unwrap()
        };
        let ra = read(&a);
        // the data-out example (scripts/recording_to_pandas.py, pandas beside the SDK) reads
        // the same numbers as the program's own decoder: every plate/x sample (its CSV prints
        // each float's shortest round-trip form, so they agree to the last bit), every
        // seismogram sample and spectrogram window `recording info` counts, and a full frame
        // of grains
        let out = dir.join("pandas");
        let run = std::process::Command::new(&python)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/scripts/recording_to_pandas.py"
            ))
            .arg(&a)
            .args(["--at", "204.5", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "recording_to_pandas.py: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
        let ours = series(&a, "plate/x");
        let csv = std::fs::read_to_string(out.join("plate.csv")).unwrap();
        let theirs: Vec<(f64, f64)> = csv
            .lines()
            .skip(1)
            .map(|l| {
                let mut f = l.split(',');
                let t: f64 = f.next().unwrap().parse().unwrap();
                (t, f.next().unwrap().parse().unwrap())
            })
            .collect();
        assert_eq!(theirs.len(), ours.len(), "plate/x rows");
        for ((t, x), (ns, y)) in theirs.iter().zip(&ours) {
            assert!(
                (t - *ns as f64 * 1e-9).abs() < 1e-6,
                "t {t} against {ns} ns"
            );
            assert_eq!(
                x.to_bits(),
                y.to_bits(),
                "plate/x at t = {t}: {x} against {y}"
            );
        }
        assert_eq!(
            summary["seismogram"]["rows"],
            serde_json::json!(orig.acoustics.seismogram_samples),
            "{summary}"
        );
        assert_eq!(
            summary["spectrogram"]["windows"],
            serde_json::json!(orig.acoustics.song_windows),
            "{summary}"
        );
        assert_eq!(summary["grains"]["n"], 1100, "{summary}");
        let frame_t = summary["grains"]["t"].as_f64().unwrap();
        // a frame whenever some grain moved 0.02 d, at least every 10 time units
        assert!((200.0..=204.5).contains(&frame_t), "{summary}");
        let grains = std::fs::read_to_string(out.join("grains.csv")).unwrap();
        assert_eq!(grains.lines().count(), 1101, "a header and 1 100 grains");
        let props = &ra["properties"];
        assert!(
            props["program"]
                .as_str()
                .is_some_and(|p| p.starts_with("fault-lab 0.")),
            "{props}"
        );
        assert_eq!(props["origin"], "preset spec-default", "{props}");
        assert!(
            props["command_line"]
                .as_str()
                .is_some_and(|c| c.contains("--record")),
            "{props}"
        );
        let model = props["model"].as_str().unwrap_or_default();
        assert!(
            model.contains("Units:") && model.contains("\"n_grains\": 1100"),
            "{model}"
        );
        assert!(
            props["omega_ring"]
                .as_str()
                .is_some_and(|w| w.contains("measured")),
            "{props}"
        );
        let rb = read(&b);
        let parent = rb["properties"]["origin"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let c205 = checkpoint_at(&orig.checkpoints, 205.0);
        assert!(
            parent.contains("continues recording a.rrd")
                && parent.contains("t = 205")
                && parent.contains(&format!("{:016x}", c205.checksum)),
            "{parent}"
        );
        assert_eq!(ra["blueprints"], 1, "one layout");
        let views = ra["views"].as_array().unwrap();
        assert_eq!(
            views.len(),
            fault_lab::lab::blueprint::VIEWS.len(),
            "{views:?}"
        );
        let entities = ra["entities"].as_object().unwrap();
        let on_demand = [
            "/mode/",
            "/spectrum/",
            "/knock/",
            "/scan",
            "/twins",
            "/song/",
        ];
        for v in views {
            let name = v["name"].as_str().unwrap_or_default();
            let contents = v["contents"].as_array().unwrap();
            assert!(!contents.is_empty(), "view {name} shows nothing");
            for q in contents {
                let q = q.as_str().unwrap().trim_start_matches("+ ");
                let (path, children) = match q.strip_suffix("/**") {
                    Some(p) => (p, true),
                    None => (q, false),
                };
                let held = entities
                    .keys()
                    .any(|e| e == path || children && e.starts_with(&format!("{path}/")));
                assert!(
                    held || on_demand.iter().any(|d| path.starts_with(d)),
                    "view {name} shows {q}, which the recording does not hold"
                );
            }
        }
        for always in [
            "/plate/x",
            "/friction/mu_eff",
            "/perturbation/pressure",
            "/grains",
            "/events",
        ] {
            assert!(
                entities.contains_key(always),
                "{always} missing from the recording"
            );
        }
        let optimized = dir.join("a-optimized.rrd");
        let c = dir.join("c.rrd");
        serve_until(
            &[
                "--from-recording",
                optimized.to_str().unwrap(),
                "--at",
                "208",
                "--record",
                c.to_str().unwrap(),
                "--checkpoint-every",
                "5",
            ],
            211.0,
        )
        .await;
        let from_optimized = scan_file(&c);
        assert_eq!(
            checkpoint_at(&from_optimized.checkpoints, 210.0).checksum,
            checkpoint_at(&orig.checkpoints, 210.0).checksum,
            "continued from the optimized recording, the state at 210 differs from the original's"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording whose writer is killed (SIGKILL, nothing finalised) still continues from its
/// last complete checkpoint; so does every cut of it: each lists a prefix of the checkpoints,
/// all intact, and resumes at the last one listed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_cut_short_resumes_from_its_last_complete_checkpoint() {
    let dir = scratch("killed");
    let k = dir.join("k.rrd");
    let (mut server, base) = spawn_server(&[
        "--record",
        k.to_str().unwrap(),
        "--running",
        "--checkpoint-every",
        "2",
    ]);
    run_until(&base, 207.0).await;
    server.kill().unwrap();
    let _ = server.wait();

    let killed = scan_file(&k);
    assert!(!killed.finalised, "a killed writer leaves no footer");
    assert!(
        killed.checkpoints.len() >= 3,
        "checkpoints of the killed recording: {:?}",
        killed.checkpoints
    );
    assert!(killed.checkpoints.iter().all(|c| c.intact));
    let bytes = std::fs::read(&k).unwrap();
    let mut resumed_times = Vec::new();
    for cut in [
        bytes.len() * 2 / 5,
        bytes.len() * 3 / 5,
        bytes.len() * 4 / 5,
        bytes.len(),
    ] {
        let path = dir.join(format!("cut-{cut}.rrd"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let found = scan_file(&path);
        let n = found.checkpoints.len();
        assert!(
            n >= 1,
            "a cut at {cut} of {} bytes lists no checkpoint",
            bytes.len()
        );
        assert_eq!(
            found.checkpoints[..],
            killed.checkpoints[..n],
            "a cut lists other checkpoints than the file's first ones"
        );
        let (world, info) = recording::resume_from(&path, None).unwrap();
        assert_eq!(info, found.checkpoints[n - 1]);
        assert_eq!(world.time(), info.t);
        assert_eq!(
            state_io::fnv1a(&state_io::to_bytes(&world)),
            info.checksum,
            "the resumed world is not the checkpoint's state"
        );
        resumed_times.push(info.t);
        // and the command line says the same
        let out = Command::new(env!("CARGO_BIN_EXE_fault-lab"))
            .args(["recording", "info", "--json"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(doc["finalised"], false);
        assert_eq!(doc["checkpoints"].as_array().unwrap().len(), n);
        // the check sum as the 16 hex digits it is logged as, never a lossy number
        assert_eq!(
            doc["checkpoints"][n - 1]["checksum"],
            serde_json::json!(format!("{:016x}", info.checksum))
        );
    }
    assert!(
        resumed_times.windows(2).all(|w| w[0] <= w[1]) && resumed_times[0] < resumed_times[3],
        "longer cuts resume later: {resumed_times:?}"
    );
    // a cut inside the first message: no checkpoint, a clear error
    let path = dir.join("head.rrd");
    std::fs::write(&path, &bytes[..bytes.len().min(64)]).unwrap();
    let err = recording::resume_from(&path, None).unwrap_err().to_string();
    assert!(err.contains("no intact checkpoint"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `serve --rerun-connect URL` streams to a running viewer beside the file: the official
/// `rerun` CLI (rerun-sdk 0.36.3) receives it and saves what arrives; read back, it holds the
/// same plate samples as the file and intact checkpoints the file also has.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_rerun_viewer_receives_the_session_live() {
    if !common::prerequisite(
        "the rerun CLI of rerun-sdk 0.36.3 (scripts/test.sh installs it)",
        common::rerun_cli().is_some(),
    ) {
        return;
    }
    let cli = common::rerun_cli().unwrap();
    let dir = scratch("connect");
    let port = common::child::free_port();
    let received = dir.join("received.rrd");
    let log = std::fs::File::create(dir.join("rerun.log")).unwrap();
    // rerun's Python entry point starts the native viewer as a child: both in one group,
    // ended together by the guard (here at the end, or if the test fails on the way)
    let mut viewer = common::child::Group::spawn(
        common::rerun_cmd(&cli, &dir)
            .args(["--port", &port.to_string(), "--save"])
            .arg(&received)
            .stdout(log.try_clone().unwrap())
            .stderr(log),
    )
    .unwrap();
    let t0 = Instant::now();
    while !std::fs::read_to_string(dir.join("rerun.log"))
        .unwrap_or_default()
        .contains("Listening for gRPC")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "rerun did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let file = dir.join("file.rrd");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    serve_until(
        &[
            "--rerun-connect",
            &url,
            "--record",
            file.to_str().unwrap(),
            "--checkpoint-every",
            "5",
        ],
        211.0,
    )
    .await;
    // what the viewer has, it has saved once the stream is closed; give it a moment
    let t0 = Instant::now();
    let wanted = series(&file, "plate/x").len();
    loop {
        let got = std::fs::metadata(&received).map_or(0, |m| m.len());
        if got > 0 && series(&received, "plate/x").len() >= wanted {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the viewer saved {got} bytes, fewer plate samples than the file's {wanted}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    signal(&viewer, "-TERM");
    let _ = wait_exit(&mut viewer, Duration::from_secs(10));
    // the entry point and the native viewer it started: none of them left
    viewer.end_and_check();
    let in_file: HashMap<i64, u64> = series(&file, "plate/x")
        .into_iter()
        .map(|(t, v)| (t, v.to_bits()))
        .collect();
    let arrived = series(&received, "plate/x");
    assert_eq!(arrived.len(), in_file.len());
    for (t, v) in &arrived {
        assert_eq!(in_file.get(t), Some(&v.to_bits()), "plate/x at {t} ns");
    }
    let live = scan_file(&received);
    let saved = scan_file(&file);
    assert!(live.checkpoints.len() >= 3, "{:?}", live.checkpoints);
    assert_eq!(live.checkpoints, saved.checkpoints);
    assert!(live.checkpoints.iter().all(|c| c.intact));
    eprintln!(
        "the viewer received {} plate samples and {} checkpoints, as the file has",
        arrived.len(),
        live.checkpoints.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad recording options are refused with a clear error before anything starts.
#[test]
fn bad_recording_options_are_refused() {
    let bin = env!("CARGO_BIN_EXE_fault-lab");
    let dir = scratch("refused");
    let not_rrd = dir.join("x.rrd");
    std::fs::write(&not_rrd, b"not a recording").unwrap();
    let cases: [(&[&str], &str); 5] = [
        (
            &[
                "serve",
                "--port",
                "0",
                "--record",
                "/tmp/unused.rrd",
                "--checkpoint-every",
                "0",
            ],
            "checkpoint interval",
        ),
        (
            &["serve", "--port", "0", "--rerun-connect", "http://nowhere"],
            "gRPC address",
        ),
        (
            &[
                "serve",
                "--port",
                "0",
                "--from-recording",
                "/nonexistent/x.rrd",
            ],
            "cannot open recording",
        ),
        (
            &[
                "serve",
                "--port",
                "0",
                "--from-recording",
                not_rrd.to_str().unwrap(),
            ],
            "not a Rerun recording",
        ),
        (
            &["recording", "info", not_rrd.to_str().unwrap()],
            "not a Rerun recording",
        ),
    ];
    for (args, says) in cases {
        let out = Command::new(bin).args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Hostile uploads to `POST /api/recording/resume`: a frame claiming 1 TiB, an Arrow message
/// claiming 1 TiB decompressed, 64 MiB of random bytes behind a valid stream header, and a
/// bad `at` — each a 4xx with its reason, the server alive and its memory bounded. The budget
/// argued: the decoder holds at most one message (≤ 64 MiB framed and decompressed) and the
/// upload channel 16 frames; the server starts at about 60 MB, so 250 MB bounds it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_recording_uploads_are_refused_within_budget() {
    let dir = scratch("hostile-rrd");
    let real = dir.join("real.rrd");
    serve_until(&["--record", real.to_str().unwrap()], 201.0).await;
    let bytes = std::fs::read(&real).unwrap();
    let head = &bytes[..12];
    let first_end = 12 + 16 + u64::from_le_bytes(bytes[20..28].try_into().unwrap()) as usize;

    let mut frame_bomb = head.to_vec();
    frame_bomb.extend_from_slice(&2u64.to_le_bytes());
    frame_bomb.extend_from_slice(&(1u64 << 40).to_le_bytes());
    frame_bomb.extend_from_slice(&[0u8; 1 << 16]);
    let msg = [
        0x10, 0x02, 0x18, 0x80, 0x80, 0x80, 0x80, 0x80, 0x20, 0x20, 0x01, 0x2a, 4, 1, 2, 3, 4,
    ];
    let mut size_bomb = bytes[..first_end].to_vec();
    size_bomb.extend_from_slice(&2u64.to_le_bytes());
    size_bomb.extend_from_slice(&(msg.len() as u64).to_le_bytes());
    size_bomb.extend_from_slice(&msg);
    let mut noise = head.to_vec();
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    noise.extend((0..64 << 20).map(|_| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x as u8
    }));

    let (mut server, base) = spawn_server(&[]);
    let http = reqwest::Client::new();
    let cases: [(&str, Vec<u8>, &str, u16); 4] = [
        ("", frame_bomb, "more than the", 400),
        ("", size_bomb, "no intact checkpoint", 422),
        ("", noise, "", 400),
        ("?at=1e300", bytes.clone(), "|at|", 400),
    ];
    for (query, body, says, status) in cases {
        let r = http
            .post(format!("{base}/api/recording/resume{query}"))
            .header("content-type", "application/octet-stream")
            .body(body)
            .send()
            .await
            .unwrap();
        let code = r.status().as_u16();
        let text = r.text().await.unwrap();
        assert!(
            code == status || (says.is_empty() && (400..500).contains(&code)),
            "{query} {says}: {code} {text}"
        );
        assert!(text.contains(says), "{text}");
    }
    // the real recording still continues, and the server is well
    let r = http
        .post(format!("{base}/api/recording/resume"))
        .header("content-type", "application/octet-stream")
        .body(bytes)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let (_, peak) = common::child::rss_mb(server.id());
    eprintln!("server RSS peak over the hostile uploads: {peak:.0} MB");
    assert!(peak < 250.0, "peaked at {peak:.0} MB");
    stop(&mut server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A viewer that is not there (nothing listens at the address) holds nothing back: the lab
/// runs at its pace, the file beside the stream gets every checkpoint, and Ctrl-C stops the
/// server within seconds with the file finalised.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_that_is_not_there_holds_nothing_back() {
    let dir = scratch("no-viewer");
    let port = common::child::free_port();
    let file = dir.join("file.rrd");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    // the shipped system steps ~17 time units per second here: 30 units in under a minute
    let stopping = serve_until(
        &[
            "--rerun-connect",
            &url,
            "--record",
            file.to_str().unwrap(),
            "--checkpoint-every",
            "5",
        ],
        230.0,
    )
    .await;
    assert!(
        stopping < Duration::from_secs(8),
        "stopping took {stopping:?}"
    );
    let found = scan_file(&file);
    assert!(found.finalised, "the file is finalised");
    assert!(found.checkpoints.len() >= 7, "{:?}", found.checkpoints);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small deterministic generator for the damage (xorshift64*).
struct Damage(u64);

impl Damage {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One damaged copy of `real`: bit flips (1 to 200), a cut, or a splice (a piece of the file
/// moved, repeated or replaced by noise), in turn.
fn damaged(real: &[u8], case: usize, g: &mut Damage) -> (String, Vec<u8>) {
    let mut b = real.to_vec();
    match case % 4 {
        0 | 1 => {
            let flips = 1 + g.below(if case.is_multiple_of(4) { 8 } else { 200 });
            for _ in 0..flips {
                let at = g.below(b.len());
                b[at] ^= 1 << g.below(8);
            }
            (format!("{flips} bit flips"), b)
        }
        2 => {
            let at = g.below(b.len());
            b.truncate(at);
            (format!("cut at {at}"), b)
        }
        _ => {
            let (from, len) = (g.below(b.len()), 1 + g.below(1 << 16));
            let piece: Vec<u8> = match g.below(3) {
                0 => b[from..(from + len).min(b.len())].to_vec(),
                1 => (0..len).map(|_| g.next() as u8).collect(),
                _ => Vec::new(),
            };
            let at = g.below(b.len());
            let end = (at + g.below(1 << 16)).min(b.len());
            let what = format!(
                "splice: bytes {at}..{end} replaced by {} bytes",
                piece.len()
            );
            b.splice(at..end, piece);
            (what, b)
        }
    }
}

/// Finding 27.1 as a property: damaged copies of a real recording (bit flips, cuts, splices;
/// 1 000 cases, `FAULT_LAB_FUZZ_CASES` for more) never panic the reader, and whatever it
/// keeps is the recording's own: every intact checkpoint it lists has the check sum of one
/// the recording holds, and the one it would resume from restores to that state. So a
/// recording from a colleague can only be resumed from one of its real checkpoints, or
/// refused. A sample of the cases goes through `POST /api/recording/resume` (never a 5xx,
/// a 200 only with a real checkpoint) and `recording info` (never a crash).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn damaged_recordings_never_crash_and_keep_only_real_checkpoints() {
    let dir = scratch("fuzz-rrd");
    let real_path = dir.join("real.rrd");
    serve_until(
        &[
            "--record",
            real_path.to_str().unwrap(),
            "--checkpoint-every",
            "1",
        ],
        203.0,
    )
    .await;
    let real = std::fs::read(&real_path).unwrap();
    let original = scan_file(&real_path);
    assert!(
        original.checkpoints.len() >= 3,
        "{:?}",
        original.checkpoints
    );
    let sums: std::collections::HashSet<u64> =
        original.checkpoints.iter().map(|c| c.checksum).collect();

    // panics inside Rerun's and Arrow's decoders are expected and contained: keep their
    // messages off the test's output, every other panic's message as it was
    let default_hook = std::sync::Arc::new(std::panic::take_hook());
    let hook = default_hook.clone();
    std::panic::set_hook(Box::new(move |info| {
        let in_dependency = info
            .location()
            .is_some_and(|l| l.file().contains(".cargo/registry"));
        if !in_dependency {
            hook(info)
        }
    }));

    let cases: usize = std::env::var("FAULT_LAB_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let mut g = Damage(0x5eed_0fda_3a9e);
    let (mut resumable, mut refused, mut sample) = (0, 0, Vec::new());
    for case in 0..cases {
        let (what, bytes) = damaged(&real, case, &mut g);
        let found = std::panic::catch_unwind(|| {
            recording::scan(
                std::io::Cursor::new(&bytes[..]),
                recording::prefer_latest_before(None),
            )
        });
        let found = found.unwrap_or_else(|_| panic!("case {case} ({what}): the reader panicked"));
        match found {
            Err(_) => refused += 1,
            Ok(found) => {
                for c in found.checkpoints.iter().filter(|c| c.intact) {
                    assert!(
                        sums.contains(&c.checksum),
                        "case {case} ({what}): an intact checkpoint the recording never had: {c:?}"
                    );
                }
                match recording::restore_chosen(found, None) {
                    Ok((world, info)) => {
                        assert_eq!(
                            state_io::fnv1a(&state_io::to_bytes(&world)),
                            info.checksum,
                            "case {case} ({what}): resumed to another state than the checkpoint's"
                        );
                        resumable += 1;
                    }
                    Err(_) => refused += 1,
                }
            }
        }
        if case % 50 == 7 {
            sample.push((case, what, bytes));
        }
    }
    let _ = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| default_hook(info)));
    eprintln!("{cases} damaged recordings: {resumable} resumable, {refused} refused");
    assert_eq!(resumable + refused, cases);
    assert!(
        resumable > 0 && refused > 0,
        "the damage should leave some recordings resumable and make others unusable"
    );

    // the same through the server and the command line
    let (mut server, base) = spawn_server(&[]);
    let http = reqwest::Client::new();
    for (case, what, bytes) in &sample {
        let r = http
            .post(format!("{base}/api/recording/resume"))
            .header("content-type", "application/octet-stream")
            .body(bytes.clone())
            .send()
            .await
            .unwrap();
        let code = r.status().as_u16();
        let text = r.text().await.unwrap();
        assert!(
            code == 200 || (400..500).contains(&code),
            "case {case} ({what}): {code} {text}"
        );
        if code == 200 {
            let t = serde_json::from_str::<serde_json::Value>(&text).unwrap()["t"]
                .as_f64()
                .unwrap();
            assert!(
                original.checkpoints.iter().any(|c| (c.t - t).abs() < 1e-9),
                "case {case} ({what}): resumed at t = {t}, not a checkpoint's time"
            );
        }
        let path = dir.join(format!("case-{case}.rrd"));
        std::fs::write(&path, bytes).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_fault-lab"))
            .args(["recording", "info"])
            .arg(&path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "case {case} ({what}): recording info ended with {:?}: {err}",
            out.status,
        );
        // a decoder's panic is contained and said in a line, not printed as a crash report
        assert!(
            !err.contains("panicked at") && !err.contains("stack backtrace"),
            "case {case} ({what}): recording info printed a panic: {err}"
        );
    }
    assert!(lab_time(&http, &base).await.is_some(), "the server answers");
    stop(&mut server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording whose checkpoint rows cannot be states (200 000 one-byte rows per message,
/// the finding of 27.2) or look like states (200 000 rows of 64 bytes with right check sums)
/// costs one message of memory, whatever its length: the server's resident set stays under
/// the 250 MB budget of docs/api.md over 40 such messages each (the decoder holds one message,
/// here about 2–15 MB decompressed, and the list of at most 100 000 checkpoints of 56 bytes),
/// and `recording info` reads them within the same budget.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_of_many_rows_costs_one_message_of_memory() {
    use rerun::components::{Blob, Scalar, Text};
    let dir = scratch("rows-rrd");
    let mut files = Vec::new();
    for (name, size) in [("one-byte", 1usize), ("state-like", 64)] {
        let path = dir.join(format!("{name}.rrd"));
        let rec = rerun::RecordingStreamBuilder::new("fault-lab")
            .save(&path)
            .unwrap();
        let rows = 200_000usize;
        for m in 0..40usize {
            let blobs: Vec<Vec<u8>> = (0..rows).map(|r| vec![(r + m) as u8; size]).collect();
            let sums: Vec<String> = blobs
                .iter()
                .map(|b| format!("{:016x}", state_io::fnv1a(b)))
                .collect();
            let times: Vec<f64> = (0..rows).map(|r| (m * rows + r) as f64).collect();
            let values = rerun::AnyValues::default()
                .with_component::<Blob>(recording::FIELD_STATE, blobs)
                .with_component::<Scalar>(recording::FIELD_TIME, times.clone())
                .with_component::<Scalar>(recording::FIELD_STEP, times)
                .with_component::<Text>(recording::FIELD_CHECKSUM, sums);
            let columns = rerun::AsComponents::as_serialized_batches(&values)
                .into_iter()
                .map(|b| b.partitioned(std::iter::repeat_n(1, rows)).unwrap());
            let steps = (m * rows) as i64..((m + 1) * rows) as i64;
            rec.send_columns(
                recording::CHECKPOINT_ENTITY,
                [rerun::TimeColumn::new_sequence("step", steps)],
                columns,
            )
            .unwrap();
        }
        rec.flush_blocking().unwrap();
        drop(rec);
        files.push(path);
    }
    let (mut server, base) = spawn_server(&[]);
    let http = reqwest::Client::new();
    for path in &files {
        let len = std::fs::metadata(path).unwrap().len();
        let r = http
            .post(format!("{base}/api/recording/resume"))
            .header("content-type", "application/octet-stream")
            .body(std::fs::read(path).unwrap())
            .send()
            .await
            .unwrap();
        let code = r.status().as_u16();
        let text = r.text().await.unwrap();
        assert!(
            (400..500).contains(&code),
            "{}: {code} {text}",
            path.display()
        );
        let (_, peak) = common::child::rss_mb(server.id());
        eprintln!(
            "{} ({len} bytes): {code}; server RSS peak so far {peak:.0} MB",
            path.display()
        );
        assert!(peak < 250.0, "peaked at {peak:.0} MB");
        // recording info: its peak read from /proc while it runs (the high-water mark only
        // grows, so the last reading before it ends is within a poll of the true peak)
        let mut info = Command::new(env!("CARGO_BIN_EXE_fault-lab"))
            .args(["recording", "info"])
            .arg(path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut info_peak = 0.0f64;
        while info.try_wait().unwrap().is_none() {
            if let Ok(s) = std::fs::read_to_string(format!("/proc/{}/status", info.id())) {
                if let Some(kb) = s
                    .lines()
                    .find(|l| l.starts_with("VmHWM:"))
                    .and_then(|l| l.split_whitespace().nth(1))
                    .and_then(|v| v.parse::<f64>().ok())
                {
                    info_peak = info_peak.max(kb / 1024.0);
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        eprintln!("recording info on it: peak {info_peak:.0} MB");
        assert!(
            info_peak < 250.0,
            "recording info peaked at {info_peak:.0} MB"
        );
    }
    stop(&mut server);
    let _ = std::fs::remove_dir_all(&dir);
}
