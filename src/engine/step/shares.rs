//! The two shares of a step and the invariant that lets two threads work on one world at
//! once, stated and checked here; the `SAFETY` comments of [`crate::engine::state::world`]'s two-thread step
//! (`World::forces_and_grains`), of [`crate::engine::step::grain_phase::GrainRows`] and of the contact
//! pass's views refer to it.
//!
//! The grains split at `h` (about N/2, a multiple of [`FACE_CHUNK`]): the *first share* is
//! grains `0..h`, the *second share* grains `h..N`; plate spheres come after the grains. The
//! contact pass splits the pairs by their first sphere: the *first half* of the pairs has
//! i < h, the *second half* i ≥ h. The invariant:
//!
//! - **(I1) order.** Every listed pair (i, j) has i < j, and the list is sorted by i (the
//!   neighbour list builds it so; [`crate::engine::step::force_pass::accumulate`] checks j against the
//!   pass's first sphere, and the halves are cut with one `partition_point` on i).
//! - **(I2) what the first half names.** Its pairs name grains below `named_end` (the largest
//!   grain j among them, plus one) and plate spheres; `m` = max(`named_end`, h) rounded up to
//!   a face chunk. [`SharePlan::new`] computes both from the very pairs the pass will use.
//! - **(I3) what the second half names.** Its pairs name spheres from h on only (by (I1)).
//!
//! Hence, while the first half's pass runs, the second share may move its grains `m..N`
//! (nothing the first half reads), and must leave `h..m` until that pass has signalled that
//! it is done; the first share may move `0..h` once its own pass is over (no pair of the
//! second half names them, by (I3)). Each half writes its sums into arrays the other reads
//! only after the writer's signal. Both shares run the arithmetic of the one-thread step in
//! the same order, which is why one thread and two give the same bits.

use crate::engine::step::force_pass::index_bounds;
use crate::engine::step::grain_phase::FACE_CHUNK;

/// Where the shares of one step are cut (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SharePlan {
    /// The first grain of the second share.
    pub(crate) h: usize,
    /// The first grain of the second share that no pair of the first half names: from here
    /// on the second share may move its grains while the first half's pass runs.
    pub(crate) m: usize,
}

impl SharePlan {
    /// The plan of a step over `n_grains` grains split at `h`, from the second spheres of the
    /// first half's pairs (`first_pj`) and the first spheres of the second half's
    /// (`second_pi`). Checks (I2)'s inputs and (I3)'s sorted start; panics, before any thread
    /// starts, on a list that breaks them.
    pub(crate) fn new(n_grains: usize, h: usize, first_pj: &[u32], second_pi: &[u32]) -> Self {
        assert!(
            h <= n_grains && (h.is_multiple_of(FACE_CHUNK) || h == n_grains),
            "share split {h} of {n_grains} grains not on a face chunk"
        );
        assert!(
            second_pi.first().is_none_or(|&i| i as usize >= h),
            "the second half of the pairs starts below the split (list not sorted by i)"
        );
        let named_end = index_bounds(first_pj, Some(n_grains as u32)).2 as usize;
        let m = named_end.max(h).next_multiple_of(FACE_CHUNK).min(n_grains);
        Self { h, m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_keeps_the_second_share_off_what_the_first_half_names() {
        let (n, h) = (100, 48);
        // first-half pairs naming grains up to 61 and a plate sphere (index ≥ n)
        let plan = SharePlan::new(n, h, &[3, 20, 61, 150], &[48, 50]);
        assert_eq!(plan.h, 48);
        // named_end = 62, rounded up to a face chunk of 16: 64
        assert_eq!(plan.m, 64);
        // nothing named past the split: the second share may move everything from h
        assert_eq!(SharePlan::new(n, h, &[1, 2, 47], &[]).m, 48);
        // named up to the last grain: m is capped at n
        assert_eq!(SharePlan::new(n, h, &[99], &[]).m, 100);
    }

    #[test]
    #[should_panic(expected = "starts below the split")]
    fn a_second_half_below_the_split_is_refused() {
        SharePlan::new(100, 48, &[], &[47, 60]);
    }

    #[test]
    #[should_panic(expected = "not on a face chunk")]
    fn a_split_off_the_face_chunks_is_refused() {
        SharePlan::new(100, 40, &[], &[]);
    }
}
