//! The lab: the worker thread that owns the live world (`worker`), the HTTP/WebSocket server
//! that talks to it through channels only (`server`), the Rerun recorder (`recorder`) and
//! reader (`recording`), and the resonance scan on copies beside the live world (`scan`).
//!
//! May use: the engine and the measurements; tokio, axum, tower-http, rerun. Names nothing
//! of the studies or the command line.

pub mod api;
pub mod error;
pub mod recorder;
pub mod recording;
pub mod scan;
pub mod server;
pub(crate) mod viewer_sink;
pub mod worker;
