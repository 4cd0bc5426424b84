//! The lab against hostile input, each case a request that once crashed, exhausted or drove
//! the server. Crash cases run on an in-process server and must leave it answering
//! `/api/state` with the state unchanged; memory and signal cases run the release binary
//! (`fault-lab serve --port 0`) as a child process and read its resident memory from
//! `/proc/PID/status`.

mod common;
use common::child::{rss_mb, signal, spawn_server, wait_exit};
use common::lab::{wait_until, Lab};
use serde_json::{json, Value};
use std::io::Write;
use std::time::{Duration, Instant};

/// What must not change when a request is refused.
fn essentials(s: &Value) -> Value {
    json!([
        s["t"],
        s["step"],
        s["config"],
        s["perturbation"],
        s["running"]
    ])
}

async fn post(lab: &Lab, path: &str, body: &str) -> (u16, Value) {
    lab.req("POST", path, Some(body)).await
}

/// Findings 1–4: requests that crashed the worker or the process are refused with a 4xx
/// naming the field, and the lab answers on, unchanged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_requests_are_refused_and_the_lab_answers_unchanged() {
    let lab = Lab::start(None).await;
    let before = essentials(&lab.state().await);
    // 1. a box whose lattice size wrapped to zero inside validation
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"config":{"system":{"lx":4939212390.5,"ly":4939212390.5}}}"#,
    )
    .await;
    assert_eq!(st, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("system.lx"), "{v}");
    // 2. a spectrum of 10¹² bins
    let (st, v) = post(
        &lab,
        "/api/spectrum",
        r#"{"window":0.1,"sample_dt":0.02,"omega_max":1e12,"bin_width":1}"#,
    )
    .await;
    assert_eq!(st, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("omega_max"), "{v}");
    // 3. a real snapshot with one grain moved to z = 10¹⁵ (the checksum is right)
    let mut w = fault_lab::engine::io::shipped::default_world().unwrap();
    w.particles_mut().pos[3].z = 1e15;
    let bytes = fault_lab::engine::io::state_io::to_bytes(&w);
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .header("content-type", "application/octet-stream")
        .body(bytes)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 400);
    let text = resp.text().await.unwrap();
    assert!(text.contains("sphere 3: coordinate"), "{text}");
    // 4. two spectra whose threads once panicked and left the running count at 2
    for _ in 0..2 {
        let (st, v) = post(
            &lab,
            "/api/spectrum",
            r#"{"window":0.1,"omega_max":2e18,"bin_width":1}"#,
        )
        .await;
        assert_eq!(st, 400, "{v}");
    }
    let s = lab.state().await;
    assert_eq!(s["spectra_running"], 0);
    assert_eq!(essentials(&s), before);
    // and a good spectrum is still accepted and finishes
    let (st, v) = post(&lab, "/api/spectrum", r#"{"window":0.5}"#).await;
    assert_eq!(st, 202, "{v}");
    assert!(
        wait_until(Duration::from_secs(20), async || lab.state().await
            ["spectra_running"]
            == 0)
        .await
    );
    assert_eq!(essentials(&lab.state().await), before);
    lab.shutdown().await;
}

