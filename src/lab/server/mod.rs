//! The lab's HTTP server: REST under `/api`, the WebSocket `/api/ws`, the OpenAPI document
//! and the static browser UI. Handlers hold only channel ends to the worker
//! ([`crate::lab::worker::WorkerHandle`]), never the simulation state.
//!
//! Every bad request is answered 4xx with `{"error": "..."}`; nothing here unwraps on a
//! request path. What a request may cost is bounded before it is paid (see [`access`]): the
//! body size per route, one state upload at a time, a limit on requests in flight and a
//! deadline for each; who may ask is checked first (Host, Origin, token).

pub mod access;
pub mod conn;
pub mod guide;
pub mod openapi;
pub mod protocol;
pub mod ws;

use crate::lab::api::{CommandError, ErrorKind, PerturbRequest, ResetRequest};
use crate::lab::worker::{Command, Reply, WorkerHandle};
use crate::measure::spectrum::SpectrumOptions;
pub use access::Access;
use axum::body::{Body, Bytes};
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tower_http::services::ServeDir;
use tower_layer::Layer;
use utoipa_axum::{router::OpenApiRouter, routes};

/// Largest JSON request body [bytes] (the largest real one, a reset with a full
/// configuration, is about 3 KB).
pub(crate) const BODY_LIMIT: usize = 64 * 1024;
/// Largest state upload [bytes]: the shipped state of 1 300 spheres is 0.2 MB; 4 MiB holds
/// about 25 000 spheres. Larger states load through the command line (`serve --state`).
pub const SNAPSHOT_BODY_LIMIT: usize = 4 * 1024 * 1024;
/// Largest recording upload to continue from [bytes] (decoded as it arrives, never held
/// whole; larger recordings continue through `serve --from-recording`).
pub const RECORDING_UPLOAD_LIMIT: u64 = 2 << 30;
/// Requests handled at once; more are answered 503 at once rather than queued.
pub(crate) const MAX_REQUESTS_IN_FLIGHT: usize = 64;
/// Deadline of one request, body included (a download streams past it) [s].
pub(crate) const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// Largest page of `GET /api/history` [samples] (about 3 MB of JSON).
pub const MAX_HISTORY_PAGE: usize = 20_000;
/// How long shutdown waits for open connections, and then for the worker [s].
pub(crate) const SHUTDOWN_DEADLINE: Duration = Duration::from_secs(10);

/// What the handlers share: channel ends to the worker, who may ask, and the budgets.
#[derive(Clone)]
pub(crate) struct AppState {
    /// The worker.
    pub worker: WorkerHandle,
    /// Becomes true when the server shuts down (WebSocket sessions then close).
    pub shutdown: tokio::sync::watch::Receiver<bool>,
    /// Hosts, origins and token accepted.
    pub access: Arc<Access>,
    /// One state upload at a time (a permit is taken before the body is read).
    restores: Arc<tokio::sync::Semaphore>,
    /// Requests in flight.
    in_flight: Arc<tokio::sync::Semaphore>,
    /// WebSocket sessions open ([`ws::MAX_WS_SESSIONS`]).
    ws_sessions: Arc<tokio::sync::Semaphore>,
}

/// An error response `{"error": "..."}` with a status.
pub(crate) struct ApiError(pub StatusCode, pub String);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(crate::lab::api::ErrorBody { error: self.1 })).into_response()
    }
}

/// The HTTP status of a worker error.
pub(crate) fn status_of(kind: ErrorKind) -> StatusCode {
    match kind {
        ErrorKind::BadInput => StatusCode::BAD_REQUEST,
        ErrorKind::Conflict => StatusCode::CONFLICT,
        ErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        ErrorKind::Stopped => StatusCode::SERVICE_UNAVAILABLE,
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        Self(status_of(e.kind), e.error)
    }
}

/// The directory of the browser UI shipped with the source tree.
pub fn default_static_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("static")
}

/// The router: REST, WebSocket, OpenAPI, static files from `static_dir`, behind the access
/// check and the budgets. WebSocket sessions end when `shutdown` turns true.
pub(crate) fn app(
    worker: WorkerHandle,
    static_dir: PathBuf,
    shutdown: tokio::sync::watch::Receiver<bool>,
    access: Access,
) -> Router {
    let state = AppState {
        worker,
        shutdown,
        access: Arc::new(access),
        restores: Arc::new(tokio::sync::Semaphore::new(1)),
        in_flight: Arc::new(tokio::sync::Semaphore::new(MAX_REQUESTS_IN_FLIGHT)),
        ws_sessions: Arc::new(tokio::sync::Semaphore::new(ws::MAX_WS_SESSIONS)),
    };
    let (api, _) = api_routes()
        .fallback(api_not_found)
        .layer(tower_http::timeout::TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            REQUEST_TIMEOUT,
        ))
        .split_for_parts();
    let (guide, _) = guide_routes().split_for_parts();
    let lab = Router::new()
        .nest("/api", api)
        .merge(guide)
        .fallback_service(ServeDir::new(static_dir).append_index_html_on_directories(true))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            access::guard,
        ))
        .with_state(state);
    // outside the whole router, where axum has added a 405's Allow header
    Router::new().fallback_service(axum::middleware::from_fn(json_errors).layer(lab))
}

/// The API's routes, each with its description (`#[utoipa::path]` on its handler): one list
/// makes both the router and the document's operations, so neither can name a route the
/// other lacks.
pub(crate) fn api_routes() -> OpenApiRouter<AppState> {
    let (schemas, paths, snapshot): utoipa_axum::router::UtoipaMethodRouter<AppState> =
        routes!(get_snapshot, post_snapshot);
    let snapshot = (
        schemas,
        paths,
        snapshot.layer(DefaultBodyLimit::max(SNAPSHOT_BODY_LIMIT)),
    );
    OpenApiRouter::new()
        .routes(routes!(get_state))
        .routes(routes!(post_start))
        .routes(routes!(post_pause))
        .routes(routes!(post_reset, delete_reset))
        .routes(routes!(post_perturb, delete_perturb))
        .routes(snapshot)
        .routes(routes!(post_spectrum, delete_spectrum))
        .routes(routes!(get_spectrum_latest))
        .routes(routes!(post_spectra_auto))
        .routes(routes!(get_spectra_along))
        .routes(routes!(get_scan, post_scan, delete_scan))
        .routes(routes!(get_knock, post_knock, delete_knock))
        .routes(routes!(get_mode, post_mode, delete_mode))
        .routes(routes!(get_twins, post_twins, delete_twins))
        .routes(routes!(get_song))
        .routes(routes!(get_history))
        .routes(routes!(post_speed))
        .routes(routes!(get_recording))
        .routes(routes!(post_recording_resume))
        .routes(routes!(get_geometry))
        .routes(routes!(get_presets))
        .routes(routes!(get_clock))
        .routes(routes!(get_openapi))
        .routes(routes!(ws::upgrade))
}

