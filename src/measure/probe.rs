//! The probe: what is measured on a stepping world at each plate sample, the same for the
//! headless run, the lab's worker, the reproduction and the studies. One observation samples
//! the plate (refusing a diverged world, and one that broke a physical invariant: [`Watch`]),
//! feeds the run statistics and the slip detector,
//! adds the contacts to the rattler window (reclassifying the grains when it is full) and, at
//! its cadence, takes P(θ) and σ of the backbone grains' velocities.

use super::angles::{angle_stats, AngleStats};
use super::plate::{PlateSample, PlateStats};
use super::rattlers::{class_stats, ClassStats, RattlerClassifier, RattlerRule};
use super::slips::{SlipDetector, SlipEvent};
use crate::engine::World;
use anyhow::Result;

/// Interval of the plate samples [time].
pub const SAMPLE_EVERY: f64 = 0.1;
/// Samples per rattler-classification window (5 time units).
pub(crate) const CLASS_WINDOW: u32 = 50;
/// Bins of P(θ) over 0–90° (5° each).
pub(crate) const ANGLE_BINS: usize = 18;

/// What a probe measures beside the plate and the slips.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ProbeOptions {
    /// Classify the grains into backbone and rattlers (every [`CLASS_WINDOW`] samples).
    pub classes: bool,
    /// Take σ every this many samples, counting the state the probe was made on as sample 1
    /// (needs `classes`).
    pub sigma_every: Option<usize>,
}

/// One observation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Observation {
    /// The plate sample.
    pub sample: PlateSample,
    /// A slip that started or ended with it.
    pub slip: Option<SlipEvent>,
    /// (t, σ [deg²], standard deviation [deg]) of the backbone, when taken.
    pub sigma: Option<(f64, f64, f64)>,
}

/// Loosest packing fraction a confined layer may reach before the watch calls it flown
/// apart (random loose packing is about 0.55; a gas of grains under no load has none).
pub(crate) const LOOSEST_PACKING: f64 = 0.2;

/// The physical invariants a running fault keeps, watched at every plate sample: the top
/// plate above the bottom plate, the layer no looser than [`LOOSEST_PACKING`] (L_z below
/// the height of its grains' volume at that packing, plus the plates' roughness), every
/// grain between the back faces (within a diameter) and no grain faster than the time step
/// resolves (a tenth of the smallest radius per step). A run that breaks one is stopped with
/// the reason: it has flown apart or been crushed, and nothing it measures means anything.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Watch {
    lz_max: f64,
    v_max: f64,
    margin: f64,
}

impl Watch {
    pub(crate) fn of(w: &World) -> Self {
        let s = &w.config.system;
        let volume: f64 = w.particles.radius[..w.n_grains]
            .iter()
            .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
            .sum();
        Self {
            lz_max: volume / (LOOSEST_PACKING * w.bx.lx * w.bx.ly)
                + 2.0 * (s.plate_roughness + s.plate_sphere_diameter),
            v_max: 0.1 * 0.5 * s.min_grain_diameter() / w.dt(),
            margin: s.max_grain_diameter(),
        }
    }

    /// Whether `w` keeps the invariants; the error says which it broke, and when.
    pub(crate) fn check(&self, w: &World) -> Result<()> {
        let (t, lz) = (w.time(), w.lz());
        if lz <= 0.0 {
            anyhow::bail!(
                "the fault was crushed at t = {t:.3}: the top plate went below the bottom plate (L_z = {lz:.3} d)"
            );
        }
        if lz > self.lz_max {
            anyhow::bail!(
                "the layer flew apart at t = {t:.3}: L_z = {lz:.2} d, more than the {:.1} d of its grains at a packing of {LOOSEST_PACKING}",
                self.lz_max
            );
        }
        let (zb, zt) = (w.bottom.face_z - self.margin, w.top.face_z() + self.margin);
        let p = &w.particles;
        for g in 0..w.n_grains {
            let z = p.pos[g].z;
            if !(zb..=zt).contains(&z) {
                anyhow::bail!(
                    "grain {g} left the fault at t = {t:.3}: z = {z:.3} d, outside the back faces ({zb:.3} … {zt:.3})"
                );
            }
            let v = p.vel[g].norm();
            if v > self.v_max {
                anyhow::bail!(
                    "grain {g} moves at {v:.3e} d/time at t = {t:.3}, faster than dt = {} resolves ({:.3e}): the run diverged",
                    w.dt(),
                    self.v_max
                );
            }
        }
        Ok(())
    }
}

