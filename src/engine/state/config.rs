//! Configuration of the fault model: every parameter of `SPEC.md`, with its default, its unit
//! and its validation.
//!
//! Units throughout: mass in grain mass `m`, length in grain diameter `d`, time in
//! `sqrt(m/k_m)` (k_m = drive-spring stiffness). So m = d = k_m = 1 in the defaults.
//!
//! A configuration is read from TOML or JSON (unknown keys are refused), may be changed by
//! `section.key=value` overrides, and is checked by [`Config::validate`], whose errors name the
//! field and the allowed range. Nothing here knows about the simulation state.

use crate::engine::shown;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A configuration value outside its allowed range, or a malformed configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid config `{field}`: {message}")]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `integration.dt`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl ConfigError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The whole model configuration. Defaults are SPEC's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Seed of the random number generator used by preparation (plate roughness, lattice
    /// jitter, initial velocities). Same config and seed give the same trajectory.
    pub seed: u64,
    pub system: SystemConfig,
    pub contact: ContactConfig,
    pub drive: DriveConfig,
    pub integration: IntegrationConfig,
    pub perturbation: PerturbationConfig,
    pub slips: SlipConfig,
    pub preparation: PreparationConfig,
}

/// Geometry and inertia of grains and plates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SystemConfig {
    /// Number of mobile grains N (default 1100: gap between plate mean heights ≈ 10.2 d).
    pub n_grains: usize,
    /// Periodic box length along the drive, x [d] (default 20).
    pub lx: f64,
    /// Periodic box length across the drive, y [d] (default 5).
    pub ly: f64,
    /// Mean grain diameter [d] (default 1).
    pub grain_diameter: f64,
    /// Mass of a grain of mean diameter [m] (default 1). Mass scales as diameter³.
    pub grain_mass: f64,
    /// Polydispersity: diameters uniform in mean·(1 ± polydispersity) (default 0, range [0, 0.3]).
    pub polydispersity: f64,
    /// Spheres per plate (default Lx·Ly/d² = 100).
    pub plate_spheres: usize,
    /// Diameter of plate spheres [d] (default 1).
    pub plate_sphere_diameter: f64,
    /// Plate roughness: each plate sphere is shifted by δz uniform in [0, roughness] [d] (default 0.5).
    pub plate_roughness: f64,
    /// Top-plate mass M [m] (default: the sum of its spheres' masses, 100).
    pub top_plate_mass: Option<f64>,
    /// Hold the top plate's y fixed (default false: it translates in x, y and z).
    pub top_plate_y_fixed: bool,
}

/// The contact law's form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ContactModel {
    /// Linear spring-dashpot (SPEC; LAMMPS' `gran/hooke/history`).
    #[default]
    Hooke,
    /// Every force term scaled by sqrt(δ R_eff) (LAMMPS' `gran/hertz/history`): k_n is then in
    /// k_m/d^{3/2}.
    Hertz,
}

/// The spring-dashpot contact law with tangential history (Silbert et al. 2001).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactConfig {
    /// Form of the law: "hooke" (default, SPEC's) or "hertz".
    pub law: ContactModel,
    /// Normal stiffness k_n [k_m] (default 2000).
    pub kn: f64,
    /// Tangential stiffness k_t [k_m] (default 2/7 k_n).
    pub kt: Option<f64>,
    /// Normal damping γ_n [sqrt(k_m/m)], per unit effective mass (default 50).
    pub gamma_n: f64,
    /// Tangential damping γ_t [sqrt(k_m/m)], per unit effective mass (default γ_n/2 = 25; 0 allowed).
    pub gamma_t: f64,
    /// Coulomb friction coefficient μ (default 0.5).
    pub mu: f64,
    /// Clip a net attractive normal force to zero (default false, as LAMMPS).
    pub clip_attractive: bool,
    /// Stiffness of the flat frictionless back faces behind the plates [k_m] (default k_n).
    pub back_face_stiffness: Option<f64>,
    /// Keep the tangential displacement's length when rotating it into the new tangent plane
    /// (default true, SPEC's choice and LAMMPS' newer code); false projects without rescaling,
    /// as LAMMPS' `gran/hooke/history` of 2021 (used for the cross-check).
    pub history_rescale: bool,
}

