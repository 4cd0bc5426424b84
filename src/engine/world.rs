//! The simulation state (`World`) and the algorithm that advances it: velocity Verlet for the
//! grains (translation and rotation) and the top plate, the contact force pass over the Verlet
//! list, the back faces, the drive spring and the confining pressure.
//!
//! A step runs as two shares of grains split at about N/2 (grains are numbered bottom-up, so
//! the split is a plane through the layer): per share, one half of the contact pass (the
//! pairs whose first grain is the share's) and then the share's grain phase (`grain_phase`).
//! With a helper thread (`duo`) the shares run at once; without, one after the other, with
//! the same arithmetic and so the same bits. What makes the two threads safe is stated and
//! checked in one place, `shares`.
//!
//! A `World` is `Clone + Send`: the server's worker owns one, analysis replicas are clones.
//! Nothing here knows about servers, recordings or analysis.

use super::contact::{contact_energy, ContactLaw};
use super::duo::{self, Duo};
use super::force_pass::{self, PairState, Pairs, Spheres, Sums};
use super::grain_phase::{GrainRows, GrainStep, GrainWork, Merge, FACE_CHUNK};
use super::neighbor::NeighborList;
use super::particles::{Body, Particles, PeriodicBox, Vec3};
use super::plates::{omega_af, BottomPlate, Drive, Perturbation, TopPlate};
use super::rng::Rng;
use super::shares::SharePlan;
use crate::engine::config::{Config, ConfigError};

/// Initial data of one grain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrainInit {
    /// Position [d] (x, y are wrapped on construction).
    pub pos: Vec3,
    /// Velocity [d/time].
    pub vel: Vec3,
    /// Angular velocity [rad/time].
    pub omega: Vec3,
    /// Diameter [d].
    pub diameter: f64,
}

/// Everything needed to build a world besides the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The grains.
    pub grains: Vec<GrainInit>,
    /// Bottom-plate sphere centres [d].
    pub bottom: Vec<Vec3>,
    /// Top-plate sphere centres [d] (x may be unwrapped).
    pub top: Vec<Vec3>,
    /// Top-plate velocity [d/time].
    pub top_vel: Vec3,
    /// Height of the bottom back face [d] (default: lowest bottom sphere − its radius).
    pub bottom_face_z: Option<f64>,
    /// Height of the top back face above the top plate's centre of mass [d]
    /// (default: highest top sphere + its radius − centre of mass).
    pub top_face_offset: Option<f64>,
    /// Step counter at the start (time = step · dt).
    pub step: u64,
    /// Drive spring state (default: config's k_m and V, tether at the plate: zero force).
    pub drive: Option<Drive>,
    /// Use LAMMPS' set-up convention for the first force pass (contacts without history over
    /// the Coulomb limit get no tangential force): set for states imported from LAMMPS, so
    /// both programs start from the same forces.
    pub lammps_setup: bool,
}

/// Loads measured in the last force pass [k_m d].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Loads {
    /// Total contact force of the grains on the bottom plate's spheres.
    pub bottom_contact: Vec3,
    /// Normal force of the grains on the bottom back face (negative = pushed down).
    pub bottom_face: f64,
    /// Total contact force of the grains on the top plate's spheres.
    pub top_contact: Vec3,
    /// Normal force of the grains on the top back face (positive = pushed up).
    pub top_face: f64,
    /// Drive-spring force on the top plate along +x.
    pub spring: f64,
    /// Applied normal load p(t) Lx Ly (pushing the top plate down).
    pub applied_load: f64,
    /// Number of touching pairs.
    pub contacts: usize,
}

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

