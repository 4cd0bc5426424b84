//! Import of a LAMMPS start state (data file, `atom_style sphere`; types 1 grains, 2 bottom
//! plate, 3 top plate) and of the deck's tether/back-face values (`shear_state.inc`), so that a
//! LAMMPS start state runs here unchanged.
//!
//! The data file carries no contact histories: they start at zero, as in LAMMPS' `read_data`.

use crate::engine::state::config::Config;
use crate::engine::state::particles::Vec3;
use crate::engine::state::plates::Drive;
use crate::engine::state::world::{GrainInit, Layout};
use anyhow::{anyhow, bail, Context, Result};
use std::collections::BTreeMap;

/// Values the deck keeps beside the data file: back faces and the tether.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckState {
    /// Bottom back face height `zbw` [d].
    pub bottom_face_z: f64,
    /// Top back face height `ztw0` when the top plate's centre of mass is at `zcr` [d].
    pub top_face_z0: f64,
    /// Reference centre-of-mass height `zcr` of the top plate [d].
    pub top_com_ref: f64,
    /// Time `t_r` at which the tether was at `xt_r` [time].
    pub tether_t: f64,
    /// Tether position `xt_r` [d].
    pub tether_x: f64,
}

impl DeckState {
    /// Parse `variable NAME equal VALUE` lines (zbw, ztw0, zcr, t_r, xt_r).
    pub fn parse(text: &str) -> Result<Self> {
        let mut v = BTreeMap::new();
        for line in text.lines() {
            let w: Vec<&str> = line.split_whitespace().collect();
            if w.len() >= 4 && w[0] == "variable" && w[2] == "equal" {
                let x: f64 = w[3]
                    .parse()
                    .with_context(|| format!("value of {} is not a number: {}", w[1], w[3]))?;
                v.insert(w[1].to_string(), x);
            }
        }
        let get = |k: &str| {
            v.get(k)
                .copied()
                .ok_or_else(|| anyhow!("deck state lacks `variable {k} equal …`"))
        };
        Ok(Self {
            bottom_face_z: get("zbw")?,
            top_face_z0: get("ztw0")?,
            top_com_ref: get("zcr")?,
            tether_t: get("t_r")?,
            tether_x: get("xt_r")?,
        })
    }
}

struct Atom {
    id: u64,
    kind: u32,
    diameter: f64,
    density: f64,
    pos: Vec3,
    vel: Vec3,
    omega: Vec3,
}

/// One row of the `Atoms` section (atom_style sphere: id type diameter density x y z, and
/// the image flags ix iy iz when present, unwrapped over the box `(lx, ly)`).
fn atom_row(
    w: &[&str],
    lineno: usize,
    box_xy: Option<(f64, f64)>,
    atoms: &mut BTreeMap<u64, Atom>,
) -> Result<()> {
    let num = |s: &str| number(s, lineno);
    if w.len() != 7 && w.len() != 10 {
        bail!(
                "line {}: an atom_style sphere row has 7 or 10 columns (id type diameter density x y z [ix iy iz]), found {}",
                lineno + 1,
                w.len()
            );
    }
    let Some((lx, ly)) = box_xy else {
        bail!("Atoms section before the box bounds")
    };
    let id: u64 = w[0]
        .parse()
        .with_context(|| format!("line {}: id", lineno + 1))?;
    let kind: u32 = w[1]
        .parse()
        .with_context(|| format!("line {}: type", lineno + 1))?;
    let mut pos = Vec3::new(num(w[4])?, num(w[5])?, num(w[6])?);
    if w.len() == 10 {
        let ix: i64 = w[7]
            .parse()
            .with_context(|| format!("line {}", lineno + 1))?;
        let iy: i64 = w[8]
            .parse()
            .with_context(|| format!("line {}", lineno + 1))?;
        pos.x += ix as f64 * lx;
        pos.y += iy as f64 * ly;
    }
    let atom = Atom {
        id,
        kind,
        diameter: num(w[2])?,
        density: num(w[3])?,
        pos,
        vel: Vec3::zeros(),
        omega: Vec3::zeros(),
    };
    if atoms.insert(id, atom).is_some() {
        bail!("line {}: atom id {id} appears twice", lineno + 1);
    }
    Ok(())
}