/// Confinement and drive of the top plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Drive-spring stiffness k_m [k_m] (default 1).
    pub spring_k: f64,
    /// Pulling velocity V of the spring's far end [d/sqrt(m/k_m)] (default 0.01).
    pub velocity: f64,
    /// Confining pressure p₀ on the top plate [k_m/d] (default 1).
    pub pressure: f64,
}

/// Time integration and neighbour search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegrationConfig {
    /// Time step [sqrt(m/k_m)] (default 1e-3; at most contact time / 10).
    pub dt: f64,
    /// Verlet-list skin [d] of the outer list, built from a cell list (default 0.1; the
    /// LAMMPS deck uses 0.25). It sets only the speed (listed pairs against rebuilds), never
    /// the trajectory: the pairs are summed in a fixed order whatever else the list holds.
    pub skin: f64,
    /// Inner skin [d] (default 0.015): the contact pass works on the pairs of the outer list
    /// within R_i + R_j + inner_skin, refreshed from it whenever a grain has moved
    /// inner_skin/2 (a full build only when the outer list no longer covers them). At or
    /// above `skin`: one level. Like `skin`, it never changes the trajectory.
    pub inner_skin: f64,
}

/// Shape of the periodic pressure perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum PerturbationForm {
    /// p = p₀ (1 + A sin φ).
    Sin,
    /// p = p₀ (1 + A (1 − cos φ)/2), never below p₀ (the paper's choice).
    #[default]
    Compressive,
}

impl std::str::FromStr for PerturbationForm {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sin" => Ok(Self::Sin),
            "compressive" => Ok(Self::Compressive),
            other => Err(ConfigError::new(
                "perturbation.form",
                format!("must be \"sin\" or \"compressive\" (got {other:?})"),
            )),
        }
    }
}

impl std::fmt::Display for PerturbationForm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Sin => "sin",
            Self::Compressive => "compressive",
        })
    }
}

/// Impact speed [d/time] at which the Hertzian law's contact time bounds the time step: the
/// contact shortens as v^{-1/5}; grains here move at most ~0.1 d/time (slips, preparation),
/// so 1 leaves a margin.
pub(crate) const HERTZ_REFERENCE_SPEED: f64 = 1.0;

/// Largest number of grains a configuration may ask for (a fault 100 times the shipped one's
/// length, `--tile 100`, has 110 000).
pub(crate) const MAX_GRAINS: usize = 120_000;
/// Largest number of spheres per plate.
pub(crate) const MAX_PLATE_SPHERES: usize = 40_000;
/// Largest box side Lx or Ly [d] (a fault 100 times the shipped one's length has L_x = 2 000).
pub(crate) const MAX_BOX: f64 = 2_000.0;
/// Largest duration of one preparation stage [time].
pub(crate) const MAX_PREPARATION_TIME: f64 = 10_000.0;

/// Largest allowed relative perturbation amplitude A.
pub(crate) const MAX_PERTURBATION_AMPLITUDE: f64 = 0.2;

/// Periodic normal-pressure perturbation on the top plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationConfig {
    /// Apply the perturbation from the start (default false).
    pub enabled: bool,
    /// Form of the perturbation (default compressive).
    pub form: PerturbationForm,
    /// Relative amplitude A (default 0.05, range [0, 0.2]).
    pub amplitude: f64,
    /// Angular frequency ω [rad per time unit] (default: ω_AF from the measured Lz).
    pub omega: Option<f64>,
    /// Time over which a change of amplitude or form is ramped, so p has no jump
    /// [time units] (default 1).
    pub ramp_time: f64,
}

/// Slip detector thresholds, in units of the drive velocity V.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlipConfig {
    /// A slip starts when the top-plate x velocity exceeds start_factor·V (default 2).
    pub start_factor: f64,
    /// A slip ends when the top-plate x velocity falls below end_factor·V (default 1).
    pub end_factor: f64,
    /// The plate counts as stuck when |v_x| < stick_factor·V (default 0.1).
    pub stick_factor: f64,
    /// A slip that starts again within this time of its end is one slip [time] (default
    /// 0.5: five plate samples). A light plate's velocity noise crosses V and 2V within one
    /// or two samples; stick phases last tens to hundreds of time units. 0: SPEC's bare rule.
    pub merge_gap: f64,
    /// A slip is a failure (a macroscopic slip) when its friction drop Δμ = μ(start) −
    /// μ(end) reaches this (default 0.004) and its size reaches `failure_min_dx`; any other
    /// slip is a micro-slip. Both thresholds lie in the gap of the presets' event
    /// distributions (docs/model.md, "Failures and micro-slips").
    pub failure_min_dmu: f64,
    /// A failure moves the top plate at least this far [d] (default 0.6).
    pub failure_min_dx: f64,
}

