//! The contact force pass: every pair of a Verlet list → forces, torques and updated
//! tangential histories, in blocks of touching pairs.
//!
//! A plain loop over the list (distance test, then the law of `contact::contact_force` for a
//! touching pair) spends most of its time on two things that have nothing to do with the
//! physics: a branch on "touching?" that the CPU cannot predict (about a third of the listed
//! pairs touch) and the law's scalar arithmetic with its own branches. Here each half of the
//! list goes through three stages per block of [`BLOCK`] touching pairs:
//!
//! 1. *select* — for each listed pair, the minimum-image separation and the touching test;
//!    touching pairs are appended to the block without a branch (the slot counter advances by
//!    0 or 1); a pair that stopped touching has its history zeroed (rare, predictable);
//! 2. *law* — the contact law on the block, lane by lane with selects instead of branches, so
//!    the compiler vectorises it (AVX-512 or AVX2 when the CPU has them, chosen at run time;
//!    SSE2 otherwise);
//! 3. *scatter* — forces and torques added to both spheres and histories written back, in
//!    list order.
//!
//! The lane arithmetic is, operation for operation, that of `contact::contact_force` (same
//! products, same association, no fused multiply-adds — Rust never contracts them), and the
//! scatter adds in the same order as the plain loop, so the pass gives the same bits as the
//! plain loop on every instruction set; `tests` below check it against that loop.

use crate::engine::state::particles::{PeriodicBox, Vec3};
use crate::engine::step::contact::ContactLaw;

/// Touching pairs per block (the block's arrays, ~12 KiB, stay in L1).
pub(crate) const BLOCK: usize = 64;

/// What the pass reads of the spheres.
#[derive(Clone, Copy)]
pub(crate) struct Spheres<'a> {
    /// Positions [d] (x, y wrapped).
    pub pos: Rows<'a>,
    /// Velocities [d/time].
    pub vel: Rows<'a>,
    /// Angular velocities [rad/time].
    pub omega: Rows<'a>,
    /// Radii [d].
    pub radius: &'a [f64],
    /// The periodic box.
    pub bx: PeriodicBox,
}

impl<'a> Spheres<'a> {
    /// The spheres' arrays, borrowed.
    pub fn new(
        pos: &'a [Vec3],
        vel: &'a [Vec3],
        omega: &'a [Vec3],
        radius: &'a [f64],
        bx: PeriodicBox,
    ) -> Self {
        Self {
            pos: pos.into(),
            vel: vel.into(),
            omega: omega.into(),
            radius,
            bx,
        }
    }

    /// Views of `radius.len()` rows at `pos`, `vel`, `omega` that other threads may write
    /// at the same time in rows that no pair of the pass names.
    ///
    /// # Safety
    /// The pointers must be valid for reads of `radius.len()` rows for `'a`, and while a pass
    /// reads through the views no one may write the rows its pairs name (its own spheres and
    /// their listed partners).
    pub unsafe fn shared(
        (pos, vel, omega): (*const Vec3, *const Vec3, *const Vec3),
        radius: &'a [f64],
        bx: PeriodicBox,
    ) -> Self {
        let len = radius.len();
        let rows = |ptr| Rows {
            ptr,
            len,
            _life: std::marker::PhantomData,
        };
        Self {
            pos: rows(pos),
            vel: rows(vel),
            omega: rows(omega),
            radius,
            bx,
        }
    }
}

/// Read-only rows of a per-sphere vector array, indexed like a slice. Made from a slice, or
/// (see [`Spheres::shared`]) over rows some of which other threads write meanwhile — the
/// pass only ever reads the rows its pairs name.
#[derive(Clone, Copy)]
pub struct Rows<'a> {
    ptr: *const Vec3,
    len: usize,
    _life: std::marker::PhantomData<&'a [Vec3]>,
}

// SAFETY: `Rows` is a read-only view of `Vec3`s (plain `Send + Sync` data); its creators
// guarantee that no row it reads is written meanwhile (see `Spheres::shared`).
unsafe impl Send for Rows<'_> {}
unsafe impl Sync for Rows<'_> {}

impl<'a> From<&'a [Vec3]> for Rows<'a> {
    fn from(v: &'a [Vec3]) -> Self {
        Self {
            ptr: v.as_ptr(),
            len: v.len(),
            _life: std::marker::PhantomData,
        }
    }
}

impl Rows<'_> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first row, for indexed vector loads (rows `0..len` are valid).
    pub(crate) fn as_ptr(&self) -> *const Vec3 {
        self.ptr
    }
}

impl std::ops::Index<usize> for Rows<'_> {
    type Output = Vec3;
    #[inline(always)]
    fn index(&self, i: usize) -> &Vec3 {
        assert!(i < self.len, "row {i} of {}", self.len);
        // SAFETY: in bounds (checked); the row is not written while it is read (the
        // contract of the constructors).
        unsafe { &*self.ptr.add(i) }
    }
}

/// A contiguous run of listed pairs (read-only part).
#[derive(Clone, Copy)]
pub(crate) struct Pairs<'a> {
    /// First sphere of each pair.
    pub pi: &'a [u32],
    /// Second sphere of each pair.
    pub pj: &'a [u32],
    /// Effective mass of each pair [m].
    pub m_eff: &'a [f64],
    /// R_i + R_j of each pair [d].
    pub radsum: &'a [f64],
}

impl<'a> Pairs<'a> {
    /// The pairs with indices in `r`.
    pub fn range(&self, r: std::ops::Range<usize>) -> Pairs<'a> {
        Pairs {
            pi: &self.pi[r.clone()],
            pj: &self.pj[r.clone()],
            m_eff: &self.m_eff[r.clone()],
            radsum: &self.radsum[r],
        }
    }
}

/// The mutable per-pair state of the same run.
pub(crate) struct PairState<'a> {
    /// Tangential displacement u_t [d].
    pub shear: &'a mut [Vec3],
    /// The pair touched at the last pass (false ⇒ its u_t is zero).
    pub touching: &'a mut [bool],
}

/// Lane slots of a block: [`BLOCK`] plus room for one more vector of 8 appended at once.
const LANES: usize = BLOCK + 8;

/// One block of touching pairs, quantity by quantity (inputs, then outputs). The law's loops
/// pass their results on in place of inputs they no longer need: the unit normal in `dx`,
/// `dy`, `dz`, the overlap in `rsq`, the tangential velocity in `vx`, `vy`, `vz`.
#[derive(Clone)]
struct Lanes {
    k: [u32; LANES],
    i: [u32; LANES],
    j: [u32; LANES],
    dx: [f64; LANES],
    dy: [f64; LANES],
    dz: [f64; LANES],
    rsq: [f64; LANES],
    ri: [f64; LANES],
    rj: [f64; LANES],
    m_eff: [f64; LANES],
    vx: [f64; LANES],
    vy: [f64; LANES],
    vz: [f64; LANES],
    sx: [f64; LANES],
    sy: [f64; LANES],
    sz: [f64; LANES],
    ux: [f64; LANES],
    uy: [f64; LANES],
    uz: [f64; LANES],
    fx: [f64; LANES],
    fy: [f64; LANES],
    fz: [f64; LANES],
    /// Normal force magnitude and Hertzian scale (between the law's loops).
    fnm: [f64; LANES],
    h: [f64; LANES],
    /// (n × f_t) R_i and (n × f_t) R_j: what the pair takes off sphere i's and j's torque.
    tix: [f64; LANES],
    tiy: [f64; LANES],
    tiz: [f64; LANES],
    tjx: [f64; LANES],
    tjy: [f64; LANES],
    tjz: [f64; LANES],
}

