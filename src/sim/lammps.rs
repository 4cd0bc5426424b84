//! Import of a LAMMPS start state (data file, `atom_style sphere`; types 1 grains, 2 bottom
//! plate, 3 top plate) and of the deck's tether/back-face values (`shear_state.inc`), so that a
//! LAMMPS start state runs here unchanged.
//!
//! The data file carries no contact histories: they start at zero, as in LAMMPS' `read_data`.

use super::particles::Vec3;
use super::plates::Drive;
use super::world::{GrainInit, Layout};
use crate::config::Config;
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

/// Read a LAMMPS data file into a layout and the configuration adjusted to it (number of
/// grains, box). `deck` supplies the back faces and tether; without it the faces are placed
/// tangent to the outermost plate spheres and the tether at the plate (zero spring force).
pub fn import_data(
    text: &str,
    base: &Config,
    deck: Option<&DeckState>,
) -> Result<(Config, Layout)> {
    let mut lines = text.lines();
    let title = lines.next().unwrap_or_default();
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
        let num = |s: &str| -> Result<f64> {
            s.parse::<f64>()
                .map_err(|_| anyhow!("line {}: not a number: {s:?}", lineno + 1))
        };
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
                if w.len() != 7 && w.len() != 10 {
                    bail!(
                        "line {}: an atom_style sphere row has 7 or 10 columns (id type diameter density x y z [ix iy iz]), found {}",
                        lineno + 1,
                        w.len()
                    );
                }
                let (lx, ly) = match (xlo_hi, ylo_hi) {
                    (Some(x), Some(y)) => (x.1 - x.0, y.1 - y.0),
                    _ => bail!("Atoms section before the box bounds"),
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
            }
            "Velocities" => {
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
            }
            _ => {}
        }
    }
    let _ = lines.next();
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
    for a in atoms.values() {
        let mass = a.density * std::f64::consts::PI / 6.0 * a.diameter.powi(3);
        let d0 = cfg.system.grain_diameter;
        let expected = cfg.system.grain_mass * (a.diameter / d0).powi(3);
        if (mass - expected).abs() > 1e-6 * expected {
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
    if bottom.len() != top.len() {
        bail!(
            "bottom ({}) and top ({}) plates differ in size",
            bottom.len(),
            top.len()
        );
    }
    let dt = cfg.integration.dt;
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
    let _ = dt;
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

/// Write `world` as a LAMMPS data file (`fault.data`, atom_style sphere, types 1 grains,
/// 2 bottom, 3 top, with image flags so the top plate's centre of mass is the world's) and an
/// input deck (`in.fault-lab`) with the same model: `gran/hooke/history`, frozen bottom, rigid
/// top plate (translation only) with load and spring via `addforce`, back faces via
/// `wall/harmonic`, the tether continuing from its current position. Run it with
/// `lmp -in in.fault-lab -var steps N` (plate signals every 100 steps in `plate_lammps.csv`).
///
/// Not exported (LAMMPS has no equivalent in this deck): the pressure perturbation, attractive
/// force clipping, polydisperse plate spheres. The contact history is not carried either (a
/// data file has none), as with any LAMMPS `read_data`.
pub fn export(world: &crate::sim::World, dir: &std::path::Path) -> Result<()> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let c = &world.config;
    if c.contact.clip_attractive {
        bail!("contact.clip_attractive = true has no LAMMPS equivalent in gran/hooke/history");
    }
    if c.contact.history_rescale {
        eprintln!(
            "note: gran/hooke/history (LAMMPS 2021) projects the tangential history without rescaling; \
             fault-lab rescales (contact.history_rescale = true): trajectories differ at O(dt²) per contact step"
        );
    }
    let p = &world.particles;
    let (lx, ly) = (world.bx.lx, world.bx.ly);
    let zlo = world.bottom.face_z - 2.0;
    let zhi = world.top.face_z() + 15.0;
    let mut d = String::new();
    let _ = writeln!(
        d,
        "LAMMPS data file written by fault-lab, timestep = {}\n",
        world.step
    );
    let _ = writeln!(d, "{} atoms\n3 atom types\n", p.len());
    let _ = writeln!(
        d,
        "0 {lx} xlo xhi\n0 {ly} ylo yhi\n{zlo} {zhi} zlo zhi\n\nAtoms # sphere\n"
    );
    let density = |k: usize| p.mass[k] / (std::f64::consts::PI / 6.0 * (2.0 * p.radius[k]).powi(3));
    for k in 0..p.len() {
        let (kind, pos, img) = match p.body[k] {
            crate::sim::Body::Grain => (1, p.pos[k], p.image[k]),
            crate::sim::Body::Bottom => (2, p.pos[k], [0, 0]),
            crate::sim::Body::Top => {
                let u = world.top.pos + world.top.offsets[k - world.n_grains - world.n_bottom];
                let (ix, iy) = ((u.x / lx).floor(), (u.y / ly).floor());
                (
                    3,
                    Vec3::new(u.x - ix * lx, u.y - iy * ly, u.z),
                    [ix as i32, iy as i32],
                )
            }
        };
        let _ = writeln!(
            d,
            "{} {kind} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {} {} 0",
            k + 1,
            2.0 * p.radius[k],
            density(k),
            pos.x,
            pos.y,
            pos.z,
            img[0],
            img[1]
        );
    }
    let _ = writeln!(d, "\nVelocities\n");
    for k in 0..p.len() {
        let (v, w) = (p.vel[k], p.omega[k]);
        let _ = writeln!(
            d,
            "{} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            k + 1,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z
        );
    }
    std::fs::write(dir.join("fault.data"), d)?;

    let dt = world.dt();
    let t = world.time();
    let tether = world.drive.tether_x(t);
    let ntop = world.top.offsets.len();
    let eps = 0.5 * c.contact.back_face_stiffness();
    let r = p.radius[..world.n_grains]
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    if p.radius[..world.n_grains]
        .iter()
        .any(|x| (x - r).abs() > 1e-12)
    {
        bail!("polydisperse grains: wall/harmonic has one cutoff, the back faces would differ");
    }
    let ytop = if world.top.y_fixed { "off" } else { "on" };
    let mut deck = String::new();
    let _ = writeln!(
        deck,
        "# LAMMPS deck written by fault-lab {} for the state at t = {t} (step {}).",
        env!("CARGO_PKG_VERSION"),
        world.step
    );
    let _ = writeln!(
        deck,
        "# Same model as fault-lab's configuration; run: lmp -in in.fault-lab -var steps N"
    );
    let _ = writeln!(
        deck,
        "variable steps index 5000\nvariable every index 100\n"
    );
    deck.push_str("units lj\natom_style sphere\natom_modify map array\nboundary p p f\nprocessors * * 1\nnewton off\ncomm_modify vel yes\n");
    deck.push_str("read_data fault.data\n");
    let _ = writeln!(deck, "reset_timestep {}", world.step);
    deck.push_str("group grains type 1\ngroup bottom type 2\ngroup top type 3\n");
    let _ = writeln!(
        deck,
        "pair_style gran/hooke/history {} {} {} {} {} 1\npair_coeff * *",
        c.contact.kn,
        c.contact.kt(),
        c.contact.gamma_n,
        c.contact.gamma_t,
        c.contact.mu
    );
    let _ = writeln!(deck, "neighbor {} bin", c.integration.skin);
    deck.push_str("neigh_modify delay 0 every 1 check yes exclude group bottom bottom exclude group top top exclude group bottom top\n");
    let _ = writeln!(deck, "timestep {dt}");
    let _ = writeln!(deck, "variable tt equal step*{dt}");
    deck.push_str("# top-plate centre of mass from fix rigid (unwrapped x)\n");
    deck.push_str(
        "variable xcf equal f_plate[1][1]+f_plate[1][13]*lx\nvariable zcf equal f_plate[1][3]\n",
    );
    let _ = writeln!(deck, "variable zwt equal v_zcf+{}", world.top.face_offset);
    let _ = writeln!(
        deck,
        "fix faces grains wall/harmonic zlo {} {eps} 1.0 {r} zhi v_zwt {eps} 1.0 {r} units box",
        world.bottom.face_z
    );
    deck.push_str("variable wt equal -f_faces[2]\nvariable wb equal -f_faces[1]\n");
    let _ = writeln!(deck, "variable Fn equal {}", world.pressure * lx * ly);
    let _ = writeln!(
        deck,
        "variable xt equal {tether}+{}*(v_tt-{t})",
        world.drive.velocity
    );
    let _ = writeln!(
        deck,
        "variable Fs equal {}*(v_xt-v_xcf)",
        world.drive.spring_k
    );
    let _ = writeln!(
        deck,
        "variable fxa equal v_Fs/{ntop}\nvariable fza equal (-v_Fn-v_wt)/{ntop}"
    );
    deck.push_str("compute keg grains ke\n");
    deck.push_str(
        "fix fz bottom freeze\nfix ig grains nve/sphere\nfix load top addforce v_fxa 0.0 v_fza\n",
    );
    let _ = writeln!(
        deck,
        "fix plate top rigid single force * on {ytop} on torque * off off off"
    );
    deck.push_str("variable xc equal xcm(top,x)\nvariable zc equal xcm(top,z)\n");
    deck.push_str("fix out all print ${every} \"$(v_tt:%.4f),$(v_xc:%.10f),$(v_zc:%.10f),$(v_Fs:%.10f),$(c_keg:%.10e)\" file plate_lammps.csv screen no title \"t,x_top,z_top,spring_force,kinetic_energy\"\n");
    deck.push_str("thermo_style custom step v_tt c_keg v_xc v_zc v_Fs\nthermo_modify norm no flush yes\nthermo 1000\n");
    deck.push_str("run ${steps}\n");
    std::fs::write(dir.join("in.fault-lab"), deck)?;
    Ok(())
}