/// Preparation protocol (as the reference LAMMPS deck).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreparationConfig {
    /// Vertical spacing of the loose initial lattice [d] (default 1.15).
    pub lattice_spacing_z: f64,
    /// Random jitter of lattice sites, uniform in ±jitter [d] (default 0.05).
    pub lattice_jitter: f64,
    /// Standard deviation of initial grain velocities [d/time] (default 0.05).
    pub initial_velocity: f64,
    /// Viscous drag per unit mass during the first compression stage [1/time] (default 2).
    pub drag: f64,
    /// Duration of compression with drag [time] (default 60).
    pub drag_time: f64,
    /// Duration of compression without drag [time] (default 40).
    pub settle_time: f64,
    /// Spring stiffness during pre-shear [k_m] (default 100).
    pub preshear_k: f64,
    /// Drive velocity during pre-shear [d/time] (default 0.1).
    pub preshear_velocity: f64,
    /// Duration of pre-shear [time] (default 100).
    pub preshear_time: f64,
    /// Largest allowed initial gap between the plates [d] (default 40): N must fit below it.
    pub max_gap: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            seed: 12345,
            system: SystemConfig::default(),
            contact: ContactConfig::default(),
            drive: DriveConfig::default(),
            integration: IntegrationConfig::default(),
            perturbation: PerturbationConfig::default(),
            slips: SlipConfig::default(),
            preparation: PreparationConfig::default(),
        }
    }
}

impl Default for SystemConfig {
    fn default() -> Self {
        Self {
            n_grains: 1100,
            lx: 20.0,
            ly: 5.0,
            grain_diameter: 1.0,
            grain_mass: 1.0,
            polydispersity: 0.0,
            plate_spheres: 100,
            plate_sphere_diameter: 1.0,
            plate_roughness: 0.5,
            top_plate_mass: None,
            top_plate_y_fixed: false,
        }
    }
}

impl Default for ContactConfig {
    fn default() -> Self {
        Self {
            law: ContactModel::Hooke,
            kn: 2000.0,
            kt: None,
            gamma_n: 50.0,
            gamma_t: 25.0,
            mu: 0.5,
            clip_attractive: false,
            back_face_stiffness: None,
            history_rescale: true,
        }
    }
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            spring_k: 1.0,
            velocity: 0.01,
            pressure: 1.0,
        }
    }
}

impl Default for IntegrationConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            skin: 0.1,
            inner_skin: 0.015,
        }
    }
}

impl Default for PerturbationConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            form: PerturbationForm::Compressive,
            amplitude: 0.05,
            omega: None,
            ramp_time: 1.0,
        }
    }
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self {
            start_factor: 2.0,
            end_factor: 1.0,
            stick_factor: 0.1,
            merge_gap: 0.5,
            failure_min_dmu: 0.004,
            failure_min_dx: 0.6,
        }
    }
}

impl Default for PreparationConfig {
    fn default() -> Self {
        Self {
            lattice_spacing_z: 1.15,
            lattice_jitter: 0.05,
            initial_velocity: 0.05,
            drag: 2.0,
            drag_time: 60.0,
            settle_time: 40.0,
            preshear_k: 100.0,
            preshear_velocity: 0.1,
            preshear_time: 100.0,
            max_gap: 40.0,
        }
    }
}

impl ContactConfig {
    /// Tangential stiffness k_t actually used [k_m].
    pub fn kt(&self) -> f64 {
        self.kt.unwrap_or(self.kn * 2.0 / 7.0)
    }
    /// Back-face stiffness actually used [k_m].
    pub(crate) fn back_face_stiffness(&self) -> f64 {
        self.back_face_stiffness.unwrap_or(self.kn)
    }
}