/// The teacher's guide's routes, described as the API's are. A file's route takes the rest
/// of the path (`{*path}`, so a name with a slash gets the guide's own 404); the document
/// names it `{path}`, as OpenAPI writes a parameter.
pub(crate) fn guide_routes() -> OpenApiRouter<AppState> {
    let (_, file, _): utoipa_axum::router::UtoipaMethodRouter<AppState> =
        routes!(guide::guide_file);
    let mut guide = OpenApiRouter::new()
        .routes(routes!(guide::guide_root))
        .routes(routes!(guide::guide_index))
        .route("/guide/{*path}", get(guide::guide_file));
    guide.get_openapi_mut().paths.paths.extend(file.paths);
    guide
}

/// Every error of the API is `{"error": …}`: the answers axum and tower-http give of their
/// own (a method the route does not have, 405; a body over its limit, 413; a body an
/// extractor cannot read; the timeout's 408, with no body) are given that form, their text
/// (at most [`MAX_ERROR_TEXT`] bytes of it) or the status's reason as the message. Pages and
/// files outside /api/ keep their own answers.
async fn json_errors(request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let api = request.uri().path().starts_with("/api/") || request.uri().path() == "/api";
    // no route or file has a path this long; the file system would refuse it (ENAMETOOLONG)
    let long = request.uri().path().len();
    if long > MAX_PATH {
        let message = format!("a path of {long} bytes: at most {MAX_PATH}");
        return if api {
            ApiError(StatusCode::URI_TOO_LONG, message).into_response()
        } else {
            (StatusCode::URI_TOO_LONG, message).into_response()
        };
    }
    // a name longer than any file system allows (255 bytes): no such file, not the file
    // system's error as a 500
    if !api && request.uri().path().split('/').any(|name| name.len() > 255) {
        return (StatusCode::NOT_FOUND, "no such file").into_response();
    }
    let response = next.run(request).await;
    if !api {
        return response;
    }
    let (status, headers) = (response.status(), response.headers());
    let is_json = headers
        .get(header::CONTENT_TYPE)
        .is_some_and(|t| t.as_bytes().starts_with(b"application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let allow = headers.get(header::ALLOW).cloned();
    let text = axum::body::to_bytes(response.into_body(), MAX_ERROR_TEXT)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let message = if text.is_empty() {
        let reason = status.canonical_reason().unwrap_or("error").to_lowercase();
        match &allow {
            Some(a) => format!("{reason}: this route answers {}", a.to_str().unwrap_or("")),
            None => reason,
        }
    } else {
        text
    };
    let mut r = ApiError(status, message).into_response();
    if let Some(a) = allow {
        r.headers_mut().insert(header::ALLOW, a);
    }
    r
}

/// The longest request path the lab reads [bytes]; longer ones are answered 414.
pub const MAX_PATH: usize = 2048;

/// The longest text of an error answer [`json_errors`] keeps [bytes].
const MAX_ERROR_TEXT: usize = 4096;

async fn api_not_found() -> ApiError {
    ApiError(
        StatusCode::NOT_FOUND,
        "no such API route (see /api/openapi.json)".into(),
    )
}

/// Parse an optional JSON body; an empty body is `T::default()`.
fn json_body<T: for<'de> Deserialize<'de> + Default>(
    headers: &HeaderMap,
    body: &Bytes,
) -> Result<T, ApiError> {
    if body.iter().all(|b| b.is_ascii_whitespace()) {
        return Ok(T::default());
    }
    parse_json(headers, body)
}

/// Parse a JSON body sent as `application/json`. Any other type is refused, so that a
/// cross-site form or `text/plain` post (which browsers send without asking) never acts.
fn parse_json<T: for<'de> Deserialize<'de>>(
    headers: &HeaderMap,
    body: &Bytes,
) -> Result<T, ApiError> {
    if body.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "this request needs a JSON body (see /api/openapi.json)".into(),
        ));
    }
    let json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/json"));
    if !json {
        return Err(ApiError(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "a JSON body must be sent with Content-Type: application/json".into(),
        ));
    }
    // every request body is an object: an array would fill a struct's fields by position
    // (serde accepts a sequence for a struct), `[]` standing for every default
    if body.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "the body must be a JSON object ({ … }; see /api/openapi.json)".into(),
        ));
    }
    serde_json::from_slice(body)
        .map_err(|e| ApiError(StatusCode::BAD_REQUEST, format!("malformed JSON body: {e}")))
}

async fn state_reply(s: &AppState, c: Command) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::State(info) => Ok(Json(info).into_response()),
        Reply::Preparing(info) => Ok((StatusCode::ACCEPTED, Json(info)).into_response()),
        other => Err(unexpected(other)),
    }
}

fn unexpected(r: Reply) -> ApiError {
    ApiError(
        StatusCode::INTERNAL_SERVER_ERROR,
        format!("unexpected worker reply {r:?}"),
    )
}

#[utoipa::path(
    get,
    path = r#"/state"#,
    summary = r#"Current state"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_state(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::State).await
}

#[utoipa::path(
    post,
    path = r#"/start"#,
    summary = r#"Run the simulation"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_start(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::Start).await
}

#[utoipa::path(
    post,
    path = r#"/pause"#,
    summary = r#"Pause the simulation"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_pause(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::Pause).await
}

#[utoipa::path(
    post,
    path = r#"/reset"#,
    summary = r#"Back to the start state (with `config`: changed parameters). With `seed`: prepare a new start state beside the running simulation (202; progress in the state's `preparation`; the new state replaces the world when done)"#,
    request_body(content = crate::lab::api::ResetRequest, content_type = r#"application/json"#),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 202, description = r#"preparation started: the state with `preparation`"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"a preparation is already running"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_reset(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: ResetRequest = json_body(&headers, &body)?;
    state_reply(&s, Command::Reset(Box::new(req))).await
}

#[utoipa::path(
    delete,
    path = r#"/reset"#,
    summary = r#"Cancel the preparation in progress (the world stays)"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"no preparation is running"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_reset(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::CancelPreparation).await
}

#[utoipa::path(
    post,
    path = r#"/perturb"#,
    summary = r#"Switch on or change the periodic pressure perturbation (ramped, phase-continuous)"#,
    request_body(content = crate::lab::api::PerturbRequest, content_type = r#"application/json"#),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_perturb(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: PerturbRequest = parse_json(&headers, &body)?;
    state_reply(&s, Command::Perturb(req)).await
}

#[utoipa::path(
    delete,
    path = r#"/perturb"#,
    summary = r#"Switch the perturbation off (ramped)"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_perturb(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::StopPerturb).await
}

