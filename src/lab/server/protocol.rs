//! Wire formats of the lab: the binary WebSocket frame and the JSON command messages.
//!
//! **Binary frame** (one WebSocket binary message per published frame), little-endian:
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `FLF1` |
//! | 4..8 | u32 header length H |
//! | 8..8+H | header: UTF-8 JSON of [`crate::lab::api::Frame`] (its `n`: the grain count) |
//! | pad | zero bytes up to a multiple of 4 |
//! | 3n × f32 | grain positions x, y, z [d] (x, y wrapped into the box) |
//! | n × f32 | grain speeds [d/time] |
//! | n × u8 | grain class: 0 backbone, 1 rattler |
//!
//! **Text messages** from the server are JSON events (`{"event": "slip_start", …}`, see
//! [`crate::lab::api::Event`]), replies to commands (`{"reply_to": id, "ok": bool, …}`) and
//! `{"event": "lagged", "skipped": k}` when this client fell behind on events.
//!
//! **Commands** a client may send as text: `{"id": 1, "cmd": "start" | "pause" | "state" |
//! "stop_perturb" | "spectrum"}`, `{"cmd": "perturb", "amplitude": 0.05, "omega": 4.4,
//! "form": "compressive"}`, `{"cmd": "speed", "real_time_factor": 20}`.

use crate::lab::api::{Event, Frame, PerturbRequest, StateInfo};
use serde::{Deserialize, Serialize};

/// Magic of a binary frame.
pub(crate) const FRAME_MAGIC: &[u8; 4] = b"FLF1";

/// Encode a frame as one binary message.
pub(crate) fn encode_frame(f: &Frame) -> Vec<u8> {
    let h = serde_json::to_vec(f).unwrap_or_default();
    let n = f.speeds.len();
    let mut out = Vec::with_capacity(16 + h.len() + 17 * n);
    out.extend_from_slice(FRAME_MAGIC);
    out.extend_from_slice(&(h.len() as u32).to_le_bytes());
    out.extend_from_slice(&h);
    while out.len() % 4 != 0 {
        out.push(0);
    }
    for v in f.positions.iter().chain(&f.speeds) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&f.classes);
    out
}

/// A decoded binary frame (used by tests and tools).
#[derive(Debug, Clone)]
pub struct DecodedFrame {
    /// The JSON header.
    pub header: serde_json::Value,
    /// Positions, 3 per grain.
    pub positions: Vec<f32>,
    /// Speeds.
    pub speeds: Vec<f32>,
    /// Classes.
    pub classes: Vec<u8>,
}

/// Decode a binary frame; `None` if malformed.
pub fn decode_frame(b: &[u8]) -> Option<DecodedFrame> {
    if b.len() < 8 || &b[..4] != FRAME_MAGIC {
        return None;
    }
    let h = u32::from_le_bytes(b[4..8].try_into().ok()?) as usize;
    let header: serde_json::Value = serde_json::from_slice(b.get(8..8 + h)?).ok()?;
    let n = header.get("n")?.as_u64()? as usize;
    let mut at = (8 + h).next_multiple_of(4);
    let mut floats = |k: usize| -> Option<Vec<f32>> {
        let s = b.get(at..at + 4 * k)?;
        at += 4 * k;
        Some(
            s.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        )
    };
    let positions = floats(3 * n)?;
    let speeds = floats(n)?;
    let classes = b.get(at..at + n)?.to_vec();
    if at + n != b.len() {
        return None;
    }
    Some(DecodedFrame {
        header,
        positions,
        speeds,
        classes,
    })
}

/// A text message from the server: an event, the note that this client missed events, or
/// the reply to a command.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub(crate) enum WsServerText {
    /// Something happened (every client hears it).
    Event(Event),
    /// This client fell behind and missed events.
    Lagged(Lagged),
    /// The answer to this client's command.
    Reply(Box<WsReply>),
}

/// `{"event": "lagged", "skipped": k}`: this client missed `skipped` events.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub(crate) enum Lagged {
    /// Events this client missed.
    Lagged { skipped: u64 },
}

/// The reply to a command (`reply_to`: its `id`).
#[derive(Debug, Clone, Default, Serialize, utoipa::ToSchema)]
pub(crate) struct WsReply {
    /// The command's `id` (null: none, or a message that was no command).
    #[schema(required = true)]
    pub reply_to: Option<u64>,
    /// Done, or refused.
    pub ok: bool,
    /// The state after the command (start, pause, state, perturb, stop_perturb, speed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<StateInfo>,
    /// The spectrum started (spectrum).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spectrum_id: Option<u64>,
    /// Its replica's start time [time units].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Why the command was refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The HTTP status the same request would have had.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<u16>,
}

impl WsReply {
    /// A refusal of a message that was no command.
    pub(crate) fn refusal(error: String) -> Self {
        Self {
            error: Some(error),
            ..Self::default()
        }
    }
}

impl WsServerText {
    /// The message as JSON text.
    pub(crate) fn text(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// A command sent by a client over the WebSocket.
#[derive(Debug, Clone, Deserialize, utoipa::ToSchema)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub(crate) enum WsCommand {
    /// Run.
    Start {
        #[serde(default)]
        id: Option<u64>,
    },
    /// Pause.
    Pause {
        #[serde(default)]
        id: Option<u64>,
    },
    /// Report the state.
    State {
        #[serde(default)]
        id: Option<u64>,
    },
    /// Perturbation on or changed.
    Perturb {
        #[serde(default)]
        id: Option<u64>,
        #[schema(minimum = 0.0, maximum = 0.2)]
        amplitude: f64,
        #[serde(default)]
        #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
        omega: Option<f64>,
        #[serde(default)]
        form: Option<crate::engine::state::config::PerturbationForm>,
    },
    /// Perturbation off.
    StopPerturb {
        #[serde(default)]
        id: Option<u64>,
    },
    /// Replica spectrum now.
    Spectrum {
        #[serde(default)]
        id: Option<u64>,
    },
    /// Simulation speed.
    Speed {
        #[serde(default)]
        id: Option<u64>,
        #[schema(minimum = 0.01, maximum = 10000.0)]
        real_time_factor: Option<f64>,
    },
}

impl WsCommand {
    /// The client's id for the reply.
    pub fn id(&self) -> Option<u64> {
        match self {
            Self::Start { id }
            | Self::Pause { id }
            | Self::State { id }
            | Self::Perturb { id, .. }
            | Self::StopPerturb { id }
            | Self::Spectrum { id }
            | Self::Speed { id, .. } => *id,
        }
    }

    /// As a worker command.
    pub(crate) fn into_command(self) -> crate::lab::worker::Command {
        use crate::lab::worker::Command as C;
        match self {
            Self::Start { .. } => C::Start,
            Self::Pause { .. } => C::Pause,
            Self::State { .. } => C::State,
            Self::Perturb {
                amplitude,
                omega,
                form,
                ..
            } => C::Perturb(PerturbRequest {
                amplitude,
                omega,
                form,
            }),
            Self::StopPerturb { .. } => C::StopPerturb,
            Self::Spectrum { .. } => C::Spectrum(Default::default()),
            Self::Speed {
                real_time_factor, ..
            } => C::Speed(real_time_factor),
        }
    }
}