/// One row of the `Velocities` section (id vx vy vz ωx ωy ωz) of a listed atom.
fn velocity_row(w: &[&str], lineno: usize, atoms: &mut BTreeMap<u64, Atom>) -> Result<()> {
    let num = |s: &str| number(s, lineno);
    if w.len() != 7 {
        bail!("line {}: a sphere Velocities row has 7 columns", lineno + 1);
    }
    let id: u64 = w[0]
        .parse()
        .with_context(|| format!("line {}: id", lineno + 1))?;
    let a = atoms
        .get_mut(&id)
        .ok_or_else(|| anyhow!("line {}: velocity of unknown atom {id}", lineno + 1))?;
    a.vel = Vec3::new(num(w[1])?, num(w[2])?, num(w[3])?);
    a.omega = Vec3::new(num(w[4])?, num(w[5])?, num(w[6])?);
    Ok(())
}

/// A number of a data file's line `lineno` (0-based).
fn number(s: &str, lineno: usize) -> Result<f64> {
    s.parse::<f64>()
        .map_err(|_| anyhow!("line {}: not a number: {s:?}", lineno + 1))
}

/// What a data file lists: its timestep, atom count, box bounds and atoms by id.
struct DataFile {
    step: u64,
    n_atoms: Option<usize>,
    xlo_hi: Option<(f64, f64)>,
    ylo_hi: Option<(f64, f64)>,
    atoms: BTreeMap<u64, Atom>,
}

