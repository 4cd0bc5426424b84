//! The simulation state (`World`): grains and plates, contacts with their histories, drive,
//! pressure and perturbation, configuration; its construction, diagnostics, renumbering and
//! reconfiguration, and the state updates a step is made of (the top plate's kick and drift,
//! the plate's total force, the list's rebuild test). The step itself — velocity Verlet over
//! the contact pass and the grain phases, on one thread or two — is `stepper::Stepper`'s;
//! `World::step_n` is a convenience that steps with a fresh one-thread stepper.
//!
//! A `World` is `Clone + Send`: the server's worker owns one, analysis replicas are clones.
//! Nothing here knows about servers, recordings or analysis.

use crate::engine::state::config::{Config, ConfigError};
use crate::engine::state::particles::{Body, Particles, PeriodicBox, Vec3};
use crate::engine::state::plates::{omega_af, BottomPlate, Drive, Perturbation, TopPlate};
use crate::engine::state::rng::Rng;
use crate::engine::step::contact::{contact_energy, ContactLaw};
use crate::engine::step::crew::Crew;
use crate::engine::step::grain_phase::{GrainStep, GrainWork};
use crate::engine::step::neighbor::NeighborList;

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

impl Layout {
    /// Grains and plates at rest where given, everything else by default: faces tangent to
    /// the plates, the tether at the plate, step 0, SPEC's set-up convention.
    pub fn new(grains: Vec<GrainInit>, bottom: Vec<Vec3>, top: Vec<Vec3>) -> Self {
        Self {
            grains,
            bottom,
            top,
            top_vel: Vec3::zeros(),
            bottom_face_z: None,
            top_face_offset: None,
            step: 0,
            drive: None,
            lammps_setup: false,
        }
    }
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

/// The simulation state: grains, plates, contacts, drive and configuration.
#[derive(Debug, Clone)]
pub struct World {
    /// The configuration the world was built with (physics parameters).
    pub(crate) config: Config,
    /// The contact law (from the configuration).
    pub(crate) law: ContactLaw,
    /// Periodic box.
    pub(crate) bx: PeriodicBox,
    /// All spheres: grains, then bottom plate, then top plate.
    pub(crate) particles: Particles,
    /// Number of grains (the first spheres).
    pub(crate) n_grains: usize,
    /// Number of bottom-plate spheres (after the grains).
    pub(crate) n_bottom: usize,
    /// The top plate.
    pub(crate) top: TopPlate,
    /// The bottom plate.
    pub(crate) bottom: BottomPlate,
    /// The drive spring.
    pub(crate) drive: Drive,
    /// Nominal confining pressure p₀ [k_m/d].
    pub(crate) pressure: f64,
    /// Periodic pressure perturbation.
    pub(crate) perturbation: Perturbation,
    /// Viscous drag per unit mass on grains and top plate [1/time] (preparation only).
    pub(crate) drag: f64,
    /// Steps taken; time = step · dt.
    pub(crate) step: u64,
    /// Verlet list with contact histories.
    pub(crate) neighbors: NeighborList,
    /// Random number generator (preparation).
    pub(crate) rng: Rng,
    /// Loads of the last force pass.
    pub(crate) loads: Loads,
    /// Which grain masses and inertias the world has: a number drawn afresh whenever they may
    /// change (construction, restore, renumbering, reconfiguration, `particles_mut`) and
    /// shared by clones, so a [`Stepper`] recomputes its kick factors only for other masses.
    /// Not part of the state.
    pub(crate) masses: u64,
}

/// The source of [`World::masses`] numbers: unique within the process.
static NEXT_MASSES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// A number no other set of masses has.
fn fresh_masses() -> u64 {
    NEXT_MASSES.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl World {
    /// The configuration the world was built with (physics parameters).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The periodic box.
    pub fn periodic_box(&self) -> &PeriodicBox {
        &self.bx
    }

    /// All spheres: grains, then bottom plate, then top plate.
    pub fn particles(&self) -> &Particles {
        &self.particles
    }

    /// All spheres, to set a state up by hand (a test's constructed packing, a doctored
    /// file): the neighbour list is not told, so rebuild it ([`Self::rebuild_neighbors`])
    /// after moving spheres far.
    pub fn particles_mut(&mut self) -> &mut Particles {
        self.masses = fresh_masses();
        &mut self.particles
    }

    /// Number of grains (the first spheres).
    pub fn n_grains(&self) -> usize {
        self.n_grains
    }

    /// The top plate.
    pub fn top(&self) -> &TopPlate {
        &self.top
    }

    /// The top plate, to move by hand in a set-up (its spheres follow at the next step).
    pub fn top_mut(&mut self) -> &mut TopPlate {
        &mut self.top
    }

    /// The bottom plate.
    pub fn bottom(&self) -> &BottomPlate {
        &self.bottom
    }

    /// The drive spring.
    pub fn drive(&self) -> &Drive {
        &self.drive
    }

    /// Nominal confining pressure p₀ [k_m/d].
    pub fn pressure(&self) -> f64 {
        self.pressure
    }

    /// The periodic pressure perturbation.
    pub fn perturbation(&self) -> &Perturbation {
        &self.perturbation
    }

    /// The pressure perturbation, to switch on, change or off.
    pub fn perturbation_mut(&mut self) -> &mut Perturbation {
        &mut self.perturbation
    }

    /// Steps taken; time = steps · dt.
    pub fn steps_taken(&self) -> u64 {
        self.step
    }

    /// The Verlet list with its contact histories (read-only: the step keeps it).
    pub fn neighbors(&self) -> &NeighborList {
        &self.neighbors
    }

    /// Rebuild the Verlet list now, carrying the contact histories over (the trajectory does
    /// not depend on when the list is built).
    pub fn rebuild_neighbors(&mut self) {
        self.neighbors
            .rebuild(&self.particles, &self.bx, self.n_grains, self.top.pos);
    }

    /// Loads of the last force pass.
    pub fn loads(&self) -> &Loads {
        &self.loads
    }
}

impl World {
    /// Assemble a world from a layout, its forces not yet computed ([`World::new`], beside
    /// the stepper, computes them).
    pub(crate) fn assemble(config: Config, layout: Layout) -> Result<Self, ConfigError> {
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
            masses: fresh_masses(),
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
            masses: fresh_masses(),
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

    /// The parameters of a grain phase doing `work` now.
    pub(crate) fn grain_step(&self, work: GrainWork) -> GrainStep {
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

    /// The shares' largest squared displacement as the list's rebuild test wants it.
    pub(crate) fn max_displacement2(&self, work: GrainWork, shares: f64) -> f64 {
        if work.drift && self.neighbors.reference_positions().len() == self.n_grains {
            shares
        } else {
            f64::INFINITY
        }
    }

    /// Phase (2): the top plate's half kick and drift, its spheres placed, the clock and the
    /// perturbation advanced.
    pub(crate) fn top_half_kick_and_drift(&mut self) {
        let dt = self.law.dt;
        self.kick_top(0.5 * dt);
        self.top.pos += self.top.vel * dt;
        self.place_top_spheres();
        self.step += 1;
        self.perturbation.advance(dt);
    }

    pub(crate) fn rebuild_if_moved(&mut self, max_d2: f64, crew: Option<&Crew<'_>>) {
        if self
            .neighbors
            .must_rebuild(self.n_grains, max_d2, self.top.pos)
        {
            self.neighbors.refresh_with(
                &self.particles,
                &self.bx,
                self.n_grains,
                self.top.pos,
                crew,
            );
        }
    }

    pub(crate) fn kick_top(&mut self, h: f64) {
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

    /// Phase (5) without the kick, with the plates' contact totals (bottom, top) and the back
    /// faces' forces (bottom, top) of the pass known: drive spring and load, the top plate's
    /// total force, the load diagnostics.
    pub(crate) fn top_plate_forces_with(
        &mut self,
        (bottom_contact, top_contact): (Vec3, Vec3),
        (fb, ft): (f64, f64),
    ) {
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
        self.masses = fresh_masses();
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
        Ok(())
    }

    /// Number the grains from the bottom up (by height, ties by id; see
    /// [`Self::reorder_grains`]). The step splits the grains into shares by index: in
    /// height order their boundaries are planes through the layer, across which only about a
    /// tenth of the contacts of a share reach (on the shipped system's two shares), so the
    /// threads share little data.
    pub fn number_grains_by_height(&mut self) {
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

    /// Width of the slabs [`Self::number_grains_along_x`] cuts a long fault into [d]: wider
    /// than a contact's reach (two radii and the list's skin), so a grain's partners lie in
    /// its own slab or the next.
    pub(crate) const LOCALITY_SLAB: f64 = 2.0;

    /// Number the grains of a long fault for locality: cut x into slabs of
    /// [`Self::LOCALITY_SLAB`], taken in the order 0, S − 1, 1, S − 2, 2, … (the periodic ring
    /// folded, so that slabs adjacent in x, the last and the first included, are at most two
    /// apart in the order), each slab from the bottom up (ties by id). A grain's partners then
    /// lie within a few hundred indices of it whatever the length, where in height order they
    /// lie a whole horizontal layer of the fault away (N/L_z indices): the step's gathers stay
    /// in cache, and its shares (cut by index) are bands across the layer. For a box shorter
    /// than four slabs, the bottom-up order.
    pub fn number_grains_along_x(&mut self) {
        let slabs = (self.bx.lx / Self::LOCALITY_SLAB).floor() as usize;
        if slabs < 4 {
            return self.number_grains_by_height();
        }
        let width = self.bx.lx / slabs as f64;
        let p = &self.particles;
        let rank = |i: usize| {
            let k = ((p.pos[i].x.rem_euclid(self.bx.lx) / width) as usize).min(slabs - 1);
            // 0 → 0, S−1 → 1, 1 → 2, S−2 → 3, …
            if 2 * k < slabs {
                2 * k
            } else {
                2 * (slabs - 1 - k) + 1
            }
        };
        let mut order: Vec<usize> = (0..self.n_grains).collect();
        order.sort_by(|&a, &b| {
            rank(a)
                .cmp(&rank(b))
                .then(p.pos[a].z.total_cmp(&p.pos[b].z))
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
        self.masses = fresh_masses();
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

    /// Set the confining pressure p₀ [k_m/d] from now on (a knock of the ring-down: a step or
    /// a pulse of the load), the top plate's force recomputed at once.
    pub(crate) fn set_pressure(&mut self, pressure: f64) {
        self.pressure = pressure;
        self.loads.applied_load = pressure * self.perturbation.factor() * self.bx.lx * self.bx.ly;
        self.compute_external_only();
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
