//! Export of a world to LAMMPS: a data file (`fault.data`) and input decks (`in.fault-lab`, and
//! `in.replica` for the replica protocol) that run the same model from the same state.
//!
//! Every configuration field is accounted for in [`EXPORT_FIELDS`]: carried by the data file,
//! carried by the deck, without effect on the dynamics of a continued run, or refused when it
//! is not at a value LAMMPS (the Debian build, 29 Sep 2021) can reproduce. A unit test walks
//! the configuration's fields against that table, so a field added later cannot be forgotten.
//!
//! What no data file carries: the contact histories (tangential springs). The deck starts
//! them at zero, as any `read_data` does; `World::forget_contact_histories` gives fault-lab
//! the same start, which is how the two are compared.

use crate::engine::state::config::Config;
use crate::engine::state::particles::{Body, Vec3};
use crate::engine::state::plates::Perturbation;
use crate::engine::World;
use anyhow::{bail, Result};
use std::fmt::Write as _;
use std::path::Path;

/// How the export treats one configuration field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FieldExport {
    /// Carried by the data file (positions, radii, masses, box).
    DataFile,
    /// Carried by the deck (pair style, fixes, variables).
    Deck,
    /// Does not change the dynamics of a continued run (preparation, measurements, speed).
    NoDynamics,
    /// Refused at the values LAMMPS has no equivalent for (see `refusal`).
    Refused,
    /// Refused at the values LAMMPS has no exact equivalent for, or exported approximately
    /// when asked (`ExportOptions::approximate_history`).
    Approximate,
}

/// Every leaf field of [`Config`] (dotted path) and how the export treats it.
pub(crate) const EXPORT_FIELDS: &[(&str, FieldExport)] = &[
    ("seed", FieldExport::NoDynamics),
    ("system.n_grains", FieldExport::DataFile),
    ("system.lx", FieldExport::DataFile),
    ("system.ly", FieldExport::DataFile),
    ("system.grain_diameter", FieldExport::DataFile),
    ("system.grain_mass", FieldExport::DataFile),
    ("system.polydispersity", FieldExport::DataFile),
    ("system.plate_spheres", FieldExport::DataFile),
    ("system.plate_sphere_diameter", FieldExport::DataFile),
    ("system.plate_roughness", FieldExport::DataFile),
    ("system.top_plate_mass", FieldExport::DataFile),
    ("system.top_plate_y_fixed", FieldExport::Deck),
    ("contact.law", FieldExport::Deck),
    ("contact.kn", FieldExport::Deck),
    ("contact.kt", FieldExport::Deck),
    ("contact.gamma_n", FieldExport::Deck),
    ("contact.gamma_t", FieldExport::Deck),
    ("contact.mu", FieldExport::Deck),
    ("contact.clip_attractive", FieldExport::Refused),
    ("contact.back_face_stiffness", FieldExport::Deck),
    ("contact.history_rescale", FieldExport::Approximate),
    ("drive.spring_k", FieldExport::Deck),
    ("drive.velocity", FieldExport::Deck),
    ("drive.pressure", FieldExport::Deck),
    ("integration.dt", FieldExport::Deck),
    ("integration.skin", FieldExport::Deck),
    ("integration.inner_skin", FieldExport::NoDynamics),
    ("perturbation.enabled", FieldExport::Deck),
    ("perturbation.form", FieldExport::Deck),
    ("perturbation.amplitude", FieldExport::Deck),
    ("perturbation.omega", FieldExport::Deck),
    ("perturbation.ramp_time", FieldExport::Deck),
    ("slips.start_factor", FieldExport::NoDynamics),
    ("slips.end_factor", FieldExport::NoDynamics),
    ("slips.stick_factor", FieldExport::NoDynamics),
    ("slips.merge_gap", FieldExport::NoDynamics),
    ("slips.failure_min_dmu", FieldExport::NoDynamics),
    ("slips.failure_min_dx", FieldExport::NoDynamics),
    ("preparation.lattice_spacing_z", FieldExport::NoDynamics),
    ("preparation.lattice_jitter", FieldExport::NoDynamics),
    ("preparation.initial_velocity", FieldExport::NoDynamics),
    ("preparation.drag", FieldExport::NoDynamics),
    ("preparation.drag_time", FieldExport::NoDynamics),
    ("preparation.settle_time", FieldExport::NoDynamics),
    ("preparation.preshear_k", FieldExport::NoDynamics),
    ("preparation.preshear_velocity", FieldExport::NoDynamics),
    ("preparation.preshear_time", FieldExport::NoDynamics),
    ("preparation.max_gap", FieldExport::NoDynamics),
];

