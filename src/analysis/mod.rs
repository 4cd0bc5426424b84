//! Measurements of the paper, computed on copies of the world (replicas) or on recorded
//! series, never on the live world: slips, replica spectra, velocity angles, backbone and
//! rattlers, grain windows (trajectories, ellipses, position spectra) and D²_min.

pub mod angles;
pub mod d2min;
pub mod rattlers;
pub mod replicas;
pub mod slips;
pub mod spectral_figures;
pub mod spectrum;
pub mod window;
