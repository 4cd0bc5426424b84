//! Full save and restore of a `World` in a versioned, compressed binary format.
//!
//! Layout (all inside one gzip stream):
//! `MAGIC` (16 bytes) · format version (u32 LE) · header length (u64 LE) · header (JSON:
//! the configuration and the counts) · body (little-endian numbers: every sphere's id, body,
//! radius, masses, position, velocity, angular velocity, force, torque, images; the top plate;
//! the bottom plate; drive; pressure; drag; perturbation; step; RNG; loads; contact
//! histories as (id, id, u_t)) · FNV-1a 64 checksum of everything before it (u64 LE).
//!
//! Floating-point values are stored as their exact bits, so restore-and-continue is
//! bit-identical to an uninterrupted run. Anything corrupt, truncated, of another version or
//! inconsistent with its own header is refused with an error that says what.

use crate::engine::state::config::Config;
use crate::engine::state::particles::{Body, Particles, PeriodicBox, Vec3};
use crate::engine::state::plates::{BottomPlate, Drive, Perturbation, TopPlate};
use crate::engine::state::rng::Rng;
use crate::engine::state::world::{Loads, World};
use flate2::write::GzEncoder;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::Path;

/// First bytes of every state file (inside the gzip stream).
pub(crate) const MAGIC: &[u8; 16] = b"FAULT-LAB-STATE\n";
/// Current format version.
pub(crate) const VERSION: u32 = 1;
/// File extension used by the CLI.
pub(crate) const EXTENSION: &str = "flstate";
/// Largest inflated state accepted [bytes]: the largest configuration (`MAX_GRAINS` grains and
/// `MAX_PLATE_SPHERES` plate spheres, 173 bytes each: 28 MB) with 16 contact histories per
/// grain (32 bytes each: 61 MB; a dense packing has about 6) fits with room to spare.
pub(crate) const MAX_STATE_BYTES: usize = 128 * 1024 * 1024;
/// Largest sphere radius accepted in a state [d] (the config allows radii up to ~1 d).
const MAX_RADIUS: f64 = 10.0;
/// Largest sphere or plate mass accepted in a state [m] (the config's bound on M).
const MAX_MASS: f64 = 1e9;
/// Farthest a sphere may sit from the box's origin in a state [d].
const MAX_COORDINATE: f64 = 10.0 * crate::engine::state::config::MAX_BOX;

/// Why a state could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("not a fault-lab state file (bad magic or not gzip): {0}")]
    NotAState(String),
    #[error(
        "state format version {found} is not supported (this program reads version {VERSION})"
    )]
    Version { found: u32 },
    #[error("state file is truncated or corrupt: {0}")]
    Corrupt(String),
    #[error("state file checksum mismatch: the file is corrupt")]
    Checksum,
    #[error("state does not fit its configuration: {0}")]
    Mismatch(String),
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
}

#[derive(Serialize, Deserialize)]
struct Header {
    config: Config,
    n_grains: usize,
    n_bottom: usize,
    n_top: usize,
    n_histories: usize,
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

/// FNV-1a 64 of `bytes`: the check sum a state file ends with, and the one a recording's
/// checkpoints carry of their whole state bytes.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(FNV_OFFSET, |h, &b| (h ^ b as u64).wrapping_mul(FNV_PRIME))
}

struct Out(Vec<u8>);
impl Out {
    fn f(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn v(&mut self, v: &Vec3) {
        self.f(v.x);
        self.f(v.y);
        self.f(v.z);
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
}

struct In<'a> {
    b: &'a [u8],
    at: usize,
}
impl In<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], StateError> {
        if self.at + n > self.b.len() {
            return Err(StateError::Corrupt(format!(
                "ends at byte {} while reading {n} more",
                self.b.len()
            )));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], StateError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn f(&mut self) -> Result<f64, StateError> {
        Ok(f64::from_le_bytes(self.arr()?))
    }
    fn v(&mut self) -> Result<Vec3, StateError> {
        Ok(Vec3::new(self.f()?, self.f()?, self.f()?))
    }
    fn u64(&mut self) -> Result<u64, StateError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    fn u32(&mut self) -> Result<u32, StateError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    fn i32(&mut self) -> Result<i32, StateError> {
        Ok(i32::from_le_bytes(self.arr()?))
    }
    fn u8(&mut self) -> Result<u8, StateError> {
        Ok(self.take(1)?[0])
    }
}

