//! Normal modes of a linearised granular contact network.
//!
//! # What this module owns
//!
//! Given one snapshot of a discrete-element packing (spheres with Hookean
//! spring-dashpot contacts, a rigid top plate, a fixed bottom), this module
//! assembles the linearised stiffness matrix `K`, the damping matrix `C` and
//! the diagonal mass matrix `M`, solves the undamped generalised eigenproblem
//! `K φ = ω² M φ` densely (nalgebra or faer), and computes per-mode figures:
//! participation ratio, z polarisation, plate participation, modal damping,
//! the projection of a velocity field on the modes, and a density of states.
//! It does not run the dynamics, detect contacts or build the network from
//! simulation state: the caller hands over `ContactLink`s.
//!
//! # Units
//!
//! Dimensionless throughout: masses in grain mass `m`, lengths in grain
//! diameter `d`, stiffnesses in `k_m`, so the time unit is `sqrt(m / k_m)`
//! and `ω` is in radians per that time unit (not Hz). Dashpot rates `γ` are
//! in inverse time units; modal decay rates `Γ` too.
//!
//! # Degrees of freedom
//!
//! Grain `g` owns rows `6g..6g+3` (translation `u_x, u_y, u_z`) and
//! `6g+3..6g+6` (small rotation `θ_x, θ_y, θ_z`), mass `m_g` and moment of
//! inertia `I_g = 0.4 m_g R_g²` (solid sphere). With a plate, rows
//! `6N..6N+3` are its translation (mass `M`); the plate does not rotate.
//! The bottom wall is fixed and has no rows.
//!
//! # The linearisation
//!
//! For a contact between `i` and `j` (another grain, the plate or the fixed
//! wall) with unit normal `n = (x_i − x_j)/|x_i − x_j|` and centre distance
//! `r`, the relative displacement of the contact point is
//!
//! `Δ = u_i − u_j + R_i n×θ_i + R_j n×θ_j`
//!
//! (`θ_j = 0` for the plate and the wall, `u_j = 0` for the wall). The force
//! on `i` is `F = (k_n δ − m_eff γ_n v·n) n − k_t u_t − m_eff γ_t v_t`, with
//! overlap increment `δ = −n·Δ`, `u_t = (I − nnᵀ)Δ`, `v = Δ̇`; the torques are
//! `τ_i = −R_i n×F_t`, `τ_j = −R_j n×F_t`, the force on `j` is `−F`. Writing
//! `J = ∂Δ/∂q`, `bₙ = nᵀJ`, `B_t = (I − nnᵀ)J`, the generalised force
//! `Jᵀ F` gives, per contact,
//!
//! `K_c = k_n bₙᵀbₙ + k_t B_tᵀB_t − (f_n / r)(I − nnᵀ)` on `u_i − u_j`,
//! `C_c = m_eff (γ_n bₙᵀbₙ + γ_t B_tᵀB_t)`.
//!
//! The last term of `K_c` is the geometric (prestress) stiffness: the
//! existing normal force `f_n n` turns with the contact normal when the two
//! centres move sideways relative to each other, `δn = (I − nnᵀ)(u_i − u_j)/r`,
//! so it acts on the centre translations only, is negative (softening) and
//! can make `K` indefinite. Neglected on purpose: the rotation of an existing
//! tangential force with the contact frame, rolling resistance, the change
//! of the Coulomb cap with `f_n`, plate rotation.
//!
//! A constant confining pressure is a constant force and adds no stiffness.
//! Extra springs: a "back face" spring on one grain's `u_z` to the wall or to
//! the plate's `u_z` (no damping) and a drive spring on the plate's `u_x`.
//!
//! # Sliding contacts
//!
//! A contact flagged `sliding` sits at the Coulomb cap `|F_t| = μ f_n`. Its
//! tangential incremental stiffness is dropped (`k_t → 0`) and so is its
//! tangential dashpot (`γ_t → 0`, see `SLIDING_KEEPS_TANGENTIAL_DASHPOT`).
//! Reason: in the usual DEM force law the cap is applied to the total
//! (spring + dashpot) tangential force, so at the cap the tangential force
//! is `μ f_n` along the slip whatever the small velocity change; its linear
//! response to the tangential velocity vanishes just as its response to the
//! tangential displacement does. The energy a sliding contact dissipates is
//! Coulomb friction, amplitude-independent and not a linear viscous term,
//! so keeping `m_eff γ_t` would report a damping that the simulation does
//! not have. The normal spring, normal dashpot and geometric term stay.
//!
//! # Dropped degrees of freedom
//!
//! Before the solve, every row of `K` that is empty (max `|K_rc|` at most
//! `EMPTY_ROW_REL` × max `|K|`; for a positive semi-definite `K` this is
//! the same as a zero diagonal) is removed: rattlers, rotations about a lone
//! contact normal, translations with neither tangential spring nor prestress.
//! Each such row is an exact zero-frequency mode; it is not returned in
//! `Modes::omega`, it is listed in `Modes::dropped`. A row whose
//! diagonal is zero but whose off-diagonals are not (possible only through
//! the negative prestress term) is kept: it is not a free direction.
//!
//! # Eigenproblem
//!
//! With `M` diagonal and positive, the generalised problem becomes the
//! symmetric standard problem `A y = λ y`, `A = M^{-1/2} K M^{-1/2}`,
//! `φ = M^{-1/2} y`, so the shapes come out mass-normalised (`φᵀMφ = 1`).
//! `ω = sqrt(max(λ, 0))`; eigenvalues with `|λ| ≤` `ZERO_MODE_REL` ×
//! max `|λ|` are counted as (numerically) zero modes, those below `−` that
//! threshold as unstable, with the most negative `λ` reported.
//!
//! The dense solve needs two `n × n` matrices of `f64` (the matrix and its
//! eigenvectors) plus the solver's workspace: a few vectors for nalgebra,
//! the amount faer reports for itself (about 3 more `n × n` matrices at
//! `n = 6600`, so faer peaks near 5 `n²` doubles, nalgebra near 2 `n²`).
//! `normal_modes` refuses, with an error naming the size, when that exceeds
//! the caller's byte budget; the sparse `K`, `C` triplets are not counted.
//!
//! # Threads
//!
//! nalgebra is single-threaded. faer runs on `faer::Par`:
//! `normal_modes_threads(.., Some(1))` is sequential, `Some(t)` uses `t`
//! rayon workers, `normal_modes` (and `None`) all workers of the current
//! rayon pool; faer's global parallelism setting is neither read nor set.

// A few helpers (the nalgebra solver, `vdos`, `dropped_energy`, index look-ups) serve the
// tests and the solvers' comparison only.
#![allow(dead_code)]

use std::fmt;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::Par;
use nalgebra::DMatrix;

/// Moment of inertia of a solid sphere in units of `m R²`.
pub(crate) const SPHERE_INERTIA: f64 = 0.4;

/// A row of `K` whose largest entry is at most this times the largest entry
/// of `K` is empty and its degree of freedom is dropped.
pub(crate) const EMPTY_ROW_REL: f64 = 1e-13;

/// An eigenvalue with `|λ|` at most this times the largest `|λ|` is counted
/// as a zero mode. A backward-stable dense solver leaves zero modes at about
/// `n ε max|λ|` (`ε = 2.2e-16`), far below this for `n` up to ~10⁵; a genuine
/// mode would need `ω / ω_max < 1e-5` to be miscounted.
pub(crate) const ZERO_MODE_REL: f64 = 1e-10;

/// Whether a sliding contact keeps its tangential dashpot (see the module
/// doc for why it does not).
pub(crate) const SLIDING_KEEPS_TANGENTIAL_DASHPOT: bool = false;

/// Accepted deviation of a contact normal from unit length.
const NORMAL_LENGTH_TOL: f64 = 1e-6;

/// Errors of this module.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ModesError {
    /// A parameter is out of its domain (message names it).
    Invalid(String),
    /// A plate degree of freedom was asked for but the network has no plate.
    NoPlate,
    /// An index is out of range.
    Index {
        what: &'static str,
        index: usize,
        len: usize,
    },
    /// A vector has the wrong length.
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// The dense matrices would exceed the memory budget.
    TooLarge {
        dofs: usize,
        bytes: usize,
        budget: usize,
    },
    /// The eigensolver did not converge.
    NoConvergence(Solver),
    /// The solver's workspace could not be allocated.
    Alloc { bytes: usize },
}

impl fmt::Display for ModesError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Invalid(msg) => write!(f, "invalid input: {msg}"),
            Self::NoPlate => write!(f, "the network has no top plate"),
            Self::Index { what, index, len } => {
                write!(f, "{what} index {index} out of range (have {len})")
            }
            Self::Length {
                what,
                expected,
                got,
            } => write!(f, "{what} has length {got}, expected {expected}"),
            Self::TooLarge {
                dofs,
                bytes,
                budget,
            } => write!(
                f,
                "dense eigenproblem of {dofs} DOFs needs {bytes} bytes \
                 ({:.1} MiB), over the budget of {budget} bytes",
                *bytes as f64 / (1024.0 * 1024.0)
            ),
            Self::NoConvergence(s) => write!(f, "{s} eigensolver did not converge"),
            Self::Alloc { bytes } => write!(f, "could not allocate {bytes} bytes of workspace"),
        }
    }
}

impl std::error::Error for ModesError {}

/// Dense symmetric eigensolver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Solver {
    /// `nalgebra::SymmetricEigen` (single-threaded).
    Nalgebra,
    /// `faer::linalg::evd::self_adjoint_evd` (threads: see [`normal_modes_threads`]).
    Faer,
}

impl fmt::Display for Solver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Nalgebra => write!(f, "nalgebra"),
            Self::Faer => write!(f, "faer"),
        }
    }
}

/// The second body of a contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Other {
    Grain(usize),
    Plate,
    Fixed,
}

/// One linearised contact (see the module doc for the force law).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ContactLink {
    /// First grain.
    pub(crate) i: usize,
    /// Second body.
    pub(crate) j: Other,
    /// Unit normal `(x_i − x_j)/|x_i − x_j|`, pointing from `j` to `i`.
    pub(crate) n: [f64; 3],
    /// Centre distance.
    pub(crate) r: f64,
    /// Radius of `i`.
    pub(crate) r_i: f64,
    /// Radius of `j` (for a plate sphere its own radius; unused since plates
    /// and the wall do not rotate).
    pub(crate) r_j: f64,
    /// Elastic normal force magnitude `k_n · overlap`, `≥ 0`.
    pub(crate) f_n: f64,
    /// Normal stiffness.
    pub(crate) k_n: f64,
    /// Tangential stiffness.
    pub(crate) k_t: f64,
    /// Reduced mass used by the dashpots.
    pub(crate) m_eff: f64,
    /// Normal dashpot rate (force `−m_eff γ_n v_n`).
    pub(crate) gamma_n: f64,
    /// Tangential dashpot rate (force `−m_eff γ_t v_t`).
    pub(crate) gamma_t: f64,
    /// At the Coulomb cap.
    pub(crate) sliding: bool,
}

/// A body owning degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Body {
    Grain(usize),
    Plate,
}

/// Component of a degree of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Component {
    Ux,
    Uy,
    Uz,
    Rx,
    Ry,
    Rz,
}

impl Component {
    const ALL: [Component; 6] = [
        Component::Ux,
        Component::Uy,
        Component::Uz,
        Component::Rx,
        Component::Ry,
        Component::Rz,
    ];

    /// Whether this is a translation.
    pub(crate) fn is_translation(self) -> bool {
        matches!(self, Self::Ux | Self::Uy | Self::Uz)
    }

    /// Cartesian axis, 0 = x, 1 = y, 2 = z.
    pub(crate) fn axis(self) -> usize {
        match self {
            Self::Ux | Self::Rx => 0,
            Self::Uy | Self::Ry => 1,
            Self::Uz | Self::Rz => 2,
        }
    }
}

/// What one row of the matrices is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Dof {
    pub(crate) body: Body,
    pub(crate) component: Component,
}

