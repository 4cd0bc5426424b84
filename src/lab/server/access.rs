//! Who may use the lab, checked on every request before any handler runs:
//!
//! - **Host**: the `Host` header must name the lab (a loopback name, the bound address or a
//!   name given with `--allow-host`), so a page on another site cannot reach it by pointing its
//!   own name at 127.0.0.1 (DNS rebinding). Bound to every interface (`0.0.0.0`, `::`) the lab
//!   cannot know its names; the token then does this job.
//! - **Origin**: a state-changing request (anything but GET/HEAD/OPTIONS) or a WebSocket
//!   upgrade that carries an `Origin` must come from the lab's own origin. Browsers add
//!   `Origin` to every cross-site request, so another site's page cannot drive the lab;
//!   clients without a browser (curl, scripts) send none and are not affected.
//! - **Token**: off loopback the API needs a token (`--token`, or one generated at start and
//!   printed with the address), as `Authorization: Bearer …`, or as `?token=…` on the
//!   WebSocket upgrade and the two downloads (browsers cannot set headers there). The UI reads it from the address's
//!   `#token=…` fragment, which browsers never send to a server.
//! - **Budget**: at most [`super::MAX_REQUESTS_IN_FLIGHT`] API requests at once; more are
//!   answered 503 at once.

use super::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{header, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The access rules of one server.
#[derive(Debug, Clone)]
pub struct Access {
    /// Host names accepted in `Host` (lowercase, without port); empty: any.
    hosts: Vec<String>,
    /// Token the API requires, if any.
    token: Option<String>,
}

/// Downloads a browser starts from a link (which cannot carry a header): the token may come
/// in the query there, as on the WebSocket upgrade.
const DOWNLOADS: [&str; 2] = ["/api/snapshot", "/api/recording"];

/// Names that always mean this machine.
const LOOPBACK_NAMES: [&str; 3] = ["127.0.0.1", "localhost", "::1"];

/// Whether `host` (a bind address) is a loopback address.
pub(crate) fn is_loopback(host: &str) -> bool {
    let h = host.trim_start_matches('[').trim_end_matches(']');
    h.eq_ignore_ascii_case("localhost")
        || h.parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

impl Access {
    /// Loopback only, no token (the default bind).
    pub fn loopback() -> Self {
        Self {
            hosts: LOOPBACK_NAMES.iter().map(|s| s.to_string()).collect(),
            token: None,
        }
    }

    /// The rules for a server bound to `bind`: loopback needs no token (unless one is given);
    /// any other address needs `token`, or a generated one. `extra_hosts` are further names the
    /// lab answers to.
    pub fn for_bind(
        bind: &str,
        token: Option<String>,
        extra_hosts: &[String],
    ) -> anyhow::Result<Self> {
        if let Some(t) = &token {
            if t.len() < 16 || !t.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
                anyhow::bail!(
                    "--token must be at least 16 characters of letters, digits and '-' \
                     (it travels in URLs)"
                );
            }
        }
        let bind_name = bind
            .trim_start_matches('[')
            .trim_end_matches(']')
            .to_ascii_lowercase();
        let unspecified = bind_name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_unspecified());
        let mut hosts: Vec<String> = if unspecified {
            Vec::new()
        } else {
            LOOPBACK_NAMES
                .iter()
                .map(|s| s.to_string())
                .chain([bind_name.clone()])
                .chain(extra_hosts.iter().map(|h| h.to_ascii_lowercase()))
                .collect()
        };
        hosts.dedup();
        let token = match token {
            Some(t) => Some(t),
            None if is_loopback(bind) => None,
            None => Some(generate_token()?),
        };
        Ok(Self { hosts, token })
    }

    /// The token the API requires, if any.
    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    fn host_allowed(&self, host: &str) -> bool {
        self.hosts.is_empty() || self.hosts.iter().any(|h| *h == host_name(host))
    }
}

/// 32 hexadecimal digits from the operating system's random source.
fn generate_token() -> anyhow::Result<String> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .map_err(|e| anyhow::anyhow!("cannot generate a token ({e}); pass --token"))?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// The name part of a `Host` value or an origin's authority (`[::1]:8080` → `::1`).
fn host_name(authority: &str) -> String {
    let a = authority.trim().to_ascii_lowercase();
    if let Some(rest) = a.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("").to_string();
    }
    match a.rsplit_once(':') {
        Some((name, port)) if port.chars().all(|c| c.is_ascii_digit()) => name.to_string(),
        _ => a,
    }
}

/// Equal in time independent of where the strings differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The routes whose bodies stream in as they are read (a state, a recording).
const STREAMED_UPLOADS: [&str; 2] = ["/api/snapshot", "/api/recording/resume"];

/// How long a JSON body (at most 64 KiB) may take to arrive.
pub const BODY_DEADLINE: std::time::Duration = std::time::Duration::from_secs(5);