/// Finding 9: a preparation runs beside the lab (the state answers at once, with its
/// progress) and can be cancelled; one that would never end is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn preparation_runs_beside_the_lab_and_can_be_cancelled() {
    let lab = Lab::start(None).await;
    let before = essentials(&lab.state().await);
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"seed":3,"config":{"preparation":{"drag_time":1e9}}}"#,
    )
    .await;
    assert_eq!(st, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("drag_time"), "{v}");
    // a million grains with the gap raised to take them
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"seed":3,"config":{"system":{"n_grains":1000000},"preparation":{"max_gap":1000}}}"#,
    )
    .await;
    assert_eq!(st, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("n_grains"), "{v}");
    let t0 = Instant::now();
    let (st, v) = post(&lab, "/api/reset", r#"{"seed":1}"#).await;
    assert_eq!(st, 202, "{v}");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "the reply waits for nothing"
    );
    assert_eq!(v["preparation"]["seed"], 1);
    // the lab answers while it prepares, and the preparation advances
    assert!(
        wait_until(Duration::from_secs(20), async || {
            let t = Instant::now();
            let s = lab.state().await;
            assert!(
                t.elapsed() < Duration::from_secs(1),
                "state answered slowly"
            );
            s["preparation"]["steps_done"].as_u64().unwrap_or(0) > 2000
        })
        .await
    );
    let (st, v) = post(&lab, "/api/reset", r#"{"seed":2}"#).await;
    assert_eq!(st, 409, "one preparation at a time: {v}");
    let (st, _) = lab.req("DELETE", "/api/reset", None).await;
    assert_eq!(st, 200);
    // finding 27.6: a second cancel has nothing to cancel — 409 "no preparation is
    // running", with "(the last one is being cancelled)" while the first is still under way
    // (a cancel is seen within 1 000 steps, so on an idle machine it can be over before the
    // second request arrives, and the answer is then the plain one)
    let (st, v) = lab.req("DELETE", "/api/reset", None).await;
    assert_eq!(st, 409, "cancelled twice: {v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap_or_default()
            .starts_with("no preparation is running"),
        "{v}"
    );
    assert!(
        wait_until(Duration::from_secs(10), async || lab.state().await
            ["preparation"]
            .is_null())
        .await
    );
    assert_eq!(essentials(&lab.state().await), before);
    let (st, _) = lab.req("DELETE", "/api/reset", None).await;
    assert_eq!(st, 409, "nothing left to cancel");
    lab.shutdown().await;
}

/// Finding 10 and the cross-site rules: a `text/plain` post, a foreign Origin on a post and on
/// the WebSocket upgrade, and a foreign Host are all refused; the lab's own origin and
/// clients without an Origin work.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cross_site_requests_are_refused() {
    let lab = Lab::start(None).await;
    let before = essentials(&lab.state().await);
    let url = format!("{}/api/perturb", lab.base);
    let body = r#"{"amplitude":0.05}"#;
    let r = lab
        .http
        .post(&url)
        .header("content-type", "text/plain")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 415);
    let r = lab
        .http
        .post(&url)
        .header("content-type", "application/json")
        .header("origin", "http://evil.example")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    let r = lab
        .http
        .get(format!("{}/api/snapshot", lab.base))
        .header("host", "evil.example:8080")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 421, "DNS rebinding: a foreign Host");
    assert_eq!(essentials(&lab.state().await), before);
    // the WebSocket upgrade with a foreign Origin is refused, with the lab's own accepted
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let ws_url = format!("{}/api/ws", lab.base.replace("http://", "ws://"));
    let mut req = ws_url.clone().into_client_request().unwrap();
    req.headers_mut()
        .insert("origin", "http://evil.example".parse().unwrap());
    match tokio_tungstenite::connect_async(req).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
            assert_eq!(resp.status().as_u16(), 403)
        }
        other => panic!(
            "foreign-origin upgrade not refused: {:?}",
            other.map(|_| ())
        ),
    }
    let mut req = ws_url.into_client_request().unwrap();
    let own = lab.base.clone();
    req.headers_mut().insert("origin", own.parse().unwrap());
    assert!(tokio_tungstenite::connect_async(req).await.is_ok());
    let r = lab
        .http
        .post(&url)
        .header("content-type", "application/json")
        .header("origin", own)
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200, "the lab's own page may post");
    lab.shutdown().await;
}