/// A symmetric sparse matrix as sorted `(row, col, value)` triplets with
/// duplicates summed and exact zeros removed; both triangles are stored.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Triplets {
    n: usize,
    entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    fn from_raw(n: usize, mut entries: Vec<(usize, usize, f64)>) -> Self {
        entries.sort_unstable_by_key(|e| (e.0, e.1));
        let mut merged: Vec<(usize, usize, f64)> = Vec::with_capacity(entries.len());
        for (r, c, v) in entries {
            match merged.last_mut() {
                Some(last) if last.0 == r && last.1 == c => last.2 += v,
                _ => merged.push((r, c, v)),
            }
        }
        merged.retain(|e| e.2 != 0.0);
        Self { n, entries: merged }
    }

    /// Dimension.
    pub(crate) fn dim(&self) -> usize {
        self.n
    }

    /// The entries, sorted by row then column.
    pub(crate) fn entries(&self) -> &[(usize, usize, f64)] {
        &self.entries
    }

    /// Dense copy (for small networks: `n²` doubles).
    pub(crate) fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.n, self.n);
        for &(r, c, v) in &self.entries {
            m[(r, c)] += v;
        }
        m
    }

    /// `y = A x`.
    pub(crate) fn mul_vec(&self, x: &[f64]) -> Result<Vec<f64>, ModesError> {
        if x.len() != self.n {
            return Err(ModesError::Length {
                what: "vector",
                expected: self.n,
                got: x.len(),
            });
        }
        let mut y = vec![0.0; self.n];
        for &(r, c, v) in &self.entries {
            y[r] += v * x[c];
        }
        Ok(y)
    }

    /// `xᵀ A x`.
    pub(crate) fn quad_form(&self, x: &[f64]) -> Result<f64, ModesError> {
        if x.len() != self.n {
            return Err(ModesError::Length {
                what: "vector",
                expected: self.n,
                got: x.len(),
            });
        }
        Ok(self.entries.iter().map(|&(r, c, v)| x[r] * v * x[c]).sum())
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct FaceSpring {
    grain: usize,
    to_plate: bool,
    k: f64,
}

/// A linearised contact network.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Network {
    masses: Vec<f64>,
    radii: Vec<f64>,
    plate_mass: Option<f64>,
    contacts: Vec<ContactLink>,
    face_springs: Vec<FaceSpring>,
    drive_k: f64,
}

fn positive(what: &str, x: f64) -> Result<(), ModesError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(ModesError::Invalid(format!(
            "{what} = {x}, must be finite and > 0"
        )))
    }
}

fn non_negative(what: &str, x: f64) -> Result<(), ModesError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(ModesError::Invalid(format!(
            "{what} = {x}, must be finite and >= 0"
        )))
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn unit(axis: usize) -> [f64; 3] {
    let mut e = [0.0; 3];
    e[axis] = 1.0;
    e
}

/// One local degree of freedom of a contact: its global row, the column of
/// `J = ∂Δ/∂q` and, for a centre translation, the sign it enters
/// `u_i − u_j` with and its axis.
struct LocalDof {
    row: usize,
    col: [f64; 3],
    translation: Option<(f64, usize)>,
}

impl Network {
    /// Grains with the given masses and radii, and a plate of mass
    /// `plate_mass` if `Some`.
    pub(crate) fn new(
        masses: Vec<f64>,
        radii: Vec<f64>,
        plate_mass: Option<f64>,
    ) -> Result<Self, ModesError> {
        if masses.len() != radii.len() {
            return Err(ModesError::Length {
                what: "radii",
                expected: masses.len(),
                got: radii.len(),
            });
        }
        for (g, (&m, &r)) in masses.iter().zip(&radii).enumerate() {
            positive(&format!("mass of grain {g}"), m)?;
            positive(&format!("radius of grain {g}"), r)?;
        }
        if let Some(mp) = plate_mass {
            positive("plate mass", mp)?;
        }
        Ok(Self {
            masses,
            radii,
            plate_mass,
            contacts: Vec::new(),
            face_springs: Vec::new(),
            drive_k: 0.0,
        })
    }

    /// Number of grains.
    pub(crate) fn n_grains(&self) -> usize {
        self.masses.len()
    }

    /// Plate mass, if there is a plate.
    pub(crate) fn plate_mass(&self) -> Option<f64> {
        self.plate_mass
    }

    /// The contacts added so far (normals normalised).
    pub(crate) fn contacts(&self) -> &[ContactLink] {
        &self.contacts
    }

    fn check_grain(&self, g: usize) -> Result<(), ModesError> {
        if g < self.n_grains() {
            Ok(())
        } else {
            Err(ModesError::Index {
                what: "grain",
                index: g,
                len: self.n_grains(),
            })
        }
    }

    /// Adds a contact after checking it; the normal is renormalised.
    pub(crate) fn add_contact(&mut self, mut c: ContactLink) -> Result<(), ModesError> {
        self.check_grain(c.i)?;
        match c.j {
            Other::Grain(j) => {
                self.check_grain(j)?;
                if j == c.i {
                    return Err(ModesError::Invalid(format!(
                        "contact of grain {j} with itself"
                    )));
                }
            }
            Other::Plate if self.plate_mass.is_none() => return Err(ModesError::NoPlate),
            Other::Plate | Other::Fixed => {}
        }
        let len = dot(c.n, c.n).sqrt();
        if !len.is_finite() || (len - 1.0).abs() > NORMAL_LENGTH_TOL {
            return Err(ModesError::Invalid(format!(
                "contact normal {:?} has length {len}, must be 1",
                c.n
            )));
        }
        c.n = [c.n[0] / len, c.n[1] / len, c.n[2] / len];
        positive("contact distance r", c.r)?;
        non_negative("contact radius r_i", c.r_i)?;
        non_negative("contact radius r_j", c.r_j)?;
        non_negative("normal force f_n", c.f_n)?;
        non_negative("k_n", c.k_n)?;
        non_negative("k_t", c.k_t)?;
        non_negative("m_eff", c.m_eff)?;
        non_negative("gamma_n", c.gamma_n)?;
        non_negative("gamma_t", c.gamma_t)?;
        self.contacts.push(c);
        Ok(())
    }

    /// Adds a back-face spring of stiffness `k` on `grain`'s `u_z`, to the
    /// fixed wall or (`to_plate`) to the plate's `u_z`. No damping.
    pub(crate) fn add_face_spring(
        &mut self,
        grain: usize,
        to_plate: bool,
        k: f64,
    ) -> Result<(), ModesError> {
        self.check_grain(grain)?;
        if to_plate && self.plate_mass.is_none() {
            return Err(ModesError::NoPlate);
        }
        non_negative("face spring k", k)?;
        self.face_springs.push(FaceSpring { grain, to_plate, k });
        Ok(())
    }

    /// Adds a drive spring of stiffness `k` on the plate's `u_x` (to the
    /// fixed frame). Several add up.
    pub(crate) fn add_drive_spring(&mut self, k: f64) -> Result<(), ModesError> {
        if self.plate_mass.is_none() {
            return Err(ModesError::NoPlate);
        }
        non_negative("drive spring k", k)?;
        self.drive_k += k;
        Ok(())
    }

    /// Number of degrees of freedom, `6 N` plus 3 with a plate.
    pub(crate) fn dofs(&self) -> usize {
        6 * self.n_grains() + if self.plate_mass.is_some() { 3 } else { 0 }
    }

    fn plate_row(&self, axis: usize) -> usize {
        6 * self.n_grains() + axis
    }

    /// What row `index` is, `None` past the end.
    pub(crate) fn dof(&self, index: usize) -> Option<Dof> {
        let n = self.n_grains();
        if index < 6 * n {
            Some(Dof {
                body: Body::Grain(index / 6),
                component: Component::ALL[index % 6],
            })
        } else if index < self.dofs() {
            Some(Dof {
                body: Body::Plate,
                component: Component::ALL[index - 6 * n],
            })
        } else {
            None
        }
    }

    /// The row of `dof`.
    pub(crate) fn dof_index(&self, dof: Dof) -> Result<usize, ModesError> {
        let c = Component::ALL
            .iter()
            .position(|&x| x == dof.component)
            .unwrap_or(0);
        match dof.body {
            Body::Grain(g) => {
                self.check_grain(g)?;
                Ok(6 * g + c)
            }
            Body::Plate => {
                if self.plate_mass.is_none() {
                    return Err(ModesError::NoPlate);
                }
                if !dof.component.is_translation() {
                    return Err(ModesError::Invalid("the plate does not rotate".into()));
                }
                Ok(self.plate_row(c))
            }
        }
    }

    /// Diagonal of `M`: `m_g` on translations, `0.4 m_g R_g²` on rotations,
    /// the plate mass on the plate rows.
    pub(crate) fn mass_diagonal(&self) -> Vec<f64> {
        let mut m = Vec::with_capacity(self.dofs());
        for (&mass, &r) in self.masses.iter().zip(&self.radii) {
            let inertia = SPHERE_INERTIA * mass * r * r;
            m.extend_from_slice(&[mass, mass, mass, inertia, inertia, inertia]);
        }
        if let Some(mp) = self.plate_mass {
            m.extend_from_slice(&[mp, mp, mp]);
        }
        m
    }

    fn local_dofs(&self, c: &ContactLink) -> Vec<LocalDof> {
        let mut out = Vec::with_capacity(12);
        let gi = 6 * c.i;
        for a in 0..3 {
            out.push(LocalDof {
                row: gi + a,
                col: unit(a),
                translation: Some((1.0, a)),
            });
        }
        for a in 0..3 {
            let t = cross(c.n, unit(a));
            out.push(LocalDof {
                row: gi + 3 + a,
                col: [c.r_i * t[0], c.r_i * t[1], c.r_i * t[2]],
                translation: None,
            });
        }
        let minus = |a: usize| {
            let mut e = [0.0; 3];
            e[a] = -1.0;
            e
        };
        match c.j {
            Other::Grain(j) => {
                let gj = 6 * j;
                for a in 0..3 {
                    out.push(LocalDof {
                        row: gj + a,
                        col: minus(a),
                        translation: Some((-1.0, a)),
                    });
                }
                for a in 0..3 {
                    let t = cross(c.n, unit(a));
                    out.push(LocalDof {
                        row: gj + 3 + a,
                        col: [c.r_j * t[0], c.r_j * t[1], c.r_j * t[2]],
                        translation: None,
                    });
                }
            }
            Other::Plate => {
                for a in 0..3 {
                    out.push(LocalDof {
                        row: self.plate_row(a),
                        col: minus(a),
                        translation: Some((-1.0, a)),
                    });
                }
            }
            Other::Fixed => {}
        }
        out
    }

    /// Adds `Jᵀ (a nnᵀ + b (I − nnᵀ)) J − g (I − nnᵀ)` (the last on
    /// `u_i − u_j`) for one contact.
    fn push_contact(
        &self,
        c: &ContactLink,
        normal: f64,
        tangential: f64,
        geometric: f64,
        out: &mut Vec<(usize, usize, f64)>,
    ) {
        let loc = self.local_dofs(c);
        for a in &loc {
            let na = dot(c.n, a.col);
            for b in &loc {
                let nb = dot(c.n, b.col);
                let mut v = (normal - tangential) * na * nb + tangential * dot(a.col, b.col);
                if let (Some((sa, xa)), Some((sb, xb))) = (a.translation, b.translation) {
                    let p = if xa == xb { 1.0 } else { 0.0 } - c.n[xa] * c.n[xb];
                    v -= geometric * sa * sb * p;
                }
                if v != 0.0 {
                    out.push((a.row, b.row, v));
                }
            }
        }
    }

    /// Stiffness matrix `K` (contacts with prestress term, face and drive
    /// springs).
    pub(crate) fn stiffness(&self) -> Triplets {
        let mut e = Vec::with_capacity(144 * self.contacts.len() + 4 * self.face_springs.len() + 1);
        for c in &self.contacts {
            let k_t = if c.sliding { 0.0 } else { c.k_t };
            self.push_contact(c, c.k_n, k_t, c.f_n / c.r, &mut e);
        }
        for s in &self.face_springs {
            let g = 6 * s.grain + 2;
            e.push((g, g, s.k));
            if s.to_plate {
                let p = self.plate_row(2);
                e.push((g, p, -s.k));
                e.push((p, g, -s.k));
                e.push((p, p, s.k));
            }
        }
        if self.drive_k != 0.0 {
            let p = self.plate_row(0);
            e.push((p, p, self.drive_k));
        }
        Triplets::from_raw(self.dofs(), e)
    }

