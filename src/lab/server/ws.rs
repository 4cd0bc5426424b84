//! The WebSocket session: frames (binary, latest only: a slow client skips frames) and events
//! (JSON text; a lagging client is told how many it missed) out; commands (JSON text) in.
//! Sending and receiving are two tasks joined by `select!`, so a stalled client blocks only
//! itself.

use super::protocol::{encode_frame, WsCommand};
use super::AppState;
use crate::lab::worker::Reply;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use tokio::sync::{broadcast, mpsc};

pub(super) async fn upgrade(State(s): State<AppState>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(64 * 1024)
        .on_upgrade(move |socket| session(socket, s))
}

async fn session(socket: WebSocket, s: AppState) {
    let (mut sink, mut stream) = socket.split();
    let (reply_tx, mut reply_rx) = mpsc::channel::<String>(32);
    let mut frames = s.worker.frames.clone();
    let mut events = s.worker.events.subscribe();
    let mut shutdown = s.shutdown.clone();
    frames.mark_changed();

    let send = async move {
        loop {
            let msg = tokio::select! {
                changed = frames.changed() => {
                    if changed.is_err() { break; }
                    let f = frames.borrow_and_update().clone();
                    Message::Binary(encode_frame(&f).into())
                }
                ev = events.recv() => match ev {
                    Ok(e) => Message::Text(serde_json::to_string(&e).unwrap_or_default().into()),
                    Err(broadcast::error::RecvError::Lagged(k)) => {
                        Message::Text(serde_json::json!({"event": "lagged", "skipped": k}).to_string().into())
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                },
                r = reply_rx.recv() => match r {
                    Some(text) => Message::Text(text.into()),
                    None => break,
                },
                _ = shutdown.changed() => break,
            };
            if sink.send(msg).await.is_err() {
                break;
            }
        }
        let _ = sink.send(Message::Close(None)).await;
    };

    let worker = s.worker.clone();
    let recv = async move {
        while let Some(Ok(msg)) = stream.next().await {
            let text = match msg {
                Message::Text(t) => t.to_string(),
                Message::Close(_) => break,
                Message::Binary(b) => {
                    let reply = serde_json::json!({"reply_to": null, "ok": false,
                        "error": format!("binary message of {} bytes ignored: commands are JSON text", b.len())});
                    if reply_tx.send(reply.to_string()).await.is_err() {
                        break;
                    }
                    continue;
                }
                _ => continue,
            };
            let reply = match serde_json::from_str::<WsCommand>(&text) {
                Err(e) => {
                    serde_json::json!({"reply_to": null, "ok": false, "error": format!("bad command: {e}")})
                }
                Ok(cmd) => {
                    let id = cmd.id();
                    match worker.ask(cmd.into_command()).await {
                        Ok(Reply::State(info)) => {
                            serde_json::json!({"reply_to": id, "ok": true, "state": info})
                        }
                        Ok(Reply::SpectrumStarted { id: sid, t }) => {
                            serde_json::json!({"reply_to": id, "ok": true, "spectrum_id": sid, "t": t})
                        }
                        Ok(Reply::Preparing(info)) => {
                            serde_json::json!({"reply_to": id, "ok": true, "state": info})
                        }
                        Ok(_) => serde_json::json!({"reply_to": id, "ok": true}),
                        Err(e) => {
                            serde_json::json!({"reply_to": id, "ok": false, "error": e.error, "status": super::status_of(e.kind).as_u16()})
                        }
                    }
                }
            };
            if reply_tx.send(reply.to_string()).await.is_err() {
                break;
            }
        }
    };

    tokio::select! {
        _ = send => {},
        _ = recv => {},
    }
}