/// Duration and restitution of a binary head-on contact of the linear spring-dashpot law
/// with effective mass `m_eff`: the solution of m_eff δ̈ = −k_n δ − m_eff γ_n δ̇ from δ = 0.
/// Returns `(contact_time, restitution)`; `None` when the contact is overdamped.
pub fn binary_contact(kn: f64, gamma_n: f64, m_eff: f64) -> Option<(f64, f64)> {
    let w0sq = kn / m_eff;
    let wsq = w0sq - 0.25 * gamma_n * gamma_n;
    if wsq <= 0.0 {
        return None;
    }
    let tc = std::f64::consts::PI / wsq.sqrt();
    Some((tc, (-0.5 * gamma_n * tc).exp()))
}

impl SystemConfig {
    /// Mass of a plate sphere [m]: same density as the grains.
    pub(crate) fn plate_sphere_mass(&self) -> f64 {
        self.grain_mass * (self.plate_sphere_diameter / self.grain_diameter).powi(3)
    }
    /// Top-plate mass M actually used [m].
    pub fn top_plate_mass(&self) -> f64 {
        self.top_plate_mass
            .unwrap_or(self.plate_spheres as f64 * self.plate_sphere_mass())
    }
    /// Smallest grain diameter [d].
    pub(crate) fn min_grain_diameter(&self) -> f64 {
        self.grain_diameter * (1.0 - self.polydispersity)
    }
    /// Largest grain diameter [d].
    pub(crate) fn max_grain_diameter(&self) -> f64 {
        self.grain_diameter * (1.0 + self.polydispersity)
    }
}

impl Config {
    /// The loose lattice the preparation starts from: (sites per layer in x, in y, layers, z
    /// of the first layer [d], spacing in x [d], in y [d]). A property of the configuration's
    /// own numbers (system size, N, the preparation's spacing), so that validation can check
    /// that N fits without knowing the preparation.
    pub(crate) fn initial_lattice(&self) -> (usize, usize, usize, f64, f64, f64) {
        let s = &self.system;
        let a = self.preparation.lattice_spacing_z;
        let nx = ((s.lx / a).floor() as usize).max(1);
        let ny = ((s.ly / a).floor() as usize).max(1);
        let nl = s.n_grains.div_ceil(nx * ny).max(1);
        let z0 =
            s.plate_roughness + 0.5 * s.plate_sphere_diameter + 0.5 * s.max_grain_diameter() + 0.1;
        (nx, ny, nl, z0, s.lx / nx as f64, s.ly / ny as f64)
    }

    /// Height of the top plate's reference plane for the initial lattice [d]: the initial gap.
    pub(crate) fn lattice_gap(&self) -> f64 {
        let s = &self.system;
        let (_, _, nl, z0, _, _) = self.initial_lattice();
        let az = self.preparation.lattice_spacing_z;
        let top_grain = z0 + (nl as f64 - 1.0) * az;
        (top_grain
            + self.preparation.lattice_jitter
            + 0.5 * s.max_grain_diameter()
            + s.plate_roughness
            + 0.5 * s.plate_sphere_diameter
            + 0.3)
            .ceil()
    }
    /// The shortest binary contact time of the model [time]: the lightest grain pair, or the
    /// lightest grain against a top plate lighter than half a grain (effective mass
    /// m M/(m + M)); for the Hertzian law the elastic contact of the smallest pair at
    /// [`HERTZ_REFERENCE_SPEED`], t_c = 2.9432 (25 m_eff²/(16 k_n² R_eff v))^{1/5}. `None` if
    /// overdamped (then validation refuses the configuration).
    pub(crate) fn shortest_contact_time(&self) -> Option<f64> {
        let s = &self.system;
        let dmin = s.min_grain_diameter() / s.grain_diameter;
        let mmin = s.grain_mass * dmin.powi(3);
        let m_top = s.top_plate_mass();
        let m_eff = (0.5 * mmin).min(mmin * m_top / (mmin + m_top));
        if self.contact.law == ContactModel::Hertz {
            // elastic Hertz contact at the reference impact speed; damping only lengthens it
            let r_eff = 0.25 * s.min_grain_diameter();
            let v = HERTZ_REFERENCE_SPEED;
            return Some(
                2.9432
                    * (25.0 * m_eff * m_eff / (16.0 * self.contact.kn.powi(2) * r_eff * v))
                        .powf(0.2),
            );
        }
        binary_contact(self.contact.kn, self.contact.gamma_n, m_eff).map(|(tc, _)| tc)
    }

