//! The lab's HTTP server: REST under `/api`, the WebSocket `/api/ws`, the OpenAPI document
//! and the static browser UI. Handlers hold only channel ends to the worker
//! ([`crate::worker::WorkerHandle`]), never the simulation state.
//!
//! Every bad request is answered 4xx with `{"error": "..."}`; nothing here unwraps on a
//! request path.

pub mod openapi;
pub mod protocol;
mod ws;

use crate::analysis::spectrum::SpectrumOptions;
use crate::worker::{Command, CommandError, PerturbRequest, Reply, ResetRequest, WorkerHandle};
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use std::path::PathBuf;
use tower_http::services::ServeDir;

/// Largest accepted request body (a state file is ~0.2 MB) [bytes].
pub const BODY_LIMIT: usize = 16 * 1024 * 1024;

/// What the handlers share: channel ends to the worker and where the UI files are.
#[derive(Clone)]
pub struct AppState {
    /// The worker.
    pub worker: WorkerHandle,
    /// Becomes true when the server shuts down (WebSocket sessions then close).
    pub shutdown: tokio::sync::watch::Receiver<bool>,
}

/// An error response `{"error": "..."}` with a status.
pub struct ApiError(pub StatusCode, pub String);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        Self(
            StatusCode::from_u16(e.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR),
            e.error,
        )
    }
}

/// The directory of the browser UI shipped with the source tree.
pub fn default_static_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("static")
}

/// The router: REST, WebSocket, OpenAPI, static files from `static_dir`. WebSocket sessions
/// end when `shutdown` turns true.
pub fn app(
    worker: WorkerHandle,
    static_dir: PathBuf,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Router {
    let api = Router::new()
        .route("/state", get(get_state))
        .route("/start", post(post_start))
        .route("/pause", post(post_pause))
        .route("/reset", post(post_reset))
        .route("/perturb", post(post_perturb).delete(delete_perturb))
        .route("/snapshot", get(get_snapshot).post(post_snapshot))
        .route("/spectrum", post(post_spectrum))
        .route("/spectrum/latest", get(get_spectrum_latest))
        .route("/history", get(get_history))
        .route("/speed", post(post_speed))
        .route("/recording", get(get_recording))
        .route("/geometry", get(get_geometry))
        .route("/openapi.json", get(get_openapi))
        .route("/ws", get(ws::upgrade))
        .fallback(api_not_found);
    Router::new()
        .nest("/api", api)
        .fallback_service(ServeDir::new(static_dir).append_index_html_on_directories(true))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(AppState { worker, shutdown })
}

async fn api_not_found() -> ApiError {
    ApiError(
        StatusCode::NOT_FOUND,
        "no such API route (see /api/openapi.json)".into(),
    )
}

/// Parse an optional JSON body; an empty body is `T::default()`.
fn json_body<T: for<'de> Deserialize<'de> + Default>(body: &Bytes) -> Result<T, ApiError> {
    if body.iter().all(|b| b.is_ascii_whitespace()) {
        return Ok(T::default());
    }
    parse_json(body)
}

fn parse_json<T: for<'de> Deserialize<'de>>(body: &Bytes) -> Result<T, ApiError> {
    serde_json::from_slice(body)
        .map_err(|e| ApiError(StatusCode::BAD_REQUEST, format!("malformed JSON body: {e}")))
}

async fn state_reply(s: &AppState, c: Command) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::State(info) => Ok(Json(info).into_response()),
        other => Err(unexpected(other)),
    }
}

fn unexpected(r: Reply) -> ApiError {
    ApiError(
        StatusCode::INTERNAL_SERVER_ERROR,
        format!("unexpected worker reply {r:?}"),
    )
}

async fn get_state(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::State).await
}

async fn post_start(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::Start).await
}

async fn post_pause(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::Pause).await
}

async fn post_reset(State(s): State<AppState>, body: Bytes) -> Result<Response, ApiError> {
    let req: ResetRequest = json_body(&body)?;
    state_reply(&s, Command::Reset(Box::new(req))).await
}

async fn post_perturb(State(s): State<AppState>, body: Bytes) -> Result<Response, ApiError> {
    let req: PerturbRequest = parse_json(&body)?;
    state_reply(&s, Command::Perturb(req)).await
}

async fn delete_perturb(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::StopPerturb).await
}

async fn get_snapshot(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::Snapshot).await? {
        Reply::Snapshot(bytes) => Ok((
            [
                (header::CONTENT_TYPE, "application/octet-stream"),
                (
                    header::CONTENT_DISPOSITION,
                    "attachment; filename=\"fault-lab.flstate\"",
                ),
            ],
            bytes,
        )
            .into_response()),
        other => Err(unexpected(other)),
    }
}

async fn post_snapshot(State(s): State<AppState>, body: Bytes) -> Result<Response, ApiError> {
    if body.is_empty() {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "empty body: send a .flstate file".into(),
        ));
    }
    state_reply(&s, Command::Restore(body.to_vec())).await
}

