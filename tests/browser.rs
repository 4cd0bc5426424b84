//! End-to-end in a real headless Chromium (Debian `chromium` + `chromium-driver`), driven over
//! the W3C WebDriver protocol: load the page, press start, change amplitude and ω, see the
//! server's perturbation state follow and the plots move, no console errors, a screenshot.
//!
//! Without Chromium the test fails, unless `FAULT_LAB_ALLOW_SKIP=1` is set (then it says so
//! loudly and does not run).

mod common;
use common::lab::{wait_until, Lab};
use serde_json::{json, Value};
use std::process::{Command, Stdio};
use std::time::Duration;

const CHROMIUM: &str = "/usr/bin/chromium";
const DRIVER: &str = "/usr/bin/chromedriver";
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

struct Driver {
    child: common::child::Group,
    profile: std::path::PathBuf,
    base: String,
    session: String,
    http: reqwest::Client,
}

impl Drop for Driver {
    fn drop(&mut self) {
        // the driver runs in a process group of its own, with the browser it started: end
        // that group (the browser outlives its driver when a session is not closed), and
        // nothing else
        if !self.child.end() {
            eprintln!("chromedriver's process group outlived SIGKILL by 10 s");
        }
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

impl Driver {
    async fn start() -> Driver {
        let port = common::child::free_port();
        let child = common::child::Group::spawn(
            Command::new(DRIVER)
                .arg(format!("--port={port}"))
                .stdout(Stdio::null())
                .stderr(Stdio::null()),
        )
        .expect("chromedriver starts");
        let base = format!("http://127.0.0.1:{port}");
        let http = reqwest::Client::new();
        let profile = std::env::temp_dir().join(format!("fault-lab-chrome-{}", std::process::id()));
        let mut d = Driver {
            child,
            profile: profile.clone(),
            base,
            session: String::new(),
            http,
        };
        let ready = wait_until(Duration::from_secs(20), async || {
            d.http
                .get(format!("{}/status", d.base))
                .send()
                .await
                .is_ok_and(|r| r.status().is_success())
        })
        .await;
        assert!(ready, "chromedriver did not come up");
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                         "--disable-background-networking", "--disable-component-update", "--disable-sync",
                         "--disable-dev-shm-usage", "--window-size=1366,1000",
                         format!("--user-data-dir={}", profile.display())]
            },
            "goog:loggingPrefs": {"browser": "ALL"}
        }}});
        let v = d.call("POST", "/session", Some(caps)).await;
        d.session = v["sessionId"].as_str().expect("session id").to_string();
        d
    }

    async fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = if path == "/session" {
            format!("{}{}", self.base, path)
        } else {
            format!("{}/session/{}{}", self.base, self.session, path)
        };
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let mut r = self.http.request(m, url);
        if let Some(b) = body {
            r = r.json(&b);
        }
        let v: Value = r
            .send()
            .await
            .expect("webdriver")
            .json()
            .await
            .expect("webdriver json");
        v["value"].clone()
    }

    async fn js(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({"script": script, "args": []})),
        )
        .await
    }

    /// The text of the element with id `id` (None when there is no such element).
    async fn text(&self, id: &str) -> Option<String> {
        let script = format!("return document.getElementById('{id}')?.textContent");
        self.js(&script).await.as_str().map(str::to_owned)
    }

    async fn click(&self, css: &str) {
        let e = self
            .call(
                "POST",
                "/element",
                Some(json!({"using": "css selector", "value": css})),
            )
            .await;
        let id = e[ELEMENT]
            .as_str()
            .unwrap_or_else(|| panic!("no element {css}: {e}"))
            .to_string();
        let r = self
            .call("POST", &format!("/element/{id}/click"), Some(json!({})))
            .await;
        // a click the browser could not make (the element hidden, covered or disabled) is the
        // test's failure, not a silent no-op
        assert!(r.is_null(), "click on {css}: {r}");
    }
}

/// A screenshot of the page, kept in the target's scratch folder as `name`.
async fn screenshot(d: &Driver, name: &str) {
    let png = d.call("GET", "/screenshot", None).await;
    use base64::Engine;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(png.as_str().unwrap())
        .unwrap();
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&out, &bytes).unwrap();
    eprintln!("screenshot: {}", out.display());
    assert!(bytes.len() > 10_000 && bytes.starts_with(b"\x89PNG"));
}

/// The numbers of a JSON array a script returned (a test failure if it holds anything else).
fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("not a number in {v}")))
        .collect()
}

/// The page's counters now: frames received, milliseconds spent drawing the plots and
/// rendering the 3D view, the page's clock [ms].
async fn page_rate(d: &Driver) -> [f64; 4] {
    let v = d
        .js("const l = window.faultLab; return [l.frames, l.ms.plot, l.ms.render, performance.now()]")
        .await;
    let a: Vec<f64> = numbers(&v);
    [a[0], a[1], a[2], a[3]]
}

/// Frames received per second between two readings, and the milliseconds a second spent
/// drawing the plots (4 times a second) and rendering the 3D view.
fn rate_between(a: &[f64; 4], b: &[f64; 4]) -> String {
    let secs = ((b[3] - a[3]) / 1000.0).max(1e-3);
    format!(
        "{:.1} frames/s (plots {:.0} ms/s, render {:.0} ms/s, over {:.1} s)",
        (b[0] - a[0]) / secs,
        (b[1] - a[1]) / secs,
        (b[2] - a[2]) / secs,
        secs
    )
}

/// The guide's step `step` (from 1) opened on the page as it is, pictured as `name`, and the
/// guide closed again.
async fn guide_screenshot(d: &Driver, step: u64, name: &str) {
    d.click("#guide-open").await;
    // a guide closed mid-way opens where it was left
    for _ in 0..8 {
        if d.js("return window.faultLab.guide.step").await == json!(0) {
            break;
        }
        d.click("#guide-prev").await;
    }
    for _ in 1..step {
        d.click("#guide-next").await;
    }
    assert_eq!(
        d.js("return window.faultLab.guide").await,
        json!({"open": true, "step": step - 1})
    );
    screenshot(d, name).await;
    d.click("#guide-close").await;
    assert_eq!(
        d.js("return window.faultLab.guide.open").await,
        json!(false)
    );
}

