//! The stepping of a world, apart from its state (as rapier keeps its pipeline apart from
//! its sets): a [`Stepper`] owns what a step needs beside the [`World`] — its working arrays,
//! its thread count and, while a run of steps lasts, its helper thread — and advances any
//! world it is given by velocity Verlet. The arrays are scratch: nothing in them outlives a
//! call but the kick factors, which are kept only while the world's masses are the same ones
//! (`World::masses`), so one stepper can step several worlds, and a fresh stepper continues a
//! world bit for bit.
//!
//! The step runs as shares of grains, their number set by the grains alone (see `shares` for
//! the invariant that makes several threads safe and the arithmetic the same on any number,
//! `crew` for the threads, and `grain_phase` and `force_pass` for the phases).

use crate::engine::state::config::{Config, ConfigError};
use crate::engine::state::particles::Vec3;
use crate::engine::state::world::{GrainInit, Layout, World};
use crate::engine::step::crew::{self, Crew, Signal};
use crate::engine::step::force_pass::{self, PairState, Pairs, Spheres, Sums};
use crate::engine::step::grain_phase::{GrainRows, GrainStep, GrainWork, Merge, FACE_CHUNK};
use crate::engine::step::neighbor::NeighborList;
use crate::engine::step::shares::{share_bounds, share_count, Bounds, SharePlan, MAX_SHARES};
use std::sync::atomic::{AtomicBool, Ordering};

/// Fewest steps for which `step_n` starts the helper threads.
const MIN_STEPS_FOR_HELPER: u64 = 8;

/// Most threads a stepper may be asked for (more than [`MAX_SHARES`] work only on a system
/// with that many shares; the rest would wait).
pub const MAX_STEP_THREADS: usize = 64;

/// The list cut into the step's passes (pass s: the pairs whose first grain lies in share s;
/// the list is sorted by first grain), each with its histories; and the grains' positions at
/// the list's build.
fn list_passes<'n>(
    nl: &'n mut NeighborList,
    bounds: &Bounds,
) -> (Vec<(Pairs<'n>, PairState<'n>)>, &'n [Vec3]) {
    let shares = bounds.shares();
    let all = Pairs {
        pi: &nl.pair_i,
        pj: &nl.pair_j,
        m_eff: &nl.m_eff,
        radsum: &nl.radsum,
    };
    let cuts: Vec<usize> = (0..=shares)
        .map(|s| {
            if s == shares {
                all.pi.len()
            } else {
                all.pi.partition_point(|&i| (i as usize) < bounds.h(s))
            }
        })
        .collect();
    let (mut shear, mut touching) = (&mut nl.shear[..], &mut nl.touching[..]);
    let mut passes = Vec::with_capacity(shares);
    for s in 0..shares {
        let len = cuts[s + 1] - cuts[s];
        let (sh, rest_sh) = std::mem::take(&mut shear).split_at_mut(len);
        let (to, rest_to) = std::mem::take(&mut touching).split_at_mut(len);
        (shear, touching) = (rest_sh, rest_to);
        passes.push((
            all.range(cuts[s]..cuts[s + 1]),
            PairState {
                shear: sh,
                touching: to,
            },
        ));
    }
    (passes, &nl.ref_pos)
}

/// Plate rows per bit of a pass's [`PlateChunks`].
const PLATE_CHUNK: usize = 8;

/// Which chunks of [`PLATE_CHUNK`] plate spheres a pass's pairs name (one bit per chunk): the
/// plate rows of its sums that may be non-zero. A pass's sums start at +0.0 and a sum that
/// starts at +0.0 is never −0.0, so a row left out of the plates' sum (all +0.0) changes no
/// bit of it: the plates are summed, and a pass's plate rows zeroed, chunk by chunk where
/// the bits say, at a cost that follows the plate spheres a pass touches rather than all of
/// them times the passes.
#[derive(Debug, Clone, Default)]
struct PlateChunks(Vec<u64>);

impl PlateChunks {
    /// The chunks named by second spheres `pj` (grains below `n_grains` are not plates) of
    /// `n_plates` plate spheres; with `every`, all of them without a look at the pairs (for
    /// a step of two shares, whose plate rows are few: the scan would cost more than it
    /// saves).
    fn mark(&mut self, pj: &[u32], n_grains: usize, n_plates: usize, every: bool) {
        self.0.clear();
        self.0
            .resize(n_plates.div_ceil(PLATE_CHUNK).div_ceil(64), 0);
        if every {
            self.0.fill(u64::MAX);
            return;
        }
        for &j in pj {
            if let Some(r) = (j as usize).checked_sub(n_grains) {
                let c = r / PLATE_CHUNK;
                self.0[c / 64] |= 1 << (c % 64);
            }
        }
    }

    fn has(&self, chunk: usize) -> bool {
        self.0
            .get(chunk / 64)
            .is_some_and(|w| w >> (chunk % 64) & 1 == 1)
    }

    /// The plate rows of the marked chunks, as ranges of `0..n_plates`.
    fn rows(&self, n_plates: usize) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        (0..n_plates.div_ceil(PLATE_CHUNK))
            .filter(|&c| self.has(c))
            .map(move |c| c * PLATE_CHUNK..((c + 1) * PLATE_CHUNK).min(n_plates))
    }
}

/// A later pass's partial sums split at its own grains' end (`own` rows): its own grains'
/// force and torque, and the rows beyond them (later shares' grains and the plates).
type OwnAndBeyond<'a> = (
    &'a mut [Vec3],
    &'a mut [Vec3],
    (&'a mut [Vec3], &'a mut [Vec3]),
);
fn own_and_beyond<'a>(
    force: &'a mut [Vec3],
    torque: &'a mut [Vec3],
    own: usize,
) -> OwnAndBeyond<'a> {
    let (f, bf) = force.split_at_mut(own);
    let (t, bt) = torque.split_at_mut(own);
    (f, t, (bf, bt))
}