    /// The fixed wall's normal force as a linear function of the motion: rows `b` (on the
    /// displacements) and `b_c` (on the velocities) with `δF = bᵀq + b_cᵀq̇`, compressive
    /// positive (a grain pressed into the wall raises it) [k_m d per d, per d/time]. The force
    /// on a grain from a wall contact or a wall back-face spring is `−K_c q − C_c q̇`; the
    /// wall takes minus that, and its normal force is minus the wall's z-component: so `b` is
    /// minus the sum of the z-rows of those elements' stiffness blocks, `b_c` of their damping
    /// blocks (the same blocks as [`Self::stiffness`] and [`Self::damping`]).
    pub(crate) fn wall_normal_force_rows(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut k, mut c) = (Vec::new(), Vec::new());
        for l in self.contacts.iter().filter(|l| matches!(l.j, Other::Fixed)) {
            let k_t = if l.sliding { 0.0 } else { l.k_t };
            self.push_contact(l, l.k_n, k_t, l.f_n / l.r, &mut k);
            let g_t = if l.sliding && !SLIDING_KEEPS_TANGENTIAL_DASHPOT {
                0.0
            } else {
                l.gamma_t
            };
            self.push_contact(l, l.m_eff * l.gamma_n, l.m_eff * g_t, 0.0, &mut c);
        }
        for s in self.face_springs.iter().filter(|s| !s.to_plate) {
            let g = 6 * s.grain + 2;
            k.push((g, g, s.k));
        }
        let z_rows = |e: Vec<(usize, usize, f64)>| {
            let mut b = vec![0.0; self.dofs()];
            for (r, col, v) in e {
                // a wall element's block sits on its grain's rows only
                if r < 6 * self.n_grains() && r % 6 == 2 {
                    b[col] -= v;
                }
            }
            b
        };
        (z_rows(k), z_rows(c))
    }

    /// Damping matrix `C` (contact dashpots only).
    pub(crate) fn damping(&self) -> Triplets {
        let mut e = Vec::with_capacity(144 * self.contacts.len());
        for c in &self.contacts {
            let g_t = if c.sliding && !SLIDING_KEEPS_TANGENTIAL_DASHPOT {
                0.0
            } else {
                c.gamma_t
            };
            self.push_contact(c, c.m_eff * c.gamma_n, c.m_eff * g_t, 0.0, &mut e);
        }
        Triplets::from_raw(self.dofs(), e)
    }
}

/// `K` restricted to the kept rows, with the mass of each.
struct Reduced {
    n_full: usize,
    /// Global row of each kept row, ascending.
    rows: Vec<usize>,
    /// Global rows dropped.
    dropped: Vec<usize>,
    /// Kept row of each global row (`usize::MAX` if dropped).
    pos: Vec<usize>,
    /// `1/sqrt(M)` of each kept row.
    inv_sqrt_m: Vec<f64>,
    mass: Vec<f64>,
    k: Triplets,
}

impl Reduced {
    fn new(net: &Network) -> Self {
        let k = net.stiffness();
        let n_full = k.dim();
        let mut row_max = vec![0.0_f64; n_full];
        for &(r, _, v) in k.entries() {
            row_max[r] = row_max[r].max(v.abs());
        }
        let k_max = row_max.iter().copied().fold(0.0, f64::max);
        let mass_full = net.mass_diagonal();
        let mut rows = Vec::new();
        let mut dropped = Vec::new();
        let mut pos = vec![usize::MAX; n_full];
        for (g, &rm) in row_max.iter().enumerate() {
            if k_max > 0.0 && rm > EMPTY_ROW_REL * k_max {
                pos[g] = rows.len();
                rows.push(g);
            } else {
                dropped.push(g);
            }
        }
        let mass: Vec<f64> = rows.iter().map(|&g| mass_full[g]).collect();
        let inv_sqrt_m = mass.iter().map(|m| 1.0 / m.sqrt()).collect();
        Self {
            n_full,
            rows,
            dropped,
            pos,
            inv_sqrt_m,
            mass,
            k,
        }
    }

    /// Calls `put(row, col, A_rc)` for every stored entry of
    /// `A = M^{-1/2} K M^{-1/2}` on the kept rows.
    fn for_each_a(&self, mut put: impl FnMut(usize, usize, f64)) {
        for &(r, c, v) in self.k.entries() {
            let (pr, pc) = (self.pos[r], self.pos[c]);
            if pr != usize::MAX && pc != usize::MAX {
                put(pr, pc, v * self.inv_sqrt_m[pr] * self.inv_sqrt_m[pc]);
            }
        }
    }

    fn dense_a(&self) -> DMatrix<f64> {
        let n = self.rows.len();
        let mut a = DMatrix::zeros(n, n);
        self.for_each_a(|r, c, v| a[(r, c)] = v);
        a
    }
}

fn faer_par(threads: Option<usize>) -> Par {
    match threads {
        Some(1) => Par::Seq,
        Some(t) => Par::rayon(t),
        None => Par::rayon(0),
    }
}

/// Bytes the dense solve of an `n`-row problem needs at its peak: two `n × n`
/// matrices of `f64` (the matrix, then its eigenvectors; faer's matrix is
/// freed before the eigenvectors are copied out) and the solver workspace
/// (faer: as it reports; nalgebra: a few vectors of length `n`).
pub(crate) fn dense_bytes(n: usize, solver: Solver, faer_threads: Option<usize>) -> usize {
    let f = std::mem::size_of::<f64>();
    let square = n.saturating_mul(n).saturating_mul(f);
    let work = match solver {
        Solver::Nalgebra => n.saturating_mul(4 * f),
        Solver::Faer => self_adjoint_evd_scratch::<f64>(
            n,
            ComputeEigenvectors::Yes,
            faer_par(faer_threads),
            Default::default(),
        )
        .unaligned_bytes_required()
        .saturating_add(n.saturating_mul(f)),
    };
    square.saturating_mul(2).saturating_add(work)
}

/// Normal modes of `net` (see the module doc), faer using the threads of
/// the current rayon pool.
pub(crate) fn normal_modes(
    net: &Network,
    solver: Solver,
    budget_bytes: usize,
) -> Result<Modes, ModesError> {
    normal_modes_threads(net, solver, budget_bytes, None)
}

/// As [`normal_modes`], with faer on `faer_threads` threads (`Some(1)`:
/// sequential; `None`: the current rayon pool). Ignored by nalgebra.
pub(crate) fn normal_modes_threads(
    net: &Network,
    solver: Solver,
    budget_bytes: usize,
    faer_threads: Option<usize>,
) -> Result<Modes, ModesError> {
    let red = Reduced::new(net);
    let n = red.rows.len();
    let bytes = dense_bytes(n, solver, faer_threads);
    if bytes > budget_bytes {
        return Err(ModesError::TooLarge {
            dofs: n,
            bytes,
            budget: budget_bytes,
        });
    }
    let (lambda, mut shapes) = match solver {
        _ if n == 0 => (Vec::new(), DMatrix::zeros(0, 0)),
        Solver::Nalgebra => solve_nalgebra(&red)?,
        Solver::Faer => solve_faer(&red, faer_par(faer_threads))?,
    };
    for (mut row, s) in shapes.row_iter_mut().zip(&red.inv_sqrt_m) {
        row *= *s;
    }
    let scale = lambda.iter().fold(0.0_f64, |m, l| m.max(l.abs()));
    let tol = ZERO_MODE_REL * scale;
    let n_zero = lambda.iter().filter(|l| l.abs() <= tol).count();
    let n_unstable = lambda.iter().filter(|&&l| l < -tol).count();
    let most_negative = lambda.first().copied().filter(|&l| l < -tol);
    let omega = lambda.iter().map(|l| l.max(0.0).sqrt()).collect();
    let label = |g: usize| {
        net.dof(g).unwrap_or(Dof {
            body: Body::Plate,
            component: Component::Ux,
        })
    };
    Ok(Modes {
        omega,
        lambda,
        shapes,
        dofs: red.rows.iter().map(|&g| label(g)).collect(),
        dropped: red.dropped.iter().map(|&g| label(g)).collect(),
        n_zero,
        n_unstable,
        most_negative,
        zero_tolerance: tol,
        rows: red.rows,
        mass: red.mass,
        n_full: red.n_full,
        n_grains: net.n_grains(),
    })
}

/// Most modes [`modes_near`] computes at once.
pub(crate) const MAX_MODES_NEAR: usize = 200;

/// `(A − σI)⁻¹` as an operator: one sparse symmetric-indefinite factorisation `P L B Lᵀ Pᵀ`
/// (faer's supernodal LBLᵀ with Bunch–Kaufman pivoting inside its supernodes, on an
/// approximate-minimum-degree ordering), each application a pair of triangular solves.
struct ShiftInvert {
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    values: Vec<f64>,
    subdiag: Vec<f64>,
    perm_forward: Vec<usize>,
    perm_inverse: Vec<usize>,
    solve_req: faer::dyn_stack::StackReq,
}

impl fmt::Debug for ShiftInvert {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "ShiftInvert({} rows, {} factor values)",
            self.symbolic.nrows(),
            self.values.len()
        )
    }
}

impl faer::matrix_free::LinOp<f64> for ShiftInvert {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> faer::dyn_stack::StackReq {
        self.solve_req
    }
    fn nrows(&self) -> usize {
        self.symbolic.nrows()
    }
    fn ncols(&self) -> usize {
        self.symbolic.nrows()
    }
    fn apply(
        &self,
        mut out: faer::MatMut<'_, f64>,
        rhs: faer::MatRef<'_, f64>,
        _par: Par,
        stack: &mut MemStack,
    ) {
        use faer::sparse::linalg::cholesky::IntranodeLbltRef;
        out.copy_from(rhs);
        // SAFETY of the permutation: both arrays come from the factorisation, which wrote
        // them as each other's inverse
        let perm = unsafe {
            faer::perm::PermRef::new_unchecked(&self.perm_forward, &self.perm_inverse, self.nrows())
        };
        IntranodeLbltRef::new(&self.symbolic, &self.values, &self.subdiag, perm)
            .solve_in_place_with_conj(faer::Conj::No, out, Par::Seq, stack);
    }
    fn conj_apply(
        &self,
        out: faer::MatMut<'_, f64>,
        rhs: faer::MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        // real: the conjugate is the operator itself
        self.apply(out, rhs, par, stack)
    }
}