/// Pause the lab in a stick phase (no slip of either class under way, the plate slower than
/// the drive): paused at once when it is stuck, else let run for half a second and tried
/// again, for at most two minutes. False when no stick phase came.
async fn pause_in_a_stick_phase(lab: &Lab) -> bool {
    let stuck = |st: &Value| {
        let v = st["plate"]["v_top_x"].as_f64().unwrap_or(1.0).abs();
        st["slip_in_progress_since"].is_null()
            && v < st["config"]["drive_velocity"].as_f64().unwrap_or(0.0)
    };
    for _ in 0..240 {
        let st = lab.req("POST", "/api/pause", None).await.1;
        if stuck(&st) {
            return true;
        }
        lab.req("POST", "/api/start", None).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    false
}

/// One browser at a time: two Chromiums and two labs on the machine's two cores starve each
/// other (a replica spectrum that takes 20 s alone then misses its 90 s).
static ONE_BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// One browser's turn: a lab, Chromium on its page, the first frame received (None when the
/// prerequisite is missing and skipping is allowed).
async fn open_the_page() -> Option<(tokio::sync::MutexGuard<'static, ()>, Lab, Driver)> {
    let one = ONE_BROWSER.lock().await;
    if !common::prerequisite(
        "/usr/bin/chromium or /usr/bin/chromedriver missing (apt-get install chromium chromium-driver)",
        std::path::Path::new(CHROMIUM).exists() && std::path::Path::new(DRIVER).exists(),
    ) {
        return None;
    }
    let lab = Lab::start(None).await;
    let d = Driver::start().await;
    d.call(
        "POST",
        "/url",
        Some(json!({"url": format!("{}/", lab.base)})),
    )
    .await;
    assert!(
        wait_until(Duration::from_secs(30), async || d
            .js("return !!(window.faultLab && window.faultLab.frames > 0)")
            .await
            == json!(true))
        .await,
        "the page never received a frame"
    );
    Some((one, lab, d))
}

/// No page errors and no console errors; then the browser session and the lab end.
async fn close_without_errors(d: Driver, lab: Lab) {
    let errors = d.js("return window.faultLab.errors").await;
    assert_eq!(errors, json!([]), "page errors: {errors}");
    let logs = d
        .call("POST", "/se/log", Some(json!({"type": "browser"})))
        .await;
    let severe: Vec<&Value> = logs
        .as_array()
        .map(|a| a.iter().filter(|e| e["level"] == "SEVERE").collect())
        .unwrap_or_default();
    assert!(severe.is_empty(), "console errors: {severe:?}");
    d.call("DELETE", "", None).await;
    lab.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_drives_the_lab() {
    let Some((_one, lab, d)) = open_the_page().await else {
        return;
    };
    // the preset selector shows the preset the lab runs, with what it shows
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("return document.getElementById('preset').value")
            .await
            == json!("spec-default"))
        .await
    );
    assert!(d
        .text("preset-summary")
        .await
        .is_some_and(|t| t.contains("SPEC")));
    let title = d.call("GET", "/title", None).await;
    assert!(title.as_str().unwrap_or("").contains("fault-lab"));

    // keep the simulation from starving the browser of the machine's two cores
    lab.req("POST", "/api/speed", Some(r#"{"real_time_factor": 20}"#))
        .await;
    // the speed set through the API shows in the page's selector (20 is not one of its entries)
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("return document.getElementById('speed').value")
            .await
            == json!("20"))
        .await,
        "the speed selector does not follow the server"
    );
    // start
    d.click("#start").await;
    assert!(
        wait_until(Duration::from_secs(10), async || lab.state().await
            ["running"]
            == json!(true))
        .await
    );
    let n0 = d
        .js("return window.faultLab.samples.t.length")
        .await
        .as_u64()
        .unwrap();
    let draws0 = d
        .js("return window.faultLab.plotDraws")
        .await
        .as_u64()
        .unwrap();

    // perturbation on, amplitude 10 %, ω = 2.5π: the server follows
    d.click("#perturb-on").await;
    d.js("const a = document.getElementById('amp'); a.value = 10; a.dispatchEvent(new Event('input'));
          const w = document.getElementById('omega'); w.value = 2.5; w.dispatchEvent(new Event('input'));")
        .await;
    let pi = std::f64::consts::PI;
    let followed = wait_until(Duration::from_secs(10), async || {
        let p = &lab.state().await["perturbation"];
        p["enabled"] == json!(true)
            && (p["amplitude"].as_f64().unwrap_or(0.0) - 0.10).abs() < 1e-9
            && (p["omega"].as_f64().unwrap_or(0.0) - 2.5 * pi).abs() < 1e-9
    })
    .await;
    assert!(
        followed,
        "server perturbation: {}",
        lab.state().await["perturbation"]
    );
    // "set ω to ω_AF": the slider jumps to the page's ω_AF (2 decimals, in π) and the server follows
    let page_waf: f64 = d.text("status-waf").await.unwrap().parse().unwrap();
    d.click("#omega-af").await;
    let slider: f64 = d
        .js("return document.getElementById('omega').value")
        .await
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    // the slider's step is 0.01π (a rounding of up to 0.005π), and ω_AF moves with Lz
    // between the frame the header showed and the one the click read (up to 0.01π in a slip,
    // where Lz changes by half a percent): 0.02π covers both
    assert!(
        (slider - page_waf).abs() < 0.02,
        "slider {slider} vs page ω_AF {page_waf}π"
    );
    let followed = wait_until(Duration::from_secs(10), async || {
        let w = lab.state().await["perturbation"]["omega"].as_f64().unwrap();
        (w - slider * pi).abs() < 1e-9
    })
    .await;
    assert!(
        followed,
        "ω did not follow the slider: {}",
        lab.state().await["perturbation"]
    );
    let waf_now = lab.state().await["omega_af"].as_f64().unwrap();
    assert!(
        (slider * pi - waf_now).abs() < 0.05 * pi,
        "set to {slider}π, ω_AF now {}π",
        waf_now / pi
    );
    // the page shows the server's state
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .text("pert-server")
            .await
            .is_some_and(|t| t.contains("A = 10.0")))
        .await
    );

    // the plots move: more samples, more redraws
    assert!(
        wait_until(Duration::from_secs(20), async || {
            let n = d
                .js("return window.faultLab.samples.t.length")
                .await
                .as_u64()
                .unwrap();
            let draws = d
                .js("return window.faultLab.plotDraws")
                .await
                .as_u64()
                .unwrap();
            n > n0 + 20 && draws > draws0 + 3
        })
        .await,
        "plots did not move"
    );
    // a spectrum from the button arrives and is drawn
    d.click("#spectrum-now").await;
    assert!(
        wait_until(Duration::from_secs(90), async || lab
            .req("GET", "/api/spectrum/latest", None)
            .await
            .0
            == 200)
        .await
    );
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .text("spectrum-status")
            .await
            .is_some_and(|t| t.contains("ω*")))
        .await
    );

    // the page's frame rate, a measurement printed for docs/performance.md (not asserted: a
    // test's timing says nothing on a loaded machine): 5 s without the spectra along the
    // run, then the time they take to fill the panel
    let quiet = page_rate(&d).await;
    tokio::time::sleep(Duration::from_secs(5)).await;
    let before = page_rate(&d).await;
    // spectra along the run: the switch turns them on at the server, and the panel of
    // Ĉ(t, ω_j) fills with the finished ones
    d.click("#along-on").await;
    // 30 s: the switch's request goes out from the page's event loop and the worker answers it
    // between steps, both on a 2-core machine shared with the other browser tests and their
    // labs; a failure says what the page and the server showed
    assert!(
        wait_until(Duration::from_secs(30), async || lab.state().await
            ["spectra_along_every"]
            == json!(5.0))
        .await,
        "the switch did not reach the server: checked {}, the page says {:?}, the server's \
         spectra_along_every {}",
        d.js("return document.getElementById('along-on').checked")
            .await,
        d.text("file-status").await,
        lab.state().await["spectra_along_every"]
    );
    assert!(
        wait_until(Duration::from_secs(90), async || d
            .js("const a = window.faultLab.along(); return a ? a.points.length : 0")
            .await
            .as_u64()
            .unwrap_or(0)
            >= 2)
        .await,
        "no spectra along the run on the page"
    );
    assert!(d
        .text("along-key")
        .await
        .is_some_and(|t| t.contains("ω_AF") && t.contains("j=28")));
    let along = page_rate(&d).await;
    eprintln!(
        "page frame rate: {} without the spectra along the run, {} with them",
        rate_between(&quiet, &before),
        rate_between(&before, &along)
    );
    // every tab in turn, the perturbation on and the spectra along the run still running:
    // the frame rate and the page's lag behind the lab, printed for docs/performance.md (not
    // asserted: timing on a loaded machine says nothing); the header's lag readout must be
    // there, finite and never negative
    let (st, _) = lab
        .req("POST", "/api/perturb", Some(r#"{"amplitude": 0.05}"#))
        .await;
    assert_eq!(st, 200);
    let mut per_tab = Vec::new();
    for tab in ["slip", "vib", "seis", "knock", "scan", "twins"] {
        d.click(&format!("#plot-tabs button[data-group='{tab}']"))
            .await;
        let a = page_rate(&d).await;
        tokio::time::sleep(Duration::from_secs(4)).await;
        let b = page_rate(&d).await;
        per_tab.push(format!("{tab} {}", rate_between(&a, &b)));
    }
    let mut lag: Vec<f64> = d
        .js("return window.faultLab.lag.filter((l) => l.running).map((l) => l.tu)")
        .await
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    assert!(
        lag.len() >= 5 && lag.iter().all(|l| l.is_finite() && *l >= 0.0),
        "the page's lag readings while running: {lag:?}"
    );
    let readout = d.text("status-lag").await.unwrap_or_default();
    assert!(
        readout.contains("behind") && readout.contains("t.u."),
        "the header's lag readout: {readout:?}"
    );
    lag.sort_by(f64::total_cmp);
    eprintln!(
        "page with every tab in turn (perturbed, spectra along the run on): {}; lag behind the lab over {} readings: median {:.2}, largest {:.2} time units",
        per_tab.join("; "),
        lag.len(),
        lag[lag.len() / 2],
        lag[lag.len() - 1]
    );
    let (st, _) = lab.req("DELETE", "/api/perturb", None).await;
    assert_eq!(st, 200);
    d.click("#plot-tabs button[data-group='vib']").await;
    screenshot(&d, "ui-fig1.png").await;
    d.click("#along-on").await;
    assert!(
        wait_until(Duration::from_secs(10), async || lab.state().await
            ["spectra_along_every"]
            .is_null())
        .await
    );

    // the recording link explains itself on a server without --record (no failed request)
    d.click("#recording-download").await;
    assert!(d
        .text("file-status")
        .await
        .is_some_and(|t| t.contains("not recording")));

    // a resonance scan from the page: small (1 state, 3 ω, horizon 4), its progress shown and
    // its curve drawn with ω_AF marked
    d.js("for (const [id, v] of [['scan-from', '1'], ['scan-to', '3'], ['scan-n', '3'], ['scan-states', '1'], ['scan-horizon', '4']]) document.getElementById(id).value = v; return 0")
        .await;
    // its tab shown (a tab picked in the last 10 s, as above, keeps a result from bringing
    // its own forward, and a panel draws only while shown)
    d.click("#plot-tabs button[data-group='scan']").await;
    d.click("#scan-start").await;
    // the wait ends when the result is drawn: its bound is for a machine also running the
    // suite's four other page tests (each a lab and a browser), where four copies have taken
    // more than 120 s
    assert!(
        wait_until(Duration::from_secs(300), async || d
            .js("const s = window.faultLab.scan(); return !!(s && s.result)")
            .await
            == json!(true))
        .await,
        "no scan result on the page: {:?}",
        d.text("scan-status").await
    );
    assert!(
        wait_until(Duration::from_secs(5), async || d
            .text("scan-key")
            .await
            .is_some_and(|t| t.contains("ω_AF") && t.contains("compressive")))
        .await,
        "the curve's key: {:?} (page errors {})",
        d.text("scan-key").await,
        d.js("return window.faultLab.errors").await
    );
    assert!(d
        .text("scan-status")
        .await
        .is_some_and(|t| t.contains("done (4 copies")));
    // the warning says when every copy was censored at the horizon (and only then), and the
    // second panel draws Δ⟨θ⟩ and the normal-stress gain with their scales
    let censored = d
        .js("const r = window.faultLab.scan().result; return r.reference.every((o) => o.censored) && r.points.every((p) => p.censored === r.reference.length)")
        .await;
    let key = d.text("scan-key").await.unwrap_or_default();
    assert_eq!(
        censored == json!(true),
        key.contains("every copy reached the horizon"),
        "censored: {censored}, key: {key}"
    );
    let response = d.text("scan-response-key").await.unwrap_or_default();
    assert!(
        response.contains("Δ⟨θ⟩") && response.contains("normal-stress gain (largest"),
        "the response panel's key: {response:?}"
    );

    // continue a recording from the page: a session recorded by another server (checkpoints
    // every time unit), uploaded with "at t = 202.5", becomes the lab's state at its checkpoint
    // at t = 202, paused
    let dir = std::env::temp_dir().join(format!("fault-lab-ui-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("shared.rrd");
    let (mut other, other_base) = common::child::spawn_server(&[
        "--record",
        rrd.to_str().unwrap(),
        "--running",
        "--checkpoint-every",
        "1",
    ]);
    let http = reqwest::Client::new();
    assert!(
        wait_until(Duration::from_secs(60), async || {
            let r = http.get(format!("{other_base}/api/state")).send().await;
            match r {
                Ok(r) => r.json::<Value>().await.ok().and_then(|v| v["t"].as_f64()) >= Some(204.0),
                Err(_) => false,
            }
        })
        .await
    );
    common::child::signal(&other, "-INT");
    assert!(common::child::wait_exit(&mut other, Duration::from_secs(30)).is_some());
    d.js("document.getElementById('resume-at').value = '202.5'; return 0")
        .await;
    let input = d
        .call(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": "#recording-upload"})),
        )
        .await;
    let id = input[ELEMENT]
        .as_str()
        .expect("the upload input")
        .to_string();
    d.call(
        "POST",
        &format!("/element/{id}/value"),
        Some(json!({"text": rrd.to_str().unwrap()})),
    )
    .await;
    assert!(
        wait_until(Duration::from_secs(30), async || d
            .text("file-status")
            .await
            .is_some_and(|t| t.contains("continuing shared.rrd")))
        .await,
        "the page did not report the continued recording: {:?}",
        d.text("file-status").await
    );
    let st = lab.state().await;
    assert_eq!(st["t"], json!(202.0), "{st}");
    assert_eq!(st["running"], json!(false));
    let _ = std::fs::remove_dir_all(&dir);

    screenshot(&d, "ui-e2e.png").await;

    // no console errors, no page errors
    close_without_errors(d, lab).await;
}

/// The fault's acoustics in the page: knock it and see the fitted ω_ring drawn beside Eq. (1)'s
/// ω_AF; one click perturbs at it or off it; the live seismogram and its spectrogram update
/// around the knock's ω_ring; the sound switch makes an audio graph only when asked and stops
/// it again. No page errors.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_knocks_the_fault_and_listens_to_it() {
    let Some((_one, lab, d)) = open_the_page().await else {
        return;
    };
    // no audio graph before the user asks for one
    assert_eq!(
        d.js("return window.faultLab.audio().state").await,
        json!("none")
    );
    lab.req("POST", "/api/speed", Some(r#"{"real_time_factor": 20}"#))
        .await;
    // the light plate, stuck most of the time: the page shows its shipped ω_ring until a knock
    // of this run measures one
    let (st, v) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert_eq!(st, 200, "{v}");
    let pi = std::f64::consts::PI;
    let shipped = format!("{:.3}π", v["omega_ring"].as_f64().unwrap() / pi);
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .text("status-wring")
            .await
            == Some(shipped.clone()))
        .await,
        "{:?} vs {shipped} (page errors {})",
        d.text("status-wring").await,
        d.js("return window.faultLab.errors").await
    );
    // before the run has failed three times the scan's horizon comes from the preset's failure
    // rate (3.6 per 1000: 1.5 × 278 → 417, capped at 200)
    let presets = lab.req("GET", "/api/presets", None).await.1;
    let rate = presets
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "light-plate")
        .unwrap()["failures_per_1000"]
        .as_f64()
        .unwrap();
    let from_rate = (1.5 * 1000.0 / rate).round().clamp(20.0, 200.0);
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("return Number(document.getElementById('scan-horizon').value)")
            .await
            .as_f64()
            == Some(from_rate))
        .await,
        "the horizon before three slips: {:?}, expected {from_rate}; {:?}",
        d.js("return document.getElementById('scan-horizon').value")
            .await,
        d.text("scan-horizon-note").await
    );
    d.click("#start").await;
    // knock in a stick phase, as the guide says: past the shipped state's first slide (it
    // slides from t = 200 to about 287) and with no slip under way
    assert!(
        wait_until(Duration::from_secs(240), async || {
            let st = lab.state().await;
            // the knock calls a state slipping from the plate's speed too (above 2 V)
            let v = st["plate"]["v_top_x"].as_f64().unwrap_or(1.0).abs();
            st["t"].as_f64().unwrap_or(0.0) > 295.0
                && st["slip_in_progress_since"].is_null()
                && v < 0.5 * st["config"]["drive_velocity"].as_f64().unwrap_or(0.0)
        })
        .await,
        "no stick phase after the first slide: {}",
        lab.state().await
    );
    d.click("#knock-start").await;
    assert!(
        wait_until(Duration::from_secs(150), async || d
            .js("const k = window.faultLab.knock(); return !!(k && k.result)")
            .await
            == json!(true))
        .await,
        "no knock result on the page: {:?}",
        d.text("knock-status").await
    );
    let knocked = lab.req("GET", "/api/knock", None).await.1["result"].clone();
    let knocked_ring = knocked["omega_ring"].as_f64().expect("the knock rang");
    assert!(
        d.text("knock-status").await.is_some_and(|t| t
            .contains(&format!("{:.3}π", knocked_ring / pi))
            && t.contains("Eq. (1) says")),
        "{:?}",
        d.text("knock-status").await
    );
    // only a clean ring replaces ω_ring, on the page as on the server: else the preset's
    // measured one stays, and the knock's text says why
    let clean = knocked["clean"] == json!(true);
    let omega_ring = if clean {
        knocked_ring
    } else {
        assert!(
            d.text("knock-status")
                .await
                .is_some_and(|t| t.contains("not a clean ring")),
            "{:?}",
            d.text("knock-status").await
        );
        lab.state().await["omega_ring"]
            .as_f64()
            .expect("the preset's measured ring")
    };
    let source = if clean { "knock" } else { "preset" };
    let shown = format!("{:.3}π", omega_ring / pi);
    assert_eq!(d.text("status-wring").await, Some(shown.clone()));
    // the ring's panels come forward in their tab and are drawn (the plots redraw 4 times a
    // second)
    assert!(
        wait_until(Duration::from_secs(5), async || d
            .text("knock-key")
            .await
            .is_some_and(|t| t.contains("plate-vz:0.01")))
        .await,
        "{:?}, tab {}",
        d.text("knock-key").await,
        d.js("return window.faultLab.group").await
    );
    // one click to ω_ring, one off it (ω_ring/2), on the slider the perturbation uses
    d.click("#omega-ring").await;
    let slider = || async {
        d.js("return Number(document.getElementById('omega').value)")
            .await
            .as_f64()
            .unwrap()
    };
    assert!((slider().await - omega_ring / pi).abs() < 0.006);
    d.click("#omega-off").await;
    assert!((slider().await - omega_ring / 2.0 / pi).abs() < 0.006);
    // the resonance scan's defaults centre on it: 0.4 … 2 ω_ring
    let from = d
        .js("return Number(document.getElementById('scan-from').value)")
        .await;
    assert!((from.as_f64().unwrap() - 0.4 * omega_ring / pi).abs() < 0.006);
    // "perturb at ω_ring" switches the perturbation on at it, on the server
    d.click("#knock-perturb").await;
    assert!(
        wait_until(Duration::from_secs(10), async || {
            let p = &lab.state().await["perturbation"];
            p["enabled"] == json!(true)
                && (p["omega"].as_f64().unwrap() - omega_ring).abs() < 0.006 * pi
        })
        .await,
        "the perturbation is not on at ω_ring"
    );
    // the seismogram and its spectrogram, around the knock's ω_ring, in their tab
    d.click("#plot-tabs button[data-group='seis']").await;
    assert!(
        wait_until(Duration::from_secs(120), async || d
            .js("const s = window.faultLab.song(); return !!(s && s.windows.length >= 3 && window.faultLab.seis.t.length > 1000)")
            .await
            == json!(true))
        .await,
        "no spectrogram on the page"
    );
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .text("sgram-key")
            .await
            .is_some_and(|t| t.contains(&shown) && t.contains(source)))
        .await,
        "{:?}",
        d.text("sgram-key").await
    );
    assert!(d
        .text("share-key")
        .await
        .is_some_and(|t| t.contains("median")));
    // the seismogram and the spectrogram go on with the run
    let newest = "const s = window.faultLab.seis, g = window.faultLab.song(); return [s.t[s.t.length - 1], g.windows[g.windows.length - 1].t]";
    let before = d.js(newest).await;
    assert!(
        wait_until(Duration::from_secs(30), async || {
            let now = d.js(newest).await;
            now[0].as_f64() > before[0].as_f64() && now[1].as_f64() > before[1].as_f64()
        })
        .await,
        "the seismogram or its spectrogram stopped at {before}"
    );
    // sound: the switch makes the graph and plays, the switch again stops it
    d.click("#sound-on").await;
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("const a = window.faultLab.audio(); return a.state === 'running' && a.playing && a.loops >= 1")
            .await
            == json!(true))
        .await,
        "{}",
        d.js("return window.faultLab.audio()").await
    );
    d.click("#sound-on").await;
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("const a = window.faultLab.audio(); return a.state === 'suspended' && !a.playing")
            .await
            == json!(true))
        .await,
        "{}",
        d.js("return window.faultLab.audio()").await
    );
    // the knock's own ring as sound, once, on request: the graph plays it and suspends again
    // when it ends (the live sound is off)
    d.click("#knock-hear").await;
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("const a = window.faultLab.audio(); return a.rings === 1 && a.state === 'suspended'")
            .await
            == json!(true))
        .await,
        "the ring was not played: {}",
        d.js("return window.faultLab.audio()").await
    );
    // a further knock, cancelled from the page: the panel says so and the last finished
    // knock's ω_ring stays the one shown. The longest knock (60 time units) takes a few
    // seconds of the job worker; on a loaded machine the page's click can come after it has
    // finished, so a knock that finished first is a draw of the race, not a failure, and
    // the next one is cancelled instead (at most four tries)
    d.js("document.getElementById('knock-horizon').value = '60'; return 0")
        .await;
    let mut cancelled = false;
    let mut finished = Vec::new();
    for knock in 2..6 {
        let shown_ring = d.text("status-wring").await;
        d.click("#knock-start").await;
        assert!(
            wait_until(Duration::from_secs(10), async || d
                .js("return !document.getElementById('knock-cancel').disabled")
                .await
                == json!(true))
            .await
        );
        d.click("#knock-cancel").await;
        let done = format!("knock {knock} at");
        assert!(
            wait_until(Duration::from_secs(30), async || d
                .text("knock-status")
                .await
                .is_some_and(|t| t.contains("cancel") || t.starts_with(&done)))
            .await,
            "{:?}",
            d.text("knock-status").await
        );
        let status = d.text("knock-status").await.unwrap_or_default();
        if status.contains("cancel") {
            assert_eq!(d.text("status-wring").await, shown_ring);
            cancelled = true;
            break;
        }
        finished.push(status);
    }
    assert!(cancelled, "no knock was cancelled: {finished:?}");
    // the scan's horizon follows the run's failures: 1.5 × the median time between failure
    // starts (the state's completed failures and the one under way), within 20–200; before
    // three failures it is the one from the preset's slip rate (the light plate's micro-slips
    // do not count)
    let expected = async || {
        let st = lab.state().await;
        let mut starts: Vec<f64> = st["failures"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["t_start"].as_f64().unwrap())
            .collect();
        starts.extend(st["failure_in_progress_since"].as_f64());
        let mut gaps: Vec<f64> = starts.windows(2).map(|w| w[1] - w[0]).collect();
        if gaps.len() < 2 {
            return Some(from_rate);
        }
        gaps.sort_by(f64::total_cmp);
        let n = gaps.len();
        let median = if n % 2 == 1 {
            gaps[n / 2]
        } else {
            0.5 * (gaps[n / 2 - 1] + gaps[n / 2])
        };
        Some((1.5 * median).round().clamp(20.0, 200.0))
    };
    let mut seen = (None, None);
    assert!(
        wait_until(Duration::from_secs(90), async || {
            let want = expected().await;
            let got = d
                .js("return Number(document.getElementById('scan-horizon').value)")
                .await
                .as_f64();
            seen = (want, got);
            want.is_some() && want == got
        })
        .await,
        "the scan's horizon (expected, shown): {seen:?}"
    );
    screenshot(&d, "ui-acoustics.png").await;
    // the teacher's guide: every step opens with its panels outlined, then closes
    d.click("#guide-open").await;
    let steps = d
        .js("return window.faultLab.guideSteps")
        .await
        .as_u64()
        .unwrap();
    assert_eq!(steps, 8, "the steps of docs/teaching.md");
    for k in 0..steps {
        let at = d.js("return window.faultLab.guide").await;
        assert_eq!(at, json!({"open": true, "step": k}));
        assert!(d
            .text("guide-title")
            .await
            .is_some_and(|t| t.starts_with(&format!("{}.", k + 1))));
        let outlined = d
            .js("return document.querySelectorAll('.guide-focus').length")
            .await;
        assert!(
            outlined.as_u64().unwrap() >= 1,
            "step {k}: nothing outlined"
        );
        // the tuning and the twins (steps 4 and 5) are pictured where the page has them:
        // the_page_meters_the_response_and_runs_twin_faults
        if ![3, 4].contains(&k) {
            screenshot(&d, &format!("guide-{}.png", k + 1)).await;
        }
        d.click("#guide-next").await;
    }
    assert_eq!(
        d.js("return window.faultLab.guide.open").await,
        json!(false)
    );
    assert_eq!(
        d.js("return document.querySelectorAll('.guide-focus').length")
            .await,
        json!(0)
    );
    // the guide's own page, linked from the overlay: docs/teaching.md rendered, every one of
    // its pictures loading
    let page = d
        .js("return (async () => {
            const a = document.getElementById('guide-page');
            const r = await fetch(a.href);
            const doc = new DOMParser().parseFromString(await r.text(), 'text/html');
            const srcs = [...doc.querySelectorAll('main img')]
                .map(i => new URL(i.getAttribute('src'), a.href).href);
            const widths = await Promise.all(srcs.map(s => new Promise(done => {
                const im = new Image();
                im.onload = () => done(im.naturalWidth);
                im.onerror = () => done(0);
                im.src = s;
            })));
            return {status: r.status, title: doc.title, steps: doc.querySelectorAll('main h2').length,
                    pictures: srcs.length, loaded: widths.filter(w => w > 0).length};
        })()")
        .await;
    assert_eq!(page["status"], 200, "{page}");
    assert!(
        page["title"]
            .as_str()
            .is_some_and(|t| t.contains("15-minute class")),
        "{page}"
    );
    assert!(page["pictures"].as_u64().unwrap_or(0) >= 8, "{page}");
    assert_eq!(
        page["loaded"], page["pictures"],
        "a picture of the guide did not load: {page}"
    );
    // a new run (another preset) leaves nothing of the old one in the knock panel and the
    // seismogram's captions
    d.click("#plot-tabs button[data-group='seis']").await;
    let (st, _) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "spec-default"}"#))
        .await;
    assert_eq!(st, 200);
    assert!(
        wait_until(Duration::from_secs(20), async || d
            .text("knock-status")
            .await
            .is_some_and(|t| t == "no knock of this run yet"))
        .await,
        "after a reset: {:?}",
        d.text("knock-status").await
    );
    // the caption is redrawn with the panel (the next animation frame), and a song page the
    // page asked for before the reset is dropped: within a few frames it names no knock
    // (a page of the old run taken in would keep the old ring there for good)
    assert!(
        wait_until(Duration::from_secs(5), async || !d
            .text("sgram-key")
            .await
            .unwrap_or_default()
            .contains("(knock)"))
        .await,
        "the spectrogram's caption keeps the old run's ring: {:?}",
        d.text("sgram-key").await
    );
    close_without_errors(d, lab).await;
}