impl Lanes {
    fn new() -> Box<Self> {
        let z = [0.0; LANES];
        Box::new(Self {
            k: [0; LANES],
            i: [0; LANES],
            j: [0; LANES],
            dx: z,
            dy: z,
            dz: z,
            // a harmless geometry in unused lanes: unit distance, touching, at rest
            rsq: [1.0; LANES],
            ri: [1.0; LANES],
            rj: [1.0; LANES],
            m_eff: [1.0; LANES],
            vx: z,
            vy: z,
            vz: z,
            sx: z,
            sy: z,
            sz: z,
            ux: z,
            uy: z,
            uz: z,
            fx: z,
            fy: z,
            fz: z,
            fnm: z,
            h: z,
            tix: z,
            tiy: z,
            tiz: z,
            tjx: z,
            tjy: z,
            tjz: z,
        })
    }
}

/// Reusable scratch of one half of the pass.
#[derive(Clone)]
pub(crate) struct Scratch {
    lanes: Box<Lanes>,
}

impl Default for Scratch {
    fn default() -> Self {
        Self {
            lanes: Lanes::new(),
        }
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("force_pass::Scratch")
    }
}

/// Where a half's forces go: `force[k − first]`, `torque[k − first]` for sphere k ≥ first.
pub(crate) struct Sums<'a> {
    /// First sphere covered by the arrays.
    pub first: usize,
    /// Force on each sphere from `first` on [k_m d].
    pub force: &'a mut [Vec3],
    /// Torque on each sphere from `first` on [k_m d²].
    pub torque: &'a mut [Vec3],
    /// Force and torque on the spheres after those (from `first + force.len()` on), kept
    /// apart: the first sphere of a pair is never there, only the second. These are zeroed
    /// only where non-zero, so that the cache lines another thread reads stay clean
    /// when this pass has nothing for them.
    pub beyond: Option<(&'a mut [Vec3], &'a mut [Vec3])>,
    /// Rows of `beyond` that the caller knows to be +0.0 already (no pass has written them
    /// since they were last zeroed): left alone, so that a pass need not read all of a long
    /// `beyond` to find the few rows it dirtied last time. Empty: look at every row.
    pub beyond_clean: std::ops::Range<usize>,
}

/// Zero the sums, then add the contact forces of `pairs` in list order, updating their
/// histories. Returns the number of touching pairs.
///
/// Panics if the arrays differ in length or a pair names a sphere outside `sph` or below
/// `sums.first`.
pub(crate) fn accumulate(
    law: &ContactLaw,
    sph: Spheres<'_>,
    pairs: Pairs<'_>,
    state: PairState<'_>,
    sums: Sums<'_>,
    scratch: &mut Scratch,
) -> usize {
    accumulate_with(Kernel::detect(), law, sph, pairs, state, sums, scratch)
}

fn accumulate_with(
    kernel: Kernel,
    law: &ContactLaw,
    sph: Spheres<'_>,
    pairs: Pairs<'_>,
    state: PairState<'_>,
    sums: Sums<'_>,
    scratch: &mut Scratch,
) -> usize {
    let Sums {
        first,
        force,
        torque,
        beyond,
        beyond_clean,
    } = sums;
    force.iter_mut().for_each(|f| *f = Vec3::zeros());
    torque.iter_mut().for_each(|t| *t = Vec3::zeros());
    let (beyond_force, beyond_torque) = beyond.unwrap_or((&mut [], &mut []));
    let rows = beyond_force.len();
    let (clean_lo, clean_hi) = if beyond_clean.is_empty() {
        (rows, rows)
    } else {
        (beyond_clean.start.min(rows), beyond_clean.end.min(rows))
    };
    for rows in [&mut *beyond_force, &mut *beyond_torque] {
        zero_dirty_rows(&mut rows[..clean_lo]);
        zero_dirty_rows(&mut rows[clean_hi..]);
    }
    let split = force.len();
    let n = pairs.pi.len();
    assert!(
        pairs.pj.len() == n
            && pairs.m_eff.len() == n
            && pairs.radsum.len() == n
            && state.shear.len() == n
            && state.touching.len() == n,
        "pair arrays of unequal length"
    );
    let spheres = sph.pos.len();
    assert!(
        sph.vel.len() == spheres
            && sph.omega.len() == spheres
            && sph.radius.len() == spheres
            && first <= spheres
            && force.len() + beyond_force.len() == spheres - first
            && torque.len() == force.len()
            && beyond_torque.len() == beyond_force.len(),
        "sphere arrays of unequal length"
    );
    // the vector stage reads positions by index without bounds checks: check them here once
    // (integer reductions that vectorise: `index_bounds`)
    let (lo_i, hi_i, _) = index_bounds(pairs.pi, None);
    assert!(
        n == 0 || (hi_i as usize) < first + split,
        "a pair's first sphere {hi_i} lies beyond the sums' first part"
    );
    let (lo_j, hi_j, _) = index_bounds(pairs.pj, None);
    let (lo, hi) = (lo_i.min(lo_j), hi_i.max(hi_j));
    assert!(
        n == 0 || ((hi as usize) < spheres && lo as usize >= first),
        "pairs name spheres {lo}..={hi}, outside {first}..{spheres}"
    );
    let mut pass = Pass {
        law,
        kernel,
        sph,
        pairs,
        shear: state.shear,
        touching: state.touching,
        first,
        split,
        force,
        torque,
        beyond_force,
        beyond_torque,
        l: &mut scratch.lanes,
        filled: 0,
        contacts: 0,
    };
    match kernel {
        // SAFETY: the CPU has AVX-512 F/BW/VL (that is how `kernel` was chosen) and every
        // index in the list was checked against the sphere arrays above.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { avx512::select(&mut pass) },
        _ => {
            for k in 0..n {
                if k % 8 == 0 && k + AHEAD + 8 <= n {
                    // SAFETY: k + AHEAD + 8 <= n, and every index was checked above
                    unsafe { prefetch_ahead(&pass, k + AHEAD) };
                }
                pass.select_one(k);
            }
        }
    }
    pass.flush(pass.filled);
    pass.contacts
}

