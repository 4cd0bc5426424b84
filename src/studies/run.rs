//! The headless run loop: advance a world for a duration, sample the plate signals, detect
//! slips, and write `plate.csv`, `slips.csv`, `summary.json`, the final state and the fault's
//! seismogram (`seismogram.csv`: both plates' total normal forces at a fine cadence) with its
//! running spectrogram and song share (`spectrogram.csv`, `spectrogram.png`).

use crate::engine::io::state_io;
use crate::engine::Stepper;
use crate::engine::World;
use crate::measure::csv::write_slips;
use crate::measure::plate::{PlateStats, PLATE_CSV_HEADER};
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::slips::Slip;
use crate::studies::acoustics::{write_spectrogram, SongCentre};
use anyhow::{Context, Result};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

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
    /// Number of completed slips of both classes.
    pub slip_count: usize,
    /// Of them, failures (macroscopic slips: Δμ ≥ slips.failure_min_dmu and Δx ≥
    /// slips.failure_min_dx)…
    pub failure_count: usize,
    /// …and micro-slips.
    pub micro_slip_count: usize,
    /// The slips, each with its class.
    pub slips: Vec<Slip>,
    /// ω_AF from the mean Lz [rad/time], and in units of π.
    pub omega_af: f64,
    pub omega_af_over_pi: f64,
    /// The fault's measured resonance ω_ring [rad/time] (in units of π, its standard error),
    /// and the command that measured it: known for a preset's state as shipped, null for
    /// any other start (`fault-lab ringdown` measures it).
    pub omega_ring: Option<f64>,
    pub omega_ring_over_pi: Option<f64>,
    pub omega_ring_se: Option<f64>,
    pub omega_ring_measured_with: Option<String>,
    /// Median song share of the seismogram's stick windows (`spectrogram.csv`): around
    /// ω_ring when it is known, else around ω_AF, as `song_centre` (`omega_ring`/`omega_af`)
    /// says; null without a seismogram or a window of 10 time units clear of slips.
    pub song_share_stick_median: Option<f64>,
    pub song_centre: Option<String>,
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
    /// Threads stepping the world (see [`Stepper::new`]).
    pub threads: usize,
    /// Sampling interval of `seismogram.csv` [time] (none: no seismogram).
    pub seismogram_every: Option<f64>,
    /// The start's measured resonance, for the summary (none: not measured).
    pub ring: Option<crate::engine::io::shipped::MeasuredRing>,
}

/// Header of `seismogram.csv`: time, the bottom plate's total normal force (its spheres and
/// its back face, compressive positive) and the grains' normal force on the top plate
/// (upwards positive) [k_m d].
pub(crate) const SEISMOGRAM_CSV_HEADER: &str = "t,bottom_normal,top_normal";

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
    let mut probe = Probe::new(world, ProbeOptions::default());
    let first = probe.observe(world)?;
    writeln!(plate, "{}", first.sample.csv_row())?;
    let t_start = world.time();
    let mut seis = match opts.seismogram_every {
        Some(every) => {
            let g = ((every / dt).round() as u64).max(1);
            let path = opts.out_dir.join("seismogram.csv");
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(&path)
                    .with_context(|| format!("cannot write {}", path.display()))?,
            );
            writeln!(f, "{SEISMOGRAM_CSV_HEADER}")?;
            let first = write_seismogram_row(&mut f, world)?;
            Some((g, f, vec![first]))
        }
        None => None,
    };
    let bar = progress_bar(opts.progress, total_steps, "run");
    let clock = Instant::now();
    let mut done = 0;
    let mut next_plate = chunk.min(total_steps);
    let mut stepper = Stepper::new(opts.threads);
    while done < total_steps {
        // the next plate sample or seismogram sample, whichever comes first (the trajectory
        // does not depend on how the steps are grouped)
        let next_seis = seis
            .as_ref()
            .map_or(u64::MAX, |(g, _, _)| (done / g + 1) * g);
        let stop = next_plate.min(next_seis).min(total_steps);
        stepper.step_n(world, stop - done);
        done = stop;
        if let Some((g, f, trace)) = seis.as_mut() {
            if done % *g == 0 {
                trace.push(write_seismogram_row(f, world)?);
            }
        }
        if done == next_plate {
            let o = probe.observe(world)?;
            writeln!(plate, "{}", o.sample.csv_row())?;
            bar.set_position(done);
            next_plate = (done + chunk).min(total_steps);
        }
    }
    let wall = clock.elapsed().as_secs_f64();
    bar.finish_and_clear();
    plate.flush()?;
    let mut summary = summarize(world, probe.stats(), t_start, done, wall, opts.ring);
    if let Some((g, mut f, trace)) = seis {
        f.flush()?;
        let seismogram = crate::measure::acoustics::seismogram::Seismogram {
            t0: t_start,
            dt: g as f64 * dt,
            unit: "k_m d".into(),
            data: trace,
        };
        let centre = SongCentre::of(summary.omega_ring, summary.omega_af);
        let load = world.pressure() * world.bx.lx * world.bx.ly;
        let share = write_spectrogram(
            &opts.out_dir.join("spectrogram.csv"),
            &opts.out_dir.join("spectrogram.png"),
            &seismogram,
            &probe.slips().slips,
            centre,
            load,
        )?;
        summary.song_share_stick_median = share.is_finite().then_some(share);
        summary.song_centre = Some(centre.name.into());
    }
    write_slips(&opts.out_dir.join("slips.csv"), &probe.slips().slips)?;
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

/// One row of `seismogram.csv`; returns the bottom plate's normal force [k_m d].
fn write_seismogram_row(f: &mut impl Write, w: &World) -> Result<f64> {
    use crate::measure::acoustics::ringdown::{bottom_normal_force, top_normal_force};
    let bottom = bottom_normal_force(w);
    writeln!(
        f,
        "{:.6},{:.9e},{:.9e}",
        w.time(),
        bottom,
        top_normal_force(w)
    )?;
    Ok(bottom)
}

/// Build the summary of a finished run.
pub(crate) fn summarize(
    w: &World,
    st: &PlateStats,
    t_start: f64,
    steps: u64,
    wall: f64,
    ring: Option<crate::engine::io::shipped::MeasuredRing>,
) -> Summary {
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
        failure_count: st.slips.failures().count(),
        micro_slip_count: st.slips.slips.len() - st.slips.failures().count(),
        slips: st.slips.slips.clone(),
        omega_af,
        omega_af_over_pi: omega_af / std::f64::consts::PI,
        omega_ring: ring.map(|r| r.omega),
        omega_ring_over_pi: ring.map(|r| r.omega / std::f64::consts::PI),
        omega_ring_se: ring.map(|r| r.omega_se),
        omega_ring_measured_with: ring.map(|r| r.measured_with.to_string()),
        song_share_stick_median: None,
        song_centre: None,
        wall_time_s: wall,
        particle_steps_per_s: if wall > 0.0 {
            (w.particles.len() as u64 * steps) as f64 / wall
        } else {
            0.0
        },
    }
}

/// A progress bar on stderr (hidden when `show` is false or stderr is not a terminal).
pub(crate) fn progress_bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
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