/// Serialise a world to bytes (gzip-compressed).
pub fn to_bytes(w: &World) -> Vec<u8> {
    let hist = w.neighbors.histories(&w.particles);
    let header = Header {
        config: w.config.clone(),
        n_grains: w.n_grains,
        n_bottom: w.n_bottom,
        n_top: w.top.offsets.len(),
        n_histories: hist.len(),
    };
    let header_json = serde_json::to_vec(&header).unwrap_or_default();
    let mut o = Out(Vec::with_capacity(64 * w.particles.len() * 8));
    o.0.extend_from_slice(MAGIC);
    o.u32(VERSION);
    o.u64(header_json.len() as u64);
    o.0.extend_from_slice(&header_json);
    let p = &w.particles;
    for k in 0..p.len() {
        o.u32(p.id[k]);
        o.u8(p.body[k] as u8);
        o.f(p.radius[k]);
        o.f(p.mass[k]);
        o.f(p.inv_contact_mass[k]);
        o.f(p.inertia[k]);
        o.v(&p.pos[k]);
        o.v(&p.vel[k]);
        o.v(&p.omega[k]);
        o.v(&p.force[k]);
        o.v(&p.torque[k]);
        o.i32(p.image[k][0]);
        o.i32(p.image[k][1]);
    }
    let t = &w.top;
    o.v(&t.pos);
    o.v(&t.vel);
    o.v(&t.force);
    o.f(t.mass);
    o.f(t.face_offset);
    o.u8(t.y_fixed as u8);
    for off in &t.offsets {
        o.v(off);
    }
    o.f(w.bottom.mean_z);
    o.f(w.bottom.face_z);
    let d = &w.drive;
    for v in [
        d.spring_k, d.velocity, d.anchor_x, d.anchor_t, w.pressure, w.drag,
    ] {
        o.f(v);
    }
    let pe = &w.perturbation;
    for v in [
        pe.omega,
        pe.phase,
        pe.amp_sin,
        pe.amp_comp,
        pe.target_sin,
        pe.target_comp,
        pe.ramp_time,
        pe.rate_sin,
        pe.rate_comp,
    ] {
        o.f(v);
    }
    o.u64(w.step);
    for s in w.rng.state() {
        o.u64(s);
    }
    let l = &w.loads;
    o.v(&l.bottom_contact);
    o.f(l.bottom_face);
    o.v(&l.top_contact);
    o.f(l.top_face);
    o.f(l.spring);
    o.f(l.applied_load);
    o.u64(l.contacts as u64);
    for (a, b, u) in &hist {
        o.u32(*a);
        o.u32(*b);
        o.v(u);
    }
    let sum = fnv1a(&o.0);
    o.u64(sum);
    let mut enc = GzEncoder::new(Vec::new(), flate2::Compression::default());
    // writing into a Vec cannot fail
    let _ = enc.write_all(&o.0);
    enc.finish().unwrap_or_default()
}

/// Restore a world from bytes written by [`to_bytes`].
///
/// What a file can make this cost is bounded before it is paid: the gzip header and the magic
/// are checked on the first bytes, inflation stops past [`MAX_STATE_BYTES`], every count is
/// checked against the bytes present before anything is allocated, and every sphere's radius,
/// mass and position is range-checked.
pub fn from_bytes(bytes: &[u8]) -> Result<World, StateError> {
    let raw = inflate(bytes)?;
    if raw.len() < MAGIC.len() + 4 + 8 + 8 {
        return Err(StateError::Corrupt("shorter than its header".into()));
    }
    let mut r = In {
        b: &raw,
        at: MAGIC.len(),
    };
    let version = r.u32()?;
    if version != VERSION {
        return Err(StateError::Version { found: version });
    }
    let (body, sum) = raw.split_at(raw.len() - 8);
    let mut sb = [0u8; 8];
    sb.copy_from_slice(sum);
    if fnv1a(body) != u64::from_le_bytes(sb) {
        return Err(StateError::Checksum);
    }
    let hlen = r.u64()? as usize;
    if hlen > body.len() {
        return Err(StateError::Corrupt("header length beyond the end".into()));
    }
    let header: Header = serde_json::from_slice(r.take(hlen)?)
        .map_err(|e| StateError::Corrupt(format!("header: {e}")))?;
    header
        .config
        .validate()
        .map_err(|e| StateError::Mismatch(e.to_string()))?;
    let n = check_counts(&header, body.len() - r.at)?;
    let p = read_spheres(&mut r, &header, n)?;
    let top = read_top_plate(&mut r, header.n_top)?;
    let bottom = BottomPlate {
        mean_z: r.f()?,
        face_z: r.f()?,
    };
    let drive = Drive {
        spring_k: r.f()?,
        velocity: r.f()?,
        anchor_x: r.f()?,
        anchor_t: r.f()?,
    };
    let pressure = r.f()?;
    let drag = r.f()?;
    let perturbation = read_perturbation(&mut r)?;
    let step = r.u64()?;
    let rng = Rng::from_state([r.u64()?, r.u64()?, r.u64()?, r.u64()?]);
    let loads = read_loads(&mut r)?;
    if header.n_histories.saturating_mul(HISTORY_BYTES) != body.len() - r.at {
        return Err(StateError::Corrupt(format!(
            "{} contact histories claimed, {} bytes left for them",
            header.n_histories,
            body.len() - r.at
        )));
    }
    let mut hist = Vec::with_capacity(header.n_histories);
    for _ in 0..header.n_histories {
        hist.push((r.u32()?, r.u32()?, r.v()?));
    }
    if r.at != body.len() {
        return Err(StateError::Corrupt(format!(
            "{} unexpected bytes after the histories",
            body.len() - r.at
        )));
    }
    let finite = p
        .pos
        .iter()
        .chain(&p.vel)
        .chain(&p.omega)
        .all(|v| v.iter().all(|x| x.is_finite()))
        && [top.pos, top.vel]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()));
    if !finite {
        return Err(StateError::Mismatch(
            "non-finite positions or velocities".into(),
        ));
    }
    check_ranges(&p, &top)?;
    check_histories(&header.config, &hist)?;
    let cfg = header.config;
    let bx = PeriodicBox {
        lx: cfg.system.lx,
        ly: cfg.system.ly,
    };
    let mut w = World::from_restored(
        cfg,
        bx,
        p,
        header.n_grains,
        header.n_bottom,
        top,
        bottom,
        drive,
        pressure,
        perturbation,
        drag,
        step,
        rng,
        loads,
    );
    check_state(&w)?;
    w.neighbors
        .rebuild(&w.particles, &w.bx, w.n_grains, w.top.pos);
    check_overlaps(&w)?;
    let installed = w.neighbors.install_histories(&w.particles, &hist);
    if installed != hist.len() {
        return Err(StateError::Mismatch(format!(
            "{} of {} contact histories belong to pairs that are not near each other",
            hist.len() - installed,
            hist.len()
        )));
    }
    Ok(w)
}

