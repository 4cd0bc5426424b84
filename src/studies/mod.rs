//! The studies, headless: a run of a world for a duration (`run`), the paper's reproduction
//! (`reproduce`), parameter studies and resonance scans (`sweep`), triggering on twin copies (`trigger`), the song along the
//! stick-slip cycle (`cycle`), and the figures they draw (`figures`, `acoustics`).
//!
//! May use: the engine and the measurements; plotters, indicatif. Names nothing of the lab
//! (worker, server, recorder) or the command line.

pub mod acoustics;
pub mod cycle;
pub mod figures;
pub mod reproduce;
pub mod run;
pub mod sweep;
pub mod trigger;
