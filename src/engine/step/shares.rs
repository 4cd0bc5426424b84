//! The shares of a step and the invariant that lets several threads work on one world at
//! once, stated and checked here; the `SAFETY` comments of the step
//! ([`crate::engine::step::stepper`]'s `forces_and_grains`), of
//! [`crate::engine::step::grain_phase::GrainRows`] and of the contact pass's views refer to it.
//!
//! The grains are cut into S shares at h₀ = 0 < h₁ < … < h_S = N (on multiples of
//! [`FACE_CHUNK`]); S depends on N alone ([`share_count`]: 2 up to 3 071 grains, one more per
//! 1 024 grains, at most [`MAX_SHARES`]), never on the thread count, so the arithmetic — and
//! the trajectory — is the same on any number of threads. Plate spheres come after the
//! grains. The contact pass is cut the same way: *pass s* takes the pairs whose first sphere
//! i lies in share s. The invariant:
//!
//! - **(I1) order.** Every listed pair (i, j) has i < j, and the list is sorted by i (the
//!   neighbour list builds it so; [`crate::engine::step::force_pass::accumulate`] checks j
//!   against the pass's first sphere, and the passes are cut with `partition_point` on i).
//! - **(I2) what pass s names.** Its pairs name spheres from h_s on only (by (I1)): grains
//!   below `named_end` (the largest grain j among them, plus one) and plate spheres;
//!   m_s = max(`named_end`, h_{s+1}) rounded up to a face chunk. [`SharePlan::new`] computes
//!   every m_s from the very pairs the passes will use.
//!
//! Hence the grains of share r that no earlier pass names (from M_r = max_{s<r} m_s on) may
//! move as soon as pass r is over; the rest, h_r..M_r, only once every earlier pass with
//! m_s > h_r has signalled that it is done (no later pass reads share r at all). Each pass
//! writes its sums into arrays of its own, which the others read only after its signal; a
//! grain of share r takes its force as ((p_a + p_b) + …) + p_r, over the earlier passes a < b
//! < … whose m_s lie above it, in share order (`0.0 + p_r` when there are none, the share's
//! own sums in place for share 0); the plates as p_0 + p_1 + … + p_{S−1}. Every thread runs
//! this arithmetic in this order, which is why any number of threads gives the same bits.

use crate::engine::step::force_pass::index_bounds;
use crate::engine::step::grain_phase::FACE_CHUNK;

/// Most shares a step is cut into (the most threads that can work on one world).
pub const MAX_SHARES: usize = 16;

/// Grains per share beyond the first two: a system gets one more share per this many grains.
pub(crate) const GRAINS_PER_SHARE: usize = 1024;

/// The shares of a step over `n_grains` grains: 2 below 3 · 1 024 grains, then one per
/// 1 024, at most [`MAX_SHARES`].
pub fn share_count(n_grains: usize) -> usize {
    (n_grains / GRAINS_PER_SHARE).clamp(2, MAX_SHARES)
}

/// The share bounds h₀ = 0 ≤ h₁ ≤ … ≤ h_S = N: h_s = s·N/S rounded down to a face chunk.
pub(crate) fn share_bounds(n_grains: usize) -> Bounds {
    let shares = share_count(n_grains);
    let mut h = [0; MAX_SHARES + 1];
    for (s, hs) in h.iter_mut().enumerate().take(shares).skip(1) {
        *hs = (s * n_grains / shares) / FACE_CHUNK * FACE_CHUNK;
    }
    h[shares] = n_grains;
    Bounds { h, shares }
}

/// Where the shares of a step over some grains are cut (see [`share_bounds`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Bounds {
    h: [usize; MAX_SHARES + 1],
    shares: usize,
}

impl Bounds {
    /// Number of shares S.
    pub(crate) fn shares(&self) -> usize {
        self.shares
    }

    /// The first grain of share s (s ≤ S; h_S = N).
    pub(crate) fn h(&self, s: usize) -> usize {
        self.h[s]
    }
}

/// The shares of one step and what each pass names (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SharePlan {
    pub(crate) bounds: Bounds,
    /// m_s of each pass: from here on no pair of pass s names a grain.
    m: [usize; MAX_SHARES],
}