async fn post_spectrum(State(s): State<AppState>, body: Bytes) -> Result<Response, ApiError> {
    let opts: SpectrumOptions = json_body(&body)?;
    match s.worker.ask(Command::Spectrum(opts)).await? {
        Reply::SpectrumStarted { id, t } => Ok((
            StatusCode::ACCEPTED,
            Json(serde_json::json!({ "id": id, "t": t, "window": opts.window })),
        )
            .into_response()),
        other => Err(unexpected(other)),
    }
}

async fn get_spectrum_latest(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::LatestSpectrum).await? {
        Reply::Spectrum(Some(sp)) => Ok(Json(sp).into_response()),
        Reply::Spectrum(None) => Err(ApiError(
            StatusCode::NOT_FOUND,
            "no spectrum yet: POST /api/spectrum".into(),
        )),
        other => Err(unexpected(other)),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HistoryQuery {
    #[serde(default)]
    since: usize,
    #[serde(default)]
    max: Option<usize>,
}

async fn get_history(
    State(s): State<AppState>,
    q: Result<Query<HistoryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError(StatusCode::BAD_REQUEST, format!("bad query: {e}")))?;
    let max = q.max.unwrap_or(20_000).min(200_000);
    match s
        .worker
        .ask(Command::History {
            since: q.since,
            max,
        })
        .await?
    {
        Reply::History { from, samples } => {
            Ok(Json(serde_json::json!({ "from": from, "samples": samples })).into_response())
        }
        other => Err(unexpected(other)),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpeedRequest {
    real_time_factor: Option<f64>,
}

async fn post_speed(State(s): State<AppState>, body: Bytes) -> Result<Response, ApiError> {
    let req: SpeedRequest = parse_json(&body)?;
    state_reply(&s, Command::Speed(req.real_time_factor)).await
}

async fn get_recording(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::FlushRecording).await? {
        Reply::Recording(Some(path)) => {
            let bytes = tokio::fs::read(&path).await.map_err(|e| {
                ApiError(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    format!("cannot read the recording: {e}"),
                )
            })?;
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("session.rrd")
                .to_string();
            Ok((
                [
                    (header::CONTENT_TYPE, "application/octet-stream".to_string()),
                    (
                        header::CONTENT_DISPOSITION,
                        format!("attachment; filename=\"{name}\""),
                    ),
                ],
                bytes,
            )
                .into_response())
        }
        Reply::Recording(None) => Err(ApiError(
            StatusCode::NOT_FOUND,
            "not recording: start the server with --record PATH".into(),
        )),
        other => Err(unexpected(other)),
    }
}

async fn get_geometry(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::Geometry).await? {
        Reply::Geometry(g) => Ok(Json(g).into_response()),
        other => Err(unexpected(other)),
    }
}

async fn get_openapi() -> Json<serde_json::Value> {
    Json(openapi::document())
}

/// Ctrl-C (SIGINT) or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {},
                    _ = term.recv() => {},
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Serve `app` for `worker` on a free loopback port in the background (tests, benchmarks).
/// Returns the address and the sender that, set to true, ends the WebSocket sessions.
pub async fn serve_on_free_port(
    worker: WorkerHandle,
    static_dir: PathBuf,
) -> std::io::Result<(std::net::SocketAddr, tokio::sync::watch::Sender<bool>)> {
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let router = app(worker, static_dir, stop_rx);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    tokio::spawn(async move {
        let _ = axum::serve(listener, router).await;
    });
    Ok((addr, stop))
}

/// Options of [`serve`].
pub struct ServeOptions {
    /// Address to bind (loopback unless told otherwise).
    pub host: String,
    /// Port (0: any free port).
    pub port: u16,
    /// UI files.
    pub static_dir: PathBuf,
}

/// Serve until Ctrl-C, then stop the worker (which finalises the recording) and return.
pub async fn serve(
    worker: WorkerHandle,
    join: std::thread::JoinHandle<()>,
    opts: ServeOptions,
) -> anyhow::Result<()> {
    let addr = format!("{}:{}", opts.host, opts.port);
    let listener = tokio::net::TcpListener::bind(&addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
    let local = listener.local_addr()?;
    println!("fault-lab serving on http://{local}/  (Ctrl-C to stop)");
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let router = app(worker.clone(), opts.static_dir, stop_rx);
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            shutdown_signal().await;
            eprintln!("shutting down…");
            let _ = stop_tx.send(true);
        })
        .await?;
    let _ = worker.ask(Command::Shutdown).await;
    drop(worker);
    tokio::task::spawn_blocking(move || join.join())
        .await
        .map_err(|e| anyhow::anyhow!("worker join: {e}"))?
        .map_err(|_| anyhow::anyhow!("the worker thread panicked"))?;
    eprintln!("stopped; recording (if any) finalised");
    Ok(())
}
