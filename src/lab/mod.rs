//! The lab: the worker thread that owns the live world (`worker`), the HTTP/WebSocket server
//! that talks to it through channels only (`server`), the Rerun recorder (`recorder`), the layout its
//! recordings open with (`blueprint`) and their reader (`recording`), and the work on copies beside the live world: the resonance scan
//! (`scan`), the knock (`knock`) and the mode shown on the grains (`mode`); the live seismogram's spectrogram (`song`).
//!
//! May use: the engine and the measurements; tokio, axum, tower-http, rerun. Names nothing
//! of the studies or the command line.

pub mod api;
pub mod blueprint;
pub mod error;
pub mod knock;
pub mod meter;
pub mod mode;
pub mod recorder;
pub mod recording;
pub mod scan;
pub mod server;
pub mod song;
pub mod twins;
pub(crate) mod viewer_sink;
pub mod worker;