/// What to write besides the data file and the continuation deck.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExportOptions {
    /// Export a state with `contact.history_rescale = true` although LAMMPS'
    /// `gran/hooke/history` only projects the history (the deck's header says so; measured
    /// from the anchor's start: 4.5e-7 d in plate x over 5 time units).
    pub approximate_history: bool,
    /// Also write `in.replica`: the replica protocol (drive stopped after `steps`, grain
    /// velocities and their autocorrelation every `every` steps for `window_steps`).
    pub replica: bool,
}

/// Values of the replica deck's variables that `in.replica` uses by default.
pub(crate) const REPLICA_DEFAULTS: (u64, u64, u64) = (0, 20, 40_000);

fn field_value(cfg: &Config, path: &str) -> serde_json::Value {
    let mut v = serde_json::to_value(cfg).unwrap_or(serde_json::Value::Null);
    for part in path.split('.') {
        v = v.get(part).cloned().unwrap_or(serde_json::Value::Null);
    }
    v
}

/// Why a `Refused` or `Approximate` field cannot be exported at its value (None: it can).
fn refusal(cfg: &Config, path: &str, opts: &ExportOptions) -> Option<&'static str> {
    match path {
        "contact.clip_attractive" => cfg
            .contact
            .clip_attractive
            .then_some("LAMMPS' gran/hooke/history has no clipping of attractive normal forces"),
        "contact.history_rescale" => (cfg.contact.history_rescale && !opts.approximate_history)
            .then_some(
                "LAMMPS' gran/hooke/history projects the tangential history into the new \
                 tangent plane without restoring its length; export with \
                 `--approximate-history` to accept that difference (measured from the \
                 anchor's start: 4.5e-7 d in plate x over 5 time units), or set \
                 contact.history_rescale=false for the same equations in both programs",
            ),
        _ => Some("LAMMPS has no equivalent in the exported deck"),
    }
}

/// Refuse what the deck cannot reproduce; the error names the field.
pub(crate) fn check_exportable(world: &World, opts: &ExportOptions) -> Result<()> {
    for &(path, how) in EXPORT_FIELDS {
        if !matches!(how, FieldExport::Refused | FieldExport::Approximate) {
            continue;
        }
        if let Some(why) = refusal(&world.config, path, opts) {
            bail!(
                "cannot export `{path}` = {}: {why}",
                field_value(&world.config, path)
            );
        }
    }
    if world.drag > 0.0 {
        bail!(
            "cannot export a state inside the preparation's drag stage (drag {} per unit mass): \
             the deck has no viscous drag; export the prepared state",
            world.drag
        );
    }
    let ng = world.n_grains;
    let plates = &world.particles.radius[ng..];
    if plates.iter().any(|&r| r != plates[0]) {
        bail!("plate spheres of different diameters: the data file's plates have one diameter");
    }
    Ok(())
}

/// Write `fault.data` and `in.fault-lab` (and `in.replica` if asked) for `world` into `dir`.
/// Run with `lmp -in in.fault-lab -var steps N` (plate signals every 100 steps in
/// `plate_lammps.csv`). Refuses, naming the field, what LAMMPS cannot reproduce
/// ([`check_exportable`]).
pub fn export(world: &World, dir: &Path, opts: &ExportOptions) -> Result<()> {
    check_exportable(world, opts)?;
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("fault.data"), data_file(world))?;
    let setup = deck_setup(world);
    let mut main = setup.clone();
    main.push_str("variable steps index 5000\nrun ${steps}\n");
    std::fs::write(dir.join("in.fault-lab"), main)?;
    if opts.replica {
        std::fs::write(dir.join("in.replica"), setup + &replica_tail())?;
    }
    Ok(())
}

