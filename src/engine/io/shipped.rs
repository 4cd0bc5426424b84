//! The prepared states that ship with the program, and the named presets built on them.
//!
//! `spec-default` is SPEC's model (N = 1100, seed 12345, sheared and handed over to k_m = 1,
//! V = 0.01, t = 200), so that `run`, `bench` and the lab start at once; it was made with
//! `fault-lab prepare --out assets/default.flstate` and its grains are numbered bottom-up
//! (as `prepare` leaves them). Each preset names a configuration (SPEC's defaults with its
//! overrides), a prepared state of that configuration, and one line saying honestly what it
//! shows; `fault-lab presets` lists them.

use crate::engine::io::state_io::{self, StateError};
use crate::engine::World;

/// The compressed default state file, embedded in the binary.
pub(crate) const DEFAULT_STATE: &[u8] = include_bytes!("../../../assets/default.flstate");

/// A named configuration with its shipped prepared state.
#[derive(Debug, Clone, Copy)]
pub struct Preset {
    /// Name used by `--preset` and the lab.
    pub name: &'static str,
    /// What it is and what it shows, in one line.
    pub summary: &'static str,
    /// The configuration: overrides of SPEC's defaults (`section.key=value`).
    pub overrides: &'static [&'static str],
    /// The prepared state (a `.flstate`).
    pub state: &'static [u8],
    /// How the state was made.
    pub made_with: &'static str,
    /// The fault's own frequency measured on the shipped state (`fault-lab ringdown`), if
    /// it has been.
    pub ring: Option<MeasuredRing>,
    /// Slips per 1000 time units of the preset's model, as the oscillations study measured
    /// them (mean over its two seeds' 800 time units each, docs/study/report.md), if it has.
    pub slips_per_1000: Option<f64>,
    /// Failures (the macroscopic slips) per 1000 time units of an unperturbed run of the
    /// preset from its shipped state (docs/model.md's table of the slip classes), if measured.
    pub failures_per_1000: Option<f64>,
}

/// A preset's resonance as `fault-lab ringdown --preset NAME` measured it: the dominant mode
/// of the bottom plate's normal force after a knock, mean ± standard error over the states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredRing {
    /// ω_ring [rad/time].
    pub omega: f64,
    /// Its standard error [rad/time].
    pub omega_se: f64,
    /// The ring's amplitude decay rate Γ [1/time].
    pub gamma: f64,
    /// Its standard error [1/time].
    pub gamma_se: f64,
    /// The command that measured it (its date and machine in docs/study/resonance.md).
    pub measured_with: &'static str,
}

/// The presets, the default first.
pub const PRESETS: &[Preset] = &[Preset {
    name: "spec-default",
    summary: "SPEC's model as the paper's equations fix it: stick-slip with long slips \
              (25–120 time units, one per 460–700); it rings at 1.07π, 0.6 of Eq. (1)'s ω_AF, \
              and its normal stress resonates there (gain 6 at 1.0π); replica spectra put \
              their weight in the lowest bin, not at ω_AF (docs/reproduce, docs/study). Shaken \
              late in its cycle it fails sooner: by 31–40 time units under a compressive \
              perturbation left on at ω_ring, later off resonance; a zero-mean one brings it \
              forward at every ω tried (docs/study/trigger.md).",
    overrides: &[],
    state: DEFAULT_STATE,
    made_with: "fault-lab prepare --out assets/default.flstate",
    ring: SPEC_DEFAULT_RING,
    slips_per_1000: Some(1.9),
    failures_per_1000: Some(1.58),
},
Preset {
    name: "light-plate",
    summary: LIGHT_PLATE_SUMMARY,
    overrides: &["system.top_plate_mass=0.1"],
    state: include_bytes!("../../../assets/presets/light-plate.flstate"),
    made_with: "fault-lab prepare --set system.top_plate_mass=0.1 --out assets/presets/light-plate.flstate",
    ring: LIGHT_PLATE_RING,
    slips_per_1000: Some(31.0),
    failures_per_1000: Some(3.60),
},
Preset {
    name: SINGING_NAME,
    summary: SINGING_SUMMARY,
    overrides: &[
        "system.top_plate_mass=100",
        "contact.gamma_n=5",
        "contact.gamma_t=2.5",
    ],
    state: include_bytes!("../../../assets/presets/low-damping.flstate"),
    made_with: "fault-lab prepare --seed 2 --set system.top_plate_mass=100 \
                --set contact.gamma_n=5 --set contact.gamma_t=2.5 \
                --out assets/presets/low-damping.flstate",
    ring: SINGING_RING,
    slips_per_1000: Some(1.9),
    failures_per_1000: Some(1.50),
}];