/// Zero the plate rows of a pass's sums that its [`PlateChunks`] of the step before mark
/// (`force`/`torque` here are the plate rows alone).
fn zero_plate_rows((force, torque): (&mut [Vec3], &mut [Vec3]), before: &PlateChunks) {
    let n = force.len();
    for r in before.rows(n) {
        force[r.clone()].fill(Vec3::zeros());
        torque[r].fill(Vec3::zeros());
    }
}

/// The plate spheres' contact forces and torques as the sums of the passes' (`force`/`torque`
/// ← p₀ + p₁ + …, sphere by sphere, in pass order, leaving out the chunks a pass did not
/// touch: see [`PlateChunks`]), and the total contact force on the bottom plate (its
/// `n_bottom` spheres come first) and on the top plate.
fn merge_plate_sums(
    (force, torque): (&mut [Vec3], &mut [Vec3]),
    parts: &[(&[Vec3], &[Vec3])],
    touched: &[PlateChunks],
    n_bottom: usize,
) -> (Vec3, Vec3) {
    let n = force.len();
    for c in 0..n.div_ceil(PLATE_CHUNK) {
        let rows = c * PLATE_CHUNK..((c + 1) * PLATE_CHUNK).min(n);
        let mut first = true;
        for ((pf, pt), bits) in parts.iter().zip(touched) {
            if !bits.has(c) {
                continue;
            }
            let (f, t) = (&mut force[rows.clone()], &mut torque[rows.clone()]);
            if first {
                f.copy_from_slice(&pf[rows.clone()]);
                t.copy_from_slice(&pt[rows.clone()]);
                first = false;
            } else {
                f.iter_mut()
                    .zip(&pf[rows.clone()])
                    .for_each(|(x, p)| *x += p);
                t.iter_mut()
                    .zip(&pt[rows.clone()])
                    .for_each(|(x, p)| *x += p);
            }
        }
        if first {
            force[rows.clone()].fill(Vec3::zeros());
            torque[rows].fill(Vec3::zeros());
        }
    }
    let (mut bottom, mut top) = (Vec3::zeros(), Vec3::zeros());
    for (k, f) in force.iter().enumerate() {
        if k < n_bottom {
            bottom += *f;
        } else {
            top += *f;
        }
    }
    (bottom, top)
}

/// A pair of contact-sum arrays (force, torque) of one pass, shared by the threads of
/// [`Stepper::forces_and_grains`]: written by the pass, read by the others once it has
/// signalled that it is done.
struct SharedSums<'a> {
    force: *mut Vec3,
    torque: *mut Vec3,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [Vec3]>,
}

// SAFETY: a `SharedSums` stands for an exclusive borrow of two arrays of `Vec3`; which thread
// may use it when is the contract of `get_mut` and `get`.
unsafe impl Send for SharedSums<'_> {}
unsafe impl Sync for SharedSums<'_> {}

impl<'a> SharedSums<'a> {
    fn new(force: &'a mut [Vec3], torque: &'a mut [Vec3]) -> Self {
        assert_eq!(force.len(), torque.len(), "sum arrays of unequal length");
        Self {
            force: force.as_mut_ptr(),
            torque: torque.as_mut_ptr(),
            len: force.len(),
            _borrow: std::marker::PhantomData,
        }
    }

    /// # Safety
    /// No other access to the arrays while the slices live.
    #[allow(clippy::mut_from_ref)]
    unsafe fn get_mut(&self) -> (&'a mut [Vec3], &'a mut [Vec3]) {
        // SAFETY: the arrays `new` borrowed; exclusivity is the caller's contract.
        unsafe {
            (
                std::slice::from_raw_parts_mut(self.force, self.len),
                std::slice::from_raw_parts_mut(self.torque, self.len),
            )
        }
    }

    /// # Safety
    /// No writes to the arrays while the slices live.
    unsafe fn get(&self) -> (&'a [Vec3], &'a [Vec3]) {
        // SAFETY: as in `get_mut`.
        unsafe {
            (
                std::slice::from_raw_parts(self.force, self.len),
                std::slice::from_raw_parts(self.torque, self.len),
            )
        }
    }
}

/// A value handed to whichever thread takes it first (each pass's inputs, taken by the one
/// thread that runs the pass).
struct TakeOnce<T> {
    taken: AtomicBool,
    value: std::cell::UnsafeCell<Option<T>>,
}

// SAFETY: the value moves to exactly one thread (the one whose swap saw `false`).
unsafe impl<T: Send> Sync for TakeOnce<T> {}

impl<T> TakeOnce<T> {
    fn new(value: T) -> Self {
        Self {
            taken: AtomicBool::new(false),
            value: std::cell::UnsafeCell::new(Some(value)),
        }
    }

    fn take(&self) -> Option<T> {
        if self.taken.swap(true, Ordering::AcqRel) {
            return None;
        }
        // SAFETY: only the first caller gets here, and nothing else touches the cell.
        unsafe { (*self.value.get()).take() }
    }
}

