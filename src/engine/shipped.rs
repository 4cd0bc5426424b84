//! The prepared states that ship with the program, and the named presets built on them.
//!
//! `spec-default` is SPEC's model (N = 1100, seed 12345, sheared and handed over to k_m = 1,
//! V = 0.01, t = 200), so that `run`, `bench` and the lab start at once; it was made with
//! `fault-lab prepare --out assets/default.flstate` and its grains are numbered bottom-up
//! (as `prepare` leaves them). Each preset names a configuration (SPEC's defaults with its
//! overrides), a prepared state of that configuration, and one line saying honestly what it
//! shows; `fault-lab presets` lists them.

use crate::engine::state_io::{self, StateError};
use crate::engine::World;

/// The compressed default state file, embedded in the binary.
pub(crate) const DEFAULT_STATE: &[u8] = include_bytes!("../../assets/default.flstate");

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
}

/// The presets, the default first.
pub const PRESETS: &[Preset] = &[Preset {
    name: "spec-default",
    summary: "SPEC's model as the paper's equations fix it: stick-slip with long slips \
              (25–120 time units, one per 460–700); replica spectra put their weight in the \
              lowest bin, not at ω_AF (docs/reproduce, docs/study).",
    overrides: &[],
    state: DEFAULT_STATE,
    made_with: "fault-lab prepare --out assets/default.flstate",
},
Preset {
    name: "light-plate",
    summary: LIGHT_PLATE_SUMMARY,
    overrides: &["system.top_plate_mass=0.1"],
    state: include_bytes!("../../assets/presets/light-plate.flstate"),
    made_with: "fault-lab prepare --set system.top_plate_mass=0.1 --out assets/presets/light-plate.flstate",
}];

/// What the light-plate preset shows (docs/study/report.md).
const LIGHT_PLATE_SUMMARY: &str =
    "SPEC's model with a top plate of 0.1 grain masses, the study's closest regime: \
     short slips (median 1.5 time units, about 30 per 1000) and the most replica weight at ω_AF \
     of all points, but ω* is never at ω_AF: no acoustic-fluidization peak (docs/study).";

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
    ) -> Result<crate::engine::config::Config, crate::engine::config::ConfigError> {
        let mut c = crate::engine::config::Config::default();
        for o in self.overrides {
            c.apply_override(o)?;
        }
        c.validate()?;
        Ok(c)
    }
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
    }
}
