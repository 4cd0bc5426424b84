//! `fault-lab bench`: the speed of stepping a state (particle-steps per second).

use super::{step_threads, StartArgs};
use anyhow::Result;
use clap::Args;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Threads stepping the world: 1 to 64, a world using at most its shares (2 up to 3 071
    /// grains, one more per 1 024, at most 16; default 1; the trajectory is the same bits).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 20_000)]
    pub steps: u64,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 2_000)]
    pub warmup: u64,
    /// Renumber the grains before the run: `height` (from the bottom up, as `prepare` numbers
    /// them) or `along-x` (slabs along the fault, each from the bottom up: what `--tile`
    /// gives); default: as the state has them.
    #[arg(long, value_parser = ["height", "along-x"])]
    pub order: Option<String>,
    /// What to bench (default: the shipped state), with any configuration changes
    /// (e.g. `--set integration.skin=0.1`).
    #[command(flatten)]
    pub start: StartArgs,
}

pub(super) fn cmd_bench(a: BenchArgs) -> Result<()> {
    let mut world = a.start.world()?;
    match a.order.as_deref() {
        Some("height") => world.number_grains_by_height(),
        Some("along-x") => world.number_grains_along_x(),
        _ => {}
    }
    let n = world.particles.len();
    let shares = crate::engine::step::shares::share_count(world.n_grains);
    let mut stepper = crate::engine::Stepper::new(step_threads(Some(a.threads))?);
    let (warm, timed, builds) = {
        let c = Instant::now();
        stepper.step_n(&mut world, a.warmup);
        let warm = c.elapsed().as_secs_f64();
        let (b0, r0) = (world.neighbors.builds, world.neighbors.refreshes);
        let c = Instant::now();
        stepper.step_n(&mut world, a.steps);
        let nl = &world.neighbors;
        (
            warm,
            c.elapsed().as_secs_f64(),
            (nl.builds - b0, nl.refreshes - r0),
        )
    };
    let sps = a.steps as f64 / timed;
    println!(
        "bench: {} spheres ({} grains, {} shares), {} threads ({} stepping), {} warm-up steps in {:.2} s, {} steps in {:.3} s, {} neighbour rebuilds (skin {} d) and {} refreshes (inner skin {} d), {} listed pairs, {} touching",
        n,
        world.n_grains,
        shares,
        a.threads,
        a.threads.min(shares),
        a.warmup,
        warm,
        a.steps,
        timed,
        builds.0,
        world.neighbors.skin,
        builds.1,
        world.neighbors.inner_skin,
        world.neighbors.len(),
        world.loads.contacts
    );
    println!("timesteps_per_s={sps:.1}");
    println!("particle_steps_per_s={:.0}", sps * n as f64);
    Ok(())
}
