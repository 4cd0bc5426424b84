//! The protocol of the reproduction: durations, replica cadence and windows, full and quick.

use super::*;

/// Sizes of the protocol.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Protocol {
    /// Main run length [time].
    pub duration: f64,
    /// Interval between replicas [time].
    pub spectrum_every: f64,
    /// Replica window T_w [time].
    pub window: f64,
    /// Checkpoint interval [time].
    pub checkpoint_every: f64,
    /// Grain window length (trajectories) [time] and sampling [time].
    pub grain_window: f64,
    pub grain_every: f64,
    /// Window of the grain × ω map [time] and its sampling [time].
    pub map_window: f64,
    pub map_every: f64,
    /// Window over which P(θ) is averaged at each time [time].
    pub angle_window: f64,
}

impl Protocol {
    /// The full protocol (about six minutes on 2 cores).
    pub fn full() -> Self {
        Self {
            duration: 1300.0,
            spectrum_every: 5.0,
            window: 40.0,
            checkpoint_every: 25.0,
            grain_window: 4.0,
            grain_every: 0.01,
            map_window: 20.0,
            map_every: 0.05,
            angle_window: 1.0,
        }
    }
    /// A demonstration run of about a minute: a shorter run, fewer and shorter replicas.
    pub fn quick() -> Self {
        Self {
            duration: 650.0,
            spectrum_every: 20.0,
            window: 20.0,
            checkpoint_every: 25.0,
            grain_window: 3.0,
            grain_every: 0.01,
            map_window: 10.0,
            map_every: 0.05,
            angle_window: 1.0,
        }
    }
}