/// The simulation state: grains, plates, contacts, drive and configuration.
#[derive(Debug, Clone)]
pub struct World {
    /// The configuration the world was built with (physics parameters).
    pub config: Config,
    /// The contact law (from the configuration).
    pub law: ContactLaw,
    /// Periodic box.
    pub bx: PeriodicBox,
    /// All spheres: grains, then bottom plate, then top plate.
    pub particles: Particles,
    /// Number of grains (the first spheres).
    pub n_grains: usize,
    /// Number of bottom-plate spheres (after the grains).
    pub n_bottom: usize,
    /// The top plate.
    pub top: TopPlate,
    /// The bottom plate.
    pub bottom: BottomPlate,
    /// The drive spring.
    pub drive: Drive,
    /// Nominal confining pressure p₀ [k_m/d].
    pub pressure: f64,
    /// Periodic pressure perturbation.
    pub perturbation: Perturbation,
    /// Viscous drag per unit mass on grains and top plate [1/time] (preparation only).
    pub drag: f64,
    /// Steps taken; time = step · dt.
    pub step: u64,
    /// Verlet list with contact histories.
    pub neighbors: NeighborList,
    /// Random number generator (preparation).
    pub rng: Rng,
    /// Loads of the last force pass.
    pub loads: Loads,
    /// Working arrays of the step (derived, rebuilt as needed; not part of the state).
    buf: StepBuffers,
    /// Threads that step this world: 1, or 2 with a helper thread (see [`Self::step_n`]).
    /// A setting of the stepping, not part of the state: the trajectory is the same bits
    /// with either.
    step_threads: usize,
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
    /// The two halves' block scratch of the contact pass.
    scratch_pass: [force_pass::Scratch; 2],
    /// Back-face sums of the last grain phase per chunk of `FACE_CHUNK` grains [bottom
    /// (negative = pushed down), top].
    face_chunks: Vec<[f64; 2]>,
}

impl World {
    /// Build a world from a layout. Forces are computed for the initial positions.
    pub fn new(config: Config, layout: Layout) -> Result<Self, ConfigError> {
        config.validate()?;
        let s = &config.system;
        let bx = PeriodicBox { lx: s.lx, ly: s.ly };
        let plate_r = 0.5 * s.plate_sphere_diameter;
        let plate_m = s.plate_sphere_mass();
        let top_mass = s.top_plate_mass();
        let mut particles = Particles::default();
        let mut id = 0u32;
        for g in &layout.grains {
            if !(g.pos.iter().all(|v| v.is_finite())
                && g.vel.iter().all(|v| v.is_finite())
                && g.omega.iter().all(|v| v.is_finite())
                && g.diameter > 0.0)
            {
                return Err(ConfigError::new(
                    "grains",
                    format!("grain {id} has a non-finite position/velocity or a bad diameter"),
                ));
            }
            let dm = g.diameter / s.grain_diameter;
            let m = s.grain_mass * dm * dm * dm;
            let mut p = g.pos;
            let img = bx.wrap(&mut p);
            particles.push(
                id,
                Body::Grain,
                0.5 * g.diameter,
                m,
                1.0 / m,
                p,
                g.vel,
                g.omega,
            );
            particles.image[id as usize] = img;
            id += 1;
        }
        let n_grains = layout.grains.len();
        for b in &layout.bottom {
            let mut p = *b;
            bx.wrap(&mut p);
            particles.push(
                id,
                Body::Bottom,
                plate_r,
                plate_m,
                0.0,
                p,
                Vec3::zeros(),
                Vec3::zeros(),
            );
            id += 1;
        }
        let n_bottom = layout.bottom.len();
        if layout.top.is_empty() || layout.bottom.is_empty() {
            return Err(ConfigError::new(
                "system.plate_spheres",
                "both plates need spheres",
            ));
        }
        let com: Vec3 = layout.top.iter().sum::<Vec3>() / layout.top.len() as f64;
        let offsets: Vec<Vec3> = layout.top.iter().map(|p| p - com).collect();
        for o in &offsets {
            let mut p = com + o;
            bx.wrap(&mut p);
            particles.push(
                id,
                Body::Top,
                plate_r,
                plate_m,
                1.0 / top_mass,
                p,
                layout.top_vel,
                Vec3::zeros(),
            );
            id += 1;
        }
        let bottom_min = layout
            .bottom
            .iter()
            .map(|p| p.z)
            .fold(f64::INFINITY, f64::min);
        let bottom_mean = layout.bottom.iter().map(|p| p.z).sum::<f64>() / n_bottom as f64;
        let top_max = offsets
            .iter()
            .map(|p| p.z)
            .fold(f64::NEG_INFINITY, f64::max);
        let top = TopPlate {
            pos: com,
            vel: layout.top_vel,
            force: Vec3::zeros(),
            mass: top_mass,
            offsets,
            face_offset: layout.top_face_offset.unwrap_or(top_max + plate_r),
            y_fixed: s.top_plate_y_fixed,
        };
        let dt = config.integration.dt;
        let t0 = layout.step as f64 * dt;
        let drive = layout.drive.unwrap_or(Drive {
            spring_k: config.drive.spring_k,
            velocity: config.drive.velocity,
            anchor_x: com.x,
            anchor_t: t0,
        });
        let pc = &config.perturbation;
        let mut world = Self {
            law: ContactLaw::from_config(&config),
            bx,
            particles,
            n_grains,
            n_bottom,
            top,
            bottom: BottomPlate {
                mean_z: bottom_mean,
                face_z: layout.bottom_face_z.unwrap_or(bottom_min - plate_r),
            },
            drive,
            pressure: config.drive.pressure,
            perturbation: Perturbation::off(pc.omega.unwrap_or(1.0), pc.ramp_time),
            drag: 0.0,
            step: layout.step,
            neighbors: NeighborList::new(config.integration.skin, config.integration.inner_skin),
            rng: Rng::new(config.seed),
            loads: Loads::default(),
            buf: StepBuffers::default(),
            step_threads: 1,
            config,
        };
        if world.config.perturbation.enabled {
            let omega = world
                .config
                .perturbation
                .omega
                .unwrap_or_else(|| world.omega_af());
            let (form, amp) = (
                world.config.perturbation.form,
                world.config.perturbation.amplitude,
            );
            world
                .perturbation
                .set(form, amp, omega)
                .map_err(|e| ConfigError::new("perturbation", e))?;
        }
        world
            .neighbors
            .rebuild(&world.particles, &world.bx, world.n_grains, world.top.pos);
        // forces of the initial state with its histories as given (u_t is u_t(t₀): no
        // increment v_t dt at set-up, as LAMMPS' setup pass)
        world.pair_forces(false, layout.lammps_setup);
        world.external_forces();
        Ok(world)
    }