impl SharePlan {
    /// The plan of a step over `n_grains` grains cut at `bounds`, from each pass's first
    /// spheres (`pi[s]`) and second spheres (`pj[s]`). Checks (I2)'s inputs; panics, before
    /// any thread starts, on a list that breaks them.
    pub(crate) fn new(n_grains: usize, bounds: Bounds, pi: &[&[u32]], pj: &[&[u32]]) -> Self {
        let shares = bounds.shares();
        assert!(
            pi.len() == shares && pj.len() == shares && bounds.h(shares) == n_grains,
            "a plan of {shares} shares for {} passes over {n_grains} grains",
            pi.len()
        );
        let mut m = [n_grains; MAX_SHARES];
        for s in 0..shares {
            let h = bounds.h(s);
            assert!(
                (h.is_multiple_of(FACE_CHUNK) || h == n_grains) && h <= bounds.h(s + 1),
                "share bound {h} of {n_grains} grains not on a face chunk"
            );
            assert!(
                pi[s].first().is_none_or(|&i| i as usize >= h)
                    && pi[s].last().is_none_or(|&i| (i as usize) < bounds.h(s + 1)),
                "pass {s} holds pairs outside its share (list not sorted by i)"
            );
            let named_end = index_bounds(pj[s], Some(n_grains as u32)).2 as usize;
            m[s] = named_end
                .max(bounds.h(s + 1))
                .next_multiple_of(FACE_CHUNK)
                .min(n_grains);
        }
        Self { bounds, m }
    }

    /// m_s: the first grain that no pair of pass s names (at least h_{s+1}).
    pub(crate) fn m(&self, s: usize) -> usize {
        self.m[s]
    }

    /// M_r: the first grain of share r named by no earlier pass (within h_r..=h_{r+1}).
    pub(crate) fn reach_into(&self, r: usize) -> usize {
        let (lo, hi) = (self.bounds.h(r), self.bounds.h(r + 1));
        (0..r).map(|s| self.m[s]).fold(lo, usize::max).min(hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_share_count_depends_on_the_grains_alone() {
        assert_eq!(share_count(0), 2);
        assert_eq!(share_count(1100), 2);
        assert_eq!(share_count(3071), 2);
        assert_eq!(share_count(3072), 3);
        assert_eq!(share_count(8800), 8);
        assert_eq!(share_count(110_000), MAX_SHARES);
        // two shares cut where the two-share step always cut them: N/2 down to a face chunk
        let b = share_bounds(1100);
        assert_eq!((b.shares(), b.h(0), b.h(1), b.h(2)), (2, 0, 544, 1100));
        let b = share_bounds(8800);
        let h: Vec<usize> = (0..=8).map(|s| b.h(s)).collect();
        assert_eq!(h, [0, 1088, 2192, 3296, 4400, 5488, 6592, 7696, 8800]);
        assert!(h.iter().take(8).all(|x| x % FACE_CHUNK == 0));
    }

    #[test]
    fn the_plan_keeps_each_share_off_what_earlier_passes_name() {
        let b = share_bounds(8800);
        let pi: Vec<Vec<u32>> = (0..8).map(|s| vec![b.h(s) as u32]).collect();
        // pass 0 names grains up to 1 200 and a plate sphere; pass 1 reaches into share 3
        // (3 400); pass 2 names nothing beyond its own share
        let mut pj: Vec<Vec<u32>> = (0..8).map(|s| vec![b.h(s) as u32 + 1]).collect();
        pj[0] = vec![3, 1200, 9000];
        pj[1] = vec![1100, 3400];
        let (pi, pj): (Vec<&[u32]>, Vec<&[u32]>) = (
            pi.iter().map(|v| v.as_slice()).collect(),
            pj.iter().map(|v| v.as_slice()).collect(),
        );
        let plan = SharePlan::new(8800, b, &pi, &pj);
        // 1 201 rounded up to a face chunk of 16
        assert_eq!(plan.m(0), 1216);
        assert_eq!(plan.m(1), 3408);
        // no more than its own share: m is the next share's start
        assert_eq!(plan.m(2), b.h(3));
        assert_eq!(plan.m(7), 8800);
        assert_eq!(plan.reach_into(0), 0);
        assert_eq!(plan.reach_into(1), 1216);
        // share 2 lies wholly under pass 1's reach, share 3 partly
        assert_eq!(plan.reach_into(2), b.h(3));
        assert_eq!(plan.reach_into(3), 3408);
        assert_eq!(plan.reach_into(4), b.h(4));
    }

    #[test]
    #[should_panic(expected = "outside its share")]
    fn a_pass_below_its_share_is_refused() {
        let b = share_bounds(100);
        SharePlan::new(100, b, &[&[], &[47, 60]], &[&[], &[50, 61]]);
    }
}
