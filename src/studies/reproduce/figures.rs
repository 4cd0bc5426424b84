//! The reproduction's outputs: its data files and PNG figures, then the report.

use super::*;

/// Everything the protocol measured, for the data files and the report.
pub(super) struct Findings<'a> {
    pub(super) proto: &'a Protocol,
    pub(super) main: &'a MainResult,
    /// The slip the grain-level analysis is about, if one was found.
    pub(super) target: Option<Slip>,
    /// Its start time [time].
    pub(super) t_s: f64,
    pub(super) far: &'a (GrainWindow, WindowRecord),
    pub(super) near: &'a (GrainWindow, WindowRecord),
    pub(super) map: &'a WindowRecord,
    pub(super) angles: &'a [AngleResult],
    /// The start's measured resonance (a preset's `ringdown`), if known.
    pub(super) ring: Option<MeasuredRing>,
    /// The load p Lx Ly [k_m d] (the song amplitude's unit).
    pub(super) load: f64,
    /// Wall time of the whole protocol [s].
    pub(super) wall: f64,
}

/// Write the data files, the figures and the report into `out` (the figures, independent of
/// each other, drawn side by side on `cores`); returns the report's path.
pub(super) fn write_outputs(out: &Path, findings: &Findings<'_>, cores: &Cores) -> Result<PathBuf> {
    let main = findings.main;
    let stick: Vec<&Spectrum> = main
        .spectra
        .iter()
        .filter(|s| !in_slip(s.t, &main.slips))
        .collect();
    let stick = &stick;
    type Out<'a> = Box<dyn FnOnce() -> Result<f64> + Send + 'a>;
    let jobs: Vec<Out<'_>> = vec![
        Box::new(move || write_data(out, main).map(|_| 0.0)),
        Box::new(move || fig1(out, findings, stick).map(|_| 0.0)),
        Box::new(move || fig1b(out, main, stick, findings.ring)),
        Box::new(move || fig3(out, findings.map)),
        Box::new(move || fig4(out, findings.angles).map(|_| 0.0)),
        Box::new(move || seismogram_outputs(out, findings)),
    ];
    let done: Vec<f64> = cores
        .map(jobs)
        .into_iter()
        .map(|r| r.map_err(anyhow::Error::msg).and_then(|r| r))
        .collect::<Result<_>>()?;
    let (waf_mean, median_peak, song_share) = (done[2], done[3], done[5]);
    let report = report_text(findings, median_peak, waf_mean, stick, song_share);
    let path = out.join("report.md");
    std::fs::write(&path, report)?;
    Ok(path)
}

/// The mean of the replicas' ω_AF (Eq. (1) with each replica's mean Lz) [rad/time].
fn mean_omega_af(main: &MainResult) -> f64 {
    main.spectra.iter().map(|s| s.omega_af).sum::<f64>() / main.spectra.len().max(1) as f64
}

/// The main run's seismogram (`data/seismogram.csv`: t and the bottom plate's normal force)
/// and its spectrogram (`data/spectrogram.csv`, `figures/spectrogram.png`) around the
/// measured ω_ring, or Eq. (1)'s ω_AF where the start's ring is unknown; returns the median
/// song share of the stick windows.
fn seismogram_outputs(out: &Path, findings: &Findings<'_>) -> Result<f64> {
    use crate::studies::acoustics::{write_spectrogram, SongCentre};
    let main = findings.main;
    let t0 = main.samples.first().map_or(0.0, |s| s.t);
    let mut csv = String::from("t,bottom_normal\n");
    for (k, f) in main.seismogram.iter().enumerate() {
        let _ = writeln!(csv, "{:.6},{f:.9e}", t0 + k as f64 * SEISMOGRAM_EVERY);
    }
    std::fs::write(out.join("data/seismogram.csv"), csv)?;
    let seismogram = crate::measure::acoustics::seismogram::Seismogram {
        t0,
        dt: SEISMOGRAM_EVERY,
        unit: "k_m d".into(),
        data: main.seismogram.clone(),
    };
    write_spectrogram(
        &out.join("data/spectrogram.csv"),
        &out.join("figures/spectrogram.png"),
        &seismogram,
        &main.slips,
        SongCentre::of(findings.ring.map(|r| r.omega), mean_omega_af(main)),
        findings.load,
    )
}

/// The main run's data: plate, slips, σ, spectra.
fn write_data(out: &Path, main: &MainResult) -> Result<()> {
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
    Ok(())
}