/// The song study's loudest point (docs/study/song.md): of the points where both seeds sing,
/// the one of the highest median song share, averaged over its seeds. Its state is that of
/// the study's seed 2 (task 91, share 0.70: the same trajectory to the last digit); from
/// SPEC's seed 12345 the same point's stick phases share 0.23 over 800 time units.
const SINGING_NAME: &str = "low-damping";

/// What the singing preset shows (docs/study/song.md).
const SINGING_SUMMARY: &str =
    "SPEC's model with the contacts' damping ten times lower (γ_n = 5, γ_t = 2.5): \
     the song study's loudest point — the bottom plate's normal stress carries a line at the \
     fault's own ω_ring (≈ 0.95π) through the stick phases (median song share 0.58 and 0.70 \
     over the study's two seeds; the state is seed 2's) — but its slips are long (19–46 time \
     units, about 2 per 1000) and Eq. (2)'s ω* is never near ω_ring: it sings, it does not \
     show the paper's Fig. 1 (docs/study/song.md). Shaken late in its cycle it fails sooner \
     at ω_ring (by 35–42 time units, compressive, from 2 % of p₀) and later off resonance; \
     left on at ω_ring with 10 % of p₀ over 20 failures it fails at lower friction than \
     unperturbed (μ_s 0.367 against 0.391), its cycles 38 % shorter (docs/study/trigger.md).";

/// The singing preset's measured resonance: five stick states from t = 219.1 to 259.1.
const SINGING_RING: Option<MeasuredRing> = Some(MeasuredRing {
    omega: 2.978963687821229,
    omega_se: 0.16631316643907348,
    gamma: 0.1654639170010568,
    gamma_se: 0.07408484141289631,
    measured_with: "fault-lab ringdown --preset low-damping --kick plate-vz:0.01",
});

/// `spec-default`'s measured resonance: five stick states from t = 267.7 to 307.7, each
/// ringing at 3.27–3.46 rad/time (docs/model.md says how; the states and fits are
/// `ringdown.json` of the command).
const SPEC_DEFAULT_RING: Option<MeasuredRing> = Some(MeasuredRing {
    omega: 3.365827824396187,
    omega_se: 0.034718770105865396,
    gamma: 0.2491491936445715,
    gamma_se: 0.023927266076988668,
    measured_with: "fault-lab ringdown --preset spec-default --kick plate-vz:0.01",
});
/// `light-plate`'s measured resonance: five stick states from t = 287.4 to 328.2, ringing at
/// 0.93–1.49π, Γ 0.007–0.05. Less clean than `spec-default`'s: the fits leave 47–88 % of the
/// signal (the state moves by itself as much as the knock moves it: a knock ten times smaller
/// changes as many contacts, 20–55 % during the ring, and gives 1.35 ± 0.26π).
const LIGHT_PLATE_RING: Option<MeasuredRing> = Some(MeasuredRing {
    omega: 3.4746740945532606,
    omega_se: 0.3099229222987207,
    gamma: 0.03441073461104019,
    gamma_se: 0.008043235985556469,
    measured_with: "fault-lab ringdown --preset light-plate --kick plate-vz:0.01",
});

