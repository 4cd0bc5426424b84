//! The acoustics' figures (the measurements themselves are `measure::acoustics`): the
//! ring-down's traces and spectrum with ω_ring and Eq. (1)'s ω_AF marked, and the normal
//! modes' density of states.

use crate::measure::acoustics::ringdown::Ringdown;
use crate::studies::figures::{line_panels, LinePanel, Series};
use anyhow::Result;
use std::f64::consts::PI;
use std::path::Path;

/// `ringdown.png`: the seismometer's trace after the knock for each state (its value at the
/// knock subtracted), the top plate's z, and the ring's power spectrum against ω/π with
/// ω_ring (and its harmonics 2 and 3) and Eq. (1)'s ω_AF marked.
pub(crate) fn plot_ringdown(r: &Ringdown, path: &Path) -> Result<()> {
    let mut force: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let mut z: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for (k, s) in r.states.iter().enumerate().take(6) {
        let Some(tr) = &s.traces else { continue };
        let f0 = tr.bottom_normal.first().copied().unwrap_or(0.0);
        let z0 = tr.top_z.first().copied().unwrap_or(0.0);
        let stride = (tr.bottom_normal.len() / 2000).max(1);
        let t = |i: usize| i as f64 * tr.dt;
        force.push((
            format!("state {k} (t = {:.0})", s.t),
            (0..tr.bottom_normal.len())
                .step_by(stride)
                .map(|i| (t(i), tr.bottom_normal[i] - f0))
                .collect(),
        ));
        z.push((
            format!("state {k}"),
            (0..tr.top_z.len())
                .step_by(stride)
                .map(|i| (t(i), tr.top_z[i] - z0))
                .collect(),
        ));
    }
    let spec: Vec<(f64, f64)> = r
        .spectrum_omega
        .iter()
        .zip(&r.spectrum_power)
        .map(|(w, p)| (w / PI, *p))
        .collect();
    let mut markers = vec![r.omega_af_eq1 / PI];
    if r.omega.is_finite() {
        markers.push(r.omega / PI);
        markers.push(2.0 * r.omega / PI);
        markers.push(3.0 * r.omega / PI);
    }
    let panels = vec![
        LinePanel {
            title: format!(
                "bottom plate's normal force after the knock ({})",
                r.kick.label()
            ),
            x_label: "time after the knock".into(),
            y_label: "ΔN [k_m d]".into(),
            series: series(&force),
            markers: vec![r.options.fit_from],
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
        LinePanel {
            title: "top plate's height after the knock".into(),
            x_label: "time after the knock".into(),
            y_label: "Δz [d]".into(),
            series: series(&z),
            markers: vec![],
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
        LinePanel {
            title: format!(
                "ring spectrum (Hann): ω_AF (Eq. 1) = {:.2}π, ω_ring = {:.3}π ± {:.3}π, 2ω_ring, 3ω_ring dashed",
                r.omega_af_eq1 / PI,
                r.omega / PI,
                r.omega_se / PI
            ),
            x_label: "ω / π".into(),
            y_label: "power (largest = 1)".into(),
            series: vec![Series {
                label: "mean over states".into(),
                points: &spec,
            }],
            markers,
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
    ];
    line_panels(path, &panels, 1, (1100, 1200))
}

/// `seismometer.png`: the bottom plate's normal force after the knock as the modes play it
/// (the synthesis), as the engine answers (knocked less calm copy) and as the knocked copy
/// rings, and the three Hann spectra over the fitted span (each scaled to its largest) with
/// the fitted ω of each and Eq. (1)'s ω_AF marked.
pub(crate) fn plot_seismometer(
    s: &crate::measure::acoustics::modes::SeismometerRing,
    omega_af: f64,
    path: &Path,
) -> Result<()> {
    use crate::measure::acoustics::ringdown::hann_power;
    let stride = (s.traces.len() / 2000).max(1);
    let pick = |f: fn(&(f64, f64, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        s.traces
            .iter()
            .step_by(stride)
            .map(|x| (x.0, f(x)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let traces = vec![
        ("modes (synthesis)".to_string(), pick(|x| x.1)),
        ("engine: knocked − calm".to_string(), pick(|x| x.2)),
        ("engine: knocked".to_string(), pick(|x| x.3)),
    ];
    let omega: Vec<f64> = (1..=400).map(|j| j as f64 * 0.01 * PI).collect();
    let skip = (s.fit_from / s.sample_every).round() as usize;
    let spectrum = |f: fn(&(f64, f64, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        let x: Vec<f64> = s.traces.iter().skip(skip).map(f).collect();
        if x.iter().any(|v| !v.is_finite()) {
            return Vec::new();
        }
        let p = hann_power(&x, s.sample_every, &omega);
        let top = p.iter().copied().fold(0.0, f64::max);
        omega
            .iter()
            .zip(&p)
            .map(|(w, v)| (w / PI, if top > 0.0 { v / top } else { 0.0 }))
            .collect()
    };
    let spectra = vec![
        ("modes (synthesis)".to_string(), spectrum(|x| x.1)),
        ("engine: knocked − calm".to_string(), spectrum(|x| x.2)),
        ("engine: knocked".to_string(), spectrum(|x| x.3)),
    ];
    let mut markers = vec![omega_af / PI];
    markers.extend(
        [s.omega, s.response_omega, s.ring_omega]
            .iter()
            .flatten()
            .map(|w| w / PI),
    );
    let pi = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{:.3}π", x / PI));
    let panels = vec![
        LinePanel {
            title: "bottom plate's normal force after the knock".into(),
            x_label: "time after the knock".into(),
            y_label: "ΔN [k_m d]".into(),
            series: series(&traces),
            markers: vec![s.fit_from],
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
        LinePanel {
            title: format!(
                "spectra from {} on (Hann): modes {}, response {}, knocked {}; ω_AF (Eq. 1) = {:.2}π",
                s.fit_from,
                pi(s.omega),
                pi(s.response_omega),
                pi(s.ring_omega),
                omega_af / PI
            ),
            x_label: "ω / π".into(),
            y_label: "power (largest = 1)".into(),
            series: series(&spectra),
            markers,
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
    ];
    line_panels(path, &panels, 1, (1100, 900))
}

/// Labelled point lists as a panel's series.
fn series(v: &[(String, Vec<(f64, f64)>)]) -> Vec<Series<'_>> {
    v.iter()
        .map(|(label, points)| Series {
            label: label.clone(),
            points,
        })
        .collect()
}

/// `vdos.png`: the density of states (modes per unit ω) against ω/π, the ring's ω and Eq. (1)'s
/// ω_AF marked, and each mode's plate participation against ω/π.
pub(crate) fn plot_vdos(
    omega: &[f64],
    plate_participation: &[f64],
    omega_ring: Option<f64>,
    omega_af: f64,
    path: &Path,
) -> Result<()> {
    let top = omega.iter().cloned().fold(0.0, f64::max).max(1e-9);
    let bins = 120;
    let width = top / bins as f64;
    let mut h = vec![0.0; bins];
    for &w in omega {
        let b = ((w / width) as usize).min(bins - 1);
        h[b] += 1.0 / width;
    }
    let vdos: Vec<(f64, f64)> = h
        .iter()
        .enumerate()
        .map(|(b, v)| (((b as f64 + 0.5) * width) / PI, *v))
        .collect();
    let part: Vec<(f64, f64)> = omega
        .iter()
        .zip(plate_participation)
        .map(|(w, p)| (w / PI, *p))
        .collect();
    let mut markers = vec![omega_af / PI];
    if let Some(w) = omega_ring {
        markers.push(w / PI);
    }
    let panels = vec![
        LinePanel {
            title: format!(
                "density of states of the linearised contact network; ω_AF (Eq. 1) = {:.2}π{}",
                omega_af / PI,
                omega_ring.map_or(String::new(), |w| format!(", ω_ring = {:.3}π", w / PI))
            ),
            x_label: "ω / π".into(),
            y_label: "modes per unit ω".into(),
            series: vec![Series {
                label: "D(ω)".into(),
                points: &vdos,
            }],
            markers: markers.clone(),
            points: false,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
        LinePanel {
            title: "share of each mode's kinetic energy in the top plate".into(),
            x_label: "ω / π".into(),
            y_label: "plate participation".into(),
            series: vec![Series {
                label: "modes".into(),
                points: &part,
            }],
            markers,
            points: true,
            robust_y: false,
            joined: false,
            errors: Vec::new(),
            band: None,
        },
    ];
    line_panels(path, &panels, 1, (1100, 900))
}

/// What a song is taken around: the measured ω_ring when the start's is known, else Eq. (1)'s
/// ω_AF, named as such in every output.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SongCentre {
    /// The centre [rad/time].
    pub omega: f64,
    /// `omega_ring` (measured) or `omega_af` (Eq. (1), the start's ring being unknown).
    pub name: &'static str,
}

impl SongCentre {
    /// The measured ω_ring if there is one, else ω_AF.
    pub(crate) fn of(omega_ring: Option<f64>, omega_af: f64) -> Self {
        match omega_ring {
            Some(w) => Self {
                omega: w,
                name: "omega_ring",
            },
            None => Self {
                omega: omega_af,
                name: "omega_af",
            },
        }
    }
}

/// The seismogram's running spectrogram (window 10, hop 1, Hann, detrended) written as
/// `spectrogram.csv` (a row per window: its centre time, the song share and amplitude around
/// `centre`, whether it overlaps a slip, then the power per ω bin up to 4π) at `csv` and drawn
/// at `png` (time × ω/π, log colour, the centre named in the title). Returns the median song
/// share over the stick windows (NaN without any).
pub(crate) fn write_spectrogram(
    csv_path: &Path,
    png: &Path,
    seis: &crate::measure::acoustics::seismogram::Seismogram,
    slips: &[crate::measure::slips::Slip],
    centre: SongCentre,
    load: f64,
) -> Result<f64> {
    use crate::measure::acoustics::seismogram::{spectrogram, SpectrogramOptions};
    use std::fmt::Write as _;
    let opts = SpectrogramOptions::default();
    let sg = spectrogram(seis, &opts, centre.omega, load).map_err(anyhow::Error::msg)?;
    let mut csv = format!(
        "t,song_share_around_{0},song_amplitude_around_{0},overlaps_slip",
        centre.name
    );
    for w in &sg.omega {
        let _ = write!(csv, ",p_{:.4}pi", w / PI);
    }
    csv.push('\n');
    let mut stick_share = Vec::new();
    for (song, power) in sg.song.iter().zip(&sg.power) {
        let slipping = crate::measure::slips::overlaps_a_slip(song.t, opts.window, slips);
        if !slipping {
            stick_share.push(song.share);
        }
        let _ = write!(
            csv,
            "{:.3},{:.6},{:.6e},{}",
            song.t, song.share, song.amplitude, slipping as u8
        );
        for p in power {
            let _ = write!(csv, ",{p:.6e}");
        }
        csv.push('\n');
    }
    std::fs::write(csv_path, csv)?;
    if !sg.t.is_empty() {
        let (a, b) = (sg.t[0], sg.t[sg.t.len() - 1]);
        let title = format!(
            "spectrogram of the bottom plate's normal force, windows {} at t = {a:.0} … {b:.0} (one column per hop of {}); song around {} = {:.3}π",
            opts.window,
            opts.hop,
            if centre.name == "omega_ring" { "ω_ring (measured)" } else { "ω_AF (Eq. 1; ω_ring not measured)" },
            centre.omega / PI
        );
        let omega_over_pi: Vec<f64> = sg.omega.iter().map(|w| w / PI).collect();
        crate::studies::figures::heat_map(
            png,
            &crate::studies::figures::Labels {
                title: &title,
                x: "window",
                y: "ω / π",
            },
            &omega_over_pi,
            &sg.power,
            4.0,
            (1100, 500),
        )?;
    }
    Ok(crate::measure::spectral_figures::median(stick_share))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::acoustics::seismogram::Seismogram;

    #[test]
    fn the_spectrogram_file_holds_the_song_of_a_known_signal() {
        // a line at 1.1π of amplitude 0.01 on a load of 100, a slow creep (a ramp, which the
        // detrending removes) and, in 40 … 45, a slip: broadband steps that no window across
        // it may count as stick. Windows of 10 every 1 over 0 … 100 at dt 0.01.
        let (dt, w) = (0.01, 1.1 * PI);
        let data: Vec<f64> = (0..10_000)
            .map(|k| {
                let t = k as f64 * dt;
                let kick = if (40.0..45.0).contains(&t) {
                    ((k * 7919) % 13) as f64 * 0.05
                } else {
                    0.0
                };
                100.0 + 1e-3 * t + 0.01 * (w * t).sin() + kick
            })
            .collect();
        let seis = Seismogram {
            t0: 0.0,
            dt,
            unit: "k_m d".into(),
            data,
        };
        let slip = crate::measure::slips::slip_between(40.0, 45.0);
        let dir =
            std::env::temp_dir().join(format!("fault-lab-spectrogram-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (csv, png) = (dir.join("s.csv"), dir.join("s.png"));
        let centre = SongCentre::of(Some(w), 1.7 * PI);
        let share = write_spectrogram(&csv, &png, &seis, &[slip], centre, 100.0).unwrap();
        // the line alone above 0.15π in the stick windows: the share is the part of a Hann
        // window's spectral energy within ±0.15π = ±0.75 bins of 2π/10, which the continuous
        // kernel sinc(f)/(1 − f²) puts at 0.7995 (integrated numerically); the padded grid's
        // 0.05π bins sample that integral, a few per cent off at most
        assert!((share - 0.7995).abs() < 0.04, "stick share {share}");
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("t,song_share_around_omega_ring,song_amplitude_around_omega_ring,overlaps_slip,p_0.0000pi,"), "{header}");
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        // windows of 10 every 1 from 5 (centre of 0 … 10) to 95: 91 (up to rounding of the
        // centre by half a sample)
        assert_eq!(rows.len(), 91);
        let cols = header.split(',').count();
        assert!(rows.iter().all(|r| r.len() == cols));
        for r in &rows {
            let t: f64 = r[0].parse().unwrap();
            let across = t + 5.0 >= 40.0 && t - 5.0 <= 45.0;
            assert_eq!(r[3] == "1", across, "window at {t}");
        }
        // without a measured ring the song is around ω_AF, and says so
        let _ = write_spectrogram(
            &csv,
            &png,
            &seis,
            &[slip],
            SongCentre::of(None, 1.7 * PI),
            100.0,
        )
        .unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        assert!(text.starts_with("t,song_share_around_omega_af,"));
        assert!(png.is_file());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