/// The measurements of a stepping world (see the module doc).
#[derive(Debug, Clone)]
pub(crate) struct Probe {
    watch: Watch,
    opts: ProbeOptions,
    stats: PlateStats,
    classes: RattlerClassifier,
    rattlers: Vec<bool>,
    class_stats: Option<ClassStats>,
    samples: usize,
}

impl Probe {
    /// A probe for `w`'s configuration; nothing observed yet.
    pub fn new(w: &World, opts: ProbeOptions) -> Self {
        Self {
            watch: Watch::of(w),
            opts,
            stats: PlateStats::new(w),
            classes: RattlerClassifier::new(w.n_grains, RattlerRule::default()),
            rattlers: vec![false; w.n_grains],
            class_stats: None,
            samples: 1,
        }
    }

    /// Observe `w` at a plate sample (see the module doc). A diverged world (non-finite
    /// plate state or grain energy) is an error and changes nothing.
    pub(crate) fn observe(&mut self, w: &World) -> Result<Observation> {
        let sample = PlateSample::checked(w)?;
        self.watch.check(w)?;
        let slip = self.stats.push(&sample);
        self.samples += 1;
        if self.opts.classes {
            self.add_contacts(w);
        }
        let sigma = match self.opts.sigma_every {
            Some(k) if self.opts.classes && self.samples.is_multiple_of(k) => {
                let a = self.angles(w);
                Some((w.time(), a.sigma, a.std_dev))
            }
            _ => None,
        };
        Ok(Observation {
            sample,
            slip,
            sigma,
        })
    }

    /// Add `w`'s contacts to the rattler window without a plate sample (the state a run starts
    /// from, before its first step); true when the window was full and the grains were
    /// reclassified.
    pub(crate) fn add_contacts(&mut self, w: &World) -> bool {
        self.classes.push(w);
        if self.classes.samples() >= CLASS_WINDOW {
            self.rattlers = self.classes.rattlers();
            self.class_stats = Some(class_stats(w, &self.rattlers));
            self.classes.reset();
            return true;
        }
        false
    }

    /// P(θ) and σ of `w`'s backbone grains (by the latest classification).
    pub fn angles(&self, w: &World) -> AngleStats {
        let p = &w.particles;
        angle_stats(
            (0..w.n_grains)
                .filter(|&i| !self.rattlers[i])
                .map(|i| &p.vel[i]),
            ANGLE_BINS,
        )
    }

    /// The run statistics so far.
    pub(crate) fn stats(&self) -> &PlateStats {
        &self.stats
    }

    /// The slip detector.
    pub fn slips(&self) -> &SlipDetector {
        &self.stats.slips
    }

    /// The latest classification: true for rattlers (all backbone before the first window).
    pub fn rattlers(&self) -> &[bool] {
        &self.rattlers
    }

    /// Backbone and rattler statistics of the latest window.
    pub(crate) fn class_stats(&self) -> Option<ClassStats> {
        self.class_stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The watch passes the shipped state and stops each way a run flies apart or is crushed:
    /// the top plate below the bottom one, the layer three times as tall as its grains at the
    /// loosest packing allow, a grain outside the back faces, a grain faster than dt resolves.
    #[test]
    fn the_watch_stops_a_fault_that_flies_apart_or_is_crushed() {
        let w0 = crate::engine::io::shipped::default_world().unwrap();
        let watch = Watch::of(&w0);
        watch
            .check(&w0)
            .expect("the shipped state keeps the invariants");
        let broken = |f: &dyn Fn(&mut World)| {
            let mut w = w0.clone();
            f(&mut w);
            watch.check(&w).unwrap_err().to_string()
        };
        let lz = w0.lz();
        assert!(broken(&|w| w.top.pos.z -= 2.0 * lz).contains("crushed"));
        assert!(broken(&|w| w.top.pos.z += 3.0 * watch.lz_max).contains("flew apart"));
        assert!(
            broken(&|w| w.particles.pos[3].z = w.bottom.face_z - 5.0).contains("left the fault")
        );
        assert!(broken(&|w| w.particles.vel[3].x = 2.0 * watch.v_max).contains("diverged"));
    }
}
