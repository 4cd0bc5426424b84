//! The lab's live song: the last [`LIVE_SPAN`] time units of the fault's seismogram (the
//! bottom plate's normal force) and its running spectrogram, a window every hop, with the
//! song share and amplitude of each window around the measured ω_ring. The windows are those
//! of `measure::acoustics::seismogram` (detrended, Hann, window 10, hop 1 by default) and the
//! figures its own [`song_of`]: the page draws them, it defines nothing. `GET /api/song`
//! serves the windows after a given time.
//!
//! Units: time in sqrt(m/k_m), ω in rad per time unit, power in load² per bin and amplitudes
//! in units of the load p₀ Lx Ly.

use crate::measure::acoustics::seismogram::{song_of, window_power, SpectrogramOptions};
use rustfft::FftPlanner;
use serde::Serialize;
use std::collections::VecDeque;

/// How much of the seismogram and its spectrogram the lab keeps [time units].
pub const LIVE_SPAN: f64 = 50.0;

/// One window of the live spectrogram.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SongWindow {
    /// Centre time of the window [time units].
    pub t: f64,
    /// Power per bin up to the spectrogram's ω_max, bin k at k·d_omega [load²].
    #[schema(value_type = Vec<Option<f32>>)]
    pub power: Vec<f32>,
    /// The song share around `omega_ring` (null: no ω_ring yet, or no power above 0.15π).
    #[schema(required = true)]
    pub share: Option<f64>,
    /// The song band's rms [load] (null: no ω_ring yet).
    #[schema(required = true)]
    pub amplitude: Option<f64>,
    /// The ω_ring the figures are taken around [rad/time].
    #[schema(required = true)]
    pub omega_ring: Option<f64>,
    /// The perturbation's ω while it was on at the window's end [rad/time]: the power near
    /// it is the forced response at the drive, not the fault singing by itself (null:
    /// unperturbed).
    #[schema(required = true)]
    pub driven_at: Option<f64>,
}

/// `GET /api/song`: the windows after `since`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SongView {
    /// Window length [time units].
    pub window: f64,
    /// Hop between windows [time units].
    pub hop: f64,
    /// Bin spacing [rad/time].
    pub d_omega: f64,
    /// Span kept [time units].
    pub span: f64,
    /// The ω_ring new windows are taken around [rad/time], and where it comes from
    /// (`knock`: the latest knock of this session; `preset`: the preset's shipped ring-down).
    #[schema(required = true)]
    pub omega_ring: Option<f64>,
    /// See `omega_ring`.
    #[schema(required = true)]
    pub omega_ring_source: Option<String>,
    /// The windows after the time asked, oldest first.
    pub windows: Vec<SongWindow>,
}

/// The live seismogram and its spectrogram.
pub(crate) struct LiveSong {
    opts: SpectrogramOptions,
    /// Sampling interval [time units].
    dt: f64,
    /// The latest samples (time, force [k_m d]), at most a window's worth.
    samples: VecDeque<(f64, f64)>,
    windows: VecDeque<SongWindow>,
    /// Time of the last window's end.
    last_end: f64,
    planner: FftPlanner<f64>,
}

impl LiveSong {
    /// A live song of samples every `dt`.
    pub(crate) fn new(dt: f64) -> Self {
        Self {
            opts: SpectrogramOptions::default(),
            dt,
            samples: VecDeque::new(),
            windows: VecDeque::new(),
            last_end: f64::NEG_INFINITY,
            planner: FftPlanner::new(),
        }
    }

    /// Forget everything (a new run).
    pub(crate) fn clear(&mut self) {
        self.samples.clear();
        self.windows.clear();
        self.last_end = f64::NEG_INFINITY;
    }

    fn window_samples(&self) -> usize {
        (self.opts.window / self.dt).round() as usize
    }

    /// Bin width of the windows' power [rad/time] (π/20 for the default window of 10
    /// zero-padded 4×).
    pub(crate) fn d_omega(&self) -> f64 {
        let m = (self.window_samples() * crate::measure::acoustics::seismogram::PAD)
            .max(2)
            .next_multiple_of(2);
        2.0 * std::f64::consts::PI / (m as f64 * self.dt)
    }