fn refuse(status: StatusCode, why: &str) -> Response {
    ApiError(status, why.to_string()).into_response()
}

/// The check of every request (see the module doc).
pub(super) async fn guard(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let access = &s.access;
    let headers = req.headers();
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .or_else(|| req.uri().authority().map(|a| a.as_str()))
        .unwrap_or("");
    if !access.host_allowed(host) {
        return refuse(
            StatusCode::MISDIRECTED_REQUEST,
            "this lab does not answer to that host name (start it with --allow-host NAME)",
        );
    }
    let path = req.uri().path();
    if !path.starts_with("/api/") && path != "/api" {
        return next.run(req).await;
    }
    let is_ws = path == "/api/ws";
    if let Some(token) = access.token() {
        let bearer = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        let in_query = req
            .uri()
            .query()
            .unwrap_or("")
            .split('&')
            .find_map(|kv| kv.strip_prefix("token="))
            .filter(|_| is_ws || (req.method() == Method::GET && DOWNLOADS.contains(&path)));
        let ok = bearer
            .or(in_query)
            .is_some_and(|t| same_secret(t.as_bytes(), token.as_bytes()));
        if !ok {
            return refuse(
                StatusCode::UNAUTHORIZED,
                "this lab needs its token: open the address it printed at start \
                 (…/#token=…), or send Authorization: Bearer TOKEN",
            );
        }
    }
    let changes_state = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if changes_state || is_ws {
        if let Some(origin) = headers.get(header::ORIGIN) {
            let own = origin
                .to_str()
                .ok()
                .and_then(|o| o.split_once("://"))
                .is_some_and(|(scheme, authority)| {
                    matches!(scheme, "http" | "https")
                        && authority.eq_ignore_ascii_case(host)
                        && access.host_allowed(authority)
                });
            if !own {
                return refuse(
                    StatusCode::FORBIDDEN,
                    "cross-site request refused: the Origin is not this lab",
                );
            }
        }
    }
    // a JSON body is read whole before the request takes a slot in flight, within
    // BODY_DEADLINE: a client that trickles its body holds its own connection, not a slot
    // (the uploads stream under their own slot and rate floor)
    let buffered = changes_state && !is_ws && !STREAMED_UPLOADS.contains(&path);
    let req = if buffered {
        let (parts, body) = req.into_parts();
        match tokio::time::timeout(BODY_DEADLINE, axum::body::to_bytes(body, super::BODY_LIMIT))
            .await
        {
            Ok(Ok(bytes)) => Request::from_parts(parts, axum::body::Body::from(bytes)),
            Ok(Err(e)) if format!("{e:?}").contains("LengthLimit") => {
                return refuse(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    &format!(
                        "the body is over the limit of {} KiB",
                        super::BODY_LIMIT / 1024
                    ),
                )
            }
            Ok(Err(e)) => {
                return refuse(
                    StatusCode::BAD_REQUEST,
                    &format!("the body could not be read: {e}"),
                )
            }
            Err(_) => {
                return refuse(
                    StatusCode::REQUEST_TIMEOUT,
                    &format!(
                        "the request's body did not arrive within {} s",
                        BODY_DEADLINE.as_secs()
                    ),
                )
            }
        }
    } else {
        req
    };
    let Ok(_permit) = s.in_flight.clone().try_acquire_owned() else {
        return refuse(
            StatusCode::SERVICE_UNAVAILABLE,
            "too many requests in flight; try again",
        );
    };
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names_and_binds() {
        assert_eq!(host_name("127.0.0.1:8080"), "127.0.0.1");
        assert_eq!(host_name("[::1]:8080"), "::1");
        assert_eq!(host_name("LocalHost"), "localhost");
        assert!(is_loopback("127.0.0.1") && is_loopback("::1") && is_loopback("localhost"));
        assert!(!is_loopback("0.0.0.0") && !is_loopback("192.168.1.5"));
        let lo = Access::for_bind("127.0.0.1", None, &[]).unwrap();
        assert!(lo.token().is_none());
        assert!(lo.host_allowed("localhost:8080") && !lo.host_allowed("evil.example:8080"));
        let wide = Access::for_bind("0.0.0.0", None, &[]).unwrap();
        assert_eq!(
            wide.token().map(str::len),
            Some(32),
            "a token is generated off loopback"
        );
        assert!(wide.host_allowed("192.168.1.5:8080"));
        let lan = Access::for_bind("192.168.1.5", None, &["lab.local".into()]).unwrap();
        assert!(lan.host_allowed("192.168.1.5:8080") && lan.host_allowed("lab.local"));
        assert!(!lan.host_allowed("evil.example"));
        assert!(Access::for_bind("0.0.0.0", Some("short".into()), &[]).is_err());
        assert!(same_secret(b"abc", b"abc") && !same_secret(b"abc", b"abd"));
    }
}