/// Parse a data file's header and its Atoms and Velocities sections.
fn parse_data(text: &str) -> Result<DataFile> {
    let title = text.lines().next().unwrap_or_default();
    let step: u64 = title
        .split("timestep =")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let mut n_atoms: Option<usize> = None;
    let mut xlo_hi = None;
    let mut ylo_hi = None;
    let mut atoms: BTreeMap<u64, Atom> = BTreeMap::new();
    let mut section = String::new();
    for (lineno, raw) in text.lines().enumerate().skip(1) {
        let line = raw.split('#').next().unwrap_or("").trim();
        let full = raw.trim();
        if full.is_empty() {
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        if full.starts_with("Atoms") {
            if !full.contains("sphere") && full.contains('#') {
                bail!(
                    "line {}: Atoms section must be atom_style sphere",
                    lineno + 1
                );
            }
            section = "Atoms".into();
            continue;
        }
        if ["Velocities", "Masses", "Bonds", "Pair Coeffs"]
            .iter()
            .any(|s| full.starts_with(s))
        {
            section = full.split_whitespace().next().unwrap_or("").to_string();
            continue;
        }
        let num = |s: &str| number(s, lineno);
        if section.is_empty() {
            if w.len() == 2 && w[1] == "atoms" {
                n_atoms = Some(
                    w[0].parse()
                        .with_context(|| format!("line {}", lineno + 1))?,
                );
            } else if w.len() == 4 && w[2] == "xlo" {
                xlo_hi = Some((num(w[0])?, num(w[1])?));
            } else if w.len() == 4 && w[2] == "ylo" {
                ylo_hi = Some((num(w[0])?, num(w[1])?));
            }
            continue;
        }
        match section.as_str() {
            "Atoms" => {
                let box_xy = xlo_hi.zip(ylo_hi).map(|(x, y)| (x.1 - x.0, y.1 - y.0));
                atom_row(&w, lineno, box_xy, &mut atoms)?
            }
            "Velocities" => velocity_row(&w, lineno, &mut atoms)?,
            _ => {}
        }
    }
    Ok(DataFile {
        step,
        n_atoms,
        xlo_hi,
        ylo_hi,
        atoms,
    })
}

/// Read a LAMMPS data file into a layout and the configuration adjusted to it (number of
/// grains, box). `deck` supplies the back faces and tether; without it the faces are placed
/// tangent to the outermost plate spheres and the tether at the plate (zero spring force).
pub fn import_data(
    text: &str,
    base: &Config,
    deck: Option<&DeckState>,
) -> Result<(Config, Layout)> {
    let DataFile {
        step,
        n_atoms,
        xlo_hi,
        ylo_hi,
        atoms,
    } = parse_data(text)?;
    let n_atoms = n_atoms.ok_or_else(|| anyhow!("data file lacks the `N atoms` line"))?;
    if atoms.len() != n_atoms {
        bail!(
            "data file declares {n_atoms} atoms but lists {}",
            atoms.len()
        );
    }
    let (x, y) = match (xlo_hi, ylo_hi) {
        (Some(x), Some(y)) => (x, y),
        _ => bail!("data file lacks xlo xhi / ylo yhi"),
    };
    let mut cfg = base.clone();
    cfg.system.lx = x.1 - x.0;
    cfg.system.ly = y.1 - y.0;
    let shift = Vec3::new(-x.0, -y.0, 0.0);
    let mut grains = Vec::new();
    let mut bottom = Vec::new();
    let mut top = Vec::new();
    let mut top_vel = Vec3::zeros();
    let mut plate_d = None;
    let mut top_mass = 0.0;
    for a in atoms.values() {
        let mass = a.density * std::f64::consts::PI / 6.0 * a.diameter.powi(3);
        let d0 = cfg.system.grain_diameter;
        let expected = cfg.system.grain_mass * (a.diameter / d0).powi(3);
        // the top plate's spheres carry its mass M (M / their number each); the others
        // have the grains' density
        if a.kind == 3 {
            top_mass += mass;
        } else if (mass - expected).abs() > 1e-6 * expected {
            bail!(
                "atom {}: mass {mass} (density × volume) differs from the configured {expected}",
                a.id
            );
        }
        match a.kind {
            1 => grains.push(GrainInit {
                pos: a.pos + shift,
                vel: a.vel,
                omega: a.omega,
                diameter: a.diameter,
            }),
            2 | 3 => {
                if *plate_d.get_or_insert(a.diameter) != a.diameter {
                    bail!("atom {}: plate spheres must share one diameter", a.id);
                }
                if a.kind == 2 {
                    bottom.push(a.pos + shift);
                } else {
                    top.push(a.pos + shift);
                    top_vel += a.vel;
                }
            }
            k => bail!(
                "atom {}: type {k} (types are 1 grains, 2 bottom, 3 top)",
                a.id
            ),
        }
    }
    if grains.is_empty() || bottom.is_empty() || top.is_empty() {
        bail!("data file needs atoms of types 1, 2 and 3");
    }
    top_vel /= top.len() as f64;
    cfg.system.n_grains = grains.len();
    cfg.system.plate_spheres = top.len();
    if let Some(d) = plate_d {
        cfg.system.plate_sphere_diameter = d;
    }
    // M as the type-3 masses add up; `None` (the spheres' own mass) when that is what they are
    let own = cfg.system.plate_spheres as f64 * cfg.system.plate_sphere_mass();
    cfg.system.top_plate_mass = if (top_mass - own).abs() > 1e-9 * own {
        Some(top_mass)
    } else {
        None
    };
    if bottom.len() != top.len() {
        bail!(
            "bottom ({}) and top ({}) plates differ in size",
            bottom.len(),
            top.len()
        );
    }
    let (bottom_face_z, top_face_offset, drive) = match deck {
        Some(s) => (
            Some(s.bottom_face_z),
            Some(s.top_face_z0 - s.top_com_ref),
            Some(Drive {
                spring_k: cfg.drive.spring_k,
                velocity: cfg.drive.velocity,
                anchor_x: s.tether_x,
                anchor_t: s.tether_t,
            }),
        ),
        None => (None, None, None),
    };
    Ok((
        cfg,
        Layout {
            grains,
            bottom,
            top,
            top_vel,
            bottom_face_z,
            top_face_offset,
            step,
            drive,
            lammps_setup: true,
        },
    ))
}