    /// A sample of the bottom plate's normal force `f` [k_m d] at `t`; a window is taken
    /// when a hop has passed since the last (`load` [k_m d] the unit of its figures), and
    /// returned.
    pub(crate) fn push(
        &mut self,
        t: f64,
        f: f64,
        omega_ring: Option<f64>,
        load: f64,
        driven_at: Option<f64>,
    ) -> Option<&SongWindow> {
        let n = self.window_samples();
        if self.samples.back().is_some_and(|&(last, _)| t <= last) {
            // time went back (a restored state): a new run
            self.clear();
        }
        self.samples.push_back((t, f));
        while self.samples.len() > n {
            self.samples.pop_front();
        }
        if self.samples.len() < n || t < self.last_end + self.opts.hop - 0.5 * self.dt {
            return None;
        }
        self.last_end = t;
        let x: Vec<f64> = self.samples.iter().map(|&(_, f)| f / load).collect();
        let p = window_power(&x, self.dt, &mut self.planner);
        let keep = ((self.opts.omega_max / p.d_omega).floor() as usize + 1).min(p.power.len());
        let centre = (self.samples[0].0 + t) / 2.0;
        let song = omega_ring.map(|w| song_of(&p, w, 1.0, centre));
        self.windows.push_back(SongWindow {
            t: centre,
            power: p.power[..keep].iter().map(|&v| v as f32).collect(),
            share: song.map(|s| s.share).filter(|s| s.is_finite()),
            amplitude: song.map(|s| s.amplitude),
            omega_ring,
            driven_at,
        });
        while self
            .windows
            .front()
            .is_some_and(|w| w.t < centre - LIVE_SPAN - 0.5 * self.dt)
        {
            self.windows.pop_front();
        }
        self.windows.back()
    }

    /// The windows after `since`, with the ω_ring new windows use.
    pub(crate) fn view(&self, since: f64, omega_ring: Option<(f64, &str)>) -> SongView {
        SongView {
            window: self.opts.window,
            hop: self.opts.hop,
            d_omega: self.d_omega(),
            span: LIVE_SPAN,
            omega_ring: omega_ring.map(|r| r.0),
            omega_ring_source: omega_ring.map(|r| r.1.to_string()),
            windows: self
                .windows
                .iter()
                .filter(|w| w.t > since)
                .cloned()
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::acoustics::seismogram::{spectrogram, Seismogram};

    /// The live windows are the study's: a force ringing at ω = 3.2 on a creeping load, pushed
    /// sample by sample, gives windows whose share and amplitude equal those of
    /// `spectrogram` over the same samples (the same code on the same numbers: to rounding,
    /// 1e-9 relative), one per hop, and only the last LIVE_SPAN of them are kept.
    #[test]
    fn live_windows_are_the_spectrogram_s() {
        let (dt, w, load) = (0.01, 3.2, 50.0);
        let data: Vec<f64> = (0..8000)
            .map(|k| {
                let t = k as f64 * dt;
                load * (1.0 + 1e-3 * t) + 0.3 * (w * t).sin() + 0.05 * (7.7 * t).cos()
            })
            .collect();
        let mut live = LiveSong::new(dt);
        for (k, &f) in data.iter().enumerate() {
            live.push(k as f64 * dt, f, Some(w), load, None);
        }
        let v = live.view(f64::NEG_INFINITY, Some((w, "knock")));
        let s = Seismogram {
            t0: 0.0,
            dt,
            unit: "k_m d".into(),
            data,
        };
        let sg = spectrogram(&s, &SpectrogramOptions::default(), w, load).unwrap();
        // 80 time units of samples, windows of 10 every 1: 71 windows, the last 51 kept
        assert_eq!(sg.song.len(), 71);
        assert_eq!(v.windows.len(), 51, "{:?}", v.windows.len());
        for (lw, sw) in v.windows.iter().zip(&sg.song[20..]) {
            assert!((lw.t - sw.t).abs() < 1e-9, "{} vs {}", lw.t, sw.t);
            let share = lw.share.unwrap();
            assert!((share / sw.share - 1.0).abs() < 1e-9);
            assert!((lw.amplitude.unwrap() / sw.amplitude - 1.0).abs() < 1e-9);
            assert_eq!(lw.power.len(), sg.omega.len());
        }
        assert!((v.d_omega - sg.omega[1]).abs() < 1e-12);
        // windows after a time: only the later ones (centres 70.995 … 74.995)
        let later = live.view(70.0, None);
        assert_eq!(later.windows.len(), 5);
        assert!(later.windows.iter().all(|w| w.t > 70.0));
        // time going back starts again
        live.push(1.0, load, Some(w), load, None);
        assert!(live.view(f64::NEG_INFINITY, None).windows.is_empty());
    }
}
