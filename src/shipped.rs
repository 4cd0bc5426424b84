//! The prepared default state that ships with the program (N = 1100, seed 12345, sheared and
//! handed over to k_m = 1, V = 0.01), so that `run`, `bench` and the lab start at once.
//! Regenerate it with `fault-lab prepare --out assets/default.flstate`. Its grains are
//! numbered bottom-up (as `prepare` leaves them; the state of session 2 renumbered with
//! `World::number_grains_by_height`, the same grains in the same motion).

use crate::sim::state_io::{self, StateError};
use crate::sim::World;

/// The compressed state file, embedded in the binary.
pub const DEFAULT_STATE: &[u8] = include_bytes!("../assets/default.flstate");

/// The shipped default world.
pub fn default_world() -> Result<World, StateError> {
    state_io::from_bytes(DEFAULT_STATE)
}
