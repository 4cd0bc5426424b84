//! The engine, the lowest layer: the configuration (`config`, SPEC's defaults with units and
//! bounds), the data (`particles`, `plates`, `neighbor` with its contact histories, gathered
//! in `world::World`), the algorithms that advance it (`contact` law, the two-thread step of
//! `force_pass`, `grain_phase` and `duo`, velocity Verlet in `world`), preparation, state
//! files, LAMMPS import/export and the shipped presets.
//!
//! May use: std, serde, nalgebra, flate2; its only threads are the step's own helper (no
//! thread pool: how many threads step a world is its explicit `step_threads`). Names nothing
//! above it (measurements, lab, studies) and no async, web, recording or plotting crate.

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
pub mod world;

pub use particles::{Body, Vec3};
pub use world::{GrainInit, Layout, Loads, World};
