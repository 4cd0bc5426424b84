//! The measurements of the paper, on a stepping world's samples, on copies of the world
//! (replicas) or on recorded series, never changing the live world: plate samples and run
//! statistics, slips, replica spectra, the resonance scan on copies, velocity angles P(θ) and σ, backbone and rattlers,
//! grain windows (trajectories, ellipses, position spectra), D²_min; the fault's acoustics
//! (`acoustics`: ring-down and its fit, normal modes, seismogram, spectrogram and song); and
//! every CSV writer.
//!
//! May use: the engine; rustfft, serde, nalgebra, faer (the modes' eigensolver). Names nothing above it (lab, studies) and no async,
//! web, recording or plotting crate.

pub mod acoustics;
pub mod angles;
pub mod cores;
pub mod csv;
pub mod d2min;
pub mod plate;
pub mod probe;
pub mod rattlers;
pub mod replicas;
pub mod scan;
pub mod slips;
pub mod spectral_figures;
pub mod spectrum;
pub mod trigger;
pub mod window;
