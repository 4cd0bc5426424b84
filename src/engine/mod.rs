//! The engine, the lowest layer, in three parts:
//!
//! | folder | owns |
//! |---|---|
//! | [`state`] | the state and its set-up: the configuration (SPEC's defaults with units and bounds), the particles, the plates and their loading, the [`World`] that gathers them, the preparation of a sheared fault, the seedable generator |
//! | [`step`] | what advances the state: the contact law, the neighbour lists with their contact histories, the force pass, the grain phases, the shares of a step and their threads, and the [`Stepper`] (velocity Verlet, owning the step's working arrays and threads) |
//! | [`io`] | the state in and out of the program: state files, LAMMPS import and export, the shipped states and presets |
//!
//! May use: std, serde, nalgebra, flate2; its only threads are the step's own helper (no
//! thread pool: how many threads step a world is the explicit count of its `Stepper`). Names
//! nothing above it (measurements, lab, studies) and no async, web, recording or plotting
//! crate.

pub mod io;
pub mod state;
pub mod step;

pub use state::particles::{Body, Vec3};
pub use state::world::{GrainInit, Layout, Loads, World};
pub use step::stepper::Stepper;

/// A number for an error message: plain when of ordinary size, in exponent form otherwise (so
/// that 1e308 is not written out as 309 digits).
pub(crate) fn shown(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}
