//! The fault engine: data (`particles`, `plates`, `neighbor` with its contact histories,
//! gathered in `world::World`) and the algorithms that advance it (`contact` law, velocity
//! Verlet in `world`), plus preparation, state files and LAMMPS import/export.
//!
//! Nothing in `sim` knows about the server, the recorder or the analysis.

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
pub mod state_io;
pub mod world;

pub use particles::{Body, Vec3};
pub use world::{GrainInit, Layout, Loads, World};