    /// Read a configuration from a `.toml` or `.json` file (by extension; TOML otherwise).
    pub(crate) fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = crate::engine::io::read_text_capped(path)
            .map_err(|e| anyhow::anyhow!("cannot read config {e}"))?;
        let is_json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let cfg = if is_json {
            Self::from_json_str(&text)?
        } else {
            Self::from_toml_str(&text)?
        };
        Ok(cfg)
    }

    /// Parse TOML text; unknown keys are errors naming the key.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::new(toml_error_field(&e), e.message()))
    }

    /// Parse JSON text; unknown keys are errors naming the key.
    pub fn from_json_str(text: &str) -> Result<Self, ConfigError> {
        serde_json::from_str(text).map_err(|e| ConfigError::new("config", e.to_string()))
    }

    /// Apply one `section.key=value` override (value parsed as TOML: numbers, booleans,
    /// strings). Unknown keys are refused.
    pub fn apply_override(&mut self, assignment: &str) -> Result<(), ConfigError> {
        let (key, value) = assignment.split_once('=').ok_or_else(|| {
            ConfigError::new(assignment, "an override must look like section.key=value")
        })?;
        let key = key.trim();
        let value = value.trim();
        let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
            Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(value.into())),
            Err(_) => toml::Value::String(value.to_string()),
        };
        let mut root = toml::Value::try_from(&*self)
            .map_err(|e| ConfigError::new(key, format!("cannot serialise config: {e}")))?;
        let mut node = &mut root;
        let parts: Vec<&str> = key.split('.').collect();
        for (k, part) in parts.iter().enumerate() {
            let table = node
                .as_table_mut()
                .ok_or_else(|| ConfigError::new(key, "is not a section"))?;
            if k + 1 == parts.len() {
                table.insert((*part).to_string(), parsed.clone());
                break;
            }
            node = table
                .entry((*part).to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
        }
        let updated: Config = root
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::new(key, e.message().to_string()))?;
        *self = updated;
        Ok(())
    }

    /// This configuration with the fields of a partial one replaced (a JSON merge patch,
    /// RFC 7396: objects merge key by key, any other value replaces, `null` returns a field to
    /// its default). `{"contact": {"mu": 0.1}}` changes μ and keeps everything else; unknown
    /// keys are refused naming the key.
    pub fn with_changes(&self, changes: &serde_json::Value) -> Result<Config, ConfigError> {
        fn merge(base: &mut serde_json::Value, patch: &serde_json::Value) {
            match (base, patch) {
                (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
                    for (k, v) in p {
                        if v.is_null() {
                            b.remove(k);
                        } else {
                            merge(b.entry(k.clone()).or_insert(serde_json::Value::Null), v);
                        }
                    }
                }
                (b, p) => *b = p.clone(),
            }
        }
        if !changes.is_object() {
            return Err(ConfigError::new(
                "config",
                "must be an object of the sections to change",
            ));
        }
        let mut root = serde_json::to_value(self)
            .map_err(|e| ConfigError::new("config", format!("cannot serialise config: {e}")))?;
        merge(&mut root, changes);
        // the error names the field it is about (`contact.clip_attractive`), not the whole
        serde_path_to_error::deserialize(root).map_err(|e| {
            let path = e.path().to_string();
            let field = if path == "." {
                "config".to_string()
            } else {
                path
            };
            ConfigError::new(&field, e.into_inner().to_string())
        })
    }

    /// Check every field; the error names the first offending field and its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let s = &self.system;
        let count = |field: &str, n: usize, max: usize| {
            if (1..=max).contains(&n) {
                Ok(())
            } else {
                Err(ConfigError::new(
                    field,
                    format!("must be in [1, {max}] (got {n})"),
                ))
            }
        };
        count("system.n_grains", s.n_grains, MAX_GRAINS)?;
        in_range_open("system.lx", s.lx, 0.0, MAX_BOX)?;
        in_range_open("system.ly", s.ly, 0.0, MAX_BOX)?;
        in_range_open("system.grain_diameter", s.grain_diameter, 0.0, 10.0)?;
        in_range_open("system.grain_mass", s.grain_mass, 0.0, 1e6)?;
        in_range("system.polydispersity", s.polydispersity, 0.0, 0.3)?;
        count("system.plate_spheres", s.plate_spheres, MAX_PLATE_SPHERES)?;
        in_range_open(
            "system.plate_sphere_diameter",
            s.plate_sphere_diameter,
            0.0,
            10.0,
        )?;
        in_range("system.plate_roughness", s.plate_roughness, 0.0, 2.0)?;
        if let Some(m) = s.top_plate_mass {
            in_range_open("system.top_plate_mass", m, 0.0, 1e9)?;
        }
        let c = &self.contact;
        in_range_open("contact.kn", c.kn, 0.0, 1e8)?;
        if let Some(kt) = c.kt {
            in_range("contact.kt", kt, 0.0, 1e8)?;
        }
        in_range("contact.gamma_n", c.gamma_n, 0.0, 1e6)?;
        in_range("contact.gamma_t", c.gamma_t, 0.0, 1e6)?;
        in_range("contact.mu", c.mu, 0.0, 10.0)?;
        if let Some(k) = c.back_face_stiffness {
            in_range_open("contact.back_face_stiffness", k, 0.0, 1e8)?;
        }
        let d = &self.drive;
        in_range("drive.spring_k", d.spring_k, 0.0, 1e6)?;
        in_range("drive.velocity", d.velocity, -10.0, 10.0)?;
        in_range("drive.pressure", d.pressure, 0.0, 1e4)?;
        let i = &self.integration;
        in_range_open("integration.dt", i.dt, 0.0, 1.0)?;
        if i.dt < 1e-7 {
            return Err(ConfigError::new(
                "integration.dt",
                format!("must be at least 1e-7 (got {})", shown(i.dt)),
            ));
        }
        in_range_open("integration.skin", i.skin, 0.0, 2.0)?;
        in_range_open("integration.inner_skin", i.inner_skin, 0.0, 2.0)?;
        let tc = self.shortest_contact_time().ok_or_else(|| {
            ConfigError::new(
                "contact.gamma_n",
                format!(
                    "overdamped contact: γ_n = {} must be below 2·sqrt(k_n/m_eff)",
                    c.gamma_n
                ),
            )
        })?;
        if i.dt > tc / 10.0 {
            return Err(ConfigError::new(
                "integration.dt",
                format!(
                    "{} is too large: must be at most contact time / 10 = {:.3e} (contact time {:.4})",
                    i.dt,
                    tc / 10.0,
                    tc
                ),
            ));
        }
        // a grain against a back face: an undamped linear spring of the face's stiffness
        // (whatever the grains' law), ringing with half period π sqrt(m_eff / k_face);
        // velocity Verlet is stable for ω dt < 2, i.e. dt < 0.64 of the half period: dt at
        // most 0.6 of it (ω dt ≤ 1.88) is refused beyond that limit only (the Hertzian
        // study's k_n = 2 × 10⁵ with the light plate, two steps per half period, runs; a face
        // of 10⁸, a quarter of a step, does not)
        let k_face = c.back_face_stiffness.unwrap_or(c.kn);
        let mmin = s.grain_mass * (s.min_grain_diameter() / s.grain_diameter).powi(3);
        let m_top = s.top_plate_mass();
        let m_face = mmin * m_top / (mmin + m_top);
        let t_face = std::f64::consts::PI * (m_face / k_face).sqrt();
        if i.dt > 0.6 * t_face {
            return Err(ConfigError::new(
                "contact.back_face_stiffness",
                format!(
                    "{k_face:e} is too stiff for dt = {}: a grain against a back face rings with half period π sqrt(m/k) = {t_face:.3e}, and dt must be at most 0.6 of it (velocity Verlet's stability limit)",
                    i.dt
                ),
            ));
        }
        // the confining pressure must not crush the layer: a contact per grain area carries
        // about p d², and its overlap must stay below a tenth of a radius
        let load = d.pressure * (1.0 + MAX_PERTURBATION_AMPLITUDE) * s.grain_diameter.powi(2);
        let overlap = match c.law {
            ContactModel::Hertz => {
                (load / (c.kn * (0.25 * s.grain_diameter).sqrt())).powf(2.0 / 3.0)
            }
            _ => load / c.kn,
        };
        if overlap > 0.05 * s.grain_diameter {
            return Err(ConfigError::new(
                "drive.pressure",
                format!(
                    "{} crushes the layer: the contacts' overlap under it would be about {:.3} d (more than a tenth of a radius) with k_n = {}",
                    d.pressure, overlap, c.kn
                ),
            ));
        }
        let cut = s.max_grain_diameter().max(s.plate_sphere_diameter) + i.skin;
        if s.ly < 3.0 * cut || s.lx < 3.0 * cut {
            // the field to blame: the skin when the box would hold the default skin, the box
            // otherwise
            let default_cut = s.max_grain_diameter().max(s.plate_sphere_diameter)
                + IntegrationConfig::default().skin;
            let field = if s.lx.min(s.ly) >= 3.0 * default_cut {
                "integration.skin"
            } else if s.ly < 3.0 * cut {
                "system.ly"
            } else {
                "system.lx"
            };
            return Err(ConfigError::new(
                field,
                format!(
                    "must be at least 3 × (largest diameter + integration.skin) = 3 × ({} + {}) = {:.3} d (a smaller integration.skin or larger box)",
                    s.max_grain_diameter().max(s.plate_sphere_diameter),
                    i.skin,
                    3.0 * cut
                ),
            ));
        }
        let p = &self.perturbation;
        in_range(
            "perturbation.amplitude",
            p.amplitude,
            0.0,
            MAX_PERTURBATION_AMPLITUDE,
        )?;
        if let Some(w) = p.omega {
            in_range_open("perturbation.omega", w, 0.0, 1000.0)?;
        }
        in_range("perturbation.ramp_time", p.ramp_time, 0.0, 1e4)?;
        let sl = &self.slips;
        in_range_open("slips.start_factor", sl.start_factor, 0.0, 1e6)?;
        in_range_open("slips.end_factor", sl.end_factor, 0.0, 1e6)?;
        in_range_open("slips.stick_factor", sl.stick_factor, 0.0, 1e6)?;
        in_range("slips.merge_gap", sl.merge_gap, 0.0, 1000.0)?;
        in_range("slips.failure_min_dmu", sl.failure_min_dmu, 0.0, 10.0)?;
        in_range("slips.failure_min_dx", sl.failure_min_dx, 0.0, MAX_BOX)?;
        if sl.end_factor > sl.start_factor {
            return Err(ConfigError::new(
                "slips.end_factor",
                format!(
                    "must not exceed slips.start_factor = {} (got {})",
                    sl.start_factor, sl.end_factor
                ),
            ));
        }
        let pr = &self.preparation;
        in_range(
            "preparation.lattice_spacing_z",
            pr.lattice_spacing_z,
            s.max_grain_diameter(),
            3.0,
        )?;
        in_range("preparation.lattice_jitter", pr.lattice_jitter, 0.0, 0.1)?;
        in_range(
            "preparation.initial_velocity",
            pr.initial_velocity,
            0.0,
            10.0,
        )?;
        in_range("preparation.drag", pr.drag, 0.0, 1e4)?;
        in_range(
            "preparation.drag_time",
            pr.drag_time,
            0.0,
            MAX_PREPARATION_TIME,
        )?;
        in_range(
            "preparation.settle_time",
            pr.settle_time,
            0.0,
            MAX_PREPARATION_TIME,
        )?;
        in_range("preparation.preshear_k", pr.preshear_k, 0.0, 1e6)?;
        in_range(
            "preparation.preshear_velocity",
            pr.preshear_velocity,
            -10.0,
            10.0,
        )?;
        in_range(
            "preparation.preshear_time",
            pr.preshear_time,
            0.0,
            MAX_PREPARATION_TIME,
        )?;
        in_range_open("preparation.max_gap", pr.max_gap, 0.0, 1000.0)?;
        let needed = self.lattice_gap();
        if needed > pr.max_gap {
            return Err(ConfigError::new(
                "system.n_grains",
                format!(
                    "{} grains need an initial gap of {:.1} d on the {}×{} lattice, above preparation.max_gap = {} d",
                    s.n_grains, needed, s.lx, s.ly, pr.max_gap
                ),
            ));
        }
        Ok(())
    }
}

