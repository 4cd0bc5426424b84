//! Particle data as a struct of arrays: one array per quantity, one entry per sphere.
//!
//! The spheres are stored in three contiguous ranges: grains `[0, n_grains)`, then the
//! bottom-plate spheres, then the top-plate spheres. Every sphere has a stable `id` that never
//! changes (contact histories are keyed by it). This file owns only data and the periodic
//! geometry helpers; forces and integration live in `contact`, `world`.

use nalgebra::Vector3;

/// 3-vector of `f64` (positions in d, velocities in d/time, forces in k_m·d, …).
pub type Vec3 = Vector3<f64>;

/// Which body a sphere belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Body {
    /// A mobile grain.
    Grain = 0,
    /// A sphere of the fixed bottom plate.
    Bottom = 1,
    /// A sphere of the top plate (rigid body).
    Top = 2,
}

impl Body {
    /// From the stored byte; `None` for an unknown value.
    pub(crate) fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Grain),
            1 => Some(Self::Bottom),
            2 => Some(Self::Top),
            _ => None,
        }
    }
}

/// All spheres, quantity by quantity.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Stable identifier of each sphere (history keys use it).
    pub id: Vec<u32>,
    /// Body of each sphere.
    pub body: Vec<Body>,
    /// Radius [d].
    pub radius: Vec<f64>,
    /// Mass [m].
    pub mass: Vec<f64>,
    /// Inverse of the mass that enters a contact's effective mass [1/m]: 1/m for grains,
    /// 0 for the fixed bottom plate, 1/M for the top plate (m_eff = 1/(inv_i + inv_j)).
    pub inv_contact_mass: Vec<f64>,
    /// Moment of inertia [m d²] (grains: m d²/10 for a solid sphere of diameter d).
    pub inertia: Vec<f64>,
    /// 1 / inertia [1/(m d²)].
    pub inv_inertia: Vec<f64>,
    /// Position [d]; x and y wrapped into the periodic box.
    pub pos: Vec<Vec3>,
    /// Velocity [d/time].
    pub vel: Vec<Vec3>,
    /// Angular velocity [rad/time] (zero for plate spheres).
    pub omega: Vec<Vec3>,
    /// Force at the current positions [k_m d].
    pub force: Vec<Vec3>,
    /// Torque at the current positions [k_m d²].
    pub torque: Vec<Vec3>,
    /// Periodic image counts in x and y (unwrapped x = x + ix·Lx).
    pub image: Vec<[i32; 2]>,
}

impl Particles {
    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// True when there are no spheres.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Append one sphere at rest.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        id: u32,
        body: Body,
        radius: f64,
        mass: f64,
        inv_contact_mass: f64,
        pos: Vec3,
        vel: Vec3,
        omega: Vec3,
    ) {
        self.id.push(id);
        self.body.push(body);
        self.radius.push(radius);
        self.mass.push(mass);
        self.inv_contact_mass.push(inv_contact_mass);
        self.inertia.push(0.4 * mass * radius * radius);
        self.inv_inertia.push(1.0 / (0.4 * mass * radius * radius));
        self.pos.push(pos);
        self.vel.push(vel);
        self.omega.push(omega);
        self.force.push(Vec3::zeros());
        self.torque.push(Vec3::zeros());
        self.image.push([0, 0]);
    }
}

/// The periodic box: lengths in x and y [d]; z is bounded by the plates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicBox {
    /// Length along x [d].
    pub lx: f64,
    /// Length along y [d].
    pub ly: f64,
}

impl PeriodicBox {
    /// Minimum-image version of a separation vector (valid for |dx| < 1.5 Lx, as for any
    /// difference of wrapped positions).
    #[inline(always)]
    pub fn min_image(&self, mut d: Vec3) -> Vec3 {
        d.x = Self::min_image_1d(d.x, self.lx);
        d.y = Self::min_image_1d(d.y, self.ly);
        d
    }

    /// One component of [`Self::min_image`]: `d` brought into [−L/2, L/2] by one period.
    #[inline(always)]
    pub(crate) fn min_image_1d(d: f64, l: f64) -> f64 {
        let h = 0.5 * l;
        if d > h {
            d - l
        } else if d < -h {
            d + l
        } else {
            d
        }
    }

    /// Minimum image of an arbitrary separation (any size).
    pub(crate) fn min_image_any(&self, mut d: Vec3) -> Vec3 {
        d.x -= self.lx * (d.x / self.lx).round();
        d.y -= self.ly * (d.y / self.ly).round();
        d
    }

    /// Wrap a coordinate into [0, L); returns the number of box lengths added to the image.
    #[inline(always)]
    pub(crate) fn wrap_coord(x: &mut f64, l: f64) -> i32 {
        if *x >= 0.0 && *x < l {
            return 0;
        }
        let k = (*x / l).floor();
        *x -= k * l;
        if *x >= l {
            // rounding at the upper edge
            *x -= l;
            return k as i32 + 1;
        }
        if *x < 0.0 {
            *x = 0.0;
        }
        k as i32
    }

    /// Wrap a position into the box, returning the image increments.
    #[inline(always)]
    pub(crate) fn wrap(&self, p: &mut Vec3) -> [i32; 2] {
        [
            Self::wrap_coord(&mut p.x, self.lx),
            Self::wrap_coord(&mut p.y, self.ly),
        ]
    }
}
