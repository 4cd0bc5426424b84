//! Wire formats of the lab: the binary WebSocket frame and the JSON command messages.
//!
//! **Binary frame** (one WebSocket binary message per published frame), little-endian:
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `FLF1` |
//! | 4..8 | u32 header length H |
//! | 8..8+H | header: UTF-8 JSON of [`crate::lab::api::Frame`] plus `"n"` (grain count) |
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

use crate::lab::api::{Frame, PerturbRequest};
use serde::Deserialize;

/// Magic of a binary frame.
pub(crate) const FRAME_MAGIC: &[u8; 4] = b"FLF1";

/// Encode a frame as one binary message.
pub(crate) fn encode_frame(f: &Frame) -> Vec<u8> {
    let mut header = serde_json::to_value(f).unwrap_or_default();
    if let Some(obj) = header.as_object_mut() {
        obj.insert("n".into(), serde_json::Value::from(f.speeds.len()));
    }
    let h = serde_json::to_vec(&header).unwrap_or_default();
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

/// A command sent by a client over the WebSocket.
#[derive(Debug, Clone, Deserialize)]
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
        amplitude: f64,
        #[serde(default)]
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
