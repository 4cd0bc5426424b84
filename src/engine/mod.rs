//! The engine, the lowest layer: the configuration (`config`, SPEC's defaults with units and
//! bounds), the data (`particles`, `plates`, `neighbor` with its contact histories, gathered
//! in `world::World`, the state), the algorithms that advance it (`contact` law, the
//! two-thread step of `force_pass`, `grain_phase`, `duo` and `shares`, velocity Verlet in
//! `stepper::Stepper`, which owns the step's working arrays and threads), preparation, state
//! files, LAMMPS import/export and the shipped presets.
//!
//! May use: std, serde, nalgebra, flate2; its only threads are the step's own helper (no
//! thread pool: how many threads step a world is the explicit count of its `Stepper`). Names
//! nothing above it (measurements, lab, studies) and no async, web, recording or plotting
//! crate.

pub mod config;
pub mod contact;
pub mod duo;
pub mod force_pass;
pub mod grain_phase;
pub mod lammps;
pub mod lammps_export;
pub mod neighbor;
pub mod particles;
pub mod plates;
pub mod prepare;
pub mod rng;
pub(crate) mod shares;
pub mod shipped;
pub mod state_io;
pub mod stepper;
pub mod world;

pub use particles::{Body, Vec3};
pub use stepper::Stepper;
pub use world::{GrainInit, Layout, Loads, World};