/// The `count` modes of `net` whose λ = ω² lie nearest `omega_near²` [rad/time], ascending,
/// without any `n × n` matrix: shift-and-invert on the sparse `A − σI` (σ = `omega_near²`),
/// factored once (see [`ShiftInvert`]), and faer's partial self-adjoint eigensolver
/// (restarted Lanczos) on `(A − σI)⁻¹`, whose eigenvalues of largest magnitude μ are those of
/// `A` nearest σ, λ = σ + 1/μ. Memory: the factor, whose size the symbolic analysis gives
/// before any value is computed (refused, naming it, beyond `budget_bytes`), and a Krylov
/// basis of a few times `count` vectors. `n_zero`, `n_unstable` and `most_negative` of the
/// result count the modes found only.
pub(crate) fn modes_near(
    net: &Network,
    omega_near: f64,
    count: usize,
    budget_bytes: usize,
) -> Result<Modes, ModesError> {
    use faer::matrix_free::eigen::{
        partial_self_adjoint_eigen, partial_self_adjoint_eigen_scratch, PartialEigenParams,
    };
    use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, SymmetricOrdering};
    if !(omega_near.is_finite() && omega_near > 0.0) {
        return Err(ModesError::Invalid(format!(
            "the frequency to look near must be a positive number of rad/time (got {omega_near})"
        )));
    }
    if !(1..=MAX_MODES_NEAR).contains(&count) {
        return Err(ModesError::Invalid(format!(
            "modes near a frequency: 1 to {MAX_MODES_NEAR} at once (got {count})"
        )));
    }
    let red = Reduced::new(net);
    let n = red.rows.len();
    let count = count.min(n);
    let label = |g: usize| {
        net.dof(g).unwrap_or(Dof {
            body: Body::Plate,
            component: Component::Ux,
        })
    };
    let sigma = omega_near * omega_near;
    // the lower triangle of A − σI (duplicates are summed: the diagonal becomes A_rr − σ)
    let mut entries = Vec::with_capacity(red.k.entries().len() / 2 + n);
    red.for_each_a(|r, c, v| {
        if r >= c {
            entries.push(faer::sparse::Triplet::new(r, c, v));
        }
    });
    entries.extend((0..n).map(|r| faer::sparse::Triplet::new(r, r, -sigma)));
    let shifted = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &entries)
        .map_err(|e| ModesError::Invalid(format!("the shifted stiffness: {e:?}")))?;
    drop(entries);
    let symbolic = factorize_symbolic_cholesky(
        shifted.symbolic(),
        faer::Side::Lower,
        SymmetricOrdering::Amd,
        Default::default(),
    )
    .map_err(|_| ModesError::Alloc {
        bytes: n.saturating_mul(64),
    })?;
    let factor_bytes = symbolic
        .len_val()
        .saturating_mul(std::mem::size_of::<f64>());
    let lblt_req =
        symbolic.factorize_numeric_intranode_lblt_scratch::<f64>(Par::Seq, Default::default());
    let needed = factor_bytes.saturating_add(lblt_req.unaligned_bytes_required());
    if needed > budget_bytes {
        return Err(ModesError::TooLarge {
            dofs: n,
            bytes: needed,
            budget: budget_bytes,
        });
    }
    let mut values = vec![0.0; symbolic.len_val()];
    let mut subdiag = vec![0.0; n];
    let (mut perm_forward, mut perm_inverse) = (vec![0usize; n], vec![0usize; n]);
    {
        let mut buf = MemBuffer::try_new(lblt_req).map_err(|_| ModesError::Alloc {
            bytes: lblt_req.unaligned_bytes_required(),
        })?;
        symbolic.factorize_numeric_intranode_lblt(
            &mut values,
            &mut subdiag,
            &mut perm_forward,
            &mut perm_inverse,
            shifted.as_ref(),
            faer::Side::Lower,
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        );
    }
    drop(shifted);
    if !values.iter().chain(&subdiag).all(|v| v.is_finite()) {
        return Err(ModesError::Invalid(format!(
            "A − ω² I at ω = {omega_near} cannot be factored: ω lies on a mode; move it"
        )));
    }
    let solve_req = symbolic.solve_in_place_scratch::<f64>(1, Par::Seq);
    let op = ShiftInvert {
        symbolic,
        values,
        subdiag,
        perm_forward,
        perm_inverse,
        solve_req,
    };
    let params = PartialEigenParams {
        min_dim: (2 * count).max(20).min(n),
        max_dim: (4 * count).max(40).min(n),
        max_restarts: 1000,
        ..Default::default()
    };
    let req = partial_self_adjoint_eigen_scratch(&op, count, Par::Seq, params);
    let mut buf = MemBuffer::try_new(req).map_err(|_| ModesError::Alloc {
        bytes: req.unaligned_bytes_required(),
    })?;
    // a fixed start, not orthogonal to any mode in practice: the same input gives the same modes
    let v0 = faer::Col::<f64>::from_fn(n, |i| 1.0 + ((i * 7919) % 101) as f64 / 101.0);
    let mut y = faer::Mat::<f64>::zeros(n, count);
    let mut mu = vec![0.0; count];
    let info = partial_self_adjoint_eigen(
        y.as_mut(),
        &mut mu,
        &op,
        v0.as_ref(),
        1e-12,
        Par::Seq,
        MemStack::new(&mut buf),
        params,
    );
    if info.n_converged_eigen < count {
        return Err(ModesError::NoConvergence(Solver::Faer));
    }
    let lambda: Vec<f64> = mu.iter().map(|m| sigma + 1.0 / m).collect();
    let mut shapes = DMatrix::zeros(n, count);
    for (c, mut col) in shapes.column_iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            // φ = M^{-1/2} y: mass-normalised
            *v = y[(r, c)] * red.inv_sqrt_m[r];
        }
    }
    let lambda = sort_ascending(lambda, &mut shapes);
    let scale = lambda.iter().fold(0.0_f64, |m, l| m.max(l.abs()));
    let tol = ZERO_MODE_REL * scale;
    Ok(Modes {
        omega: lambda.iter().map(|l| l.max(0.0).sqrt()).collect(),
        n_zero: lambda.iter().filter(|l| l.abs() <= tol).count(),
        n_unstable: lambda.iter().filter(|&&l| l < -tol).count(),
        most_negative: lambda.first().copied().filter(|&l| l < -tol),
        lambda,
        shapes,
        dofs: red.rows.iter().map(|&g| label(g)).collect(),
        dropped: red.dropped.iter().map(|&g| label(g)).collect(),
        zero_tolerance: tol,
        rows: red.rows,
        mass: red.mass,
        n_full: red.n_full,
        n_grains: net.n_grains(),
    })
}

/// Reorders columns in place so that new column `k` is old column `order[k]`.
fn permute_columns(m: &mut DMatrix<f64>, order: &[usize]) {
    let mut done = vec![false; order.len()];
    for start in 0..order.len() {
        if done[start] {
            continue;
        }
        let mut j = start;
        done[j] = true;
        while order[j] != start {
            m.swap_columns(j, order[j]);
            j = order[j];
            done[j] = true;
        }
    }
}

fn sort_ascending(lambda: Vec<f64>, vectors: &mut DMatrix<f64>) -> Vec<f64> {
    if lambda.windows(2).all(|w| w[0] <= w[1]) {
        return lambda;
    }
    let mut order: Vec<usize> = (0..lambda.len()).collect();
    order.sort_by(|&a, &b| lambda[a].total_cmp(&lambda[b]));
    permute_columns(vectors, &order);
    order.iter().map(|&k| lambda[k]).collect()
}

fn solve_nalgebra(red: &Reduced) -> Result<(Vec<f64>, DMatrix<f64>), ModesError> {
    let n = red.rows.len();
    let a = red.dense_a();
    let max_iter = 1000 * n.max(1);
    let eig = nalgebra::SymmetricEigen::try_new(a, f64::EPSILON, max_iter)
        .ok_or(ModesError::NoConvergence(Solver::Nalgebra))?;
    let mut vectors = eig.eigenvectors;
    let lambda = sort_ascending(eig.eigenvalues.iter().copied().collect(), &mut vectors);
    Ok((lambda, vectors))
}

fn solve_faer(red: &Reduced, par: Par) -> Result<(Vec<f64>, DMatrix<f64>), ModesError> {
    let n = red.rows.len();
    let mut a = faer::Mat::<f64>::zeros(n, n);
    red.for_each_a(|r, c, v| a.col_as_slice_mut(c)[r] = v);
    faer_eigh(a, par)
}

/// Eigendecomposition of the symmetric `a` (lower triangle read), ascending.
fn faer_eigh(a: faer::Mat<f64>, par: Par) -> Result<(Vec<f64>, DMatrix<f64>), ModesError> {
    let n = a.nrows();
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let mut u = faer::Mat::<f64>::zeros(n, n);
    let req = self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, par, Default::default());
    let mut buf = MemBuffer::try_new(req).map_err(|_| ModesError::Alloc {
        bytes: req.unaligned_bytes_required(),
    })?;
    self_adjoint_evd(
        a.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|_| ModesError::NoConvergence(Solver::Faer))?;
    drop(buf);
    drop(a);
    let lambda: Vec<f64> = s.column_vector().iter().copied().collect();
    let mut vectors = DMatrix::zeros(n, n);
    for (c, mut col) in vectors.column_iter_mut().enumerate() {
        col.copy_from_slice(u.col_as_slice(c));
    }
    drop(u);
    let lambda = sort_ascending(lambda, &mut vectors);
    Ok((lambda, vectors))
}

/// Modal damping of one mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModalDamping {
    /// Amplitude decay rate `Γ = φᵀCφ / 2` (mass-normalised `φ`).
    pub(crate) gamma: f64,
    /// Damping ratio `ζ = Γ / ω`; `None` for `ω = 0`.
    pub(crate) zeta: Option<f64>,
}

/// Histogram of mode frequencies.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Vdos {
    /// Bin width; bin `b` is `[b w, (b+1) w)`, the last bin closed.
    pub(crate) width: f64,
    /// Modes in each bin.
    pub(crate) counts: Vec<usize>,
    /// `counts / (n_modes · width)` with `n_modes` the returned modes, so
    /// that `Σ density · width = 1 − above / n_modes`.
    pub(crate) density: Vec<f64>,
    /// Returned modes with `ω > omega_max`.
    pub(crate) above: usize,
}

/// Result of [`normal_modes`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Modes {
    /// `sqrt(max(λ, 0))`, ascending, one per kept row.
    pub(crate) omega: Vec<f64>,
    /// The eigenvalues `λ = ω²`, ascending (may be negative).
    pub(crate) lambda: Vec<f64>,
    /// Mass-normalised shapes, column `k` for mode `k`, row `r` for
    /// `dofs[r]` (`φᵀMφ = 1`, `φ_kᵀMφ_l = 0`).
    pub(crate) shapes: DMatrix<f64>,
    /// The degree of freedom of each row of `shapes`.
    pub(crate) dofs: Vec<Dof>,
    /// Degrees of freedom dropped as empty rows of `K`: each is an exact
    /// zero mode, not in `omega`.
    pub(crate) dropped: Vec<Dof>,
    /// Returned modes with `|λ| ≤ ZERO_MODE_REL · max|λ|`.
    pub(crate) n_zero: usize,
    /// Returned modes with `λ < −ZERO_MODE_REL · max|λ|`.
    pub(crate) n_unstable: usize,
    /// The most negative `λ` if any is unstable.
    pub(crate) most_negative: Option<f64>,
    /// `ZERO_MODE_REL · max|λ|`: the `|λ|` below which a mode counts as a zero mode.
    zero_tolerance: f64,
    rows: Vec<usize>,
    mass: Vec<f64>,
    n_full: usize,
    n_grains: usize,
}

impl Modes {
    /// Number of returned modes.
    pub(crate) fn len(&self) -> usize {
        self.omega.len()
    }

    /// Whether no mode was returned.
    pub(crate) fn is_empty(&self) -> bool {
        self.omega.is_empty()
    }

    fn check(&self, k: usize) -> Result<(), ModesError> {
        if k < self.len() {
            Ok(())
        } else {
            Err(ModesError::Index {
                what: "mode",
                index: k,
                len: self.len(),
            })
        }
    }

    /// `|φ_g|²` over grain translations, per grain.
    fn grain_weights(&self, k: usize) -> Vec<f64> {
        let mut w = vec![0.0; self.n_grains];
        let col = self.shapes.column(k);
        for (d, x) in self.dofs.iter().zip(col.iter()) {
            if let (Body::Grain(g), true) = (d.body, d.component.is_translation()) {
                w[g] += x * x;
            }
        }
        w
    }

    /// `PR = (Σ_g |φ_g|²)² / (N Σ_g |φ_g|⁴)` over the translations of all `N`
    /// grains (rattlers included, with `φ_g = 0`), from the mass-normalised
    /// displacement shape. 1 for equal amplitude on all grains, `1/N` for
    /// one grain; 0 for a mode without grain translation.
    pub(crate) fn participation_ratio(&self, k: usize) -> Result<f64, ModesError> {
        self.check(k)?;
        let w = self.grain_weights(k);
        let s2: f64 = w.iter().sum();
        let s4: f64 = w.iter().map(|x| x * x).sum();
        if s4 == 0.0 {
            return Ok(0.0);
        }
        Ok(s2 * s2 / (self.n_grains as f64 * s4))
    }

    /// Share of the grains' translational `Σ φ²` in `z` (0 without grain
    /// translation).
    pub(crate) fn z_polarisation(&self, k: usize) -> Result<f64, ModesError> {
        self.check(k)?;
        let (mut z, mut all) = (0.0, 0.0);
        for (d, x) in self.dofs.iter().zip(self.shapes.column(k).iter()) {
            if matches!(d.body, Body::Grain(_)) && d.component.is_translation() {
                all += x * x;
                if d.component == Component::Uz {
                    z += x * x;
                }
            }
        }
        Ok(if all > 0.0 { z / all } else { 0.0 })
    }

    /// Share of the mode's `φᵀMφ` (kinetic energy) carried by the plate.
    pub(crate) fn plate_participation(&self, k: usize) -> Result<f64, ModesError> {
        self.check(k)?;
        let (mut plate, mut all) = (0.0, 0.0);
        for ((d, x), m) in self
            .dofs
            .iter()
            .zip(self.shapes.column(k).iter())
            .zip(&self.mass)
        {
            let e = m * x * x;
            all += e;
            if d.body == Body::Plate {
                plate += e;
            }
        }
        Ok(if all > 0.0 { plate / all } else { 0.0 })
    }

