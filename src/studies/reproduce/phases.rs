//! The phases of the reproduction and their results: the main run (plate, σ, checkpoints,
//! replica spectra), the grain windows, P(θ) before the slip; each phase's cache.

use super::*;
use crate::engine::state::particles::PeriodicBox;
use crate::measure::window::Ellipse;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct MainResult {
    /// What produced the cache: reused only by the same program version and protocol.
    pub(super) version: String,
    pub(super) protocol: Protocol,
    pub(super) samples: Vec<PlateSample>,
    pub(super) sigma: Vec<(f64, f64, f64)>,
    pub(super) spectra: Vec<Spectrum>,
    pub(super) slips: Vec<Slip>,
    pub(super) checkpoints: Vec<(f64, PathBuf)>,
    /// The fault's seismogram: the bottom plate's normal force [k_m d] every
    /// [`SEISMOGRAM_EVERY`] from the start (empty in a cache of an older protocol: rerun).
    #[serde(default)]
    pub(super) seismogram: Vec<f64>,
    pub(super) wall_s: f64,
}

/// The main run's seismogram cadence [time]: the run's default.
pub(super) const SEISMOGRAM_EVERY: f64 = 0.01;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct AngleResult {
    pub(super) t: f64,
    pub(super) dt_to_slip: f64,
    pub(super) unperturbed: AngleStats,
    pub(super) perturbed: AngleStats,
}