/// The inflated bytes of a state file: gzip and the magic checked on the first bytes, and at
/// most [`MAX_STATE_BYTES`] inflated (a small file cannot claim gigabytes of memory).
fn inflate(bytes: &[u8]) -> Result<Vec<u8>, StateError> {
    if bytes.len() < 2 || bytes[..2] != [0x1f, 0x8b] {
        return Err(StateError::NotAState("not gzip".into()));
    }
    let mut decoder = flate2::bufread::GzDecoder::new(bytes);
    let mut inflate = (&mut decoder).take(MAX_STATE_BYTES as u64 + 1);
    let mut raw = vec![0u8; MAGIC.len()];
    inflate
        .read_exact(&mut raw)
        .map_err(|e| StateError::NotAState(e.to_string()))?;
    if &raw[..] != MAGIC {
        return Err(StateError::NotAState("missing magic".into()));
    }
    inflate
        .read_to_end(&mut raw)
        .map_err(|e| StateError::NotAState(e.to_string()))?;
    if raw.len() > MAX_STATE_BYTES {
        return Err(StateError::Corrupt(format!(
            "inflates to more than {} MB, the largest state of {} grains",
            MAX_STATE_BYTES / 1_000_000,
            crate::engine::state::config::MAX_GRAINS
        )));
    }
    let trailing = decoder.into_inner().len();
    if trailing > 0 {
        return Err(StateError::Corrupt(format!(
            "{trailing} bytes after the gzip stream (a second member or garbage)"
        )));
    }
    Ok(raw)
}

/// Bytes of one sphere's row: id, body, radius, masses and inertia, five vectors, images.
const SPHERE_BYTES: usize = 4 + 1 + 8 * 4 + 8 * 15 + 8;
/// Bytes of one top-plate sphere's offset.
const OFFSET_BYTES: usize = 8 * 3;
/// Bytes of one contact history: two ids and u_t.
const HISTORY_BYTES: usize = 4 + 4 + 8 * 3;

/// The header's counts checked before anything is allocated from them: the grains and the
/// top plate's spheres as its configuration says, the bottom plate within
/// [`MAX_PLATE_SPHERES`](crate::engine::state::config::MAX_PLATE_SPHERES), and the rows they
/// claim no more than the `left` bytes that follow the header (checked arithmetic: a count
/// near 2⁶⁴ cannot wrap a sum into a small one). Returns the number of spheres.
fn check_counts(header: &Header, left: usize) -> Result<usize, StateError> {
    let s = &header.config.system;
    if header.n_grains != s.n_grains {
        return Err(StateError::Mismatch(format!(
            "{} grains in the file, {} in its configuration",
            header.n_grains, s.n_grains
        )));
    }
    if header.n_top != s.plate_spheres {
        return Err(StateError::Mismatch(format!(
            "a top plate of {} spheres; the configuration's has {}",
            header.n_top, s.plate_spheres
        )));
    }
    let max_plate = crate::engine::state::config::MAX_PLATE_SPHERES;
    if header.n_bottom == 0 || header.n_bottom > max_plate {
        return Err(StateError::Mismatch(format!(
            "a bottom plate of {} spheres (1 … {max_plate} allowed)",
            header.n_bottom
        )));
    }
    let claimed = header
        .n_grains
        .checked_add(header.n_bottom)
        .and_then(|n| n.checked_add(header.n_top))
        .and_then(|n| {
            let rows = n.checked_mul(SPHERE_BYTES)?;
            let offsets = header.n_top.checked_mul(OFFSET_BYTES)?;
            let histories = header.n_histories.checked_mul(HISTORY_BYTES)?;
            Some((n, rows.checked_add(offsets)?.checked_add(histories)?))
        });
    match claimed {
        Some((n, bytes)) if bytes <= left => Ok(n),
        _ => Err(StateError::Corrupt(format!(
            "{} grains, {} + {} plate spheres and {} contact histories do not fit in the {left} bytes after the header",
            header.n_grains, header.n_bottom, header.n_top, header.n_histories
        ))),
    }
}

/// The `n` spheres' rows, each checked to be the body its index says.
fn read_spheres(r: &mut In<'_>, header: &Header, n: usize) -> Result<Particles, StateError> {
    let mut p = Particles::default();
    for k in 0..n {
        let id = r.u32()?;
        let body = Body::from_u8(r.u8()?)
            .ok_or_else(|| StateError::Corrupt(format!("sphere {k}: unknown body")))?;
        let expected = if k < header.n_grains {
            Body::Grain
        } else if k < header.n_grains + header.n_bottom {
            Body::Bottom
        } else {
            Body::Top
        };
        if body != expected {
            return Err(StateError::Mismatch(format!(
                "sphere {k} is {body:?}, expected {expected:?}"
            )));
        }
        p.id.push(id);
        p.body.push(body);
        p.radius.push(r.f()?);
        p.mass.push(r.f()?);
        p.inv_contact_mass.push(r.f()?);
        let inertia = r.f()?;
        p.inertia.push(inertia);
        p.inv_inertia.push(1.0 / inertia);
        p.pos.push(r.v()?);
        p.vel.push(r.v()?);
        p.omega.push(r.v()?);
        p.force.push(r.v()?);
        p.torque.push(r.v()?);
        p.image.push([r.i32()?, r.i32()?]);
    }
    Ok(p)
}