    /// Shape of mode `k` on all rows of the network (zero on dropped rows).
    pub(crate) fn full_shape(&self, k: usize) -> Result<Vec<f64>, ModesError> {
        self.check(k)?;
        let mut v = vec![0.0; self.n_full];
        for (&g, x) in self.rows.iter().zip(self.shapes.column(k).iter()) {
            v[g] = *x;
        }
        Ok(v)
    }

    /// `Γ_k = φ_kᵀ C φ_k / 2` and `ζ_k = Γ_k / ω_k` for the damping matrix
    /// `c` of the same network: the amplitude decay rate of mode `k` when
    /// the damping is light (first order in `C`, cross-mode coupling by `C`
    /// neglected).
    pub(crate) fn modal_damping(&self, k: usize, c: &Triplets) -> Result<ModalDamping, ModesError> {
        if c.dim() != self.n_full {
            return Err(ModesError::Length {
                what: "damping matrix",
                expected: self.n_full,
                got: c.dim(),
            });
        }
        let gamma = 0.5 * c.quad_form(&self.full_shape(k)?)?;
        let w = self.omega[k];
        Ok(ModalDamping {
            gamma,
            zeta: if w > 0.0 { Some(gamma / w) } else { None },
        })
    }

    /// Coefficients `c_k = φ_kᵀ M v` of a velocity (or displacement) field
    /// `v` given on all rows of the network. Since the returned modes are
    /// mass-orthonormal and complete on the kept rows, `Σ c_k² = vᵀMv`
    /// restricted to those rows (Parseval, no extra normalisation), so
    /// `c_k² / vᵀMv` is the share of the field's kinetic energy in mode `k`;
    /// the rest, [`Self::dropped_energy`], sits in the dropped rows.
    pub(crate) fn overlap(&self, v: &[f64]) -> Result<Vec<f64>, ModesError> {
        if v.len() != self.n_full {
            return Err(ModesError::Length {
                what: "velocity field",
                expected: self.n_full,
                got: v.len(),
            });
        }
        let mv: Vec<f64> = self
            .rows
            .iter()
            .zip(&self.mass)
            .map(|(&g, m)| m * v[g])
            .collect();
        Ok(self
            .shapes
            .column_iter()
            .map(|col| col.iter().zip(&mv).map(|(a, b)| a * b).sum())
            .collect())
    }

    /// `φ_kᵀ x` for every mode of a vector `x` given on all rows of the network (no mass
    /// weight: a force's or a row's projection, where [`Self::overlap`] is a velocity's).
    pub(crate) fn project(&self, x: &[f64]) -> Result<Vec<f64>, ModesError> {
        if x.len() != self.n_full {
            return Err(ModesError::Length {
                what: "vector",
                expected: self.n_full,
                got: x.len(),
            });
        }
        let kept: Vec<f64> = self.rows.iter().map(|&g| x[g]).collect();
        Ok(self
            .shapes
            .column_iter()
            .map(|col| col.iter().zip(&kept).map(|(a, b)| a * b).sum())
            .collect())
    }

    /// Whether mode `k` is a vibration: `λ` above the zero-mode threshold (neither a zero
    /// mode nor one made unstable by the prestress term).
    pub(crate) fn is_vibration(&self, k: usize) -> bool {
        self.lambda.get(k).is_some_and(|&l| l > self.zero_tolerance)
    }

    /// `vᵀMv` carried by the dropped rows (needs the network's masses).
    pub(crate) fn dropped_energy(&self, net: &Network, v: &[f64]) -> Result<f64, ModesError> {
        if v.len() != self.n_full || net.dofs() != self.n_full {
            return Err(ModesError::Length {
                what: "velocity field",
                expected: self.n_full,
                got: v.len(),
            });
        }
        let m = net.mass_diagonal();
        let total: f64 = v.iter().zip(&m).map(|(x, mi)| mi * x * x).sum();
        let kept: f64 = self
            .rows
            .iter()
            .zip(&self.mass)
            .map(|(&g, mi)| mi * v[g] * v[g])
            .sum();
        Ok(total - kept)
    }

    /// Density of states over `[0, omega_max]` in `bins` equal bins.
    pub(crate) fn vdos(&self, bins: usize, omega_max: f64) -> Result<Vdos, ModesError> {
        if bins == 0 {
            return Err(ModesError::Invalid("vdos needs at least one bin".into()));
        }
        positive("omega_max", omega_max)?;
        let width = omega_max / bins as f64;
        let mut counts = vec![0usize; bins];
        let mut above = 0;
        for &w in &self.omega {
            if w > omega_max {
                above += 1;
            } else {
                // ω ≥ 0 and finite here, so the cast is in range.
                let b = ((w / width) as usize).min(bins - 1);
                counts[b] += 1;
            }
        }
        let norm = if self.is_empty() {
            0.0
        } else {
            1.0 / (self.len() as f64 * width)
        };
        let density = counts.iter().map(|&c| c as f64 * norm).collect();
        Ok(Vdos {
            width,
            counts,
            density,
            above,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    const BIG: usize = 1 << 34;

    /// SplitMix64: a small deterministic generator for test data.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        /// Uniform in [0, 1).
        fn f(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.f()
        }
        fn unit_vector(&mut self) -> [f64; 3] {
            loop {
                let v = [
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                ];
                let l = dot(v, v).sqrt();
                if l > 0.1 && l <= 1.0 {
                    return [v[0] / l, v[1] / l, v[2] / l];
                }
            }
        }
    }

    fn link(i: usize, j: Other, n: [f64; 3], r: f64, r_i: f64, r_j: f64) -> ContactLink {
        ContactLink {
            i,
            j,
            n,
            r,
            r_i,
            r_j,
            f_n: 0.0,
            k_n: 1.0,
            k_t: 0.0,
            m_eff: 1.0,
            gamma_n: 0.0,
            gamma_t: 0.0,
            sliding: false,
        }
    }

    fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }
    fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    }
    fn scale(s: f64, a: [f64; 3]) -> [f64; 3] {
        [s * a[0], s * a[1], s * a[2]]
    }
    fn get3(q: &[f64], at: usize) -> [f64; 3] {
        [q[at], q[at + 1], q[at + 2]]
    }
    fn add_into(v: &mut [f64], at: usize, x: [f64; 3]) {
        for a in 0..3 {
            v[at + a] += x[a];
        }
    }

    /// Generalised force of one contact computed straight from the force
    /// law (not from K): the full nonlinear turn of the prestress `f_n n`
    /// and of the normal spring with the centre line, plus the linear
    /// tangential spring and the torques. Prestress baseline `f_n n`
    /// subtracted. Added into `out`.
    fn direct_force(net: &Network, c: &ContactLink, q: &[f64], out: &mut [f64]) {
        let n = c.n;
        let ui = get3(q, 6 * c.i);
        let ti = get3(q, 6 * c.i + 3);
        let (uj, tj, j_rows) = match c.j {
            Other::Grain(j) => (get3(q, 6 * j), get3(q, 6 * j + 3), Some((6 * j, true))),
            Other::Plate => {
                let p = 6 * net.n_grains();
                (get3(q, p), [0.0; 3], Some((p, false)))
            }
            Other::Fixed => ([0.0; 3], [0.0; 3], None),
        };
        let delta = add(
            sub(ui, uj),
            add(scale(c.r_i, cross(n, ti)), scale(c.r_j, cross(n, tj))),
        );
        let d_new = add(scale(c.r, n), sub(ui, uj));
        let r_new = dot(d_new, d_new).sqrt();
        let n_new = scale(1.0 / r_new, d_new);
        let f_normal = scale(c.f_n + c.k_n * (c.r - r_new), n_new);
        let k_t = if c.sliding { 0.0 } else { c.k_t };
        let u_t = sub(delta, scale(dot(n, delta), n));
        let f_t = scale(-k_t, u_t);
        let f_i = add(sub(f_normal, scale(c.f_n, n)), f_t);
        let tau_i = scale(-c.r_i, cross(n, f_t));
        let tau_j = scale(-c.r_j, cross(n, f_t));
        add_into(out, 6 * c.i, f_i);
        add_into(out, 6 * c.i + 3, tau_i);
        if let Some((at, rotates)) = j_rows {
            add_into(out, at, scale(-1.0, f_i));
            if rotates {
                add_into(out, at + 3, tau_j);
            }
        }
    }

    /// Dashpot generalised force straight from the force law.
    fn direct_damping_force(net: &Network, c: &ContactLink, v: &[f64], out: &mut [f64]) {
        let n = c.n;
        let vi = get3(v, 6 * c.i);
        let wi = get3(v, 6 * c.i + 3);
        let (vj, wj, j_rows) = match c.j {
            Other::Grain(j) => (get3(v, 6 * j), get3(v, 6 * j + 3), Some((6 * j, true))),
            Other::Plate => {
                let p = 6 * net.n_grains();
                (get3(v, p), [0.0; 3], Some((p, false)))
            }
            Other::Fixed => ([0.0; 3], [0.0; 3], None),
        };
        let vrel = add(
            sub(vi, vj),
            add(scale(c.r_i, cross(n, wi)), scale(c.r_j, cross(n, wj))),
        );
        let vn = dot(n, vrel);
        let vt = sub(vrel, scale(vn, n));
        let g_t = if c.sliding { 0.0 } else { c.gamma_t };
        let f_n = scale(-c.m_eff * c.gamma_n * vn, n);
        let f_t = scale(-c.m_eff * g_t, vt);
        let f_i = add(f_n, f_t);
        add_into(out, 6 * c.i, f_i);
        add_into(out, 6 * c.i + 3, scale(-c.r_i, cross(n, f_t)));
        if let Some((at, rotates)) = j_rows {
            add_into(out, at, scale(-1.0, f_i));
            if rotates {
                add_into(out, at + 3, scale(-c.r_j, cross(n, f_t)));
            }
        }
    }

    fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0, |m, x| m.max(x.abs()))
    }

    fn random_contact(rng: &mut Rng, i: usize, j: Other, sliding: bool) -> ContactLink {
        let r_i = rng.range(0.4, 0.6);
        let r_j = rng.range(0.4, 0.6);
        let k_n = rng.range(0.5, 2.0);
        let r = (r_i + r_j) * rng.range(0.8, 0.95);
        ContactLink {
            i,
            j,
            n: rng.unit_vector(),
            r,
            r_i,
            r_j,
            // Prestress large on purpose (f_n / r comparable to k_n) so a
            // wrong geometric term shows far above the tolerance.
            f_n: k_n * (r_i + r_j - r),
            k_n,
            k_t: rng.range(0.2, 1.0),
            m_eff: rng.range(0.3, 0.8),
            gamma_n: rng.range(0.1, 1.0),
            gamma_t: rng.range(0.1, 1.0),
            sliding,
        }
    }

    /// Checks −K q and −C v of `net` against the force law: returns the
    /// worst relative misfit of K and of C.
    fn generalised_force_misfit(net: &Network, rng: &mut Rng) -> (f64, f64) {
        let n = net.dofs();
        // q ~ 1e-7: the linearisation error is O(|q|²/r) ~ 1e-14 against a
        // linear force O(|q|) ~ 1e-7, i.e. ~1e-7 relative.
        let q: Vec<f64> = (0..n).map(|_| 1e-7 * rng.range(-1.0, 1.0)).collect();
        let v: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
        let mut direct = vec![0.0; n];
        let mut direct_c = vec![0.0; n];
        for c in net.contacts() {
            direct_force(net, c, &q, &mut direct);
            direct_damping_force(net, c, &v, &mut direct_c);
        }
        // Face and drive springs, straight from their definitions.
        for s in &net.face_springs {
            let g = 6 * s.grain + 2;
            let stretch = q[g] - if s.to_plate { q[net.plate_row(2)] } else { 0.0 };
            direct[g] -= s.k * stretch;
            if s.to_plate {
                direct[net.plate_row(2)] += s.k * stretch;
            }
        }
        if net.plate_mass().is_some() {
            direct[net.plate_row(0)] -= net.drive_k * q[net.plate_row(0)];
        }
        let kq = net.stiffness().mul_vec(&q).expect("length");
        let cv = net.damping().mul_vec(&v).expect("length");
        let dk: Vec<f64> = kq.iter().zip(&direct).map(|(a, b)| -a - b).collect();
        let dc: Vec<f64> = cv.iter().zip(&direct_c).map(|(a, b)| -a - b).collect();
        (
            max_abs(&dk) / max_abs(&direct),
            max_abs(&dc) / max_abs(&direct_c),
        )
    }

    fn solvers() -> [Solver; 2] {
        [Solver::Nalgebra, Solver::Faer]
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs())
    }

    /// Test 1. Two free spheres, contact along z, f_n = 0. Rows: 12; the two
    /// θ_z do not enter Δ (z × θ has no θ_z) and are dropped. In the x–θ_y
    /// plane Δ_x = u_0x − u_1x − R_0 θ_0y − R_1 θ_1y, K = k_t b bᵀ of rank
    /// one, so its only nonzero λ is k_t bᵀM⁻¹b = k_t (1/m_0 + 1/m_1 +
    /// R_0²/I_0 + R_1²/I_1) = 3.5 k_t / μ with I = 0.4 m R², μ the reduced
    /// mass; the same in y. Normal: λ = k_n / μ. Zero modes: 10 kept − 3 = 7
    /// (3 rigid translations, 2 rigid rotations about x, y, 2 rolling).
    /// Tolerance 1e-12: a 10 × 10 backward-stable solve errs by ~1e-15 λ_max
    /// and all nonzero λ are O(λ_max).
    #[test]
    fn two_free_spheres() {
        let (m0, m1, r0, r1) = (1.2, 0.8, 0.55, 0.45);
        let (k_n, k_t) = (1.7, 0.9);
        let mu = m0 * m1 / (m0 + m1);
        for solver in solvers() {
            let mut net = Network::new(vec![m0, m1], vec![r0, r1], None).expect("net");
            let mut c = link(0, Other::Grain(1), [0.0, 0.0, 1.0], r0 + r1, r0, r1);
            c.k_n = k_n;
            c.k_t = k_t;
            c.m_eff = mu;
            net.add_contact(c).expect("contact");
            let modes = normal_modes(&net, solver, BIG).expect("modes");
            assert_eq!(modes.dropped.len(), 2);
            assert!(modes.dropped.iter().all(|d| d.component == Component::Rz));
            assert_eq!(modes.len(), 10);
            assert_eq!(modes.n_zero, 7);
            assert_eq!(modes.n_unstable, 0);
            let nonzero: Vec<f64> = modes.lambda[7..].to_vec();
            let mut want = [k_n / mu, 3.5 * k_t / mu, 3.5 * k_t / mu];
            want.sort_by(f64::total_cmp);
            for (g, w) in nonzero.iter().zip(want) {
                assert!(close(*g, w, 1e-12), "{solver}: {g} vs {w}");
            }
            // The normal mode is pure z, the tangential pair has no z.
            let k_normal = 7 + want.iter().position(|&w| w == k_n / mu).expect("normal");
            assert!(close(
                modes.z_polarisation(k_normal).expect("k"),
                1.0,
                1e-12
            ));
        }
    }

    /// Test 2. One sphere on the fixed wall, normal z. θ_z dropped; normal
    /// λ = k_n / m; in x: Δ_x = u_x − R θ_y, rank one, λ = k_t (1/m + R²/I)
    /// = 3.5 k_t / m plus one zero (rolling), same in y. Tolerance as test 1.
    #[test]
    fn sphere_on_wall() {
        let (m, r, k_n, k_t) = (1.3, 0.5, 2.0, 0.8);
        for solver in solvers() {
            let mut net = Network::new(vec![m], vec![r], None).expect("net");
            let mut c = link(0, Other::Fixed, [0.0, 0.0, 1.0], 2.0 * r, r, r);
            c.k_n = k_n;
            c.k_t = k_t;
            net.add_contact(c).expect("contact");
            let modes = normal_modes(&net, solver, BIG).expect("modes");
            assert_eq!(modes.dropped.len(), 1);
            assert_eq!(modes.len(), 5);
            assert_eq!(modes.n_zero, 2);
            let mut want = [k_n / m, 3.5 * k_t / m, 3.5 * k_t / m];
            want.sort_by(f64::total_cmp);
            for (g, w) in modes.lambda[2..].iter().zip(want) {
                assert!(close(*g, w, 1e-12), "{solver}: {g} vs {w}");
            }
            // Rolling: u_x = R θ_y, so the zero modes have ω below 1e-6.
            assert!(modes.omega[..2].iter().all(|&w| w < 1e-6));
        }
    }

    fn chain(n: usize, m: f64, k: f64) -> Network {
        let mut net = Network::new(vec![m; n], vec![0.5; n], None).expect("net");
        let mut c = link(0, Other::Fixed, [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
        c.k_n = k;
        net.add_contact(c).expect("wall");
        for g in 1..n {
            let mut c = link(g, Other::Grain(g - 1), [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
            c.k_n = k;
            net.add_contact(c).expect("bond");
        }
        net
    }

    /// Test 3. Fixed–free chain of N = 10 along z, k_t = 0, f_n = 0: only
    /// the 10 u_z survive; ω_n = 2 sqrt(k/m) sin((2n−1)π / (2(2N+1))).
    /// Tolerance 1e-9 relative on ω: the smallest λ is 4 sin²(π/42) ≈ 0.022
    /// of scale, the solver's absolute error ~1e-15 · 4 k/m, so ω_1 is good
    /// to ~1e-13; 1e-9 leaves margin while any wrong boundary condition
    /// (free–free, fixed–fixed) moves ω_1 by > 10 %.
    #[test]
    fn fixed_free_chain() {
        let (n, m, k) = (10usize, 1.3, 0.7);
        let net = chain(n, m, k);
        for solver in solvers() {
            let modes = normal_modes(&net, solver, BIG).expect("modes");
            assert_eq!(modes.len(), n);
            assert_eq!(modes.dropped.len(), 5 * n);
            assert!(modes.dofs.iter().all(|d| d.component == Component::Uz));
            for (idx, w) in modes.omega.iter().enumerate() {
                let j = (idx + 1) as f64;
                let want = 2.0
                    * (k / m).sqrt()
                    * ((2.0 * j - 1.0) * std::f64::consts::PI / (2.0 * (2.0 * n as f64 + 1.0)))
                        .sin();
                assert!(close(*w, want, 1e-9), "{solver} mode {idx}: {w} vs {want}");
            }
        }
    }

    /// Test 4. Simple cubic periodic lattice, L = 6, a = 1, normal springs
    /// only. A bond along α couples only u_α, so u_x lives on 36 rings of 6
    /// along x: ω(q) = 2 sqrt(k/m)|sin(q a / 2)|, q = 2πκ/L. Longitudinal
    /// along x: the plane wave u_x = cos(q x), sin(q x) is an exact
    /// eigenvector (checked by residual, 1e-12 of k/m: a sum of six O(1)
    /// terms per row). Transverse along x (u_y varying with x) has ω = 0.
    /// Full spectrum: per κ ∈ {0, ±1, ±2, 3} the 3 components × 36 rings,
    /// so multiplicities 108, 216, 216, 108 at ω = 0, 1, √3, 2 sqrt(k/m).
    /// Nonzero ω checked to 1e-9 relative; the zero branch on λ (|λ| ≤
    /// 1e-12 λ_max), since ω = sqrt(λ) turns solver noise ~1e-15 λ_max into
    /// ~3e-8 in ω.
    #[test]
    fn periodic_cubic_lattice() {
        let (l, m, k) = (6usize, 1.0, 1.0);
        let idx = |x: usize, y: usize, z: usize| x + l * (y + l * z);
        let n = l * l * l;
        let mut net = Network::new(vec![m; n], vec![0.5; n], None).expect("net");
        let pos = |g: usize| [(g % l) as f64, ((g / l) % l) as f64, (g / (l * l)) as f64];
        let minimum_image = |d: f64| d - l as f64 * (d / l as f64).round();
        for z in 0..l {
            for y in 0..l {
                for x in 0..l {
                    let i = idx(x, y, z);
                    for j in [
                        idx((x + 1) % l, y, z),
                        idx(x, (y + 1) % l, z),
                        idx(x, y, (z + 1) % l),
                    ] {
                        let d = sub(pos(i), pos(j));
                        let d = [
                            minimum_image(d[0]),
                            minimum_image(d[1]),
                            minimum_image(d[2]),
                        ];
                        let r = dot(d, d).sqrt();
                        let mut c = link(i, Other::Grain(j), scale(1.0 / r, d), r, 0.5, 0.5);
                        c.k_n = k;
                        net.add_contact(c).expect("bond");
                    }
                }
            }
        }
        let kmat = net.stiffness();
        let mass = net.mass_diagonal();
        let nd = net.dofs();
        for kappa in 0..l {
            let q = 2.0 * std::f64::consts::PI * kappa as f64 / l as f64;
            let lam = 4.0 * k / m * (q / 2.0).sin().powi(2);
            for phase in [0.0, std::f64::consts::FRAC_PI_2] {
                let mut long = vec![0.0; nd];
                let mut trans = vec![0.0; nd];
                for g in 0..n {
                    let x = pos(g)[0];
                    long[6 * g] = (q * x + phase).cos();
                    trans[6 * g + 1] = (q * x + phase).cos();
                }
                let kl = kmat.mul_vec(&long).expect("len");
                let res: Vec<f64> = (0..nd).map(|r| kl[r] - lam * mass[r] * long[r]).collect();
                assert!(
                    max_abs(&res) < 1e-12,
                    "κ = {kappa}: residual {}",
                    max_abs(&res)
                );
                let kt = kmat.mul_vec(&trans).expect("len");
                assert!(max_abs(&kt) < 1e-12);
            }
        }
        let modes = normal_modes(&net, Solver::Faer, BIG).expect("modes");
        assert_eq!(modes.len(), 3 * n);
        let lam_max = 4.0 * k / m;
        let want = [1.0, 3.0f64.sqrt(), 2.0].map(|x| x * (k / m).sqrt());
        let mut counts = [0usize; 4];
        for (&lam, &w) in modes.lambda.iter().zip(&modes.omega) {
            if lam.abs() <= 1e-12 * lam_max {
                counts[0] += 1;
            } else if let Some(b) = want.iter().position(|&x| close(w, x, 1e-9)) {
                counts[b + 1] += 1;
            } else {
                panic!("ω = {w} is not on the branch");
            }
        }
        assert_eq!(counts, [108, 216, 216, 108]);
    }

    /// Test 5. Sphere on the fixed wall, normal spring and dashpot only: a
    /// 1-DOF oscillator m z̈ + c ż + k z = 0 with c = m_eff γ_n, whose
    /// under-damped roots −c/(2m) ± i sqrt(k/m − (c/2m)²) decay at c/(2m).
    /// With φ = 1/sqrt(m), Γ = φ c φ / 2 must equal it, and ζ = c /
    /// (2 sqrt(k m)). m_eff ≠ m on purpose. Tolerance 1e-12: one product.
    #[test]
    fn single_contact_damping() {
        let (m, k_n, m_eff, gamma_n) = (1.7, 2.3, 0.6, 0.4);
        let mut net = Network::new(vec![m], vec![0.5], None).expect("net");
        let mut c = link(0, Other::Fixed, [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
        c.k_n = k_n;
        c.m_eff = m_eff;
        c.gamma_n = gamma_n;
        c.gamma_t = 0.9; // k_t = 0, so x, y are dropped whatever γ_t is
        net.add_contact(c).expect("contact");
        let modes = normal_modes(&net, Solver::Nalgebra, BIG).expect("modes");
        assert_eq!(modes.len(), 1);
        let d = modes.modal_damping(0, &net.damping()).expect("damping");
        let cc = m_eff * gamma_n;
        let want_gamma = cc / (2.0 * m);
        assert!(
            close(d.gamma, want_gamma, 1e-12),
            "{} vs {want_gamma}",
            d.gamma
        );
        assert!(close(d.gamma, gamma_n / 2.0 * m_eff / m, 1e-12));
        let zeta = d.zeta.expect("ω > 0");
        assert!(close(zeta, cc / (2.0 * (k_n * m).sqrt()), 1e-12));
        assert!(close(modes.omega[0], (k_n / m).sqrt(), 1e-12));
    }

    /// Test 5b. Stiffness-proportional damping, m_eff γ_n = α k_n on every
    /// bond of the chain: C = α K, so Γ_k = α ω_k² / 2 exactly for every
    /// mode. Tolerance 1e-10 relative: Γ_k is a quadratic form over ~30
    /// entries of O(1) shape values.
    #[test]
    fn proportional_damping() {
        let (n, m, k, alpha) = (10usize, 1.0, 1.0, 0.05);
        let mut net = Network::new(vec![m; n], vec![0.5; n], None).expect("net");
        for g in 0..n {
            let j = if g == 0 {
                Other::Fixed
            } else {
                Other::Grain(g - 1)
            };
            let mut c = link(g, j, [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
            c.k_n = k;
            c.m_eff = 0.5;
            c.gamma_n = alpha * k / 0.5;
            net.add_contact(c).expect("bond");
        }
        let modes = normal_modes(&net, Solver::Faer, BIG).expect("modes");
        let cmat = net.damping();
        for kk in 0..modes.len() {
            let d = modes.modal_damping(kk, &cmat).expect("damping");
            let want = alpha * modes.lambda[kk] / 2.0;
            assert!(
                close(d.gamma, want, 1e-10),
                "mode {kk}: {} vs {want}",
                d.gamma
            );
        }
    }

    /// Random packing-like network: grains uniform in a box, each bonded to
    /// its `nearest` closest neighbours, then the shortest remaining pairs
    /// up to `target` contacts; grains near z = 0 touch the wall, near the
    /// top the plate (if any).
    fn random_network(
        rng: &mut Rng,
        n: usize,
        size: [f64; 3],
        target: usize,
        nearest: usize,
        plate: bool,
    ) -> Network {
        let pos: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                [
                    rng.range(0.0, size[0]),
                    rng.range(0.0, size[1]),
                    rng.range(0.0, size[2]),
                ]
            })
            .collect();
        let radii: Vec<f64> = (0..n).map(|_| rng.range(0.45, 0.55)).collect();
        let masses: Vec<f64> = radii.iter().map(|r| (2.0 * r).powi(3)).collect();
        let mut net =
            Network::new(masses.clone(), radii.clone(), plate.then_some(5.0)).expect("net");
        let cutoff2 = 2.0f64 * 2.0;
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let d = sub(pos[i], pos[j]);
                let d2 = dot(d, d);
                if d2 < cutoff2 {
                    pairs.push((d2, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut chosen = std::collections::BTreeSet::new();
        let mut per: Vec<Vec<(f64, usize)>> = vec![Vec::new(); n];
        for &(d2, i, j) in &pairs {
            per[i].push((d2, j));
            per[j].push((d2, i));
        }
        for (i, list) in per.iter().enumerate() {
            for &(_, j) in list.iter().take(nearest) {
                chosen.insert((i.min(j), i.max(j)));
            }
        }
        for &(_, i, j) in &pairs {
            if chosen.len() >= target {
                break;
            }
            chosen.insert((i, j));
        }
        let mut contact =
            |net: &mut Network, i: usize, j: Other, d: [f64; 3], r_j: f64, m_j: f64| {
                let r = dot(d, d).sqrt();
                let k_n = rng.range(0.8, 1.2);
                let c = ContactLink {
                    i,
                    j,
                    n: scale(1.0 / r, d),
                    r,
                    r_i: radii[i],
                    r_j,
                    f_n: k_n * rng.range(0.0, 0.02),
                    k_n,
                    k_t: k_n * rng.range(0.2, 0.3),
                    m_eff: masses[i] * m_j / (masses[i] + m_j),
                    gamma_n: rng.range(0.0, 0.5),
                    gamma_t: rng.range(0.0, 0.5),
                    sliding: rng.f() < 0.1,
                };
                net.add_contact(c).expect("contact");
            };
        for &(i, j) in &chosen {
            contact(
                &mut net,
                i,
                Other::Grain(j),
                sub(pos[i], pos[j]),
                radii[j],
                masses[j],
            );
        }
        for i in 0..n {
            if pos[i][2] < 0.6 {
                contact(
                    &mut net,
                    i,
                    Other::Fixed,
                    [0.0, 0.0, pos[i][2] + 0.5],
                    0.5,
                    masses[i],
                );
            }
            if plate && pos[i][2] > size[2] - 0.6 {
                let d = [0.0, 0.0, pos[i][2] - size[2] - 0.5];
                contact(&mut net, i, Other::Plate, d, 0.5, masses[i]);
            }
        }
        net
    }

    /// Test 6a. −K q and −C v against the force law on single random
    /// contacts of each kind, sliding and not. The linearisation error is
    /// ~1e-7 relative (see `generalised_force_misfit`); 1e-5 leaves margin
    /// while a wrong sign or a missing prestress term (f_n / r ~ 0.1–0.2
    /// k_n here) misfits by O(0.1). The C check is exact algebra: 1e-12.
    #[test]
    fn generalised_force_single_contact() {
        let mut rng = Rng(7);
        for sliding in [false, true] {
            for kind in 0..3 {
                let (j, n_grains, plate) = match kind {
                    0 => (Other::Grain(1), 2, None),
                    1 => (Other::Plate, 1, Some(3.0)),
                    _ => (Other::Fixed, 1, None),
                };
                let mut net = Network::new(
                    vec![1.1, 0.9][..n_grains].to_vec(),
                    vec![0.5, 0.45][..n_grains].to_vec(),
                    plate,
                )
                .expect("net");
                net.add_contact(random_contact(&mut rng, 0, j, sliding))
                    .expect("contact");
                let (ek, ec) = generalised_force_misfit(&net, &mut rng);
                assert!(ek < 1e-5, "kind {kind} sliding {sliding}: K misfit {ek}");
                assert!(ec < 1e-12, "kind {kind} sliding {sliding}: C misfit {ec}");
                // Leaving the prestress term out must be seen: it is not
                // a small effect here.
                let mut bare = net.clone();
                bare.contacts[0].f_n = 0.0;
                let kq_full = net.stiffness().to_dense();
                let kq_bare = bare.stiffness().to_dense();
                let diff = (&kq_full - &kq_bare).amax();
                assert!(
                    diff > 0.05 * kq_full.amax(),
                    "prestress term too small to test"
                );
            }
        }
    }

    /// Test 6b. Random network of 30 grains with plate, prestress, sliding
    /// contacts, face and drive springs: K and C symmetric to 1e-12 of
    /// their largest entry, and the generalised-force check on the whole
    /// network (tolerances as in 6a).
    #[test]
    fn random_network_symmetry_and_forces() {
        let mut rng = Rng(11);
        let mut net = random_network(&mut rng, 30, [3.0, 3.0, 3.0], 80, 2, true);
        net.add_face_spring(3, true, 0.3).expect("face");
        net.add_face_spring(5, false, 0.2).expect("face");
        net.add_drive_spring(0.1).expect("drive");
        for (name, t) in [("K", net.stiffness()), ("C", net.damping())] {
            let d = t.to_dense();
            let asym = (&d - d.transpose()).amax();
            assert!(asym <= 1e-12 * d.amax(), "{name} asymmetry {asym}");
            assert!(d.amax() > 0.0);
        }
        let (ek, ec) = generalised_force_misfit(&net, &mut rng);
        assert!(ek < 1e-5, "K misfit {ek}");
        assert!(ec < 1e-12, "C misfit {ec}");
    }

    fn residual(net: &Network, modes: &Modes) -> f64 {
        let k = net.stiffness();
        let m = net.mass_diagonal();
        let mut worst = 0.0_f64;
        for kk in 0..modes.len() {
            let phi = modes.full_shape(kk).expect("k");
            let kphi = k.mul_vec(&phi).expect("len");
            for r in 0..phi.len() {
                worst = worst.max((kphi[r] - modes.lambda[kk] * m[r] * phi[r]).abs());
            }
        }
        worst
    }

    /// Test 7. nalgebra and faer on a random 300-DOF network (50 grains,
    /// each with its 3 nearest neighbours and k_t > 0, so no row drops
    /// unless a contact slides). Eigenvalues agree to 1e-8 of max|λ|: both
    /// are backward stable with errors ~n ε ‖A‖ ≈ 1e-13 ‖A‖, so 1e-8 only
    /// fails on a real disagreement (wrong matrix, wrong sort). Eigenvectors
    /// are not compared (degenerate zero modes mix freely); instead each
    /// solver's residual ‖Kφ − λMφ‖_∞ ≤ 1e-9 λ_max and ΦᵀMΦ = I to 1e-10.
    #[test]
    fn solvers_agree() {
        let mut rng = Rng(3);
        let net = random_network(&mut rng, 50, [4.0, 4.0, 3.0], 160, 3, false);
        let a = normal_modes(&net, Solver::Nalgebra, BIG).expect("nalgebra");
        let b = normal_modes_threads(&net, Solver::Faer, BIG, Some(2)).expect("faer");
        assert!(a.len() >= 290, "only {} rows kept", a.len());
        assert_eq!(a.len(), b.len());
        let scale = a.lambda.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (x, y) in a.lambda.iter().zip(&b.lambda) {
            assert!((x - y).abs() <= 1e-8 * scale, "{x} vs {y}");
        }
        for modes in [&a, &b] {
            assert!(residual(&net, modes) <= 1e-9 * scale);
            let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(modes.mass.clone()));
            let gram = modes.shapes.transpose() * m * &modes.shapes;
            let err = (gram - DMatrix::identity(modes.len(), modes.len())).amax();
            assert!(err < 1e-10, "M-orthonormality {err}");
        }
    }

    /// Shift-and-invert against the dense solve, on the random 300-DOF network of test 7: the
    /// 12 modes nearest ω = 1.1 × the median mode are the dense spectrum's 12 nearest, to
    /// 1e-8 of max|λ| (both backward stable, errors ~1e-13 ‖A‖; a wrong shift, sort or
    /// back-transformation moves them by O(1) of the spacing), with residual
    /// ‖Kφ − λMφ‖_∞ ≤ 1e-9 λ_max and M-orthonormal shapes. Bad input is refused.
    #[test]
    fn shift_invert_finds_the_dense_modes_nearest_the_shift() {
        let mut rng = Rng(3);
        let net = random_network(&mut rng, 50, [4.0, 4.0, 3.0], 160, 3, false);
        let dense = normal_modes(&net, Solver::Faer, BIG).expect("dense");
        let near = 1.1 * dense.omega[dense.len() / 2];
        let count = 12;
        let sparse = modes_near(&net, near, count, BIG).expect("sparse");
        assert_eq!(sparse.len(), count);
        let mut nearest: Vec<f64> = dense.lambda.clone();
        nearest.sort_by(|a, b| (a - near * near).abs().total_cmp(&(b - near * near).abs()));
        let mut want: Vec<f64> = nearest[..count].to_vec();
        want.sort_by(f64::total_cmp);
        let scale = dense.lambda.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (x, y) in sparse.lambda.iter().zip(&want) {
            assert!((x - y).abs() <= 1e-8 * scale, "{x} vs {y}");
        }
        assert!(residual(&net, &sparse) <= 1e-9 * scale);
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(sparse.mass.clone()));
        let gram = sparse.shapes.transpose() * m * &sparse.shapes;
        let err = (gram - DMatrix::identity(count, count)).amax();
        assert!(err < 1e-8, "M-orthonormality {err}");
        for (w, k) in [(0.0, 3), (f64::NAN, 3), (1.0, 0), (1.0, MAX_MODES_NEAR + 1)] {
            assert!(matches!(
                modes_near(&net, w, k, BIG),
                Err(ModesError::Invalid(_))
            ));
        }
        // a budget below the factor's size is refused before anything is computed
        assert!(matches!(
            modes_near(&net, near, count, 1000),
            Err(ModesError::TooLarge { .. })
        ));
    }

    /// Test 8. Budget refusal: the exact estimate passes, one byte less is
    /// refused with an error naming the DOFs and the bytes.
    #[test]
    fn budget_refusal() {
        let net = chain(10, 1.0, 1.0);
        for solver in solvers() {
            let need = dense_bytes(10, solver, Some(1));
            assert!(need >= 2 * 8 * 100);
            assert!(normal_modes_threads(&net, solver, need, Some(1)).is_ok());
            let err = normal_modes_threads(&net, solver, need - 1, Some(1)).expect_err("refuse");
            assert_eq!(
                err,
                ModesError::TooLarge {
                    dofs: 10,
                    bytes: need,
                    budget: need - 1
                }
            );
            let msg = err.to_string();
            assert!(
                msg.contains("10 DOFs") && msg.contains(&need.to_string()),
                "{msg}"
            );
            let tiny = normal_modes(&net, solver, 100).expect_err("refuse");
            assert!(matches!(tiny, ModesError::TooLarge { dofs: 10, .. }));
        }
    }

    /// A grain between the wall (spring k_w) and the plate (contact k_c and
    /// a face spring k_f to the plate), normal only; a drive spring on the
    /// plate. z: K = [[k_w + k_p, −k_p], [−k_p, k_p]], k_p = k_c + k_f, M =
    /// diag(m, M); λ from m M λ² − (m k_p + M (k_w + k_p)) λ + k_w k_p = 0,
    /// shape φ_p / φ_g = (k_w + k_p − λ m) / k_p, so the plate share of φᵀMφ
    /// is M ρ² / (m + M ρ²). Plate x: λ = k_d / M alone (grain x dropped).
    /// Tolerance 1e-12 (2 × 2 algebra).
    #[test]
    fn plate_participation_and_springs() {
        let (m, mp, k_w, k_c, k_f, k_d) = (1.0, 4.0, 1.5, 0.8, 0.4, 0.3);
        let mut net = Network::new(vec![m], vec![0.5], Some(mp)).expect("net");
        let mut c = link(0, Other::Fixed, [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
        c.k_n = k_w;
        net.add_contact(c).expect("wall");
        let mut c = link(0, Other::Plate, [0.0, 0.0, -1.0], 1.0, 0.5, 0.5);
        c.k_n = k_c;
        net.add_contact(c).expect("plate");
        net.add_face_spring(0, true, k_f).expect("face");
        net.add_drive_spring(k_d).expect("drive");
        let modes = normal_modes(&net, Solver::Nalgebra, BIG).expect("modes");
        assert_eq!(modes.len(), 3);
        let k_p = k_c + k_f;
        let (a, b, cc) = (m * mp, -(m * k_p + mp * (k_w + k_p)), k_w * k_p);
        let disc = (b * b - 4.0 * a * cc).sqrt();
        let roots = [(-b - disc) / (2.0 * a), (-b + disc) / (2.0 * a)];
        let mut seen = 0;
        for kk in 0..3 {
            let lam = modes.lambda[kk];
            if close(lam, k_d / mp, 1e-12) {
                assert!(close(modes.plate_participation(kk).expect("k"), 1.0, 1e-12));
                assert_eq!(modes.participation_ratio(kk).expect("k"), 0.0);
                seen += 1;
                continue;
            }
            let root = roots
                .iter()
                .find(|&&x| close(lam, x, 1e-12))
                .expect("λ is a root");
            let rho = (k_w + k_p - root * m) / k_p;
            let share = mp * rho * rho / (m + mp * rho * rho);
            let got = modes.plate_participation(kk).expect("k");
            assert!(close(got, share, 1e-12), "{got} vs {share}");
            assert!(close(modes.participation_ratio(kk).expect("k"), 1.0, 1e-12));
            seen += 1;
        }
        assert_eq!(seen, 3);
        assert!(matches!(
            modes.plate_participation(3),
            Err(ModesError::Index { .. })
        ));
    }

    /// Overlap and VDOS on the chain: a field made of one mode gives c = a e_k;
    /// a random field on the kept rows gives Σ c_k² = vᵀMv (Parseval, to
    /// 1e-12 relative: sums of 10 terms); energy on dropped rows is reported
    /// apart. The VDOS counts add up to the modes, density integrates to 1.
    /// PR: ten independent grains on the wall with distinct k_n give modes
    /// each on one grain, PR = 1/N exactly (1e-12); the chain's extended
    /// modes have PR well above that and at most 1.
    #[test]
    fn overlap_vdos_pr() {
        let net = chain(10, 1.0, 1.0);
        let modes = normal_modes(&net, Solver::Faer, BIG).expect("modes");
        let mut v = modes.full_shape(3).expect("k");
        for x in &mut v {
            *x *= 2.5;
        }
        let c = modes.overlap(&v).expect("len");
        for (k, ck) in c.iter().enumerate() {
            let want = if k == 3 { 2.5 } else { 0.0 };
            assert!((ck - want).abs() < 1e-12, "c_{k} = {ck}");
        }
        let mut rng = Rng(5);
        let mass = net.mass_diagonal();
        let mut v: Vec<f64> = vec![0.0; net.dofs()];
        for g in 0..10 {
            v[6 * g + 2] = rng.range(-1.0, 1.0);
        }
        let energy: f64 = v.iter().zip(&mass).map(|(x, m)| m * x * x).sum();
        let c = modes.overlap(&v).expect("len");
        let sum: f64 = c.iter().map(|x| x * x).sum();
        assert!(close(sum, energy, 1e-12), "{sum} vs {energy}");
        v[0] = 1.0; // u_x of grain 0: a dropped row
        assert!(close(
            modes.dropped_energy(&net, &v).expect("len"),
            1.0,
            1e-12
        ));
        assert!(modes.overlap(&v[1..]).is_err());
        let vd = modes.vdos(4, 2.0).expect("vdos");
        assert_eq!(vd.counts.iter().sum::<usize>() + vd.above, 10);
        assert_eq!(vd.above, 0);
        let integral: f64 = vd.density.iter().map(|d| d * vd.width).sum();
        assert!(close(integral, 1.0, 1e-12));
        assert!(modes.vdos(0, 1.0).is_err());
        let mut lone = Network::new(vec![1.0; 10], vec![0.5; 10], None).expect("net");
        for g in 0..10 {
            let mut c = link(g, Other::Fixed, [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
            c.k_n = 1.0 + g as f64;
            lone.add_contact(c).expect("wall");
        }
        let local = normal_modes(&lone, Solver::Nalgebra, BIG).expect("modes");
        for k in 0..local.len() {
            assert!(close(local.participation_ratio(k).expect("k"), 0.1, 1e-12));
        }
        for k in 0..modes.len() {
            let pr = modes.participation_ratio(k).expect("k");
            assert!(pr > 0.1 && pr <= 1.0, "PR {pr}");
            assert!(close(modes.z_polarisation(k).expect("k"), 1.0, 1e-12));
        }
    }

    #[test]
    fn input_errors() {
        assert!(Network::new(vec![1.0], vec![], None).is_err());
        assert!(Network::new(vec![-1.0], vec![0.5], None).is_err());
        let mut net = Network::new(vec![1.0, 1.0], vec![0.5, 0.5], None).expect("net");
        let good = link(0, Other::Grain(1), [0.0, 0.0, 1.0], 1.0, 0.5, 0.5);
        assert_eq!(
            net.add_contact(ContactLink {
                j: Other::Plate,
                ..good
            }),
            Err(ModesError::NoPlate)
        );
        assert!(net.add_contact(ContactLink { i: 5, ..good }).is_err());
        assert!(net
            .add_contact(ContactLink {
                j: Other::Grain(0),
                ..good
            })
            .is_err());
        assert!(net
            .add_contact(ContactLink {
                n: [0.0, 0.0, 2.0],
                ..good
            })
            .is_err());
        assert!(net.add_contact(ContactLink { f_n: -1.0, ..good }).is_err());
        assert!(net
            .add_contact(ContactLink {
                r: f64::NAN,
                ..good
            })
            .is_err());
        assert!(net.add_face_spring(0, true, 1.0).is_err());
        assert!(net.add_drive_spring(1.0).is_err());
        for solver in solvers() {
            let empty = normal_modes(&net, solver, BIG).expect("no contacts");
            assert!(empty.is_empty());
            assert_eq!(empty.dropped.len(), 12);
        }
        assert!(net.add_contact(good).is_ok());
        let modes = normal_modes(&net, Solver::Faer, BIG).expect("modes");
        assert!(modes.participation_ratio(99).is_err());
    }

    /// Prestress can make the network unstable; the count and the most
    /// negative λ are reported and ω is clipped to 0. Two grains, one
    /// contact along z with k_t = 0: x relative motion has λ = −(f_n/r)/μ.
    #[test]
    fn unstable_prestress_reported() {
        let mut net = Network::new(vec![1.0, 1.0], vec![0.5, 0.5], None).expect("net");
        let mut c = link(0, Other::Grain(1), [0.0, 0.0, 1.0], 0.9, 0.5, 0.5);
        c.f_n = 0.09;
        net.add_contact(c).expect("contact");
        let modes = normal_modes(&net, Solver::Nalgebra, BIG).expect("modes");
        // Rows: u_x, u_y, u_z of both grains (rotations dropped).
        assert_eq!(modes.len(), 6);
        assert_eq!(modes.n_unstable, 2);
        let want = -(0.09 / 0.9) / 0.5;
        assert!(close(modes.most_negative.expect("unstable"), want, 1e-12));
        assert_eq!(modes.omega[0], 0.0);
    }

    /// Process CPU seconds (user + system) from /proc/self/stat, assuming
    /// the usual 100 ticks per second; `None` off Linux.
    fn cpu_seconds() -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        let after = stat.rsplit_once(')')?.1;
        let f: Vec<&str> = after.split_whitespace().collect();
        let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
        Some(ticks / 100.0)
    }

    fn loadavg() -> String {
        std::fs::read_to_string("/proc/loadavg").unwrap_or_default()
    }

    /// Runs `f`, returning its value, wall seconds and CPU seconds.
    fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
        let c0 = cpu_seconds().unwrap_or(0.0);
        let t = Instant::now();
        let out = f();
        let wall = t.elapsed().as_secs_f64();
        (out, wall, cpu_seconds().unwrap_or(0.0) - c0)
    }

    /// Benchmark, not a test: `cargo test --release -- --ignored --nocapture bench`.
    #[test]
    #[ignore]
    fn bench_dense_eigen() {
        println!("load average at start: {}", loadavg().trim());
        let mut rng = Rng(2024);
        let t = Instant::now();
        let mut net = random_network(&mut rng, 1100, [20.0, 5.0, 10.0], 3300, 3, true);
        net.add_drive_spring(1.0).expect("drive");
        let red = Reduced::new(&net);
        println!(
            "network: {} grains, {} contacts, {} DOFs, {} kept, built in {:.2?}",
            net.n_grains(),
            net.contacts().len(),
            net.dofs(),
            red.rows.len(),
            t.elapsed()
        );
        for threads in [2usize, 1] {
            let (modes, wall, cpu) =
                timed(|| normal_modes_threads(&net, Solver::Faer, BIG, Some(threads)));
            let modes = modes.expect("faer");
            println!(
                "faer {threads} thread(s), whole normal_modes, n = {}: wall {wall:.1} s, cpu {cpu:.1} s \
                 (unstable {}, zero {}, dense bytes {})",
                modes.len(),
                modes.n_unstable,
                modes.n_zero,
                dense_bytes(modes.len(), Solver::Faer, Some(threads))
            );
        }
        let a = red.dense_a();
        let mut secs = Vec::new();
        for n in [1000usize, 2000] {
            let sub = a.view((0, 0), (n, n)).into_owned();
            let (e, wall, cpu) = timed(|| nalgebra::SymmetricEigen::new(sub));
            secs.push((n, wall, cpu));
            println!(
                "nalgebra symmetric_eigen n = {n}: wall {wall:.2} s, cpu {cpu:.2} s ({} values)",
                e.eigenvalues.len()
            );
            for threads in [2usize, 1] {
                let mut fa = faer::Mat::<f64>::zeros(n, n);
                for c in 0..n {
                    let ld = a.nrows();
                    fa.col_as_slice_mut(c)
                        .copy_from_slice(&a.as_slice()[c * ld..c * ld + n]);
                }
                let (_, wall, cpu) = timed(|| faer_eigh(fa, faer_par(Some(threads))));
                println!("faer {threads} thread(s) n = {n}: wall {wall:.2} s, cpu {cpu:.2} s");
            }
        }
        let n_full = red.rows.len() as f64;
        let (n2, wall2, cpu2) = secs[1];
        let scale = (n_full / n2 as f64).powi(3);
        println!(
            "nalgebra extrapolated (n³ from n = {n2}) to n = {n_full}: wall {:.0} s, cpu {:.0} s",
            wall2 * scale,
            cpu2 * scale
        );
        if wall2 * scale < 300.0 {
            let (modes, wall, cpu) = timed(|| normal_modes(&net, Solver::Nalgebra, BIG));
            let modes = modes.expect("nalgebra");
            println!(
                "nalgebra full n = {}: wall {wall:.1} s, cpu {cpu:.1} s",
                modes.len()
            );
        }
        println!("load average at end: {}", loadavg().trim());
    }
}