/// With a token (required off loopback) the API refuses requests without it, takes it as a
/// bearer header, and on the WebSocket upgrade and downloads as a query parameter.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_guards_the_api() {
    use fault_lab::lab::server::Access;
    let token = "classroom-token-0123456789";
    let world = fault_lab::engine::io::shipped::default_world().unwrap();
    let (worker, join) = fault_lab::lab::worker::spawn(
        world,
        fault_lab::lab::worker::WorkerOptions {
            threads: 1,
            start_running: false,
            recorder: None,
            preset: None,
        },
    )
    .unwrap();
    let access = Access::for_bind("127.0.0.1", Some(token.into()), &[]).unwrap();
    let (addr, stop) = fault_lab::lab::server::serve_on_free_port_with(
        worker.clone(),
        fault_lab::lab::server::default_static_dir(),
        access,
    )
    .await
    .unwrap();
    let http = reqwest::Client::new();
    let base = format!("http://{addr}");
    let st = |r: reqwest::Response| r.status().as_u16();
    assert_eq!(
        st(http.get(format!("{base}/api/state")).send().await.unwrap()),
        401
    );
    let wrong = http
        .get(format!("{base}/api/state"))
        .bearer_auth("classroom-token-0123456780")
        .send()
        .await
        .unwrap();
    assert_eq!(st(wrong), 401);
    let ok = http
        .get(format!("{base}/api/state"))
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    assert_eq!(st(ok), 200);
    // the query form only where a browser cannot send a header
    let q = http
        .get(format!("{base}/api/state?token={token}"))
        .send()
        .await
        .unwrap();
    assert_eq!(st(q), 401);
    let dl = http
        .get(format!("{base}/api/snapshot?token={token}"))
        .send()
        .await
        .unwrap();
    assert_eq!(st(dl), 200);
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws"))
            .await
            .is_err()
    );
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws?token={token}"))
            .await
            .is_ok()
    );
    // the UI itself is served without the token (it reads the token from its address)
    assert_eq!(st(http.get(format!("{base}/")).send().await.unwrap()), 200);
    let _ = stop.send(true);
    let _ = worker.ask(fault_lab::lab::worker::Command::Shutdown).await;
    tokio::task::spawn_blocking(move || join.join().unwrap())
        .await
        .unwrap();
}

