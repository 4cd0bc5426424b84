//! The grain phases of a velocity-Verlet step, per share of grains: the force completed from
//! the contact pass's sums (plus back faces and drag), the closing half kick, and the next
//! step's opening half kick, drift and wrap (with the neighbour list's displacement check).
//!
//! A *share* is a contiguous run of grains, one thread's part of a step (the word *lane* is
//! kept for the SIMD slots of the contact pass, `force_pass`). Per grain the operations are the same whatever
//! the shares, so shares can run in any order or at once on two threads with the same bits;
//! the back-face sums are kept per chunk of [`FACE_CHUNK`] grains and added in chunk order,
//! so they too do not depend on where shares start and end (shares start on chunk bounds).

use crate::engine::state::particles::{Particles, PeriodicBox, Vec3};
use crate::engine::step::force_pass::Spheres;

/// Grains per chunk of the back-face sums; shares start at multiples of it.
pub(crate) const FACE_CHUNK: usize = 16;

/// What a grain phase does to each grain, in this order.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GrainWork {
    /// Complete the force: add the second half's contact sums, the back faces and the drag.
    pub forces: bool,
    /// Second half kick with the completed force (end of a step).
    pub kick_end: bool,
    /// First half kick, drift and wrap (start of the next step).
    pub drift: bool,
}

impl GrainWork {
    pub(crate) const START: Self = Self {
        forces: false,
        kick_end: false,
        drift: true,
    };
    pub(crate) const BETWEEN: Self = Self {
        forces: true,
        kick_end: true,
        drift: true,
    };
    pub(crate) const END: Self = Self {
        forces: true,
        kick_end: true,
        drift: false,
    };
    pub(crate) const FORCES: Self = Self {
        forces: true,
        kick_end: false,
        drift: false,
    };
}

/// The parameters of a grain phase.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GrainStep {
    pub dt: f64,
    pub bx: PeriodicBox,
    /// Back-face stiffness [k_m/d].
    pub kf: f64,
    pub bottom_face_z: f64,
    pub top_face_z: f64,
    /// Viscous drag per unit mass [1/time].
    pub drag: f64,
    pub work: GrainWork,
}

/// Where a share's contact forces are when its phase starts.
#[derive(Clone, Copy)]
pub(crate) enum Merge<'a> {
    /// In the share's own `force`/`torque` rows (the first half of the contact pass).
    InPlace,
    /// The first half's sums kept apart (`base`) plus the second half's (`second`).
    Sum {
        base: (&'a [Vec3], &'a [Vec3]),
        second: (&'a [Vec3], &'a [Vec3]),
    },
    /// The second half's sums alone: the first half's are zero on these grains (none of
    /// its pairs names them); taken as `0.0 + s`, the same bits as `Sum` with a zero base.
    Second((&'a [Vec3], &'a [Vec3])),
    /// The sums of two or more earlier passes (`earlier`, in share order) and the share's
    /// own (`own`): ((e₀ + e₁) + …) + own (with one earlier pass, the bits of `Sum`).
    Parts {
        earlier: &'a [(&'a [Vec3], &'a [Vec3])],
        own: (&'a [Vec3], &'a [Vec3]),
    },
}

/// One share of grains, as disjoint slices of the particle arrays.
pub(crate) struct GrainShare<'a> {
    pub force: &'a mut [Vec3],
    pub torque: &'a mut [Vec3],
    pub vel: &'a mut [Vec3],
    pub omega: &'a mut [Vec3],
    pub pos: &'a mut [Vec3],
    pub image: &'a mut [[i32; 2]],
    pub radius: &'a [f64],
    pub mass: &'a [f64],
    /// h/m and h/I of each grain, repeated for its three components [time/m], [time/(m d²)].
    pub kick: &'a [f64],
    pub spin_kick: &'a [f64],
    /// Positions at the last list build (empty before the first).
    pub refs: &'a [Vec3],
    pub merge: Merge<'a>,
    /// Back-face sums [bottom, top] of the share's chunks of [`FACE_CHUNK`] grains.
    pub faces: &'a mut [[f64; 2]],
}