fn toml_error_field(e: &toml::de::Error) -> String {
    // toml's message names the unknown field; keep the whole message as the detail.
    let msg = e.message();
    if let Some(rest) = msg.strip_prefix("unknown field `") {
        if let Some(end) = rest.find('`') {
            return rest[..end].to_string();
        }
    }
    "config".to_string()
}

fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("must be a finite number (got {})", shown(v)),
        ))
    }
}

/// v in (lo, hi].
fn in_range_open(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > lo && v <= hi {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!(
                "must be in ({}, {}] (got {})",
                shown(lo),
                shown(hi),
                shown(v)
            ),
        ))
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!(
                "must be in [{}, {}] (got {})",
                shown(lo),
                shown(hi),
                shown(v)
            ),
        ))
    }
}

#[cfg(test)]
mod bound_tests {
    use super::*;

    /// Every size has an upper bound, refused naming the field: among them the box that
    /// made the lattice's `nx * ny` wrap to zero, and a grain count of a million.
    #[test]
    fn sizes_have_upper_bounds() {
        let field = |f: &dyn Fn(&mut Config)| {
            let mut c = Config::default();
            f(&mut c);
            c.validate().unwrap_err().field
        };
        assert_eq!(field(&|c| c.system.lx = 4939212390.5), "system.lx");
        assert_eq!(field(&|c| c.system.n_grains = 1_000_000), "system.n_grains");
        assert_eq!(field(&|c| c.drive.pressure = 1e12), "drive.pressure");
        assert_eq!(
            field(&|c| c.preparation.drag_time = 1e9),
            "preparation.drag_time"
        );
        assert_eq!(
            field(&|c| c.preparation.max_gap = 1e9),
            "preparation.max_gap"
        );
        assert_eq!(field(&|c| c.integration.dt = 1e-12), "integration.dt");
        assert_eq!(
            field(&|c| c.perturbation.omega = Some(1e12)),
            "perturbation.omega"
        );
        Config::default().validate().unwrap();
    }