/// Fig. 1: the plate's x with the slips, Ĉ at three bins and the modal ω*, σ(t).
fn fig1(out: &Path, findings: &Findings<'_>, stick: &[&Spectrum]) -> Result<()> {
    let (proto, main) = (findings.proto, findings.main);
    // Fig. 1: plate x with slips; Ĉ at three bins incl. ω*; σ(t)
    let slip_marks: Vec<f64> = main.slips.iter().map(|s| s.t_start).collect();
    let x: Vec<(f64, f64)> = main.samples.iter().map(|s| (s.t, s.x_top)).collect();
    let sig: Vec<(f64, f64)> = main.sigma.iter().map(|s| (s.0, s.1)).collect();
    let star_j = modal_bin(stick);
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
                robust_y: false,
                joined: false,
                errors: Vec::new(),
                band: None,
            },
            LinePanel {
                title: format!("Ĉ(t, j dω), dω = 0.05π, T_w = {}", proto.window),
                x_label: "t".into(),
                y_label: "Ĉ".into(),
                series: to_series(&series_c),
                markers: slip_marks.clone(),
                points: true,
                // Ĉ is not bounded: one replica at a slip must not flatten the others
                robust_y: true,
                joined: false,
                errors: Vec::new(),
                band: None,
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
                robust_y: false,
                joined: false,
                errors: Vec::new(),
                band: None,
            },
        ],
        1,
        (1200, 1200),
    )?;
    Ok(())
}

/// The mean spectrum of the stick replicas with Eq. (1)'s ω_AF and the measured ω_ring (when
/// known) marked; returns the mean ω_AF [rad/time].
fn fig1b(
    out: &Path,
    main: &MainResult,
    stick: &[&Spectrum],
    ring: Option<MeasuredRing>,
) -> Result<f64> {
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
    let waf_mean = mean_omega_af(main);
    let top = mean_spec.iter().map(|p| p.1).fold(0.0, f64::max);
    let waf_line = vec![(waf_mean / PI, 0.0), (waf_mean / PI, top)];
    let ring_line: Vec<(f64, f64)> = ring
        .map(|r| vec![(r.omega / PI, 0.0), (r.omega / PI, top)])
        .unwrap_or_default();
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
                    label: format!("ω_AF (Eq. 1) = {:.3}π", waf_mean / PI),
                    points: &waf_line,
                },
                Series {
                    label: ring.map_or("ω_ring: not measured for this start".into(), |r| {
                        format!("ω_ring (measured) = {:.3}π", r.omega / PI)
                    }),
                    points: &ring_line,
                },
            ],
            markers: vec![],
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        }],
        1,
        (900, 500),
    )?;
    Ok(waf_mean)
}

/// Fig. 3: the grain × ω map of x(t) in a stick window, and its data; returns the median
/// peak frequency of the backbone's rows [ω/π].
fn fig3(out: &Path, map: &WindowRecord) -> Result<f64> {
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
    // every bin of every grain, with the grain's class in the map's window (the figure shows
    // ω ≤ 4π; the per-grain peaks below look at the whole row)
    let ratt_map = map.rattlers(RattlerRule::default());
    let mut mp = String::from("grain,class,omega,omega_over_pi,power\n");
    for (i, r) in rows.iter().enumerate() {
        let class = if ratt_map[i] { "rattler" } else { "backbone" };
        for (k, v) in r.iter().enumerate() {
            let _ = writeln!(mp, "{i},{class},{:.5},{:.5},{:.8e}", omega[k], om_pi[k], v);
        }
    }
    std::fs::write(out.join("data/grain_omega_map.csv"), mp)?;
    // per-grain peak frequency of the map (backbone)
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
    Ok(median_peak)
}

/// Fig. 4: P(θ) before the slip, unperturbed and perturbed, and its data.
fn fig4(out: &Path, angles: &[AngleResult]) -> Result<()> {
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
    Ok(())
}

/// A line panel without markers.
pub(super) fn lines<'a>(title: String, x: &str, y: &str, series: Vec<Series<'a>>) -> LinePanel<'a> {
    LinePanel {
        title,
        x_label: x.into(),
        y_label: y.into(),
        series,
        markers: vec![],
        points: false,
        robust_y: false,
        joined: false,
        errors: Vec::new(),
        band: None,
    }
}

/// Borrow labelled point lists as plot series.
pub(super) fn to_series(v: &[(String, Vec<(f64, f64)>)]) -> Vec<Series<'_>> {
    v.iter()
        .map(|(l, p)| Series {
            label: l.clone(),
            points: p,
        })
        .collect()
}

pub(super) fn hist_points(a: &AngleStats) -> Vec<(f64, f64)> {
    a.p_theta
        .iter()
        .enumerate()
        .map(|(b, v)| ((b as f64 + 0.5) * a.bin_deg, *v))
        .collect()
}
