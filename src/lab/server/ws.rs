//! The WebSocket session: frames (binary, latest only: a slow client skips frames) and events
//! (JSON text; a lagging client is told how many it missed) out; commands (JSON text) in.
//! Sending and receiving are two tasks joined by `select!`, so a stalled client blocks only
//! itself.
//!
//! Bounds: at most [`MAX_WS_SESSIONS`] sessions at once (more are answered 503), messages and
//! frames of at most [`MAX_WS_MESSAGE`] bytes. A larger message, or one the protocol cannot
//! read, ends its own session with a close frame that says why (1009 "message too big",
//! 1007 bad UTF-8, 1002 a protocol error); the session then lingers [`CLOSE_LINGER`] so the
//! client can read the close frame before the connection goes.

use super::protocol::{encode_frame, Lagged, WsCommand, WsReply, WsServerText};
use super::AppState;
use crate::lab::worker::Reply;
use axum::extract::ws::{close_code, CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use futures_util::{SinkExt, StreamExt};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};

/// Largest WebSocket message (and frame) a client may send [bytes]; commands are a few
/// hundred bytes.
pub const MAX_WS_MESSAGE: usize = 64 * 1024;
/// WebSocket sessions open at once (a classroom's browsers with room to spare); each holds
/// at most one message of [`MAX_WS_MESSAGE`] bytes.
pub const MAX_WS_SESSIONS: usize = 64;
/// How long a session refused for a bad message stays open after its close frame, so the
/// client reads the reason before the connection ends.
pub(crate) const CLOSE_LINGER: Duration = Duration::from_secs(2);

#[utoipa::path(
    get,
    path = r#"/ws"#,
    summary = r#"WebSocket: binary frames (FLF1: JSON header + Float32 positions, speeds, u8 classes), JSON events and replies out, JSON commands in"#,
    description = r#"The messages' schemas are components: `x-messages` names them. A binary message is `FLF1`, a u32 (little-endian) header length H, H bytes of JSON (WsFrameHeader), zero bytes to a multiple of 4, then 3n Float32 positions [d], n Float32 speeds [d/time] and n u8 classes (0 backbone, 1 rattler), n the header's grain count. At most 64 sessions (more: 503); a client message over 64 KiB closes its session with 1009."#,
    responses(
        (status = 101, description = r#"switching protocols"#),
    )
)]
pub(super) async fn upgrade(State(s): State<AppState>, ws: WebSocketUpgrade) -> Response {
    let Ok(permit) = s.ws_sessions.clone().try_acquire_owned() else {
        return super::ApiError(
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{MAX_WS_SESSIONS} WebSocket sessions are open; try again when one closes"),
        )
        .into_response();
    };
    ws.max_message_size(MAX_WS_MESSAGE)
        .max_frame_size(MAX_WS_MESSAGE)
        .on_upgrade(move |socket| async move {
            session(socket, s).await;
            drop(permit);
        })
}

/// Interval of the server's pings on a session.
pub(crate) const PING_EVERY: Duration = Duration::from_secs(30);

/// Whether a client's close code may be sent (RFC 6455 §7.4: 1000–1003, 1007–1014 and the
/// registered and private ranges 3000–4999; 1004–1006 and 1015 are reserved, below 1000
/// unused).
fn valid_close_code(code: u16) -> bool {
    matches!(code, 1000..=1003 | 1007..=1014 | 3000..=4999)
}

/// What the sending half sends: a text (an event or a reply) or the close that ends the
/// session for a message the client should not have sent.
enum Out {
    Text(String),
    Close(u16, String),
}

/// The close code and reason for a message the session cannot read.
fn refusal(e: axum::Error) -> (u16, String) {
    use tungstenite::error::{CapacityError, Error as WsError};
    let inner = e.into_inner();
    match inner.downcast_ref::<WsError>() {
        Some(WsError::Capacity(CapacityError::MessageTooLong { size, max_size })) => (
            close_code::SIZE,
            format!("message of {size} bytes refused: at most {max_size}"),
        ),
        Some(WsError::Capacity(c)) => (close_code::SIZE, format!("refused: {c}")),
        Some(WsError::Utf8(_)) => (close_code::INVALID, "text message not UTF-8".into()),
        _ => (close_code::PROTOCOL, format!("unreadable message: {inner}")),
    }
}