/// The top plate's rigid-body state and its spheres' offsets.
fn read_top_plate(r: &mut In<'_>, n_top: usize) -> Result<TopPlate, StateError> {
    let pos = r.v()?;
    let vel = r.v()?;
    let force = r.v()?;
    let mass = r.f()?;
    let face_offset = r.f()?;
    let y_fixed = r.u8()? != 0;
    let mut offsets = Vec::with_capacity(n_top);
    for _ in 0..n_top {
        offsets.push(r.v()?);
    }
    Ok(TopPlate {
        pos,
        vel,
        force,
        mass,
        offsets,
        face_offset,
        y_fixed,
    })
}

/// The pressure perturbation's state.
fn read_perturbation(r: &mut In<'_>) -> Result<Perturbation, StateError> {
    Ok(Perturbation {
        omega: r.f()?,
        phase: r.f()?,
        amp_sin: r.f()?,
        amp_comp: r.f()?,
        target_sin: r.f()?,
        target_comp: r.f()?,
        ramp_time: r.f()?,
        rate_sin: r.f()?,
        rate_comp: r.f()?,
    })
}

/// The loads of the last force pass.
fn read_loads(r: &mut In<'_>) -> Result<Loads, StateError> {
    Ok(Loads {
        bottom_contact: r.v()?,
        bottom_face: r.f()?,
        top_contact: r.v()?,
        top_face: r.f()?,
        spring: r.f()?,
        applied_load: r.f()?,
        contacts: r.u64()? as usize,
    })
}

/// Radii, masses and positions within what a configuration can produce, so a doctored file
/// cannot make a sphere the size of the box or park it 10¹⁵ d away.
fn check_ranges(p: &Particles, top: &TopPlate) -> Result<(), StateError> {
    let bad = |k: usize, what: &str, v: f64, lo: &str, hi: f64| {
        Err(StateError::Mismatch(format!(
            "sphere {k}: {what} {v} is outside ({lo}, {hi}]"
        )))
    };
    for k in 0..p.len() {
        let (r, m) = (p.radius[k], p.mass[k]);
        if !(r.is_finite() && r > 0.0 && r <= MAX_RADIUS) {
            return bad(k, "radius", r, "0", MAX_RADIUS);
        }
        if !(m.is_finite() && m > 0.0 && m <= MAX_MASS) {
            return bad(k, "mass", m, "0", MAX_MASS);
        }
        let inertia = p.inertia[k];
        if !(inertia.is_finite() && inertia > 0.0) {
            return bad(k, "moment of inertia", inertia, "0", f64::INFINITY);
        }
        let icm = p.inv_contact_mass[k];
        if !(icm.is_finite() && icm >= 0.0) {
            return bad(k, "inverse contact mass", icm, "-0", f64::INFINITY);
        }
        if let Some(c) = p.pos[k].iter().find(|c| c.abs() > MAX_COORDINATE) {
            return bad(k, "coordinate", *c, "-", MAX_COORDINATE);
        }
    }
    if top.pos.iter().any(|c| c.abs() > MAX_COORDINATE) {
        return Err(StateError::Mismatch(format!(
            "the top plate lies beyond {MAX_COORDINATE} d"
        )));
    }
    if !(top.mass.is_finite() && top.mass > 0.0 && top.mass <= MAX_MASS) {
        return Err(StateError::Mismatch(format!(
            "top-plate mass {} is outside (0, {MAX_MASS}]",
            top.mass
        )));
    }
    Ok(())
}

/// Deepest overlap of two spheres a state may hold [in units of the smaller radius]: a
/// sheared state under p₀ = 1 has overlaps of about p₀/k_n ≈ 10⁻³ d; a tenth of a radius is
/// a hundred times that and still leaves the contact law's time step valid.
pub(crate) const MAX_OVERLAP: f64 = 0.1;
/// Largest step count of a state: t = step · dt stays exact (2⁵³) and far from wrapping.
pub(crate) const MAX_STEP: u64 = 1 << 53;
/// How far a grain may lie outside the gap between the back faces [d].
const FACE_MARGIN: f64 = 1.0;