/// The step's working arrays between its phases.
#[derive(Debug, Clone, Default)]
struct StepBuffers {
    /// The shares the arrays below are sized for, and the spheres (0: none yet).
    bounds: Option<Bounds>,
    spheres: usize,
    /// The bookkeeping below (`clean_from`, the plate chunks) describes the sums: false while
    /// an accumulation is under way, so that one a panic interrupted (some passes run, some
    /// not; the lab catches the panic and steps on) leaves buffers that the next call
    /// rebuilds from zero rather than trusts.
    trusted: bool,
    /// Each pass's contact sums kept apart from `particles`: pass 0's on the spheres from h₁
    /// on (its own grains' sums go straight into `particles`), pass s ≥ 1's on the spheres
    /// from h_s on, its own grains first ([`Self::base`]).
    partial_force: Vec<Vec<Vec3>>,
    partial_torque: Vec<Vec<Vec3>>,
    /// Per pass: the grain rows of its sums from this sphere on are +0.0 (no pass has
    /// written them since they were zeroed), so the next pass need not look at them.
    clean_from: Vec<usize>,
    /// Per pass: the plate chunks its pairs name this step, and the step before (whose rows
    /// it zeroes before it adds anything).
    plate_touched: Vec<PlateChunks>,
    plate_touched_before: Vec<PlateChunks>,
    /// h/m and h/I per grain component for the kicks (h = dt/2 = `kick_half_dt`).
    kick: Vec<f64>,
    spin_kick: Vec<f64>,
    kick_half_dt: f64,
    /// The `World::masses` the kick factors were taken from (0: none yet).
    kick_masses: u64,
    /// Each pass's block scratch of the contact pass.
    scratch_pass: Vec<force_pass::Scratch>,
    /// Back-face sums of the last grain phase per chunk of `FACE_CHUNK` grains [bottom
    /// (negative = pushed down), top].
    face_chunks: Vec<[f64; 2]>,
}

impl StepBuffers {
    /// The sphere that row 0 of pass s's sums stands for.
    fn base(bounds: &Bounds, s: usize) -> usize {
        bounds.h(s.max(1))
    }

    /// Where pass s's own grains' sums end and its sums beyond them begin, as a sphere index.
    fn beyond_start(bounds: &Bounds, s: usize) -> usize {
        bounds.h(s + 1)
    }
}

/// Pass s's sums on spheres `a..b` (grains or plates) out of `parts`.
///
/// # Safety
/// Pass s must be over (no writes to its arrays while the slices live).
unsafe fn pass_rows<'a>(
    parts: &[SharedSums<'a>],
    bounds: &Bounds,
    s: usize,
    (a, b): (usize, usize),
) -> (&'a [Vec3], &'a [Vec3]) {
    let base = StepBuffers::base(bounds, s);
    // SAFETY: the caller's contract.
    let (f, t) = unsafe { parts[s].get() };
    (&f[a - base..b - base], &t[a - base..b - base])
}

/// The pieces of share r that take their forces from the same earlier passes: cut at every
/// m_s of an earlier pass that falls inside the share; each piece with whether it is named
/// by an earlier pass.
fn share_pieces(plan: &SharePlan, r: usize) -> Vec<(usize, usize)> {
    let (lo, hi) = (plan.bounds.h(r), plan.bounds.h(r + 1));
    let mut cuts: Vec<usize> = (0..r)
        .map(|s| plan.m(s))
        .filter(|&m| m > lo && m < hi)
        .chain([lo, hi])
        .collect();
    cuts.sort_unstable();
    cuts.dedup();
    cuts.windows(2).map(|w| (w[0], w[1])).collect()
}

/// The grain phase of grains `a..b` of share r (one piece of [`share_pieces`]), its forces
/// merged from the passes as the module doc of [`crate::engine::step::shares`] says; returns
/// the largest squared displacement.
///
/// # Safety
/// Pass r and every earlier pass that names these grains must be over, and nothing else may
/// touch the grains' rows meanwhile (see [`GrainRows::share`]).
unsafe fn run_piece(
    g: &GrainStep,
    rows: &GrainRows<'_>,
    parts: &[SharedSums<'_>],
    plan: &SharePlan,
    r: usize,
    (a, b): (usize, usize),
) -> f64 {
    if a == b {
        return 0.0;
    }
    let bounds = &plan.bounds;
    if r == 0 {
        // SAFETY: the caller's contract
        return g.run(unsafe { rows.share(a, b, Merge::InPlace) });
    }
    // SAFETY: the passes read are over (the caller's contract)
    let own = unsafe { pass_rows(parts, bounds, r, (a, b)) };
    let mut earlier = [(&[][..], &[][..]); MAX_SHARES];
    let mut count = 0;
    for s in (0..r).filter(|&s| plan.m(s) >= b) {
        // SAFETY: as above
        earlier[count] = unsafe { pass_rows(parts, bounds, s, (a, b)) };
        count += 1;
    }
    let merge = match count {
        0 => Merge::Second(own),
        1 => Merge::Sum {
            base: earlier[0],
            second: own,
        },
        _ => Merge::Parts {
            earlier: &earlier[..count],
            own,
        },
    };
    // SAFETY: the caller's contract
    g.run(unsafe { rows.share(a, b, merge) })
}

/// Advances worlds (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct Stepper {
    /// Threads stepping: 1, or more with helper threads (at most the world's shares work).
    threads: usize,
    buf: StepBuffers,
}

impl Stepper {
    /// A stepper on `threads` threads: 1, or more with helper threads (0 counts as 1, more
    /// than [`MAX_STEP_THREADS`] as that many). A world is stepped on at most as many threads
    /// as it has shares ([`crate::engine::step::shares::share_count`]: 2 up to 3 071 grains,
    /// up to 16). The trajectory is the same bits with any number.
    pub fn new(threads: usize) -> Self {
        Self {
            threads: threads.clamp(1, MAX_STEP_THREADS),
            buf: StepBuffers::default(),
        }
    }

    /// Threads this stepper was asked to step on (see [`Self::new`]).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Threads that step `w`: the stepper's, at most the world's shares.
    fn crew_size(&self, w: &World) -> usize {
        self.threads.min(share_count(w.n_grains))
    }

