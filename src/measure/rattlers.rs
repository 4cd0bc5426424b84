//! Backbone and rattlers.
//!
//! Rule: at each sample a grain's force-bearing contacts are its touching pairs (grains or
//! plate spheres) whose normal overlap exceeds `min_overlap` (default 1e-6 d, i.e. a normal
//! force k_n δ above 2e-3 k_m d, far below the mean contact force ~0.1). Over a window of
//! samples, a grain is a **rattler** if in more than `max_loose_fraction` (default ½) of the
//! samples it had fewer than `min_contacts` (default 2) such contacts: it spends most of the
//! window out of contact, or touching one neighbour only, which cannot hold it against load.
//! All other grains form the **backbone**.

use crate::engine::World;
use serde::{Deserialize, Serialize};

/// Parameters of the rattler rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RattlerRule {
    /// Overlap above which a contact bears force [d].
    pub min_overlap: f64,
    /// Fewer force-bearing contacts than this make a sample "loose".
    pub min_contacts: u32,
    /// A grain loose in more than this fraction of the window is a rattler.
    pub max_loose_fraction: f64,
}

impl Default for RattlerRule {
    fn default() -> Self {
        Self {
            min_overlap: 1e-6,
            min_contacts: 2,
            max_loose_fraction: 0.5,
        }
    }
}

/// Force-bearing contact count of every grain now.
pub fn contact_counts(w: &World, min_overlap: f64) -> Vec<u32> {
    let p = &w.particles;
    let mut c = vec![0u32; w.n_grains];
    for (&i, &j) in w.neighbors.pair_i.iter().zip(&w.neighbors.pair_j) {
        let (i, j) = (i as usize, j as usize);
        let d = w.bx.min_image(p.pos[i] - p.pos[j]).norm();
        if p.radius[i] + p.radius[j] - d > min_overlap {
            c[i] += 1;
            if j < w.n_grains {
                c[j] += 1;
            }
        }
    }
    c
}

/// Accumulates loose samples per grain over a window.
#[derive(Debug, Clone)]
pub struct RattlerClassifier {
    /// The rule.
    pub rule: RattlerRule,
    loose: Vec<u32>,
    samples: u32,
}

impl RattlerClassifier {
    /// An empty window for n grains.
    pub fn new(n: usize, rule: RattlerRule) -> Self {
        Self {
            rule,
            loose: vec![0; n],
            samples: 0,
        }
    }

    /// Add the contact counts of one sample.
    pub(crate) fn push_counts(&mut self, counts: &[u32]) {
        for (l, &c) in self.loose.iter_mut().zip(counts) {
            if c < self.rule.min_contacts {
                *l += 1;
            }
        }
        self.samples += 1;
    }

    /// Add one sample of a world.
    pub fn push(&mut self, w: &World) {
        let c = contact_counts(w, self.rule.min_overlap);
        self.push_counts(&c);
    }

    /// Samples in the window.
    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// True for rattlers, false for backbone grains (all backbone before any sample).
    pub fn rattlers(&self) -> Vec<bool> {
        let lim = self.rule.max_loose_fraction * self.samples as f64;
        self.loose
            .iter()
            .map(|&l| self.samples > 0 && l as f64 > lim)
            .collect()
    }

    /// Start a new window.
    pub fn reset(&mut self) {
        self.loose.iter_mut().for_each(|l| *l = 0);
        self.samples = 0;
    }
}

/// Fraction of rattlers and mean kinetic energy of each class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClassStats {
    /// Fraction of grains that are rattlers.
    #[schema(nullable)]
    pub rattler_fraction: f64,
    /// Mean translational kinetic energy of a backbone grain [k_m d²].
    #[schema(nullable)]
    pub backbone_kinetic_energy: f64,
    /// Mean translational kinetic energy of a rattler [k_m d²] (0 if none).
    #[schema(nullable)]
    pub rattler_kinetic_energy: f64,
}

/// Class statistics of a world for a classification.
pub(crate) fn class_stats(w: &World, rattler: &[bool]) -> ClassStats {
    let p = &w.particles;
    let (mut kb, mut nb, mut kr, mut nr) = (0.0, 0usize, 0.0, 0usize);
    for (i, &r) in rattler.iter().enumerate().take(w.n_grains) {
        let k = 0.5 * p.mass[i] * p.vel[i].norm_squared();
        if r {
            kr += k;
            nr += 1;
        } else {
            kb += k;
            nb += 1;
        }
    }
    ClassStats {
        rattler_fraction: nr as f64 / rattler.len().max(1) as f64,
        backbone_kinetic_energy: kb / nb.max(1) as f64,
        rattler_kinetic_energy: kr / nr.max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Constructed contact histories: a grain loose in 3 of 4 samples is a rattler, loose in
    /// exactly half is not (strictly more than half is required), always caged is backbone.
    #[test]
    fn rule_on_constructed_counts() {
        let mut c = RattlerClassifier::new(3, RattlerRule::default());
        for counts in [[0, 1, 4], [1, 3, 5], [0, 2, 6], [3, 0, 4]] {
            c.push_counts(&counts);
        }
        assert_eq!(c.rattlers(), vec![true, false, false]);
        c.reset();
        assert_eq!(c.rattlers(), vec![false, false, false]);
    }
}