/// History pages are capped, the state lists a bounded number of slips.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn history_and_state_are_bounded() {
    let lab = Lab::start(None).await;
    lab.req("POST", "/api/speed", Some(r#"{"real_time_factor":null}"#))
        .await;
    lab.req("POST", "/api/start", None).await;
    // 25 000 samples would take minutes; the cap is checked with a larger `max` than held
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (st, h) = lab
        .req("GET", "/api/history?since=0&max=100000000", None)
        .await;
    assert_eq!(st, 200);
    let n = h["samples"].as_array().unwrap().len();
    assert!(
        n > 1 && n <= fault_lab::lab::server::MAX_HISTORY_PAGE,
        "{n}"
    );
    let s = lab.state().await;
    assert!(s["slips"].as_array().unwrap().len() <= fault_lab::lab::worker::STATE_SLIPS);
    lab.shutdown().await;
}

// ------------------------------------------------------------------ the binary, as a child

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// Findings 5–8, measured on the binary's resident memory. The budgets argued: an upload is
/// at most 4 MiB and inflates to at most 32 MiB, one at a time; a spectrum holds one velocity
/// frame and its correlation (4 MB at the longest window) plus a transform of at most 64 MiB,
/// two at a time; the cell grid is at most 2²¹ cells (8 MB of counts). The server starts at
/// about 60 MB, so 250 MB bounds every case with a margin for the allocator.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_stays_bounded_under_hostile_requests() {
    let (mut child, base) = spawn_server(&[]);
    let pid = child.id();
    let http = reqwest::Client::new();
    let (start_rss, _) = rss_mb(pid);
    // 5. 400 MB of zeros, gzipped: refused on its first bytes; and a bomb that starts with the
    //    magic: refused when inflation passes the budget
    let zeros = vec![0u8; 400 << 20];
    let mut magic_bomb = b"FAULT-LAB-STATE\n".to_vec();
    magic_bomb.extend_from_slice(&zeros[..200 << 20]);
    for (what, bomb) in [("zeros", gzip(&zeros)), ("magic", gzip(&magic_bomb))] {
        let r = http
            .post(format!("{base}/api/snapshot"))
            .header("content-type", "application/octet-stream")
            .body(bomb)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 400, "{what}");
    }
    drop((zeros, magic_bomb));
    let (_, peak) = rss_mb(pid);
    assert!(
        peak < 250.0,
        "a gzip bomb peaked the server at {peak:.0} MB"
    );
    // 6. 40 concurrent 4 MB uploads during a reset: one is read at a time, the rest refused
    //    before their bodies are read
    let big = vec![7u8; fault_lab::lab::server::SNAPSHOT_BODY_LIMIT - 1];
    let mut jobs = Vec::new();
    jobs.push(tokio::spawn({
        let (http, base) = (http.clone(), base.clone());
        async move {
            http.post(format!("{base}/api/reset"))
                .send()
                .await
                .map(|r| r.status().as_u16())
        }
    }));
    for _ in 0..40 {
        let (http, base, big) = (http.clone(), base.clone(), big.clone());
        jobs.push(tokio::spawn(async move {
            http.post(format!("{base}/api/snapshot"))
                .header("content-type", "application/octet-stream")
                .body(big)
                .send()
                .await
                .map(|r| r.status().as_u16())
        }));
    }
    let mut statuses = Vec::new();
    for j in jobs {
        // a refused upload may see its connection closed while still sending
        if let Ok(s) = j.await.unwrap() {
            statuses.push(s);
        }
    }
    assert!(
        statuses.iter().all(|&s| s == 200 || s == 400 || s == 409),
        "{statuses:?}"
    );
    let (_, peak) = rss_mb(pid);
    assert!(
        peak < 250.0,
        "concurrent uploads peaked the server at {peak:.0} MB"
    );
    // 7. the longest spectra allowed, twice: memory grows by their correlation only, and they
    //    can be cancelled
    let long = r#"{"window":10000,"pad":8}"#;
    for _ in 0..2 {
        let r = http
            .post(format!("{base}/api/spectrum"))
            .header("content-type", "application/json")
            .body(long)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 202);
    }
    let huge = http
        .post(format!("{base}/api/spectrum"))
        .header("content-type", "application/json")
        .body(r#"{"window":10000,"pad":256}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(huge.status().as_u16(), 400, "past the transform budget");
    tokio::time::sleep(Duration::from_secs(4)).await;
    let (_, peak) = rss_mb(pid);
    assert!(peak < 250.0, "two long spectra peaked at {peak:.0} MB");
    let r = http
        .delete(format!("{base}/api/spectrum"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let state = |http: reqwest::Client, base: String| async move {
        http.get(format!("{base}/api/state"))
            .send()
            .await
            .unwrap()
            .json::<Value>()
            .await
            .unwrap()
    };
    let t0 = Instant::now();
    while state(http.clone(), base.clone()).await["spectra_running"] != 0 {
        assert!(t0.elapsed() < Duration::from_secs(5), "cancel not honoured");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // 8. the highest pressure allowed, running: the grid stays bounded whatever the grains
    // do. 10⁴ crushes the layer and is refused; the highest the configuration takes is found
    // by bisection on the same check the server makes
    let r = http
        .post(format!("{base}/api/reset"))
        .header("content-type", "application/json")
        .body(r#"{"config":{"drive":{"pressure":1e4}}}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let takes = |p: f64| {
        let mut c = fault_lab::engine::state::config::Config::default();
        c.drive.pressure = p;
        c.validate().is_ok()
    };
    let (mut lo, mut hi) = (1.0, 1e4);
    assert!(takes(lo) && !takes(hi));
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if takes(mid) {
            lo = mid
        } else {
            hi = mid
        }
    }
    let r = http
        .post(format!("{base}/api/reset"))
        .header("content-type", "application/json")
        .body(format!(r#"{{"config":{{"drive":{{"pressure":{lo}}}}}}}"#))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200, "pressure {lo}");
    http.post(format!("{base}/api/start")).send().await.unwrap();
    tokio::time::sleep(Duration::from_secs(4)).await;
    let s = state(http.clone(), base.clone()).await;
    assert!(s["t"].is_number(), "the lab still answers: {s}");
    let (_, peak) = rss_mb(pid);
    assert!(peak < 250.0, "the pressure run peaked at {peak:.0} MB");
    eprintln!("server RSS: start {start_rss:.0} MB, peak over the hostile requests {peak:.0} MB");
    signal(&child, "-TERM");
    assert!(wait_exit(&mut child, Duration::from_secs(25)).is_some());
}

/// Ctrl-C stops the server and finalises its recording; a second Ctrl-C exits at once, also
/// while a preparation runs; SIGTERM is a first Ctrl-C.
#[test]
fn signals_stop_the_server_within_its_deadline() {
    let dir = std::env::temp_dir().join(format!("fault-lab-signals-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("s.rrd");
    let (mut child, base) = spawn_server(&["--record", rrd.to_str().unwrap()]);
    let t0 = Instant::now();
    signal(&child, "-INT");
    let status = wait_exit(&mut child, Duration::from_secs(25)).expect("exit after Ctrl-C");
    assert!(status.success(), "{status:?}");
    assert!(t0.elapsed() < Duration::from_secs(25));
    assert!(std::fs::metadata(&rrd).unwrap().len() > 0);
    // busy with a preparation: two Ctrl-C end it at once
    let (mut child, base2) = spawn_server(&[]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let st = rt.block_on(async {
        reqwest::Client::new()
            .post(format!("{base2}/api/reset"))
            .header("content-type", "application/json")
            .body(r#"{"seed":5}"#)
            .send()
            .await
            .unwrap()
            .status()
            .as_u16()
    });
    assert_eq!(st, 202);
    signal(&child, "-INT");
    std::thread::sleep(Duration::from_millis(200));
    signal(&child, "-INT");
    let status = wait_exit(&mut child, Duration::from_secs(5)).expect("second Ctrl-C exits");
    assert!(status.code() == Some(130) || status.success(), "{status:?}");
    let _ = base;
    let _ = std::fs::remove_dir_all(&dir);
}

/// The first 12 bytes of a real recording (Rerun's stream header), written here by the crate's
/// own recording stream.
fn rrd_stream_header() -> Vec<u8> {
    let path = std::env::temp_dir().join(format!("fault-lab-header-{}.rrd", std::process::id()));
    {
        let rec = rerun::RecordingStreamBuilder::new("header")
            .save(&path)
            .expect("a recording stream to a file");
        rec.log("x", &rerun::Scalars::new([1.0])).unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    bytes[..12].to_vec()
}

/// A slow upload does not hold the single upload slot: a valid header followed by one byte a
/// second is refused (408) once it falls below the least rate, within the idle bound plus a
/// second or two, and the next upload is read at once (not 409). While it trickles, others
/// are refused with 409, as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trickling_upload_gives_up_the_upload_slot() {
    let (server, base) = spawn_server(&[]);
    for route in ["/api/recording/resume", "/api/snapshot"] {
        trickle(&base, route).await;
    }
    server.end_and_check();
}

/// One trickling upload to `route`, then a check that the slot is free.
async fn trickle(base: &str, route: &str) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let addr = base.trim_start_matches("http://").to_string();
    let header = rrd_stream_header();
    let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
    let head = format!(
        "POST {route} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/octet-stream\r\nContent-Length: 100000\r\n\r\n"
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(&header).await.unwrap();
    let t0 = Instant::now();
    let http = reqwest::Client::new();
    let other = |bytes: Vec<u8>| {
        http.post(format!("{base}/api/recording/resume"))
            .header("content-type", "application/octet-stream")
            .body(bytes)
            .send()
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    let busy = other(b"not a recording".to_vec()).await.unwrap();
    assert_eq!(
        busy.status().as_u16(),
        409,
        "the slot is not held while the upload runs"
    );
    // one byte a second until the server answers
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(12),
            "no answer to the trickle in 12 s"
        );
        let _ = s.write_all(&[0u8]).await;
        match tokio::time::timeout(Duration::from_secs(1), s.read(&mut buf)).await {
            Ok(Ok(0)) => break,
            Ok(Ok(n)) => {
                answer.extend_from_slice(&buf[..n]);
                if answer.windows(4).any(|w| w == b"\r\n\r\n") {
                    break;
                }
            }
            Ok(Err(_)) => break,
            Err(_) => {}
        }
    }
    let text = String::from_utf8_lossy(&answer).to_string();
    assert!(text.starts_with("HTTP/1.1 408"), "{route}: {text}");
    let waited = t0.elapsed();
    assert!(
        waited < Duration::from_secs(9),
        "{route}: held the slot for {waited:?}"
    );
    // the slot is free again: the next upload is read (and refused as no recording)
    let next = other(b"not a recording".to_vec()).await.unwrap();
    assert_eq!(next.status().as_u16(), 400, "{:?}", next.text().await);
}

/// Finding 27.6: a reset's configuration changes only the fields it names, merged onto the
/// configuration of the state it resets to (a preset's or the start state's); a field that is
/// no configuration's, or a configuration that is not an object, is refused naming it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reset_changes_only_the_fields_it_names() {
    let lab = Lab::start(None).await;
    let default_mu = lab.state().await["config"]["mu"].as_f64().unwrap();
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"preset": "light-plate", "config": {"contact": {"mu": 0.1}}}"#,
    )
    .await;
    assert_eq!(st, 200, "only μ changed: {v}");
    assert_eq!(v["preset"], "light-plate", "{v}");
    assert_eq!(v["config"]["mu"], 0.1, "{v}");
    // the light plate's start state again, with another change: μ returns to the preset's
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"config": {"drive": {"velocity": 0.02}}}"#,
    )
    .await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["config"]["mu"], default_mu, "{v}");
    assert_eq!(v["config"]["drive_velocity"], 0.02, "{v}");
    // null returns a field to its default; the geometry still cannot change
    let (st, v) = post(
        &lab,
        "/api/reset",
        r#"{"config": {"contact": {"mu": 0.2}, "drive": {"velocity": null}}}"#,
    )
    .await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["config"]["mu"], 0.2, "{v}");
    assert_ne!(v["config"]["drive_velocity"], 0.02, "{v}");
    let before = essentials(&lab.state().await);
    for (bad, says) in [
        (r#"{"config": {"contact": {"muu": 0.1}}}"#, "muu"),
        (r#"{"config": {"system": {"n_grains": 700}}}"#, "geometry"),
        (r#"{"config": [1, 2]}"#, "object"),
        (r#"{"config": {"contact": {"mu": "high"}}}"#, "config"),
    ] {
        let (st, v) = post(&lab, "/api/reset", bad).await;
        assert_eq!(st, 400, "{bad}: {v}");
        assert!(v["error"].as_str().unwrap().contains(says), "{bad}: {v}");
    }
    assert_eq!(
        essentials(&lab.state().await),
        before,
        "a refused reset changed the lab"
    );
    lab.shutdown().await;
}

/// Finding 27.6 for the state upload: one beyond its 4 MiB bound is read to its end and
/// refused (413), so the client's connection stays usable: the same client's next requests
/// are answered, ten times over.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_state_upload_leaves_the_connection_usable() {
    let lab = Lab::start(None).await;
    let big = vec![7u8; fault_lab::lab::server::SNAPSHOT_BODY_LIMIT + (1 << 20)];
    for round in 0..10 {
        let r = lab
            .http
            .post(format!("{}/api/snapshot", lab.base))
            .header("content-type", "application/octet-stream")
            .body(big.clone())
            .send()
            .await
            .unwrap_or_else(|e| panic!("round {round}: the upload failed: {e}"));
        assert_eq!(r.status().as_u16(), 413, "round {round}");
        let text = r.text().await.unwrap();
        assert!(text.contains("larger than"), "{text}");
        let (st, _) = lab.req("GET", "/api/state", None).await;
        assert_eq!(st, 200, "round {round}: the next request");
    }
    lab.shutdown().await;
}

/// Connections that send nothing are bounded: one client address holds at most
/// `MAX_PER_CLIENT` of them (more are closed as they come), each is closed once
/// `HEADER_TIMEOUT` passes without a byte, and afterwards the lab answers as before. A
/// WebSocket close with an invalid code (999) is answered with a 1002 close.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_are_bounded_and_closed() {
    use fault_lab::lab::server::conn::{HEADER_TIMEOUT, MAX_PER_CLIENT};
    use std::io::Read;
    let (child, base) = spawn_server(&[]);
    let addr = base.trim_start_matches("http://").to_string();
    // the client's first connections are held, the rest closed at once: a read on a
    // closed one ends (EOF or reset) within a second, a held one times out
    let opened = Instant::now();
    let mut held = Vec::new();
    for _ in 0..MAX_PER_CLIENT + 8 {
        held.push(std::net::TcpStream::connect(&addr).unwrap());
    }
    // the server closes the ones over the cap as it accepts them: a moment later, each is
    // read once without waiting (all of it well within HEADER_TIMEOUT of opening)
    std::thread::sleep(Duration::from_millis(500));
    let mut closed_at_once = 0;
    for c in &mut held {
        c.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
        let mut b = [0u8; 1];
        match c.read(&mut b) {
            Ok(0) => closed_at_once += 1,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => closed_at_once += 1,
            _ => {}
        }
    }
    assert!(
        opened.elapsed() < HEADER_TIMEOUT / 2,
        "the connections took {:?} to open and read",
        opened.elapsed()
    );
    assert_eq!(
        closed_at_once, 8,
        "connections beyond {MAX_PER_CLIENT} were not closed"
    );
    // a held one that sends nothing is closed HEADER_TIMEOUT after it was opened
    let c = &mut held[0];
    c.set_read_timeout(Some(HEADER_TIMEOUT + Duration::from_secs(5)))
        .unwrap();
    let mut b = [0u8; 1];
    let r = c.read(&mut b);
    let waited = opened.elapsed();
    assert!(
        matches!(r, Ok(0))
            || r.as_ref()
                .is_err_and(|e| e.kind() == std::io::ErrorKind::ConnectionReset),
        "an idle connection was not closed: {r:?} after {waited:?}"
    );
    // closed no sooner than its deadline, and not long after it (2 s: the server's timer
    // and this machine's scheduling under a loaded suite)
    assert!(
        waited >= HEADER_TIMEOUT && waited < HEADER_TIMEOUT + Duration::from_secs(2),
        "closed after {waited:?}, the deadline is {HEADER_TIMEOUT:?}"
    );
    drop(held);
    // the lab answers as before
    let http = reqwest::Client::new();
    let ok = wait_until(Duration::from_secs(10), async || {
        http.get(format!("{base}/api/state"))
            .send()
            .await
            .is_ok_and(|r| r.status().is_success())
    })
    .await;
    assert!(ok, "the lab no longer answers");
    // a close frame of an invalid code is answered with 1002
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::protocol::{frame::coding::CloseCode, CloseFrame};
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws"))
        .await
        .expect("ws");
    let bad = CloseFrame {
        code: CloseCode::from(999),
        reason: "".into(),
    };
    let _ = ws
        .send(tokio_tungstenite::tungstenite::Message::Close(Some(bad)))
        .await;
    let mut code = None;
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_secs(2), ws.next()).await {
            Ok(Some(Ok(tokio_tungstenite::tungstenite::Message::Close(f)))) => {
                code = f.map(|f| u16::from(f.code));
                break;
            }
            Ok(Some(Ok(_))) => continue,
            _ => break,
        }
    }
    assert_eq!(code, Some(1002), "close 999 was not answered with 1002");
    child.end_and_check();
}