/// Every field of a restored state checked against its configuration and physical bounds
/// before the state may replace anything: the one check behind uploads, recordings'
/// checkpoints, `--state` and the shipped presets (all read through [`from_bytes`]).
/// Finite forces, torques, loads and plate state; pressure, drive and perturbation within the
/// configuration's bounds; the step count within [`MAX_STEP`]; sphere counts as the
/// configuration says; ids unique; grains' radii within the configured diameters, masses and
/// moments of inertia those of their radii; grains between the back faces (within
/// [`FACE_MARGIN`]) and no two closer than a cell grid allows (the overlaps themselves are
/// checked once the neighbour list is built, [`check_overlaps`]).
pub(crate) fn check_state(w: &World) -> Result<(), StateError> {
    let bad = |m: String| Err(StateError::Mismatch(m));
    let p = &w.particles;
    let c = &w.config;
    let s = &c.system;
    let finite3 = |v: &Vec3| v.iter().all(|x| x.is_finite());
    if let Some(k) = (0..p.len()).find(|&k| !finite3(&p.force[k]) || !finite3(&p.torque[k])) {
        return bad(format!("sphere {k}: a non-finite force or torque"));
    }
    if !(finite3(&w.top.force)
        && w.top.offsets.iter().all(finite3)
        && w.top.face_offset.is_finite())
    {
        return bad("the top plate's force, sphere offsets or face are not finite".into());
    }
    let l = &w.loads;
    if !(finite3(&l.bottom_contact)
        && finite3(&l.top_contact)
        && [l.bottom_face, l.top_face, l.spring, l.applied_load]
            .iter()
            .all(|x| x.is_finite()))
    {
        return bad("the loads of the last force pass are not finite".into());
    }
    if !(w.pressure.is_finite() && (0.0..=1e4).contains(&w.pressure)) {
        return bad(format!(
            "pressure {:e} is outside [0, 10⁴] k_m/d",
            w.pressure
        ));
    }
    let d = &w.drive;
    if !(d.spring_k.is_finite() && (0.0..=1e6).contains(&d.spring_k)) {
        return bad(format!(
            "drive spring {:e} is outside [0, 10⁶] k_m",
            d.spring_k
        ));
    }
    if !(d.velocity.is_finite() && d.velocity.abs() <= 10.0) {
        return bad(format!(
            "drive velocity {:e} is outside [−10, 10] d/time",
            d.velocity
        ));
    }
    if !(d.anchor_x.is_finite() && d.anchor_t.is_finite()) {
        return bad("the drive's tether is not finite".into());
    }
    if !(w.drag.is_finite() && (0.0..=1e3).contains(&w.drag)) {
        return bad(format!("drag {:e} is outside [0, 10³]", w.drag));
    }
    let pt = &w.perturbation;
    let amp = crate::engine::state::config::MAX_PERTURBATION_AMPLITUDE;
    let amps = [pt.amp_sin, pt.amp_comp, pt.target_sin, pt.target_comp];
    if !(pt.omega.is_finite()
        && pt.omega >= 0.0
        && pt.omega <= 1e3
        && pt.phase.is_finite()
        && pt.ramp_time.is_finite()
        && pt.ramp_time >= 0.0
        && pt.rate_sin.is_finite()
        && pt.rate_comp.is_finite()
        && amps
            .iter()
            .all(|a| a.is_finite() && (0.0..=amp).contains(a)))
    {
        return bad("the perturbation's ω, phase, amplitudes or ramp are out of range".into());
    }
    if !(0.0..=std::f64::consts::TAU).contains(&pt.phase)
        || pt.rate_sin.abs().max(pt.rate_comp.abs()) * w.dt() > amp
    {
        return bad(format!(
            "the perturbation's phase {:e} is outside [0, 2π] or its ramp changes the amplitude by more than {amp} in one step",
            pt.phase
        ));
    }
    if w.step >= MAX_STEP {
        return bad(format!("step {} is not below 2⁵³", w.step));
    }
    check_motion(w)?;
    if w.n_grains != s.n_grains {
        return bad(format!(
            "{} grains in the file, {} in its configuration",
            w.n_grains, s.n_grains
        ));
    }
    let n_top = p.len() - w.n_grains - w.n_bottom;
    if w.n_bottom == 0 || n_top != s.plate_spheres {
        return bad(format!(
            "plates of {} (bottom) and {} (top) spheres; the configuration's top plate has {}",
            w.n_bottom, n_top, s.plate_spheres
        ));
    }
    let mut ids = p.id.clone();
    ids.sort_unstable();
    if let Some(w2) = ids.windows(2).find(|w2| w2[0] == w2[1]) {
        return bad(format!("sphere id {} is used twice", w2[0]));
    }
    let (r_lo, r_hi) = (0.5 * s.min_grain_diameter(), 0.5 * s.max_grain_diameter());
    let tol = 1e-9;
    let (zb, zt) = (w.bottom.face_z, w.top.face_z());
    if !(zb.is_finite() && zt.is_finite() && zt > zb) {
        return bad(format!(
            "back faces at z = {zb} and {zt}: the top one must be above"
        ));
    }
    for g in 0..w.n_grains {
        let r = p.radius[g];
        if !(r >= r_lo * (1.0 - tol) && r <= r_hi * (1.0 + tol)) {
            return bad(format!(
                "grain {g}: radius {r} is outside the configured [{r_lo}, {r_hi}] d"
            ));
        }
        let m = s.grain_mass * (2.0 * r / s.grain_diameter).powi(3);
        if (p.mass[g] - m).abs() > 1e-9 * m {
            return bad(format!(
                "grain {g}: mass {} is not that of its radius ({m})",
                p.mass[g]
            ));
        }
        let inertia = 0.4 * p.mass[g] * r * r;
        if (p.inertia[g] - inertia).abs() > 1e-9 * inertia {
            return bad(format!(
                "grain {g}: moment of inertia {} is not 0.4 m r² = {inertia}",
                p.inertia[g]
            ));
        }
        if (p.inv_contact_mass[g] * p.mass[g] - 1.0).abs() > 1e-9 {
            return bad(format!("grain {g}: its contact mass is not its mass"));
        }
        let z = p.pos[g].z;
        if z < zb - FACE_MARGIN || z > zt + FACE_MARGIN {
            return bad(format!(
                "grain {g} at z = {z} lies outside the gap between the back faces ({zb} … {zt})"
            ));
        }
        let (x, y) = (p.pos[g].x, p.pos[g].y);
        if !(-tol..=w.bx.lx * (1.0 + tol)).contains(&x)
            || !(-tol..=w.bx.ly * (1.0 + tol)).contains(&y)
        {
            return bad(format!(
                "grain {g} at (x, y) = ({x}, {y}) is not wrapped into the box"
            ));
        }
    }
    // no cell of side d_min holds more than 4 grain centres (spheres of diameter ≥ d_min
    // overlapping by at most a tenth of a radius fit 2 at most), so the neighbour list that
    // comes next stays of the usual size
    let side = 2.0 * r_lo;
    let cells = |len: f64| ((len / side).floor() as usize).max(1);
    let (nx, ny) = (cells(w.bx.lx), cells(w.bx.ly));
    let nz = cells(zt - zb + 2.0 * FACE_MARGIN);
    if nx.saturating_mul(ny).saturating_mul(nz) <= 1 << 24 {
        let mut count = std::collections::HashMap::<usize, u32>::new();
        for g in 0..w.n_grains {
            let q = p.pos[g];
            let i = ((q.x / side) as usize).min(nx - 1);
            let j = ((q.y / side) as usize).min(ny - 1);
            let k = (((q.z - zb + FACE_MARGIN) / side) as usize).min(nz - 1);
            let e = count.entry((k * ny + j) * nx + i).or_insert(0);
            *e += 1;
            if *e > 4 {
                return bad(format!(
                    "more than 4 grain centres within one cell of {side} d (near grain {g}): the grains overlap"
                ));
            }
        }
    }
    Ok(())
}

