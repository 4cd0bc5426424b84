//! The fault's acoustics, measured on copies and recorded series (never on the live world):
//!
//! | file | owns |
//! |---|---|
//! | `fit` | damped sinusoids fitted to a sampled signal (matrix pencil on an SVD): ω, Γ, Q, amplitude, phase and an error per mode |
//! | `ringdown` | the ring-down: a stick state's copy with the drive stopped, knocked, its plates' normal forces and motion recorded and fitted; ω_ring over states |
//! | `seismogram` | a plate's normal force as a trace with its time base, its running spectrogram and the song figures (song share, song amplitude) |
//! | `modes_la` | the linear algebra of the normal modes: stiffness, mass and damping matrices of a contact network, the generalised symmetric eigenproblem, per-mode figures |
//! | `cycle` | the song along the stick-slip cycle: figures binned by the time to the next slip and since the last (mean ± se over slips), a replica's Ĉ near ω_ring under Eq. (2), its fluctuation and its z-components |
//! | `modes` | the normal modes of a stuck state: the engine's contact list linearised into `modes_la`'s network, the modes a ring-down excites, the ring they play at the seismometer beside the state's own ring-down |
//! | `synthesis` | the modal synthesis: the bottom plate's normal force after a knock summed over the modes (each mode's drive, damping and coupling to the wall) |
//!
//! May use: the engine (its state, forces and contact list, read only) and the measurements
//! beside it (`scan`'s stick states, `spectrum`'s Ĉ, `cores`); nalgebra, faer, rustfft.
//! Names nothing above the measurements.

pub mod cycle;
pub mod fit;
pub mod modes;
pub mod modes_la;
pub mod ringdown;
pub mod seismogram;
pub mod synthesis;
