//! What advances the state by one step: the contact law (`contact`), the two-level neighbour
//! lists that hold the contact histories (`neighbor`), the contact force pass over the list
//! (`force_pass`), the grain phases of velocity Verlet (`grain_phase`), the shares of a
//! step and their invariant (`shares`), the threads of a step (`crew`), and the
//! [`Stepper`](stepper::Stepper) that owns the working arrays and runs them in order.
//!
//! May use: the engine's `state`; std, nalgebra. Its only threads are `crew`'s helpers.

pub mod contact;
pub mod crew;
pub mod force_pass;
pub mod grain_phase;
pub mod neighbor;
pub mod shares;
pub mod stepper;
