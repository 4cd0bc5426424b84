//! The state in and out of the program: the versioned binary state files (`state_io`), LAMMPS
//! data files and decks in (`lammps`) and out (`lammps_export`), and the prepared states that
//! ship inside the binary with the presets built on them (`shipped`).
//!
//! May use: the engine's `state` and `step`; std, serde, flate2.

pub mod lammps;
pub mod lammps_export;
pub mod shipped;
pub mod state_io;