/// Raw views of the grain rows of the particle arrays and of the step's per-grain arrays,
/// from which shares are cut (see [`Self::share`]). Everything is derived from one pointer
/// per array, so that shares handed to two threads and the contact pass's read-only views
/// ([`crate::engine::step::force_pass::Spheres::shared`]) can coexist.
pub(crate) struct GrainRows<'a> {
    /// Grains (the first rows).
    n: usize,
    /// All spheres.
    spheres: usize,
    force: *mut Vec3,
    torque: *mut Vec3,
    vel: *mut Vec3,
    omega: *mut Vec3,
    pos: *mut Vec3,
    image: *mut [i32; 2],
    radius: &'a [f64],
    mass: &'a [f64],
    kick: &'a [f64],
    spin_kick: &'a [f64],
    refs: &'a [Vec3],
    faces: *mut [f64; 2],
    _rows: std::marker::PhantomData<&'a mut Particles>,
}

// SAFETY: a `GrainRows` stands for exclusive borrows of its rows (of `Send + Sync` data);
// sending it to or sharing it with another thread is what `share`'s contract governs.
unsafe impl Send for GrainRows<'_> {}
unsafe impl Sync for GrainRows<'_> {}

impl<'a> GrainRows<'a> {
    /// Views of all spheres of `p`, of which the first `n` are the grains; the grains' kick
    /// factors (3n each), reference positions (n, or empty) and back-face chunk sums
    /// (n / FACE_CHUNK, rounded up).
    pub fn new(
        p: &'a mut Particles,
        n: usize,
        (kick, spin_kick): (&'a [f64], &'a [f64]),
        refs: &'a [Vec3],
        faces: &'a mut [[f64; 2]],
    ) -> Self {
        assert!(
            p.len() >= n
                && kick.len() >= 3 * n
                && spin_kick.len() >= 3 * n
                && (refs.is_empty() || refs.len() >= n)
                && faces.len() >= n.div_ceil(FACE_CHUNK),
            "grain arrays shorter than the grains"
        );
        Self {
            n,
            force: p.force.as_mut_ptr(),
            torque: p.torque.as_mut_ptr(),
            vel: p.vel.as_mut_ptr(),
            omega: p.omega.as_mut_ptr(),
            pos: p.pos.as_mut_ptr(),
            image: p.image.as_mut_ptr(),
            spheres: p.len(),
            radius: &p.radius,
            mass: &p.mass[..n],
            kick: &kick[..3 * n],
            spin_kick: &spin_kick[..3 * n],
            refs: if refs.is_empty() { refs } else { &refs[..n] },
            faces: faces.as_mut_ptr(),
            _rows: std::marker::PhantomData,
        }
    }

    /// The contact pass's view of all the spheres (grains and plates).
    ///
    /// # Safety
    /// While a pass reads through it, no share may hold the rows its pairs name.
    pub unsafe fn spheres(&self, bx: PeriodicBox) -> Spheres<'a> {
        debug_assert_eq!(self.radius.len(), self.spheres);
        // SAFETY: the pointers cover all `spheres` rows for 'a; the rest is the caller's.
        unsafe { Spheres::shared((self.pos, self.vel, self.omega), self.radius, bx) }
    }

    /// The force and torque rows `lo..hi` of the spheres (for a contact pass's sums).
    ///
    /// # Safety
    /// Nothing else may access these rows while the slices live.
    pub unsafe fn sums(&self, lo: usize, hi: usize) -> (&'a mut [Vec3], &'a mut [Vec3]) {
        assert!(
            lo <= hi && hi <= self.spheres,
            "rows {lo}..{hi} of {}",
            self.spheres
        );
        // SAFETY: within the rows the pointers were taken from; exclusivity is the caller's.
        unsafe {
            (
                std::slice::from_raw_parts_mut(self.force.add(lo), hi - lo),
                std::slice::from_raw_parts_mut(self.torque.add(lo), hi - lo),
            )
        }
    }

    /// The share of grains `lo..hi` (`lo` a multiple of [`FACE_CHUNK`] unless the share is
    /// empty, `hi` one or `n`).
    ///
    /// # Safety
    /// While the share lives, nothing else may access its rows of the grain arrays or its
    /// chunks of the face sums: shares in use at the same time must be disjoint, and no
    /// contact pass may read their positions, velocities or spins meanwhile (how the step
    /// meets this: `crate::engine::step::shares`).
    pub unsafe fn share<'s>(&'s self, lo: usize, hi: usize, merge: Merge<'s>) -> GrainShare<'s> {
        assert!(
            lo <= hi && hi <= self.n && (lo.is_multiple_of(FACE_CHUNK) || lo == hi),
            "share {lo}..{hi} of {} grains",
            self.n
        );
        assert!(
            hi.is_multiple_of(FACE_CHUNK) || hi == self.n,
            "share {lo}..{hi} ends inside a face chunk"
        );
        let len = hi - lo;
        // an empty share has no chunks (its `lo` may lie inside the last one)
        let c0 = lo / FACE_CHUNK;
        let c1 = if lo == hi {
            c0
        } else {
            hi.div_ceil(FACE_CHUNK)
        };
        // SAFETY: the rows lo..hi lie within the n rows the pointers were taken from (checked
        // above); exclusivity is the caller's contract.
        unsafe {
            GrainShare {
                force: std::slice::from_raw_parts_mut(self.force.add(lo), len),
                torque: std::slice::from_raw_parts_mut(self.torque.add(lo), len),
                vel: std::slice::from_raw_parts_mut(self.vel.add(lo), len),
                omega: std::slice::from_raw_parts_mut(self.omega.add(lo), len),
                pos: std::slice::from_raw_parts_mut(self.pos.add(lo), len),
                image: std::slice::from_raw_parts_mut(self.image.add(lo), len),
                radius: &self.radius[lo..hi],
                mass: &self.mass[lo..hi],
                kick: &self.kick[3 * lo..3 * hi],
                spin_kick: &self.spin_kick[3 * lo..3 * hi],
                refs: if self.refs.is_empty() {
                    &[]
                } else {
                    &self.refs[lo..hi]
                },
                merge,
                faces: std::slice::from_raw_parts_mut(self.faces.add(c0), c1 - c0),
            }
        }
    }
}

