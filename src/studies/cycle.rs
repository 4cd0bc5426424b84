//! `fault-lab cycle`: does the fault sing through the stick phase, and does Ĉ(t, ω_ring) rise
//! before slips? One run with its seismogram (every 0.01) and a replica every `replica_every`
//! (Eq. (2)'s, drive stopped, window `window`), the figures binned on both sides of every slip
//! (`measure::acoustics::cycle`): the seismogram's song share and amplitude around ω_ring (a
//! window of 10 binned by its end before a slip, by its start after one, so that no window
//! binned before a slip holds any of it), the grains' kinetic energy at ω_ring (a lock-in on
//! every grain's velocity, time constant 5: the mode's energy measured without a mode), and the
//! replicas' weight near ω_ring under Eq. (2), its fluctuation variant and its z-components.
//! Writes `cycle.json`, `cycle.csv`, `replicas.csv`, `cycle.png`.

use crate::engine::World;
use crate::measure::acoustics::cycle::{
    check_replica_budget, conditioned, decay_rate, replica_variants, BinStat, LockIn,
    ReplicaVariants, Side,
};
use crate::measure::acoustics::ringdown::bottom_normal_force;
use crate::measure::acoustics::seismogram::{spectrogram, Seismogram, SpectrogramOptions};
use crate::measure::cores::Cores;
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::replicas::replicas_along;
use crate::measure::slips::Slip;
use crate::measure::spectrum::SpectrumOptions;
use crate::studies::figures::{line_panels, LinePanel, Series};
use crate::studies::run::progress_bar;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::Path;

/// The seismogram's cadence [time units].
const SEISMOGRAM_EVERY: f64 = 0.01;
/// The grains' lock-in at ω_ring: its time constant [time units] (a band of about ±0.2 rad/time
/// around ω_ring, a few periods of it) and how often its energy is sampled.
const LOCK_IN_TAU: f64 = 5.0;
const LOCK_IN_EVERY: f64 = 1.0;
/// Longest run [time units].
pub(crate) const MAX_DURATION: f64 = 20_000.0;
/// Most replicas of one run.
pub(crate) const MAX_REPLICAS: usize = 5_000;

/// What to run.
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct CycleOptions {
    /// Simulated duration [time units].
    pub duration: f64,
    /// Interval between replicas [time units].
    pub replica_every: f64,
    /// The replicas' window T_w [time units].
    pub window: f64,
    /// The fault's ω_ring [rad/time].
    pub omega_ring: f64,
    /// The ring's decay rate Γ [1/time units], if measured.
    pub gamma_ring: Option<f64>,
}

/// One figure on both sides of the slips.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Conditioned {
    /// What it is.
    pub figure: &'static str,
    /// Binned by the time to the next slip's start.
    pub before: Vec<BinStat>,
    /// Binned by the time since the last slip's end.
    pub after: Vec<BinStat>,
}

/// What `cycle.json` holds.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct CycleReport {
    /// The options.
    pub options: CycleOptions,
    /// Start and end of the run [time units].
    pub t_start: f64,
    pub t_end: f64,
    /// Eq. (1)'s ω_AF at the start [rad/time].
    pub omega_af: f64,
    /// The slips detected.
    pub slips: Vec<Slip>,
    /// The six figures, binned.
    pub figures: Vec<Conditioned>,
    /// The song amplitude's decay rate after slips (`decay_rate` of its after-bins) [1/time].
    pub song_amplitude_decay_after: f64,
    /// Mean song share over the before-bins −40 … −10 (deep stick) and −10 … 0 (near a slip).
    pub song_share_deep_stick: f64,
    pub song_share_near_slip: f64,
    /// The grains' energy at ω_ring: its decay rate after slips [1/time] (an amplitude decaying
    /// at Γ gives an energy decaying at 2Γ) and its mean near slips over deep stick.
    pub band_energy_decay_after: f64,
    pub band_energy_rise: f64,
    /// Each correlation's weight near ω_ring near slips (−10 … 0) over that in deep stick.
    pub eq2_rise: f64,
    pub fluctuation_rise: f64,
    pub z_only_rise: f64,
    /// Wall-clock time [s].
    pub wall_s: f64,
}

/// Check the options; the error names the field.
pub(crate) fn validate(opts: &CycleOptions, n_grains: usize) -> Result<SpectrumOptions> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !ok(opts.duration) || opts.duration > MAX_DURATION {
        bail!(
            "--duration must be in (0, {MAX_DURATION}] time units (got {})",
            opts.duration
        );
    }
    if !ok(opts.replica_every) || opts.duration / opts.replica_every > MAX_REPLICAS as f64 {
        bail!(
            "--replica-every must be > 0 with at most {MAX_REPLICAS} replicas in the run (got {})",
            opts.replica_every
        );
    }
    if !ok(opts.omega_ring) || opts.omega_ring > 100.0 {
        bail!(
            "--omega-ring must be in (0, 100] rad/time (got {})",
            opts.omega_ring
        );
    }
    let spec = SpectrumOptions {
        window: opts.window,
        ..Default::default()
    };
    check_replica_budget(n_grains, &spec).map_err(|e| anyhow::anyhow!("--window: {e}"))?;
    Ok(spec)
}

