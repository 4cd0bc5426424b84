//! The lab server against real clients: REST on a real socket (state machine, every class of
//! bad input, snapshot round trip, spectra, OpenAPI agreement), the WebSocket (frames parse;
//! a stalled client does not hold back others or the simulation) and the Rerun recording.

mod common;
use common::lab::{wait_until, Lab};
use fault_lab::lab::server::protocol::decode_frame;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_state_machine_start_pause_reset() {
    let lab = Lab::start(None).await;
    let s = lab.state().await;
    assert_eq!(s["running"], false);
    let t0 = s["t"].as_f64().unwrap();
    assert!((t0 - 200.0).abs() < 1e-9);
    assert!(s["omega_af_over_pi"].as_f64().unwrap() > 1.0);
    let (st, s) = lab.req("POST", "/api/start", None).await;
    assert_eq!((st, s["running"].clone()), (200, json!(true)));
    assert!(
        wait_until(Duration::from_secs(20), async || lab.state().await["t"]
            .as_f64()
            .unwrap()
            > t0 + 1.0)
        .await
    );
    // while running the clock moves on and says so
    let (st, c1) = lab.req("GET", "/api/clock", None).await;
    assert_eq!((st, c1["running"].clone()), (200, json!(true)), "{c1}");
    assert!(
        wait_until(Duration::from_secs(20), async || lab
            .req("GET", "/api/clock", None)
            .await
            .1["t"]
            .as_f64()
            .unwrap_or(0.0)
            > c1["t"].as_f64().unwrap() + 0.5)
        .await
    );
    let (_, s) = lab.req("POST", "/api/pause", None).await;
    assert_eq!(s["running"], false);
    let a = lab.state().await["t"].as_f64().unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let b = lab.state().await["t"].as_f64().unwrap();
    assert_eq!(a, b, "paused must not advance");
    assert!(a > t0);
    // the clock is the latest published frame's: once the paused frame is out it is the
    // paused state's time and step, exactly
    let paused = lab.state().await;
    assert!(
        wait_until(Duration::from_secs(5), async || {
            let (st, c) = lab.req("GET", "/api/clock", None).await;
            st == 200
                && c["running"] == false
                && c["t"] == paused["t"]
                && c["step"] == paused["step"]
        })
        .await,
        "the clock never showed the paused state {}",
        paused["t"]
    );
    let (st, s) = lab.req("POST", "/api/reset", None).await;
    assert_eq!(st, 200);
    assert_eq!(s["t"].as_f64().unwrap(), t0);
    assert_eq!(s["running"], false);
    // perturbation on, default ω = ω_AF, off
    let (st, s) = lab
        .req(
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.05, "form": "sin"}"#),
        )
        .await;
    assert_eq!(st, 200, "{s}");
    assert_eq!(s["perturbation"]["enabled"], true);
    assert_eq!(s["perturbation"]["form"], "sin");
    assert!(
        (s["perturbation"]["omega"].as_f64().unwrap() - s["omega_af"].as_f64().unwrap()).abs()
            < 1e-9
    );
    let (_, s) = lab
        .req(
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.1, "omega": 4.4}"#),
        )
        .await;
    assert_eq!(s["perturbation"]["amplitude"], 0.1);
    assert_eq!(s["perturbation"]["omega"], 4.4);
    assert_eq!(s["perturbation"]["form"], "compressive");
    let (_, s) = lab.req("DELETE", "/api/perturb", None).await;
    assert_eq!(s["perturbation"]["enabled"], false);
    // speed limit
    let (st, s) = lab
        .req("POST", "/api/speed", Some(r#"{"real_time_factor": 5}"#))
        .await;
    assert_eq!((st, s["real_time_factor"].clone()), (200, json!(5.0)));
    lab.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_gets_a_4xx_naming_the_problem() {
    let lab = Lab::start(None).await;
    let before = lab.state().await;
    let long_api_path = format!("/api/{}", "a".repeat(20_000));
    let cases: &[(&str, &str, Option<&str>, u16, &str)] = &[
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.5}"#),
            400,
            "amplitude",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": -0.01}"#),
            400,
            "amplitude",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": NaN}"#),
            400,
            "malformed JSON",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": "big"}"#),
            400,
            "malformed JSON",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.05, "omega": -1}"#),
            400,
            "omega",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.05, "omega": 1e9}"#),
            400,
            "omega",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.05, "form": "square"}"#),
            400,
            "form",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": 0.05, "phase": 1}"#),
            400,
            "phase",
        ),
        (
            "POST",
            "/api/perturb",
            Some(r#"{"amplitude": "#),
            400,
            "malformed JSON",
        ),
        ("POST", "/api/perturb", None, 400, "needs a JSON body"),
        (
            "POST",
            "/api/speed",
            Some(r#"{"real_time_factor": -3}"#),
            400,
            "real_time_factor",
        ),
        (
            "POST",
            "/api/speed",
            Some(r#"{"real_time_factor": 1e30}"#),
            400,
            "real_time_factor",
        ),
        // slower than the slowest factor: each command would wait for seconds
        (
            "POST",
            "/api/speed",
            Some(r#"{"real_time_factor": 1e-320}"#),
            400,
            "real_time_factor",
        ),
        // a path far longer than any the lab serves: 414 with a JSON error under /api/
        ("GET", &long_api_path, None, 414, "at most"),
        (
            "POST",
            "/api/spectrum",
            Some(r#"{"window": -1}"#),
            400,
            "window",
        ),
        ("POST", "/api/spectrum", Some(r#"{"pad": 0}"#), 400, "pad"),
        (
            "POST",
            "/api/spectrum",
            Some(r#"{"windw": 40}"#),
            400,
            "windw",
        ),
        (
            "POST",
            "/api/reset",
            Some(r#"{"config": {"integration": {"dt": 0.01}}}"#),
            400,
            "integration.dt",
        ),
        (
            "POST",
            "/api/reset",
            Some(r#"{"config": {"contact": {"kn": -1}}}"#),
            400,
            "contact.kn",
        ),
        (
            "POST",
            "/api/reset",
            Some(r#"{"config": {"system": {"n_grains": 50}}}"#),
            400,
            "system",
        ),
        ("POST", "/api/reset", Some(r#"{"seeed": 3}"#), 400, "seeed"),
        ("GET", "/api/history?since=abc", None, 400, "bad query"),
        ("POST", "/api/snapshot", None, 400, "empty body"),
        (
            "POST",
            "/api/snapshot",
            Some("this is not a state file"),
            400,
            "snapshot refused",
        ),
        ("GET", "/api/nope", None, 404, "no such API route"),
        ("GET", "/api/spectrum/latest", None, 404, "no spectrum"),
        ("GET", "/api/recording", None, 404, "not recording"),
    ];
    for (m, path, body, status, needle) in cases {
        let (st, v) = lab.req(m, path, *body).await;
        assert_eq!(st, *status, "{m} {path} {body:?}: {v}");
        let err = v["error"].as_str().unwrap_or_default();
        assert!(
            err.contains(needle),
            "{m} {path} {body:?}: error {err:?} lacks {needle:?}"
        );
    }
    // wrong methods and a body over its limit get the API's error form too (what axum answers
    // of its own is wrapped: Lab::req checks that every /api error is {"error": …})
    let (st, v) = lab.req("PUT", "/api/state", None).await;
    assert_eq!(st, 405, "{v}");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("GET")),
        "the 405 names the methods the route answers: {v}"
    );
    let big = format!(
        r#"{{"amplitude": 0.05, "pad": "{}"}}"#,
        "x".repeat(70 * 1024)
    );
    let (st, v) = lab.req("POST", "/api/perturb", Some(&big)).await;
    assert_eq!(st, 413, "{v}");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("limit")),
        "{v}"
    );
    // nothing outside static/ is served
    for p in [
        "/../Cargo.toml",
        "/%2e%2e/Cargo.toml",
        "/..%2fCargo.toml",
        "/Cargo.toml",
        "/../src/main.rs",
    ] {
        let resp = reqwest::get(format!("{}{}", lab.base, p)).await.unwrap();
        let st = resp.status().as_u16();
        let text = resp.text().await.unwrap();
        assert!(st == 404 || st == 400, "{p} → {st}");
        assert!(
            !text.contains("[package]") && !text.contains("fn main"),
            "{p} leaked a file"
        );
    }
    // a file name longer than a file system allows is not found, a path longer than any the
    // lab serves is too long: neither is the file system's error as a 500
    for (p, want) in [
        (format!("/{}", "a".repeat(300)), 404),
        (format!("/js/{}.js", "b".repeat(1000)), 404),
        (format!("/{}", "c/".repeat(10_000)), 414),
    ] {
        let st = reqwest::get(format!("{}{}", lab.base, p))
            .await
            .unwrap()
            .status()
            .as_u16();
        assert_eq!(st, want, "a path of {} bytes", p.len());
    }
    // a body over the limit
    let big = vec![b'x'; fault_lab::lab::server::SNAPSHOT_BODY_LIMIT + 1];
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .body(big)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 413);
    // and none of it changed the state
    let after = lab.state().await;
    assert_eq!(before["t"], after["t"]);
    assert_eq!(before["step"], after["step"]);
    assert_eq!(after["perturbation"]["enabled"], false);
    assert_eq!(before["config"], after["config"]);
    lab.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn snapshot_round_trip_and_spectrum() {
    let lab = Lab::start(None).await;
    let snap = lab
        .http
        .get(format!("{}/api/snapshot", lab.base))
        .send()
        .await
        .unwrap();
    assert_eq!(snap.status().as_u16(), 200);
    let bytes = snap.bytes().await.unwrap().to_vec();
    let t_snap = lab.state().await["t"].as_f64().unwrap();
    lab.req("POST", "/api/start", None).await;
    assert!(
        wait_until(Duration::from_secs(20), async || lab.state().await["t"]
            .as_f64()
            .unwrap()
            > t_snap + 0.5)
        .await
    );
    // a replica spectrum beside the running simulation
    let (st, v) = lab
        .req("POST", "/api/spectrum", Some(r#"{"window": 2.0}"#))
        .await;
    assert_eq!(st, 202, "{v}");
    let t_spec = v["t"].as_f64().unwrap();
    let t_running = lab.state().await["t"].as_f64().unwrap();
    let mut spec = Value::Null;
    assert!(
        wait_until(Duration::from_secs(60), async || {
            let (s, v) = lab.req("GET", "/api/spectrum/latest", None).await;
            spec = v;
            s == 200
        })
        .await
    );
    assert_eq!(spec["t"].as_f64().unwrap(), t_spec);
    let sum = spec["bin_sum"].as_f64().unwrap();
    assert!((sum - 1.0).abs() < 1e-6, "bin sum {sum}");
    assert_eq!(spec["correlation"][0].as_f64().unwrap(), 1.0);
    // the main run kept going while the replica ran
    assert!(lab.state().await["t"].as_f64().unwrap() > t_running);
    lab.req("POST", "/api/pause", None).await;
    // restore: back to the snapshot's time, and the state serialises to the same bytes
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .body(bytes.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let s = lab.state().await;
    assert_eq!(s["t"].as_f64().unwrap(), t_snap);
    let again = lab
        .http
        .get(format!("{}/api/snapshot", lab.base))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert_eq!(again.to_vec(), bytes);
    // a corrupted copy is refused and changes nothing
    let mut bad = bytes.clone();
    let k = bad.len() / 2;
    bad[k] ^= 0xff;
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .body(bad)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 400);
    assert_eq!(lab.state().await["t"].as_f64().unwrap(), t_snap);
    lab.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_document_matches_the_routes() {
    let lab = Lab::start(None).await;
    let (st, doc) = lab.req("GET", "/api/openapi.json", None).await;
    assert_eq!(st, 200);
    assert_eq!(doc["openapi"], "3.1.0");
    // the router and the document's operations are made from one list (`api_routes`): the
    // document served is the one the library builds, with every operation of the API
    assert_eq!(doc, fault_lab::lab::server::openapi::document());
    let routed = fault_lab::lab::server::openapi::routes();
    assert_eq!(routed.len(), 40, "{routed:?}");
    // every listed route is really routed: neither 404 nor 405 (a body-less call may be 4xx)
    for (m, p) in &routed {
        if p == "/api/reset" || p == "/api/snapshot" && m == "post" {
            continue; // destructive or needs a body; covered by the other tests
        }
        let (st, v) = lab
            .req(
                &m.to_uppercase(),
                p,
                if m == "post" { Some("{}") } else { None },
            )
            .await;
        assert!(st != 405, "{m} {p}: {st} {v}");
        assert!(
            st != 404
                || v["error"]
                    .as_str()
                    .is_some_and(|e| !e.contains("no such API route")),
            "{m} {p}: {v}"
        );
    }
    lab.shutdown().await;
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A text message of the server, parsed and checked against the document's `WsServerText`.
fn ws_text(t: &str) -> Value {
    let v: Value = serde_json::from_str(t).expect("a text message is JSON");
    let doc = fault_lab::lab::server::openapi::document();
    if let Err(e) = common::schema::check_component(&doc, "WsServerText", &v) {
        panic!("a WebSocket text message does not match WsServerText: {e}\n{v}");
    }
    v
}

/// A binary frame, decoded, its header checked against the document's `WsFrameHeader`.
fn ws_frame(b: &[u8]) -> fault_lab::lab::server::protocol::DecodedFrame {
    let f = decode_frame(b).expect("frame parses");
    let doc = fault_lab::lab::server::openapi::document();
    if let Err(e) = common::schema::check_component(&doc, "WsFrameHeader", &f.header) {
        panic!(
            "a frame header does not match WsFrameHeader: {e}\n{}",
            f.header
        );
    }
    f
}

async fn ws_connect(lab: &Lab) -> Ws {
    let url = format!("{}/api/ws", lab.base.replace("http://", "ws://"));
    tokio_tungstenite::connect_async(url)
        .await
        .expect("ws connect")
        .0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_frames_commands_and_a_stalled_client() {
    use tokio_tungstenite::tungstenite::Message;
    let lab = Lab::start(None).await;
    let mut a = ws_connect(&lab).await;
    // a client that connects and never reads
    let _stalled = ws_connect(&lab).await;
    // commands over the socket
    a.send(Message::text(r#"{"id": 7, "cmd": "start"}"#))
        .await
        .unwrap();
    a.send(Message::text(
        r#"{"id": 8, "cmd": "perturb", "amplitude": 0.03}"#,
    ))
    .await
    .unwrap();
    a.send(Message::text(
        r#"{"id": 9, "cmd": "perturb", "amplitude": 3}"#,
    ))
    .await
    .unwrap();
    a.send(Message::text(r#"{"cmd": "jump"}"#)).await.unwrap();
    let (mut frames, mut replies, mut first_t, mut last_t) = (0, Vec::new(), None, 0.0);
    let mut seismogram: Vec<(f64, f64)> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(6) {
        let Ok(Some(Ok(msg))) = tokio::time::timeout(Duration::from_secs(2), a.next()).await else {
            break;
        };
        match msg {
            Message::Binary(b) => {
                let f = ws_frame(&b);
                assert_eq!(f.positions.len(), 3 * 1100);
                assert!(f.positions.iter().all(|x| x.is_finite()));
                assert_eq!(f.classes.len(), 1100);
                assert!(f.header["plate"]["mu_eff"].as_f64().is_some());
                assert!(f.header["angles"]["p_theta"]
                    .as_array()
                    .is_some_and(|p| p.len() == 18));
                let t = f.header["t"].as_f64().unwrap();
                first_t.get_or_insert(t);
                last_t = t;
                frames += 1;
                // the seismogram since the previous frame: every 0.01, the last at the frame's t
                let samples = f.header["seismogram"].as_array().expect("seismogram");
                let ts: Vec<f64> = samples.iter().map(|x| x["t"].as_f64().unwrap()).collect();
                assert!(
                    ts.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-9),
                    "seismogram times {ts:?}"
                );
                if let Some(&last) = ts.last() {
                    assert!(
                        (last - t).abs() < 1e-9,
                        "last sample {last} at frame t = {t}"
                    );
                }
                seismogram.extend(samples.iter().map(|x| {
                    (
                        x["t"].as_f64().unwrap(),
                        x["bottom_normal"].as_f64().unwrap(),
                    )
                }));
            }
            Message::Text(t) => {
                let v = ws_text(&t);
                if v.get("reply_to").is_some() {
                    replies.push(v);
                }
            }
            _ => {}
        }
    }
    let by_id = |id: u64| {
        replies
            .iter()
            .find(|r| r["reply_to"] == id)
            .cloned()
            .unwrap_or(Value::Null)
    };
    assert_eq!(by_id(7)["ok"], true);
    assert_eq!(by_id(8)["ok"], true);
    assert_eq!(by_id(8)["state"]["perturbation"]["amplitude"], 0.03);
    assert_eq!(by_id(9)["ok"], false);
    assert!(by_id(9)["error"].as_str().unwrap().contains("amplitude"));
    assert!(
        replies
            .iter()
            .any(|r| r["reply_to"].is_null() && r["ok"] == false),
        "{replies:?}"
    );
    // frames kept coming at a decent rate despite the stalled client (limit 30/s)
    assert!(frames > 40, "only {frames} frames in 6 s");
    // the bottom plate carries the load (no gravity in the model): its mean normal force is
    // p Lx Ly within the perturbation's 3 % and the plate's accelerations (10 % allowed)
    assert!(
        seismogram.len() > 100,
        "{} seismogram samples",
        seismogram.len()
    );
    let c = &lab.state().await["config"];
    let load =
        c["pressure"].as_f64().unwrap() * c["lx"].as_f64().unwrap() * c["ly"].as_f64().unwrap();
    let mean = seismogram.iter().map(|s| s.1).sum::<f64>() / seismogram.len() as f64;
    assert!(
        (mean / load - 1.0).abs() < 0.1,
        "bottom normal force {mean}, load {load}"
    );
    assert!(
        last_t > first_t.unwrap() + 1.0,
        "the simulation did not advance: {first_t:?} → {last_t}"
    );
    lab.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recording_is_valid_while_running_and_complete_after_shutdown() {
    let dir = std::env::temp_dir().join(format!("fault-lab-rec-{}", std::process::id()));
    let path = dir.join("session.rrd");
    let lab = Lab::start(Some(path.clone())).await;
    lab.req("POST", "/api/perturb", Some(r#"{"amplitude": 0.05}"#))
        .await;
    lab.req("POST", "/api/start", None).await;
    assert!(
        wait_until(Duration::from_secs(30), async || lab.state().await["t"]
            .as_f64()
            .unwrap()
            > 203.0)
        .await
    );
    let (st, _) = lab
        .req("POST", "/api/spectrum", Some(r#"{"window": 2.0}"#))
        .await;
    assert_eq!(st, 202);
    assert!(
        wait_until(Duration::from_secs(60), async || lab
            .req("GET", "/api/spectrum/latest", None)
            .await
            .0
            == 200)
        .await
    );
    let live = lab
        .http
        .get(format!("{}/api/recording", lab.base))
        .send()
        .await
        .unwrap();
    assert_eq!(live.status().as_u16(), 200);
    let live = live.bytes().await.unwrap();
    assert!(live.len() > 1000);
    let live_counts = common::rrd::entity_rows(&live).expect("live recording decodes");
    assert!(live_counts.contains_key("/plate/x"), "{live_counts:?}");
    lab.req("POST", "/api/pause", None).await;
    let t_end = lab.state().await["t"].as_f64().unwrap();
    lab.shutdown().await;
    let bytes = std::fs::read(&path).unwrap();
    let counts = common::rrd::entity_rows(&bytes).expect("final recording decodes");
    eprintln!("entities and rows: {counts:?}");
    // one Scalars row per 0.1 time units of simulated time (±2 for the chunk edges)
    let samples = ((t_end - 200.0) / 0.1).round() as i64;
    for e in [
        "/plate/x",
        "/plate/z",
        "/plate/lz",
        "/spring/force",
        "/friction/mu_eff",
        "/perturbation/pressure",
    ] {
        let rows = *counts.get(e).unwrap_or(&0) as i64;
        assert!(
            (rows - samples).abs() <= 2,
            "{e}: {rows} rows for {samples} samples"
        );
    }
    for e in [
        "/grains",
        "/plates/top",
        "/trajectories",
        "/spectrum/c_hat",
        "/spectrum/omega_star",
        "/events",
    ] {
        assert!(
            counts.get(e).copied().unwrap_or(0) > 0,
            "{e} missing: {counts:?}"
        );
    }
    assert_eq!(counts.get("/plates/bottom"), Some(&0), "static: {counts:?}");
    // every scalar series names its unit; ω in units of π (ω_AF of the replica ≈ 1.7π)
    common::rrd::assert_series_have_units(&bytes);
    let names = common::rrd::series_names(&bytes).unwrap();
    assert!(
        names["/spectrum/omega_af"][0].ends_with("[π rad/time]"),
        "{names:?}"
    );
    // spec-default's ω_AF is 5.39 rad/time = 1.71π: a value between 1 and 3 is in units of
    // π, one in rad/time would be above 5
    let af = common::rrd::scalar_values(&bytes, "/spectrum/omega_af").unwrap();
    assert!(
        !af.is_empty() && af.iter().all(|w| (1.0..3.0).contains(w)),
        "ω_AF/π in the recording: {af:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Spectra along the run (the paper's Fig. 1): switched on, the lab takes a replica every
/// `every` time units beside the running simulation, skips (and counts) one while the previous
/// still runs, and serves the series Ĉ(t, ω_j) at the paper's bins, ω_AF and the modal ω*.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spectra_along_the_run() {
    let lab = Lab::start(None).await;
    for bad in [
        r#"{"every": 0.5}"#,
        r#"{"every": -1}"#,
        r#"{"every": 1e9}"#,
        r#"{}"#,
    ] {
        let (st, v) = lab.req("POST", "/api/spectra/auto", Some(bad)).await;
        assert_eq!(st, 400, "{bad}: {v}");
    }
    let (st, s) = lab
        .req("POST", "/api/spectra/auto", Some(r#"{"every": 1}"#))
        .await;
    assert_eq!(st, 200, "{s}");
    assert_eq!(s["spectra_along_every"], 1.0);
    lab.req("POST", "/api/start", None).await;
    // a replica of 40 time units takes seconds; the run advances several units meanwhile, so
    // some are skipped
    assert!(
        wait_until(Duration::from_secs(60), async || {
            let (_, a) = lab.req("GET", "/api/spectra/along", None).await;
            a["points"].as_array().is_some_and(|p| p.len() >= 2)
        })
        .await,
        "two spectra along the run"
    );
    lab.req("POST", "/api/pause", None).await;
    // a replica under way at the pause still adds its point: the series is read once it is in
    assert!(
        wait_until(Duration::from_secs(60), async || lab.state().await
            ["spectra_running"]
            == 0)
        .await,
        "a replica of the series still running"
    );
    let (_, a) = lab.req("GET", "/api/spectra/along", None).await;
    let points = a["points"].as_array().unwrap();
    assert_eq!(a["bins"], json!([20, 28, 36]));
    let ts: Vec<f64> = points.iter().map(|p| p["t"].as_f64().unwrap()).collect();
    assert!(ts.windows(2).all(|w| w[1] >= w[0] + 1.0 - 1e-9), "{ts:?}");
    for p in points {
        assert_eq!(p["c_hat"].as_array().unwrap().len(), 5);
    }
    let s = lab.state().await;
    assert!(s["spectra_along_skipped"].as_u64().unwrap() >= 1, "{s}");
    // a manual spectrum of another bin width: it is the latest, and the series
    // along the run keeps its points and its bin width
    let (_, idle) = lab.req("GET", "/api/spectrum/latest", None).await;
    let (st, v) = lab
        .req(
            "POST",
            "/api/spectrum",
            Some(r#"{"window": 10, "bin_width": 0.1}"#),
        )
        .await;
    assert!(st < 300, "{v}");
    assert!(
        wait_until(Duration::from_secs(60), async || {
            let (_, l) = lab.req("GET", "/api/spectrum/latest", None).await;
            l["omega"][1] != idle["omega"][1] && lab.state().await["spectra_running"] == 0
        })
        .await,
        "the manual spectrum"
    );
    let (_, after) = lab.req("GET", "/api/spectra/along", None).await;
    assert_eq!(after["bin_width"], a["bin_width"], "{after}");
    assert_eq!(after["points"].as_array().unwrap().len(), points.len());
    // the latest spectrum's own bins agree with its point in the series
    let (_, latest) = lab.req("GET", "/api/spectrum/latest", None).await;
    let last = points.last().unwrap();
    // (when it is that replica: the manual one, of its own bin width, may start at the same
    // time when the lab is paused)
    let same_bins = latest["omega"][1] == idle["omega"][1];
    if same_bins && (latest["t"].as_f64().unwrap() - last["t"].as_f64().unwrap()).abs() < 1e-9 {
        let c = latest["c_hat"].as_array().unwrap();
        let j20 = c[20].as_f64().unwrap() as f32 as f64;
        assert_eq!(last["c_hat"][0].as_f64().unwrap(), j20);
    }
    let (st, s) = lab
        .req("POST", "/api/spectra/auto", Some(r#"{"every": null}"#))
        .await;
    assert_eq!(st, 200);
    assert!(s["spectra_along_every"].is_null());
    lab.shutdown().await;
}

/// The WebSocket against bad input: binary garbage, invalid JSON, unknown commands and
/// out-of-range values are each answered `ok: false` with the reason, on the same open
/// connection; a text message beyond the 64 KiB limit (64 KiB + 1, 1 MiB, 10 MiB) closes that
/// connection with 1009 and nothing else; the lab answers on with its state unchanged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_bad_input_gets_an_error_each() {
    use tokio_tungstenite::tungstenite::Message;
    let lab = Lab::start(None).await;
    let before = lab.state().await;
    let (mut ws, _) = tokio_tungstenite::connect_async(format!(
        "{}/api/ws",
        lab.base.replace("http://", "ws://")
    ))
    .await
    .unwrap();
    let bad: Vec<Message> = vec![
        Message::Binary(vec![0xde, 0xad, 0xbe, 0xef].into()),
        Message::Text("{not json".into()),
        Message::Text(r#"{"cmd": "explode"}"#.into()),
        Message::Text(r#"{"cmd": "start", "at_once": true}"#.into()),
        Message::Text(r#"{"cmd": "perturb", "amplitude": 5}"#.into()),
        Message::Text(r#"{"cmd": "perturb", "amplitude": 0.05, "omega": -3}"#.into()),
        Message::Text(r#"{"cmd": "speed", "real_time_factor": 1e300}"#.into()),
    ];
    // the document's WsCommand refuses every JSON one of these, and takes the commands the
    // other tests send
    let doc = fault_lab::lab::server::openapi::document();
    for m in &bad {
        if let Ok(v) = serde_json::from_str::<Value>(m.to_text().unwrap_or("")) {
            assert!(
                common::schema::check_component(&doc, "WsCommand", &v).is_err(),
                "WsCommand takes {v}"
            );
        }
    }
    for good in [
        r#"{"id": 7, "cmd": "start"}"#,
        r#"{"cmd": "pause"}"#,
        r#"{"id": 8, "cmd": "perturb", "amplitude": 0.03}"#,
        r#"{"cmd": "perturb", "amplitude": 0.05, "omega": 4.4, "form": "sin"}"#,
        r#"{"cmd": "speed", "real_time_factor": null}"#,
        r#"{"id": 2, "cmd": "stop_perturb"}"#,
    ] {
        let v: Value = serde_json::from_str(good).unwrap();
        let checked = common::schema::check_component(&doc, "WsCommand", &v);
        assert!(checked.is_ok(), "{good}: {checked:?}");
    }
    for m in bad {
        ws.send(m.clone()).await.unwrap();
        let t0 = Instant::now();
        let reply = loop {
            assert!(t0.elapsed() < Duration::from_secs(10), "no reply to {m:?}");
            match ws.next().await {
                Some(Ok(Message::Text(t))) => {
                    let v = ws_text(&t);
                    if v.get("ok").is_some() {
                        break v;
                    }
                }
                Some(Ok(_)) => {}
                other => panic!("connection lost after {m:?}: {other:?}"),
            }
        };
        assert_eq!(reply["ok"], false, "{m:?} → {reply}");
        assert!(!reply["error"].as_str().unwrap_or("").is_empty(), "{reply}");
    }
    // a message beyond 64 KiB closes its own connection only, with a close frame that says
    // why (1009, "message too big") whatever its size: the client reads it while it still
    // sends (a browser does), and gets it before the connection goes
    for size in [(64 << 10) + 1, 1 << 20, 10 << 20] {
        let (big, _) = tokio_tungstenite::connect_async(format!(
            "{}/api/ws",
            lab.base.replace("http://", "ws://")
        ))
        .await
        .unwrap();
        let (mut sink, mut stream) = big.split();
        let sending = tokio::spawn(async move {
            let _ = sink.send(Message::Text("x".repeat(size).into())).await;
            sink
        });
        let closed = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                match stream.next().await {
                    Some(Ok(Message::Close(frame))) => break Ok(frame),
                    Some(Ok(_)) => {}
                    other => break Err(format!("{other:?}")),
                }
            }
        })
        .await
        .unwrap_or_else(|_| panic!("a message of {size} bytes did not close its connection"));
        let frame = closed
            .unwrap_or_else(|e| {
                panic!("a message of {size} bytes: connection lost without a close frame: {e}")
            })
            .unwrap_or_else(|| panic!("a message of {size} bytes: a close frame without a code"));
        assert_eq!(
            u16::from(frame.code),
            1009,
            "a message of {size} bytes: closed with {frame:?}"
        );
        assert!(frame.reason.contains("bytes"), "{frame:?}");
        sending.abort();
    }
    // the first connection still works, and nothing changed
    ws.send(Message::Text(r#"{"id": 7, "cmd": "state"}"#.into()))
        .await
        .unwrap();
    let ok = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            if let Some(Ok(Message::Text(t))) = ws.next().await {
                let v = ws_text(&t);
                if v["reply_to"] == 7 {
                    break v["ok"] == true;
                }
            }
        }
    })
    .await;
    assert_eq!(ok, Ok(true));
    let after = lab.state().await;
    for k in ["t", "step", "running", "perturbation", "real_time_factor"] {
        assert_eq!(before[k], after[k], "{k} changed");
    }
    lab.shutdown().await;
}

/// Presets: listed with what each shows; a reset to one makes it the start state (shown in
/// the state, and `reset` alone returns to it); an unknown name and a seed with a preset are
/// refused naming the problem.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_to_a_preset() {
    let lab = Lab::start(None).await;
    let (st, p) = lab.req("GET", "/api/presets", None).await;
    assert_eq!(st, 200);
    let names: Vec<&str> = p
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"spec-default") && names.contains(&"light-plate"),
        "{p}"
    );
    assert!(p[0]["summary"].as_str().unwrap().len() > 20);
    let (st, v) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "heavy-rain"}"#))
        .await;
    assert_eq!(st, 400);
    assert!(v["error"].as_str().unwrap().contains("light-plate"), "{v}");
    let (st, v) = lab
        .req(
            "POST",
            "/api/reset",
            Some(r#"{"preset": "light-plate", "seed": 3}"#),
        )
        .await;
    assert_eq!(st, 400, "{v}");
    let light = fault_lab::engine::io::shipped::preset("light-plate")
        .unwrap()
        .world()
        .unwrap();
    let (st, s) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert_eq!(st, 200, "{s}");
    assert_eq!(s["preset"], "light-plate");
    assert_eq!(s["plate"]["x_top"].as_f64().unwrap(), light.top().pos.x);
    // run a little, then reset alone: back to the preset's start
    lab.req("POST", "/api/start", None).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    lab.req("POST", "/api/pause", None).await;
    let (_, s) = lab.req("POST", "/api/reset", None).await;
    assert_eq!(s["plate"]["x_top"].as_f64().unwrap(), light.top().pos.x);
    assert_eq!(s["preset"], "light-plate");
    lab.shutdown().await;
}

/// The resonance scan in the lab: it runs on a copy beside the simulation (the paused lab's
/// world is the shipped state, so the scan's result must equal `measure::scan::scan` run
/// here on that state with the same options, bit for bit); one at a time; bad requests and
/// budgets refused; a running scan cancels within a copy's sample; the finished scan's curve
/// is in the recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resonance_scan_beside_the_simulation() {
    let dir = std::env::temp_dir().join(format!("fault-lab-scan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("scan.rrd");
    let lab = Lab::start(Some(rrd.clone())).await;
    let (st, none) = lab.req("GET", "/api/scan", None).await;
    assert_eq!((st, none), (200, Value::Null));
    for bad in [
        r#"{"states": 0}"#,
        r#"{"omegas": 99}"#,
        r#"{"omega_from": 3, "omega_to": 1}"#,
        r#"{"amplitude": 0.9}"#,
        r#"{"forms": ["sin", "sin"]}"#,
        r#"{"horizon": 30, "window": 31}"#,
        r#"{"states": 10, "omegas": 24, "forms": ["compressive", "sin"], "horizon": 200}"#,
        r#"{"unknown": 1}"#,
    ] {
        let (st, v) = lab.req("POST", "/api/scan", Some(bad)).await;
        assert_eq!(st, 400, "{bad}: {v}");
    }
    let small = r#"{"states": 1, "every": 2, "omega_from": 1, "omega_to": 3, "omegas": 3, "horizon": 4, "window": 2}"#;
    let (st, v) = lab.req("POST", "/api/scan", Some(small)).await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(v["total"], 4);
    let (st, _) = lab.req("POST", "/api/scan", Some("{}")).await;
    assert_eq!(st, 409, "one scan at a time");
    let mut status = Value::Null;
    assert!(
        wait_until(Duration::from_secs(120), async || {
            status = lab.req("GET", "/api/scan", None).await.1;
            status["running"] == false
        })
        .await
    );
    assert_eq!(status["done"], 4, "{status}");
    let result = &status["result"];
    assert_eq!(result["points"].as_array().unwrap().len(), 3);

    // the same scan here, on the lab's state (the shipped one: the lab never ran)
    let opts = fault_lab::measure::scan::ScanOptions {
        states: 1,
        every: 2.0,
        omegas: fault_lab::measure::scan::omega_grid(1.0, 3.0, 3).unwrap(),
        forms: vec![fault_lab::engine::state::config::PerturbationForm::Compressive],
        amplitude: 0.05,
        horizon: 4.0,
        window: 2.0,
        jobs: 1,
        search_within: fault_lab::measure::scan::DEFAULT_SEARCH,
    };
    let mut world = fault_lab::engine::io::shipped::default_world().unwrap();
    let never = std::sync::atomic::AtomicBool::new(false);
    let here = tokio::task::spawn_blocking(move || {
        fault_lab::measure::scan::scan(&mut world, &opts, |_, _| {}, &never).unwrap()
    })
    .await
    .unwrap();
    assert_eq!(
        result["points"],
        serde_json::to_value(&here.points).unwrap(),
        "the lab's scan differs from the same scan run on the same state"
    );
    assert_eq!(result["omega_af"], json!(here.omega_af));

    // a default scan (21 copies of 30 time units) while the lab runs: cancelled at once, and
    // the simulation went on meanwhile
    lab.req("POST", "/api/start", None).await;
    let t0 = lab.state().await["t"].as_f64().unwrap();
    let (st, v) = lab.req("POST", "/api/scan", Some("{}")).await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(v["id"], 2);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (st, _) = lab.req("DELETE", "/api/scan", None).await;
    assert_eq!(st, 200);
    let cancelled_at = Instant::now();
    assert!(
        wait_until(Duration::from_secs(10), async || {
            status = lab.req("GET", "/api/scan", None).await.1;
            status["running"] == false
        })
        .await
    );
    assert!(cancelled_at.elapsed() < Duration::from_secs(5));
    assert_eq!(status["ended"], json!(fault_lab::measure::scan::CANCELLED));
    assert!(status["result"].is_null());
    assert!(lab.state().await["t"].as_f64().unwrap() > t0);
    let (st, _) = lab.req("DELETE", "/api/scan", None).await;
    assert_eq!(st, 409, "nothing to cancel");
    lab.shutdown().await;
    // the finished scan's curve is in the recording
    let bytes = std::fs::read(&rrd).unwrap();
    common::rrd::assert_series_have_units(&bytes);
    let rows = common::rrd::entity_rows(&bytes).unwrap();
    for e in [
        "/scan/compressive/time_to_slip",
        "/scan/omega_af",
        "/scan/unperturbed_time_to_slip",
    ] {
        assert_eq!(rows.get(e), Some(&1), "{e} in {rows:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The knock: a copy of the lab's state rung beside the simulation gives exactly what the
/// ring-down gives for the same state here (same code, same numbers: equal to the last bit),
/// at the fault's measured frequency; one knock at a time, cancellable, every bound named;
/// the live spectrogram takes its song share around the knock's ω_ring from then on; the
/// ring and its fit are in the recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_knock_rings_a_copy_beside_the_run() {
    let dir = std::env::temp_dir().join(format!("fault-lab-knock-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("knock.rrd");
    let lab = Lab::start(Some(rrd.clone())).await;
    let (st, none) = lab.req("GET", "/api/knock", None).await;
    assert_eq!((st, none), (200, Value::Null));
    for (bad, field) in [
        (r#"{"size": 0}"#, "size"),
        (r#"{"size": 2}"#, "size"),
        (r#"{"form": "pressure-step", "size": 0.7}"#, "size"),
        (r#"{"horizon": 1000}"#, "horizon"),
        (r#"{"horizon": 10}"#, "horizon"),
        (r#"{"form": "thump"}"#, "thump"),
        (r#"{"sise": 0.01}"#, "sise"),
    ] {
        let (st, v) = lab.req("POST", "/api/knock", Some(bad)).await;
        assert_eq!(st, 400, "{bad}: {v}");
        assert!(v["error"].as_str().unwrap().contains(field), "{bad}: {v}");
    }
    // a WebSocket client hears the knock's progress and its end
    let mut ws = ws_connect(&lab).await;
    let (st, v) = lab
        .req("POST", "/api/knock", Some(r#"{"horizon": 30}"#))
        .await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(v["running"], true);
    let (st, _) = lab.req("POST", "/api/knock", Some("{}")).await;
    assert_eq!(st, 409, "one knock at a time");
    let mut status = Value::Null;
    assert!(
        wait_until(Duration::from_secs(120), async || {
            status = lab.req("GET", "/api/knock", None).await.1;
            status["running"] == false
        })
        .await,
        "{status}"
    );
    let r = status["result"].clone();
    assert!(r.is_object(), "{status}");
    let (mut progress, mut ended) = (Vec::new(), Value::Null);
    let deadline = Instant::now() + Duration::from_secs(30);
    while ended.is_null() && Instant::now() < deadline {
        let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(5), ws.next()).await else {
            break;
        };
        if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
            let e = ws_text(&t);
            match e["event"].as_str() {
                Some("knock_progress") => progress.push(e["followed"].as_f64().unwrap()),
                Some("knock_ended") => ended = e["status"].clone(),
                _ => {}
            }
        }
    }
    // every 2 time units of the 30 followed (the last one, at 30, before the end)
    assert!(progress.len() >= 10, "{progress:?}");
    assert!(
        progress
            .windows(2)
            .all(|p| (p[1] - p[0] - 2.0).abs() < 1e-6),
        "{progress:?}"
    );
    assert_eq!(ended["result"]["omega_ring"], r["omega_ring"], "{ended}");
    drop(ws);
    // the shipped state lies in a slip (its plate moves at several V): flagged, though the
    // paused lab's slip detector has not watched it yet
    assert_eq!(r["slipping"], json!(true), "{r}");

    // the same ring-down here, on the lab's state (the shipped one: the lab never ran)
    let world = fault_lab::engine::io::shipped::default_world().unwrap();
    let req = fault_lab::lab::jobs::knock::KnockRequest {
        horizon: 30.0,
        ..Default::default()
    };
    let opts = req.options(world.dt()).unwrap();
    let never = std::sync::atomic::AtomicBool::new(false);
    let here = tokio::task::spawn_blocking(move || {
        fault_lab::measure::acoustics::ringdown::ring_state(&world, &opts, &never).unwrap()
    })
    .await
    .unwrap();
    let ring = here.ring.expect("the shipped state rings");
    assert_eq!(r["omega_ring"], json!(ring.omega), "{r}");
    assert_eq!(r["gamma"], json!(ring.gamma), "{r}");
    assert_eq!(r["omega_af"], json!(here.omega_af));
    // and at the fault's own frequency: within 15 % of the preset's shipped ω_ring (the mean
    // of five stick states of one run, whose scatter is ~1.3 %; this single state's ring was
    // measured 5 % below it), far from Eq. (1)'s ω_AF, 66 % above it
    let shipped = lab.state().await["omega_ring"].as_f64().unwrap();
    let w = r["omega_ring"].as_f64().unwrap();
    assert!((w / shipped - 1.0).abs() < 0.15, "{w} vs {shipped}");
    let load = r["load"].as_f64().unwrap();
    assert!(load > 0.0);
    assert_eq!(
        r["ring"].as_array().unwrap().len(),
        1501,
        "30 time units every 0.02"
    );
    assert_eq!(r["spectrum_power"].as_array().unwrap().len(), 301);

    // the run goes on while a knock rings; a cancelled knock ends at once
    lab.req("POST", "/api/start", None).await;
    let t0 = lab.state().await["t"].as_f64().unwrap();
    let (st, v) = lab
        .req("POST", "/api/knock", Some(r#"{"horizon": 60}"#))
        .await;
    assert_eq!((st, v["id"].clone()), (202, json!(2)), "{v}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (st, _) = lab.req("DELETE", "/api/knock", None).await;
    assert_eq!(st, 200);
    assert!(
        wait_until(Duration::from_secs(10), async || {
            status = lab.req("GET", "/api/knock", None).await.1;
            status["running"] == false
        })
        .await
    );
    assert_eq!(
        status["ended"],
        json!(fault_lab::lab::jobs::knock::KNOCK_CANCELLED)
    );
    let (st, _) = lab.req("DELETE", "/api/knock", None).await;
    assert_eq!(st, 409, "nothing to cancel");

    // the live spectrogram: a window every time unit once ten have run, around the knock's
    // ω_ring (the first knock's: the cancelled one measured nothing)
    let mut song = Value::Null;
    assert!(
        wait_until(Duration::from_secs(120), async || {
            song = lab.req("GET", "/api/song", None).await.1;
            song["windows"].as_array().is_some_and(|w| w.len() >= 3)
        })
        .await,
        "{song}"
    );
    // the run started at t = 200: the first window (10 time units) is centred 5 later
    let first = song["windows"][0]["t"].as_f64().unwrap();
    assert!(first > 204.99 && first > t0 - 1.0, "{first}");
    // a clean ring (a decaying fit leaving at most half the signal) is the lab's ω_ring from
    // then on; any other leaves the preset's
    let clean = r["gamma"].as_f64().is_some_and(|g| g > 0.0)
        && r["residual"].as_f64().is_some_and(|x| x <= 0.5);
    assert_eq!(r["clean"], json!(clean), "{r}");
    if clean {
        assert_eq!(song["omega_ring"], json!(w));
        assert_eq!(song["omega_ring_source"], "knock");
    } else {
        assert_eq!(song["omega_ring"], json!(shipped));
        assert_eq!(song["omega_ring_source"], "preset");
    }
    let d_omega = song["d_omega"].as_f64().unwrap();
    // windows of 10 time units zero-padded 4 times: bins 2π/40 apart, up to 4π
    assert!((d_omega - std::f64::consts::PI / 20.0).abs() < 1e-9);
    let windows = song["windows"].as_array().unwrap();
    for pair in windows.windows(2) {
        let dt = pair[1]["t"].as_f64().unwrap() - pair[0]["t"].as_f64().unwrap();
        assert!((dt - 1.0).abs() < 1e-6, "hop {dt}");
    }
    for win in windows {
        assert_eq!(win["power"].as_array().unwrap().len(), 81);
        let share = win["share"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&share), "{win}");
    }
    let last = windows.last().unwrap()["t"].as_f64().unwrap();
    let (st, later) = lab
        .req("GET", &format!("/api/song?since={last}"), None)
        .await;
    assert_eq!(st, 200);
    assert!(later["windows"]
        .as_array()
        .unwrap()
        .iter()
        .all(|w| w["t"].as_f64().unwrap() > last));
    let (st, _) = lab.req("GET", "/api/song?since=NaN", None).await;
    assert_eq!(st, 400);
    let (st, _) = lab.req("GET", "/api/song?until=3", None).await;
    assert_eq!(st, 400);
    lab.shutdown().await;
    let bytes = std::fs::read(&rrd).unwrap();
    common::rrd::assert_series_have_units(&bytes);
    let rows = common::rrd::entity_rows(&bytes).unwrap();
    // the fit drawn beside the ring is the fit the API reports: what it leaves of the ring
    // (rms of ring − fit over the ring's rms about its mean, on the recorded samples from the
    // fit's start) is the fit's own residual. The fit's residual is taken on every sample, the
    // recording keeps one in `ring_every / dt`: the two agree to a few hundredths, not exactly.
    let rings = common::rrd::bar_charts(&bytes, "/knock/ring").unwrap();
    let fits = common::rrd::bar_charts(&bytes, "/knock/fit").unwrap();
    if r["omega_ring"].is_number() {
        assert_eq!((rings.len(), fits.len()), (1, 1), "one ring, one fit");
        let (ring, fit) = (&rings[0], &fits[0]);
        assert!(
            !fit.is_empty() && fit.len() <= ring.len(),
            "{} {}",
            fit.len(),
            ring.len()
        );
        let tail = &ring[ring.len() - fit.len()..];
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        let left: f64 = tail.iter().zip(fit).map(|(a, b)| (a - b).powi(2)).sum();
        let whole: f64 = tail.iter().map(|a| (a - mean).powi(2)).sum();
        let ours = (left / whole).sqrt();
        let theirs = r["residual"].as_f64().unwrap();
        assert!(
            (ours - theirs).abs() <= 0.03 + 0.1 * theirs,
            "the recorded fit leaves {ours} of the ring, the fit says {theirs}"
        );
    }
    for e in [
        "/knock/ring",
        "/knock/spectrum",
        "/knock/omega_ring",
        "/knock/omega_af",
        "/knock/q",
    ] {
        assert_eq!(rows.get(e), Some(&1), "{e} in {rows:?}");
    }
    // the live spectrogram's windows are recorded, one row each, with their shares
    let windows = rows.get("/song/power").copied().unwrap_or(0);
    assert!(windows >= 3, "song/power rows in {rows:?}");
    assert_eq!(rows.get("/song/share"), Some(&windows), "{rows:?}");
    // and `recording info` reads the acoustics back: the seismogram, the windows, the knock
    let info = std::process::Command::new(env!("CARGO_BIN_EXE_fault-lab"))
        .args(["recording", "info", "--json"])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let info: Value = serde_json::from_slice(&info.stdout).unwrap();
    let a = &info["acoustics"];
    assert_eq!(a["song_windows"], json!(windows), "{a}");
    assert_eq!(
        a["seismogram_samples"],
        json!(rows["/seismogram/normal_forces"]),
        "{a}"
    );
    assert_eq!(a["knock_count"], 1, "{a}");
    assert_eq!(a["knocks"][0][1], json!(w / std::f64::consts::PI), "{a}");
    let median = a["song_share_median"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&median), "{a}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Show the mode: the lab computes the normal modes of a copy of its state beside the run and
/// hands back the mode a knock excites most, its shape on every grain. On a small prepared
/// fault restored into the lab it is the mode `fault-lab modes` finds for the same state file
/// — an independent path (the state read from the file, the CLI's own knock and solver call)
/// that must give the same ω to the last bit (both solve with one thread, so the same
/// operations in the same order) and the same shape up to its sign (an eigenvector's sign is
/// arbitrary; f32 in the lab's JSON: 1e-6 of the largest, which is 1). Bad bodies are refused
/// with the field named; one computation at a time; the phases are heard on the WebSocket;
/// a cancel ends it; the shape is in the recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mode_is_computed_beside_the_run_as_the_cli_computes_it() {
    let dir = std::env::temp_dir().join(format!("fault-lab-mode-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let state = common::small_fault(&dir);
    let rrd = dir.join("mode.rrd");
    let lab = Lab::start(Some(rrd.clone())).await;
    let (st, none) = lab.req("GET", "/api/mode", None).await;
    assert_eq!((st, none), (200, Value::Null));
    for (bad, field) in [
        (r#"{"which": "loudest"}"#, "loudest"),
        (r#"{"wich": "plate"}"#, "wich"),
        // a number where a name belongs: serde names the position (column 11, the value)
        (r#"{"which": 3}"#, "column 11"),
    ] {
        let (st, v) = lab.req("POST", "/api/mode", Some(bad)).await;
        assert_eq!(st, 400, "{bad}: {v}");
        assert!(v["error"].as_str().unwrap().contains(field), "{bad}: {v}");
    }
    let (st, _) = lab.req("DELETE", "/api/mode", None).await;
    assert_eq!(st, 409, "nothing to cancel");
    let bytes = std::fs::read(&state).unwrap();
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .body(bytes)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let mut ws = ws_connect(&lab).await;
    let (st, v) = lab.req("POST", "/api/mode", Some("{}")).await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(v["running"], true);
    let (st, _) = lab.req("POST", "/api/mode", Some("{}")).await;
    assert_eq!(st, 409, "one at a time");
    let mut status = Value::Null;
    assert!(
        wait_until(Duration::from_secs(300), async || {
            status = lab.req("GET", "/api/mode", None).await.1;
            status["running"] == false
        })
        .await,
        "{status}"
    );
    let r = status["result"].clone();
    assert!(r.is_object(), "{status}");
    assert_eq!(status["current_run"], true);
    let (mut phases, mut ended) = (Vec::new(), Value::Null);
    let deadline = Instant::now() + Duration::from_secs(30);
    while ended.is_null() && Instant::now() < deadline {
        let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(5), ws.next()).await else {
            break;
        };
        if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
            let e = ws_text(&t);
            match e["event"].as_str() {
                Some("mode_progress") => phases.push(e["phase"]["name"].clone()),
                Some("mode_ended") => ended = e["status"].clone(),
                _ => {}
            }
        }
    }
    drop(ws);
    assert!(
        phases.contains(&json!("solving")) && phases.last() == Some(&json!("projecting")),
        "{phases:?}"
    );
    assert_eq!(ended["result"]["mode"]["omega"], r["mode"]["omega"]);

    // the same state through the command line
    let out = dir.join("cli");
    let cli = std::process::Command::new(env!("CARGO_BIN_EXE_fault-lab"))
        .args(["modes", "--threads", "1", "--state"])
        .arg(&state)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        cli.status.success(),
        "{}",
        String::from_utf8_lossy(&cli.stderr)
    );
    let report: Value =
        serde_json::from_slice(&std::fs::read(out.join("modes.json")).unwrap()).unwrap();
    let shape: Value =
        serde_json::from_slice(&std::fs::read(out.join("mode.json")).unwrap()).unwrap();
    assert_eq!(
        r["mode"]["omega"], report["excited"]["omega"],
        "{}",
        r["mode"]
    );
    assert_eq!(r["mode"]["index"], report["excited"]["index"]);
    assert_eq!(r["t"], report["t"]);
    let n = shape["grains"].as_array().unwrap().len();
    let lab_shape: Vec<f64> = r["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(lab_shape.len(), 3 * n);
    assert_eq!(r["positions"].as_array().unwrap().len(), 3 * n);
    let cli_shape: Vec<f64> = shape["grains"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|g| g.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect();
    let sign = cli_shape
        .iter()
        .zip(&lab_shape)
        .map(|(a, b)| a * b)
        .sum::<f64>()
        .signum();
    let worst = cli_shape
        .iter()
        .zip(&lab_shape)
        .map(|(a, b)| (a - sign * b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "shapes differ by {worst}");
    // the shape is normalised: its largest translation (grains or plate) is 1
    let largest = lab_shape
        .chunks(3)
        .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
        .chain(std::iter::once(
            r["plate_shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap().powi(2))
                .sum::<f64>()
                .sqrt(),
        ))
        .fold(0.0, f64::max);
    assert!((largest - 1.0).abs() < 1e-6, "{largest}");
    // at the fault's band: above the ring floor 0.15π
    assert!(r["mode"]["omega"].as_f64().unwrap() > 0.15 * std::f64::consts::PI);

    // the plate mode is another choice; a cancel ends the computation, with "cancelled"
    let (st, v) = lab
        .req("POST", "/api/mode", Some(r#"{"which": "plate"}"#))
        .await;
    assert_eq!((st, v["id"].clone()), (202, json!(2)), "{v}");
    let (st, v) = lab.req("DELETE", "/api/mode", None).await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["cancelling"], true, "{v}");
    assert!(
        wait_until(Duration::from_secs(300), async || {
            status = lab.req("GET", "/api/mode", None).await.1;
            status["running"] == false
        })
        .await
    );
    assert_eq!(
        status["ended"],
        json!(fault_lab::lab::jobs::mode::MODE_CANCELLED)
    );
    assert!(status["result"].is_null(), "{status}");
    lab.shutdown().await;
    let bytes = std::fs::read(&rrd).unwrap();
    common::rrd::assert_series_have_units(&bytes);
    let rows = common::rrd::entity_rows(&bytes).unwrap();
    for e in ["/mode/shape", "/mode/omega", "/mode/q"] {
        assert_eq!(rows.get(e), Some(&1), "{e} in {rows:?}");
    }
    // `recording info` reads the mode back (ω/π, as logged), and the official tooling
    // takes the file
    let info = std::process::Command::new(env!("CARGO_BIN_EXE_fault-lab"))
        .args(["recording", "info", "--json"])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let info: Value = serde_json::from_slice(&info.stdout).unwrap();
    let omega = r["mode"]["omega"].as_f64().unwrap() / std::f64::consts::PI;
    assert_eq!(info["acoustics"]["mode_count"], 1, "{info}");
    assert_eq!(info["acoustics"]["modes"][0][1], json!(omega), "{info}");
    if common::prerequisite(
        "the rerun CLI of rerun-sdk 0.36.3 (scripts/test.sh installs it)",
        common::rerun_cli().is_some(),
    ) {
        let cli = common::rerun_cli().unwrap();
        let out = common::rerun_cmd(&cli, &dir)
            .args(["rrd", "verify"])
            .arg(&rrd)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "rerun rrd verify: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A new run (a reset, a preset, a restore) starts clean: the last resonance scan and the
/// latest spectrum are dropped, a replica still running on a copy of the old state never
/// becomes the new run's, and the history pages carry σ(t) from the run's start. A restored
/// snapshot is no longer its preset's shipped state (`preset` null) but keeps its model's
/// name (`preset_model`), which a state of another model does not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_run_drops_the_old_runs_results_and_names_its_model() {
    let lab = Lab::start(None).await;
    let st = lab.state().await;
    assert_eq!(st["preset"], "spec-default");
    assert_eq!(st["preset_model"], "spec-default");
    lab.req("POST", "/api/start", None).await;
    // σ(t) in the history: one point per published frame, within the samples' span
    assert!(
        wait_until(Duration::from_secs(30), async || {
            let (_, h) = lab.req("GET", "/api/history?since=0&max=20000", None).await;
            h["sigma"].as_array().is_some_and(|a| a.len() >= 5)
        })
        .await,
        "no σ(t) in the history"
    );
    let (_, h) = lab.req("GET", "/api/history?since=0&max=20000", None).await;
    let t0 = h["samples"][0]["t"].as_f64().unwrap();
    let sigma = h["sigma"].as_array().unwrap();
    let ts: Vec<f64> = sigma.iter().map(|p| p[0].as_f64().unwrap()).collect();
    assert!(ts.windows(2).all(|w| w[1] > w[0]), "σ(t) not in time order");
    assert!(ts[0] >= t0, "{} before the first sample {t0}", ts[0]);
    assert!(sigma
        .iter()
        .all(|p| p[1].as_f64().is_some_and(|s| s >= 0.0)));
    // a page of the first 3 samples carries only the σ points within their span
    let (_, page) = lab.req("GET", "/api/history?since=0&max=3", None).await;
    let end = page["samples"][2]["t"].as_f64().unwrap();
    assert!(page["sigma"]
        .as_array()
        .unwrap()
        .iter()
        .all(|p| p[0].as_f64().unwrap() <= end));

    // a finished small scan, a finished spectrum, and a long replica still running
    let (code, v) = lab
        .req(
            "POST",
            "/api/scan",
            Some(r#"{"states": 1, "omegas": 1, "omega_from": 1, "omega_to": 1, "forms": ["compressive"], "horizon": 20, "window": 2}"#),
        )
        .await;
    assert_eq!(code, 202, "{v}");
    assert!(
        wait_until(Duration::from_secs(120), async || !lab
            .req("GET", "/api/scan", None)
            .await
            .1["result"]
            .is_null())
        .await
    );
    let (code, v) = lab
        .req("POST", "/api/spectrum", Some(r#"{"window": 2.0}"#))
        .await;
    assert_eq!(code, 202, "{v}");
    assert!(
        wait_until(Duration::from_secs(60), async || lab
            .req("GET", "/api/spectrum/latest", None)
            .await
            .0
            == 200)
        .await
    );
    let (code, v) = lab
        .req("POST", "/api/spectrum", Some(r#"{"window": 40.0}"#))
        .await;
    assert_eq!(code, 202, "{v}");
    let snap = lab
        .http
        .get(format!("{}/api/snapshot", lab.base))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap()
        .to_vec();

    // a knock of this run, finished: of the current run until the reset
    let (code, v) = lab
        .req("POST", "/api/knock", Some(r#"{"horizon": 20}"#))
        .await;
    assert_eq!(code, 202, "{v}");
    assert!(
        wait_until(Duration::from_secs(120), async || lab
            .req("GET", "/api/knock", None)
            .await
            .1["running"]
            == json!(false))
        .await
    );
    assert_eq!(
        lab.req("GET", "/api/knock", None).await.1["current_run"],
        json!(true)
    );
    // a scan still running when the new run starts: its end is announced, not left to vanish
    use tokio_tungstenite::tungstenite::Message;
    let mut ws = ws_connect(&lab).await;
    let (code, v) = lab
        .req(
            "POST",
            "/api/scan",
            Some(r#"{"states": 3, "horizon": 200}"#),
        )
        .await;
    assert_eq!(code, 202, "{v}");

    // another preset: a new run
    let (code, s) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert_eq!(code, 200, "{s}");
    let mut dropped = Value::Null;
    let t_ws = Instant::now();
    while dropped.is_null() && t_ws.elapsed() < Duration::from_secs(20) {
        let Ok(Some(Ok(Message::Text(t)))) =
            tokio::time::timeout(Duration::from_secs(5), ws.next()).await
        else {
            continue;
        };
        let v = ws_text(&t);
        if v["event"] == "scan_ended" {
            dropped = v;
        }
    }
    assert_eq!(
        dropped["status"]["ended"],
        json!(fault_lab::lab::jobs::scan::SCAN_DROPPED),
        "{dropped}"
    );
    assert_eq!(
        lab.req("GET", "/api/knock", None).await.1["current_run"],
        json!(false)
    );
    assert_eq!(s["preset_model"], "light-plate");
    assert_eq!(lab.req("GET", "/api/scan", None).await.1, Value::Null);
    assert_eq!(lab.req("GET", "/api/spectrum/latest", None).await.0, 404);
    // the long replica of the old run was cancelled or, had it finished, dropped: the new
    // run has no spectrum after it would have reported back
    assert!(
        wait_until(Duration::from_secs(30), async || lab.state().await
            ["spectra_running"]
            == json!(0))
        .await
    );
    assert_eq!(lab.req("GET", "/api/spectrum/latest", None).await.0, 404);
    let (_, h) = lab.req("GET", "/api/history?since=0&max=20000", None).await;
    let t_new = h["samples"][0]["t"].as_f64().unwrap();
    assert!(h["sigma"]
        .as_array()
        .unwrap()
        .iter()
        .all(|p| p[0].as_f64().unwrap() >= t_new));

    // the spec-default snapshot restored: not the preset's shipped state, but its model
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .header("content-type", "application/octet-stream")
        .body(snap)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let s: Value = resp.json().await.unwrap();
    assert_eq!(s["preset"], Value::Null, "{s}");
    assert_eq!(s["preset_model"], "spec-default", "{s}");
    // a state of another model (μ changed) is of no preset's
    let (code, s) = lab
        .req(
            "POST",
            "/api/reset",
            Some(r#"{"preset": "light-plate", "config": {"contact": {"mu": 0.3}}}"#),
        )
        .await;
    assert_eq!(code, 200, "{s}");
    assert_eq!(s["preset_model"], Value::Null, "{s}");
    lab.shutdown().await;
}

/// The validator on schemas of known answer, so that a check that cannot fail would be seen.
#[test]
fn the_schema_check_refuses_what_it_should() {
    use common::schema;
    let doc = serde_json::json!({"components": {"schemas": {
        "P": {"type": "object", "required": ["t"], "properties": {"t": {"type": "number"}, "n": {"type": "integer", "minimum": 0}}},
        "E": {"oneOf": [
            {"type": "object", "required": ["event"], "properties": {"event": {"type": "string", "enum": ["a"]}}},
            {"type": "object", "required": ["event", "p"], "properties": {"event": {"type": "string", "enum": ["b"]}, "p": {"$ref": "#/components/schemas/P"}}}
        ]},
        "M": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/P"}]},
        "T": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    }}});
    let ok = |name: &str, v: Value| schema::check_component(&doc, name, &v);
    assert!(ok("P", serde_json::json!({"t": 1.5, "n": 2, "extra": true})).is_ok());
    assert!(ok("P", serde_json::json!({"n": 2})).is_err(), "required");
    assert!(ok("P", serde_json::json!({"t": "1"})).is_err(), "type");
    assert!(
        ok("P", serde_json::json!({"t": 1, "n": 1.5})).is_err(),
        "integer"
    );
    assert!(
        ok("P", serde_json::json!({"t": 1, "n": -1})).is_err(),
        "minimum"
    );
    assert!(ok("P", Value::Null).is_err(), "not nullable");
    assert!(ok("M", Value::Null).is_ok());
    assert!(ok("M", serde_json::json!({"t": null})).is_err());
    assert!(ok("E", serde_json::json!({"event": "b", "p": {"t": 0}})).is_ok());
    assert!(
        ok("E", serde_json::json!({"event": "b"})).is_err(),
        "b needs p"
    );
    assert!(
        ok("E", serde_json::json!({"event": "c"})).is_err(),
        "no such event"
    );
    assert!(ok("T", serde_json::json!([1, 2])).is_ok());
    assert!(ok("T", serde_json::json!([1, 2, 3])).is_err(), "maxItems");
    let pattern = serde_json::json!({"type": "string", "pattern": "^x$"});
    assert!(schema::check(&doc, &pattern, &serde_json::json!("x")).is_ok());
    assert!(
        schema::check(&doc, &pattern, &serde_json::json!("y")).is_err(),
        "pattern"
    );
    let dangling = serde_json::json!({"$ref": "#/components/schemas/Nowhere"});
    assert!(
        schema::check(&doc, &dangling, &serde_json::json!(1)).is_err(),
        "a reference to no component"
    );
}

/// Twin faults fork a stuck fault: asked while a slip is under way (the light plate's shipped
/// state is mid-failure: its plate slides from t = 200 to about 287) they are refused with a
/// 409 that says why and when to ask, and nothing starts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_faults_are_refused_mid_slip() {
    let lab = Lab::start(None).await;
    let (st, v) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert_eq!(st, 200, "{v}");
    let v_top = v["plate"]["v_top_x"].as_f64().unwrap().abs();
    let drive = v["config"]["drive_velocity"].as_f64().unwrap();
    assert!(
        v_top > 2.0 * drive,
        "the shipped light-plate state is not slipping: {v_top}"
    );
    let (st, e) = lab.req("POST", "/api/twins", Some("{}")).await;
    assert_eq!(st, 409, "{e}");
    let why = e["error"].as_str().unwrap_or_default();
    assert!(
        why.contains("slip is under way") && why.contains("stick phase"),
        "{why}"
    );
    let (st, status) = lab.req("GET", "/api/twins", None).await;
    assert_eq!((st, status), (200, Value::Null));
    lab.shutdown().await;
}