/// Fastest motion a state may hold, as a share of the smallest grain radius per time step:
/// a sphere that moves a tenth of its radius in one step passes through the contact law's
/// overlaps faster than the law resolves them (a contact lasts about 50 steps at SPEC's dt).
const MAX_MOVE_PER_STEP: f64 = 0.1;

/// Velocities, forces and the drive's spring within what the time step resolves: every
/// sphere's and the top plate's speed below v_max = [`MAX_MOVE_PER_STEP`] r_min / dt, spin
/// below ω_max = [`MAX_MOVE_PER_STEP`] / dt, and every force (torque) below the one that
/// changes its body's velocity (spin) by v_max (ω_max) in one step; the spring's force below
/// the same bound on the top plate plus ten times the largest load, (1 + A_max) p L_x L_y.
/// The bottom plate's heights finite and its back face below its spheres' mean.
fn check_motion(w: &World) -> Result<(), StateError> {
    let bad = |m: String| Err(StateError::Mismatch(m));
    let (p, dt) = (&w.particles, w.dt());
    let r_min = 0.5 * w.config.system.min_grain_diameter();
    let v_max = MAX_MOVE_PER_STEP * r_min / dt;
    let spin_max = MAX_MOVE_PER_STEP / dt;
    for k in 0..p.len() {
        let (v, spin) = (p.vel[k].norm(), p.omega[k].norm());
        if !(v <= v_max && spin <= spin_max) {
            return bad(format!(
                "sphere {k}: speed {v:.3e} d/time or spin {spin:.3e} rad/time beyond what dt = {dt} resolves ({v_max:.3e}, {spin_max:.3e})"
            ));
        }
        let (f, torque) = (p.force[k].norm(), p.torque[k].norm());
        if !(f <= p.mass[k] * v_max / dt && torque <= p.inertia[k] * spin_max / dt) {
            return bad(format!(
                "sphere {k}: force {f:.3e} or torque {torque:.3e} would change its motion by more than dt = {dt} resolves in one step"
            ));
        }
    }
    let top = &w.top;
    let top_force = top.mass * v_max / dt;
    if !(top.vel.norm() <= v_max && top.force.norm() <= top_force) {
        return bad(format!(
            "the top plate's speed {:.3e} d/time or force {:.3e} is beyond what dt = {dt} resolves ({v_max:.3e}, {top_force:.3e})",
            top.vel.norm(),
            top.force.norm()
        ));
    }
    let a_max = crate::engine::state::config::MAX_PERTURBATION_AMPLITUDE;
    let load = (1.0 + a_max) * w.pressure * w.bx.lx * w.bx.ly;
    let spring = w.drive.spring_force(w.time(), top.pos.x);
    if spring.is_nan() || spring.abs() > top_force + 10.0 * load {
        return bad(format!(
            "the drive's tether pulls the top plate with {spring:.3e} k_m d, more than ten times the largest load {load:.3e} (and what dt resolves)"
        ));
    }
    let b = &w.bottom;
    if !(b.mean_z.is_finite() && b.face_z.is_finite() && b.face_z < b.mean_z) {
        return bad(format!(
            "the bottom plate's mean height {} and back face {} must be finite, the face below",
            b.mean_z, b.face_z
        ));
    }
    Ok(())
}

/// Largest tangential spring a contact history may hold [in units of the largest grain
/// diameter]: the Coulomb cap keeps |u_t| near μ |F_n| / k_t, about 10⁻² d in a sheared
/// state; a displacement of a whole diameter is no contact any more.
const MAX_HISTORY: f64 = 1.0;

/// Every contact history finite and within [`MAX_HISTORY`].
fn check_histories(cfg: &Config, hist: &[(u32, u32, Vec3)]) -> Result<(), StateError> {
    let bound = MAX_HISTORY * cfg.system.max_grain_diameter();
    match hist
        .iter()
        .find(|(_, _, u)| u.norm().is_nan() || u.norm() > bound)
    {
        Some((a, b, u)) => Err(StateError::Mismatch(format!(
            "the contact history of spheres {a} and {b} is {:e} d long (finite and at most {bound} d)",
            u.norm()
        ))),
        None => Ok(()),
    }
}