/// Pairs between the one a prefetch is for and the one being selected: far enough that
/// a row from memory (~100 ns, about five pairs' work at 110 000 grains) has arrived, near
/// enough that the lines asked for stay in L1 (about 340 of them, 21 KB, in flight).
pub(crate) const AHEAD: usize = 64;

/// Ask the cache for what pairs `k..k + 8` will read: their rows of the pair arrays (the
/// gathers of the select and gather stages do not train the hardware's stride
/// prefetchers) and the rows of their spheres. Changes no value.
///
/// # Safety
/// `k + 8` must not exceed the pair count, and the pairs' spheres must be rows of `p.sph`
/// (a prefetch of any address is harmless; the pair arrays are read).
#[inline(always)]
unsafe fn prefetch_ahead(p: &Pass<'_, '_>, k: usize) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing and faults on no address
    let line = |ptr: *const u8| unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(ptr as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let line = |_: *const u8| {};
    let (pos, vel, omega) = (p.sph.pos.as_ptr(), p.sph.vel.as_ptr(), p.sph.omega.as_ptr());
    let shear = p.shear.as_ptr().add(k) as *const u8;
    line(shear);
    line(shear.add(64));
    line(shear.add(128));
    line(p.pairs.radsum.as_ptr().add(k) as *const u8);
    line(p.pairs.m_eff.as_ptr().add(k) as *const u8);
    line(p.touching.as_ptr().add(k) as *const u8);
    let radius = p.sph.radius.as_ptr();
    let i = *p.pairs.pi.get_unchecked(k) as usize;
    for r in [pos, vel, omega] {
        line(r.add(i) as *const u8);
    }
    line(radius.add(i) as *const u8);
    for b in 0..8 {
        let j = *p.pairs.pj.get_unchecked(k + b) as usize;
        for r in [pos, vel, omega] {
            line(r.add(j) as *const u8);
        }
        line(radius.add(j) as *const u8);
    }
}

/// Zero the rows of `rows` that are not all +0.0, eight at a time (most are +0.0 already):
/// rows left alone stay clean in the cache of the thread that reads them next.
fn zero_dirty_rows(rows: &mut [Vec3]) {
    for chunk in rows.chunks_mut(8) {
        let dirty = chunk.iter().fold(0u64, |a, v| {
            a | v.x.to_bits() | v.y.to_bits() | v.z.to_bits()
        });
        if dirty != 0 {
            chunk.fill(Vec3::zeros());
        }
    }
}

/// The smallest and largest of `v` ((u32::MAX, 0) when empty), and, when `below` is given,
/// one past the largest element below it (0 when none is); with AVX2 when the CPU has it
/// (the list is scanned every step).
pub(crate) fn index_bounds(v: &[u32], below: Option<u32>) -> (u32, u32, u32) {
    #[inline(always)]
    fn plain(v: &[u32], below: Option<u32>) -> (u32, u32, u32) {
        // integer reductions without selects, which the compiler vectorises
        let lo = v.iter().copied().fold(u32::MAX, u32::min);
        let hi = v.iter().copied().fold(0, u32::max);
        let end = below.map_or(0, |limit| {
            // limit − 1 − x for x < limit, u32::MAX for the others: the smallest is
            // limit − 1 − (the largest x below the limit)
            let least = v
                .iter()
                .map(|&x| x.max(limit).wrapping_sub(x).wrapping_sub(1))
                .fold(u32::MAX, u32::min);
            if least == u32::MAX {
                0
            } else {
                limit - least
            }
        });
        (lo, hi, end)
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2(v: &[u32], below: Option<u32>) -> (u32, u32, u32) {
            plain(v, below)
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { avx2(v, below) };
        }
    }
    plain(v, below)
}

/// The state of one half's pass: inputs, outputs and the block being filled.
struct Pass<'p, 'a> {
    law: &'p ContactLaw,
    kernel: Kernel,
    sph: Spheres<'a>,
    pairs: Pairs<'a>,
    shear: &'p mut [Vec3],
    touching: &'p mut [bool],
    first: usize,
    split: usize,
    force: &'p mut [Vec3],
    torque: &'p mut [Vec3],
    beyond_force: &'p mut [Vec3],
    beyond_torque: &'p mut [Vec3],
    l: &'p mut Lanes,
    filled: usize,
    contacts: usize,
}

impl Pass<'_, '_> {
    /// Stage 1 for pair `k`: separation, touching test, branch-free append.
    #[inline(always)]
    fn select_one(&mut self, k: usize) {
        let (i, j) = (self.pairs.pi[k], self.pairs.pj[k]);
        let sph = &self.sph;
        let d = sph.bx.min_image(sph.pos[i as usize] - sph.pos[j as usize]);
        let rsq = d.norm_squared();
        let rs = self.pairs.radsum[k];
        // NaN (a diverged position) counts as touching, so that it reaches the forces
        let touching = matches!(
            rsq.partial_cmp(&(rs * rs)),
            Some(std::cmp::Ordering::Less) | None
        );
        let (l, q) = (&mut *self.l, self.filled);
        l.k[q] = k as u32;
        l.i[q] = i;
        l.j[q] = j;
        l.dx[q] = d.x;
        l.dy[q] = d.y;
        l.dz[q] = d.z;
        l.rsq[q] = rsq;
        self.filled += touching as usize;
        if !touching && self.touching[k] {
            self.shear[k] = Vec3::zeros();
        }
        self.touching[k] = touching;
        self.flush_full();
    }

    /// Run a full block, keeping any lanes appended past it for the next one.
    #[inline(always)]
    fn flush_full(&mut self) {
        if self.filled < BLOCK {
            return;
        }
        self.flush(BLOCK);
        let extra = self.filled - BLOCK;
        let l = &mut *self.l;
        for q in 0..extra {
            let from = BLOCK + q;
            l.k[q] = l.k[from];
            l.i[q] = l.i[from];
            l.j[q] = l.j[from];
            l.dx[q] = l.dx[from];
            l.dy[q] = l.dy[from];
            l.dz[q] = l.dz[from];
            l.rsq[q] = l.rsq[from];
        }
        self.filled = extra;
    }

    /// The kinematics of the first `count` lanes, one pair at a time.
    #[inline(always)]
    fn gather_portable(&mut self, count: usize) {
        let (l, sph) = (&mut *self.l, &self.sph);
        for q in 0..count {
            let (k, i, j) = (l.k[q] as usize, l.i[q] as usize, l.j[q] as usize);
            let (ri, rj) = (sph.radius[i], sph.radius[j]);
            let v = sph.vel[i] - sph.vel[j];
            let s = sph.omega[i] * ri + sph.omega[j] * rj;
            let u = self.shear[k];
            l.ri[q] = ri;
            l.rj[q] = rj;
            l.m_eff[q] = self.pairs.m_eff[k];
            (l.vx[q], l.vy[q], l.vz[q]) = (v.x, v.y, v.z);
            (l.sx[q], l.sy[q], l.sz[q]) = (s.x, s.y, s.z);
            (l.ux[q], l.uy[q], l.uz[q]) = (u.x, u.y, u.z);
        }
    }