/// The top plate's unwrapped sphere position and its image flags.
fn top_sphere(world: &World, k: usize) -> (Vec3, [i32; 2]) {
    let (lx, ly) = (world.bx.lx, world.bx.ly);
    let u = world.top.pos + world.top.offsets[k - world.n_grains - world.n_bottom];
    let (ix, iy) = ((u.x / lx).floor(), (u.y / ly).floor());
    (
        Vec3::new(u.x - ix * lx, u.y - iy * ly, u.z),
        [ix as i32, iy as i32],
    )
}

/// The data file: atom_style sphere, types 1 grains, 2 bottom, 3 top; each sphere's own
/// diameter and density (the top plate's spheres share its mass M equally), image flags so
/// that the top plate's centre of mass is the world's, velocities and angular velocities.
fn data_file(world: &World) -> String {
    let p = &world.particles;
    let (lx, ly) = (world.bx.lx, world.bx.ly);
    let ntop = world.top.offsets.len();
    let zlo = world.bottom.face_z - 2.0;
    let zhi = world.top.face_z() + 15.0;
    let volume = |k: usize| std::f64::consts::PI / 6.0 * (2.0 * p.radius[k]).powi(3);
    let mut d = String::new();
    let _ = writeln!(
        d,
        "LAMMPS data file written by fault-lab, timestep = {}\n",
        world.step
    );
    let _ = writeln!(d, "{} atoms\n3 atom types\n", p.len());
    let _ = writeln!(
        d,
        "0 {lx:e} xlo xhi\n0 {ly:e} ylo yhi\n{zlo:e} {zhi:e} zlo zhi\n\nAtoms # sphere\n"
    );
    for k in 0..p.len() {
        let (kind, pos, img, mass) = match p.body[k] {
            Body::Grain => (1, p.pos[k], p.image[k], p.mass[k]),
            Body::Bottom => (2, p.pos[k], [0, 0], p.mass[k]),
            Body::Top => {
                let (pos, img) = top_sphere(world, k);
                (3, pos, img, world.top.mass / ntop as f64)
            }
        };
        let _ = writeln!(
            d,
            "{} {kind} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {} {} 0",
            k + 1,
            2.0 * p.radius[k],
            mass / volume(k),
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
    d
}

/// One amplitude of the perturbation as a LAMMPS formula of the time `v_tt`: it moves from
/// its current value towards its target at the ramp's rate, as `Perturbation::advance` does.
fn amplitude_formula(now: f64, target: f64, rate: f64, t0: f64) -> String {
    if now == target {
        format!("{now:e}")
    } else if !rate.is_finite() || rate <= 0.0 {
        format!("{target:e}")
    } else {
        let ramp = (target - now).abs() / rate;
        // min(1, u) with u = (t − t₀)/ramp, in the comparison arithmetic of LAMMPS formulas
        let u = format!("((v_tt-{t0:e})/{ramp:e})");
        format!("({now:e}+({:e})*(({u}<1.0)*{u}+({u}>=1.0)))", target - now)
    }
}

/// The load F_n(t) = p₀ Lx Ly (1 + a_sin sin φ + a_comp (1 − cos φ)/2), φ = φ₀ + ω (t − t₀).
fn load_formula(world: &World) -> String {
    let f0 = world.pressure * world.bx.lx * world.bx.ly;
    let p: &Perturbation = &world.perturbation;
    if !p.is_active() {
        return format!("{f0:e}");
    }
    let t0 = world.time();
    let a_sin = amplitude_formula(p.amp_sin, p.target_sin, p.rate_sin, t0);
    let a_comp = amplitude_formula(p.amp_comp, p.target_comp, p.rate_comp, t0);
    format!(
        "{f0:e}*(1.0+{a_sin}*sin({:e}+{:e}*(v_tt-{t0:e}))+{a_comp}*0.5*(1.0-cos({:e}+{:e}*(v_tt-{t0:e}))))",
        p.phase, p.omega, p.phase, p.omega
    )
}

/// The deck up to (not including) its `run`: model, state, loads, outputs.
fn deck_setup(world: &World) -> String {
    let c = &world.config;
    let dt = world.dt();
    let t = world.time();
    let tether = world.drive.tether_x(t);
    let ntop = world.top.offsets.len();
    let kf = c.contact.back_face_stiffness();
    let ytop = if world.top.y_fixed { "off" } else { "on" };
    let mut deck = String::new();
    let _ = writeln!(
        deck,
        "# LAMMPS deck written by fault-lab {} for the state at t = {t} (step {}).",
        env!("CARGO_PKG_VERSION"),
        world.step
    );
    deck.push_str(
        "# The same model as fault-lab's configuration: gran/hooke/history contacts, frozen bottom\n\
         # plate, rigid top plate of mass M (its spheres share M) pressed by the load and pulled\n\
         # by the spring, flat frictionless back faces acting on each grain by its own radius.\n\
         # What the data file cannot carry: the contact histories (tangential springs). They\n\
         # start at zero here, as with any read_data; in a stick phase the released tangential\n\
         # forces can trigger a slip that the original run would not have had. fault-lab starts\n\
         # the same way with `--zero-histories` (for comparisons).\n",
    );
    if c.contact.history_rescale {
        deck.push_str(
            "# APPROXIMATE: the state uses contact.history_rescale = true (the history keeps its\n\
             # length when rotated into the tangent plane); gran/hooke/history only projects it.\n",
        );
    }
    deck.push_str("# Run: lmp -in in.fault-lab -var steps N (plate signals in plate_lammps.csv)\n");
    deck.push_str("variable every index 100\n\n");
    deck.push_str("units lj\natom_style sphere\natom_modify map array\nboundary p p f\nprocessors * * 1\nnewton off\ncomm_modify vel yes\n");
    deck.push_str("read_data fault.data\n");
    let _ = writeln!(deck, "reset_timestep {}", world.step);
    deck.push_str("group grains type 1\ngroup bottom type 2\ngroup top type 3\n");
    let _ = writeln!(
        deck,
        "pair_style gran/{}/history {:e} {:e} {:e} {:e} {:e} 1\npair_coeff * *",
        match c.contact.law {
            crate::engine::state::config::ContactModel::Hooke => "hooke",
            crate::engine::state::config::ContactModel::Hertz => "hertz",
        },
        c.contact.kn,
        c.contact.kt(),
        c.contact.gamma_n,
        c.contact.gamma_t,
        c.contact.mu
    );
    let _ = writeln!(deck, "neighbor {} bin", c.integration.skin);
    deck.push_str("neigh_modify delay 0 every 1 check yes exclude group bottom bottom exclude group top top exclude group bottom top\n");
    let _ = writeln!(deck, "timestep {dt:e}");
    let _ = writeln!(deck, "variable tt equal step*{dt:e}");
    deck.push_str("# top-plate centre of mass from fix rigid (unwrapped x)\n");
    deck.push_str(
        "variable xcf equal f_plate[1][1]+f_plate[1][13]*lx\nvariable zcf equal f_plate[1][3]\n",
    );
    let _ = writeln!(
        deck,
        "# back faces: bottom at z = {:e}, top {:e} above the plate's centre of mass",
        world.bottom.face_z, world.top.face_offset
    );
    let _ = writeln!(deck, "variable zwt equal v_zcf+{:e}", world.top.face_offset);
    let _ = writeln!(
        deck,
        "compute rad grains property/atom radius\nvariable fbf atom {kf:e}*({zb:e}+c_rad-z)*(z<{zb:e}+c_rad)",
        zb = world.bottom.face_z
    );
    let _ = writeln!(
        deck,
        "variable ftf atom -{kf:e}*(z+c_rad-v_zwt)*(z>v_zwt-c_rad)"
    );
    deck.push_str("variable ff atom v_fbf+v_ftf\ncompute ftop grains reduce sum v_ftf\n");
    let _ = writeln!(deck, "# load p(t) Lx Ly (with the perturbation, if on)");
    let _ = writeln!(deck, "variable Fn equal {}", load_formula(world));
    let _ = writeln!(
        deck,
        "variable xt equal {tether:e}+{:e}*(v_tt-{t:e})",
        world.drive.velocity
    );
    let _ = writeln!(
        deck,
        "variable Fs equal {:e}*(v_xt-v_xcf)",
        world.drive.spring_k
    );
    let _ = writeln!(
        deck,
        "variable fxa equal v_Fs/{ntop}\nvariable fza equal (-v_Fn-c_ftop)/{ntop}"
    );
    deck.push_str("compute keg grains ke\n");
    deck.push_str("fix fz bottom freeze\nfix ig grains nve/sphere\nfix faces grains addforce 0.0 0.0 v_ff\nfix load top addforce v_fxa 0.0 v_fza\n");
    let _ = writeln!(
        deck,
        "fix plate top rigid single force * on {ytop} on torque * off off off"
    );
    deck.push_str("variable xc equal xcm(top,x)\nvariable zc equal xcm(top,z)\n");
    deck.push_str("fix out all print ${every} \"$(v_tt:%.4f),$(v_xc:%.10f),$(v_zc:%.10f),$(v_Fs:%.10f),$(c_keg:%.10e)\" file plate_lammps.csv screen no title \"t,x_top,z_top,spring_force,kinetic_energy\"\n");
    deck.push_str("thermo_style custom step v_tt c_keg v_xc v_zc v_Fs\nthermo_modify norm no flush yes\nthermo 1000\n");
    deck
}

/// The replica protocol after the set-up: run `steps`, stop the tether where it is (V = 0,
/// spring and load kept, as `analysis::spectrum::replica_spectrum`), then record the grains'
/// velocities and C(τ) = Σ v_i(0)·v_i(τ) / Σ v_i(0)² every `every` steps for `wsteps`.
fn replica_tail() -> String {
    let (steps, every, wsteps) = REPLICA_DEFAULTS;
    let mut s = String::new();
    s.push_str(
        "# Replica protocol: lmp -in in.replica -var steps N -var vevery K -var wsteps W\n\
         # (defaults: from the exported state, every 20 steps = 0.02, window 40 000 steps = 40).\n\
         # Writes replica_correlation.csv (t, tau, C) and replica_velocities.dump (id vx vy vz).\n",
    );
    let _ = writeln!(
        s,
        "variable steps index {steps}\nvariable vevery index {every}\nvariable wsteps index {wsteps}"
    );
    s.push_str("run ${steps}\n");
    s.push_str("# stop the drive: the tether stays where it is now\n");
    s.push_str(
        "variable xstop equal $(v_xt:%.17g)\nvariable xt delete\nvariable xt equal v_xstop\n",
    );
    s.push_str("variable t0 equal $(v_tt:%.10f)\n");
    s.push_str("compute vacf grains vacf\n# C(0): a zero-step run whose thermo output evaluates the VACF at the replica's start\nthermo_style custom step c_vacf[4]\nrun 0 post no\nvariable c equal c_vacf[4]/$(c_vacf[4]:%.17g)\nthermo_style custom step v_tt c_keg v_xc v_zc v_Fs\n");
    s.push_str("variable tau equal v_tt-v_t0\n");
    s.push_str("fix corr all print ${vevery} \"$(v_t0:%.6f),$(v_tau:%.6f),$(v_c:%.12e)\" file replica_correlation.csv screen no title \"t,tau,c\"\n");
    s.push_str("dump vel grains custom ${vevery} replica_velocities.dump id vx vy vz\ndump_modify vel sort id format float %.12e\n");
    s.push_str("run ${wsteps}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leaves(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    leaves(x, &p, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }

    /// The table names every leaf field of the configuration, once: a field added to
    /// `Config` fails this test until its export is decided.
    #[test]
    fn every_config_field_has_an_export_decision() {
        let mut fields = Vec::new();
        leaves(
            &serde_json::to_value(Config::default()).unwrap(),
            "",
            &mut fields,
        );
        fields.sort();
        let mut table: Vec<String> = EXPORT_FIELDS.iter().map(|e| e.0.to_string()).collect();
        table.sort();
        let before = table.len();
        table.dedup();
        assert_eq!(before, table.len(), "a field is listed twice");
        assert_eq!(fields, table, "config fields and EXPORT_FIELDS differ");
    }

    #[test]
    fn ramp_formula_reaches_the_target_at_the_ramp_time() {
        // a = 0.25 + 0.5 min(1, (t − 5)/2): 0.25 at t = 5, 0.75 from t = 7 on
        let f = amplitude_formula(0.25, 0.75, 0.25, 5.0);
        let u = "((v_tt-5e0)/2e0)";
        assert_eq!(f, format!("(2.5e-1+(5e-1)*(({u}<1.0)*{u}+({u}>=1.0)))"));
        assert_eq!(amplitude_formula(0.5, 0.5, 0.0, 5.0), "5e-1");
        assert_eq!(amplitude_formula(0.0, 0.5, f64::INFINITY, 5.0), "5e-1");
    }
}