    /// Advance `w` by `n` steps: with more than one thread, and for enough steps to pay for
    /// starting them, helper threads take shares of grains (see
    /// [`crate::engine::step::crew`]); the result is bit-identical either way, since all run
    /// the same shares in the same arithmetic.
    pub fn step_n(&mut self, w: &mut World, n: u64) {
        if n == 0 {
            return;
        }
        let k = self.crew_size(w);
        if k >= 2 && n >= MIN_STEPS_FOR_HELPER {
            crew::with_crew(k, |c| self.run_steps(w, n, Some(c)));
        } else {
            self.run_steps(w, n, None);
        }
    }

    /// `n` steps of `w` with `each(w)` called after every `every` of them (the last group may
    /// be shorter), under one start of the helper threads: a fine sampling of the world
    /// without a start per group. The trajectory is that of `step_n(w, n)`.
    pub fn step_n_observed(&mut self, w: &mut World, n: u64, every: u64, each: impl FnMut(&World)) {
        let never = AtomicBool::new(false);
        self.step_n_observed_cancellable(w, n, every, u64::MAX, &never, each);
    }

    /// [`Self::step_n_observed`] that looks at `cancel` after every `look_every` steps at most
    /// (and after each group): `false` when it was set, the world left where the steps
    /// stopped. The trajectory is that of `step_n(w, n)` up to there.
    pub fn step_n_observed_cancellable(
        &mut self,
        w: &mut World,
        n: u64,
        every: u64,
        look_every: u64,
        cancel: &AtomicBool,
        mut each: impl FnMut(&World),
    ) -> bool {
        let every = every.max(1);
        let look_every = look_every.max(1);
        let mut groups = |this: &mut Self, w: &mut World, crew: Option<&Crew<'_>>| {
            let mut done = 0;
            while done < n {
                let k = every.min(n - done);
                let mut left = k;
                while left > 0 {
                    let piece = left.min(look_every);
                    this.run_steps(w, piece, crew);
                    left -= piece;
                    if cancel.load(Ordering::Relaxed) {
                        return false;
                    }
                }
                done += k;
                each(w);
            }
            true
        };
        let k = self.crew_size(w);
        if k >= 2 && n >= MIN_STEPS_FOR_HELPER {
            crew::with_crew(k, |c| groups(self, w, Some(c)))
        } else {
            groups(self, w, None)
        }
    }

    /// `n` steps of `w`, looking at `cancel` after every `look_every` steps at most: `false`
    /// when it was set (the world left where the steps stopped).
    pub fn step_n_cancellable(
        &mut self,
        w: &mut World,
        n: u64,
        look_every: u64,
        cancel: &AtomicBool,
    ) -> bool {
        self.step_n_observed_cancellable(w, n, n, look_every, cancel, |_| {})
    }

    /// One velocity-Verlet step of `w`.
    pub fn step(&mut self, w: &mut World) {
        self.run_steps(w, 1, None);
    }

    /// Recompute all forces and torques of `w` at its current positions; updates contact
    /// histories.
    pub fn compute_forces(&mut self, w: &mut World) {
        self.pair_forces(w, true, false);
        self.external_forces(w);
    }

    /// The forces of a set-up pass: histories held (no increment v_t dt), with LAMMPS'
    /// convention for capped contacts without history when `lammps_setup`.
    pub(crate) fn setup_forces(&mut self, w: &mut World, lammps_setup: bool) {
        self.pair_forces(w, false, lammps_setup);
        self.external_forces(w);
    }

    /// The back faces' normal forces of the last grain phase [bottom, top], summed chunk by
    /// chunk in order.
    fn face_sums(&self) -> (f64, f64) {
        let (mut fb, mut ft) = (0.0, 0.0);
        for [b, t] in &self.buf.face_chunks {
            fb += b;
            ft += t;
        }
        (fb, ft)
    }

    /// Velocity Verlet for `n ≥ 1` steps: per step, (1) grains: half kick, drift, wrap;
    /// (2) top plate: half kick, drift; list rebuild if needed; (3) contact forces;
    /// (4) grains: merged forces, back faces, drag, half kick; (5) top plate: total force,
    /// half kick. Phases (3) and (4), and (4) with the next step's (1), run share by share
    /// (see [`Self::forces_and_grains`]) — on the crew's threads when there is one, one
    /// after the other without.
    fn run_steps(&mut self, w: &mut World, n: u64, crew: Option<&Crew<'_>>) {
        let mut max_d2 = self.grain_phase(w, GrainWork::START, crew);
        for s in 0..n {
            w.top_half_kick_and_drift();
            w.rebuild_if_moved(max_d2, crew);
            let last = s + 1 == n;
            let work = if last {
                GrainWork::END
            } else {
                GrainWork::BETWEEN
            };
            let plates;
            (max_d2, plates) = self.forces_and_grains(w, work, crew);
            w.top_plate_forces_with(plates, self.face_sums());
            w.kick_top(0.5 * w.law.dt);
        }
    }

    /// Size the step's working arrays for the current spheres and time step; returns the
    /// shares.
    fn prepare_buffers(&mut self, w: &mut World) -> Bounds {
        let (ng, n) = (w.n_grains, w.particles.len());
        let bounds = share_bounds(ng);
        let half_dt = 0.5 * w.law.dt;
        let b = &mut self.buf;
        if b.kick.len() != 3 * ng || b.kick_half_dt != half_dt || b.kick_masses != w.masses {
            let p = &w.particles;
            let per_component = |v: &[f64]| -> Vec<f64> {
                v[..ng].iter().flat_map(|&x| [half_dt * x; 3]).collect()
            };
            b.kick = per_component(&p.inv_contact_mass);
            b.spin_kick = per_component(&p.inv_inertia);
            b.kick_half_dt = half_dt;
            b.kick_masses = w.masses;
        }
        if b.bounds != Some(bounds) || b.spheres != n || !b.trusted {
            // fresh zeroed sums: every row clean
            let shares = bounds.shares();
            let rows = |s: usize| n - StepBuffers::base(&bounds, s);
            b.partial_force = (0..shares).map(|s| vec![Vec3::zeros(); rows(s)]).collect();
            b.partial_torque = (0..shares).map(|s| vec![Vec3::zeros(); rows(s)]).collect();
            b.clean_from = (0..shares)
                .map(|s| StepBuffers::beyond_start(&bounds, s))
                .collect();
            b.scratch_pass = vec![force_pass::Scratch::default(); shares];
            b.plate_touched = vec![PlateChunks::default(); shares];
            b.plate_touched_before = vec![PlateChunks::default(); shares];
            b.bounds = Some(bounds);
            b.spheres = n;
            b.trusted = true;
        }
        b.face_chunks.resize(ng.div_ceil(FACE_CHUNK), [0.0; 2]);
        bounds
    }

    /// Keep each pass's plate chunks as the step before's (see [`PlateChunks`]); the pass
    /// marks this step's as it runs.
    fn keep_plate_chunks(&mut self) {
        let b = &mut self.buf;
        std::mem::swap(&mut b.plate_touched, &mut b.plate_touched_before);
    }

    /// The plan of the step over the current list (see [`crate::engine::step::shares`]).
    fn plan(w: &World, bounds: Bounds) -> SharePlan {
        let nl = &w.neighbors;
        let cut = |s: usize| {
            if s == bounds.shares() {
                nl.pair_i.len()
            } else {
                nl.pair_i.partition_point(|&i| (i as usize) < bounds.h(s))
            }
        };
        let ranges: Vec<_> = (0..bounds.shares()).map(|s| cut(s)..cut(s + 1)).collect();
        let pi: Vec<&[u32]> = ranges.iter().map(|r| &nl.pair_i[r.clone()]).collect();
        let pj: Vec<&[u32]> = ranges.iter().map(|r| &nl.pair_j[r.clone()]).collect();
        SharePlan::new(w.n_grains, bounds, &pi, &pj)
    }

    /// A grain phase alone, share by share (phase (1) at the start of a run, on the crew's
    /// threads when there is one; or the forces of phase (4) without moving anything, merged
    /// from the passes of [`Self::pair_forces`]); returns the largest squared displacement
    /// since the last list build after a drift (∞ before any build).
    fn grain_phase(&mut self, w: &mut World, work: GrainWork, crew: Option<&Crew<'_>>) -> f64 {
        let bounds = self.prepare_buffers(w);
        let plan = Self::plan(w, bounds);
        let ng = w.n_grains;
        let g = w.grain_step(work);
        let b = &mut self.buf;
        let parts: Vec<SharedSums<'_>> = b
            .partial_force
            .iter_mut()
            .zip(b.partial_torque.iter_mut())
            .map(|(f, t)| SharedSums::new(f, t))
            .collect();
        let rows = GrainRows::new(
            &mut w.particles,
            ng,
            (&b.kick, &b.spin_kick),
            w.neighbors.reference_positions(),
            &mut b.face_chunks,
        );
        let (rows, parts, g) = (&rows, &parts, &g);
        let shares = bounds.shares();
        let share = |r: usize| -> f64 {
            share_pieces(&plan, r)
                .into_iter()
                // SAFETY: no contact pass runs meanwhile, so every pass is over; the pieces
                // of the shares are disjoint.
                .map(|piece| unsafe { run_piece(g, rows, parts, &plan, r, piece) })
                .fold(0.0, f64::max)
        };
        let d = match crew {
            Some(c) if !work.forces => {
                let k = c.threads().min(shares);
                c.each(|t| {
                    if t >= k {
                        return 0.0;
                    }
                    (t * shares / k..(t + 1) * shares / k)
                        .map(share)
                        .fold(0.0, f64::max)
                })
                .into_iter()
                .fold(0.0, f64::max)
            }
            _ => (0..shares).map(share).fold(0.0, f64::max),
        };
        w.max_displacement2(work, d)
    }

    /// Phases (3) and (4) (and the next step's (1) with `GrainWork::BETWEEN`) share by share,
    /// on the crew's threads when there is one (thread t takes a run of consecutive shares;
    /// see [`crate::engine::step::shares`] for the invariant every `SAFETY` note relies on):
    ///
    /// - share by share, its pass (raising the pass's signal when it is over), then at once
    ///   the phase of the share's grains that no pass of another thread still reads (those
    ///   no earlier pass names, and those whose earlier passes have all signalled), while
    ///   the share's rows are in cache;
    /// - then the rest, once the earlier passes that name them have signalled, with those
    ///   passes' sums on them;
    /// - on the calling thread, last, the plates' sums, once every pass has signalled.
    ///
    /// Without a crew the shares run one after the other, in the same arithmetic, so the bits
    /// are the same whatever the thread count. Returns the largest squared displacement (see
    /// [`Self::grain_phase`]) and the plates' contact totals (bottom, top).
    fn forces_and_grains(
        &mut self,
        w: &mut World,
        work: GrainWork,
        crew: Option<&Crew<'_>>,
    ) -> (f64, (Vec3, Vec3)) {
        let bounds = self.prepare_buffers(w);
        let plan = Self::plan(w, bounds);
        self.keep_plate_chunks();
        self.buf.trusted = false;
        let (ng, n) = (w.n_grains, w.particles.len());
        let np = n - ng;
        let shares = bounds.shares();
        let g = w.grain_step(work);
        let law = w.law;
        let bx = w.bx;
        let n_bottom = w.n_bottom;
        let buf = &mut self.buf;
        let (passes, refs) = list_passes(&mut w.neighbors, &bounds);
        let clean: Vec<usize> = buf.clean_from.clone();
        let before = &buf.plate_touched_before;
        let inputs: Vec<TakeOnce<_>> = passes
            .into_iter()
            .zip(buf.scratch_pass.iter_mut())
            .zip(buf.plate_touched.iter_mut())
            .map(|(((pairs, state), scratch), marks)| TakeOnce::new((pairs, state, scratch, marks)))
            .collect();
        let parts: Vec<SharedSums<'_>> = buf
            .partial_force
            .iter_mut()
            .zip(buf.partial_torque.iter_mut())
            .map(|(f, t)| SharedSums::new(f, t))
            .collect();
        let rows = GrainRows::new(
            &mut w.particles,
            ng,
            (&buf.kick, &buf.spin_kick),
            refs,
            &mut buf.face_chunks,
        );
        // SAFETY (of the views): pass s reads the rows h_s..m_s and the plate rows (I2); the
        // grain phases keep off those rows while the passes that read them run: see below.
        let sph = unsafe { rows.spheres(bx) };
        let done: Vec<Signal> = (0..shares).map(|_| Signal::new()).collect();
        let (rows_ref, parts_ref) = (&rows, &parts);
        let (rows, parts, done, plan, inputs, g) = (&rows, &parts, &done, &plan, &inputs, &g);
        let job = move |mine: std::ops::Range<usize>| {
            // every signal of this thread's passes armed first: a panic in one pass marks
            // the later ones failed too, so no other thread waits for them for ever
            let mut guards: Vec<_> = mine.clone().map(|s| Some(done[s].guard())).collect();
            let mut contacts = 0;
            let mut d = 0.0f64;
            // pieces of this thread's shares that wait for a pass of another thread
            let mut deferred = Vec::new();
            for (s, guard) in mine.clone().zip(guards.iter_mut()) {
                let (pairs, state, scratch, marks) = inputs[s].take().expect("each pass runs once");
                marks.mark(pairs.pj, ng, np, shares <= 2);
                let own_end = bounds.h(s + 1);
                // SAFETY: pass s's arrays are its own until its signal; share 0's own rows of
                // `particles` are no other pass's, and no grain phase reads forces before
                // the pass that writes them has signalled.
                let (force, torque, beyond) = unsafe {
                    let (pf, pt) = parts[s].get_mut();
                    if s == 0 {
                        let (f, t) = rows.sums(0, own_end);
                        (f, t, (pf, pt))
                    } else {
                        own_and_beyond(pf, pt, own_end - bounds.h(s))
                    }
                };
                let start = StepBuffers::beyond_start(&bounds, s);
                let (bf, bt) = beyond;
                zero_plate_rows((&mut bf[ng - start..], &mut bt[ng - start..]), &before[s]);
                let sums = Sums {
                    first: bounds.h(s),
                    force,
                    torque,
                    beyond: Some((bf, bt)),
                    // the grains from clean_from on are clean, and the plates now are
                    beyond_clean: clean[s] - start..n - start,
                };
                contacts += force_pass::accumulate(&law, sph, pairs, state, sums, scratch);
                if let Some(g) = guard.take() {
                    g.raise();
                }
                // then the share's grains while its rows are in cache: at once those that no
                // pass of another thread still reads (every earlier pass that names them is
                // over), the rest once those passes have signalled
                let lo = bounds.h(s);
                for p in share_pieces(plan, s) {
                    let ready = p.0 >= plan.reach_into(s)
                        || (0..s)
                            .filter(|&e| plan.m(e) > lo)
                            .all(|e| done[e].is_raised());
                    if ready {
                        // SAFETY: pass s (this thread's, over) and every earlier pass that
                        // names these rows are over; no later pass reads them (I2)
                        d = d.max(unsafe { run_piece(g, rows, parts, plan, s, p) });
                    } else {
                        deferred.push((s, p));
                    }
                }
            }
            for (r, p) in deferred {
                let lo = bounds.h(r);
                if !(0..r).filter(|&e| plan.m(e) > lo).all(|e| done[e].wait()) {
                    // an earlier pass failed (its panic reaches the caller through the crew)
                    return (contacts, d);
                }
                // SAFETY: every pass that names these rows is over (waited for above, or this
                // thread's own); the pieces of the shares are disjoint.
                d = d.max(unsafe { run_piece(g, rows, parts, plan, r, p) });
            }
            (contacts, d)
        };
        let (contacts, d) = match crew {
            Some(c) => {
                let k = c.threads().min(shares);
                c.each(|t| {
                    if t >= k {
                        (0, 0.0)
                    } else {
                        job(t * shares / k..(t + 1) * shares / k)
                    }
                })
                .into_iter()
                .fold((0, 0.0f64), |(c, d), (ct, dt)| (c + ct, d.max(dt)))
            }
            None => job(0..shares),
        };
        // every pass is over (the crew has returned): the plates' rows of the sums merged,
        // and their totals
        let mut sums = [(&[][..], &[][..]); MAX_SHARES];
        for (s, sum) in sums.iter_mut().enumerate().take(shares) {
            // SAFETY: every pass is over
            *sum = unsafe { pass_rows(parts_ref, &bounds, s, (ng, n)) };
        }
        // SAFETY: the plate rows are no share's and no pass's, and nothing else runs
        let totals = merge_plate_sums(
            unsafe { rows_ref.sums(ng, n) },
            &sums[..shares],
            &buf.plate_touched,
            n_bottom,
        );
        self.buf.clean_from = (0..shares).map(|s| plan.m(s)).collect();
        self.buf.trusted = true;
        w.loads.contacts = contacts;
        (w.max_displacement2(work, d), totals)
    }

    /// Contact forces over the Verlet list, outside a step (set-up, `compute_forces`): the
    /// passes of a step one after the other (pass s: the pairs whose first grain lies in
    /// share s; split at grain indices, not at pair counts, so that the passes hold the same
    /// touching pairs in the same order whatever non-touching pairs the list happens to
    /// carry), each into its own sums; the grain phase and [`Self::top_plate_forces`] add
    /// them up. A step does the same ([`Self::forces_and_grains`]), with the same arithmetic.
    fn pair_forces(&mut self, w: &mut World, update_history: bool, lammps_setup: bool) {
        let bounds = self.prepare_buffers(w);
        let plan = Self::plan(w, bounds);
        self.keep_plate_chunks();
        self.buf.trusted = false;
        let (ng, n) = (w.n_grains, w.particles.len());
        let p = &mut w.particles;
        let sph = Spheres::new(&p.pos, &p.vel, &p.omega, &p.radius, w.bx);
        let law = if update_history {
            w.law
        } else {
            w.law.holding_history(lammps_setup)
        };
        let (passes, _) = list_passes(&mut w.neighbors, &bounds);
        let b = &mut self.buf;
        let mut contacts = 0;
        let sums = b.partial_force.iter_mut().zip(b.partial_torque.iter_mut());
        for (s, (((pairs, state), (pf, pt)), scratch)) in passes
            .into_iter()
            .zip(sums)
            .zip(b.scratch_pass.iter_mut())
            .enumerate()
        {
            let own_end = bounds.h(s + 1);
            // pass 0 writes its own grains' entries of `particles`, every pass its own arrays
            let (force, torque, beyond) = if s == 0 {
                (
                    &mut p.force[..own_end],
                    &mut p.torque[..own_end],
                    (&mut pf[..], &mut pt[..]),
                )
            } else {
                own_and_beyond(pf, pt, own_end - bounds.h(s))
            };
            let start = StepBuffers::beyond_start(&bounds, s);
            let (bf, bt) = beyond;
            b.plate_touched[s].mark(pairs.pj, ng, n - ng, bounds.shares() <= 2);
            zero_plate_rows(
                (&mut bf[ng - start..], &mut bt[ng - start..]),
                &b.plate_touched_before[s],
            );
            let sums = Sums {
                first: bounds.h(s),
                force,
                torque,
                beyond: Some((bf, bt)),
                // the grains from clean_from on are clean, and the plates now are
                beyond_clean: b.clean_from[s] - start..n - start,
            };
            contacts += force_pass::accumulate(&law, sph, pairs, state, sums, scratch);
            b.clean_from[s] = plan.m(s);
        }
        b.trusted = true;
        w.loads.contacts = contacts;
    }

    /// Back faces, drag, drive spring and load at the current positions (after
    /// [`Self::pair_forces`]), without moving anything.
    fn external_forces(&mut self, w: &mut World) {
        self.grain_phase(w, GrainWork::FORCES, None);
        self.top_plate_forces(w);
    }

    /// Phase (5) without the kick: the passes' sums added up on the plates' spheres, the
    /// plates' contact totals, drive spring and load; the top plate's total force; the
    /// load diagnostics.
    fn top_plate_forces(&mut self, w: &mut World) {
        let bounds = self.prepare_buffers(w);
        let ng = w.n_grains;
        let b = &self.buf;
        let parts: Vec<(&[Vec3], &[Vec3])> = (0..bounds.shares())
            .map(|s| {
                let base = StepBuffers::base(&bounds, s);
                (
                    &b.partial_force[s][ng - base..],
                    &b.partial_torque[s][ng - base..],
                )
            })
            .collect();
        let p = &mut w.particles;
        let contacts = merge_plate_sums(
            (&mut p.force[ng..], &mut p.torque[ng..]),
            &parts,
            &b.plate_touched,
            w.n_bottom,
        );
        w.top_plate_forces_with(contacts, self.face_sums());
    }
}