#[utoipa::path(
    get,
    path = r#"/snapshot"#,
    summary = r#"The full state as a .flstate file"#,
    responses(
        (status = 200, description = r#"state file"#, body = crate::lab::api::FileBytes, content_type = r#"application/octet-stream"#),
    )
)]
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

/// A state upload: one at a time (the permit is taken before the body is read, so concurrent
/// uploads cost no memory), the body read up to [`SNAPSHOT_BODY_LIMIT`].
#[utoipa::path(
    post,
    path = r#"/snapshot"#,
    summary = r#"Restore a .flstate file (validated first; a bad file changes nothing). One upload at a time, at most 4 MiB"#,
    request_body(content = crate::lab::api::FileBytes, content_type = r#"application/octet-stream"#),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"not a valid state file"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"another upload is being read"#, body = crate::lab::api::ErrorBody),
        (status = 413, description = r#"larger than 4 MiB"#),
    )
)]
async fn post_snapshot(State(s): State<AppState>, body: Body) -> Result<Response, ApiError> {
    let Ok(_permit) = s.restores.clone().try_acquire_owned() else {
        let e = ApiError(
            StatusCode::CONFLICT,
            "another upload is being read; try again when it is done".into(),
        );
        return Ok(refuse_unread(body, e).await);
    };
    let mut upload = Upload::new(body);
    let mut body = Vec::new();
    loop {
        match upload.next().await {
            Ok(Some(frame)) => {
                if upload.total > SNAPSHOT_BODY_LIMIT as u64 {
                    let e = ApiError(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        format!(
                            "state upload refused: larger than {SNAPSHOT_BODY_LIMIT} bytes \
                             (load larger states with `serve --state FILE`)"
                        ),
                    );
                    return Ok(if upload.drain().await {
                        e.into_response()
                    } else {
                        closing(e)
                    });
                }
                body.extend_from_slice(&frame);
            }
            Ok(None) => break,
            Err(refused) => return Ok(refused),
        }
    }
    if body.is_empty() {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "empty body: send a .flstate file".into(),
        ));
    }
    state_reply(&s, Command::Restore(body, "snapshot".into())).await
}

/// `POST /api/recording/resume?at=T`: where to continue a recording.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ResumeQuery {
    /// The latest checkpoint at or before this time [time units] (default: the latest).
    at: Option<f64>,
}

/// Continue an uploaded recording (`.rrd`) from its latest intact checkpoint at or before
/// `at`: one upload at a time, shared with the state uploads; the body is decoded as it
/// arrives (at most [`RECORDING_UPLOAD_LIMIT`] bytes), so memory stays one message and the
/// checkpoint kept whatever the recording's size.
#[utoipa::path(
    post,
    path = r#"/recording/resume"#,
    summary = r#"Continue a recording (.rrd): its latest intact checkpoint at or before `at` (default the latest) becomes the state, paused. Decoded as it arrives; one upload at a time, at most 2 GiB"#,
    request_body(content = crate::lab::api::FileBytes, content_type = r#"application/octet-stream"#),
    params(
        (r#"at"# = Option<f64>, Query, minimum = -1000000000000.0, maximum = 1000000000000.0),
    ),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"not a recording, a query parameter that is not `at` or not a number in range, or a checkpoint that does not restore"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"another upload is being read"#, body = crate::lab::api::ErrorBody),
        (status = 413, description = r#"larger than 2 GiB"#),
        (status = 422, description = r#"a recording without an intact checkpoint at or before `at`"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_recording_resume(
    State(s): State<AppState>,
    q: Result<Query<ResumeQuery>, axum::extract::rejection::QueryRejection>,
    body: Body,
) -> Result<Response, ApiError> {
    let q = match q {
        Ok(Query(q)) => q,
        Err(e) => {
            let e = ApiError(StatusCode::BAD_REQUEST, format!("bad query: {e}"));
            return Ok(refuse_unread(body, e).await);
        }
    };
    if let Some(at) = q.at {
        if !at.is_finite() || at.abs() > 1e12 {
            let e = ApiError(
                StatusCode::BAD_REQUEST,
                format!("at = {at}: a time in time units, |at| ≤ 10¹²"),
            );
            return Ok(refuse_unread(body, e).await);
        }
    }
    let Ok(_permit) = s.restores.clone().try_acquire_owned() else {
        let e = ApiError(
            StatusCode::CONFLICT,
            "another upload is being read; try again when it is done".into(),
        );
        return Ok(refuse_unread(body, e).await);
    };
    let (tx, rx) = tokio::sync::mpsc::channel::<Bytes>(16);
    let at = q.at;
    let decoding = tokio::task::spawn_blocking(move || {
        use crate::lab::recording;
        let reader = std::io::BufReader::new(ChannelReader {
            frames: rx,
            current: Bytes::new(),
        });
        recording::scan(reader, recording::prefer_latest_before(at))
    });
    let mut upload = Upload::new(body);
    // whether the body was read to its end (else the answer closes the connection)
    let mut read_whole = true;
    loop {
        let frame = match upload.next().await {
            Ok(Some(frame)) => frame,
            Ok(None) => break,
            Err(refused) => return Ok(refused),
        };
        if upload.total > RECORDING_UPLOAD_LIMIT {
            let e = ApiError(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "recording upload refused: larger than {RECORDING_UPLOAD_LIMIT} bytes \
                     (continue larger ones with `serve --from-recording FILE`)"
                ),
            );
            return Ok(closing(e));
        }
        if tx.send(frame).await.is_err() {
            // the decoder stopped (not a recording): its answer says why, once the rest of
            // the upload is read and discarded (within a bound)
            read_whole = upload.drain().await;
            break;
        }
    }
    let total = upload.total;
    drop(tx);
    let answer = |e: ApiError| -> Result<Response, ApiError> {
        if read_whole {
            Err(e)
        } else {
            Ok(closing(e))
        }
    };
    if total == 0 {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "empty body: send a recording (.rrd)".into(),
        ));
    }
    let found = decoding.await.map_err(|e| {
        ApiError(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("reading the recording failed: {e}"),
        )
    })?;
    let found = match found {
        Ok(f) => f,
        Err(e) => return answer(ApiError(StatusCode::BAD_REQUEST, e.to_string())),
    };
    let Some((info, _)) = &found.chosen else {
        let why = found.no_checkpoint(at).to_string();
        return answer(ApiError(StatusCode::UNPROCESSABLE_ENTITY, why));
    };
    let what = format!(
        "checkpoint {} (t = {}) of the recording",
        info.index, info.t
    );
    let bytes = found.chosen.map(|c| c.1).unwrap_or_default();
    state_reply(&s, Command::Restore(bytes, what)).await
}

