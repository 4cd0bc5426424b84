//! One task of a study: prepare the task's state from its seed, run the production for the
//! protocol's time, take stick-phase replicas at the protocol's times (with their variants)
//! and a grain window of the running world at each, and write the results into the task's
//! folder — built under a temporary name and renamed when complete, so that a folder with
//! `result.json` is always whole and an interrupted task leaves nothing that counts.
//!
//! Files: `result.json` ([`TaskResult`]), `replicas.csv` (one row per replica and variant:
//! the figures of `analysis::spectral_figures`), `spectra.csv` (Ĉ of the Eq. (2) replicas),
//! `windows.csv` (the grain windows' velocity-spectrum peaks), `slips.csv`, `plate.csv`
//! (every 0.1); with the protocol's ring-down `ring.json`, and with its song `song.csv` (the
//! song figures of each spectrogram window) and `seismogram.csv` (the bottom plate's normal
//! force every `record_dt`).

use super::{ReplicaVariant, Study, StudyDir, TaskSpec};
use crate::engine::{Vec3, World};
use crate::measure::acoustics::ringdown::bottom_normal_force;
use crate::measure::acoustics::seismogram::Seismogram;
use crate::measure::plate::{PlateStats, PLATE_CSV_HEADER};
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::rattlers::{RattlerClassifier, RattlerRule};
use crate::measure::slips::Slip;
use crate::measure::spectral_figures::{
    median, remove_mean_profile, replica_figures, spectral_figures, velocity_psd, ReplicaFigures,
    SpectralFigures,
};
use crate::measure::spectrum::{correlation, grain_velocities, spectrum_of_correlation};
use crate::measure::spectrum::{SpectrumOptions, Taper};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Instant;

/// The standard replica's measurement: Eq. (2) as written (all grains, raw velocities,
/// sampled every `sample_dt`).
pub(crate) const EQ2: &str = "eq2";

/// A grain window more than this long before the next slip counts as "far" from it [time].
pub(crate) const FAR_FROM_SLIP: f64 = 20.0;

/// Everything a task measured (the figures the study's tables are made of).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    /// The task.
    pub task: TaskSpec,
    /// Grains N.
    pub n_grains: usize,
    /// Production duration [time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub duration: f64,
    /// Number of completed slips of both classes (failures and micro-slips).
    pub slips: usize,
    /// Slips of both classes per 1000 time units.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub slips_per_1000: f64,
    /// Of them, failures (none in a result written before slips had classes).
    #[serde(default)]
    pub failures: Option<usize>,
    /// Failures per 1000 time units.
    #[serde(default)]
    pub failures_per_1000: Option<f64>,
    /// Median failure duration [time] and size Δx [d].
    #[serde(default)]
    pub failure_duration_median: Option<f64>,
    /// See `failure_duration_median`.
    #[serde(default)]
    pub failure_size_median: Option<f64>,
    /// Median and largest slip duration [time] (NaN without slips).
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub slip_duration_median: f64,
    /// See `slip_duration_median`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub slip_duration_max: f64,
    /// Median and largest slip size Δx [d].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub slip_size_median: f64,
    /// See `slip_size_median`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub slip_size_max: f64,
    /// Fraction of plate samples stuck (|v| < stick_factor · V).
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub stuck_fraction: f64,
    /// Mean μ_eff.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub mean_mu: f64,
    /// Mean Lz [d].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub mean_lz: f64,
    /// ω_AF of Eq. (1) at the mean Lz [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_af: f64,
    /// Replica times skipped because a slip was open [count].
    pub replicas_skipped_in_slip: usize,
    /// Spectral figures per measurement variant (`eq2`, `coarse_0.25`, `backbone`,
    /// `profile_removed`, and the variants with a run of their own).
    pub spectra: BTreeMap<String, SpectralFigures>,
    /// Median backbone velocity-spectrum peak above 0.5π of the grain windows far from /
    /// near the next slip [rad/time], and their median contrast.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub psd_peak_omega_far: f64,
    /// See `psd_peak_omega_far`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub psd_peak_contrast_far: f64,
    /// See `psd_peak_omega_far`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub psd_peak_omega_near: f64,
    /// See `psd_peak_omega_far`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub psd_peak_contrast_near: f64,
    /// Windows far / near.
    pub windows_far: usize,
    /// See `windows_far`.
    pub windows_near: usize,
    /// Wall time of the preparation and of the rest [s].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub prepare_s: f64,
    /// See `prepare_s`.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub measure_s: f64,
    /// Program version that computed it.
    pub version: String,
    /// The ring-down after the run, if the protocol asks for one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ring: Option<TaskRing>,
    /// The song figures around the ring-down's ω_ring, if the protocol asks for them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub song: Option<super::song::TaskSong>,
}

