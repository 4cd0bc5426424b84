//! # fault-lab
//!
//! A 3D discrete-element model of a sheared granular fault (Giacco, de Arcangelis, Pica
//! Ciamarra, Lippiello, "Synchronized oscillations and acoustic fluidization in confined
//! granular materials"): spheres between two rough rigid plates, the top plate pressed by a
//! constant pressure and dragged by a spring pulled at constant speed.
//!
//! Units: mass in grain mass m, length in grain diameter d, time in sqrt(m/k_m).
//!
//! Data flows one way: [`config`] → [`sim::World`] → run loops ([`run`]) → outputs; the
//! analysis ([`analysis`]) works on copies and recorded series, never on the live world.

pub mod analysis;
pub mod cli;
pub mod config;
pub mod figures;
pub mod record;
pub mod reproduce;
pub mod run;
pub mod server;
pub mod shipped;
pub mod sim;
pub mod sweep;
pub mod worker;

pub use config::Config;
pub use sim::World;