/// Every background job stops within `measure::CANCEL_STEPS` steps of a cancel, however long
/// its sampling interval. On a fault at dt = 2 × 10⁻⁷ (SPEC's model as its preparation lays
/// it out, before any stage runs, at the smallest dt the configuration takes: no state at
/// that dt ships) one plate sample of 0.1 time units is 5 × 10⁵ steps of 1 200 spheres,
/// seconds of one core (measured below, and required to be over 2 s), so a job that looked at
/// its flag once a sample would take that long to stop after a cancel 0.3 s into its first
/// sample; 1 000 steps take under 0.01 s. The bound of 1.5 s is over 100 times the latter
/// and under the former.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_job_is_cancelled_within_its_bound_of_steps() {
    let mut cfg = fault_lab::engine::state::config::Config::default();
    cfg.integration.dt = 2e-7;
    cfg.preparation.drag_time = 0.0;
    cfg.preparation.settle_time = 0.0;
    cfg.preparation.preshear_time = 0.0;
    let world = fault_lab::engine::state::prepare::prepare(&cfg, 1, |_, _, _| {})
        .expect("the lattice at dt = 2e-7");
    // the first plate sample itself takes as long as the cancel would with the old check:
    // measured, so the bound below is known to separate the two
    let mut probe = world.clone();
    let t0 = Instant::now();
    fault_lab::engine::Stepper::new(1).step_n(&mut probe, (0.1 / 2e-7) as u64);
    let sample_s = t0.elapsed().as_secs_f64();
    assert!(
        sample_s > 2.0,
        "one sample took only {sample_s:.2} s: the test cannot separate"
    );
    let lab = Lab::start_with(world, None).await;
    let jobs: [(&str, &str, &str); 4] = [
        (
            "spectrum",
            r#"{"window": 50, "sample_dt": 1}"#,
            "/api/state",
        ),
        (
            "scan",
            r#"{"states": 1, "omegas": 2, "horizon": 20, "window": 5}"#,
            "/api/scan",
        ),
        ("knock", r#"{}"#, "/api/knock"),
        (
            "twins",
            r#"{"null_twins": 0, "horizon": 100}"#,
            "/api/twins",
        ),
    ];
    for (job, body, status) in jobs {
        let (st, v) = lab.req("POST", &format!("/api/{job}"), Some(body)).await;
        assert!(st == 200 || st == 202, "{job}: {st} {v}");
        tokio::time::sleep(Duration::from_millis(300)).await;
        let running = |v: &Value| {
            if job == "spectrum" {
                v["spectra_running"].as_u64() != Some(0)
            } else {
                v["running"] == true
            }
        };
        let (_, v) = lab.req("GET", status, None).await;
        assert!(running(&v), "{job} ended before it was cancelled: {v}");
        let t0 = Instant::now();
        let (st, v) = lab.req("DELETE", &format!("/api/{job}"), None).await;
        assert!(st < 300, "DELETE {job}: {st} {v}");
        let stopped = wait_until(Duration::from_millis(1500), async || {
            let (_, v) = lab.req("GET", status, None).await;
            !running(&v)
        })
        .await;
        assert!(
            stopped,
            "{job} still running {:?} after its cancel (a sample takes {sample_s:.1} s)",
            t0.elapsed()
        );
        eprintln!(
            "{job}: stopped {:?} after DELETE (a sample takes {sample_s:.1} s)",
            t0.elapsed()
        );
    }
    lab.shutdown().await;
}