/// See the mode: on a small fault restored into the lab, *Show the mode* computes the mode a
/// tap excites most and animates it on the grains — every grain drawn within the stated
/// exaggeration of the state's position, some grains visibly away from it, the drawing
/// changing from one instant to the next, the colour key switched to the amplitude's — and
/// pressing it again returns the run's view (the last frame's positions, exactly).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_shows_the_mode_and_returns_to_the_run() {
    let Some((_one, lab, d)) = open_the_page().await else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("fault-lab-browser-mode-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let state = common::small_fault(&dir);
    let resp = lab
        .http
        .post(format!("{}/api/snapshot", lab.base))
        .body(std::fs::read(&state).unwrap())
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    // the page takes the restored state (its geometry: 200 grains)
    assert!(
        wait_until(Duration::from_secs(20), async || d
            .js("return window.faultLab.drawn() && window.faultLab.drawn().length === 600")
            .await
            == json!(true))
        .await,
        "the page did not take the restored state"
    );
    d.click("#mode-toggle").await;
    assert!(
        wait_until(Duration::from_secs(120), async || d
            .js("return window.faultLab.mode().animating")
            .await
            == json!(true))
        .await,
        "no mode animated: {:?}",
        d.text("mode-status").await
    );
    let status = d.text("mode-status").await.unwrap_or_default();
    assert!(status.contains("ω =") && status.contains("tap"), "{status}");
    // and says whether it is the fault's ring: within 10 % of the page's ω_ring, or not
    let ring = d.js("return window.faultLab.ring()").await;
    let omega = d
        .js("return window.faultLab.mode().status.result.mode.omega")
        .await
        .as_f64()
        .unwrap();
    match ring.as_f64() {
        Some(w) if (omega / w - 1.0).abs() <= 0.1 => {
            assert!(status.contains("It is the fault's ring"), "{status}")
        }
        Some(_) => assert!(status.contains("It is not the fault's ring"), "{status}"),
        None => assert!(status.contains("Knock the fault to compare"), "{status}"),
    }
    let banner = d.text("mode-banner").await.unwrap_or_default();
    assert!(banner.contains("exaggerated to 0.3 d"), "{banner}");
    // the drawing: within the exaggeration of the state (0.3 d, f32 rounding aside), some
    // grain at least a tenth of it away at some instant, and moving
    let probe = "const r = window.faultLab.mode().status.result, p = window.faultLab.drawn(); \
        let worst = 0; for (let i = 0; i < p.length; i += 3) worst = Math.max(worst, Math.hypot(p[i] - r.positions[i], p[i+1] - r.positions[i+1], p[i+2] - r.positions[i+2])); \
        return [worst, p[0], p[1], p[2], window.faultLab.modeFrames];";
    let (mut widest, mut first, mut moved) = (0.0f64, None, false);
    for _ in 0..20 {
        let v = d.js(probe).await;
        let a: Vec<f64> = numbers(&v);
        assert!(a[0] <= 0.3 + 1e-5, "a grain drawn {} d away", a[0]);
        widest = widest.max(a[0]);
        let here = (a[1], a[2], a[3]);
        match first {
            None => first = Some(here),
            Some(f) if f != here => moved = true,
            _ => {}
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        widest > 0.03,
        "the largest displacement drawn was {widest} d"
    );
    assert!(moved, "the drawing did not move");
    assert_eq!(
        d.js("return [...document.querySelectorAll('.key-mode')].every((e) => !e.classList.contains('hidden'))")
            .await,
        json!(true)
    );
    d.js("window.scrollTo(0, 0); return true").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    screenshot(&d, "ui-mode.png").await;
    d.click("#mode-toggle").await;
    let back = "const f = window.faultLab.lastFrame(), p = window.faultLab.drawn(); \
        if (window.faultLab.mode().animating) return -1; \
        let worst = 0; for (let i = 0; i < p.length; i++) worst = Math.max(worst, Math.abs(p[i] - f.positions[i])); return worst;";
    assert!(
        wait_until(Duration::from_secs(10), async || d.js(back).await
            == json!(0))
        .await,
        "the run's view did not return: {}",
        d.js(back).await
    );
    assert_eq!(
        d.js("return [...document.querySelectorAll('.key-run')].every((e) => !e.classList.contains('hidden'))")
            .await,
        json!(true)
    );
    let _ = std::fs::remove_dir_all(&dir);
    close_without_errors(d, lab).await;
}

/// What the page is on a projector: at 1366×768 and 1024×700 no page scrollbar and a header
/// on one line; the plots in tabs; the classroom view (the fault large, x and μ_eff below it,
/// the main buttons on the view) driving the lab; the spring and the drive drawn and
/// following the plate; rattlers shown from the first frame (provisionally, said so); the
/// perturbation's on periods marked; and a new state (another preset) clearing the old run's
/// spectrum, here and in the server, so that a reload does not bring it back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_fits_a_projector_and_has_a_classroom_view() {
    let Some((_one, lab, d)) = open_the_page().await else {
        return;
    };
    // the paused start state: rattlers from its contacts at once, and the legend says so
    let rattlers = d
        .js("const f = window.faultLab.lastFrame(); return [f.header.classes_provisional, f.classes.reduce((a, b) => a + b, 0), f.n]")
        .await;
    assert_eq!(rattlers[0], json!(true), "{rattlers}");
    let (n_rattlers, n) = (rattlers[1].as_u64().unwrap(), rattlers[2].as_u64().unwrap());
    // a settled packing has a few loose grains, never most of them
    assert!(n_rattlers > 0 && n_rattlers < n / 4, "{rattlers}");
    assert!(d
        .text("class-note")
        .await
        .is_some_and(|t| t.contains("contacts now")));

    for (w, h) in [(1366, 768), (1024, 700)] {
        d.call(
            "POST",
            "/window/rect",
            Some(json!({"width": w, "height": h})),
        )
        .await;
        // the x plot's tab (the guide's walk at the wider size ends on another)
        d.click("#plot-tabs button[data-group='slip']").await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let fit = d
            .js("const e = document.documentElement, hd = document.querySelector('header'); \
                 return [innerWidth, innerHeight, e.scrollWidth, e.scrollHeight, hd.offsetHeight, \
                 document.getElementById('view-wrap').offsetHeight, document.getElementById('plot-x').clientHeight, \
                 document.getElementById('guide-open').getBoundingClientRect().right]")
            .await;
        let v: Vec<f64> = numbers(&fit);
        assert!(
            v[2] <= v[0] && v[3] <= v[1],
            "the page overflows its window at {w}×{h}: {fit}"
        );
        // one line of header (its buttons are about 30 px tall)
        assert!(v[4] < 48.0, "the header wraps at {w}×{h}: {fit}");
        assert!(v[5] > 0.4 * v[1], "the 3D view is small at {w}×{h}: {fit}");
        assert!(v[6] > 60.0, "the x plot is squeezed at {w}×{h}: {fit}");
        // the header's last button is on the screen, not cut by its overflow
        assert!(
            v[7] <= v[0],
            "the header's Guide button is cut at {w}×{h}: {fit}"
        );
        // and stays there when every status shows at once (a failure while perturbed, on a
        // page behind a busy lab): measured in the same script, before the page's next frame
        // puts its own status back
        let crowded = d
            .js("for (const id of ['status-failing', 'status-slipping', 'status-pert', 'status-lag']) \
                   document.getElementById(id).classList.remove('hidden'); \
                 document.getElementById('status-lag-tu').textContent = '12345.6 t.u. (99.9 s)'; \
                 const r = (id) => document.getElementById(id).getBoundingClientRect(); \
                 return [innerWidth, r('guide-open').right, r('classroom-toggle').left, \
                   r('status-conn').left, document.querySelector('header').offsetHeight]")
            .await;
        let c: Vec<f64> = numbers(&crowded);
        assert!(
            c[1] <= c[0] && c[2] >= 0.0 && c[3] >= 0.0 && c[4] < 48.0,
            "a crowded status pushes the header's buttons off at {w}×{h}: {crowded}"
        );
        screenshot(&d, &format!("ui-{w}x{h}.png")).await;
        // the guide's box leaves the plots its step outlines in view (it covers at most a
        // tenth of each), and the step's first control is on the screen
        d.click("#guide-open").await;
        let steps = d
            .js("return window.faultLab.guideSteps")
            .await
            .as_u64()
            .unwrap();
        assert_eq!(
            d.js("return window.faultLab.guide").await,
            json!({"open": true, "step": 0}),
            "the guide opens on its first step"
        );
        for k in 0..steps {
            let seen = d
                .js("const g = document.getElementById('guide').getBoundingClientRect(); \
                     const cover = (r) => { const ox = Math.min(g.right, r.right) - Math.max(g.left, r.left), \
                       oy = Math.min(g.bottom, r.bottom) - Math.max(g.top, r.top); \
                       return ox > 0 && oy > 0 ? ox * oy / (r.width * r.height) : 0; }; \
                     const first = document.getElementById(window.faultLab.guideFirst); \
                     const f = first ? first.getBoundingClientRect() : null; \
                     return { plots: [...document.querySelectorAll('#plots figure.guide-focus')] \
                       .map((e) => [e.querySelector('.plot, table') ? e.querySelector('.plot, table').id : e.id, cover(e.getBoundingClientRect())]), \
                       first_on_screen: !!f && f.top >= 0 && f.bottom <= innerHeight + 1 }")
                .await;
            for p in seen["plots"].as_array().unwrap() {
                assert!(
                    p[1].as_f64().unwrap() <= 0.1,
                    "{w}×{h}, guide step {}: the box covers {p}",
                    k + 1
                );
            }
            assert_eq!(
                seen["first_on_screen"],
                json!(true),
                "{w}×{h}, guide step {}: {seen}",
                k + 1
            );
            if k == 0 || k == 4 {
                screenshot(&d, &format!("guide-{w}x{h}-{}.png", k + 1)).await;
            }
            d.click("#guide-next").await;
        }
    }

    // the tabs: one group of plots at a time
    d.click("#plot-tabs button[data-group='knock']").await;
    let shown = "return [...document.querySelectorAll('#plots figure')].filter((f) => f.offsetParent !== null).map((f) => f.querySelector('.plot, table').id || f.id)";
    let knock = d.js(shown).await;
    assert_eq!(knock, json!(["plot-knock", "plot-knock-spec"]), "{knock}");
    d.click("#plot-tabs button[data-group='slip']").await;

    // the classroom view: the controls folded away, the fault large, x and μ_eff under it
    lab.req("POST", "/api/speed", Some(r#"{"real_time_factor": 20}"#))
        .await;
    d.click("#classroom-toggle").await;
    let room = d
        .js("return [document.getElementById('controls').offsetParent === null, \
             document.getElementById('view-wrap').offsetHeight / innerHeight, \
             document.getElementById('plot-x').offsetParent !== null, document.getElementById('plot-mu').offsetParent !== null, \
             document.getElementById('plot-p').offsetParent === null, document.getElementById('class-bar').offsetParent !== null, \
             document.getElementById('guide-open').getBoundingClientRect().right <= innerWidth]")
        .await;
    assert_eq!(room[0], json!(true), "{room}");
    assert_eq!(
        room[6],
        json!(true),
        "the header's Guide button is cut: {room}"
    );
    assert!(room[1].as_f64().unwrap() > 0.55, "{room}");
    for k in 2..6 {
        assert_eq!(room[k], json!(true), "{room}");
    }
    // its buttons drive the lab: start, the perturbation on
    d.click("#class-bar button[data-click='start']").await;
    assert!(
        wait_until(Duration::from_secs(10), async || lab
            .req("GET", "/api/state", None)
            .await
            .1["running"]
            == json!(true))
        .await,
        "the classroom view's start did not start the lab"
    );
    d.click("#class-perturb").await;
    assert!(
        wait_until(Duration::from_secs(10), async || lab
            .req("GET", "/api/state", None)
            .await
            .1["perturbation"]["enabled"]
            == json!(true))
        .await,
        "the classroom view's perturbation switch did nothing"
    );
    // its Knock shows the knock large on the 3D view, listening and then its answer
    d.click("#class-bar button[data-click='knock-start']").await;
    assert!(
        wait_until(Duration::from_secs(60), async || d
            .js("const e = document.getElementById('class-knock'); \
                 return e.offsetParent !== null && /knock \\d+ at t = /.test(e.textContent)")
            .await
            == json!(true))
        .await,
        "the classroom view does not show the knock: {:?}",
        d.text("class-knock").await
    );
    // the perturbation's on period is marked under x and μ_eff, from the pressure history
    assert!(
        wait_until(Duration::from_secs(30), async || d
            .js("return window.faultLab.perturbedSpans || 0")
            .await
            .as_u64()
            .unwrap_or(0)
            >= 1)
        .await,
        "no perturbed period marked"
    );
    // the spring runs from the post to the drive block, right of the box, as long as the
    // latest frame's stretch (tether − plate x) says: 3 d × stretch / its first stretch
    let lx = lab.req("GET", "/api/geometry", None).await.1["lx"]
        .as_f64()
        .unwrap();
    let mut lengths = Vec::new();
    for _ in 0..2 {
        let sp = d
            .js("const s = window.faultLab.spring(), p = window.faultLab.lastFrame().header.plate;                  return [s.from, s.to, p.tether_x - p.x_top, s.ref]")
            .await;
        let v: Vec<f64> = numbers(&sp);
        assert!(
            v[0] >= lx,
            "the spring starts inside the box: {sp}, lx {lx}"
        );
        let want = (3.0 * v[2] / v[3]).clamp(0.5, 12.0);
        // positions are float32 in the drawing
        assert!(
            ((v[1] - v[0] - 0.6) - want).abs() < 1e-3,
            "the spring's length {} is not its stretch's {want}: {sp}",
            v[1] - v[0] - 0.6
        );
        lengths.push(want);
        tokio::time::sleep(Duration::from_millis(1500)).await;
    }
    // the drive moves on while the plate sticks or slips: the stretch changes
    assert!(
        lengths[0] != lengths[1],
        "the spring did not follow the plate: {lengths:?}"
    );
    screenshot(&d, "ui-classroom.png").await;
    d.click("#class-perturb").await;
    d.click("#class-exit").await;
    assert_eq!(
        d.js("return document.getElementById('controls').offsetParent !== null")
            .await,
        json!(true)
    );

    // a replica spectrum of this run, then another preset: the spectrum is the old run's,
    // and neither the page nor the server keeps it
    d.click("#plot-tabs button[data-group='vib']").await;
    d.click("#spectrum-now").await;
    assert!(
        wait_until(Duration::from_secs(120), async || d
            .js("return !!window.faultLab.spectrum()")
            .await
            == json!(true))
        .await,
        "no spectrum arrived"
    );
    lab.req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert!(
        wait_until(Duration::from_secs(20), async || d
            .js("return window.faultLab.spectrum() === null && document.getElementById('preset').value === 'light-plate'")
            .await
            == json!(true))
        .await,
        "the old run's spectrum stayed in the page"
    );
    let (code, latest) = lab.req("GET", "/api/spectrum/latest", None).await;
    assert!(
        code == 404 || latest.is_null(),
        "the server kept the old run's spectrum: {code} {latest}"
    );
    let state = lab.req("GET", "/api/state", None).await.1;
    assert_eq!(state["preset_model"], json!("light-plate"), "{state}");
    close_without_errors(d, lab).await;
}

/// The response meter and the twin faults in the page, on the light plate: perturbed at its
/// ω_ring from the panel, the meter settles on a gain over whole periods with the unperturbed
/// floor beside it and puts the reading on its history; the seismogram's scale is fixed while
/// the perturbation is on; twin faults started from the "Shake it — or leave it?" panel show
/// the server's refusal of a bad horizon, then their progress, then the server's answer in
/// words (the advance, or the copy that did not fail named) with each copy's x and μ_eff
/// drawn; another preset clears the answer. No page errors.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_meters_the_response_and_runs_twin_faults() {
    let Some((_one, lab, d)) = open_the_page().await else {
        return;
    };
    lab.req("POST", "/api/speed", Some(r#"{"real_time_factor": 20}"#))
        .await;
    let (st, v) = lab
        .req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert_eq!(st, 200, "{v}");
    // the page knows the preset's ω_ring: the button to it is enabled
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("return document.getElementById('preset').value === 'light-plate' && !document.getElementById('omega-ring').disabled")
            .await
            == json!(true))
        .await,
        "the page did not take the light plate"
    );
    assert_eq!(
        d.text("meter-state").await.as_deref(),
        Some("perturbation off")
    );
    // a few time units unperturbed (the meter's floor), then the perturbation at ω_ring
    d.click("#start").await;
    let t0 = lab.state().await["t"].as_f64().unwrap();
    assert!(
        wait_until(Duration::from_secs(30), async || lab.state().await["t"]
            .as_f64()
            .unwrap()
            > t0 + 5.0)
        .await
    );
    d.click("#omega-ring").await;
    d.click("#perturb-on").await;
    let pi = std::f64::consts::PI;
    let ring = v["omega_ring"].as_f64().expect("the light plate's ω_ring");
    assert!(
        wait_until(Duration::from_secs(10), async || {
            let p = &lab.state().await["perturbation"];
            p["enabled"] == json!(true) && (p["omega"].as_f64().unwrap() - ring).abs() < 0.006 * pi
        })
        .await,
        "the perturbation is not on at ω_ring: {}",
        lab.state().await["perturbation"]
    );
    // the seismogram's scale is fixed while the perturbation is on, and says how
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .js("return document.getElementById('seis-fixed').checked")
            .await
            == json!(true))
        .await,
        "the seismogram's scale is not fixed: {:?}",
        d.text("seis-scale-key").await
    );
    // the meter: settling, then a gain over whole periods of the 10, with the floor
    let settled = "const m = window.faultLab.meter().reading; return !!(m && !m.settling && m.gain != null && m.periods >= 3)";
    assert!(
        wait_until(Duration::from_secs(120), async || d.js(settled).await
            == json!(true))
        .await,
        "the meter did not settle: {} ({:?})",
        d.js("return window.faultLab.meter().reading").await,
        d.text("meter-state").await
    );
    let reading = d.js("return window.faultLab.meter().reading").await;
    assert!(
        (reading["omega"].as_f64().unwrap() - ring).abs() < 0.006 * pi,
        "{reading}"
    );
    assert!(
        reading["gain"]
            .as_f64()
            .is_some_and(|g| g.is_finite() && g > 0.0),
        "{reading}"
    );
    assert!(
        wait_until(Duration::from_secs(10), async || {
            let state = d.text("meter-state").await.unwrap_or_default();
            let gain = d.text("meter-gain").await.unwrap_or_default();
            state.contains("of 10 periods") && state.contains("floor") && gain.contains('±')
        })
        .await,
        "the meter's text: {:?} {:?}",
        d.text("meter-state").await,
        d.text("meter-gain").await
    );
    // its history holds the reading at ω_ring (once its periods are clear of failures)
    assert!(
        wait_until(Duration::from_secs(120), async || d
            .js("return window.faultLab.meter().history.length")
            .await
            .as_u64()
            .unwrap_or(0)
            >= 1)
        .await,
        "no point on the meter's history: {:?}",
        d.text("meter-detail").await
    );
    // tuning ω across the resonance draws the curve: ω_ring/2 and ω_AF join ω_ring on the
    // meter's history (each once its reading has settled clear of failures), then back to
    // ω_ring for the twins; the guide's step 4 pictures it
    // each button sets the slider (to 0.01π) from what the page knows at the click: ω_ring
    // is fixed, ω_AF follows the layer's thickness, so the meter's points are compared with the
    // ω the page sent, and that ω with the value it was taken from when it was sent
    let mut sent = vec![lab.state().await["perturbation"]["omega"].as_f64().unwrap()];
    for (button, points) in [("#omega-off", 2), ("#omega-af", 3)] {
        let before = lab.state().await["perturbation"]["omega"].as_f64().unwrap();
        d.click(button).await;
        assert!(
            wait_until(Duration::from_secs(10), async || lab.state().await
                ["perturbation"]["omega"]
                .as_f64()
                .is_some_and(|w| (w - before).abs() > 1e-9))
            .await,
            "{button} did not change ω: {}",
            lab.state().await["perturbation"]
        );
        let state = lab.state().await;
        let omega = state["perturbation"]["omega"].as_f64().unwrap();
        // the slider's step is 0.01π, so the sent ω is within 0.005π of its source; ω_AF can
        // move by up to 0.01π between the frame the click read and this read when a failure
        // falls between them (Lz changes by half a percent): 0.02π covers both
        let source = if button == "#omega-off" {
            ring / 2.0
        } else {
            state["omega_af"].as_f64().unwrap()
        };
        assert!(
            (omega - source).abs() < 0.02 * pi,
            "{button} sent ω = {omega}, not {source}"
        );
        sent.push(omega);
        assert!(
            wait_until(Duration::from_secs(180), async || d
                .js("return window.faultLab.meter().history.length")
                .await
                .as_u64()
                .unwrap_or(0)
                >= points)
            .await,
            "after {button}, the meter's history: {} ({:?})",
            d.js("return window.faultLab.meter().history").await,
            d.text("meter-detail").await
        );
    }
    let omegas = d
        .js("return window.faultLab.meter().history.map((p) => p.omega)")
        .await;
    let omegas: Vec<f64> = omegas
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    // the meter reads at the perturbation's ω, which the worker holds as sent
    for want in sent {
        assert!(
            omegas.iter().any(|w| (w - want).abs() < 1e-6),
            "{want} not among the meter's points {omegas:?}"
        );
    }
    guide_screenshot(&d, 4, "guide-4.png").await;
    d.click("#omega-ring").await;
    // twin faults from the panel: a horizon out of bounds is the server's refusal, shown
    d.js("document.getElementById('twins-horizon').value = '5'; document.getElementById('twins-nulls').value = '1'; return 0")
        .await;
    d.click("#twins-start").await;
    assert!(
        wait_until(Duration::from_secs(10), async || d
            .text("twins-status")
            .await
            .is_some_and(|t| t.contains("horizon must be in")))
        .await,
        "{:?}",
        d.text("twins-status").await
    );
    // the refused request is the console's only error so far (reading the log empties it)
    let logs = d
        .call("POST", "/se/log", Some(json!({"type": "browser"})))
        .await;
    let severe: Vec<&Value> = logs
        .as_array()
        .map(|a| a.iter().filter(|e| e["level"] == "SEVERE").collect())
        .unwrap_or_default();
    assert!(
        severe.iter().all(|e| e["message"]
            .as_str()
            .is_some_and(|m| m.contains("/api/twins") && m.contains("400"))),
        "console errors: {severe:?}"
    );
    // then a short horizon, the live run paused in a stick phase (the copies have the core
    // it used; the twins fork a stuck fault): progress, then the answer in words with every
    // copy drawn
    assert!(
        pause_in_a_stick_phase(&lab).await,
        "no stick phase to fork the twins from: {}",
        lab.state().await
    );
    d.js("document.getElementById('twins-horizon').value = '150'; return 0")
        .await;
    d.click("#twins-start").await;
    assert!(
        wait_until(Duration::from_secs(20), async || d
            .text("twins-status")
            .await
            .is_some_and(
                |t| t.contains("following 3 copies") || t.contains("twin faults 1 (forked")
            ))
        .await,
        "{:?}",
        d.text("twins-status").await
    );
    d.click("#plot-tabs button[data-group='twins']").await;
    assert!(
        wait_until(Duration::from_secs(300), async || d
            .js("const t = window.faultLab.twins(); return !!(t && t.result && t.series.every((s) => s.t.length > 1))")
            .await
            == json!(true))
        .await,
        "no twins' result on the page: {:?}",
        d.text("twins-status").await
    );
    let result = lab.req("GET", "/api/twins", None).await.1["result"].clone();
    let text = result["text"]
        .as_str()
        .expect("the answer in words")
        .to_string();
    assert!(
        wait_until(Duration::from_secs(5), async || d
            .text("twins-status")
            .await
            .is_some_and(|t| t.contains(&text)))
        .await,
        "{:?} vs {text}",
        d.text("twins-status").await
    );
    // the answer is drawn at the panel's next redraw (4 a second)
    let answered = |t: &str| t.contains("advance");
    assert!(
        wait_until(Duration::from_secs(5), async || d
            .text("twins-result")
            .await
            .is_some_and(|t| answered(&t)))
        .await,
        "{:?}",
        d.text("twins-result").await
    );
    let answer = d.text("twins-result").await.unwrap_or_default();
    if result["advance"].is_null() {
        assert!(
            answer.contains("not measured") && answer.contains("censored"),
            "{answer}"
        );
    } else {
        assert!(answer.contains("advance (left alone − shaken)"), "{answer}");
    }
    assert!(
        wait_until(Duration::from_secs(5), async || {
            let x = d.js("return window.faultLab.plot('plot-twins-x')").await;
            let mu = d.js("return window.faultLab.plot('plot-twins-mu')").await;
            x["points"].as_u64().unwrap_or(0) > 2 && mu["points"] == x["points"]
        })
        .await,
        "the twins are not drawn: {}",
        d.js("return window.faultLab.plot('plot-twins-x')").await
    );
    screenshot(&d, "ui-twins.png").await;
    guide_screenshot(&d, 5, "guide-5.png").await;
    // another preset: the twins were of the earlier run, their answer goes
    lab.req("POST", "/api/reset", Some(r#"{"preset": "light-plate"}"#))
        .await;
    assert!(
        wait_until(Duration::from_secs(20), async || {
            let status = d.text("twins-status").await.unwrap_or_default();
            let answer = d.text("twins-result").await.unwrap_or_default();
            status.contains("earlier run") && !answer.contains(&text)
        })
        .await,
        "the earlier run's twins stayed: {:?} {:?}",
        d.text("twins-status").await,
        d.text("twins-result").await
    );
    close_without_errors(d, lab).await;
}
