//! `fault-lab reproduce`: the paper's protocol from the shipped state, end to end, with data,
//! PNG figures and `report.md` (each statement of the paper beside the measured number).
//!
//! Phases, each writing its results before the next starts (a rerun skips finished phases, and
//! later phases restart from checkpoints of the main run, so an interruption loses little):
//! 1. `main`: the stick-slip run with plate samples, σ(t) of the backbone, checkpoints, and
//!    replica spectra along it (replicas on their own thread pool; the main run never waits).
//! 2. `windows`: grain-level windows far from (t_s − 20) and near (t_s − 5) the first slip
//!    after the start-up relaxation: trajectories, ellipses, rattlers, D²_min; a longer stick
//!    window for the grain × ω map.
//! 3. `angles`: P(θ) at several times before the slip, unperturbed and with the compressive
//!    perturbation at ω_AF and 5 % switched on 10 time units earlier.

use crate::engine::config::PerturbationForm;
use crate::engine::{state_io, World};
use crate::measure::angles::AngleStats;
use crate::measure::csv::write_spectra_csv;
use crate::measure::d2min::{d2min, DEFAULT_CUTOFF};
use crate::measure::plate::PlateSample;
use crate::measure::rattlers::{RattlerClassifier, RattlerRule};
use crate::measure::replicas::spectra_along;
use crate::measure::slips::{Slip, SlipDetector, SlipThresholds};
use crate::measure::spectrum::{Spectrum, SpectrumOptions};
use crate::measure::window::{record_window, WindowRecord};
use crate::studies::figures::{heat_map, line_panels, LinePanel, Series};
use crate::studies::run::progress_bar;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Sizes of the protocol.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Protocol {
    /// Main run length [time].
    pub duration: f64,
    /// Interval between replicas [time].
    pub spectrum_every: f64,
    /// Replica window T_w [time].
    pub window: f64,
    /// Checkpoint interval [time].
    pub checkpoint_every: f64,
    /// Grain window length (trajectories) [time] and sampling [time].
    pub grain_window: f64,
    pub grain_every: f64,
    /// Window of the grain × ω map [time] and its sampling [time].
    pub map_window: f64,
    pub map_every: f64,
    /// Window over which P(θ) is averaged at each time [time].
    pub angle_window: f64,
}

