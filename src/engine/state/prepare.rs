//! Preparation of a sheared fault, as `SPEC.md` and the reference deck describe it: grains on
//! a loose jittered lattice between two random rough plates; compression under p₀ with the
//! drive at rest, first with a viscous drag, then without; pre-shear with a stiff, fast
//! spring; hand-over to the production spring k_m and velocity V with the force continuous.

use crate::engine::state::config::{Config, ConfigError};
use crate::engine::state::particles::Vec3;
use crate::engine::state::rng::Rng;
use crate::engine::state::world::{GrainInit, Layout, World};
use crate::engine::step::stepper::Stepper;
use std::sync::atomic::{AtomicBool, Ordering};

/// The initial loose configuration: lattice grains with random velocities, random rough
/// plates (bumps pointing into the gap). Deterministic in the seed.
pub(crate) fn initial_layout(config: &Config) -> Layout {
    let s = &config.system;
    let pr = &config.preparation;
    let mut rng = Rng::new(config.seed);
    let (nx, ny, nl, z0, ax, ay) = config.initial_lattice();
    let az = pr.lattice_spacing_z;
    let jit = pr.lattice_jitter;
    let mut grains = Vec::with_capacity(s.n_grains);
    'fill: for k in 0..nl {
        for j in 0..ny {
            for i in 0..nx {
                if grains.len() >= s.n_grains {
                    break 'fill;
                }
                let pos = Vec3::new(
                    (i as f64 + 0.5) * ax + rng.range(-jit, jit),
                    (j as f64 + 0.5) * ay + rng.range(-jit, jit),
                    z0 + k as f64 * az + rng.range(-jit, jit),
                );
                let diameter = s.grain_diameter * (1.0 + s.polydispersity * rng.range(-1.0, 1.0));
                grains.push(GrainInit {
                    pos,
                    vel: Vec3::zeros(),
                    omega: Vec3::zeros(),
                    diameter,
                });
            }
        }
    }
    let ztop = config.lattice_gap();
    let bottom: Vec<Vec3> = (0..s.plate_spheres)
        .map(|_| {
            Vec3::new(
                rng.range(0.0, s.lx),
                rng.range(0.0, s.ly),
                rng.range(0.0, s.plate_roughness),
            )
        })
        .collect();
    let top: Vec<Vec3> = (0..s.plate_spheres)
        .map(|_| {
            Vec3::new(
                rng.range(0.0, s.lx),
                rng.range(0.0, s.ly),
                ztop - rng.range(0.0, s.plate_roughness),
            )
        })
        .collect();
    for g in grains.iter_mut() {
        let sd = pr.initial_velocity;
        g.vel = Vec3::new(rng.normal() * sd, rng.normal() * sd, rng.normal() * sd);
    }
    Layout::new(grains, bottom, top)
}

/// Stages of the preparation, for progress reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Compression under p₀ with viscous drag, V = 0.
    CompressWithDrag,
    /// Compression without drag, V = 0.
    Settle,
    /// Pre-shear with the stiff, fast spring.
    PreShear,
}

impl Stage {
    /// Short name of the stage.
    pub fn name(&self) -> &'static str {
        match self {
            Self::CompressWithDrag => "compress (drag)",
            Self::Settle => "settle",
            Self::PreShear => "pre-shear",
        }
    }
}

/// Run the whole preparation; `progress(stage, steps_done_in_stage, steps_in_stage)` is called
/// every 1000 steps. Returns the world handed over to k_m, V (production start), its grains
/// numbered from the bottom up. `threads` step it (see [`Stepper::new`]; the state is the
/// same bits with any number).
pub fn prepare(
    config: &Config,
    threads: usize,
    progress: impl FnMut(Stage, u64, u64),
) -> Result<World, ConfigError> {
    let never = AtomicBool::new(false);
    // without a cancel flag the preparation always runs to its end
    Ok(prepare_unless(config, threads, progress, &never)?.unwrap_or_else(|| unreachable!()))
}

/// [`prepare`] that gives up (`Ok(None)`) as soon as `cancel` is set, checked every 1000 steps.
pub(crate) fn prepare_unless(
    config: &Config,
    threads: usize,
    mut progress: impl FnMut(Stage, u64, u64),
    cancel: &AtomicBool,
) -> Result<Option<World>, ConfigError> {
    config.validate()?;
    let mut world = World::new(config.clone(), initial_layout(config))?;
    let mut stepper = Stepper::new(threads);
    // the world's RNG continues after the layout's draws: reseed it from the seed so the
    // saved state records a well-defined generator
    let pr = &config.preparation;
    let dt = config.integration.dt;
    let steps = |t: f64| (t / dt).round() as u64;
    world.set_drive_velocity(0.0);
    world.drag = pr.drag;
    let mut stage = |world: &mut World, stage: Stage, n: u64| {
        let mut done = 0;
        while done < n {
            if cancel.load(Ordering::Relaxed) {
                return false;
            }
            let k = (n - done).min(1000);
            stepper.step_n(world, k);
            done += k;
            progress(stage, done, n);
        }
        true
    };
    if !stage(&mut world, Stage::CompressWithDrag, steps(pr.drag_time)) {
        return Ok(None);
    }
    world.drag = 0.0;
    if !stage(&mut world, Stage::Settle, steps(pr.settle_time)) {
        return Ok(None);
    }
    world.hand_over_drive(pr.preshear_k, pr.preshear_velocity);
    if !stage(&mut world, Stage::PreShear, steps(pr.preshear_time)) {
        return Ok(None);
    }
    world.hand_over_drive(config.drive.spring_k, config.drive.velocity);
    // the production start: grains numbered bottom-up, the layout the two-thread step
    // shares least across (see `World::number_grains_by_height`)
    world.number_grains_by_height();
    Ok(Some(world))
}

/// Steps of the whole preparation of `config` (the three stages).
pub(crate) fn preparation_steps(config: &Config) -> u64 {
    let pr = &config.preparation;
    let dt = config.integration.dt;
    [pr.drag_time, pr.settle_time, pr.preshear_time]
        .iter()
        .map(|t| (t / dt).round() as u64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_lattice_matches_the_reference_deck() {
        let c = Config::default();
        let (nx, ny, nl, z0, _, _) = c.initial_lattice();
        assert_eq!((nx, ny, nl), (17, 4, 17));
        assert!((z0 - 1.6).abs() < 1e-12);
        assert_eq!(c.lattice_gap(), 22.0);
        let l = initial_layout(&c);
        assert_eq!(l.grains.len(), 1100);
        assert_eq!(l.bottom.len(), 100);
        assert!(l.top.iter().all(|p| p.z <= 22.0 && p.z >= 21.5));
    }
}
