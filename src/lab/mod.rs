//! The lab: the worker thread that owns the live world (`worker`), the HTTP/WebSocket server
//! that talks to it through channels only (`server`), the Rerun recorder (`recorder`), the layout its
//! recordings open with (`blueprint`) and their reader (`recording`), the background work on
//! copies beside the live world behind one interface (`jobs`: the replica spectrum, the
//! resonance scan, the knock, the mode shown on the grains, the twin faults), the response
//! meter (`meter`), the live seismogram's spectrogram (`song`) and the shapes the API's
//! schemas share (`shapes`).
//!
//! May use: the engine and the measurements; tokio, axum, tower-http, rerun. Names nothing
//! of the studies or the command line.

pub mod api;
pub mod blueprint;
pub mod error;
pub mod jobs;
pub mod meter;
pub mod recorder;
pub mod recording;
pub mod server;
pub mod shapes;
pub mod song;
pub(crate) mod viewer_sink;
pub mod worker;
