//! The headless run loop: advance a world for a duration, sample the plate signals, detect
//! slips, and write `plate.csv`, `slips.csv`, `summary.json` and the final state.

use crate::analysis::slips::{Slip, SlipDetector, SlipThresholds};
use crate::sim::state_io;
use crate::sim::World;
use anyhow::{Context, Result};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Header of `plate.csv`, exactly.
pub const PLATE_CSV_HEADER: &str =
    "t,x_top,y_top,z_top,lz,v_top_x,tether_x,spring_force,mu_eff,kinetic_energy,pressure";
/// Header of `slips.csv`, exactly.
pub const SLIPS_CSV_HEADER: &str = "t_start,t_end,duration,dx,d_force,d_mu,v_max";

/// The plate signals at one instant (units: d, time, k_m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct PlateSample {
    /// Time [time].
    pub t: f64,
    /// Top-plate centre of mass x (unwrapped) [d].
    pub x_top: f64,
    /// Top-plate y [d].
    pub y_top: f64,
    /// Top-plate z [d].
    pub z_top: f64,
    /// Fault width Lz [d].
    pub lz: f64,
    /// Top-plate x velocity [d/time].
    pub v_top_x: f64,
    /// Tether (spring far end) position [d].
    pub tether_x: f64,
    /// Spring force F [k_m d].
    pub spring_force: f64,
    /// μ_eff = F/(p₀ Lx Ly).
    pub mu_eff: f64,
    /// Translational kinetic energy of the grains [k_m d²].
    pub kinetic_energy: f64,
    /// Applied pressure p(t) [k_m/d].
    pub pressure: f64,
}

impl PlateSample {
    /// Sample a world, refusing a diverged one (non-finite plate position or grain energy).
    pub fn checked(w: &World) -> Result<Self> {
        let s = Self::of(w);
        if !s.x_top.is_finite() || !s.kinetic_energy.is_finite() {
            anyhow::bail!(
                "the simulation diverged at t = {} (non-finite plate state)",
                s.t
            );
        }
        Ok(s)
    }

    /// Sample a world.
    pub fn of(w: &World) -> Self {
        let t = w.time();
        Self {
            t,
            x_top: w.top.pos.x,
            y_top: w.top.pos.y,
            z_top: w.top.pos.z,
            lz: w.lz(),
            v_top_x: w.top.vel.x,
            tether_x: w.drive.tether_x(t),
            spring_force: w.spring_force(),
            mu_eff: w.mu_eff(),
            kinetic_energy: w.grain_kinetic_energy(),
            pressure: w.applied_pressure(),
        }
    }

    /// One CSV row matching [`PLATE_CSV_HEADER`].
    pub fn csv_row(&self) -> String {
        format!(
            "{:.4},{:.8},{:.8},{:.8},{:.8},{:.6e},{:.8},{:.8},{:.8},{:.6e},{:.8}",
            self.t,
            self.x_top,
            self.y_top,
            self.z_top,
            self.lz,
            self.v_top_x,
            self.tether_x,
            self.spring_force,
            self.mu_eff,
            self.kinetic_energy,
            self.pressure
        )
    }
}

/// Statistics of a run, written as `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Number of grains.
    pub n_grains: usize,
    /// Start and end time [time].
    pub t_start: f64,
    pub t_end: f64,
    /// Steps taken.
    pub steps: u64,
    /// Mean fault width [d].
    pub mean_lz: f64,
    /// Grain volume over Lx Ly ⟨Lz⟩.
    pub packing_fraction: f64,
    /// Mean, smallest and largest μ_eff over the samples.
    pub mean_mu_eff: f64,
    pub min_mu_eff: f64,
    pub max_mu_eff: f64,
    /// Fraction of samples with |v_top_x| < stick_factor · V.
    pub stick_fraction: f64,
    /// Number of completed slips.
    pub slip_count: usize,
    /// The slips.
    pub slips: Vec<Slip>,
    /// ω_AF from the mean Lz [rad/time], and in units of π.
    pub omega_af: f64,
    pub omega_af_over_pi: f64,
    /// Wall-clock time of the stepping [s].
    pub wall_time_s: f64,
    /// Spheres (grains and plate spheres) × steps per wall-clock second.
    pub particle_steps_per_s: f64,
}

/// Options of [`run`].
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Simulated duration [time].
    pub duration: f64,
    /// Sampling interval of `plate.csv` [time].
    pub sample_every: f64,
    /// Output directory.
    pub out_dir: PathBuf,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// Accumulates the plate statistics of a run.
#[derive(Debug, Clone)]
pub struct PlateStats {
    n: usize,
    sum_lz: f64,
    sum_mu: f64,
    min_mu: f64,
    max_mu: f64,
    stuck: usize,
    stick_speed: f64,
    /// Slip detector fed with every sample.
    pub slips: SlipDetector,
}