    /// The review's runs that flew apart or crushed the layer are refused before they run: a
    /// back face of stiffness 10⁸ at SPEC's dt (a grain against it rings with a half period
    /// far below ten steps) and a confining pressure of 10⁴ (a contact's overlap p d²/k_n of
    /// about 5 d); SPEC's values pass.
    #[test]
    fn configurations_the_step_cannot_resolve_are_refused() {
        let mut c = Config::default();
        c.contact.back_face_stiffness = Some(1e8);
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "contact.back_face_stiffness", "{e:?}");
        let mut c = Config::default();
        c.drive.pressure = 1e4;
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "drive.pressure", "{e:?}");
        assert!(e.message.contains("crushes"), "{e:?}");
        let mut c = Config::default();
        c.contact.back_face_stiffness = Some(c.contact.kn);
        c.validate().unwrap();
    }

    /// An error names the field that was changed and writes a huge or tiny number in exponent
    /// form: a skin too large for the default box blames `integration.skin` (not
    /// `system.ly`), a mistyped `clip_attractive` blames itself (not `config`), and 1e308 or
    /// 1e-300 never come out as hundreds of digits.
    #[test]
    fn errors_name_the_changed_field_and_write_numbers_short() {
        let c = Config::default();
        let e = c
            .with_changes(&serde_json::json!({"integration": {"skin": 1.9}}))
            .unwrap()
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "integration.skin", "{e:?}");
        let e = c
            .with_changes(&serde_json::json!({"contact": {"clip_attractive": 3}}))
            .unwrap_err();
        assert_eq!(e.field, "contact.clip_attractive", "{e:?}");
        // a box too small for any skin still blames the box
        let mut small = Config::default();
        small.system.ly = 2.0;
        assert_eq!(small.validate().unwrap_err().field, "system.ly");
        for (f, v) in [("system.lx", 1e308), ("integration.dt", 1e-300)] {
            let mut c = Config::default();
            if f == "system.lx" {
                c.system.lx = v;
            } else {
                c.integration.dt = v;
            }
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, f);
            // the longest number in the message: short whatever the value
            let longest = e
                .message
                .split(|ch: char| !(ch.is_ascii_digit() || ch == '.'))
                .map(str::len)
                .max()
                .unwrap_or(0);
            assert!(longest < 20, "{}", e.message);
        }
    }
}