/// No two touching spheres overlap by more than [`MAX_OVERLAP`] of the smaller radius (on
/// the neighbour list just built).
fn check_overlaps(w: &World) -> Result<(), StateError> {
    let (p, nl) = (&w.particles, &w.neighbors);
    for k in 0..nl.len() {
        let (i, j) = (nl.pair_i[k] as usize, nl.pair_j[k] as usize);
        let dist = w.bx.min_image(p.pos[i] - p.pos[j]).norm();
        let overlap = nl.radsum[k] - dist;
        let r = p.radius[i].min(p.radius[j]);
        if overlap > MAX_OVERLAP * r {
            return Err(StateError::Mismatch(format!(
                "spheres {} and {} overlap by {overlap:.3} d, more than {MAX_OVERLAP} of a radius",
                p.id[i], p.id[j]
            )));
        }
    }
    Ok(())
}

/// Save a world to a file.
pub fn save(w: &World, path: &Path) -> Result<(), StateError> {
    std::fs::write(path, to_bytes(w))?;
    Ok(())
}

/// Largest state file read [bytes]: a state compresses its [`MAX_STATE_BYTES`] at least
/// twofold, so no real file comes near it.
pub(crate) const MAX_FILE_BYTES: u64 = MAX_STATE_BYTES as u64;

/// Load a world from a file, reading at most [`MAX_FILE_BYTES`] (a device or a huge file is
/// refused, not read until memory runs out).
pub fn load(path: &Path) -> Result<World, StateError> {
    from_bytes(&read_file(path)?)
}