/// What the light-plate preset shows (docs/study/report.md).
const LIGHT_PLATE_SUMMARY: &str =
    "SPEC's model with a top plate of 0.1 grain masses, the study's closest regime: \
     many short micro-slips (about 30 slips of either class per 1000 time units) between \
     failures that come in bursts (3.6 per 1000, docs/model.md), the most replica weight at ω_AF \
     of all points, but ω* is never at ω_AF: no acoustic-fluidization peak; it rings at 1.11π \
     and its normal stress resonates there (gain 2.9 ± 0.6 in the study's scan, a lock-in over \
     each copy's ten or so time units to its next slip; the lab's meter, over 10 periods of a \
     stick phase, read 4–5 at ω_ring in two runs of the browser test, docs/teaching.md step 4), \
     not at ω_AF (docs/study). Shaken late in its cycle at A ≤ 0.1, no triggering is resolved: \
     chance alone moves its failure by about as much as the time left; left on over 20 \
     failures at ω_ring and 5 % of p₀ its friction at failure is the lowest of the ω tried, \
     but its failures come no sooner (docs/study/trigger.md).";

/// The preset of this name, or an error listing the names.
pub fn preset(name: &str) -> Result<&'static Preset, String> {
    PRESETS.iter().find(|p| p.name == name).ok_or_else(|| {
        let names: Vec<&str> = PRESETS.iter().map(|p| p.name).collect();
        format!("no preset {name:?}; the presets are: {}", names.join(", "))
    })
}

impl Preset {
    /// The preset's prepared world.
    pub fn world(&self) -> Result<World, StateError> {
        state_io::from_bytes(self.state)
    }
    /// The preset's configuration: SPEC's defaults with its overrides.
    pub fn config(
        &self,
    ) -> Result<crate::engine::state::config::Config, crate::engine::state::config::ConfigError>
    {
        let mut c = crate::engine::state::config::Config::default();
        for o in self.overrides {
            c.apply_override(o)?;
        }
        c.validate()?;
        Ok(c)
    }
}

/// The preset whose model — the system, the contact law and the drive, the seed and the
/// integration aside — is `config`'s, if one is.
pub fn preset_of_model(config: &crate::engine::state::config::Config) -> Option<&'static Preset> {
    PRESETS.iter().find(|p| {
        p.config().is_ok_and(|c| {
            c.system == config.system && c.contact == config.contact && c.drive == config.drive
        })
    })
}

/// The shipped default world.
pub fn default_world() -> Result<World, StateError> {
    state_io::from_bytes(DEFAULT_STATE)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every preset loads, its state validates, and the state was made with the preset's
    /// configuration (geometry and contact law as the overrides say).
    #[test]
    fn presets_load_and_match_their_configuration() {
        for p in PRESETS {
            let w = p.world().unwrap_or_else(|e| panic!("{}: {e}", p.name));
            let c = p.config().unwrap();
            w.config.validate().unwrap();
            assert_eq!(w.config.system, c.system, "{}", p.name);
            assert_eq!(w.config.contact, c.contact, "{}", p.name);
            assert_eq!(w.config.drive, c.drive, "{}", p.name);
            assert!(
                p.state.len() < 2 * 1024 * 1024,
                "{} state too large",
                p.name
            );
        }
        assert!(preset("nope").unwrap_err().contains("spec-default"));
        // each shipped state is of its own preset's model, and another model of none
        for p in PRESETS {
            let w = p.world().unwrap();
            assert_eq!(preset_of_model(&w.config).map(|q| q.name), Some(p.name));
        }
        let mut other = PRESETS[0].world().unwrap().config;
        other.contact.mu *= 2.0;
        assert!(preset_of_model(&other).is_none());
    }
}

#[cfg(test)]
mod hostile_states {
    //! Every class of hostile state file is refused by `state_io::from_bytes` (its check
    //! lives there; the shipped state is what the cases doctor).
    use super::default_world;
    use crate::engine::io::state_io::{from_bytes, to_bytes};
    use crate::engine::{Vec3, World};

