//! A job's budget: the most work and memory a kind of background work states before it
//! starts (`lab::jobs`), and the estimate of a world copy's memory it is counted in.
//!
//! May use: the engine.

use crate::engine::World;

/// A job's most work: simulated grain-steps of its copies and the memory it may take. Every
/// kind states it before it starts; the request's own bounds keep it finite.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct JobBudget {
    /// Grain-steps it steps at most (grains × steps, summed over its copies) [count].
    pub grain_steps: f64,
    /// Memory it holds at most beyond the live world [bytes].
    pub memory_bytes: f64,
    /// Threads it runs on [count].
    pub threads: usize,
}

/// Memory of one copy of `w` [bytes]: the spheres' arrays (about 180 bytes a sphere) and its
/// contact history and neighbour lists (up to about a dozen contacts of about 48 bytes a
/// sphere), rounded up to 1 KiB a sphere; an upper estimate, not a measurement.
pub fn copy_bytes(w: &World) -> usize {
    const BYTES_PER_SPHERE: usize = 1024;
    w.particles().len() * BYTES_PER_SPHERE
}
