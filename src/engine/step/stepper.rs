//! The stepping of a world, apart from its state (as rapier keeps its pipeline apart from
//! its sets): a [`Stepper`] owns what a step needs beside the [`World`] — its working arrays,
//! its thread count and, while a run of steps lasts, its helper thread — and advances any
//! world it is given by velocity Verlet. The arrays are scratch: nothing in them outlives a
//! call but the kick factors, which are kept only while the world's masses are the same ones
//! (`World::masses`), so one stepper can step several worlds, and a fresh stepper continues a
//! world bit for bit.
//!
//! The step runs as two shares of grains (see `shares` for the invariant that makes two
//! threads safe, and `grain_phase` and `force_pass` for the phases).

use crate::engine::state::config::{Config, ConfigError};
use crate::engine::state::particles::Vec3;
use crate::engine::state::world::{Layout, World};
use crate::engine::step::duo::{self, Duo};
use crate::engine::step::force_pass::{self, PairState, Pairs, Spheres, Sums};
use crate::engine::step::grain_phase::{GrainRows, GrainWork, Merge, FACE_CHUNK};
use crate::engine::step::neighbor::NeighborList;
use crate::engine::step::shares::SharePlan;
use std::sync::atomic::{AtomicBool, Ordering};

/// Fewest steps for which `step_n` starts the two-thread helper.
const MIN_STEPS_FOR_HELPER: u64 = 8;

/// The list's two halves at grain `h`: the pairs whose first grain is below `h`, then the
/// rest (the list is sorted by first grain), each with its histories; and the grains'
/// positions at the list's build.
fn list_halves(nl: &mut NeighborList, h: usize) -> ([(Pairs<'_>, PairState<'_>); 2], &[Vec3]) {
    let mid = nl.pair_i.partition_point(|&i| (i as usize) < h);
    let all = Pairs {
        pi: &nl.pair_i,
        pj: &nl.pair_j,
        m_eff: &nl.m_eff,
        radsum: &nl.radsum,
    };
    let (shear_a, shear_b) = nl.shear.split_at_mut(mid);
    let (touch_a, touch_b) = nl.touching.split_at_mut(mid);
    let halves = [
        (
            all.range(0..mid),
            PairState {
                shear: shear_a,
                touching: touch_a,
            },
        ),
        (
            all.range(mid..all.pi.len()),
            PairState {
                shear: shear_b,
                touching: touch_b,
            },
        ),
    ];
    (halves, &nl.ref_pos)
}

/// The plate spheres' contact forces and torques as the sums of the two halves of the pass
/// (`force`/`torque` ← first + second, sphere by sphere), and the total contact force on the
/// bottom plate (its `n_bottom` spheres come first) and on the top plate.
fn merge_plate_sums(
    (force, torque): (&mut [Vec3], &mut [Vec3]),
    (first_f, first_t): (&[Vec3], &[Vec3]),
    (second_f, second_t): (&[Vec3], &[Vec3]),
    n_bottom: usize,
) -> (Vec3, Vec3) {
    let (mut bottom, mut top) = (Vec3::zeros(), Vec3::zeros());
    let rows = force.iter_mut().zip(first_f).zip(second_f).enumerate();
    for (k, ((f, a), b)) in rows {
        *f = a + b;
        if k < n_bottom {
            bottom += *f;
        } else {
            top += *f;
        }
    }
    for ((t, a), b) in torque.iter_mut().zip(first_t).zip(second_t) {
        *t = a + b;
    }
    (bottom, top)
}

/// A pair of contact-sum arrays (force, torque) shared by the two jobs of
/// [`World::forces_and_grains`]: written by one share's pass, read by the other share once that
/// pass has signalled that it is done (the first half's sums past the split, and the second
/// half's sums).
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

/// The step's working arrays between its phases.
#[derive(Debug, Clone, Default)]
struct StepBuffers {
    /// The second half's contact sums on the spheres from N/2 on.
    scratch_force: Vec<Vec3>,
    scratch_torque: Vec<Vec3>,
    /// The first half's contact sums on spheres from N/2 on (kept apart from `particles`,
    /// whose entries there the second share owns).
    first_beyond_force: Vec<Vec3>,
    first_beyond_torque: Vec<Vec3>,
    /// h/m and h/I per grain component for the kicks (h = dt/2 = `kick_half_dt`).
    kick: Vec<f64>,
    spin_kick: Vec<f64>,
    kick_half_dt: f64,
    /// The `World::masses` the kick factors were taken from (0: none yet).
    kick_masses: u64,
    /// The two halves' block scratch of the contact pass.
    scratch_pass: [force_pass::Scratch; 2],
    /// Back-face sums of the last grain phase per chunk of `FACE_CHUNK` grains [bottom
    /// (negative = pushed down), top].
    face_chunks: Vec<[f64; 2]>,
}