/// A state file's bytes as they are on disk, at most [`MAX_FILE_BYTES`] of them, from a
/// regular file only (a device, a pipe or a huge file is refused, not read until memory runs
/// out or forever).
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, StateError> {
    // looked at before it is opened: opening a pipe would wait for a writer
    if !std::fs::metadata(path)?.is_file() {
        return Err(StateError::NotAState(format!(
            "{} is not a regular file",
            path.display()
        )));
    }
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(StateError::Corrupt(format!(
            "{} is larger than {} MB, more than any state",
            path.display(),
            MAX_FILE_BYTES / 1_000_000
        )));
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    //! Headers that lie about their counts, and bytes after the gzip stream: refused before
    //! anything is allocated from them.
    use super::*;
    use crate::engine::state::rng::Rng;

    /// The shipped state's inflated bytes, split into its header (JSON) and what follows it.
    fn parts() -> (serde_json::Value, Vec<u8>) {
        let w = crate::engine::io::shipped::default_world().expect("shipped state");
        let raw = inflate(&to_bytes(&w)).expect("inflate");
        let at = MAGIC.len() + 4;
        let hlen = u64::from_le_bytes(raw[at..at + 8].try_into().unwrap()) as usize;
        let header = serde_json::from_slice(&raw[at + 8..at + 8 + hlen]).unwrap();
        // the rest without the checksum
        (header, raw[at + 8 + hlen..raw.len() - 8].to_vec())
    }

    /// A state file of `header` and `rest`, with a correct checksum (as a forger writes it).
    fn forge(header: &serde_json::Value, rest: &[u8]) -> Vec<u8> {
        let h = serde_json::to_vec(header).unwrap();
        let mut raw = MAGIC.to_vec();
        raw.extend_from_slice(&VERSION.to_le_bytes());
        raw.extend_from_slice(&(h.len() as u64).to_le_bytes());
        raw.extend_from_slice(&h);
        raw.extend_from_slice(rest);
        let sum = fnv1a(&raw);
        raw.extend_from_slice(&sum.to_le_bytes());
        let mut e = GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(&raw).unwrap();
        e.finish().unwrap()
    }

    /// Counts near 2⁶⁴ that wrap a sum into the true total, a top plate of 2⁴⁰ or 2⁶²
    /// spheres, and 2 000 random count sets: every one is refused with an error (an
    /// allocation of their size would abort the process, which no test could survive), while
    /// the same bytes with the true counts restore.
    #[test]
    fn lying_counts_are_refused_before_anything_is_allocated() {
        let (header, rest) = parts();
        assert!(
            from_bytes(&forge(&header, &rest)).is_ok(),
            "the forger's own copy of the shipped state is refused"
        );
        let counts = ["n_grains", "n_bottom", "n_top", "n_histories"];
        let truth: Vec<u64> = counts
            .iter()
            .map(|k| header[*k].as_u64().unwrap())
            .collect();
        let total = truth[0] + truth[1] + truth[2];
        let mut cases: Vec<[u64; 4]> = vec![
            // the review's: n_bottom + n_top wraps to the true sum
            [
                truth[0],
                total.wrapping_sub(truth[0]).wrapping_sub(1 << 40),
                1 << 40,
                truth[3],
            ],
            [truth[0], truth[1], 1 << 62, truth[3]],
            [truth[0], truth[1], truth[2], u64::MAX],
            [truth[0], truth[1], truth[2], truth[3] + 1],
            [truth[0], truth[1] + 1, truth[2], truth[3]],
            [u64::MAX, truth[1], truth[2], truth[3]],
            [truth[0], 0, truth[2], truth[3]],
        ];
        let mut rng = Rng::new(40);
        for _ in 0..2000 {
            let mut c = [truth[0], truth[1], truth[2], truth[3]];
            let k = (rng.next_u64() % 4) as usize;
            c[k] = match rng.next_u64() % 4 {
                0 => rng.next_u64(),
                1 => rng.next_u64() >> (rng.next_u64() % 64),
                2 => c[k].wrapping_add(1 + rng.next_u64() % 8),
                _ => c[k].wrapping_sub(1 + rng.next_u64() % 8),
            };
            if c != [truth[0], truth[1], truth[2], truth[3]] {
                cases.push(c);
            }
        }
        for c in cases {
            let mut h = header.clone();
            for (k, v) in counts.iter().zip(c) {
                h[*k] = v.into();
            }
            assert!(
                from_bytes(&forge(&h, &rest)).is_err(),
                "counts {c:?} accepted"
            );
        }
    }

    /// A contact history of NaN, infinity or 10³⁰⁰ d (the last rows before the checksum) is
    /// refused, naming the history.
    #[test]
    fn unphysical_contact_histories_are_refused() {
        let (header, rest) = parts();
        let n = header["n_histories"].as_u64().unwrap() as usize;
        assert!(n > 0, "the shipped state has no contacts");
        for bad in [f64::NAN, f64::INFINITY, 1e300] {
            let mut r = rest.clone();
            // the u_t.x of the first history: after its two ids
            let at = r.len() - n * HISTORY_BYTES + 8;
            r[at..at + 8].copy_from_slice(&bad.to_le_bytes());
            let e = from_bytes(&forge(&header, &r)).expect_err("history accepted");
            assert!(e.to_string().contains("contact history"), "{bad}: {e}");
        }
    }

    /// The class of states the review crafted: a field of motion, load, drive, perturbation
    /// or clock set to NaN, ±∞, 10³⁰⁰ or a value just past its bound (a grain at 10¹⁵
    /// d/time, the top plate at 10¹² d/time, a step of 2⁵³), written as a file with a right
    /// checksum and read back: every one is refused, and the unchanged world restores.
    #[test]
    fn unphysical_states_of_every_kind_are_refused() {
        use crate::engine::World;
        let w0 = crate::engine::io::shipped::default_world().expect("shipped state");
        from_bytes(&to_bytes(&w0)).expect("the shipped state restores");
        let (nan, inf) = (f64::NAN, f64::INFINITY);
        type Mutate = fn(&mut World, f64);
        let fields: &[(&str, Mutate, &[f64])] = &[
            (
                "grain v_x",
                |w, v| w.particles.vel[0].x = v,
                &[nan, inf, -inf, 1e300, 1e15],
            ),
            (
                "grain spin",
                |w, v| w.particles.omega[3].y = v,
                &[nan, inf, 1e300, 1e9],
            ),
            (
                "grain force",
                |w, v| w.particles.force[5].z = v,
                &[nan, -inf, 1e300, 1e12],
            ),
            (
                "grain torque",
                |w, v| w.particles.torque[5].x = v,
                &[nan, 1e300],
            ),
            (
                "grain z",
                |w, v| w.particles.pos[7].z = v,
                &[nan, 1e300, -1e300],
            ),
            (
                "grain x",
                |w, v| w.particles.pos[7].x = v,
                &[nan, inf, 1e300, -5.0],
            ),
            (
                "top plate v_z",
                |w, v| w.top.vel.z = v,
                &[nan, inf, 1e300, 1e12],
            ),
            (
                "top plate force",
                |w, v| w.top.force.x = v,
                &[nan, inf, 1e300, 1e12],
            ),
            ("top plate z", |w, v| w.top.pos.z = v, &[nan, inf, -1e300]),
            (
                "bottom mean_z",
                |w, v| w.bottom.mean_z = v,
                &[nan, inf, -inf, -1e300],
            ),
            ("bottom face", |w, v| w.bottom.face_z = v, &[nan, 1e300]),
            (
                "tether anchor_x",
                |w, v| w.drive.anchor_x = v,
                &[nan, inf, 1e300, -1e300],
            ),
            (
                "drive velocity",
                |w, v| w.drive.velocity = v,
                &[nan, 1e300, 11.0],
            ),
            ("pressure", |w, v| w.pressure = v, &[nan, -1.0, 1e300]),
            (
                "perturbation phase",
                |w, v| w.perturbation.phase = v,
                &[nan, inf, 7.0, -1.0],
            ),
            (
                "perturbation ω",
                |w, v| w.perturbation.omega = v,
                &[nan, -1.0, 1e300],
            ),
            (
                "perturbation amplitude",
                |w, v| w.perturbation.amp_comp = v,
                &[nan, 0.5, -0.1],
            ),
            (
                "step",
                |w, v| w.step = v as u64,
                &[9007199254740992.0, 1.8e19],
            ),
        ];
        let mut cases = 0;
        for (name, mutate, values) in fields {
            for &v in *values {
                let mut w = w0.clone();
                mutate(&mut w, v);
                let bytes = to_bytes(&w);
                assert!(
                    from_bytes(&bytes).is_err(),
                    "a state with {name} = {v:e} was accepted"
                );
                cases += 1;
            }
        }
        assert!(cases > 60, "{cases}");
    }

    /// A second gzip member or garbage after the stream is refused, naming it.
    #[test]
    fn bytes_after_the_gzip_stream_are_refused() {
        let w = crate::engine::io::shipped::default_world().expect("shipped state");
        let good = to_bytes(&w);
        for tail in [b"x".to_vec(), good.clone()] {
            let mut bytes = good.clone();
            bytes.extend_from_slice(&tail);
            let e = from_bytes(&bytes).expect_err("trailing bytes accepted");
            assert!(e.to_string().contains("after the gzip stream"), "{e}");
        }
    }
}