    /// Stages 2 and 3 for the first `count` lanes of the block.
    #[inline(always)]
    fn flush(&mut self, count: usize) {
        if count == 0 {
            return;
        }
        // gather the kinematics of the touching pairs
        match self.kernel {
            // SAFETY: the CPU has AVX-512 F/BW/VL; the lanes below `count` hold pairs
            // selected in this pass (k below the pair count, i and j checked against the
            // sphere arrays in `accumulate_with`).
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { avx512::gather(self, count) },
            _ => self.gather_portable(count),
        }
        let l = &mut *self.l;
        self.kernel.run(self.law, l, count);
        // scatter, in list order (the arrays as locals, so that their addresses stay in
        // registers across the stores)
        let (first, split) = (self.first, self.split);
        let (force, torque) = (&mut *self.force, &mut *self.torque);
        let (beyond_force, beyond_torque) = (&mut *self.beyond_force, &mut *self.beyond_torque);
        for q in 0..count {
            let (i, j) = (l.i[q] as usize, l.j[q] as usize);
            let f = Vec3::new(l.fx[q], l.fy[q], l.fz[q]);
            let ti = Vec3::new(l.tix[q], l.tiy[q], l.tiz[q]);
            let tj = Vec3::new(l.tjx[q], l.tjy[q], l.tjz[q]);
            // SAFETY: the lanes hold pairs selected in this pass, whose spheres
            // `accumulate_with` checked: first <= i < first + split and
            // first <= j < first + split + beyond.len().
            unsafe {
                let i = i - first;
                *force.get_unchecked_mut(i) += f;
                *torque.get_unchecked_mut(i) -= ti;
                let j = j - first;
                if j < split {
                    *force.get_unchecked_mut(j) -= f;
                    *torque.get_unchecked_mut(j) -= tj;
                } else {
                    *beyond_force.get_unchecked_mut(j - split) -= f;
                    *beyond_torque.get_unchecked_mut(j - split) -= tj;
                }
            }
        }
        // the histories, each pair's own slot
        let shear = &mut *self.shear;
        for q in 0..count {
            let k = l.k[q] as usize;
            // SAFETY: k is a pair of this pass, below the pair count (the length of `shear`).
            unsafe { *shear.get_unchecked_mut(k) = Vec3::new(l.ux[q], l.uy[q], l.uz[q]) };
        }
        self.contacts += count;
    }
}