async fn session(socket: WebSocket, s: AppState) {
    let (mut sink, mut stream) = socket.split();
    let (reply_tx, mut reply_rx) = mpsc::channel::<Out>(32);
    let mut frames = s.worker.frames.clone();
    let mut events = s.worker.events.subscribe();
    let mut shutdown = s.shutdown.clone();
    frames.mark_changed();
    let mut ping = tokio::time::interval(PING_EVERY);
    ping.tick().await;

    let send = async move {
        loop {
            let msg = tokio::select! {
                // a quiet session (a paused lab) keeps its connection alive, and a client
                // that vanished is found out by the failed send
                _ = ping.tick() => Message::Ping(Vec::new().into()),
                changed = frames.changed() => {
                    if changed.is_err() { break; }
                    let f = frames.borrow_and_update().clone();
                    Message::Binary(encode_frame(&f).into())
                }
                ev = events.recv() => match ev {
                    Ok(e) => Message::Text(WsServerText::Event(e).text().into()),
                    Err(broadcast::error::RecvError::Lagged(k)) => {
                        Message::Text(WsServerText::Lagged(Lagged::Lagged { skipped: k }).text().into())
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                },
                r = reply_rx.recv() => match r {
                    Some(Out::Text(text)) => Message::Text(text.into()),
                    Some(Out::Close(code, reason)) => {
                        // a close frame's reason holds at most 123 bytes
                        let mut reason = reason;
                        while reason.len() > 120 {
                            reason.pop();
                        }
                        let frame = CloseFrame { code, reason: reason.into() };
                        // after the client's own close the WebSocket layer takes no frame
                        // of ours, but flushing sends the reply it queued to it (its code,
                        // or 1002 for one that may not be sent)
                        let sent = sink.send(Message::Close(Some(frame))).await.is_ok()
                            || sink.flush().await.is_ok();
                        if sent {
                            tokio::time::sleep(CLOSE_LINGER).await;
                        }
                        return;
                    }
                    None => break,
                },
                _ = shutdown.changed() => break,
            };
            if sink.send(msg).await.is_err() {
                // a client's close came between two frames: the WebSocket layer takes no
                // frame of ours now, but flushing sends the reply it queued to that close
                if sink.flush().await.is_ok() {
                    tokio::time::sleep(CLOSE_LINGER).await;
                }
                return;
            }
        }
        let _ = sink.send(Message::Close(None)).await;
    };

    let worker = s.worker.clone();
    let recv = async move {
        while let Some(msg) = stream.next().await {
            let msg = match msg {
                Ok(m) => m,
                Err(e) => {
                    let (code, reason) = refusal(e);
                    if reply_tx.send(Out::Close(code, reason)).await.is_ok() {
                        // the sending half ends the session once the close is out
                        std::future::pending::<()>().await;
                    }
                    break;
                }
            };
            let text = match msg {
                Message::Text(t) => t.to_string(),
                // a close from the client: the reply the WebSocket layer has queued (the
                // same code, or 1002 for a code that may not be sent, RFC 6455 §7.4) is
                // flushed by the sending half before the session ends
                Message::Close(f) => {
                    let (code, why) = match f {
                        Some(f) if valid_close_code(f.code) => (f.code, String::new()),
                        Some(f) => (
                            close_code::PROTOCOL,
                            format!("close code {} is not a valid close code", f.code),
                        ),
                        None => (close_code::NORMAL, String::new()),
                    };
                    if reply_tx.send(Out::Close(code, why)).await.is_ok() {
                        std::future::pending::<()>().await;
                    }
                    break;
                }
                Message::Binary(b) => {
                    let reply = WsReply::refusal(format!(
                        "binary message of {} bytes ignored: commands are JSON text",
                        b.len()
                    ));
                    let text = WsServerText::Reply(Box::new(reply)).text();
                    if reply_tx.send(Out::Text(text)).await.is_err() {
                        break;
                    }
                    continue;
                }
                _ => continue,
            };
            let reply = match serde_json::from_str::<WsCommand>(&text) {
                Err(e) => WsReply::refusal(format!("bad command: {e}")),
                Ok(cmd) => {
                    let id = cmd.id();
                    let done = WsReply {
                        reply_to: id,
                        ok: true,
                        ..WsReply::default()
                    };
                    match worker.ask(cmd.into_command()).await {
                        Ok(Reply::State(info) | Reply::Preparing(info)) => WsReply {
                            state: Some(*info),
                            ..done
                        },
                        Ok(Reply::SpectrumStarted { id: sid, t, .. }) => WsReply {
                            spectrum_id: Some(sid),
                            t: Some(t),
                            ..done
                        },
                        Ok(_) => done,
                        Err(e) => WsReply {
                            ok: false,
                            error: Some(e.error),
                            status: Some(super::status_of(e.kind).as_u16()),
                            ..done
                        },
                    }
                }
            };
            let reply = WsServerText::Reply(Box::new(reply)).text();
            if reply_tx.send(Out::Text(reply)).await.is_err() {
                break;
            }
        }
    };

    tokio::select! {
        _ = send => {},
        _ = recv => {},
    }
}
