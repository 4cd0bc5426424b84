//! The plate signals of a stepping world: one sample ([`PlateSample`]) and the statistics of
//! a run of them ([`PlateStats`]: mean Lz and μ_eff, the stuck share, the slips).

use super::slips::{SlipDetector, SlipEvent, SlipThresholds};
use crate::engine::World;
use anyhow::Result;
use serde::Serialize;

/// Header of `plate.csv`, exactly.
pub(crate) const PLATE_CSV_HEADER: &str =
    "t,x_top,y_top,z_top,lz,v_top_x,tether_x,spring_force,mu_eff,kinetic_energy,pressure";

/// The plate signals at one instant (units: d, time, k_m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct PlateSample {
    /// Time [time].
    pub t: f64,
    /// Top-plate centre of mass x (unwrapped) [d].
    pub x_top: f64,
    /// Top-plate y [d].
    pub y_top: f64,
    /// Top-plate z [d].
    pub z_top: f64,
    /// Fault width Lz [d].
    pub lz: f64,
    /// Top-plate x velocity [d/time].
    pub v_top_x: f64,
    /// Tether (spring far end) position [d].
    pub tether_x: f64,
    /// Spring force F [k_m d].
    pub spring_force: f64,
    /// μ_eff = F/(p₀ Lx Ly).
    pub mu_eff: f64,
    /// Translational kinetic energy of the grains [k_m d²].
    pub kinetic_energy: f64,
    /// Applied pressure p(t) [k_m/d].
    pub pressure: f64,
}

impl PlateSample {
    /// Sample a world, refusing a diverged one (non-finite plate position or grain energy).
    pub fn checked(w: &World) -> Result<Self> {
        let s = Self::of(w);
        if !s.x_top.is_finite() || !s.kinetic_energy.is_finite() {
            anyhow::bail!(
                "the simulation diverged at t = {} (non-finite plate state)",
                s.t
            );
        }
        Ok(s)
    }

    /// Sample a world.
    pub fn of(w: &World) -> Self {
        let t = w.time();
        Self {
            t,
            x_top: w.top.pos.x,
            y_top: w.top.pos.y,
            z_top: w.top.pos.z,
            lz: w.lz(),
            v_top_x: w.top.vel.x,
            tether_x: w.drive.tether_x(t),
            spring_force: w.spring_force(),
            mu_eff: w.mu_eff(),
            kinetic_energy: w.grain_kinetic_energy(),
            pressure: w.applied_pressure(),
        }
    }

    /// One CSV row matching [`PLATE_CSV_HEADER`].
    pub(crate) fn csv_row(&self) -> String {
        format!(
            "{:.4},{:.8},{:.8},{:.8},{:.8},{:.6e},{:.8},{:.8},{:.8},{:.6e},{:.8}",
            self.t,
            self.x_top,
            self.y_top,
            self.z_top,
            self.lz,
            self.v_top_x,
            self.tether_x,
            self.spring_force,
            self.mu_eff,
            self.kinetic_energy,
            self.pressure
        )
    }
}

/// Accumulates the plate statistics of a run.
#[derive(Debug, Clone)]
pub(crate) struct PlateStats {
    n: usize,
    sum_lz: f64,
    sum_mu: f64,
    /// Smallest and largest μ_eff so far.
    pub min_mu: f64,
    pub max_mu: f64,
    stuck: usize,
    stick_speed: f64,
    /// Slip detector fed with every sample.
    pub slips: SlipDetector,
}

impl PlateStats {
    /// Empty statistics for a world's configuration.
    pub fn new(w: &World) -> Self {
        let v = w.config.drive.velocity;
        Self {
            n: 0,
            sum_lz: 0.0,
            sum_mu: 0.0,
            min_mu: f64::INFINITY,
            max_mu: f64::NEG_INFINITY,
            stuck: 0,
            stick_speed: w.config.slips.stick_factor * v.abs(),
            slips: SlipDetector::new(SlipThresholds::new(&w.config.slips, v)),
        }
    }

    /// Add one sample; what it changed in the slips.
    pub fn push(&mut self, s: &PlateSample) -> Option<SlipEvent> {
        self.n += 1;
        self.sum_lz += s.lz;
        self.sum_mu += s.mu_eff;
        self.min_mu = self.min_mu.min(s.mu_eff);
        self.max_mu = self.max_mu.max(s.mu_eff);
        if s.v_top_x.abs() < self.stick_speed {
            self.stuck += 1;
        }
        self.slips
            .push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff)
    }

    /// Mean Lz [d].
    pub fn mean_lz(&self) -> f64 {
        self.sum_lz / self.n.max(1) as f64
    }
    /// Mean μ_eff.
    pub fn mean_mu(&self) -> f64 {
        self.sum_mu / self.n.max(1) as f64
    }
    /// Fraction of samples stuck.
    pub(crate) fn stick_fraction(&self) -> f64 {
        self.stuck as f64 / self.n.max(1) as f64
    }
}