/// Run `world` (advanced by the run) and measure; writes the outputs into `out`.
pub(crate) fn cycle(
    world: &mut World,
    opts: &CycleOptions,
    cores: &Cores,
    out: &Path,
) -> Result<CycleReport> {
    let spec = validate(opts, world.n_grains)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let clock = std::time::Instant::now();
    let (t0, dt) = (world.time(), world.dt());
    let omega_af = world.omega_af();
    let load = world.pressure() * world.bx.lx * world.bx.ly;
    let times: Vec<f64> = (1..)
        .map(|k| t0 + k as f64 * opts.replica_every)
        .take_while(|&t| t <= t0 + opts.duration + 1e-9)
        .collect();
    if times.is_empty() {
        bail!("--duration is shorter than --replica-every: no replica");
    }
    let seis_steps = ((SEISMOGRAM_EVERY / dt).round() as u64).max(1);
    let plate_steps = seis_steps * ((0.1 / dt / seis_steps as f64).round() as u64).max(1);
    let step0 = world.step;
    let mut trace = vec![bottom_normal_force(world)];
    let n = world.n_grains;
    let mass = world.particles.mass[..n].to_vec();
    let mut lock_in = LockIn::new(n, opts.omega_ring, LOCK_IN_TAU);
    let lock_every = ((LOCK_IN_EVERY / (seis_steps as f64 * dt)).round() as u64).max(1);
    let mut band_energy: Vec<(f64, f64)> = Vec::new();
    let mut probe = Probe::new(world, ProbeOptions::default());
    // the first plate sample at the start, as `run` takes it (a slip under way opens there)
    probe.observe(world)?;
    let mut diverged = None;
    let bar = progress_bar(true, times.len() as u64, "replicas");
    let ring = opts.omega_ring;
    let variants: Vec<ReplicaVariants> = replicas_along(
        world,
        &times,
        cores,
        seis_steps,
        |w| {
            let since = w.step - step0;
            if since.is_multiple_of(seis_steps) {
                trace.push(bottom_normal_force(w));
                lock_in.push(w.time(), seis_steps as f64 * dt, &w.particles.vel[..n]);
                // the lock-in's first time constants are its start-up, not the fault
                if (since / seis_steps).is_multiple_of(lock_every)
                    && w.time() - t0 >= 3.0 * LOCK_IN_TAU
                {
                    band_energy.push((w.time(), lock_in.energy(&mass)));
                }
            }
            if since.is_multiple_of(plate_steps) {
                if let Err(e) = probe.observe(w) {
                    diverged.get_or_insert(e.to_string());
                }
            }
        },
        |d, _| bar.set_position(d as u64),
        |copy| replica_variants(copy, &spec, ring),
    )?;
    bar.finish_and_clear();
    if let Some(e) = diverged {
        bail!("the run: {e}");
    }
    let slips = probe.slips().slips.clone();
    let seismogram = Seismogram {
        t0,
        dt: seis_steps as f64 * dt,
        unit: "k_m d".into(),
        data: trace,
    };
    let sg_opts = SpectrogramOptions::default();
    let sg = spectrogram(&seismogram, &sg_opts, ring, load).map_err(anyhow::Error::msg)?;
    let half = sg_opts.window / 2.0;
    // before a slip a window counts at its end, after one at its start
    let song = |pick: fn(&crate::measure::acoustics::seismogram::Song) -> f64, name| Conditioned {
        figure: name,
        before: conditioned(
            &sg.song
                .iter()
                .map(|s| (s.t + half, pick(s)))
                .collect::<Vec<_>>(),
            &slips,
            Side::Before,
        ),
        after: conditioned(
            &sg.song
                .iter()
                .map(|s| (s.t - half, pick(s)))
                .collect::<Vec<_>>(),
            &slips,
            Side::After,
        ),
    };
    let replica = |pick: fn(&ReplicaVariants) -> f64, name| {
        let samples: Vec<(f64, f64)> = variants.iter().map(|v| (v.t, pick(v))).collect();
        Conditioned {
            figure: name,
            before: conditioned(&samples, &slips, Side::Before),
            after: conditioned(&samples, &slips, Side::After),
        }
    };
    // the lock-in's energy at t covers about its last τ: counted at t before a slip, at t − τ
    // after one
    let energy = Conditioned {
        figure: "grains' kinetic energy at ω_ring [k_m d²]",
        before: conditioned(&band_energy, &slips, Side::Before),
        after: conditioned(
            &band_energy
                .iter()
                .map(|&(t, e)| (t - LOCK_IN_TAU, e))
                .collect::<Vec<_>>(),
            &slips,
            Side::After,
        ),
    };
    let figures = vec![
        song(|s| s.share, "song share"),
        song(|s| s.amplitude, "song amplitude [load]"),
        energy,
        replica(|v| v.eq2, "Eq. (2) Σ Ĉ within 0.1π of ω_ring"),
        replica(|v| v.fluctuation, "fluctuation Σ Ĉ within 0.1π of ω_ring"),
        replica(|v| v.z_only, "z-velocities Σ Ĉ within 0.1π of ω_ring"),
    ];
    let mean_over = |bins: &[BinStat], lo: f64, hi: f64| {
        let v: Vec<f64> = bins
            .iter()
            .filter(|b| b.centre > lo && b.centre < hi && b.mean.is_finite())
            .map(|b| b.mean)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let rise =
        |f: &Conditioned| mean_over(&f.before, -10.0, 0.0) / mean_over(&f.before, -40.0, -10.0);
    let report = CycleReport {
        options: *opts,
        t_start: t0,
        t_end: world.time(),
        omega_af,
        song_amplitude_decay_after: decay_rate(&figures[1].after),
        song_share_deep_stick: mean_over(&figures[0].before, -40.0, -10.0),
        song_share_near_slip: mean_over(&figures[0].before, -10.0, 0.0),
        band_energy_decay_after: decay_rate(&figures[2].after),
        band_energy_rise: rise(&figures[2]),
        eq2_rise: rise(&figures[3]),
        fluctuation_rise: rise(&figures[4]),
        z_only_rise: rise(&figures[5]),
        slips,
        figures,
        wall_s: clock.elapsed().as_secs_f64(),
    };
    write_outputs(out, &report, &variants)?;
    Ok(report)
}

/// `cycle.json`, `cycle.csv` (a row per side and bin: the centre, then mean, se and slips of
/// each figure), `replicas.csv` (each replica's three weights) and `cycle.png` (the figures'
/// mean ± se against t − t_s before and t − t_e after, in the layout of the paper's Fig. 1
/// central panels).
fn write_outputs(out: &Path, r: &CycleReport, variants: &[ReplicaVariants]) -> Result<()> {
    std::fs::write(out.join("cycle.json"), serde_json::to_string_pretty(r)?)?;
    let keys = [
        "song_share",
        "song_amplitude",
        "band_energy",
        "eq2",
        "fluctuation",
        "z_only",
    ];
    let mut csv = String::from("side,centre");
    for k in keys {
        let _ = write!(csv, ",{k}_mean,{k}_se,{k}_slips");
    }
    csv.push('\n');
    for (side, pick) in [
        (
            "before",
            (|f: &Conditioned| &f.before) as fn(&Conditioned) -> &Vec<BinStat>,
        ),
        ("after", |f: &Conditioned| &f.after),
    ] {
        let n = pick(&r.figures[0]).len();
        for b in 0..n {
            let _ = write!(csv, "{side},{:.1}", pick(&r.figures[0])[b].centre);
            for f in &r.figures {
                let s = pick(f)[b];
                let _ = write!(csv, ",{:.6e},{:.6e},{}", s.mean, s.se, s.slips);
            }
            csv.push('\n');
        }
    }
    std::fs::write(out.join("cycle.csv"), csv)?;
    let mut rep = String::from("t,eq2,fluctuation,z_only\n");
    for v in variants {
        let _ = writeln!(
            rep,
            "{:.3},{:.6e},{:.6e},{:.6e}",
            v.t, v.eq2, v.fluctuation, v.z_only
        );
    }
    std::fs::write(out.join("replicas.csv"), rep)?;
    type Labelled = (String, Vec<(f64, f64)>);
    let band = |bins: &[BinStat]| -> Vec<Labelled> {
        let at = |s: f64| -> Vec<(f64, f64)> {
            bins.iter()
                .filter(|b| b.mean.is_finite())
                .map(|b| {
                    (
                        b.centre,
                        b.mean + s * if b.se.is_finite() { b.se } else { 0.0 },
                    )
                })
                .collect()
        };
        vec![
            ("mean".into(), at(0.0)),
            ("− se".into(), at(-1.0)),
            ("+ se".into(), at(1.0)),
        ]
    };
    let data: Vec<(String, String, Vec<Labelled>)> = r
        .figures
        .iter()
        .flat_map(|f| {
            [
                (
                    format!("{} before slips", f.figure),
                    "t − t_s (next slip's start)".to_string(),
                    band(&f.before),
                ),
                (
                    format!("{} after slips", f.figure),
                    "t − t_e (last slip's end)".to_string(),
                    band(&f.after),
                ),
            ]
        })
        .collect();
    let panels: Vec<LinePanel> = data
        .iter()
        .map(|(title, x, series)| LinePanel {
            title: format!(
                "{title} (ω_ring = {:.3}π, {} slips)",
                r.options.omega_ring / PI,
                r.slips.len()
            ),
            x_label: x.clone(),
            y_label: String::new(),
            series: series
                .iter()
                .map(|(label, points)| Series {
                    label: label.clone(),
                    points,
                })
                .collect(),
            markers: vec![0.0],
            points: true,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        })
        .collect();
    line_panels(&out.join("cycle.png"), &panels, 2, (1200, 1500))
}