/// Longest pause between two parts of an upload (a recording or a state) before it is
/// refused (the single upload slot is not held by a stalled client).
pub(crate) const UPLOAD_IDLE: Duration = Duration::from_secs(5);
/// Least mean rate of an upload after its first [`UPLOAD_IDLE`] [bytes/s]: 128 KiB/s (1 Mbit/s,
/// a tenth of a slow classroom network's), so the single upload slot is never held longer
/// than the largest state (4 MiB) takes at that rate, about half a minute.
pub(crate) const UPLOAD_MIN_RATE: f64 = 128.0 * 1024.0;

/// Most of an upload read and discarded after its answer is known [bytes]: on loopback or a
/// classroom network a fraction of a second.
const DRAIN_LIMIT: u64 = 256 << 20;
/// Longest time spent discarding the rest of an upload.
const DRAIN_TIME: Duration = Duration::from_secs(5);

/// An upload read part by part within the slot's rules: refused (with `Connection: close`,
/// its rest unread) when nothing arrives for [`UPLOAD_IDLE`] or its mean rate falls below
/// [`UPLOAD_MIN_RATE`]; `total` counts the bytes read so far.
struct Upload {
    frames: axum::body::BodyDataStream,
    total: u64,
    began: tokio::time::Instant,
}

impl Upload {
    fn new(body: Body) -> Self {
        Self {
            frames: body.into_data_stream(),
            total: 0,
            began: tokio::time::Instant::now(),
        }
    }

    /// The next part, `None` at the body's end, or the answer that refuses the upload.
    async fn next(&mut self) -> Result<Option<Bytes>, Response> {
        let next =
            tokio::time::timeout(UPLOAD_IDLE, futures_util::StreamExt::next(&mut self.frames));
        let Ok(next) = next.await else {
            return Err(closing(ApiError(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the upload stalled: nothing arrived for {} s",
                    UPLOAD_IDLE.as_secs()
                ),
            )));
        };
        let Some(frame) = next else { return Ok(None) };
        let frame = frame.map_err(|e| {
            ApiError(
                StatusCode::BAD_REQUEST,
                format!("the upload broke off: {e}"),
            )
            .into_response()
        })?;
        self.total += frame.len() as u64;
        let elapsed = self.began.elapsed().as_secs_f64();
        let total = self.total;
        if elapsed > UPLOAD_IDLE.as_secs_f64() && (total as f64) < UPLOAD_MIN_RATE * elapsed {
            return Err(closing(ApiError(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the upload is too slow: {total} bytes in {elapsed:.0} s, below {} KiB/s \
                     (one upload at a time: a slow one would hold the others back)",
                    UPLOAD_MIN_RATE as u64 / 1024
                ),
            )));
        }
        Ok(Some(frame))
    }

    /// Read and discard the rest ([`drain`]); whether the body's end was reached.
    async fn drain(&mut self) -> bool {
        drain(&mut self.frames, self.total).await
    }
}

/// Read and discard the rest of a refused upload (`total` bytes read so far), at most to
/// [`RECORDING_UPLOAD_LIMIT`] in all, [`DRAIN_LIMIT`] more and [`DRAIN_TIME`]; whether it
/// reached the body's end. A server that answers early and closes while the client still
/// sends makes the kernel reset the connection, and the client may lose the answer or find
/// its pooled connection broken at its next request; read to the end, the connection stays
/// usable.
async fn drain(frames: &mut axum::body::BodyDataStream, mut total: u64) -> bool {
    let until = tokio::time::Instant::now() + DRAIN_TIME;
    let start = total;
    loop {
        let next = tokio::time::timeout_at(until, futures_util::StreamExt::next(frames)).await;
        match next {
            Ok(None) => return true,
            Ok(Some(Ok(frame))) => {
                total += frame.len() as u64;
                if total > RECORDING_UPLOAD_LIMIT || total - start > DRAIN_LIMIT {
                    return false;
                }
            }
            Ok(Some(Err(_))) | Err(_) => return false,
        }
    }
}

/// Refuse an upload before reading it: its body is read and discarded first (within the
/// drain's bounds), so the connection stays usable; beyond them the answer closes it.
async fn refuse_unread(body: Body, e: ApiError) -> Response {
    let mut frames = body.into_data_stream();
    if drain(&mut frames, 0).await {
        e.into_response()
    } else {
        closing(e)
    }
}

/// An error answered before the request's body was read to its end, with `Connection:
/// close`: the client is told not to send another request on this connection.
fn closing(e: ApiError) -> Response {
    let mut r = e.into_response();
    r.headers_mut().insert(
        header::CONNECTION,
        header::HeaderValue::from_static("close"),
    );
    r
}

/// The frames of an upload as a blocking reader (for the recording decoder, which runs on a
/// blocking thread); the channel's bound keeps at most 16 frames in memory.
struct ChannelReader {
    frames: tokio::sync::mpsc::Receiver<Bytes>,
    current: Bytes,
}

impl std::io::Read for ChannelReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while self.current.is_empty() {
            match self.frames.blocking_recv() {
                Some(b) => self.current = b,
                None => return Ok(0),
            }
        }
        let n = buf.len().min(self.current.len());
        buf[..n].copy_from_slice(&self.current.split_to(n));
        Ok(n)
    }
}

#[utoipa::path(
    post,
    path = r#"/spectrum"#,
    summary = r#"Start a replica spectrum at the current time (runs beside the simulation; result over the WebSocket and at /api/spectrum/latest). Budgets: omega_max / bin_width ≤ 100 000 bins, (window / sample_dt + 1) × pad ≤ 4 194 304 transform points"#,
    request_body(content = crate::measure::spectrum::SpectrumOptions, content_type = r#"application/json"#),
    responses(
        (status = 202, description = r#"accepted: {id, t, window, budget}"#, body = crate::lab::api::SpectrumStarted),
        (status = 400, description = r#"bad options"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"two spectra already running"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#),
    )
)]
async fn post_spectrum(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let opts: SpectrumOptions = json_body(&headers, &body)?;
    match s.worker.ask(Command::Spectrum(opts)).await? {
        Reply::SpectrumStarted { id, t, budget } => Ok((
            StatusCode::ACCEPTED,
            Json(crate::lab::api::SpectrumStarted {
                id,
                t,
                window: opts.window,
                budget,
            }),
        )
            .into_response()),
        other => Err(unexpected(other)),
    }
}

#[utoipa::path(
    delete,
    path = r#"/spectrum"#,
    summary = r#"Cancel the spectra in progress"#,
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 409, description = r#"no spectrum is running"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_spectrum(State(s): State<AppState>) -> Result<Response, ApiError> {
    state_reply(&s, Command::CancelSpectra).await
}