/// Advances worlds (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct Stepper {
    /// Threads stepping: 1, or 2 with a helper thread.
    threads: usize,
    buf: StepBuffers,
}

impl Stepper {
    /// A stepper on `threads` threads: 1, or 2 with a helper thread (more count as 2, the
    /// step has two shares; 0 as 1). The trajectory is the same bits with either.
    pub fn new(threads: usize) -> Self {
        Self {
            threads: threads.clamp(1, 2),
            buf: StepBuffers::default(),
        }
    }

    /// Threads this stepper steps on (1 or 2).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Advance `w` by `n` steps: with 2 threads, and for enough steps to pay for starting it,
    /// a helper thread takes one share of grains (see [`crate::engine::step::duo`]); the result is
    /// bit-identical either way, since both run the same halves in the same arithmetic.
    pub fn step_n(&mut self, w: &mut World, n: u64) {
        if n == 0 {
            return;
        }
        if self.threads >= 2 && n >= MIN_STEPS_FOR_HELPER {
            duo::with_helper(|d| self.run_steps(w, n, Some(d)));
        } else {
            self.run_steps(w, n, None);
        }
    }

    /// `n` steps of `w` with `each(w)` called after every `every` of them (the last group may
    /// be shorter), under one start of the two-thread helper: a fine sampling of the world
    /// without a helper start per group. The trajectory is that of `step_n(w, n)`.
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
        let mut groups = |this: &mut Self, w: &mut World, duo: Option<&Duo<'_>>| {
            let mut done = 0;
            while done < n {
                let k = every.min(n - done);
                let mut left = k;
                while left > 0 {
                    let piece = left.min(look_every);
                    this.run_steps(w, piece, duo);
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
        if self.threads >= 2 && n >= MIN_STEPS_FOR_HELPER {
            duo::with_helper(|d| groups(self, w, Some(d)))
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
    /// half kick. Phases (3) and (4), and (4) with the next step's (1), run as one job per
    /// share of grains (see [`Self::forces_and_grains`]) — on two threads with a helper, one
    /// after the other without.
    fn run_steps(&mut self, w: &mut World, n: u64, duo: Option<&Duo<'_>>) {
        let mut max_d2 = self.grain_phase(w, GrainWork::START, duo);
        for s in 0..n {
            w.top_half_kick_and_drift();
            w.rebuild_if_moved(max_d2, duo);
            let last = s + 1 == n;
            let work = if last {
                GrainWork::END
            } else {
                GrainWork::BETWEEN
            };
            let plates;
            (max_d2, plates) = self.forces_and_grains(w, work, duo);
            w.top_plate_forces_with(plates, self.face_sums());
            w.kick_top(0.5 * w.law.dt);
        }
    }

    /// Size the step's working arrays for the current spheres and time step.
    fn prepare_buffers(&mut self, w: &mut World) {
        let (ng, n, h) = (w.n_grains, w.particles.len(), w.share_split());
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
        for v in [
            &mut b.scratch_force,
            &mut b.scratch_torque,
            &mut b.first_beyond_force,
            &mut b.first_beyond_torque,
        ] {
            v.resize(n - h, Vec3::zeros());
        }
        b.face_chunks.resize(ng.div_ceil(FACE_CHUNK), [0.0; 2]);
    }

    /// A grain phase alone, over the two shares (phase (1) at the start of a run, or the
    /// forces of phase (4) without moving anything); returns the largest squared
    /// displacement since the last list build after a drift (∞ before any build).
    fn grain_phase(&mut self, w: &mut World, work: GrainWork, duo: Option<&Duo<'_>>) -> f64 {
        self.prepare_buffers(w);
        let (ng, h) = (w.n_grains, w.share_split());
        let g = w.grain_step(work);
        let b = &mut self.buf;
        let rows = GrainRows::new(
            &mut w.particles,
            ng,
            (&b.kick, &b.spin_kick),
            w.neighbors.reference_positions(),
            &mut b.face_chunks,
        );
        let merge_b = Merge::Sum {
            base: (&b.first_beyond_force, &b.first_beyond_torque),
            second: (&b.scratch_force, &b.scratch_torque),
        };
        // SAFETY: the two shares are disjoint, and nothing else touches the grain rows while
        // they run (no contact pass runs meanwhile).
        let (la, lb) = unsafe { (rows.share(0, h, Merge::InPlace), rows.share(h, ng, merge_b)) };
        let (da, db) = match duo {
            Some(d) => d.join(|| g.run(la), || g.run(lb)),
            None => (g.run(la), g.run(lb)),
        };
        w.max_displacement2(work, da.max(db))
    }

    /// Phases (3) and (4) (and the next step's (1) with `GrainWork::BETWEEN`) as one job
    /// per share, the two jobs at once on two threads when there is a helper:
    ///
    /// - first share: the first half of the contact pass (pairs whose first grain is below
    ///   the split), then its grains' phase, then — once the second half's pass is done, and
    ///   only with a helper — the plates' sums;
    /// - second share: the second half of the pass, the phase of its grains that no pair of
    ///   the first half names (they can move while that half still runs), then — once the
    ///   first half is done — the phase of the rest, with the first half's sums on them.
    ///
    /// Without a helper the first share runs first and the plates come last. Per grain and per
    /// pair the arithmetic is that of [`Self::pair_forces`] followed by [`Self::grain_phase`]
    /// and [`Self::top_plate_forces`], so the bits are the same whatever the thread count.
    /// Returns the shares' largest squared displacement (see [`Self::grain_phase`]) and the
    /// plates' contact totals (bottom, top).
    fn forces_and_grains(
        &mut self,
        w: &mut World,
        work: GrainWork,
        duo: Option<&Duo<'_>>,
    ) -> (f64, (Vec3, Vec3)) {
        self.prepare_buffers(w);
        let (ng, n, h) = (w.n_grains, w.particles.len(), w.share_split());
        let g = w.grain_step(work);
        let law = w.law;
        let bx = w.bx;
        let nl = &mut w.neighbors;
        let ([(pairs_a, state_a), (pairs_b, state_b)], refs) = list_halves(nl, h);
        // where the shares are cut, and the invariant every SAFETY note below relies on:
        // see `crate::engine::step::shares`
        let SharePlan { h, m } = SharePlan::new(ng, h, pairs_a.pj, pairs_b.pi);
        let buf = &mut self.buf;
        let [scratch_a, scratch_b] = &mut buf.scratch_pass;
        let second = SharedSums::new(&mut buf.scratch_force, &mut buf.scratch_torque);
        let beyond = SharedSums::new(&mut buf.first_beyond_force, &mut buf.first_beyond_torque);
        let rows = GrainRows::new(
            &mut w.particles,
            ng,
            (&buf.kick, &buf.spin_kick),
            refs,
            &mut buf.face_chunks,
        );
        // SAFETY (of the views): by the invariant of `crate::engine::step::shares`, the first half's pass
        // reads the rows below m and plate rows (I2), the second half's the rows from h on
        // (I3); shares are cut so as to keep off those rows while the passes that read them
        // run: see each share below.
        let sph = unsafe { rows.spheres(bx) };
        let (done_a, done_b) = (duo::Signal::new(), duo::Signal::new());
        let (rows, beyond, second) = (&rows, &beyond, &second);
        let (done_a, done_b) = (&done_a, &done_b);
        let n_bottom = w.n_bottom;
        // the plates' rows of the sums merged, and their totals: nothing else touches the
        // plate rows of force/torque during the job; call only once both halves' sums are
        // final (both passes over, or the second's signalled and the caller's own done)
        let plates = move || {
            // SAFETY: as just said
            unsafe {
                let (bf, bt) = beyond.get();
                let (sf, st) = second.get();
                merge_plate_sums(
                    rows.sums(ng, n),
                    (&bf[ng - h..], &bt[ng - h..]),
                    (&sf[ng - h..], &st[ng - h..]),
                    n_bottom,
                )
            }
        };
        let job_a = move |with_plates: bool| {
            let guard = done_a.guard();
            // SAFETY: rows 0..h are the first share's; no pass reads forces.
            let (force, torque) = unsafe { rows.sums(0, h) };
            // SAFETY: the second share reads `beyond` only after `done_a` is raised.
            let (beyond_force, beyond_torque) = unsafe { beyond.get_mut() };
            let sums = Sums {
                first: 0,
                force,
                torque,
                beyond: Some((beyond_force, beyond_torque)),
            };
            let contacts = force_pass::accumulate(&law, sph, pairs_a, state_a, sums, scratch_a);
            guard.raise();
            // SAFETY: grains below h are named by no pair of the second half, and this
            // thread's own pass is over.
            let share = unsafe { rows.share(0, h, Merge::InPlace) };
            let d = g.run(share);
            // then (on two threads) the plates, once the second half's sums are complete
            let plates = (with_plates && done_b.wait()).then(plates);
            (contacts, d, plates)
        };
        let job_b = move || {
            let guard = done_b.guard();
            // SAFETY: the first share reads `second` only after `done_b` is raised.
            let (force, torque) = unsafe { second.get_mut() };
            let sums = Sums {
                first: h,
                force,
                torque,
                beyond: None,
            };
            let contacts = force_pass::accumulate(&law, sph, pairs_b, state_b, sums, scratch_b);
            guard.raise();
            // SAFETY: the sums are final; from here on both shares only read them.
            let (second_f, second_t) = unsafe { second.get() };
            // SAFETY: grains from m on are named by no pair of the first half (so it does not
            // read them while it runs) and this thread's own pass is over.
            let interior = unsafe {
                rows.share(
                    m,
                    ng,
                    Merge::Second((&second_f[m - h..ng - h], &second_t[m - h..ng - h])),
                )
            };
            let d_interior = g.run(interior);
            if !done_a.wait() {
                // the first share failed (its panic reaches the caller through the join)
                return (contacts, d_interior);
            }
            // SAFETY: the first half's pass is over (signal raised after it): it no longer
            // reads these rows, nor writes `beyond`.
            let (base_f, base_t) = unsafe { beyond.get() };
            let merge = Merge::Sum {
                base: (&base_f[..m - h], &base_t[..m - h]),
                second: (&second_f[..m - h], &second_t[..m - h]),
            };
            // SAFETY: as above; rows h..m are this share's and disjoint from `interior`'s,
            // which is no longer used.
            let named = unsafe { rows.share(h, m, merge) };
            (contacts, d_interior.max(g.run(named)))
        };
        let ((ca, da, on_a), (cb, db)) = match duo {
            Some(d) => d.join(|| job_a(true), job_b),
            None => (job_a(false), job_b()),
        };
        let contacts = on_a.unwrap_or_else(plates);
        w.loads.contacts = ca + cb;
        (w.max_displacement2(work, da.max(db)), contacts)
    }

    /// Contact forces over the Verlet list, outside a step (set-up, `compute_forces`). The
    /// pairs are split into two fixed halves (first grain below or above the share split);
    /// each half accumulates, in pair order, into its own zeroed force/torque arrays (the
    /// first into the particles' own, and its sums on spheres past the split into
    /// `first_beyond`; the second into a scratch buffer that covers the spheres from the
    /// split on, the only ones its pairs touch); the grain phase and
    /// [`Self::top_plate_forces`] add them up. A step does the same inside its shares
    /// ([`Self::forces_and_grains`]), with the same arithmetic.
    fn pair_forces(&mut self, w: &mut World, update_history: bool, lammps_setup: bool) {
        // split at a grain index, not at a pair count: the halves then hold the same touching
        // pairs in the same order whatever non-touching pairs the list happens to carry (a
        // list rebuilt at another time, or with another skin, gives the same sums)
        self.prepare_buffers(w);
        let off = w.share_split();
        let p = &mut w.particles;
        let sph = Spheres::new(&p.pos, &p.vel, &p.omega, &p.radius, w.bx);
        let law = if update_history {
            w.law
        } else {
            w.law.holding_history(lammps_setup)
        };
        let ([(pairs_a, state_a), (pairs_b, state_b)], _) = list_halves(&mut w.neighbors, off);
        // each share writes only what it owns: the first half its grains' entries of
        // `particles` and its sums beyond them, the second half its own buffers
        let sums_a = Sums {
            first: 0,
            force: &mut p.force[..off],
            torque: &mut p.torque[..off],
            beyond: Some((
                &mut self.buf.first_beyond_force,
                &mut self.buf.first_beyond_torque,
            )),
        };
        let sums_b = Sums {
            first: off,
            force: &mut self.buf.scratch_force,
            torque: &mut self.buf.scratch_torque,
            beyond: None,
        };
        let [sa, sb] = &mut self.buf.scratch_pass;
        let ca = force_pass::accumulate(&law, sph, pairs_a, state_a, sums_a, sa);
        let cb = force_pass::accumulate(&law, sph, pairs_b, state_b, sums_b, sb);
        w.loads.contacts = ca + cb;
    }

    /// Back faces, drag, drive spring and load at the current positions (after
    /// [`Self::pair_forces`]), without moving anything.
    fn external_forces(&mut self, w: &mut World) {
        self.grain_phase(w, GrainWork::FORCES, None);
        self.top_plate_forces(w);
    }

    /// Phase (5) without the kick: the second half's sums added to the plates' spheres, the
    /// plates' contact totals, drive spring and load; the top plate's total force; the
    /// load diagnostics.
    fn top_plate_forces(&mut self, w: &mut World) {
        let (ng, off) = (w.n_grains, w.share_split());
        let b = &self.buf;
        let p = &mut w.particles;
        let contacts = merge_plate_sums(
            (&mut p.force[ng..], &mut p.torque[ng..]),
            (
                &b.first_beyond_force[ng - off..],
                &b.first_beyond_torque[ng - off..],
            ),
            (&b.scratch_force[ng - off..], &b.scratch_torque[ng - off..]),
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