/// Stage 1 eight pairs at a time with AVX-512: positions gathered by index, minimum image
/// and touching test under masks, touching lanes compressed into the block. The same
/// operations as [`Pass::select_one`] in the same order, so the same bits.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{prefetch_ahead, Pass, AHEAD, BLOCK};
    use crate::engine::state::particles::Vec3;
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU must have AVX-512 F, BW and VL, and every index in `p.pairs` must be below
    /// `p.sph.pos.len()`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    pub(super) unsafe fn select(p: &mut Pass<'_, '_>) {
        let n = p.pairs.pi.len();
        let n8 = n - n % 8;
        let base = p.sph.pos.as_ptr() as *const f64;
        let (lx, ly) = (p.sph.bx.lx, p.sph.bx.ly);
        let (hx, hy) = (0.5 * lx, 0.5 * ly);
        let (vlx, vly) = (_mm512_set1_pd(lx), _mm512_set1_pd(ly));
        let (vhx, vhy) = (_mm512_set1_pd(hx), _mm512_set1_pd(hy));
        let (vmhx, vmhy) = (_mm512_set1_pd(-hx), _mm512_set1_pd(-hy));
        let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let one = _mm_set1_epi8(1);
        let mut k = 0;
        while k < n8 {
            if k + AHEAD + 8 <= n {
                // SAFETY: k + AHEAD + 8 <= n bounds the pair arrays read here, and the
                // spheres they name are below pos.len() (checked by the caller)
                prefetch_ahead(p, k + AHEAD);
            }
            // SAFETY (whole loop body): k + 8 <= n bounds every unaligned load and store of
            // the pair arrays; gathered indices are below pos.len() (checked by the caller),
            // and a Vec3 is three contiguous f64 (x, y, z); lane stores at `filled` write at
            // most 8 slots past it, and filled < BLOCK on entry (LANES = BLOCK + 8).
            let vi = _mm256_loadu_si256(p.pairs.pi.as_ptr().add(k) as *const __m256i);
            let vj = _mm256_loadu_si256(p.pairs.pj.as_ptr().add(k) as *const __m256i);
            let i3 = _mm256_add_epi32(vi, _mm256_slli_epi32::<1>(vi));
            let j3 = _mm256_add_epi32(vj, _mm256_slli_epi32::<1>(vj));
            let xi = _mm512_i32gather_pd::<8>(i3, base);
            let yi = _mm512_i32gather_pd::<8>(i3, base.add(1));
            let zi = _mm512_i32gather_pd::<8>(i3, base.add(2));
            let xj = _mm512_i32gather_pd::<8>(j3, base);
            let yj = _mm512_i32gather_pd::<8>(j3, base.add(1));
            let zj = _mm512_i32gather_pd::<8>(j3, base.add(2));
            let dx = _mm512_sub_pd(xi, xj);
            let dy = _mm512_sub_pd(yi, yj);
            let dz = _mm512_sub_pd(zi, zj);
            // minimum image: d > L/2 → d − L, else d < −L/2 → d + L
            let dx = {
                let hi = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(dx, vhx);
                let lo = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(dx, vmhx);
                let t = _mm512_mask_sub_pd(dx, hi, dx, vlx);
                _mm512_mask_add_pd(t, lo & !hi, dx, vlx)
            };
            let dy = {
                let hi = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(dy, vhy);
                let lo = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(dy, vmhy);
                let t = _mm512_mask_sub_pd(dy, hi, dy, vly);
                _mm512_mask_add_pd(t, lo & !hi, dy, vly)
            };
            let rsq = _mm512_add_pd(
                _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                _mm512_mul_pd(dz, dz),
            );
            let rs = _mm512_loadu_pd(p.pairs.radsum.as_ptr().add(k));
            let apart = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(rsq, _mm512_mul_pd(rs, rs));
            let touch: u8 = !apart;
            // histories of pairs that stopped touching
            let flags = p.touching.as_mut_ptr().add(k) as *mut u8;
            let was = _mm_test_epi8_mask(_mm_loadl_epi64(flags as *const __m128i), one) as u8;
            let opened = was & !touch;
            if opened != 0 {
                for b in 0..8 {
                    if opened & (1 << b) != 0 {
                        p.shear[k + b] = Vec3::zeros();
                    }
                }
            }
            _mm_storel_epi64(flags as *mut __m128i, _mm_maskz_mov_epi8(touch as u16, one));
            // append the touching lanes
            let q = p.filled;
            let l = &mut *p.l;
            let kv = _mm256_add_epi32(_mm256_set1_epi32(k as i32), iota);
            _mm256_storeu_si256(
                l.k.as_mut_ptr().add(q) as *mut __m256i,
                _mm256_maskz_compress_epi32(touch, kv),
            );
            _mm256_storeu_si256(
                l.i.as_mut_ptr().add(q) as *mut __m256i,
                _mm256_maskz_compress_epi32(touch, vi),
            );
            _mm256_storeu_si256(
                l.j.as_mut_ptr().add(q) as *mut __m256i,
                _mm256_maskz_compress_epi32(touch, vj),
            );
            _mm512_storeu_pd(
                l.dx.as_mut_ptr().add(q),
                _mm512_maskz_compress_pd(touch, dx),
            );
            _mm512_storeu_pd(
                l.dy.as_mut_ptr().add(q),
                _mm512_maskz_compress_pd(touch, dy),
            );
            _mm512_storeu_pd(
                l.dz.as_mut_ptr().add(q),
                _mm512_maskz_compress_pd(touch, dz),
            );
            _mm512_storeu_pd(
                l.rsq.as_mut_ptr().add(q),
                _mm512_maskz_compress_pd(touch, rsq),
            );
            p.filled = q + touch.count_ones() as usize;
            debug_assert!(p.filled < BLOCK + 8);
            p.flush_full();
            k += 8;
        }
        for k in n8..n {
            p.select_one(k);
        }
    }

    /// [`Pass::gather_portable`] eight lanes at a time: the same products and sums, with the
    /// spheres' and pairs' data gathered by index (masked past `count`).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F, BW and VL; the first `count` lanes must hold pairs of
    /// this pass (k below the pair count, i and j below the sphere count).
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    pub(super) unsafe fn gather(p: &mut Pass<'_, '_>, count: usize) {
        let vel = p.sph.vel.as_ptr() as *const f64;
        let omega = p.sph.omega.as_ptr() as *const f64;
        let radius = p.sph.radius.as_ptr();
        let m_eff = p.pairs.m_eff.as_ptr();
        let shear = p.shear.as_ptr() as *const f64;
        let l = &mut *p.l;
        let zero = _mm512_setzero_pd();
        let mut q = 0;
        while q < count {
            // SAFETY (loop body): masked lanes past `count` load nothing; the others index
            // valid entries (the function's contract); the 8-lane loads and stores stay
            // inside LANES = BLOCK + 8 since q < count <= BLOCK.
            let left = count - q;
            let m: u8 = if left >= 8 { 0xff } else { (1u8 << left) - 1 };
            let kv = _mm256_loadu_si256(l.k.as_ptr().add(q) as *const __m256i);
            let iv = _mm256_loadu_si256(l.i.as_ptr().add(q) as *const __m256i);
            let jv = _mm256_loadu_si256(l.j.as_ptr().add(q) as *const __m256i);
            let k3 = _mm256_add_epi32(kv, _mm256_slli_epi32::<1>(kv));
            let i3 = _mm256_add_epi32(iv, _mm256_slli_epi32::<1>(iv));
            let j3 = _mm256_add_epi32(jv, _mm256_slli_epi32::<1>(jv));
            let ri = _mm512_mask_i32gather_pd::<8>(zero, m, iv, radius);
            let rj = _mm512_mask_i32gather_pd::<8>(zero, m, jv, radius);
            let mut v = [zero; 3];
            let mut spin = [zero; 3];
            let mut u = [zero; 3];
            for c in 0..3 {
                let vi = _mm512_mask_i32gather_pd::<8>(zero, m, i3, vel.add(c));
                let vj = _mm512_mask_i32gather_pd::<8>(zero, m, j3, vel.add(c));
                v[c] = _mm512_sub_pd(vi, vj);
                let oi = _mm512_mask_i32gather_pd::<8>(zero, m, i3, omega.add(c));
                let oj = _mm512_mask_i32gather_pd::<8>(zero, m, j3, omega.add(c));
                spin[c] = _mm512_add_pd(_mm512_mul_pd(oi, ri), _mm512_mul_pd(oj, rj));
                u[c] = _mm512_mask_i32gather_pd::<8>(zero, m, k3, shear.add(c));
            }
            let me = _mm512_mask_i32gather_pd::<8>(zero, m, kv, m_eff);
            _mm512_storeu_pd(l.ri.as_mut_ptr().add(q), ri);
            _mm512_storeu_pd(l.rj.as_mut_ptr().add(q), rj);
            _mm512_storeu_pd(l.m_eff.as_mut_ptr().add(q), me);
            _mm512_storeu_pd(l.vx.as_mut_ptr().add(q), v[0]);
            _mm512_storeu_pd(l.vy.as_mut_ptr().add(q), v[1]);
            _mm512_storeu_pd(l.vz.as_mut_ptr().add(q), v[2]);
            _mm512_storeu_pd(l.sx.as_mut_ptr().add(q), spin[0]);
            _mm512_storeu_pd(l.sy.as_mut_ptr().add(q), spin[1]);
            _mm512_storeu_pd(l.sz.as_mut_ptr().add(q), spin[2]);
            _mm512_storeu_pd(l.ux.as_mut_ptr().add(q), u[0]);
            _mm512_storeu_pd(l.uy.as_mut_ptr().add(q), u[1]);
            _mm512_storeu_pd(l.uz.as_mut_ptr().add(q), u[2]);
            q += 8;
        }
    }
}