/// Run a task unless its result exists; write its folder atomically.
pub(crate) fn run_task(dir: &StudyDir, study: &Study, t: &TaskSpec) -> Result<()> {
    if dir.is_done(t) {
        return Ok(());
    }
    let cfg = study.config(t)?;
    let clock = Instant::now();
    let mut world = crate::engine::state::prepare::prepare(&cfg, 1, |_, _, _| {})
        .map_err(|e| anyhow::anyhow!("task {}: {e}", t.index))?;
    let prepare_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let m = measure(&mut world, &study.protocol)
        .with_context(|| format!("task {} ({})", t.index, t.label()))?;
    let mut result = m.result(
        t.clone(),
        &study.protocol,
        prepare_s,
        clock.elapsed().as_secs_f64(),
    );
    // the state at the end of the run, before the ring-down runs on: the song's floor
    let end_of_run = study.protocol.song.then(|| world.clone());
    let ring = if study.protocol.ringdown_states > 0 {
        let opts = study
            .protocol
            .ringdown(world.dt())
            .map_err(|e| anyhow::anyhow!("task {}: protocol.ringdown_*: {e}", t.index))?;
        let cores = crate::measure::cores::Cores::new(Some(1)).map_err(anyhow::Error::msg)?;
        let never = std::sync::atomic::AtomicBool::new(false);
        let r = crate::measure::acoustics::ringdown::ringdown(&mut world, &opts, &cores, &never)
            .with_context(|| format!("task {} ({}): ring-down", t.index, t.label()))?;
        let lz = r.states.iter().map(|s| s.lz).sum::<f64>() / r.states.len().max(1) as f64;
        result.ring = Some(TaskRing {
            omega: r.omega,
            omega_se: r.omega_se,
            gamma: r.gamma,
            gamma_se: r.gamma_se,
            rings_found: r.rings_found,
            states: r.states.len(),
            omega_af: r.omega_af_eq1,
            lz,
        });
        Some(r)
    } else {
        None
    };
    let mut song_csv = None;
    if let (Some(end), Some(r)) = (&end_of_run, &result.ring) {
        if r.omega.is_finite() && r.omega > 0.0 {
            let input = super::song::SongInput {
                seismogram: &m.seismogram,
                slips: &m.slips,
                eq2: &m.eq2,
                load: end.pressure() * end.bx.lx * end.bx.ly,
            };
            let (song, csv) = super::song::task_song(&input, end, r.omega)
                .map_err(|e| anyhow::anyhow!("task {} ({}): song: {e}", t.index, t.label()))?;
            result.song = Some(song);
            song_csv = Some(csv);
        }
    }
    let tasks = dir.tasks_dir();
    std::fs::create_dir_all(&tasks)?;
    let tmp = tasks.join(format!("{}.tmp-{}", t.folder(), std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    std::fs::write(tmp.join("plate.csv"), &m.plate_csv)?;
    crate::measure::csv::write_slips(&tmp.join("slips.csv"), &m.slips)?;
    std::fs::write(tmp.join("replicas.csv"), m.replicas_csv())?;
    std::fs::write(tmp.join("spectra.csv"), &m.spectra_csv)?;
    std::fs::write(tmp.join("windows.csv"), m.windows_csv())?;
    if let Some(r) = &ring {
        std::fs::write(tmp.join("ring.json"), serde_json::to_string_pretty(r)?)?;
    }
    if let Some(csv) = &song_csv {
        std::fs::write(tmp.join("song.csv"), csv)?;
        std::fs::write(tmp.join("seismogram.csv"), m.seismogram_csv())?;
    }
    std::fs::write(
        tmp.join("result.json"),
        serde_json::to_string_pretty(&result)?,
    )?;
    let done = tasks.join(t.folder());
    if done.exists() {
        // an earlier, unfinished attempt of another process (no result.json): replace it
        std::fs::remove_dir_all(&done)?;
    }
    std::fs::rename(&tmp, &done)
        .with_context(|| format!("cannot move {} into place", tmp.display()))?;
    Ok(())
}

/// The measurement variants of a protocol, by the names of the tables.
pub(crate) fn variant_names(p: &super::Protocol) -> Vec<String> {
    let mut v = vec![EQ2.to_string()];
    v.extend(p.coarse_sample_dt.iter().map(|c| format!("coarse_{c}")));
    v.push("backbone".into());
    v.push("profile_removed".into());
    v.extend(p.replica_variants.iter().map(|r| r.name().to_string()));
    v
}

/// A task's ring-down: ω_ring and Γ over its stick states (`ring.json` has the states).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRing {
    /// Mean ω_ring [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega: f64,
    /// Its standard error.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_se: f64,
    /// Mean Γ [1/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub gamma: f64,
    /// Its standard error.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub gamma_se: f64,
    /// States with a ring, of `states`.
    pub rings_found: usize,
    /// States rung.
    pub states: usize,
    /// Eq. (1)'s ω_AF of the first state [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_af: f64,
    /// Mean Lz of the states [d].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub lz: f64,
}

/// One replica's figures for one variant.
#[derive(Debug, Clone)]
struct ReplicaRow {
    t: f64,
    variant: String,
    figures: ReplicaFigures,
    bin_sum: f64,
}

/// One grain window's figures.
#[derive(Debug, Clone)]
struct WindowRow {
    t: f64,
    backbone_fraction: f64,
    peak_omega: f64,
    peak_contrast: f64,
    to_next_slip: f64,
}

/// What `measure` gathered.
struct Measured {
    n_grains: usize,
    duration: f64,
    stats: PlateStats,
    slips: Vec<Slip>,
    omega_af: f64,
    skipped: usize,
    rows: Vec<ReplicaRow>,
    windows: Vec<WindowRow>,
    plate_csv: String,
    spectra_csv: String,
    /// The bottom plate's normal force every `record_dt` (with the protocol's song only).
    seismogram: Seismogram,
    /// Eq. (2)'s (ω, Ĉ) of each replica (with the protocol's song only).
    eq2: Vec<(Vec<f64>, Vec<f64>)>,
}

impl Measured {
    /// `seismogram.csv`: time and the bottom plate's normal force [k_m d].
    fn seismogram_csv(&self) -> String {
        let s = &self.seismogram;
        let mut out = String::from("t,bottom_normal\n");
        for (k, f) in s.data.iter().enumerate() {
            let _ = writeln!(out, "{:.4},{f:.9e}", s.t0 + k as f64 * s.dt);
        }
        out
    }

    fn result(
        &self,
        task: TaskSpec,
        p: &super::Protocol,
        prepare_s: f64,
        measure_s: f64,
    ) -> TaskResult {
        let durations = self.slips.iter().map(|s| s.duration);
        let sizes = self.slips.iter().map(|s| s.dx);
        let max = |v: &mut dyn Iterator<Item = f64>| v.fold(f64::NAN, f64::max);
        // every variant of the protocol has its entry, with no replicas if none was taken
        let mut by_variant: BTreeMap<String, Vec<ReplicaFigures>> = variant_names(p)
            .into_iter()
            .map(|v| (v, Vec::new()))
            .collect();
        for r in &self.rows {
            by_variant
                .entry(r.variant.clone())
                .or_default()
                .push(r.figures);
        }
        let spectra = by_variant
            .iter()
            .map(|(k, v)| (k.clone(), spectral_figures(v)))
            .collect();
        let (far, near): (Vec<&WindowRow>, Vec<&WindowRow>) = self
            .windows
            .iter()
            .partition(|w| w.to_next_slip > FAR_FROM_SLIP);
        TaskResult {
            task,
            n_grains: self.n_grains,
            duration: self.duration,
            slips: self.slips.len(),
            slips_per_1000: self.slips.len() as f64 * 1000.0 / self.duration,
            failures: Some(self.slips.iter().filter(|s| s.is_failure()).count()),
            failures_per_1000: Some(
                self.slips.iter().filter(|s| s.is_failure()).count() as f64 * 1000.0
                    / self.duration,
            ),
            failure_duration_median: Some(median(
                self.slips
                    .iter()
                    .filter(|s| s.is_failure())
                    .map(|s| s.duration),
            )),
            failure_size_median: Some(median(
                self.slips.iter().filter(|s| s.is_failure()).map(|s| s.dx),
            )),
            slip_duration_median: median(durations.clone()),
            slip_duration_max: max(&mut durations.clone()),
            slip_size_median: median(sizes.clone()),
            slip_size_max: max(&mut sizes.clone()),
            stuck_fraction: self.stats.stick_fraction(),
            mean_mu: self.stats.mean_mu(),
            mean_lz: self.stats.mean_lz(),
            omega_af: self.omega_af,
            replicas_skipped_in_slip: self.skipped,
            spectra,
            psd_peak_omega_far: median(far.iter().map(|w| w.peak_omega)),
            psd_peak_contrast_far: median(far.iter().map(|w| w.peak_contrast)),
            psd_peak_omega_near: median(near.iter().map(|w| w.peak_omega)),
            psd_peak_contrast_near: median(near.iter().map(|w| w.peak_contrast)),
            windows_far: far.len(),
            windows_near: near.len(),
            prepare_s,
            measure_s,
            version: env!("CARGO_PKG_VERSION").to_string(),
            ring: None,
            song: None,
        }
    }

    fn replicas_csv(&self) -> String {
        let mut s = String::from(
            "t,variant,near_af,off_af_max,high_peak,high_peak_omega,low_weight,omega_star,star_near_af,omega_af,bin_sum\n",
        );
        for r in &self.rows {
            let f = &r.figures;
            let _ = writeln!(
                s,
                "{:.3},{},{:.6e},{:.6e},{:.6e},{:.6},{:.6e},{:.6},{},{:.6},{:.6}",
                r.t,
                r.variant,
                f.near_af,
                f.off_af_max,
                f.high_peak,
                f.high_peak_omega,
                f.low_weight,
                f.omega_star,
                u8::from(f.star_near_af),
                f.omega_af,
                r.bin_sum
            );
        }
        s
    }

    fn windows_csv(&self) -> String {
        let mut s =
            String::from("t,backbone_fraction,psd_peak_omega,psd_peak_contrast,to_next_slip\n");
        for w in &self.windows {
            let _ = writeln!(
                s,
                "{:.3},{:.4},{:.6},{:.4},{:.3}",
                w.t, w.backbone_fraction, w.peak_omega, w.peak_contrast, w.to_next_slip
            );
        }
        s
    }
}

/// The velocities of a replica run (or of a grain window), with the backbone found over it.
struct Recorded {
    frames: Vec<Vec<Vec3>>,
    z0: Vec<f64>,
    backbone: Vec<bool>,
    mean_lz: f64,
}

/// The backbone (not rattlers) of a classified window.
fn backbone_of(classes: &RattlerClassifier) -> Vec<bool> {
    classes.rattlers().iter().map(|&r| !r).collect()
}

/// Samples between two contact counts for the backbone rule (every 0.5 time units at the
/// default sampling).
fn count_every(sample_dt: f64) -> usize {
    ((0.5 / sample_dt).round() as usize).max(1)
}

/// Run a replica of `world` (the drive stopped; the variant's change made) for the window,
/// recording grain velocities every `sample_dt`.
fn record_replica(
    world: &World,
    p: &super::Protocol,
    variant: Option<ReplicaVariant>,
) -> Result<Recorded> {
    let mut r = world.clone();
    r.set_drive_velocity(0.0);
    match variant {
        Some(ReplicaVariant::SpringRemoved) => r.hand_over_drive(0.0, 0.0),
        Some(ReplicaVariant::PlateFrozen) => r.freeze_top_plate(),
        None => {}
    }
    let every = (p.record_dt / r.dt()).round() as u64;
    let n = (p.window / p.record_dt).round() as usize;
    let mut classes = RattlerClassifier::new(r.n_grains, RattlerRule::default());
    let ce = count_every(p.record_dt);
    let mut frames = Vec::with_capacity(n + 1);
    let z0 = r.particles.pos[..r.n_grains].iter().map(|x| x.z).collect();
    let mut lz = 0.0;
    let mut stepper = crate::engine::Stepper::new(1);
    for k in 0..=n {
        if k > 0 {
            stepper.step_n(&mut r, every);
        }
        frames.push(grain_velocities(&r));
        lz += r.lz();
        if k % ce == 0 {
            classes.push(&r);
        }
    }
    if !r.top.pos.z.is_finite()
        || frames
            .last()
            .is_some_and(|f| f.iter().any(|v| !v.x.is_finite()))
    {
        bail!("a replica diverged at t = {}", r.time());
    }
    Ok(Recorded {
        frames,
        z0,
        backbone: backbone_of(&classes),
        mean_lz: lz / (n + 1) as f64,
    })
}

/// Ĉ of recorded frames taken every `dt_frames`, each `stride`-th used.
fn spectrum_of(frames: &[Vec<Vec3>], dt_frames: f64, stride: usize) -> (Vec<f64>, Vec<f64>, f64) {
    let picked: Vec<Vec<Vec3>> = frames.iter().step_by(stride).cloned().collect();
    let c = correlation(&picked);
    let opts = SpectrumOptions {
        window: (picked.len().saturating_sub(1)) as f64 * dt_frames * stride as f64,
        sample_dt: dt_frames * stride as f64,
        taper: Taper::Hann,
        ..SpectrumOptions::default()
    };
    spectrum_of_correlation(&c, opts.sample_dt, &opts)
}

/// The task's production run with its measurements.
fn measure(world: &mut World, p: &super::Protocol) -> Result<Measured> {
    let dt = world.dt();
    let sample_steps = (p.record_dt / dt).round() as u64;
    let plate_every = ((0.1 / p.record_dt).round() as usize).max(1);
    let total = (p.run_time / p.record_dt).round() as usize;
    let mut times = p.replica_times().into_iter().peekable();
    let mut probe = Probe::new(world, ProbeOptions::default());
    let mut plate_csv = format!("{PLATE_CSV_HEADER}\n");
    let first = probe.observe(world)?.sample;
    plate_csv.push_str(&first.csv_row());
    plate_csv.push('\n');
    let mut rows = Vec::new();
    let mut spectra_csv = String::from("t,omega,c_hat\n");
    let mut skipped = 0;
    let window_len = (p.grain_window / p.record_dt).round() as usize;
    // an open grain window: its start, its frames, its backbone rule's counts
    type OpenWindow = (f64, Vec<Vec<Vec3>>, RattlerClassifier);
    let mut window: Option<OpenWindow> = None;
    let mut done_windows: Vec<(f64, Recorded)> = Vec::new();
    let ce = count_every(p.record_dt);
    let mut lz_sum = 0.0;
    let mut lz_n = 0usize;
    let mut stepper = crate::engine::Stepper::new(1);
    let mut seismogram = Seismogram {
        t0: world.time(),
        dt: p.record_dt,
        unit: "k_m d".into(),
        data: Vec::new(),
    };
    let mut eq2 = Vec::new();
    for k in 0..=total {
        if k > 0 {
            stepper.step_n(world, sample_steps);
        }
        if p.song {
            seismogram.data.push(bottom_normal_force(world));
        }
        let t_rel = k as f64 * p.record_dt;
        if k > 0 && k % plate_every == 0 {
            let s = probe.observe(world)?.sample;
            plate_csv.push_str(&s.csv_row());
            plate_csv.push('\n');
            lz_sum += s.lz;
            lz_n += 1;
        }
        if let Some((tw, frames, classes)) = window.as_mut() {
            frames.push(grain_velocities(world));
            if frames.len() % ce == 1 {
                classes.push(world);
            }
            if frames.len() > window_len {
                let rec = Recorded {
                    frames: std::mem::take(frames),
                    z0: Vec::new(),
                    backbone: backbone_of(classes),
                    mean_lz: 0.0,
                };
                done_windows.push((*tw, rec));
                window = None;
            }
        }
        while times.peek().is_some_and(|&t| t <= t_rel + 1e-9) {
            let t_abs = world.time();
            times.next();
            if probe.slips().in_slip() {
                skipped += 1;
                continue;
            }
            replicas_at(world, p, t_abs, &mut rows, &mut spectra_csv, &mut eq2)?;
            if window_len > 0 && window.is_none() {
                let mut classes = RattlerClassifier::new(world.n_grains, RattlerRule::default());
                classes.push(world);
                window = Some((t_abs, vec![grain_velocities(world)], classes));
            }
        }
    }
    let slips = probe.slips().slips.clone();
    let next_slip = |t: f64| {
        slips
            .iter()
            .map(|s| s.t_start)
            .filter(|&s| s >= t)
            .fold(f64::INFINITY, f64::min)
            - t
    };
    let windows = done_windows
        .iter()
        .map(|(t, rec)| {
            let psd = velocity_psd(&rec.frames, p.record_dt, &rec.backbone);
            WindowRow {
                t: *t,
                backbone_fraction: rec.backbone.iter().filter(|&&b| b).count() as f64
                    / rec.backbone.len().max(1) as f64,
                peak_omega: psd.peak_omega,
                peak_contrast: psd.peak_contrast,
                to_next_slip: next_slip(*t),
            }
        })
        .collect();
    let mean_lz = if lz_n > 0 {
        lz_sum / lz_n as f64
    } else {
        world.lz()
    };
    Ok(Measured {
        n_grains: world.n_grains,
        duration: p.run_time,
        omega_af: world.omega_af_at(mean_lz),
        stats: probe.stats().clone(),
        slips,
        skipped,
        rows,
        windows,
        plate_csv,
        spectra_csv,
        seismogram,
        eq2: if p.song { eq2 } else { Vec::new() },
    })
}

/// The replicas at one time: the standard one with the measurement variants computed from
/// its velocities, then each variant with a run of its own.
fn replicas_at(
    world: &World,
    p: &super::Protocol,
    t: f64,
    rows: &mut Vec<ReplicaRow>,
    spectra_csv: &mut String,
    eq2_spectra: &mut Vec<(Vec<f64>, Vec<f64>)>,
) -> Result<()> {
    let rec = record_replica(world, p, None)?;
    let w_af = world.omega_af_at(rec.mean_lz);
    let mut push = |variant: String, (omega, c_hat, bin_sum): (Vec<f64>, Vec<f64>, f64)| {
        rows.push(ReplicaRow {
            t,
            variant,
            figures: replica_figures(&omega, &c_hat, w_af),
            bin_sum,
        });
    };
    let stride = |dt: f64| ((dt / p.record_dt).round() as usize).max(1);
    let eq2 = spectrum_of(&rec.frames, p.record_dt, stride(p.sample_dt));
    for (o, c) in eq2.0.iter().zip(&eq2.1) {
        let _ = writeln!(spectra_csv, "{t:.3},{o:.6},{c:.6e}");
    }
    if p.song {
        eq2_spectra.push((eq2.0.clone(), eq2.1.clone()));
    }
    push(EQ2.to_string(), eq2);
    for &c in &p.coarse_sample_dt {
        push(
            format!("coarse_{c}"),
            spectrum_of(&rec.frames, p.record_dt, stride(c)),
        );
    }
    // the variants of the velocities, at Eq. (2)'s sampling
    let picked: Vec<Vec<Vec3>> = rec
        .frames
        .iter()
        .step_by(stride(p.sample_dt))
        .cloned()
        .collect();
    let backbone: Vec<Vec<Vec3>> = picked
        .iter()
        .map(|f| {
            f.iter()
                .zip(&rec.backbone)
                .filter(|(_, &b)| b)
                .map(|(v, _)| *v)
                .collect()
        })
        .collect();
    push("backbone".into(), spectrum_of(&backbone, p.sample_dt, 1));
    let profile = remove_mean_profile(&picked, &rec.z0, p.profile_slab);
    push(
        "profile_removed".into(),
        spectrum_of(&profile, p.sample_dt, 1),
    );
    for &v in &p.replica_variants {
        let r = record_replica(world, p, Some(v))?;
        push(
            v.name().to_string(),
            spectrum_of(&r.frames, p.record_dt, stride(p.sample_dt)),
        );
    }
    Ok(())
}
