//! The probe: what is measured on a stepping world at each plate sample, the same for the
//! headless run, the lab's worker, the reproduction and the studies. One observation samples
//! the plate (refusing a diverged world), feeds the run statistics and the slip detector,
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

/// The measurements of a stepping world (see the module doc).
#[derive(Debug, Clone)]
pub(crate) struct Probe {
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