    /// Every class of hostile state found in review is refused by `from_bytes` with the reason
    /// named, and the shipped state itself passes (the check cannot refuse everything).
    #[test]
    fn hostile_states_are_refused_each_with_its_reason() {
        let base = default_world().unwrap();
        assert!(
            from_bytes(&to_bytes(&base)).is_ok(),
            "the shipped state is refused"
        );
        let n = base.n_grains;
        type Doctor = fn(&mut World, usize);
        let cases: &[(&str, Doctor, &str)] = &[
            (
                "NaN force",
                |w, _| w.particles.force[3].x = f64::NAN,
                "force or torque",
            ),
            (
                "NaN torque",
                |w, _| w.particles.torque[8].z = f64::NAN,
                "force or torque",
            ),
            ("NaN pressure", |w, _| w.pressure = f64::NAN, "pressure"),
            ("huge pressure", |w, _| w.pressure = 1e300, "pressure"),
            (
                "drive velocity 1e300",
                |w, _| w.drive.velocity = 1e300,
                "drive velocity",
            ),
            ("NaN tether", |w, _| w.drive.anchor_x = f64::NAN, "tether"),
            (
                "zero inertia",
                |w, _| w.particles.inertia[2] = 0.0,
                "moment of inertia",
            ),
            (
                "doubled inertia",
                |w, _| w.particles.inertia[2] *= 2.0,
                "moment of inertia",
            ),
            ("negative mass", |w, _| w.particles.mass[4] = -1.0, "mass"),
            (
                "mass of another radius",
                |w, _| w.particles.mass[4] = 2.0,
                "mass",
            ),
            (
                "500 grains claimed",
                |w, _| w.config.system.n_grains = 500,
                "grains in the file",
            ),
            (
                "every id equal",
                |w, n| w.particles.id[..n].iter_mut().for_each(|i| *i = 7),
                "used twice",
            ),
            (
                "all grains at one point",
                |w, n| {
                    w.particles.pos[..n]
                        .iter_mut()
                        .for_each(|p| *p = Vec3::new(1.0, 1.0, 5.0))
                },
                "overlap",
            ),
            (
                "grains far above the box",
                |w, n| {
                    w.particles.pos[..n]
                        .iter_mut()
                        .enumerate()
                        .for_each(|(k, p)| p.z = 1000.0 + 0.9 * k as f64)
                },
                "outside the gap",
            ),
            (
                "radius 10",
                |w, n| w.particles.radius[..n].iter_mut().for_each(|r| *r = 10.0),
                "radius",
            ),
            ("step 2⁶⁴ − 1", |w, _| w.step = u64::MAX, "step"),
            ("step 2⁵³", |w, _| w.step = 1 << 53, "step"),
            (
                "grain v_x 1e15",
                |w, _| w.particles.vel[7].x = 1e15,
                "speed",
            ),
            (
                "grain spin 1e9",
                |w, _| w.particles.omega[7].y = 1e9,
                "spin",
            ),
            (
                "grain force 1e12",
                |w, _| w.particles.force[9].x = 1e12,
                "force",
            ),
            (
                "top-plate velocity 1e12",
                |w, _| w.top.vel.z = 1e12,
                "top plate's speed",
            ),
            (
                "top-plate force 1e300",
                |w, _| w.top.force.z = 1e300,
                "top plate's speed",
            ),
            ("tether 1e300", |w, _| w.drive.anchor_x = 1e300, "tether"),
            (
                "bottom plate's mean height NaN",
                |w, _| w.bottom.mean_z = f64::NAN,
                "bottom plate",
            ),
            (
                "perturbation phase 1e300",
                |w, _| w.perturbation.phase = 1e300,
                "phase",
            ),
            (
                "NaN perturbation",
                |w, _| w.perturbation.omega = f64::NAN,
                "perturbation",
            ),
            ("NaN load", |w, _| w.loads.top_face = f64::NAN, "loads"),
            (
                "two grains into one",
                |w, _| {
                    let q = w.particles.pos[0];
                    w.particles.pos[1] = q + Vec3::new(0.05, 0.0, 0.0);
                },
                "overlap",
            ),
        ];
        for (what, doctor, says) in cases {
            let mut w = base.clone();
            doctor(&mut w, n);
            let e = match from_bytes(&to_bytes(&w)) {
                Ok(_) => panic!("{what}: accepted"),
                Err(e) => e.to_string(),
            };
            assert!(e.contains(says), "{what}: {e}");
        }
    }
}