pub(super) fn phase_main(
    out: &Path,
    start: &World,
    proto: &Protocol,
    cores: &Cores,
) -> Result<MainResult> {
    let cache = out.join("data/main.json");
    if let Ok(text) = std::fs::read_to_string(&cache) {
        if let Ok(m) = serde_json::from_str::<MainResult>(&text) {
            let same = m.version == env!("CARGO_PKG_VERSION")
                && serde_json::to_string(&m.protocol).ok() == serde_json::to_string(proto).ok();
            if same && !m.seismogram.is_empty() && m.checkpoints.iter().all(|(_, p)| p.is_file()) {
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
    // σ every 5 samples (0.5 time units), the initial sample above counted as the first
    let mut probe = Probe::new(
        &world,
        ProbeOptions {
            classes: true,
            sigma_every: Some(5),
        },
    );
    let mut diverged = None;
    let mut checkpoints = Vec::new();
    let mut next_ck = t0;
    let total = (proto.duration / dt).round() as u64;
    let bar = progress_bar(true, total, "main run");
    let mut ck_err = None;
    // the world stops every seismogram sample; the plate, σ and checkpoints every 0.1 as before
    let seis_steps = ((SEISMOGRAM_EVERY / dt).round() as u64).max(1);
    let plate_steps = seis_steps * ((0.1 / dt / seis_steps as f64).round() as u64).max(1);
    let step0 = world.step;
    let mut seismogram = Vec::new();
    let mut between = |w: &World| {
        let since = w.step - step0;
        if since.is_multiple_of(seis_steps) {
            seismogram.push(crate::measure::acoustics::ringdown::bottom_normal_force(w));
        }
        if !since.is_multiple_of(plate_steps) {
            return;
        }
        match probe.observe(w) {
            Ok(o) => {
                samples.push(o.sample);
                sigma.extend(o.sigma);
            }
            Err(e) => {
                diverged.get_or_insert(e.to_string());
            }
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
    let spectra = spectra_along(
        &mut world,
        &times,
        &opts,
        cores,
        seis_steps,
        &mut between,
        |_, _| {},
    )?;
    bar.finish_and_clear();
    if let Some(e) = diverged {
        anyhow::bail!("main run: {e}");
    }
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
        slips: probe.slips().slips.clone(),
        checkpoints,
        seismogram,
        wall_s: clock.elapsed().as_secs_f64(),
    };
    write_cache(&cache, &serde_json::to_string(&m)?)?;
    // later phases' caches belong to the previous main run
    let _ = std::fs::remove_file(out.join("data/angles.json"));
    Ok(m)
}

/// Write a phase's cache whole or not at all (a run killed while writing leaves no half file
/// for the next run to trip on).
pub(super) fn write_cache(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// A copy of the main run at time t (from the latest checkpoint at or before t), optionally
/// perturbed from `perturb_from` on.
pub(super) fn world_at(main: &MainResult, t: f64, perturb_from: Option<f64>) -> Result<World> {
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

pub(super) fn window_at(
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
pub(super) struct GrainWindow {
    pub(super) t: f64,
    pub(super) rattler_fraction: f64,
    pub(super) backbone_ke: f64,
    pub(super) rattler_ke: f64,
    pub(super) tracked: Vec<usize>,
    pub(super) mean_angle_to_z: f64,
    pub(super) median_axes: [f64; 3],
    pub(super) d2min_backbone_mean: f64,
    pub(super) d2min_rattler_mean: f64,
}

pub(super) fn grain_window(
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
    let bx = crate::engine::state::particles::PeriodicBox {
        lx: rec.lx,
        ly: rec.ly,
    };
    let tracked = tracked_grains(&rec, &ratt, &bx);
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
    write_window_csvs(out, tag, &rec, &ratt, &tracked, &ell, (&ke, &d2))?;
    fig2(out, tag, &rec, &ratt, &tracked, main_slip_gap(t, main))?;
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

/// The grains Fig. 2 follows (as the paper's): a backbone grain in mid-layer, its two nearest
/// backbone neighbours and the nearest rattler.
fn tracked_grains(rec: &WindowRecord, ratt: &[bool], bx: &PeriodicBox) -> Vec<usize> {
    let n = rec.n_grains();
    let mid = rec.pos[0].iter().map(|p| p.z).sum::<f64>() / n as f64;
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
    tracked
}

/// A grain window's data files: the tracked grains' trajectories and every grain's ellipse,
/// class, contacts, kinetic energy (`ke`) and D²_min (`d2`).
fn write_window_csvs(
    out: &Path,
    tag: &str,
    rec: &WindowRecord,
    ratt: &[bool],
    tracked: &[usize],
    ell: &[Ellipse],
    (ke, d2): (&[f64], &[Option<f64>]),
) -> Result<()> {
    let mut tr = String::from("grain,class,t,dx,dy,dz\n");
    for &i in tracked {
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
    for e in ell {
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
    Ok(())
}

/// Fig. 2: x and z of the tracked backbone grains against t, y and z against x, for a window
/// `gap` time units before the next slip.
fn fig2(
    out: &Path,
    tag: &str,
    rec: &WindowRecord,
    ratt: &[bool],
    tracked: &[usize],
    gap: f64,
) -> Result<()> {
    let mut xs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut zs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut yx: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut zx: Vec<Vec<(f64, f64)>> = Vec::new();
    for &i in tracked {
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
    let title = format!("t_s − t = {gap:.0}");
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
    Ok(())
}

pub(super) fn main_slip_gap(t: f64, main: &MainResult) -> f64 {
    main.slips
        .iter()
        .map(|s| s.t_start - t)
        .filter(|d| *d >= 0.0)
        .fold(f64::INFINITY, f64::min)
}

/// The grain-level windows after the main run: far from and near the slip, the stick window
/// of the grain × ω map, and P(θ) at each offset before the slip without and with the
/// perturbation; every window an independent task on the cores.
pub(super) struct Windows {
    pub(super) far: (GrainWindow, WindowRecord),
    pub(super) near: (GrainWindow, WindowRecord),
    pub(super) map: WindowRecord,
    pub(super) angles: Vec<AngleResult>,
}

/// Times before the slip at which P(θ) is measured [time].
const ANGLE_OFFSETS: [f64; 5] = [40.0, 20.0, 10.0, 5.0, 2.0];

/// What one window task yields.
enum WindowTask {
    Grain(Box<(GrainWindow, WindowRecord)>),
    Map(WindowRecord),
    Angle(AngleStats),
}

pub(super) fn phase_windows(
    out: &Path,
    main: &MainResult,
    (t0, t_s): (f64, f64),
    proto: &Protocol,
    cores: &Cores,
) -> Result<Windows> {
    let cache = out.join("data/angles.json");
    let cached = std::fs::read_to_string(&cache)
        .ok()
        .and_then(|text| serde_json::from_str::<Vec<AngleResult>>(&text).ok());
    if cached.is_some() {
        eprintln!("P(θ): reusing {}", cache.display());
    }
    type Job<'a> = Box<dyn FnOnce() -> Result<WindowTask> + Send + 'a>;
    let grain = |t: f64, tag: &'static str| -> Job<'_> {
        Box::new(move || {
            grain_window(out, main, t, proto, tag).map(|g| WindowTask::Grain(Box::new(g)))
        })
    };
    let map_t = (t_s - 20.0 - proto.map_window).max(t0 + 1.0);
    let mut jobs: Vec<Job<'_>> = vec![
        grain(t_s - 20.0, "far"),
        grain(t_s - 5.0, "near"),
        Box::new(move || {
            window_at(main, map_t, proto.map_window, proto.map_every, None).map(WindowTask::Map)
        }),
    ];
    if cached.is_none() {
        for d in ANGLE_OFFSETS {
            let t = t_s - d;
            for perturb_from in [None, Some(t - 10.0)] {
                jobs.push(Box::new(move || {
                    let rec = window_at(main, t, proto.angle_window, 0.02, perturb_from)?;
                    Ok(WindowTask::Angle(mean_angles(&rec)))
                }));
            }
        }
    }
    let bar = progress_bar(true, jobs.len() as u64, "windows");
    let mut done = cores.map(jobs).into_iter().map(|r| {
        bar.inc(1);
        r.map_err(anyhow::Error::msg).and_then(|r| r)
    });
    let mut next = || done.next().context("a window task is missing")?;
    let (Ok(WindowTask::Grain(far)), Ok(WindowTask::Grain(near)), Ok(WindowTask::Map(map))) =
        (next(), next(), next())
    else {
        anyhow::bail!("a grain window failed");
    };
    let angles = match cached {
        Some(a) => a,
        None => {
            let mut res = Vec::new();
            for d in ANGLE_OFFSETS {
                let (WindowTask::Angle(unperturbed), WindowTask::Angle(perturbed)) =
                    (next()?, next()?)
                else {
                    anyhow::bail!("a P(θ) window returned something else");
                };
                res.push(AngleResult {
                    t: t_s - d,
                    dt_to_slip: d,
                    unperturbed,
                    perturbed,
                });
            }
            write_cache(&cache, &serde_json::to_string(&res)?)?;
            res
        }
    };
    bar.finish_and_clear();
    Ok(Windows {
        far: *far,
        near: *near,
        map,
        angles,
    })
}

/// P(θ) over all frames of a window: the per-frame histograms averaged.
fn mean_angles(rec: &WindowRecord) -> AngleStats {
    let ratt = rec.rattlers(RattlerRule::default());
    let per: Vec<AngleStats> = (0..rec.vel.len())
        .map(|f| rec.angles_at(f, &ratt, crate::measure::probe::ANGLE_BINS))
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
}

pub(super) fn in_slip(t: f64, slips: &[Slip]) -> bool {
    slips
        .iter()
        .any(|s| t >= s.t_start - 1.0 && t <= s.t_end + 1.0)
}

pub(super) fn modal_bin(spectra: &[&Spectrum]) -> usize {
    crate::measure::spectrum::modal_bin(spectra.iter().map(|s| s.star_bin())).unwrap_or(28)
}