impl PlateStats {
    /// Empty statistics for a world's configuration.
    pub fn new(w: &World) -> Self {
        let v = w.config.drive.velocity;
        Self {
            n: 0,
            sum_lz: 0.0,
            sum_mu: 0.0,
            min_mu: f64::INFINITY,
            max_mu: f64::NEG_INFINITY,
            stuck: 0,
            stick_speed: w.config.slips.stick_factor * v.abs(),
            slips: SlipDetector::new(SlipThresholds::new(&w.config.slips, v)),
        }
    }

    /// Add one sample.
    pub fn push(&mut self, s: &PlateSample) {
        self.n += 1;
        self.sum_lz += s.lz;
        self.sum_mu += s.mu_eff;
        self.min_mu = self.min_mu.min(s.mu_eff);
        self.max_mu = self.max_mu.max(s.mu_eff);
        if s.v_top_x.abs() < self.stick_speed {
            self.stuck += 1;
        }
        self.slips
            .push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff);
    }

    /// Mean Lz [d].
    pub fn mean_lz(&self) -> f64 {
        self.sum_lz / self.n.max(1) as f64
    }
    /// Mean μ_eff.
    pub fn mean_mu(&self) -> f64 {
        self.sum_mu / self.n.max(1) as f64
    }
    /// Fraction of samples stuck.
    pub fn stick_fraction(&self) -> f64 {
        self.stuck as f64 / self.n.max(1) as f64
    }
}

/// Run a world for `opts.duration`, writing the outputs into `opts.out_dir`.
pub fn run(world: &mut World, opts: &RunOptions) -> Result<Summary> {
    std::fs::create_dir_all(&opts.out_dir)
        .with_context(|| format!("cannot create {}", opts.out_dir.display()))?;
    let dt = world.dt();
    let total_steps = (opts.duration / dt).round() as u64;
    let chunk = ((opts.sample_every / dt).round() as u64).max(1);
    let plate_path = opts.out_dir.join("plate.csv");
    let mut plate = std::io::BufWriter::new(
        std::fs::File::create(&plate_path)
            .with_context(|| format!("cannot write {}", plate_path.display()))?,
    );
    writeln!(plate, "{PLATE_CSV_HEADER}")?;
    let mut stats = PlateStats::new(world);
    let first = PlateSample::of(world);
    writeln!(plate, "{}", first.csv_row())?;
    stats.push(&first);
    let t_start = world.time();
    let bar = progress_bar(opts.progress, total_steps, "run");
    let clock = Instant::now();
    let mut done = 0;
    while done < total_steps {
        let k = chunk.min(total_steps - done);
        world.step_n(k);
        done += k;
        let s = PlateSample::checked(world)?;
        writeln!(plate, "{}", s.csv_row())?;
        stats.push(&s);
        bar.set_position(done);
    }
    let wall = clock.elapsed().as_secs_f64();
    bar.finish_and_clear();
    plate.flush()?;
    write_slips(&opts.out_dir.join("slips.csv"), &stats.slips.slips)?;
    let summary = summarize(world, &stats, t_start, done, wall);
    std::fs::write(
        opts.out_dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    state_io::save(
        world,
        &opts
            .out_dir
            .join(format!("final_state.{}", state_io::EXTENSION)),
    )?;
    Ok(summary)
}

/// Build the summary of a finished run.
pub fn summarize(w: &World, st: &PlateStats, t_start: f64, steps: u64, wall: f64) -> Summary {
    let s = &w.config.system;
    let mean_lz = st.mean_lz();
    let grain_volume: f64 = w.particles.radius[..w.n_grains]
        .iter()
        .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
        .sum();
    let omega_af = w.omega_af_at(mean_lz);
    Summary {
        n_grains: w.n_grains,
        t_start,
        t_end: w.time(),
        steps,
        mean_lz,
        packing_fraction: grain_volume / (s.lx * s.ly * mean_lz),
        mean_mu_eff: st.mean_mu(),
        min_mu_eff: st.min_mu,
        max_mu_eff: st.max_mu,
        stick_fraction: st.stick_fraction(),
        slip_count: st.slips.slips.len(),
        slips: st.slips.slips.clone(),
        omega_af,
        omega_af_over_pi: omega_af / std::f64::consts::PI,
        wall_time_s: wall,
        particle_steps_per_s: if wall > 0.0 {
            (w.particles.len() as u64 * steps) as f64 / wall
        } else {
            0.0
        },
    }
}

/// Write `slips.csv`.
pub fn write_slips(path: &Path, slips: &[Slip]) -> Result<()> {
    let mut out = String::from(SLIPS_CSV_HEADER);
    out.push('\n');
    for s in slips {
        out.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6e}\n",
            s.t_start, s.t_end, s.duration, s.dx, s.d_force, s.d_mu, s.v_max
        ));
    }
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))
}

/// A progress bar on stderr (hidden when `show` is false or stderr is not a terminal).
pub fn progress_bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg:>10} [{elapsed_precise}] {wide_bar} {percent:>3}% eta {eta}",
    ) {
        bar.set_style(style);
    }
    bar.set_message(what.to_string());
    bar
}