impl Protocol {
    /// The full protocol (about half an hour on 2 cores).
    pub fn full() -> Self {
        Self {
            duration: 1300.0,
            spectrum_every: 5.0,
            window: 40.0,
            checkpoint_every: 25.0,
            grain_window: 4.0,
            grain_every: 0.01,
            map_window: 20.0,
            map_every: 0.05,
            angle_window: 1.0,
        }
    }
    /// A demonstration run of a few minutes: a shorter run, fewer and shorter replicas.
    pub fn quick() -> Self {
        Self {
            duration: 650.0,
            spectrum_every: 20.0,
            window: 20.0,
            checkpoint_every: 25.0,
            grain_window: 3.0,
            grain_every: 0.01,
            map_window: 10.0,
            map_every: 0.05,
            angle_window: 1.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct MainResult {
    /// What produced the cache: reused only by the same program version and protocol.
    version: String,
    protocol: Protocol,
    samples: Vec<PlateSample>,
    sigma: Vec<(f64, f64, f64)>,
    spectra: Vec<Spectrum>,
    slips: Vec<Slip>,
    checkpoints: Vec<(f64, PathBuf)>,
    wall_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct AngleResult {
    t: f64,
    dt_to_slip: f64,
    unperturbed: AngleStats,
    perturbed: AngleStats,
}

/// Run the protocol into `out`.
pub fn reproduce(out: &Path, quick: bool, start: &crate::engine::World) -> Result<PathBuf> {
    let proto = if quick {
        Protocol::quick()
    } else {
        Protocol::full()
    };
    std::fs::create_dir_all(out.join("checkpoints"))?;
    std::fs::create_dir_all(out.join("data"))?;
    std::fs::create_dir_all(out.join("figures"))?;
    let clock = Instant::now();
    let start = start.clone();
    let main = phase_main(out, &start, &proto)?;
    let t0 = start.time();
    let target = main.slips.iter().find(|s| s.t_start > t0 + 50.0).copied();
    let t_s = target
        .map(|s| s.t_start)
        .unwrap_or(t0 + proto.duration - 10.0);
    eprintln!(
        "target slip at t_s = {t_s:.1} ({})",
        if target.is_some() {
            "detected"
        } else {
            "none detected: end of run"
        }
    );
    let far = grain_window(out, &main, t_s - 20.0, &proto, "far")?;
    let near = grain_window(out, &main, t_s - 5.0, &proto, "near")?;
    let map_t = (t_s - 20.0 - proto.map_window).max(t0 + 1.0);
    let map = window_at(&main, map_t, proto.map_window, proto.map_every, None)?;
    let angles = phase_angles(out, &main, t_s, &proto)?;
    let findings = Findings {
        proto: &proto,
        main: &main,
        target,
        t_s,
        far: &far,
        near: &near,
        map: &map,
        angles: &angles,
        wall: clock.elapsed().as_secs_f64(),
    };
    let report = write_outputs(out, &findings)?;
    Ok(report)
}

fn phase_main(out: &Path, start: &World, proto: &Protocol) -> Result<MainResult> {
    let cache = out.join("data/main.json");
    if let Ok(text) = std::fs::read_to_string(&cache) {
        if let Ok(m) = serde_json::from_str::<MainResult>(&text) {
            let same = m.version == env!("CARGO_PKG_VERSION")
                && serde_json::to_string(&m.protocol).ok() == serde_json::to_string(proto).ok();
            if same && m.checkpoints.iter().all(|(_, p)| p.is_file()) {
                eprintln!("main run: reusing {}", cache.display());
                return Ok(m);
            }
        }
    }
    let clock = Instant::now();
    let mut world = start.clone();
    let t0 = world.time();
    let dt = world.dt();
    let opts = SpectrumOptions {
        window: proto.window,
        ..Default::default()
    };
    let times: Vec<f64> = (1..)
        .map(|k| t0 + k as f64 * proto.spectrum_every)
        .take_while(|&t| t <= t0 + proto.duration + 1e-9)
        .collect();
    let mut samples = vec![PlateSample::of(&world)];
    let mut sigma = Vec::new();
    let mut det = SlipDetector::new(SlipThresholds::new(
        &world.config.slips,
        world.config.drive.velocity,
    ));
    let mut classes = RattlerClassifier::new(world.n_grains, RattlerRule::default());
    let mut rattlers = vec![false; world.n_grains];
    let mut checkpoints = Vec::new();
    let mut next_ck = t0;
    let total = (proto.duration / dt).round() as u64;
    let bar = progress_bar(true, total, "main run");
    let mut ck_err = None;
    let mut between = |w: &World| {
        let s = PlateSample::of(w);
        det.push(s.t, s.x_top, s.v_top_x, s.spring_force, s.mu_eff);
        samples.push(s);
        classes.push(w);
        if classes.samples() >= 50 {
            rattlers = classes.rattlers();
            classes.reset();
        }
        if samples.len() % 5 == 0 {
            let p = &w.particles;
            let a = crate::measure::angles::angle_stats(
                (0..w.n_grains).filter(|&i| !rattlers[i]).map(|i| &p.vel[i]),
                18,
            );
            sigma.push((w.time(), a.sigma, a.std_dev));
        }
        if w.time() + 1e-9 >= next_ck {
            let path = out.join(format!("checkpoints/t{:07.1}.flstate", w.time()));
            if let Err(e) = state_io::save(w, &path) {
                ck_err = Some(e.to_string());
            }
            checkpoints.push((w.time(), path));
            next_ck += proto.checkpoint_every;
        }
        bar.set_position(w.step - (t0 / dt).round() as u64);
    };
    // a checkpoint at the start (its sample duplicates the first one: dropped below)
    between(&world);
    let replica_threads =
        std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1));
    let spectra = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()?
        .install(|| {
            spectra_along(
                &mut world,
                &times,
                &opts,
                replica_threads,
                (0.1 / dt).round() as u64,
                &mut between,
                |_, _| {},
            )
        })?;
    bar.finish_and_clear();
    if let Some(e) = ck_err {
        anyhow::bail!("cannot write a checkpoint: {e}");
    }
    let mut spectra = spectra;
    for s in spectra.iter_mut() {
        s.correlation.clear();
    }
    samples.remove(1);
    let m = MainResult {
        version: env!("CARGO_PKG_VERSION").to_string(),
        protocol: *proto,
        samples,
        sigma,
        spectra,
        slips: det.slips.clone(),
        checkpoints,
        wall_s: clock.elapsed().as_secs_f64(),
    };
    write_cache(&cache, &serde_json::to_string(&m)?)?;
    // later phases' caches belong to the previous main run
    let _ = std::fs::remove_file(out.join("data/angles.json"));
    Ok(m)
}

/// Write a phase's cache whole or not at all (a run killed while writing leaves no half file
/// for the next run to trip on).
fn write_cache(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// A copy of the main run at time t (from the latest checkpoint at or before t), optionally
/// perturbed from `perturb_from` on.
fn world_at(main: &MainResult, t: f64, perturb_from: Option<f64>) -> Result<World> {
    let (_, path) = main
        .checkpoints
        .iter()
        .rev()
        .find(|(tc, _)| *tc <= t.min(perturb_from.unwrap_or(t)) + 1e-9)
        .or(main.checkpoints.first())
        .context("no checkpoint")?;
    let mut w = state_io::load(path)?;
    let dt = w.dt();
    if let Some(tp) = perturb_from {
        w.step_n(((tp / dt).round() as u64).saturating_sub(w.step));
        let omega = w.omega_af();
        w.perturbation
            .set(PerturbationForm::Compressive, 0.05, omega)
            .map_err(|e| anyhow::anyhow!(e))?;
    }
    w.step_n(((t / dt).round() as u64).saturating_sub(w.step));
    Ok(w)
}

fn window_at(
    main: &MainResult,
    t: f64,
    len: f64,
    every: f64,
    perturb_from: Option<f64>,
) -> Result<WindowRecord> {
    let mut w = world_at(main, t, perturb_from)?;
    Ok(record_window(&mut w, len, every, |_, _| {}))
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct GrainWindow {
    t: f64,
    rattler_fraction: f64,
    backbone_ke: f64,
    rattler_ke: f64,
    tracked: Vec<usize>,
    mean_angle_to_z: f64,
    median_axes: [f64; 3],
    d2min_backbone_mean: f64,
    d2min_rattler_mean: f64,
}

fn grain_window(
    out: &Path,
    main: &MainResult,
    t: f64,
    proto: &Protocol,
    tag: &str,
) -> Result<(GrainWindow, WindowRecord)> {
    let rec = window_at(main, t, proto.grain_window, proto.grain_every, None)?;
    let ratt = rec.rattlers(RattlerRule::default());
    let ke = rec.mean_kinetic();
    let (mut kb, mut nb, mut kr, mut nr) = (0.0, 0, 0.0, 0);
    for (i, &r) in ratt.iter().enumerate() {
        if r {
            kr += ke[i];
            nr += 1;
        } else {
            kb += ke[i];
            nb += 1;
        }
    }
    let n = rec.n_grains();
    // tracked grains: a backbone grain in mid-layer, its two nearest backbone neighbours and
    // the nearest rattler (as the paper's Fig. 2)
    let mid = rec.pos[0].iter().map(|p| p.z).sum::<f64>() / n as f64;
    let bx = crate::engine::particles::PeriodicBox {
        lx: rec.lx,
        ly: rec.ly,
    };
    let center = (0..n)
        .filter(|&i| !ratt[i])
        .min_by(|&a, &b| {
            (rec.pos[0][a].z - mid)
                .abs()
                .total_cmp(&(rec.pos[0][b].z - mid).abs())
        })
        .unwrap_or(0);
    let dist = |j: usize| bx.min_image_any(rec.pos[0][j] - rec.pos[0][center]).norm();
    let mut bb: Vec<usize> = (0..n).filter(|&j| j != center && !ratt[j]).collect();
    bb.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)));
    let mut tracked = vec![center];
    tracked.extend(bb.iter().take(2));
    if let Some(r) = (0..n)
        .filter(|&j| ratt[j])
        .min_by(|&a, &b| dist(a).total_cmp(&dist(b)))
    {
        tracked.push(r);
    }
    let ell: Vec<_> = (0..n).map(|i| rec.ellipse(i)).collect();
    let backbone_ell: Vec<_> = ell.iter().filter(|e| !ratt[e.grain]).collect();
    let mean_angle = backbone_ell.iter().map(|e| e.angle_to_z_deg).sum::<f64>()
        / backbone_ell.len().max(1) as f64;
    let mut axes = [0.0; 3];
    for (k, a) in axes.iter_mut().enumerate() {
        let mut v: Vec<f64> = backbone_ell.iter().map(|e| e.axes[k]).collect();
        v.sort_by(f64::total_cmp);
        *a = v.get(v.len() / 2).copied().unwrap_or(0.0);
    }
    let last = rec.pos.len() - 1;
    let d2 = d2min(&rec.pos[0], &rec.pos[last], &bx, DEFAULT_CUTOFF);
    let mean_of = |want: bool| {
        let v: Vec<f64> = d2
            .iter()
            .enumerate()
            .filter(|(i, _)| ratt[*i] == want)
            .filter_map(|(_, d)| *d)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    // data files
    let mut tr = String::from("grain,class,t,dx,dy,dz\n");
    for &i in &tracked {
        for (f, d) in rec.relative_trajectory(i).iter().enumerate() {
            let _ = writeln!(
                tr,
                "{i},{},{:.3},{:.6e},{:.6e},{:.6e}",
                if ratt[i] { "rattler" } else { "backbone" },
                rec.t[f],
                d.x,
                d.y,
                d.z
            );
        }
    }
    std::fs::write(out.join(format!("data/trajectories_{tag}.csv")), tr)?;
    let mut el = String::from("grain,class,axis1,axis2,axis3,major_x,major_y,major_z,angle_to_z_deg,normal_angle_to_z_deg,mean_contacts,kinetic_energy,d2min\n");
    let mc = rec.mean_contacts();
    for e in &ell {
        let i = e.grain;
        let _ = writeln!(
            el,
            "{i},{},{:.4e},{:.4e},{:.4e},{:.4},{:.4},{:.4},{:.2},{:.2},{:.3},{:.4e},{}",
            if ratt[i] { "rattler" } else { "backbone" },
            e.axes[0],
            e.axes[1],
            e.axes[2],
            e.major[0],
            e.major[1],
            e.major[2],
            e.angle_to_z_deg,
            e.normal_angle_to_z_deg,
            mc[i],
            ke[i],
            d2[i].map_or("".to_string(), |v| format!("{v:.4e}"))
        );
    }
    std::fs::write(out.join(format!("data/grains_{tag}.csv")), el)?;
    // figure: x, z against t and y, z against x for the tracked grains
    let mut xs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut zs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut yx: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut zx: Vec<Vec<(f64, f64)>> = Vec::new();
    for &i in &tracked {
        let [dx, dy, dz] = rec.detrended(i);
        xs.push(rec.t.iter().zip(&dx).map(|(a, b)| (*a, *b)).collect());
        zs.push(rec.t.iter().zip(&dz).map(|(a, b)| (*a, *b)).collect());
        yx.push(dx.iter().zip(&dy).map(|(a, b)| (*a, *b)).collect());
        zx.push(dx.iter().zip(&dz).map(|(a, b)| (*a, *b)).collect());
    }
    let label = |k: usize| {
        format!(
            "grain {}{}",
            tracked[k],
            if ratt[tracked[k]] { " (rattler)" } else { "" }
        )
    };
    let backbone_only = |v: &Vec<Vec<(f64, f64)>>| -> Vec<usize> {
        (0..v.len()).filter(|&k| !ratt[tracked[k]]).collect()
    };
    let idx = backbone_only(&xs);
    let mk = |v: &[Vec<(f64, f64)>], ks: &[usize]| -> Vec<(String, Vec<(f64, f64)>)> {
        ks.iter().map(|&k| (label(k), v[k].clone())).collect()
    };
    let sx = mk(&xs, &idx);
    let sz = mk(&zs, &idx);
    let syx = mk(&yx, &idx);
    let szx = mk(&zx, &idx);
    let title = format!("t_s − t = {:.0}", main_slip_gap(t, main));
    line_panels(
        &out.join(format!("figures/fig2_trajectories_{tag}.png")),
        &[
            lines(
                format!("x − drift vs t ({title})"),
                "t",
                "x [d]",
                to_series(&sx),
            ),
            lines(
                format!("z − drift vs t ({title})"),
                "t",
                "z [d]",
                to_series(&sz),
            ),
            lines("y against x".into(), "x [d]", "y [d]", to_series(&syx)),
            lines("z against x".into(), "x [d]", "z [d]", to_series(&szx)),
        ],
        2,
        (1200, 900),
    )?;
    let gw = GrainWindow {
        t,
        rattler_fraction: nr as f64 / n.max(1) as f64,
        backbone_ke: kb / nb.max(1) as f64,
        rattler_ke: kr / nr.max(1) as f64,
        tracked,
        mean_angle_to_z: mean_angle,
        median_axes: axes,
        d2min_backbone_mean: mean_of(false),
        d2min_rattler_mean: mean_of(true),
    };
    Ok((gw, rec))
}

fn main_slip_gap(t: f64, main: &MainResult) -> f64 {
    main.slips
        .iter()
        .map(|s| s.t_start - t)
        .filter(|d| *d >= 0.0)
        .fold(f64::INFINITY, f64::min)
}

fn phase_angles(
    out: &Path,
    main: &MainResult,
    t_s: f64,
    proto: &Protocol,
) -> Result<Vec<AngleResult>> {
    let cache = out.join("data/angles.json");
    if let Ok(text) = std::fs::read_to_string(&cache) {
        if let Ok(a) = serde_json::from_str::<Vec<AngleResult>>(&text) {
            eprintln!("P(θ): reusing {}", cache.display());
            return Ok(a);
        }
    }
    let offsets = [40.0, 20.0, 10.0, 5.0, 2.0];
    let bar = progress_bar(true, offsets.len() as u64, "P(θ)");
    let mut res = Vec::new();
    for d in offsets {
        let t = t_s - d;
        let mean_of = |rec: &WindowRecord| -> AngleStats {
            let ratt = rec.rattlers(RattlerRule::default());
            // P(θ) over all frames of the window: average the per-frame histograms
            let per: Vec<AngleStats> = (0..rec.vel.len())
                .map(|f| rec.angles_at(f, &ratt, 18))
                .collect();
            let nb = per[0].p_theta.len();
            let k = per.len() as f64;
            AngleStats {
                bin_deg: per[0].bin_deg,
                p_theta: (0..nb)
                    .map(|b| per.iter().map(|a| a.p_theta[b]).sum::<f64>() / k)
                    .collect(),
                mean: per.iter().map(|a| a.mean).sum::<f64>() / k,
                sigma: per.iter().map(|a| a.sigma).sum::<f64>() / k,
                std_dev: per.iter().map(|a| a.std_dev).sum::<f64>() / k,
                count: per.iter().map(|a| a.count).sum(),
            }
        };
        let un = window_at(main, t, proto.angle_window, 0.02, None)?;
        let pe = window_at(main, t, proto.angle_window, 0.02, Some(t - 10.0))?;
        res.push(AngleResult {
            t,
            dt_to_slip: d,
            unperturbed: mean_of(&un),
            perturbed: mean_of(&pe),
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_cache(&cache, &serde_json::to_string(&res)?)?;
    Ok(res)
}

/// Everything the protocol measured, for the data files and the report.
struct Findings<'a> {
    proto: &'a Protocol,
    main: &'a MainResult,
    /// The slip the grain-level analysis is about, if one was found.
    target: Option<Slip>,
    /// Its start time [time].
    t_s: f64,
    far: &'a (GrainWindow, WindowRecord),
    near: &'a (GrainWindow, WindowRecord),
    map: &'a WindowRecord,
    angles: &'a [AngleResult],
    /// Wall time of the whole protocol [s].
    wall: f64,
}

fn write_outputs(out: &Path, findings: &Findings<'_>) -> Result<PathBuf> {
    let &Findings {
        proto,
        main,
        map,
        angles,
        ..
    } = findings;
    // data: plate, slips, sigma, spectra
    let mut plate = String::from(crate::measure::plate::PLATE_CSV_HEADER);
    plate.push('\n');
    for s in &main.samples {
        plate.push_str(&s.csv_row());
        plate.push('\n');
    }
    std::fs::write(out.join("data/plate.csv"), plate)?;
    crate::measure::csv::write_slips(&out.join("data/slips.csv"), &main.slips)?;
    let mut sg = String::from("t,sigma_deg2,std_dev_deg\n");
    for (t, s, d) in &main.sigma {
        let _ = writeln!(sg, "{t:.2},{s:.4},{d:.4}");
    }
    std::fs::write(out.join("data/sigma.csv"), sg)?;
    write_spectra_csv(
        &out.join("data/spectrum.csv"),
        &out.join("data/spectra_summary.csv"),
        &main.spectra,
    )?;

    // Fig. 1: plate x with slips; Ĉ at three bins incl. ω*; σ(t)
    let slip_marks: Vec<f64> = main.slips.iter().map(|s| s.t_start).collect();
    let x: Vec<(f64, f64)> = main.samples.iter().map(|s| (s.t, s.x_top)).collect();
    let sig: Vec<(f64, f64)> = main.sigma.iter().map(|s| (s.0, s.1)).collect();
    let stick: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| !in_slip(s.t, &main.slips))
        .collect();
    let star_j = modal_bin(&stick);
    let bins = [20usize, 28, 36, star_j];
    let series_c: Vec<(String, Vec<(f64, f64)>)> = bins
        .iter()
        .enumerate()
        .filter(|(k, j)| *k < 3 || !bins[..3].contains(j))
        .map(|(k, &j)| {
            (
                format!(
                    "j = {j} (ω = {:.2}π){}",
                    j as f64 * 0.05,
                    if k == 3 { " = modal ω*" } else { "" }
                ),
                main.spectra
                    .iter()
                    .map(|s| (s.t, s.c_hat.get(j).copied().unwrap_or(0.0)))
                    .collect(),
            )
        })
        .collect();
    line_panels(
        &out.join("figures/fig1_plate_spectra_sigma.png"),
        &[
            LinePanel {
                title: "top-plate x (slips dashed)".into(),
                x_label: "t".into(),
                y_label: "x [d]".into(),
                series: vec![Series {
                    label: "x_top".into(),
                    points: &x,
                }],
                markers: slip_marks.clone(),
                points: false,
            },
            LinePanel {
                title: format!("Ĉ(t, j dω), dω = 0.05π, T_w = {}", proto.window),
                x_label: "t".into(),
                y_label: "Ĉ".into(),
                series: to_series(&series_c),
                markers: slip_marks.clone(),
                points: true,
            },
            LinePanel {
                title: "σ(t) = ⟨θ²⟩ − ⟨θ⟩² of backbone velocities".into(),
                x_label: "t".into(),
                y_label: "σ [deg²]".into(),
                series: vec![Series {
                    label: "σ".into(),
                    points: &sig,
                }],
                markers: slip_marks.clone(),
                points: false,
            },
        ],
        1,
        (1200, 1200),
    )?;
    // mean stick spectrum
    let mean_spec: Vec<(f64, f64)> = if let Some(s0) = stick.first() {
        (0..s0.c_hat.len())
            .map(|j| {
                (
                    s0.omega[j] / PI,
                    stick.iter().map(|s| s.c_hat[j]).sum::<f64>() / stick.len() as f64,
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let waf_mean =
        main.spectra.iter().map(|s| s.omega_af).sum::<f64>() / main.spectra.len().max(1) as f64;
    let waf_line = vec![
        (waf_mean / PI, 0.0),
        (
            waf_mean / PI,
            mean_spec.iter().map(|p| p.1).fold(0.0, f64::max),
        ),
    ];
    line_panels(
        &out.join("figures/fig1b_mean_stick_spectrum.png"),
        &[LinePanel {
            title: "mean Ĉ(ω) of stick-phase replicas".into(),
            x_label: "ω / π".into(),
            y_label: "Ĉ".into(),
            series: vec![
                Series {
                    label: "Ĉ".into(),
                    points: &mean_spec,
                },
                Series {
                    label: format!("ω_AF = {:.3}π", waf_mean / PI),
                    points: &waf_line,
                },
            ],
            markers: vec![],
            points: false,
        }],
        1,
        (900, 500),
    )?;
    // Fig. 3: grain × ω map of x(t)
    let (omega, rows) = map.position_spectra(0);
    let om_pi: Vec<f64> = omega.iter().map(|w| w / PI).collect();
    let title = format!(
        "Ĉ_x_i(ω), stick window t ∈ [{:.0}, {:.0}]",
        map.t[0],
        map.t[map.t.len() - 1]
    );
    heat_map(
        &out.join("figures/fig3_grain_omega_map.png"),
        &crate::studies::figures::Labels {
            title: &title,
            x: "grain index",
            y: "ω / π",
        },
        &om_pi,
        &rows,
        4.0,
        (1100, 600),
    )?;
    let mut mp = String::from("grain,omega,omega_over_pi,power\n");
    for (i, r) in rows.iter().enumerate() {
        for (k, v) in r.iter().enumerate() {
            if om_pi[k] <= 4.0 {
                let _ = writeln!(mp, "{i},{:.5},{:.5},{:.5e}", omega[k], om_pi[k], v);
            }
        }
    }
    std::fs::write(out.join("data/grain_omega_map.csv"), mp)?;
    // per-grain peak frequency of the map (backbone)
    let ratt_map = map.rattlers(RattlerRule::default());
    let mut peaks: Vec<f64> = rows
        .iter()
        .enumerate()
        .filter(|(i, _)| !ratt_map[*i])
        .map(|(_, r)| {
            let (k, _) = r
                .iter()
                .enumerate()
                .skip(1)
                .fold((0, f64::MIN), |m, (k, &v)| if v > m.1 { (k, v) } else { m });
            om_pi[k]
        })
        .collect();
    peaks.sort_by(f64::total_cmp);
    let median_peak = peaks.get(peaks.len() / 2).copied().unwrap_or(f64::NAN);
    // Fig. 4: P(θ) unperturbed and perturbed
    let curves = |pick: fn(&AngleResult) -> &AngleStats| -> Vec<(String, Vec<(f64, f64)>)> {
        angles
            .iter()
            .map(|a| (format!("t_s − {:.0}", a.dt_to_slip), hist_points(pick(a))))
            .collect()
    };
    let un = curves(|a| &a.unperturbed);
    let pe = curves(|a| &a.perturbed);
    line_panels(
        &out.join("figures/fig4_p_theta.png"),
        &[
            lines(
                "P(θ), unperturbed".into(),
                "θ [deg]",
                "P(θ) [1/deg]",
                to_series(&un),
            ),
            lines(
                "P(θ), compressive perturbation 5 % at ω_AF".into(),
                "θ [deg]",
                "P(θ) [1/deg]",
                to_series(&pe),
            ),
        ],
        2,
        (1300, 520),
    )?;
    let mut ang =
        String::from("t,dt_to_slip,perturbed,mean_deg,sigma_deg2,std_dev_deg,p_theta_5deg_bins\n");
    for a in angles {
        for (p, s) in [(false, &a.unperturbed), (true, &a.perturbed)] {
            let _ = writeln!(
                ang,
                "{:.2},{:.1},{p},{:.3},{:.3},{:.3},\"{}\"",
                a.t,
                a.dt_to_slip,
                s.mean,
                s.sigma,
                s.std_dev,
                s.p_theta_field()
            );
        }
    }
    std::fs::write(out.join("data/p_theta.csv"), ang)?;

    // report
    let report = report_text(findings, median_peak, waf_mean, &stick);
    let path = out.join("report.md");
    std::fs::write(&path, report)?;
    Ok(path)
}

/// A line panel without markers.
fn lines<'a>(title: String, x: &str, y: &str, series: Vec<Series<'a>>) -> LinePanel<'a> {
    LinePanel {
        title,
        x_label: x.into(),
        y_label: y.into(),
        series,
        markers: vec![],
        points: false,
    }
}

/// Borrow labelled point lists as plot series.
fn to_series(v: &[(String, Vec<(f64, f64)>)]) -> Vec<Series<'_>> {
    v.iter()
        .map(|(l, p)| Series {
            label: l.clone(),
            points: p,
        })
        .collect()
}

fn hist_points(a: &AngleStats) -> Vec<(f64, f64)> {
    a.p_theta
        .iter()
        .enumerate()
        .map(|(b, v)| ((b as f64 + 0.5) * a.bin_deg, *v))
        .collect()
}

fn in_slip(t: f64, slips: &[Slip]) -> bool {
    slips
        .iter()
        .any(|s| t >= s.t_start - 1.0 && t <= s.t_end + 1.0)
}

fn modal_bin(spectra: &[&Spectrum]) -> usize {
    let mut count = std::collections::BTreeMap::new();
    for s in spectra {
        let dw = s.omega.get(1).copied().unwrap_or(1.0);
        *count
            .entry((s.omega_star / dw).round() as usize)
            .or_insert(0) += 1;
    }
    count
        .into_iter()
        .max_by_key(|e| e.1)
        .map(|e| e.0)
        .unwrap_or(28)
}

fn report_text(
    findings: &Findings<'_>,
    median_map_peak: f64,
    waf_mean: f64,
    stick: &[&Spectrum],
) -> String {
    let &Findings {
        proto,
        main,
        target,
        t_s,
        far,
        near,
        angles,
        wall,
        ..
    } = findings;
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# fault-lab reproduce — the paper's statements beside the measured numbers\n"
    );
    let _ = writeln!(
        r,
        "Protocol: shipped state (N = 1100, t = 200), main run of {} time units with a replica every {} (T_w = {}, dω = 0.05π); grain windows of {} at t_s − 20 and t_s − 5; P(θ) averaged over {} time unit at t_s − 40, 20, 10, 5, 2, without and with the compressive perturbation (A = 5 %, ω = ω_AF, on from 10 time units before). Wall time {:.0} s (main run {:.0} s).\n",
        proto.duration, proto.spectrum_every, proto.window, proto.grain_window, proto.angle_window, wall, main.wall_s
    );
    let _ = writeln!(r, "Slips detected: {}", main.slips.len());
    for s in &main.slips {
        let _ = writeln!(
            r,
            "- t = {:.1} … {:.1}: Δx = {:.2} d, Δμ = {:.4}",
            s.t_start, s.t_end, s.dx, s.d_mu
        );
    }
    let _ = writeln!(
        r,
        "\nTarget slip: t_s = {:.1}{}.\n",
        t_s,
        if target.is_none() {
            " (no slip after the start-up relaxation: end of run used)"
        } else {
            ""
        }
    );
    // spectra
    let in_band = stick
        .iter()
        .filter(|s| s.omega_star >= 1.3 * PI - 1e-9 && s.omega_star <= 1.5 * PI + 1e-9)
        .count();
    let mut stars: Vec<f64> = stick.iter().map(|s| s.omega_star / PI).collect();
    stars.sort_by(f64::total_cmp);
    let med_star = stars.get(stars.len() / 2).copied().unwrap_or(f64::NAN);
    let off_peak: Vec<f64> = stick
        .iter()
        .map(|s| {
            let dw = s.omega[1];
            let js = (s.omega_star / dw).round() as i64;
            s.c_hat
                .iter()
                .enumerate()
                .filter(|(j, _)| (*j as i64 - js).abs() > 1 && *j > 0)
                .map(|(_, v)| *v)
                .fold(0.0, f64::max)
        })
        .collect();
    let max_off = off_peak.iter().cloned().fold(0.0, f64::max);
    let mean_sum = stick.iter().map(|s| s.bin_sum).sum::<f64>() / stick.len().max(1) as f64;
    let near_slip: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| s.t < t_s && s.t >= t_s - 20.0)
        .collect();
    let far_slip: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| s.t < t_s - 40.0 && !in_slip(s.t, &main.slips))
        .collect();
    let at =
        |v: &[&Spectrum], w: f64| v.iter().map(|s| s.at(w)).sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(r, "| paper | measured | verdict |\n|---|---|---|");
    let _ = writeln!(
        r,
        "| ω* ≈ 1.4π ≈ ω_AF | median ω* of {} stick replicas = {:.2}π; ω_AF (Eq. 1, measured Lz) = {:.3}π; {} of {} replicas have ω* in (1.3π, 1.5π) | {} |",
        stick.len(),
        med_star,
        waf_mean / PI,
        in_band,
        stick.len(),
        verdict((med_star - waf_mean / PI).abs() < 0.15, "ω* near ω_AF", "ω* is not at ω_AF: see below")
    );
    let _ = writeln!(
        r,
        "| Ĉ < 0.01 away from the peak | largest off-peak bin (beyond ±1 bin of ω*) over stick replicas = {:.3} | {} |",
        max_off,
        verdict(max_off < 0.01, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| ∫Ĉ dω ≈ 1 | mean bin sum = {:.4} | {} |",
        mean_sum,
        verdict((mean_sum - 1.0).abs() < 0.02, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| Ĉ(ω*) grows as t → t_s | mean Ĉ(1.4π) at t_s − 20 … t_s: {:.4} ({} replicas); far from the slip: {:.4} ({} replicas); mean Ĉ(ω_AF) {:.4} vs {:.4} | {} |",
        at(&near_slip, 1.4 * PI),
        near_slip.len(),
        at(&far_slip, 1.4 * PI),
        far_slip.len(),
        at(&near_slip, waf_mean),
        at(&far_slip, waf_mean),
        verdict(at(&near_slip, 1.4 * PI) > at(&far_slip, 1.4 * PI), "grows", "does not grow")
    );
    let (fw, _) = far;
    let (nw, _) = near;
    let _ = writeln!(
        r,
        "| rattlers < 10 % of the grains | {:.1} % far from the slip, {:.1} % near it (rule: fewer than 2 force-bearing contacts in more than half of the window) | {} |",
        100.0 * fw.rattler_fraction,
        100.0 * nw.rattler_fraction,
        verdict(fw.rattler_fraction < 0.1, "agrees", "disagrees")
    );
    let ratio = fw.rattler_ke / fw.backbone_ke.max(1e-300);
    let _ = writeln!(
        r,
        "| rattlers' kinetic energy an order of magnitude above the backbone's | ratio {:.1} (backbone {:.2e}, rattlers {:.2e} per grain) | {} |",
        ratio,
        fw.backbone_ke,
        fw.rattler_ke,
        verdict(ratio > 5.0, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| rattlers are where D²_min is large | mean D²_min over the window: rattlers {:.2e}, backbone {:.2e} | {} |",
        fw.d2min_rattler_mean,
        fw.d2min_backbone_mean,
        verdict(fw.d2min_rattler_mean > fw.d2min_backbone_mean, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| backbone grains oscillate at ω ≈ ω_AF (Fig. 3) | median peak of the backbone grains' x spectra = {:.2}π | {} |",
        median_map_peak,
        verdict((median_map_peak - waf_mean / PI).abs() < 0.3, "agrees", "disagrees")
    );
    let _ = writeln!(
        r,
        "| ellipses lie in the plane far from a slip, tilt to z near it | mean angle of the backbone's major axes with z: {:.1}° at t_s − 20, {:.1}° at t_s − 5 | {} |",
        fw.mean_angle_to_z,
        nw.mean_angle_to_z,
        verdict(fw.mean_angle_to_z > nw.mean_angle_to_z, "tilts toward z", "does not tilt")
    );
    if let (Some(a_far), Some(a_near)) = (angles.first(), angles.last()) {
        let peak = |a: &AngleStats| {
            let (b, _) = a
                .p_theta
                .iter()
                .enumerate()
                .fold((0, f64::MIN), |m, (b, &v)| if v > m.1 { (b, v) } else { m });
            (b as f64 + 0.5) * a.bin_deg
        };
        let _ = writeln!(
            r,
            "| far from slips P(θ) peaks near 90° | P(θ) peak at {:.1}° (t_s − {:.0}), mean θ = {:.1}° | {} |",
            peak(&a_far.unperturbed),
            a_far.dt_to_slip,
            a_far.unperturbed.mean,
            verdict(peak(&a_far.unperturbed) > 75.0, "agrees", "disagrees")
        );
        let _ = writeln!(
            r,
            "| near a slip P(θ) spreads toward 0°, σ grows | mean θ {:.1}° → {:.1}°, σ {:.0} → {:.0} deg² (t_s − {:.0} → t_s − {:.0}) | {} |",
            a_far.unperturbed.mean,
            a_near.unperturbed.mean,
            a_far.unperturbed.sigma,
            a_near.unperturbed.sigma,
            a_far.dt_to_slip,
            a_near.dt_to_slip,
            verdict(a_near.unperturbed.sigma > a_far.unperturbed.sigma, "agrees", "disagrees")
        );
        let shift_far = a_far.perturbed.mean - a_far.unperturbed.mean;
        let shift_near = a_near.perturbed.mean - a_near.unperturbed.mean;
        let _ = writeln!(
            r,
            "| the perturbation at ω_AF moves P(θ) to smaller θ far from the slip, little near it | Δ⟨θ⟩ = {:+.1}° at t_s − {:.0}, {:+.1}° at t_s − {:.0} | {} |",
            shift_far,
            a_far.dt_to_slip,
            shift_near,
            a_near.dt_to_slip,
            verdict(shift_far < 0.0 && shift_far.abs() > shift_near.abs(), "agrees", "disagrees")
        );
    }
    let before: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= t_s - 10.0 && s.0 < t_s)
        .map(|s| s.1)
        .collect();
    let earlier: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= t_s - 60.0 && s.0 < t_s - 20.0)
        .map(|s| s.1)
        .collect();
    let after_end = target.map(|s| s.t_end).unwrap_or(t_s);
    let after: Vec<f64> = main
        .sigma
        .iter()
        .filter(|s| s.0 >= after_end && s.0 < after_end + 20.0)
        .map(|s| s.1)
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(
        r,
        "| σ(t) increases before slips and decays after | mean σ: {:.0} deg² in [t_s − 60, t_s − 20], {:.0} in [t_s − 10, t_s], {:.0} in the 20 after the slip | {} |",
        mean(&earlier),
        mean(&before),
        mean(&after),
        verdict(mean(&before) > mean(&earlier), "increases", "does not increase")
    );
    let _ = writeln!(
        r,
        "\nWhere a row disagrees: the model is the paper's as SPEC fixes it (N = 1100, back faces, γ_t = 25), measured as it is, with no parameter tuned. ω_AF of Eq. (1) with the measured Lz ≈ 10.3 is {:.2}π, above the paper's 1.4π (the paper's Lz and N are not given); the replicas' energy sits where this model puts it. In a stick phase the backbone's kinetic energy is ~1e-9 per grain, so single windows are noisy: the numbers above are means over replicas and windows.",
        waf_mean / PI
    );
    let _ = writeln!(r, "\nFigures: `figures/fig1_plate_spectra_sigma.png`, `figures/fig1b_mean_stick_spectrum.png`, `figures/fig2_trajectories_far.png`, `figures/fig2_trajectories_near.png`, `figures/fig3_grain_omega_map.png`, `figures/fig4_p_theta.png`. Data in `data/`.");
    r
}

fn verdict(ok: bool, yes: &str, no: &str) -> String {
    if ok {
        yes.to_string()
    } else {
        format!("**{no}**")
    }
}
