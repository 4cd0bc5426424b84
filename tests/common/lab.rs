//! An in-process lab server on a free loopback port, for the server and browser tests.

use fault_lab::lab::worker::{self, Command, WorkerHandle, WorkerOptions};
use serde_json::Value;
use std::time::{Duration, Instant};

pub struct Lab {
    pub base: String,
    pub worker: WorkerHandle,
    stop: tokio::sync::watch::Sender<bool>,
    join: Option<std::thread::JoinHandle<()>>,
    pub http: reqwest::Client,
}

impl Lab {
    pub async fn start(record: Option<std::path::PathBuf>) -> Lab {
        let world = fault_lab::engine::io::shipped::default_world().expect("shipped state");
        Self::start_with(world, record).await
    }

    /// A lab on `world` (the shipped preset's name given to it all the same).
    pub async fn start_with(
        world: fault_lab::engine::World,
        record: Option<std::path::PathBuf>,
    ) -> Lab {
        let recorder =
            record.map(|p| fault_lab::lab::recorder::Recorder::create(&p).expect("recorder"));
        let (worker, join) = worker::spawn(
            world,
            WorkerOptions {
                threads: 1,
                start_running: false,
                recorder,
                preset: Some("spec-default".into()),
            },
        )
        .expect("worker");
        let (addr, stop) = fault_lab::lab::server::serve_on_free_port(
            worker.clone(),
            fault_lab::lab::server::default_static_dir(),
        )
        .await
        .expect("serve");
        Lab {
            base: format!("http://{addr}"),
            worker,
            stop,
            join: Some(join),
            http: reqwest::Client::new(),
        }
    }

    pub async fn req(&self, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
        let url = format!("{}{}", self.base, path);
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let mut r = self.http.request(m, url);
        if let Some(b) = body {
            r = r
                .header("content-type", "application/json")
                .body(b.to_string());
        }
        let resp = r.send().await.expect("request");
        let status = resp.status().as_u16();
        let json = resp
            .headers()
            .get("content-type")
            .is_some_and(|t| t.as_bytes().starts_with(b"application/json"));
        let text = resp.text().await.unwrap();
        let v = serde_json::from_str(&text).unwrap_or(Value::String(text));
        if json {
            conforms(method, path, status, &v);
        } else if status >= 400 && path.starts_with("/api") {
            panic!("{method} {path} answered {status} without the API's JSON error: {v}");
        }
        (status, v)
    }

    pub async fn state(&self) -> Value {
        let (s, v) = self.req("GET", "/api/state", None).await;
        assert_eq!(s, 200);
        v
    }

    pub async fn shutdown(mut self) {
        let _ = self.stop.send(true);
        let _ = self.worker.ask(Command::Shutdown).await;
        if let Some(j) = self.join.take() {
            tokio::task::spawn_blocking(move || j.join().unwrap())
                .await
                .unwrap();
        }
    }
}

/// A JSON answer of the lab matches the schema the OpenAPI document gives its operation and
/// status (`Error` for the statuses every request may have): every test's every request
/// checks the document against what the server really sends.
pub fn conforms(method: &str, path: &str, status: u16, v: &Value) {
    static DOC: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    let doc = DOC.get_or_init(fault_lab::lab::server::openapi::document);
    let route = path.split('?').next().unwrap_or(path);
    let op = &doc["paths"][route][method.to_lowercase()];
    let documented = &op["responses"][status.to_string()];
    let schema = &documented["content"]["application/json"]["schema"];
    if !schema.is_null() {
        if let Err(e) = super::schema::check(doc, schema, v) {
            panic!("{method} {path} {status} does not match its documented schema: {e}\n{v}");
        }
    } else if status >= 400 {
        // an error the document lists without a body, or one any request may get: {error}
        if let Err(e) = super::schema::check_component(doc, "Error", v) {
            panic!("{method} {path} {status}: not an error body: {e}\n{v}");
        }
    } else if !op.is_null() && documented.is_null() {
        panic!("{method} {path} answered {status}, which the document does not list: {v}");
    }
}

pub async fn wait_until(timeout: Duration, mut f: impl AsyncFnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if f().await {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    false
}