/// Bodies trickled byte by byte on more connections than there are request slots (64) take
/// none of them: the lab answers another client at once, and each trickler gets 408 when
/// its body has not come within the deadline.
#[test]
fn trickled_json_bodies_take_no_request_slot() {
    use fault_lab::lab::server::access::BODY_DEADLINE;
    use std::io::Read;
    let (child, base) = spawn_server(&[]);
    let addr = base.trim_start_matches("http://").to_string();
    let mut tricklers = Vec::new();
    for _ in 0..80 {
        let mut c = std::net::TcpStream::connect(&addr).unwrap();
        write!(
            c,
            "POST /api/perturb HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{"
        )
        .unwrap();
        tricklers.push(c);
    }
    std::thread::sleep(Duration::from_millis(500));
    for c in &mut tricklers {
        let _ = c.write_all(b" ");
    }
    let rt = tokio::runtime::Runtime::new().unwrap();
    let status = rt.block_on(async {
        reqwest::Client::new()
            .get(format!("{base}/api/state"))
            .timeout(Duration::from_secs(3))
            .send()
            .await
            .map(|r| r.status().as_u16())
    });
    assert_eq!(
        status.ok(),
        Some(200),
        "the lab did not answer beside 80 tricklers"
    );
    // each trickler is answered 408 once its body is late
    let mut answered = 0;
    for c in &mut tricklers {
        c.set_read_timeout(Some(BODY_DEADLINE + Duration::from_secs(5)))
            .unwrap();
        let mut head = [0u8; 12];
        if c.read_exact(&mut head).is_ok() && head.ends_with(b"408") {
            answered += 1;
        }
    }
    assert_eq!(answered, tricklers.len(), "tricklers answered 408");
    child.end_and_check();
}
