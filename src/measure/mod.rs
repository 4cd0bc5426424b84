//! The measurements of the paper, on a stepping world's samples, on copies of the world
//! (replicas) or on recorded series, never changing the live world: plate samples and run
//! statistics, slips, replica spectra, the resonance scan on copies, velocity angles P(θ) and σ, backbone and rattlers,
//! grain windows (trajectories, ellipses, position spectra), D²_min; the fault's acoustics
//! (`acoustics`: ring-down and its fit, normal modes, seismogram, spectrogram and song); and
//! every CSV writer.
//!
//! May use: the engine; rustfft, serde, nalgebra, faer (the modes' eigensolver). Names nothing above it (lab, studies) and no async,
//! web, recording or plotting crate.

/// Most steps any measurement on a copy takes between two looks at its cancel flag: a
/// cancelled spectrum, scan, knock, mode search or trigger copy stops within this many steps
/// (one plate sample is 100 steps at SPEC's dt).
pub const CANCEL_STEPS: u64 = 1_000;

pub(crate) use crate::engine::shown;

/// Serde of a number that may be NaN or infinite (a z-score over a zero spread, the spread of
/// fewer than two): written as JSON `null`, as serde_json writes such numbers anyway, and read
/// back from `null` as NaN, so that a result written is a result that reads.
pub(crate) mod maybe_nan {
    use serde::{Deserialize, Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

pub mod acoustics;
pub mod angles;
pub mod cores;
pub mod csv;
pub mod d2min;
pub mod plate;
pub mod probe;
pub mod rattlers;
pub mod replicas;
pub mod response;
pub mod scan;
pub mod slips;
pub mod spectral_figures;
pub mod spectrum;
pub mod trigger;
pub mod window;