    /// Reassemble a world from restored parts (see `state_io`); the caller rebuilds the
    /// neighbour list and installs the histories. Forces are taken as restored.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_restored(
        config: Config,
        bx: PeriodicBox,
        particles: Particles,
        n_grains: usize,
        n_bottom: usize,
        top: TopPlate,
        bottom: BottomPlate,
        drive: Drive,
        pressure: f64,
        perturbation: Perturbation,
        drag: f64,
        step: u64,
        rng: Rng,
        loads: Loads,
    ) -> Self {
        Self {
            law: ContactLaw::from_config(&config),
            neighbors: NeighborList::new(config.integration.skin, config.integration.inner_skin),
            config,
            bx,
            particles,
            n_grains,
            n_bottom,
            top,
            bottom,
            drive,
            pressure,
            perturbation,
            drag,
            step,
            rng,
            loads,
            buf: StepBuffers::default(),
            step_threads: 1,
        }
    }

    /// Time step [time].
    #[inline]
    pub fn dt(&self) -> f64 {
        self.law.dt
    }

    /// Simulation time t = step · dt [time].
    #[inline]
    pub fn time(&self) -> f64 {
        self.step as f64 * self.law.dt
    }

    /// Index range of the grains.
    pub fn grains(&self) -> std::ops::Range<usize> {
        0..self.n_grains
    }

    /// Index range of the top-plate spheres.
    pub fn top_spheres(&self) -> std::ops::Range<usize> {
        self.n_grains + self.n_bottom..self.particles.len()
    }

    /// Index range of the bottom-plate spheres.
    pub fn bottom_spheres(&self) -> std::ops::Range<usize> {
        self.n_grains..self.n_grains + self.n_bottom
    }

    /// Confining pressure applied now, p(t) = p₀ · perturbation factor [k_m/d].
    pub(crate) fn applied_pressure(&self) -> f64 {
        self.pressure * self.perturbation.factor()
    }

    /// Fault width Lz: top-plate minus bottom-plate mean sphere height [d].
    pub fn lz(&self) -> f64 {
        self.top.pos.z - self.bottom.mean_z
    }

    /// ω_AF from the current Lz [rad/time].
    pub fn omega_af(&self) -> f64 {
        self.omega_af_at(self.lz())
    }

    /// ω_AF of Eq. (1) for this world's grains and box at a given width `lz` [d] (e.g. a
    /// mean over a run) [rad/time].
    pub(crate) fn omega_af_at(&self, lz: f64) -> f64 {
        let s = &self.config.system;
        omega_af(
            self.law.kn,
            s.grain_diameter,
            s.grain_mass,
            self.n_grains,
            s.lx,
            s.ly,
            lz,
        )
    }

    /// Spring force on the top plate along +x [k_m d].
    pub fn spring_force(&self) -> f64 {
        self.drive.spring_force(self.time(), self.top.pos.x)
    }

    /// Effective friction μ_eff = F/(p₀ Lx Ly).
    pub fn mu_eff(&self) -> f64 {
        self.spring_force() / (self.pressure * self.bx.lx * self.bx.ly)
    }

    /// Translational kinetic energy of the grains [k_m d²].
    pub fn grain_kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        (0..self.n_grains)
            .map(|i| 0.5 * p.mass[i] * p.vel[i].norm_squared())
            .sum()
    }

    /// Rotational kinetic energy of the grains [k_m d²].
    pub fn grain_rotational_energy(&self) -> f64 {
        let p = &self.particles;
        (0..self.n_grains)
            .map(|i| 0.5 * p.inertia[i] * p.omega[i].norm_squared())
            .sum()
    }

    /// Unwrapped position of grain i [d].
    pub fn unwrapped(&self, i: usize) -> Vec3 {
        let p = &self.particles;
        Vec3::new(
            p.pos[i].x + p.image[i][0] as f64 * self.bx.lx,
            p.pos[i].y + p.image[i][1] as f64 * self.bx.ly,
            p.pos[i].z,
        )
    }

    /// Total mechanical energy for a conservative model (V = 0, no damping, no friction):
    /// kinetic (grains, rotation, top plate) + contact springs + back faces + drive spring +
    /// p₀ Lx Ly z_top [k_m d²]. Only meaningful without perturbation.
    pub fn mechanical_energy(&self) -> f64 {
        let p = &self.particles;
        let mut e = self.grain_kinetic_energy() + self.grain_rotational_energy();
        e += 0.5 * self.top.mass * self.top.vel.norm_squared();
        for (k, (&i, &j)) in self
            .neighbors
            .pair_i
            .iter()
            .zip(&self.neighbors.pair_j)
            .enumerate()
        {
            let (i, j) = (i as usize, j as usize);
            let d = self.bx.min_image(p.pos[i] - p.pos[j]).norm();
            let overlap = p.radius[i] + p.radius[j] - d;
            if overlap > 0.0 {
                let r_eff = p.radius[i] * p.radius[j] / (p.radius[i] + p.radius[j]);
                e += contact_energy(&self.law, overlap, r_eff, &self.neighbors.shear[k]);
            }
        }
        let kf = self.config.contact.back_face_stiffness();
        let (zb, zt) = (self.bottom.face_z, self.top.face_z());
        for i in 0..self.n_grains {
            let r = p.radius[i];
            let ob = r - (p.pos[i].z - zb);
            if ob > 0.0 {
                e += 0.5 * kf * ob * ob;
            }
            let ot = r - (zt - p.pos[i].z);
            if ot > 0.0 {
                e += 0.5 * kf * ot * ot;
            }
        }
        let stretch = self.drive.tether_x(self.time()) - self.top.pos.x;
        e += 0.5 * self.drive.spring_k * stretch * stretch;
        e += self.pressure * self.bx.lx * self.bx.ly * self.top.pos.z;
        e
    }

    /// Advance n steps on [`Self::step_threads`] threads: with 2, and for enough steps to pay
    /// for starting it, a helper thread takes one share of grains (see [`super::duo`]); the
    /// result is bit-identical either way, since both run the same halves in the same
    /// arithmetic.
    pub fn step_n(&mut self, n: u64) {
        if n == 0 {
            return;
        }
        if self.step_threads >= 2 && n >= MIN_STEPS_FOR_HELPER {
            duo::with_helper(|d| self.run_steps(n, Some(d)));
        } else {
            self.run_steps(n, None);
        }
    }

    /// Threads [`Self::step_n`] uses: 1 (the default) or 2.
    pub fn step_threads(&self) -> usize {
        self.step_threads
    }

    /// Step on `threads` threads from now on: 1, or 2 with a helper thread (more than 2 count
    /// as 2: the step has two shares). Copies made afterwards inherit it.
    pub fn set_step_threads(&mut self, threads: usize) {
        self.step_threads = threads.clamp(1, 2);
    }

    /// [`Self::step_n`] on the calling thread only, whatever [`Self::step_threads`] says (for
    /// work that is itself parallel, such as replicas running side by side).
    pub fn step_n_one_thread(&mut self, n: u64) {
        if n > 0 {
            self.run_steps(n, None);
        }
    }

    /// One velocity-Verlet step.
    pub fn step(&mut self) {
        self.run_steps(1, None);
    }

    /// Velocity Verlet for `n ≥ 1` steps: per step, (1) grains: half kick, drift, wrap;
    /// (2) top plate: half kick, drift; list rebuild if needed; (3) contact forces;
    /// (4) grains: merged forces, back faces, drag, half kick; (5) top plate: total force,
    /// half kick. Phases (3) and (4), and (4) with the next step's (1), run as one job per
    /// share of grains (see [`Self::forces_and_grains`]) — on two threads with a helper, one
    /// after the other without.
    fn run_steps(&mut self, n: u64, duo: Option<&Duo<'_>>) {
        let mut max_d2 = self.grain_phase(GrainWork::START, duo);
        for s in 0..n {
            self.top_half_kick_and_drift();
            self.rebuild_if_moved(max_d2, duo);
            let last = s + 1 == n;
            let work = if last {
                GrainWork::END
            } else {
                GrainWork::BETWEEN
            };
            let plates;
            (max_d2, plates) = self.forces_and_grains(work, duo);
            self.top_plate_forces_with(plates);
            self.kick_top(0.5 * self.law.dt);
        }
    }

    /// The grain index that splits the grains into the step's two shares, and the contact
    /// pass into its two halves (pairs by their first grain): about N/2, on a face chunk.
    fn share_split(&self) -> usize {
        (self.n_grains / 2) / FACE_CHUNK * FACE_CHUNK
    }

    /// Size the step's working arrays for the current spheres and time step.
    fn prepare_buffers(&mut self) {
        let (ng, n, h) = (self.n_grains, self.particles.len(), self.share_split());
        let half_dt = 0.5 * self.law.dt;
        let b = &mut self.buf;
        if b.kick.len() != 3 * ng || b.kick_half_dt != half_dt {
            let p = &self.particles;
            let per_component = |v: &[f64]| -> Vec<f64> {
                v[..ng].iter().flat_map(|&x| [half_dt * x; 3]).collect()
            };
            b.kick = per_component(&p.inv_contact_mass);
            b.spin_kick = per_component(&p.inv_inertia);
            b.kick_half_dt = half_dt;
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

    /// The parameters of a grain phase doing `work` now.
    fn grain_step(&self, work: GrainWork) -> GrainStep {
        GrainStep {
            dt: self.law.dt,
            bx: self.bx,
            kf: self.config.contact.back_face_stiffness(),
            bottom_face_z: self.bottom.face_z,
            top_face_z: self.top.face_z(),
            drag: self.drag,
            work,
        }
    }

    /// A grain phase alone, over the two shares (phase (1) at the start of a run, or the
    /// forces of phase (4) without moving anything); returns the largest squared
    /// displacement since the last list build after a drift (∞ before any build).
    fn grain_phase(&mut self, work: GrainWork, duo: Option<&Duo<'_>>) -> f64 {
        self.prepare_buffers();
        let (ng, h) = (self.n_grains, self.share_split());
        let g = self.grain_step(work);
        let b = &mut self.buf;
        let rows = GrainRows::new(
            &mut self.particles,
            ng,
            (&b.kick, &b.spin_kick),
            self.neighbors.reference_positions(),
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
        self.max_displacement2(work, da.max(db))
    }

    /// The shares' largest squared displacement as the list's rebuild test wants it.
    fn max_displacement2(&self, work: GrainWork, shares: f64) -> f64 {
        if work.drift && self.neighbors.reference_positions().len() == self.n_grains {
            shares
        } else {
            f64::INFINITY
        }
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
    fn forces_and_grains(&mut self, work: GrainWork, duo: Option<&Duo<'_>>) -> (f64, (Vec3, Vec3)) {
        self.prepare_buffers();
        let (ng, n, h) = (self.n_grains, self.particles.len(), self.share_split());
        let g = self.grain_step(work);
        let law = self.law;
        let bx = self.bx;
        let nl = &mut self.neighbors;
        let ([(pairs_a, state_a), (pairs_b, state_b)], refs) = list_halves(nl, h);
        // where the shares are cut, and the invariant every SAFETY note below relies on:
        // see `super::shares`
        let SharePlan { h, m } = SharePlan::new(ng, h, pairs_a.pj, pairs_b.pi);
        let buf = &mut self.buf;
        let [scratch_a, scratch_b] = &mut buf.scratch_pass;
        let second = SharedSums::new(&mut buf.scratch_force, &mut buf.scratch_torque);
        let beyond = SharedSums::new(&mut buf.first_beyond_force, &mut buf.first_beyond_torque);
        let rows = GrainRows::new(
            &mut self.particles,
            ng,
            (&buf.kick, &buf.spin_kick),
            refs,
            &mut buf.face_chunks,
        );
        // SAFETY (of the views): by the invariant of `super::shares`, the first half's pass
        // reads the rows below m and plate rows (I2), the second half's the rows from h on
        // (I3); shares are cut so as to keep off those rows while the passes that read them
        // run: see each share below.
        let sph = unsafe { rows.spheres(bx) };
        let (done_a, done_b) = (duo::Signal::new(), duo::Signal::new());
        let (rows, beyond, second) = (&rows, &beyond, &second);
        let (done_a, done_b) = (&done_a, &done_b);
        let n_bottom = self.n_bottom;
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
        self.loads.contacts = ca + cb;
        (self.max_displacement2(work, da.max(db)), contacts)
    }

    /// Phase (2): the top plate's half kick and drift, its spheres placed, the clock and the
    /// perturbation advanced.
    fn top_half_kick_and_drift(&mut self) {
        let dt = self.law.dt;
        self.kick_top(0.5 * dt);
        self.top.pos += self.top.vel * dt;
        self.place_top_spheres();
        self.step += 1;
        self.perturbation.advance(dt);
    }

    fn rebuild_if_moved(&mut self, max_d2: f64, duo: Option<&Duo<'_>>) {
        if self
            .neighbors
            .must_rebuild(self.n_grains, max_d2, self.top.pos)
        {
            self.neighbors.refresh_with(
                &self.particles,
                &self.bx,
                self.n_grains,
                self.top.pos,
                duo,
            );
        }
    }

    fn kick_top(&mut self, h: f64) {
        let a = self.top.force / self.top.mass;
        self.top.vel += a * h;
        if self.top.y_fixed {
            self.top.vel.y = 0.0;
        }
        let v = self.top.vel;
        for k in self.top_spheres() {
            self.particles.vel[k] = v;
        }
    }

    /// Put the top plate's spheres at centre of mass + offset (wrapped).
    fn place_top_spheres(&mut self) {
        let start = self.n_grains + self.n_bottom;
        for (k, o) in self.top.offsets.iter().enumerate() {
            let mut q = self.top.pos + o;
            self.bx.wrap(&mut q);
            self.particles.pos[start + k] = q;
        }
    }

    /// Freeze the top plate where it is: at rest, unmoved by any force, and a fixed partner
    /// (effective mass m) for the grains that touch it. For replica variants.
    pub(crate) fn freeze_top_plate(&mut self) {
        self.top.vel = Vec3::zeros();
        self.top.mass = f64::INFINITY;
        for k in self.top_spheres() {
            self.particles.vel[k] = Vec3::zeros();
            self.particles.inv_contact_mass[k] = 0.0;
        }
        // the pairs' effective masses are taken at a build (histories carry over)
        self.neighbors
            .rebuild(&self.particles, &self.bx, self.n_grains, self.top.pos);
    }

    /// Drop every contact history and recompute the forces at the current positions with
    /// LAMMPS' set-up convention: the start a LAMMPS `read_data` of this state has (a data
    /// file carries no histories), for comparisons with an exported deck.
    pub fn forget_contact_histories(&mut self) {
        self.neighbors = NeighborList::new(self.neighbors.skin, self.neighbors.inner_skin);
        self.neighbors
            .rebuild(&self.particles, &self.bx, self.n_grains, self.top.pos);
        self.pair_forces(false, true);
        self.external_forces();
    }

    /// Recompute all forces and torques at the current positions; updates contact histories.
    pub fn compute_forces(&mut self) {
        self.pair_forces(true, false);
        self.external_forces();
    }

    /// Contact forces over the Verlet list, outside a step (set-up, `compute_forces`). The
    /// pairs are split into two fixed halves (first grain below or above the share split);
    /// each half accumulates, in pair order, into its own zeroed force/torque arrays (the
    /// first into the particles' own, and its sums on spheres past the split into
    /// `first_beyond`; the second into a scratch buffer that covers the spheres from the
    /// split on, the only ones its pairs touch); the grain phase and
    /// [`Self::top_plate_forces`] add them up. A step does the same inside its shares
    /// ([`Self::forces_and_grains`]), with the same arithmetic.
    fn pair_forces(&mut self, update_history: bool, lammps_setup: bool) {
        // split at a grain index, not at a pair count: the halves then hold the same touching
        // pairs in the same order whatever non-touching pairs the list happens to carry (a
        // list rebuilt at another time, or with another skin, gives the same sums)
        self.prepare_buffers();
        let off = self.share_split();
        let p = &mut self.particles;
        let sph = Spheres::new(&p.pos, &p.vel, &p.omega, &p.radius, self.bx);
        let law = if update_history {
            self.law
        } else {
            self.law.holding_history(lammps_setup)
        };
        let ([(pairs_a, state_a), (pairs_b, state_b)], _) = list_halves(&mut self.neighbors, off);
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
        self.loads.contacts = ca + cb;
    }

    /// Back faces, drag, drive spring and load at the current positions (after
    /// [`Self::pair_forces`]), without moving anything.
    fn external_forces(&mut self) {
        self.grain_phase(GrainWork::FORCES, None);
        self.top_plate_forces();
    }

    /// Phase (5) without the kick: the second half's sums added to the plates' spheres, the
    /// plates' contact totals, drive spring and load; the top plate's total force; the
    /// load diagnostics.
    fn top_plate_forces(&mut self) {
        let (ng, off) = (self.n_grains, self.share_split());
        let b = &self.buf;
        let p = &mut self.particles;
        let contacts = merge_plate_sums(
            (&mut p.force[ng..], &mut p.torque[ng..]),
            (
                &b.first_beyond_force[ng - off..],
                &b.first_beyond_torque[ng - off..],
            ),
            (&b.scratch_force[ng - off..], &b.scratch_torque[ng - off..]),
            self.n_bottom,
        );
        self.top_plate_forces_with(contacts);
    }

    /// [`Self::top_plate_forces`] with the plates' contact totals (bottom, top) known.
    fn top_plate_forces_with(&mut self, (bottom_contact, top_contact): (Vec3, Vec3)) {
        let (mut fb, mut ft) = (0.0, 0.0);
        for [b, t] in &self.buf.face_chunks {
            fb += b;
            ft += t;
        }
        let t = self.time();
        let spring = self.drive.spring_force(t, self.top.pos.x);
        let load = self.pressure * self.perturbation.factor() * self.bx.lx * self.bx.ly;
        let mut total = top_contact + Vec3::new(spring, 0.0, ft - load);
        if self.drag > 0.0 {
            total -= self.top.vel * (self.drag * self.top.mass);
        }
        if self.top.y_fixed {
            total.y = 0.0;
        }
        self.top.force = total;
        self.loads = Loads {
            bottom_contact,
            bottom_face: fb,
            top_contact,
            top_face: ft,
            spring,
            applied_load: load,
            contacts: self.loads.contacts,
        };
    }

    /// Renumber the grains: grain `k` becomes the one that was grain `order[k]` (`order` a
    /// permutation of `0..n_grains`). Ids, states, forces and contact histories travel with
    /// the grains; the neighbour list is built anew. The motion is the same up to the
    /// rounding of sums taken in another order.
    pub fn reorder_grains(&mut self, order: &[usize]) -> Result<(), String> {
        let n = self.n_grains;
        let mut seen = vec![false; n];
        let is_permutation = order.len() == n
            && order
                .iter()
                .all(|&k| k < n && !std::mem::replace(&mut seen[k], true));
        if !is_permutation {
            return Err(format!("not a permutation of the {n} grains"));
        }
        let hist = self.neighbors.histories(&self.particles);
        fn permute<T: Copy>(v: &mut [T], order: &[usize]) {
            let old: Vec<T> = v[..order.len()].to_vec();
            for (slot, &o) in v.iter_mut().zip(order) {
                *slot = old[o];
            }
        }
        let p = &mut self.particles;
        permute(&mut p.id, order);
        permute(&mut p.body, order);
        permute(&mut p.radius, order);
        permute(&mut p.mass, order);
        permute(&mut p.inv_contact_mass, order);
        permute(&mut p.inertia, order);
        permute(&mut p.inv_inertia, order);
        permute(&mut p.pos, order);
        permute(&mut p.vel, order);
        permute(&mut p.omega, order);
        permute(&mut p.force, order);
        permute(&mut p.torque, order);
        permute(&mut p.image, order);
        let builds = self.neighbors.builds;
        self.neighbors = NeighborList::new(self.neighbors.skin, self.neighbors.inner_skin);
        self.neighbors
            .rebuild(&self.particles, &self.bx, n, self.top.pos);
        self.neighbors.install_histories(&self.particles, &hist);
        self.neighbors.builds = builds + 1;
        self.buf = StepBuffers::default();
        Ok(())
    }

    /// Number the grains from the bottom up (by height, ties by id; see
    /// [`Self::reorder_grains`]). The step splits the grains into two shares by index: in
    /// height order their boundary is a plane through the layer, across which only about a
    /// tenth of the contacts reach, so the two threads share little data.
    pub(crate) fn number_grains_by_height(&mut self) {
        let p = &self.particles;
        let mut order: Vec<usize> = (0..self.n_grains).collect();
        order.sort_by(|&a, &b| {
            p.pos[a]
                .z
                .total_cmp(&p.pos[b].z)
                .then(p.id[a].cmp(&p.id[b]))
        });
        self.reorder_grains(&order)
            .expect("a sorted range is a permutation");
    }

    /// Change the physics parameters of a running world. The geometry (`system` except
    /// `top_plate_y_fixed`) and `integration.dt` must stay as they are; the drive is handed
    /// over with its force continuous; the perturbation follows `perturbation.*`.
    pub fn apply_config(&mut self, cfg: Config) -> Result<(), ConfigError> {
        cfg.validate()?;
        let mut sys_new = cfg.system.clone();
        sys_new.top_plate_y_fixed = self.config.system.top_plate_y_fixed;
        if sys_new != self.config.system {
            return Err(ConfigError::new(
                "system",
                "the geometry of an existing state cannot change (prepare a new state instead)",
            ));
        }
        if cfg.integration.dt != self.config.integration.dt {
            return Err(ConfigError::new(
                "integration.dt",
                format!(
                    "cannot change on an existing state (it has dt = {})",
                    self.config.integration.dt
                ),
            ));
        }
        self.law = ContactLaw::from_config(&cfg);
        self.pressure = cfg.drive.pressure;
        self.top.y_fixed = cfg.system.top_plate_y_fixed;
        self.neighbors.skin = cfg.integration.skin;
        self.neighbors.inner_skin = cfg.integration.inner_skin;
        self.perturbation.ramp_time = cfg.perturbation.ramp_time;
        if cfg.perturbation.enabled {
            let omega = cfg.perturbation.omega.unwrap_or_else(|| self.omega_af());
            self.perturbation
                .set(cfg.perturbation.form, cfg.perturbation.amplitude, omega)
                .map_err(|e| ConfigError::new("perturbation", e))?;
        }
        let (k, v) = (cfg.drive.spring_k, cfg.drive.velocity);
        self.config = cfg;
        if k != self.drive.spring_k || v != self.drive.velocity {
            self.hand_over_drive(k, v);
        }
        Ok(())
    }

    /// Stop or restart the drive at the current time, keeping the tether where it is.
    pub fn set_drive_velocity(&mut self, velocity: f64) {
        let t = self.time();
        self.drive.set_velocity(t, velocity);
    }

    /// Change the spring and drive velocity, keeping the spring force continuous.
    pub(crate) fn hand_over_drive(&mut self, spring_k: f64, velocity: f64) {
        let t = self.time();
        let x = self.top.pos.x;
        self.drive.hand_over(t, x, spring_k, velocity);
        self.compute_external_only();
    }

    /// Recompute the external part of the forces after a drive change, without touching
    /// contact histories (the contact forces of the current positions are kept).
    fn compute_external_only(&mut self) {
        // The top plate total is contacts + face + spring + load; recompute it from the
        // stored contact sum.
        let t = self.time();
        let spring = self.drive.spring_force(t, self.top.pos.x);
        let load = self.loads.applied_load;
        let mut total = self.loads.top_contact + Vec3::new(spring, 0.0, self.loads.top_face - load);
        if self.drag > 0.0 {
            total -= self.top.vel * (self.drag * self.top.mass);
        }
        if self.top.y_fixed {
            total.y = 0.0;
        }
        self.top.force = total;
        self.loads.spring = spring;
    }
}