/// Spectra along the run on (`every` time units) or off (null).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct AutoRequest {
    // required, may be null: without `deserialize_with` serde would take a missing field as null
    /// The interval between replicas [time units], or null for off.
    #[serde(deserialize_with = "Option::deserialize")]
    #[schema(required = true, minimum = 1.0, maximum = 1000.0)]
    every: Option<f64>,
}

/// Spectra along the run: `{"every": 5}` (time units) or `{"every": null}` (off).
#[utoipa::path(
    post,
    path = r#"/spectra/auto"#,
    summary = r#"Spectra along the run: a replica every `every` time units beside the running simulation (skipped, not queued, while the previous one runs), or null for off"#,
    request_body(content = crate::lab::server::AutoRequest, content_type = r#"application/json"#),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_spectra_auto(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: AutoRequest = parse_json(&headers, &body)?;
    state_reply(&s, Command::AutoSpectra(req.every)).await
}

/// A resonance scan on a copy of the live world (`{}` for the defaults; see
/// [`crate::lab::jobs::scan::ScanRequest`]): 202 with its status.
#[utoipa::path(
    post,
    path = r#"/scan"#,
    summary = r#"Start a resonance scan on a copy of the live world, beside the running simulation (one at a time; progress as scan_progress events, the end as scan_ended). Every field has a default; the scan's stepping, copies × horizon + states × every, is at most 10 000 time units"#,
    request_body(content = crate::lab::jobs::scan::ScanRequest, content_type = r#"application/json"#),
    responses(
        (status = 202, description = r#"the scan's status (ScanStatus: id, running, done, total, started_at, request, result — the resonance curve once done —, ended)"#, body = crate::lab::jobs::scan::ScanStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"a scan is already running"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_scan(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: crate::lab::jobs::scan::ScanRequest = json_body(&headers, &body)?;
    scan_reply(&s, Command::Scan(Box::new(req)), StatusCode::ACCEPTED).await
}

#[utoipa::path(
    get,
    path = r#"/scan"#,
    summary = r#"The resonance scan running, or the last one of this run (null when none has run since the latest reset or restore)"#,
    responses(
        (status = 200, description = r#"the scan's status (ScanStatus: id, running, done, total, started_at, request, result — the resonance curve once done —, ended)"#, body = Option<crate::lab::jobs::scan::ScanStatus>),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_scan(State(s): State<AppState>) -> Result<Response, ApiError> {
    scan_reply(&s, Command::ScanStatus, StatusCode::OK).await
}

#[utoipa::path(
    delete,
    path = r#"/scan"#,
    summary = r#"Cancel the running resonance scan"#,
    responses(
        (status = 200, description = r#"the scan's status (ScanStatus: id, running, done, total, started_at, request, result — the resonance curve once done —, ended)"#, body = crate::lab::jobs::scan::ScanStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"no scan is running"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_scan(State(s): State<AppState>) -> Result<Response, ApiError> {
    scan_reply(&s, Command::CancelScan, StatusCode::OK).await
}

async fn scan_reply(s: &AppState, c: Command, ok: StatusCode) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::Scan(Some(status)) => Ok((ok, Json(status)).into_response()),
        // no scan has run yet: `null` (a page asking at start gets no error)
        Reply::Scan(None) => Ok((ok, Json(serde_json::Value::Null)).into_response()),
        other => Err(unexpected(other)),
    }
}

/// Knock a copy of the live world and fit its ring (`{}` for the defaults; see
/// [`crate::lab::jobs::knock::KnockRequest`]): 202 with its status.
#[utoipa::path(
    post,
    path = r#"/knock"#,
    summary = r#"Knock a copy of the live world and fit its ring, beside the running simulation (never pausing or touching it; one at a time; progress as knock_progress events, the end as knock_ended): the copy's drive stopped, knocked, followed for `horizon`, the bottom plate's normal force fitted with damped sinusoids. Every field has a default (plate-vz, 0.01, 30)"#,
    request_body(content = crate::lab::jobs::knock::KnockRequest, content_type = r#"application/json"#),
    responses(
        (status = 202, description = r#"the knock's status (KnockStatus: id, running, followed, horizon, started_at, request, result — the ring, its fit (omega_ring, gamma, q, amplitude, residual) and spectrum, Eq. (1)'s omega_af — once done —, ended)"#, body = crate::lab::jobs::knock::KnockStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"a knock is already ringing"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_knock(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: crate::lab::jobs::knock::KnockRequest = json_body(&headers, &body)?;
    knock_reply(&s, Command::Knock(Box::new(req)), StatusCode::ACCEPTED).await
}

#[utoipa::path(
    get,
    path = r#"/knock"#,
    summary = r#"The knock ringing, or the last one (null when none has run)"#,
    responses(
        (status = 200, description = r#"the knock's status (KnockStatus: id, running, followed, horizon, started_at, request, result — the ring, its fit (omega_ring, gamma, q, amplitude, residual) and spectrum, Eq. (1)'s omega_af — once done —, ended)"#, body = Option<crate::lab::jobs::knock::KnockStatus>),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_knock(State(s): State<AppState>) -> Result<Response, ApiError> {
    knock_reply(&s, Command::KnockStatus, StatusCode::OK).await
}

#[utoipa::path(
    delete,
    path = r#"/knock"#,
    summary = r#"Cancel the ringing knock"#,
    responses(
        (status = 200, description = r#"the knock's status (KnockStatus: id, running, followed, horizon, started_at, request, result — the ring, its fit (omega_ring, gamma, q, amplitude, residual) and spectrum, Eq. (1)'s omega_af — once done —, ended)"#, body = crate::lab::jobs::knock::KnockStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"no knock is ringing"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_knock(State(s): State<AppState>) -> Result<Response, ApiError> {
    knock_reply(&s, Command::CancelKnock, StatusCode::OK).await
}

async fn knock_reply(s: &AppState, c: Command, ok: StatusCode) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::Knock(Some(status)) => Ok((ok, Json(status)).into_response()),
        // no knock yet: `null`
        Reply::Knock(None) => Ok((ok, Json(serde_json::Value::Null)).into_response()),
        other => Err(unexpected(other)),
    }
}

/// Fork the live world into twin faults, shaken and left alone (`{}` for the defaults; see
/// [`crate::lab::jobs::twins::TwinsRequest`]): 202 with their status.
#[utoipa::path(
    post,
    path = r#"/twins"#,
    summary = r#"Fork the live world into twin faults beside the running simulation (one run at a time; progress as twins_progress events, the end as twins_ended): a copy shaken by the pressure perturbation at omega and amplitude (sustained, or a transient train of `periods`), a copy left alone and `null_twins` null twins (one grain 10⁻⁹ d/time faster: the chaos floor), followed side by side to their next failure (at most `horizon` time units each). Every field has a default"#,
    request_body(content = crate::lab::jobs::twins::TwinsRequest, content_type = r#"application/json"#),
    responses(
        (status = 202, description = r#"the twins' status (TwinsStatus: id, running, followed, horizon, started_at, request, omega, series [{name, t, x, mu, failed_at}] of the shaken copy, the one left alone and the null twins, result — shaken, left_alone, nulls (each copy's failure), advance, null_spread, beyond_null, text — once done —, current_run, ended)"#, body = crate::lab::jobs::twins::TwinsStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"twin faults are already running, or a slip is under way (the twins fork a stuck fault)"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_twins(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: crate::lab::jobs::twins::TwinsRequest = json_body(&headers, &body)?;
    twins_reply(&s, Command::Twins(Box::new(req)), StatusCode::ACCEPTED).await
}

#[utoipa::path(
    get,
    path = r#"/twins"#,
    summary = r#"The twin faults running, or the last ones (null when none has run)"#,
    responses(
        (status = 200, description = r#"the twins' status (TwinsStatus: id, running, followed, horizon, started_at, request, omega, series [{name, t, x, mu, failed_at}] of the shaken copy, the one left alone and the null twins, result — shaken, left_alone, nulls (each copy's failure), advance, null_spread, beyond_null, text — once done —, current_run, ended)"#, body = Option<crate::lab::jobs::twins::TwinsStatus>),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_twins(State(s): State<AppState>) -> Result<Response, ApiError> {
    twins_reply(&s, Command::TwinsStatus, StatusCode::OK).await
}

#[utoipa::path(
    delete,
    path = r#"/twins"#,
    summary = r#"Cancel the running twin faults"#,
    responses(
        (status = 200, description = r#"the twins' status (TwinsStatus: id, running, followed, horizon, started_at, request, omega, series [{name, t, x, mu, failed_at}] of the shaken copy, the one left alone and the null twins, result — shaken, left_alone, nulls (each copy's failure), advance, null_spread, beyond_null, text — once done —, current_run, ended)"#, body = crate::lab::jobs::twins::TwinsStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"no twin faults are running"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_twins(State(s): State<AppState>) -> Result<Response, ApiError> {
    twins_reply(&s, Command::CancelTwins, StatusCode::OK).await
}

async fn twins_reply(s: &AppState, c: Command, ok: StatusCode) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::Twins(Some(status)) => Ok((ok, Json(status)).into_response()),
        Reply::Twins(None) => Ok((ok, Json(serde_json::Value::Null)).into_response()),
        other => Err(unexpected(other)),
    }
}

/// Compute the normal modes of a copy of the live world and keep one mode's shape (`{}` for
/// the mode a knock excites most; see [`crate::lab::jobs::mode::ModeRequest`]): 202 with its status.
#[utoipa::path(
    post,
    path = r#"/mode"#,
    summary = r#"Compute the normal modes of a copy of the live world (its first stick state) beside the running simulation, and keep one mode's shape on the grains to animate (one at a time; the eigensolver within 2 GiB and one core; phases as mode_progress events, the end as mode_ended). The default, excited: the mode a knock of the top plate (v_z += 0.01) excites most; plate: the mode in which the top plate moves most"#,
    request_body(content = crate::lab::jobs::mode::ModeRequest, content_type = r#"application/json"#),
    responses(
        (status = 202, description = r#"the mode's status (ModeStatus: id, running, cancelling, phase {name: finding_stick | network | solving (with dofs) | projecting}, elapsed_s, started_at, current_run, request, result — which, t, copied_at, mode {index, omega, participation_ratio, z_polarisation, plate_participation, gamma, zeta, excitation}, q, omega_af, dofs_solved, zero_modes, unstable_modes, solve_s, positions and shape (x y z per grain), plate_shape, plate_position — once done —, ended)"#, body = crate::lab::jobs::mode::ModeStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"the mode is already being computed (or a cancelled eigensolve is still finishing)"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_mode(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: crate::lab::jobs::mode::ModeRequest = json_body(&headers, &body)?;
    mode_reply(&s, Command::Mode(req), StatusCode::ACCEPTED).await
}

#[utoipa::path(
    get,
    path = r#"/mode"#,
    summary = r#"The mode being computed, or the last one (null when none has been)"#,
    responses(
        (status = 200, description = r#"the mode's status (ModeStatus: id, running, cancelling, phase {name: finding_stick | network | solving (with dofs) | projecting}, elapsed_s, started_at, current_run, request, result — which, t, copied_at, mode {index, omega, participation_ratio, z_polarisation, plate_participation, gamma, zeta, excitation}, q, omega_af, dofs_solved, zero_modes, unstable_modes, solve_s, positions and shape (x y z per grain), plate_shape, plate_position — once done —, ended)"#, body = Option<crate::lab::jobs::mode::ModeStatus>),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_mode(State(s): State<AppState>) -> Result<Response, ApiError> {
    mode_reply(&s, Command::ModeStatus, StatusCode::OK).await
}

#[utoipa::path(
    delete,
    path = r#"/mode"#,
    summary = r#"Cancel the mode's computation (it takes effect when the eigensolve returns)"#,
    responses(
        (status = 200, description = r#"the mode's status (ModeStatus: id, running, cancelling, phase {name: finding_stick | network | solving (with dofs) | projecting}, elapsed_s, started_at, current_run, request, result — which, t, copied_at, mode {index, omega, participation_ratio, z_polarisation, plate_participation, gamma, zeta, excitation}, q, omega_af, dofs_solved, zero_modes, unstable_modes, solve_s, positions and shape (x y z per grain), plate_shape, plate_position — once done —, ended)"#, body = crate::lab::jobs::mode::ModeStatus),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 409, description = r#"no mode is being computed"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn delete_mode(State(s): State<AppState>) -> Result<Response, ApiError> {
    mode_reply(&s, Command::CancelMode, StatusCode::OK).await
}

async fn mode_reply(s: &AppState, c: Command, ok: StatusCode) -> Result<Response, ApiError> {
    match s.worker.ask(c).await? {
        Reply::Mode(Some(status)) => Ok((ok, Json(status)).into_response()),
        // none computed yet: `null`
        Reply::Mode(None) => Ok((ok, Json(serde_json::Value::Null)).into_response()),
        other => Err(unexpected(other)),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SongQuery {
    /// Only the windows centred after this time [time units].
    #[serde(default)]
    since: Option<f64>,
}

/// The live spectrogram of the seismogram: its windows after `since` (all kept by default).
#[utoipa::path(
    get,
    path = r#"/song"#,
    summary = r#"The live spectrogram of the fault's seismogram (the bottom plate's normal force): the windows of the last 50 time units centred after `since` (window 10, hop 1, detrended, Hann; power per bin in load²), each with its song share and amplitude around the ω_ring in use (the latest knock's, else the preset's; null before either)"#,
    params(
        (r#"since"# = Option<f64>, Query, description = r#"time units; default: all windows kept"#),
    ),
    responses(
        (status = 200, description = r#"SongView: window, hop, d_omega, span, omega_ring, omega_ring_source, windows [{t, power, share, amplitude, omega_ring}]"#, body = crate::lab::song::SongView),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_song(
    State(s): State<AppState>,
    q: Result<Query<SongQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError(StatusCode::BAD_REQUEST, format!("bad query: {e}")))?;
    let since = q.since.unwrap_or(f64::NEG_INFINITY);
    if since.is_nan() {
        return Err(ApiError(
            StatusCode::BAD_REQUEST,
            "since must be a number (a time in time units)".into(),
        ));
    }
    match s.worker.ask(Command::Song { since }).await? {
        Reply::Song(v) => Ok(Json(v).into_response()),
        other => Err(unexpected(other)),
    }
}

#[utoipa::path(
    get,
    path = r#"/spectra/along"#,
    summary = r#"The finished spectra along the run: Ĉ(t, ω_j) at j = 20, 28, 36, at each replica's ω_AF and at the modal ω* (the paper's Fig. 1)"#,
    responses(
        (status = 200, description = r#"{bin_width, bins, modal_bin, skipped, points: [{t, omega_star, omega_af, c_hat: [5]}]}"#, body = crate::lab::api::AlongSeries),
    )
)]
async fn get_spectra_along(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::Along).await? {
        Reply::Along(a) => Ok(Json(a).into_response()),
        other => Err(unexpected(other)),
    }
}

#[utoipa::path(
    get,
    path = r#"/spectrum/latest"#,
    summary = r#"The latest spectrum (omega, c_hat, omega_star, omega_af, bin_sum, correlation)"#,
    responses(
        (status = 200, description = r#"spectrum"#, body = crate::measure::spectrum::Spectrum),
        (status = 404, description = r#"none yet"#),
    )
)]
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

#[utoipa::path(
    get,
    path = r#"/history"#,
    summary = r#"Plate samples (every 0.1 time units) from index `since`"#,
    params(
        (r#"since"# = Option<u64>, Query, minimum = 0, maximum = 2000000),
        (r#"max"# = Option<u64>, Query, minimum = 0, maximum = 20000),
    ),
    responses(
        (status = 200, description = r#"{from, samples, sigma}: sigma holds σ(t) of the backbone as [t, σ] at the frames published within the samples' span (the latest 20 000 frames of the run)"#, body = crate::lab::api::History),
        (status = 400, description = r#"a query parameter that is not `since` or `max`, or not a number in range"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn get_history(
    State(s): State<AppState>,
    q: Result<Query<HistoryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError(StatusCode::BAD_REQUEST, format!("bad query: {e}")))?;
    let max = q.max.unwrap_or(MAX_HISTORY_PAGE).min(MAX_HISTORY_PAGE);
    match s
        .worker
        .ask(Command::History {
            since: q.since,
            max,
        })
        .await?
    {
        Reply::History {
            from,
            samples,
            sigma,
        } => Ok(Json(crate::lab::api::History {
            from,
            samples,
            sigma: sigma.into_iter().map(crate::lab::api::Row).collect(),
        })
        .into_response()),
        other => Err(unexpected(other)),
    }
}

/// A speed limit, or none.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SpeedRequest {
    /// Time units per wall second, or null for as fast as possible.
    // required, may be null: without `deserialize_with` serde would take a missing field as
    // null and lift the limit
    #[serde(deserialize_with = "Option::deserialize")]
    #[schema(required = true, minimum = 0.01, maximum = 10000.0)]
    real_time_factor: Option<f64>,
}

#[utoipa::path(
    post,
    path = r#"/speed"#,
    summary = r#"Limit the simulation speed (time units per wall second) or null for as fast as possible"#,
    request_body(content = crate::lab::server::SpeedRequest, content_type = r#"application/json"#),
    responses(
        (status = 200, description = r#"the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)"#, body = crate::lab::api::StateInfo),
        (status = 400, description = r#"bad input"#, body = crate::lab::api::ErrorBody),
        (status = 415, description = r#"the body is not sent as application/json"#, body = crate::lab::api::ErrorBody),
    )
)]
async fn post_speed(
    State(s): State<AppState>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let req: SpeedRequest = parse_json(&headers, &body)?;
    state_reply(&s, Command::Speed(req.real_time_factor)).await
}

#[utoipa::path(
    get,
    path = r#"/recording"#,
    summary = r#"The current Rerun recording (.rrd), flushed"#,
    responses(
        (status = 200, description = r#"rrd file"#, body = crate::lab::api::FileBytes, content_type = r#"application/octet-stream"#),
        (status = 404, description = r#"not recording"#),
    )
)]
async fn get_recording(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::FlushRecording).await? {
        Reply::Recording(Some(path)) => {
            let cannot = |e: std::io::Error| {
                ApiError(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    format!("cannot read the recording: {e}"),
                )
            };
            // the bytes flushed so far, streamed in chunks (the file grows meanwhile: what
            // lies past the flushed length may be a message half written)
            let file = tokio::fs::File::open(&path).await.map_err(cannot)?;
            let len = file.metadata().await.map_err(cannot)?.len();
            let body = Body::from_stream(file_chunks(file, len));
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("session.rrd")
                .to_string();
            Ok((
                [
                    (header::CONTENT_TYPE, "application/octet-stream".to_string()),
                    (header::CONTENT_LENGTH, len.to_string()),
                    (
                        header::CONTENT_DISPOSITION,
                        format!("attachment; filename=\"{name}\""),
                    ),
                ],
                body,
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

/// The first `len` bytes of `file` in chunks of 64 KiB.
fn file_chunks(
    file: tokio::fs::File,
    len: u64,
) -> impl futures_util::Stream<Item = std::io::Result<Bytes>> {
    use tokio::io::AsyncReadExt;
    futures_util::stream::unfold(Some(file.take(len)), |f| async move {
        let mut f = f?;
        let mut buf = vec![0u8; 64 * 1024];
        match f.read(&mut buf).await {
            Ok(0) => None,
            Ok(n) => {
                buf.truncate(n);
                Some((Ok(Bytes::from(buf)), Some(f)))
            }
            Err(e) => Some((Err(e), None)),
        }
    })
}

#[utoipa::path(
    get,
    path = r#"/geometry"#,
    summary = r#"Fixed geometry for drawing: lx, ly, grain radii, bottom spheres, top-plate sphere offsets, back faces"#,
    responses(
        (status = 200, description = r#"geometry"#, body = crate::lab::api::Geometry),
    )
)]
async fn get_geometry(State(s): State<AppState>) -> Result<Response, ApiError> {
    match s.worker.ask(Command::Geometry).await? {
        Reply::Geometry(g) => Ok(Json(g).into_response()),
        other => Err(unexpected(other)),
    }
}

/// The lab's clock: the latest published frame's time, step, number and run state, read from
/// the frame channel (no command to the worker, so it answers while the worker is busy).
#[utoipa::path(
    get,
    path = r#"/clock"#,
    summary = r#"The lab's clock: the simulation time of the latest frame the worker published (what a page compares with the frame it shows to say how far behind it is), its step and frame number, running or paused; answered without waiting for the worker"#,
    responses(
        (status = 200, description = r#"clock"#, body = crate::lab::api::Clock),
    )
)]
async fn get_clock(State(s): State<AppState>) -> Json<crate::lab::api::Clock> {
    let f = s.worker.frames.borrow().clone();
    Json(crate::lab::api::Clock::of(&f))
}

/// The shipped presets: name and what each shows.
#[utoipa::path(
    get,
    path = r#"/presets"#,
    summary = r#"The shipped presets: [{name, summary, slips_per_1000, failures_per_1000}] (slips_per_1000: the model's slip rate of either class in the oscillations study, failures_per_1000: its failures' rate from the shipped state, docs/model.md; each or null; POST /api/reset {"preset": name} starts from one)"#,
    responses(
        (status = 200, description = r#"presets"#, body = Vec<crate::lab::api::PresetInfo>),
    )
)]
async fn get_presets() -> Json<Vec<crate::lab::api::PresetInfo>> {
    Json(crate::lab::api::PresetInfo::all())
}

#[utoipa::path(
    get,
    path = r#"/openapi.json"#,
    summary = r#"This document"#,
    responses(
        (status = 200, description = r#"OpenAPI 3 document"#, body = Object),
    )
)]
async fn get_openapi() -> Json<serde_json::Value> {
    Json(openapi::document())
}

/// Ctrl-C (SIGINT) and SIGTERM, listened to from the moment this is made (so a signal that
/// comes right after the address is printed is not missed).
struct Signals {
    #[cfg(unix)]
    interrupt: tokio::signal::unix::Signal,
    #[cfg(unix)]
    terminate: tokio::signal::unix::Signal,
}

impl Signals {
    fn listen() -> std::io::Result<Self> {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{signal, SignalKind};
            Ok(Self {
                interrupt: signal(SignalKind::interrupt())?,
                terminate: signal(SignalKind::terminate())?,
            })
        }
        #[cfg(not(unix))]
        Ok(Self {})
    }

    /// The next Ctrl-C or SIGTERM.
    async fn next(&mut self) {
        #[cfg(unix)]
        tokio::select! {
            _ = self.interrupt.recv() => {},
            _ = self.terminate.recv() => {},
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// Serve `app` for `worker` on a free loopback port in the background (tests, benchmarks),
/// with the loopback access rules. Returns the address and the sender that, set to true,
/// ends the WebSocket sessions.
pub async fn serve_on_free_port(
    worker: WorkerHandle,
    static_dir: PathBuf,
) -> std::io::Result<(std::net::SocketAddr, tokio::sync::watch::Sender<bool>)> {
    serve_on_free_port_with(worker, static_dir, Access::loopback()).await
}

/// [`serve_on_free_port`] with the given access rules.
pub async fn serve_on_free_port_with(
    worker: WorkerHandle,
    static_dir: PathBuf,
    access: Access,
) -> std::io::Result<(std::net::SocketAddr, tokio::sync::watch::Sender<bool>)> {
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let router = app(worker, static_dir, stop_rx, access);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    tokio::spawn(async move {
        let _ = axum::serve(conn::GuardedListener::new(listener), router).await;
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
    /// Token required off loopback (generated when none is given).
    pub token: Option<String>,
    /// Further host names the lab answers to (beside the loopback names and `host`).
    pub allow_hosts: Vec<String>,
}

/// Serve until Ctrl-C or SIGTERM, then stop the worker (which finalises the recording) and
/// return. Shutdown waits at most [`SHUTDOWN_DEADLINE`] for open connections and as long again
/// for the worker; a second Ctrl-C exits at once.
pub async fn serve(
    worker: WorkerHandle,
    join: std::thread::JoinHandle<()>,
    opts: ServeOptions,
) -> anyhow::Result<()> {
    let access = Access::for_bind(&opts.host, opts.token, &opts.allow_hosts)?;
    let addr = format!("{}:{}", opts.host, opts.port);
    let listener = tokio::net::TcpListener::bind(&addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
    let local = listener.local_addr()?;
    let mut signals = Signals::listen()?;
    match access.token() {
        Some(t) => println!(
            "fault-lab serving on http://{local}/#token={t}  (open that address; Ctrl-C to stop)"
        ),
        None => println!("fault-lab serving on http://{local}/  (Ctrl-C to stop)"),
    }
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let router = app(worker.clone(), opts.static_dir, stop_rx.clone(), access);
    let (signalled_tx, mut signalled) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        signals.next().await;
        eprintln!("shutting down… (Ctrl-C again to exit at once)");
        let _ = stop_tx.send(true);
        let _ = signalled_tx.send(true);
        signals.next().await;
        eprintln!("second interrupt: exiting without finalising the recording");
        std::process::exit(130);
    });
    let mut graceful = stop_rx;
    let serving = axum::serve(conn::GuardedListener::new(listener), router).with_graceful_shutdown(
        async move {
            let _ = graceful.wait_for(|s| *s).await;
        },
    );
    let deadline = async move {
        let _ = signalled.wait_for(|s| *s).await;
        tokio::time::sleep(SHUTDOWN_DEADLINE).await;
    };
    tokio::select! {
        r = serving => r?,
        _ = deadline => eprintln!(
            "connections still open after {} s: closing them",
            SHUTDOWN_DEADLINE.as_secs()
        ),
    }
    let stopped = tokio::time::timeout(SHUTDOWN_DEADLINE, async move {
        let _ = worker.ask(Command::Shutdown).await;
        drop(worker);
        tokio::task::spawn_blocking(move || join.join()).await
    })
    .await;
    match stopped {
        Ok(Ok(Ok(()))) => {
            eprintln!("stopped; recording (if any) finalised");
            Ok(())
        }
        Ok(Ok(Err(_))) => Err(anyhow::anyhow!("the worker thread panicked")),
        Ok(Err(e)) => Err(anyhow::anyhow!("worker join: {e}")),
        Err(_) => Err(anyhow::anyhow!(
            "the worker did not stop within {} s; exiting without finalising the recording",
            SHUTDOWN_DEADLINE.as_secs()
        )),
    }
}
