//! The state and its set-up: the configuration with its defaults, units and validation
//! (`config`), the spheres as arrays (`particles`), the plates, back faces, drive and pressure
//! (`plates`), the [`World`](world::World) that gathers them with the contact list, the
//! preparation of a sheared fault (`prepare`) and the seedable generator it draws from (`rng`).
//!
//! May use: the engine's `step` (the world holds its neighbour list; preparation steps a world)
//! and `io` for nothing; std, serde, nalgebra.

pub mod config;
pub mod particles;
pub mod plates;
pub mod prepare;
pub mod rng;
pub mod world;