impl GrainStep {
    /// The phase for one share (see [`GrainWork`]): per grain, the same operations in the
    /// same order as a plain step, so the shares can run in either order or at once. Returns
    /// the largest squared displacement since the last list build after a drift (0 without
    /// reference positions or drift).
    pub fn run(&self, l: GrainShare<'_>) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.run_avx2(l) };
        }
        self.run_portable(l)
    }

    /// [`Self::run_portable`] compiled for AVX2 (the same operations, wider vectors).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, l: GrainShare<'_>) -> f64 {
        self.run_portable(l)
    }

    #[inline(always)]
    fn run_portable(&self, l: GrainShare<'_>) -> f64 {
        let w = self.work;
        match (w.forces, w.kick_end, w.drift) {
            (false, false, true) => self.run_as::<false, false, true>(l),
            (true, true, true) => self.run_as::<true, true, true>(l),
            (true, true, false) => self.run_as::<true, true, false>(l),
            (true, false, false) => self.run_as::<true, false, false>(l),
            (forces, kick, drift) => {
                unreachable!("no grain phase does forces={forces} kick={kick} drift={drift}")
            }
        }
    }

    /// [`Self::run`] compiled for one combination of the work flags (a tight loop each).
    #[inline(always)]
    fn run_as<const FORCES: bool, const KICK_END: bool, const DRIFT: bool>(
        &self,
        l: GrainShare<'_>,
    ) -> f64 {
        let (dt, bx, kf) = (self.dt, self.bx, self.kf);
        let (zb, zt, drag) = (self.bottom_face_z, self.top_face_z, self.drag);
        let mut max_d2 = 0.0f64;
        let n = l.pos.len();
        let have_refs = l.refs.len() == n;
        // the per-component loops below run over flat f64 views (x, y, z of each grain in a
        // row), with the kick factors h/m and h/I repeated per component: they vectorise
        let force = flat_mut(&mut l.force[..n]);
        let torque = flat_mut(&mut l.torque[..n]);
        let vel = flat_mut(&mut l.vel[..n]);
        let omega = flat_mut(&mut l.omega[..n]);
        let (kick, spin_kick) = (&l.kick[..3 * n], &l.spin_kick[..3 * n]);
        if FORCES {
            match l.merge {
                Merge::InPlace => {}
                Merge::Sum {
                    base: (bf, bt),
                    second: (sf, st),
                } => {
                    let (bf, bt, sf, st) = (
                        flat(&bf[..n]),
                        flat(&bt[..n]),
                        flat(&sf[..n]),
                        flat(&st[..n]),
                    );
                    for ((f, b), s) in force.iter_mut().zip(bf).zip(sf) {
                        *f = b + s;
                    }
                    for ((t, b), s) in torque.iter_mut().zip(bt).zip(st) {
                        *t = b + s;
                    }
                }
                Merge::Second((sf, st)) => {
                    let (sf, st) = (flat(&sf[..n]), flat(&st[..n]));
                    for (f, s) in force.iter_mut().zip(sf) {
                        *f = 0.0 + s;
                    }
                    for (t, s) in torque.iter_mut().zip(st) {
                        *t = 0.0 + s;
                    }
                }
                Merge::Parts { earlier, own } => {
                    let ((e0f, e0t), rest) = earlier
                        .split_first()
                        .expect("a merge of parts has an earlier pass");
                    force.copy_from_slice(flat(&e0f[..n]));
                    torque.copy_from_slice(flat(&e0t[..n]));
                    for (ef, et) in rest.iter().chain([&own]) {
                        for (f, e) in force.iter_mut().zip(flat(&ef[..n])) {
                            *f += e;
                        }
                        for (t, e) in torque.iter_mut().zip(flat(&et[..n])) {
                            *t += e;
                        }
                    }
                }
            }
            let (radius, pos) = (&l.radius[..n], &l.pos[..n]);
            for (c, face) in l.faces.iter_mut().enumerate() {
                let (mut bottom_face, mut top_face) = (0.0, 0.0);
                for i in c * FACE_CHUNK..((c + 1) * FACE_CHUNK).min(n) {
                    let (r, z) = (radius[i], pos[i].z);
                    let ob = r - (z - zb);
                    if ob > 0.0 {
                        force[3 * i + 2] += kf * ob;
                        bottom_face -= kf * ob;
                    }
                    let ot = r - (zt - z);
                    if ot > 0.0 {
                        force[3 * i + 2] -= kf * ot;
                        top_face += kf * ot;
                    }
                }
                *face = [bottom_face, top_face];
            }
            if drag > 0.0 {
                let mass = &l.mass[..n];
                for ((f, v), &m) in force.chunks_mut(3).zip(vel.chunks(3)).zip(mass) {
                    let c = drag * m;
                    for (f, v) in f.iter_mut().zip(v) {
                        *f -= v * c;
                    }
                }
            }
        }
        // the closing half kick, then the next step's opening half kick and drift, per
        // component in one pass (each a separate rounding, as in a plain step)
        let x = flat_mut(&mut l.pos[..n]);
        if KICK_END && DRIFT {
            let rows = vel.iter_mut().zip(&*force).zip(kick).zip(x.iter_mut());
            for (((v, f), s), x) in rows {
                *v += f * s;
                *v += f * s;
                *x += *v * dt;
            }
            for ((w, t), s) in omega.iter_mut().zip(&*torque).zip(spin_kick) {
                *w += t * s;
                *w += t * s;
            }
        } else if KICK_END {
            for ((v, f), s) in vel.iter_mut().zip(&*force).zip(kick) {
                *v += f * s;
            }
            for ((w, t), s) in omega.iter_mut().zip(&*torque).zip(spin_kick) {
                *w += t * s;
            }
        } else if DRIFT {
            for (((v, f), s), x) in vel.iter_mut().zip(&*force).zip(kick).zip(x.iter_mut()) {
                *v += f * s;
                *x += *v * dt;
            }
            for ((w, t), s) in omega.iter_mut().zip(&*torque).zip(spin_kick) {
                *w += t * s;
            }
        }
        if DRIFT {
            let (pos, image) = (&mut l.pos[..n], &mut l.image[..n]);
            let refs = if have_refs { &l.refs[..n] } else { &[][..] };
            for i in 0..n {
                let inc = bx.wrap(&mut pos[i]);
                if inc != [0, 0] {
                    image[i][0] += inc[0];
                    image[i][1] += inc[1];
                }
                if have_refs {
                    let d2 = bx.min_image(pos[i] - refs[i]).norm_squared();
                    // NaN-ignoring like f64::max, without its extra work on this path
                    max_d2 = if d2 > max_d2 { d2 } else { max_d2 };
                }
            }
        }
        max_d2
    }
}

/// The components of a run of vectors, x, y, z of each in a row.
pub(crate) fn flat(v: &[Vec3]) -> &[f64] {
    const _: () = assert!(std::mem::size_of::<Vec3>() == 3 * std::mem::size_of::<f64>());
    // SAFETY: a Vec3 is nalgebra's column-major `[[f64; 3]; 1]` storage (`repr(C)`), three
    // contiguous f64 with the alignment of f64 and no padding (size checked above).
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f64, 3 * v.len()) }
}

/// [`flat`], mutable.
pub(crate) fn flat_mut(v: &mut [Vec3]) -> &mut [f64] {
    // SAFETY: as in `flat`; the borrow of `v` is carried over to the result.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut f64, 3 * v.len()) }
}