/// What a world needs a stepper for: its construction (the initial forces) and the one-thread
/// conveniences. They live beside the stepper, so that the state knows nothing of how it is
/// stepped.
impl World {
    /// A world from a configuration and a layout, with the forces of its initial state (its
    /// histories as given: u_t is u_t(t₀), no increment v_t dt at set-up, as LAMMPS' setup
    /// pass).
    pub fn new(config: Config, layout: Layout) -> Result<Self, ConfigError> {
        let lammps_setup = layout.lammps_setup;
        let mut world = World::assemble(config, layout)?;
        Stepper::new(1).setup_forces(&mut world, lammps_setup);
        Ok(world)
    }

    /// Most copies [`Self::tiled_along_x`] makes of a world.
    pub const MAX_TILES: usize = 100;

    /// This world laid `copies` times end to end along x (the drive): a fault `copies` times
    /// longer at the same height and packing, with N, L_x and the plates' spheres (and a
    /// given top-plate mass) multiplied by `copies` and everything else as it is. Each grain
    /// and plate sphere is repeated at x + k L_x with its velocity and spin, the top plate's
    /// centre of mass and the drive's tether shift together (the spring force is the same),
    /// and the contact histories start at zero (as a state read from a LAMMPS data file).
    /// The grains are numbered along x ([`World::number_grains_along_x`]). A long fault for
    /// timing and scaling in seconds, where a preparation of as many grains would take an
    /// hour; the copies fall out of step over a few time units.
    pub fn tiled_along_x(&self, copies: usize) -> Result<World, ConfigError> {
        if !(1..=Self::MAX_TILES).contains(&copies) {
            return Err(ConfigError::new(
                "tile",
                format!("copies must be 1 to {} (got {copies})", Self::MAX_TILES),
            ));
        }
        let k = copies as f64;
        let lx = self.bx.lx;
        let mut cfg = self.config.clone();
        cfg.system.n_grains *= copies;
        cfg.system.lx *= k;
        cfg.system.plate_spheres *= copies;
        cfg.system.top_plate_mass = cfg.system.top_plate_mass.map(|m| m * k);
        let p = &self.particles;
        let shift = |c: usize| Vec3::new(c as f64 * lx, 0.0, 0.0);
        let grains = (0..copies)
            .flat_map(|c| {
                self.grains().map(move |i| GrainInit {
                    pos: p.pos[i] + shift(c),
                    vel: p.vel[i],
                    omega: p.omega[i],
                    diameter: 2.0 * p.radius[i],
                })
            })
            .collect();
        let bottom = (0..copies)
            .flat_map(|c| self.bottom_spheres().map(move |i| p.pos[i] + shift(c)))
            .collect();
        let top = (0..copies)
            .flat_map(|c| {
                self.top
                    .offsets
                    .iter()
                    .map(move |o| self.top.pos + o + shift(c))
            })
            .collect();
        let com_shift = 0.5 * (k - 1.0) * lx;
        let mut drive = self.drive;
        drive.anchor_x += com_shift;
        let layout = Layout {
            top_vel: self.top.vel,
            bottom_face_z: Some(self.bottom.face_z),
            top_face_offset: Some(self.top.face_offset),
            step: self.step,
            drive: Some(drive),
            ..Layout::new(grains, bottom, top)
        };
        let mut w = World::new(cfg, layout)?;
        w.pressure = self.pressure;
        w.perturbation = self.perturbation;
        w.number_grains_along_x();
        Stepper::new(1).setup_forces(&mut w, false);
        Ok(w)
    }