/// Which instruction set runs the lane loop (detected once per pass; the arithmetic and so
/// the result are the same on all of them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Kernel {
    #[inline]
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512bw")
                && std::is_x86_feature_detected!("avx512vl")
            {
                return Self::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Self::Avx2;
            }
        }
        Self::Portable
    }

    #[inline(always)]
    fn run(self, law: &ContactLaw, l: &mut Lanes, count: usize) {
        match self {
            Self::Portable => law_lanes_either(law, l, count),
            // SAFETY: these variants are only constructed by `detect` after the CPU reported
            // the feature.
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => unsafe { law_lanes_avx2(law, l, count) },
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => unsafe { law_lanes_avx512(law, l, count) },
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn law_lanes_avx2(law: &ContactLaw, l: &mut Lanes, count: usize) {
    law_lanes_either(law, l, count)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn law_lanes_avx512(law: &ContactLaw, l: &mut Lanes, count: usize) {
    law_lanes_either(law, l, count)
}

/// [`law_lanes`] compiled once per law (the Hookean one without the Hertzian scale's work).
#[inline(always)]
fn law_lanes_either(law: &ContactLaw, l: &mut Lanes, count: usize) {
    if law.hertz {
        law_lanes::<true>(law, l, count)
    } else {
        law_lanes::<false>(law, l, count)
    }
}

/// The contact law of `contact::contact_force` on all lanes of a block (lanes past the
/// filled ones hold harmless stale data). Every `if` below is a select between values that
/// are both computed, so the loops have no branches and vectorise.
///
/// The law runs as three loops over the block, each ending where the next one's square root
/// or division begins: (1) the normal and the overlap, (2) the normal force, the relative
/// tangential velocity and the rotated history, (3) the tangential force and its Coulomb cap.
/// One loop over the whole law is a chain of six square roots and divisions per lane, longer
/// than the CPU can look ahead across lanes; three short ones let it overlap the lanes. Each
/// lane's operations are those of the one loop, in the same order, so the same bits.
#[inline(always)]
fn law_lanes<const HERTZ: bool>(law: &ContactLaw, l: &mut Lanes, count: usize) {
    let (kn, kt, gamma_n, gamma_t, mu, dt) =
        (law.kn, law.kt, law.gamma_n, law.gamma_t, law.mu, law.dt);
    let (clip, rescale, zero_capped) = (
        law.clip_attractive,
        law.history_rescale,
        law.zero_capped_without_history,
    );
    let inv_kt = 1.0 / kt;
    // whole vectors of 8 lanes (the lanes past `count` hold harmless stale data)
    let lanes = count.next_multiple_of(8).min(BLOCK);

    // (1) the unit normal (in place of the separation) and the overlap (in place of r²)
    for q in 0..lanes {
        let r = l.rsq[q].sqrt();
        let inv = 1.0 / r;
        (l.dx[q], l.dy[q], l.dz[q]) = (l.dx[q] * inv, l.dy[q] * inv, l.dz[q] * inv);
        l.rsq[q] = (l.ri[q] + l.rj[q]) - r;
    }

    // (2) normal force; tangential velocity (in place of v); history rotated into the
    // tangent plane (length kept unless told otherwise) and advanced (in place)
    for q in 0..lanes {
        let (nx, ny, nz) = (l.dx[q], l.dy[q], l.dz[q]);
        let overlap = l.rsq[q];
        let (vx, vy, vz) = (l.vx[q], l.vy[q], l.vz[q]);
        let m = l.m_eff[q];
        let vn = vx * nx + vy * ny + vz * nz;
        // Hertzian scale sqrt(δ R_eff), or 1 (the Hookean law: multiplying by 1 keeps its bits)
        let h = if HERTZ {
            (overlap * (l.ri[q] * l.rj[q] / (l.ri[q] + l.rj[q]))).sqrt()
        } else {
            1.0
        };
        let f_raw = h * (kn * overlap - m * gamma_n * vn);
        l.fnm[q] = if clip && f_raw < 0.0 { 0.0 } else { f_raw };
        if HERTZ {
            l.h[q] = h;
        }
        let (sx, sy, sz) = (l.sx[q], l.sy[q], l.sz[q]);
        let (csx, csy, csz) = (sy * nz - sz * ny, sz * nx - sx * nz, sx * ny - sy * nx);
        let vtx = (vx - nx * vn) - csx;
        let vty = (vy - ny * vn) - csy;
        let vtz = (vz - nz * vn) - csz;
        (l.vx[q], l.vy[q], l.vz[q]) = (vtx, vty, vtz);

        let (ux, uy, uz) = (l.ux[q], l.uy[q], l.uz[q]);
        let un = ux * nx + uy * ny + uz * nz;
        let len2 = ux * ux + uy * uy + uz * uz;
        let (px, py, pz) = (ux - nx * un, uy - ny * un, uz - nz * un);
        let proj2 = px * px + py * py + pz * pz;
        let scale = if proj2 > 0.0 {
            (len2 / proj2).sqrt()
        } else {
            0.0
        };
        let (px, py, pz) = if rescale {
            (px * scale, py * scale, pz * scale)
        } else {
            (px, py, pz)
        };
        let rotate = un != 0.0;
        l.ux[q] = if rotate { px } else { ux } + vtx * dt;
        l.uy[q] = if rotate { py } else { uy } + vty * dt;
        l.uz[q] = if rotate { pz } else { uz } + vtz * dt;
    }

    // (3) tangential force, Coulomb cap; the forces and torque arms
    for q in 0..lanes {
        let (nx, ny, nz) = (l.dx[q], l.dy[q], l.dz[q]);
        let (vtx, vty, vtz) = (l.vx[q], l.vy[q], l.vz[q]);
        let (ux, uy, uz) = (l.ux[q], l.uy[q], l.uz[q]);
        let fnm = l.fnm[q];
        // the Hookean law's scale is the constant 1, as in loop (2): no division by it
        let h = if HERTZ { l.h[q] } else { 1.0 };
        let damp = l.m_eff[q] * gamma_t;
        let ftx = (-(ux * kt) - vtx * damp) * h;
        let fty = (-(uy * kt) - vty * damp) * h;
        let ftz = (-(uz * kt) - vtz * damp) * h;
        let ft2 = ftx * ftx + fty * fty + ftz * ftz;
        let f_crit = mu * fnm.abs();
        let slide = ft2 > f_crit * f_crit;
        let ft_mag = ft2.sqrt();
        let shrink = slide && ft_mag > 0.0;
        let s = f_crit / ft_mag;
        let (gx, gy, gz) = if shrink {
            (ftx * s, fty * s, ftz * s)
        } else {
            (ftx, fty, ftz)
        };
        let reset = slide && kt > 0.0 && h > 0.0;
        let inv_h = 1.0 / h;
        let (wx, wy, wz) = (
            -(gx * inv_h + vtx * damp) * inv_kt,
            -(gy * inv_h + vty * damp) * inv_kt,
            -(gz * inv_h + vtz * damp) * inv_kt,
        );
        // LAMMPS' set-up convention: no tangential force for a capped contact without history
        let none = zero_capped && slide && (ux * ux + uy * uy + uz * uz) == 0.0;
        let keep_u = none || !reset;
        l.ux[q] = if keep_u { ux } else { wx };
        l.uy[q] = if keep_u { uy } else { wy };
        l.uz[q] = if keep_u { uz } else { wz };
        let (fnx, fny, fnz) = (nx * fnm, ny * fnm, nz * fnm);
        l.fx[q] = if none { fnx } else { fnx + gx };
        l.fy[q] = if none { fny } else { fny + gy };
        l.fz[q] = if none { fnz } else { fnz + gz };
        let cx = if none { 0.0 } else { ny * gz - nz * gy };
        let cy = if none { 0.0 } else { nz * gx - nx * gz };
        let cz = if none { 0.0 } else { nx * gy - ny * gx };
        // the torque arms here, in the vector loop, rather than in the scalar scatter
        let (ri, rj) = (l.ri[q], l.rj[q]);
        (l.tix[q], l.tiy[q], l.tiz[q]) = (cx * ri, cy * ri, cz * ri);
        (l.tjx[q], l.tjy[q], l.tjz[q]) = (cx * rj, cy * rj, cz * rj);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::state::rng::Rng;
    use crate::engine::step::contact::{contact_force, PairKinematics};

    /// The plain loop the blocked pass replaces: test and law pair by pair.
    fn plain_pass(
        law: &ContactLaw,
        sph: Spheres<'_>,
        pairs: Pairs<'_>,
        shear: &mut [Vec3],
        force: &mut [Vec3],
        torque: &mut [Vec3],
    ) -> usize {
        force.iter_mut().for_each(|f| *f = Vec3::zeros());
        torque.iter_mut().for_each(|t| *t = Vec3::zeros());
        let mut contacts = 0;
        #[allow(clippy::needless_range_loop)] // k indexes five arrays in step
        for k in 0..pairs.pi.len() {
            let (i, j) = (pairs.pi[k] as usize, pairs.pj[k] as usize);
            let d = sph.bx.min_image(sph.pos[i] - sph.pos[j]);
            let rsq = d.norm_squared();
            let (ri, rj) = (sph.radius[i], sph.radius[j]);
            let radsum = ri + rj;
            if rsq >= radsum * radsum {
                shear[k] = Vec3::zeros();
                continue;
            }
            let r = rsq.sqrt();
            let kin = PairKinematics {
                n: d * (1.0 / r),
                overlap: radsum - r,
                v_rel: sph.vel[i] - sph.vel[j],
                spin_sum: sph.omega[i] * ri + sph.omega[j] * rj,
                m_eff: pairs.m_eff[k],
                r_eff: ri * rj / radsum,
            };
            let out = contact_force(law, &kin, &mut shear[k]);
            force[i] += out.force;
            force[j] -= out.force;
            torque[i] -= out.n_cross_ft * ri;
            torque[j] -= out.n_cross_ft * rj;
            contacts += 1;
        }
        contacts
    }

    /// A random dense packing with random velocities, spins and histories: many touching
    /// pairs (some sliding, some new, some opening), pairs across the periodic edges.
    struct Case {
        pos: Vec<Vec3>,
        vel: Vec<Vec3>,
        omega: Vec<Vec3>,
        radius: Vec<f64>,
        pi: Vec<u32>,
        pj: Vec<u32>,
        m_eff: Vec<f64>,
        radsum: Vec<f64>,
        shear: Vec<Vec3>,
        bx: PeriodicBox,
    }

    fn case(seed: u64, n: usize) -> Case {
        let mut rng = Rng::new(seed);
        let bx = PeriodicBox { lx: 6.0, ly: 5.0 };
        let mut c = Case {
            pos: vec![],
            vel: vec![],
            omega: vec![],
            radius: vec![],
            pi: vec![],
            pj: vec![],
            m_eff: vec![],
            radsum: vec![],
            shear: vec![],
            bx,
        };
        for _ in 0..n {
            c.pos.push(Vec3::new(
                rng.range(0.0, bx.lx),
                rng.range(0.0, bx.ly),
                rng.range(0.0, 4.0),
            ));
            c.vel.push(Vec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ));
            c.omega.push(Vec3::new(
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
            ));
            c.radius.push(rng.range(0.45, 0.55));
        }
        for i in 0..n {
            for j in i + 1..n {
                let d = bx.min_image(c.pos[i] - c.pos[j]);
                let rs = c.radius[i] + c.radius[j];
                if d.norm() < rs + 0.25 {
                    c.pi.push(i as u32);
                    c.pj.push(j as u32);
                    c.m_eff.push(rng.range(0.3, 1.0));
                    c.radsum.push(rs);
                    // histories: zero (new contacts), small (sticking), large (sliding)
                    let h = match rng.next_u64() % 3 {
                        0 => Vec3::zeros(),
                        1 => Vec3::new(rng.range(-1e-3, 1e-3), rng.range(-1e-3, 1e-3), 0.0),
                        _ => Vec3::new(rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), 0.1),
                    };
                    c.shear.push(h);
                }
            }
        }
        c
    }

    /// Every kernel this CPU can run.
    fn kernels() -> Vec<Kernel> {
        let mut k = vec![Kernel::Portable];
        if Kernel::detect() != Kernel::Portable {
            k.push(Kernel::detect());
        }
        #[cfg(target_arch = "x86_64")]
        if Kernel::detect() == Kernel::Avx512 {
            k.push(Kernel::Avx2);
        }
        k
    }

    fn compare(law: &ContactLaw, seed: u64) -> usize {
        for kernel in kernels() {
            compare_with(kernel, law, seed);
        }
        case(seed, 160).pi.len()
    }

    fn compare_with(kernel: Kernel, law: &ContactLaw, seed: u64) {
        let c = case(seed, 160);
        let sph = Spheres::new(&c.pos, &c.vel, &c.omega, &c.radius, c.bx);
        let pairs = Pairs {
            pi: &c.pi,
            pj: &c.pj,
            m_eff: &c.m_eff,
            radsum: &c.radsum,
        };
        let n = c.pos.len();
        let (mut f0, mut t0) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n]);
        let (mut f1, mut t1) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n]);
        let mut s0 = c.shear.clone();
        let mut s1 = c.shear.clone();
        let mut touching: Vec<bool> = s1.iter().map(|s| *s != Vec3::zeros()).collect();
        let mut scratch = Scratch::default();
        // two passes in a row: the second sees histories written by the first
        for _ in 0..2 {
            let c0 = plain_pass(law, sph, pairs, &mut s0, &mut f0, &mut t0);
            let sums = Sums {
                first: 0,
                force: &mut f1,
                torque: &mut t1,
                beyond: None,
                beyond_clean: 0..0,
            };
            let state = PairState {
                shear: &mut s1,
                touching: &mut touching,
            };
            let c1 = accumulate_with(kernel, law, sph, pairs, state, sums, &mut scratch);
            assert_eq!(c0, c1);
            for k in 0..n {
                for a in 0..3 {
                    assert_eq!(f0[k][a].to_bits(), f1[k][a].to_bits(), "force {k}");
                    assert_eq!(t0[k][a].to_bits(), t1[k][a].to_bits(), "torque {k}");
                }
            }
            for k in 0..s0.len() {
                for a in 0..3 {
                    assert_eq!(s0[k][a].to_bits(), s1[k][a].to_bits(), "history {k}");
                }
            }
        }
    }

    /// Sums split at a sphere index (the first half's layout in a two-share step: its own
    /// grains in one array, the spheres beyond in another, zeroed only where non-zero) give
    /// the same bits as one array, also when the second array holds stale sums.
    #[test]
    fn sums_kept_apart_beyond_a_split_are_the_same() {
        let law = ContactLaw::from_config(&crate::engine::state::config::Config::default());
        let c = case(77, 160);
        let split = 80usize;
        let keep: Vec<usize> = (0..c.pi.len())
            .filter(|&k| (c.pi[k] as usize) < split)
            .collect();
        let pick_u = |v: &[u32]| keep.iter().map(|&k| v[k]).collect::<Vec<_>>();
        let pick_f = |v: &[f64]| keep.iter().map(|&k| v[k]).collect::<Vec<_>>();
        let (pi, pj) = (pick_u(&c.pi), pick_u(&c.pj));
        let (m_eff, radsum) = (pick_f(&c.m_eff), pick_f(&c.radsum));
        assert!(pj.iter().filter(|&&j| j as usize >= split).count() > 20);
        let sph = Spheres::new(&c.pos, &c.vel, &c.omega, &c.radius, c.bx);
        let pairs = Pairs {
            pi: &pi,
            pj: &pj,
            m_eff: &m_eff,
            radsum: &radsum,
        };
        let n = c.pos.len();
        let shear0: Vec<Vec3> = keep.iter().map(|&k| c.shear[k]).collect();
        for kernel in kernels() {
            let (mut f0, mut t0) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n]);
            let (mut s0, mut s1) = (shear0.clone(), shear0.clone());
            plain_pass(&law, sph, pairs, &mut s0, &mut f0, &mut t0);
            let (mut fa, mut ta) = (vec![Vec3::zeros(); split], vec![Vec3::zeros(); split]);
            // stale sums from an earlier pass, including a negative zero
            let mut fb = vec![Vec3::new(1.0, -0.0, 2.0); n - split];
            let mut tb = vec![Vec3::new(-0.0, 0.0, 0.0); n - split];
            let mut touching: Vec<bool> = s1.iter().map(|s| *s != Vec3::zeros()).collect();
            let state = PairState {
                shear: &mut s1,
                touching: &mut touching,
            };
            let sums = Sums {
                first: 0,
                force: &mut fa,
                torque: &mut ta,
                beyond: Some((&mut fb, &mut tb)),
                beyond_clean: 0..0,
            };
            let mut scratch = Scratch::default();
            accumulate_with(kernel, &law, sph, pairs, state, sums, &mut scratch);
            let joined_f: Vec<Vec3> = fa.iter().chain(&fb).copied().collect();
            let joined_t: Vec<Vec3> = ta.iter().chain(&tb).copied().collect();
            for k in 0..n {
                for a in 0..3 {
                    assert_eq!(f0[k][a].to_bits(), joined_f[k][a].to_bits(), "force {k}");
                    assert_eq!(t0[k][a].to_bits(), joined_t[k][a].to_bits(), "torque {k}");
                }
            }
        }
    }

    /// The vectorised index scan agrees with a plain search: the bounds and one past the
    /// largest index below a limit, for empty and short runs, lengths around the vector width,
    /// limits below, inside and above the values, and the extremes of u32.
    #[test]
    fn index_bounds_agree_with_a_plain_search() {
        let mut rng = Rng::new(11);
        let expected = |v: &[u32], below: Option<u32>| {
            let lo = v.iter().copied().min().unwrap_or(u32::MAX);
            let hi = v.iter().copied().max().unwrap_or(0);
            let end = below.map_or(0, |b| {
                v.iter()
                    .filter(|&&x| x < b)
                    .map(|&x| x + 1)
                    .max()
                    .unwrap_or(0)
            });
            (lo, hi, end)
        };
        let mut runs: Vec<Vec<u32>> = vec![vec![], vec![0], vec![u32::MAX], vec![u32::MAX, 0]];
        for len in [1, 7, 8, 9, 15, 16, 17, 63, 64, 65, 1500] {
            runs.push((0..len).map(|_| (rng.next_u64() % 1300) as u32).collect());
        }
        for v in &runs {
            for below in [
                None,
                Some(0),
                Some(1),
                Some(650),
                Some(1100),
                Some(u32::MAX),
            ] {
                assert_eq!(
                    index_bounds(v, below),
                    expected(v, below),
                    "{v:?} below {below:?}"
                );
            }
        }
    }

    /// The blocked pass gives the plain loop's bits: forces, torques, histories and the
    /// contact count, for the default law and for every switch of the law (clipping,
    /// projection without rescaling, LAMMPS' set-up convention with dt = 0, the Hertzian
    /// form), on packings
    /// with several blocks and a partial last block.
    #[test]
    fn blocked_pass_is_bit_identical_to_the_plain_loop() {
        let base = ContactLaw::from_config(&crate::engine::state::config::Config::default());
        let laws = [
            base,
            ContactLaw {
                clip_attractive: true,
                ..base
            },
            ContactLaw {
                history_rescale: false,
                ..base
            },
            base.holding_history(true),
            ContactLaw { kt: 0.0, ..base },
            ContactLaw {
                hertz: true,
                ..base
            },
            ContactLaw {
                hertz: true,
                clip_attractive: true,
                history_rescale: false,
                ..base
            },
        ];
        for (s, law) in laws.iter().enumerate() {
            let pairs = compare(law, 40 + s as u64);
            assert!(pairs > 3 * BLOCK, "too few pairs ({pairs}) to fill blocks");
        }
    }

    /// The detected kernel and the portable one give the same lanes.
    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        let law = ContactLaw::from_config(&crate::engine::state::config::Config::default());
        let mut rng = Rng::new(7);
        let mut a = Lanes::new();
        for q in 0..BLOCK {
            let d = Vec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            (a.dx[q], a.dy[q], a.dz[q]) = (d.x, d.y, d.z);
            a.rsq[q] = d.norm_squared();
            a.ri[q] = rng.range(0.4, 0.6);
            a.rj[q] = rng.range(0.4, 0.6);
            a.vx[q] = rng.range(-1.0, 1.0);
            a.sy[q] = rng.range(-1.0, 1.0);
            a.ux[q] = if q % 3 == 0 {
                0.0
            } else {
                rng.range(-0.1, 0.1)
            };
            a.uz[q] = rng.range(-0.1, 0.1);
        }
        let reference = a.clone();
        law_lanes_either(&law, &mut a, BLOCK);
        for kernel in kernels() {
            let mut b = reference.clone();
            kernel.run(&law, &mut b, BLOCK);
            check_lanes(&a, &b);
        }
    }

    fn check_lanes(a: &Lanes, b: &Lanes) {
        for q in 0..BLOCK {
            for (x, y) in [
                (a.fx[q], b.fx[q]),
                (a.fy[q], b.fy[q]),
                (a.fz[q], b.fz[q]),
                (a.tix[q], b.tix[q]),
                (a.tiy[q], b.tiy[q]),
                (a.tiz[q], b.tiz[q]),
                (a.tjx[q], b.tjx[q]),
                (a.tjy[q], b.tjy[q]),
                (a.tjz[q], b.tjz[q]),
                (a.ux[q], b.ux[q]),
                (a.uy[q], b.uy[q]),
                (a.uz[q], b.uz[q]),
            ] {
                assert_eq!(x.to_bits(), y.to_bits(), "lane {q}");
            }
        }
    }
}