    /// Advance `n` steps on one thread with a fresh [`Stepper`] (a convenience: a loop of
    /// short runs, or a run on two threads, holds its own stepper).
    pub fn step_n(&mut self, n: u64) {
        Stepper::new(1).step_n(self, n);
    }

    /// One velocity-Verlet step (see [`Self::step_n`]).
    pub fn step(&mut self) {
        Stepper::new(1).step(self);
    }

    /// Recompute all forces and torques at the current positions; updates contact histories.
    pub fn compute_forces(&mut self) {
        Stepper::new(1).compute_forces(self);
    }

    /// Drop every contact history and recompute the forces at the current positions with
    /// LAMMPS' set-up convention: the start a LAMMPS `read_data` of this state has (a data
    /// file carries no histories), for comparisons with an exported deck.
    pub fn forget_contact_histories(&mut self) {
        self.neighbors = NeighborList::new(self.neighbors.skin, self.neighbors.inner_skin);
        self.neighbors
            .rebuild(&self.particles, &self.bx, self.n_grains, self.top.pos);
        Stepper::new(1).setup_forces(self, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stepper whose last accumulation did not finish (a panic the lab caught: some passes
    /// ran, some not) steps on as a fresh one: its sums, left dirty, are rebuilt from zero
    /// rather than trusted. The dirt here is NaN in every partial sum and stale bookkeeping
    /// (every row "clean", no plate chunk touched): a single leaked row would put a NaN in
    /// the state.
    #[test]
    fn an_interrupted_accumulation_leaves_nothing_behind() {
        let w0 = crate::engine::io::shipped::default_world().unwrap();
        let mut used = Stepper::new(1);
        let mut w = w0.clone();
        used.step_n(&mut w, 50);
        let b = &mut used.buf;
        for v in b
            .partial_force
            .iter_mut()
            .chain(b.partial_torque.iter_mut())
        {
            v.fill(Vec3::new(f64::NAN, f64::NAN, f64::NAN));
        }
        let bounds = b.bounds.expect("sized by the steps");
        for (s, c) in b.clean_from.iter_mut().enumerate() {
            *c = StepBuffers::beyond_start(&bounds, s);
        }
        b.plate_touched.iter_mut().for_each(|p| p.0.clear());
        b.plate_touched_before.iter_mut().for_each(|p| p.0.clear());
        b.trusted = false;
        let mut fresh_world = w.clone();
        used.step_n(&mut w, 200);
        Stepper::new(1).step_n(&mut fresh_world, 200);
        assert_eq!(
            crate::engine::io::state_io::to_bytes(&fresh_world),
            crate::engine::io::state_io::to_bytes(&w)
        );
    }

    /// A cancel is seen within `look_every` steps: set by the observer after the first group,
    /// the steps stop `look_every` later, on the trajectory of plain steps up to there; never
    /// set, all `n` run and the result is `step_n`'s.
    #[test]
    fn a_cancel_stops_the_steps_within_look_every() {
        let w0 = crate::engine::io::shipped::default_world().unwrap();
        let flag = AtomicBool::new(false);
        let mut w = w0.clone();
        let done =
            Stepper::new(1).step_n_observed_cancellable(&mut w, 100_000, 10, 7, &flag, |_| {
                flag.store(true, Ordering::Relaxed)
            });
        assert!(!done);
        // the first group (10 steps), then one piece of 7 before the flag was looked at
        assert_eq!(w.step - w0.step, 17);
        let mut plain = w0.clone();
        Stepper::new(1).step_n(&mut plain, 17);
        assert_eq!(
            crate::engine::io::state_io::to_bytes(&plain),
            crate::engine::io::state_io::to_bytes(&w)
        );
        let never = AtomicBool::new(false);
        let mut all = w0.clone();
        assert!(Stepper::new(1).step_n_cancellable(&mut all, 50, 7, &never));
        let mut plain = w0.clone();
        Stepper::new(1).step_n(&mut plain, 50);
        assert_eq!(
            crate::engine::io::state_io::to_bytes(&plain),
            crate::engine::io::state_io::to_bytes(&all)
        );
    }
}
