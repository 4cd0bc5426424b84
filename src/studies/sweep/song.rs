//! Whether a task's fault sings, and whether it shows the paper's Fig. 1: the two criteria of
//! the song study, fixed here before any run.
//!
//! - **The fault sings**: over the stick windows of the run's seismogram (the bottom plate's
//!   normal force; windows of 10 time units every 1 that overlap no slip), the median song
//!   share is at least [`SINGS_SHARE`] and the median song amplitude is more than
//!   [`SINGS_ABOVE_FLOOR`] times the numerical noise floor (below).
//! - **The paper's Fig. 1**: Eq. (2)'s ω* lies within ±0.1π of ω_ring in at least
//!   [`FIG1_STAR_FRACTION`] of the stick replicas, the median largest bin outside that band is
//!   below [`FIG1_OFF_MAX`], and the run has slips, none longer than [`FIG1_SLIP_MAX`].
//!
//! The floor is the arithmetic's: two copies of the world at the end of the run, one with its
//! grains numbered in reverse ([`World::reorder_grains`]: the same motion up to the rounding
//! of every force sum taken in another order), followed side by side. Their seismograms part
//! at the rounding level (10⁻¹⁶ of the load) and the packing's dynamics amplifies the
//! difference exponentially (for the shipped state by about e³ a time unit, so that after
//! ~10 time units the two are different trajectories, each as valid as the other). The floor
//! is the rms of the difference over its first [`FLOOR_SPAN`], before that growth: broadband,
//! so an upper bound of what rounding puts in the song band. A song must stand above it to
//! be the fault's and not the arithmetic's. The growth rate of the difference is reported
//! beside it ([`TaskSong::divergence_rate`]: how soon the arithmetic decides which wave train
//! is played, never whether one is). A copy with the drive stopped is no floor: the ring of
//! the last slip and the creep go on in it, and at small γ_n they outlast any affordable time.
//!
//! ω_ring is the task's own ring-down (its protocol must ask for one). Units: time in
//! sqrt(m/k_m), amplitudes in units of the load p Lx Ly.

use crate::engine::World;
use crate::measure::acoustics::ringdown::bottom_normal_force;
use crate::measure::acoustics::seismogram::{spectrogram, Seismogram, SpectrogramOptions};
use crate::measure::slips::overlaps_a_slip;
use crate::measure::slips::Slip;
use crate::measure::spectral_figures::{median, replica_figures};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Least median song share of the stick windows for "the fault sings".
pub(crate) const SINGS_SHARE: f64 = 0.5;
/// How far above the numerical noise floor the median stick amplitude must be: three times,
/// so that a median at the floor's own level, with the floor's scatter, never counts.
pub(crate) const SINGS_ABOVE_FLOOR: f64 = 3.0;
/// Least fraction of the stick replicas whose ω* lies within ±0.1π of ω_ring.
pub(crate) const FIG1_STAR_FRACTION: f64 = 0.5;
/// Largest median of a replica's largest bin outside ω_ring ± 0.1π.
pub(crate) const FIG1_OFF_MAX: f64 = 0.05;
/// Longest slip allowed [time].
pub(crate) const FIG1_SLIP_MAX: f64 = 5.0;
/// How long the two copies of the floor run side by side [time]: long enough for their
/// difference to grow from rounding to a measurable share of the load.
pub(crate) const FLOOR_TIME: f64 = 12.0;
/// The first span of the difference whose rms is the floor [time].
pub(crate) const FLOOR_SPAN: f64 = 1.0;
/// The difference's growth is fitted up to where its rms reaches this share of the load.
const DIVERGED: f64 = 1e-4;

/// A task's song figures (`result.json`'s `song`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSong {
    /// ω_ring the figures are taken around [rad/time].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub omega_ring: f64,
    /// Spectrogram windows, and those in stick phases.
    pub windows: usize,
    /// See `windows`.
    pub stick_windows: usize,
    /// Median song share of the stick windows.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub share_median: f64,
    /// Median song amplitude of the stick windows [load].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub amplitude_median: f64,
    /// Median song share of all windows (slips included).
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub share_median_all: f64,
    /// The numerical noise floor: the rms of what rounding alone changes in the seismogram
    /// over [`FLOOR_SPAN`] [load].
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub floor_amplitude: f64,
    /// Growth rate of that difference [1/time]: the slope of ln(rms) over the time units
    /// between the first and the one where it reaches [`DIVERGED`] of the load (NaN if it
    /// never grows past the first).
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub divergence_rate: f64,
    /// The first criterion.
    pub sings: bool,
    /// Eq. (2) replicas of the run (all taken in stick phases).
    pub replicas: usize,
    /// Fraction of them with ω* within ±0.1π of ω_ring.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub star_near_ring_fraction: f64,
    /// Median of their largest bin outside ω_ring ± 0.1π.
    #[serde(deserialize_with = "crate::measure::spectral_figures::nan_from_null")]
    pub off_ring_max_median: f64,
    /// The second criterion.
    pub fig1: bool,
}

/// The difference of the bottom plate's normal force between a copy of `world` and a copy
/// with its grains numbered in reverse, every `every` for [`FLOOR_TIME`].
fn rounding_seismogram(world: &World, every: f64) -> Result<Seismogram, String> {
    let mut as_is = world.clone();
    let mut reversed = world.clone();
    let order: Vec<usize> = (0..world.n_grains()).rev().collect();
    reversed.reorder_grains(&order)?;
    let steps = ((every / world.dt()).round() as u64).max(1);
    let n = (FLOOR_TIME / every).round() as usize;
    let mut stepper = crate::engine::Stepper::new(1);
    let difference = |a: &World, b: &World| bottom_normal_force(a) - bottom_normal_force(b);
    let mut data = Vec::with_capacity(n + 1);
    data.push(difference(&as_is, &reversed));
    for _ in 0..n {
        stepper.step_n(&mut as_is, steps);
        stepper.step_n(&mut reversed, steps);
        data.push(difference(&as_is, &reversed));
    }
    Ok(Seismogram {
        t0: world.time(),
        dt: every,
        unit: "k_m d".into(),
        data,
    })
}

/// The floor (rms over the first [`FLOOR_SPAN`], in units of `load`) and the growth rate of
/// the rounding difference `d`.
fn floor_and_growth(d: &Seismogram, load: f64) -> (f64, f64) {
    let per_span = ((FLOOR_SPAN / d.dt).round() as usize).max(1);
    let rms: Vec<f64> = d
        .data
        .chunks_exact(per_span)
        .map(|c| (c.iter().map(|x| x * x).sum::<f64>() / c.len() as f64).sqrt() / load)
        .collect();
    let Some(&floor) = rms.first() else {
        return (f64::NAN, f64::NAN);
    };
    // least squares of ln(rms) against the span's index, from the first span to the one
    // that reaches DIVERGED (or the last), skipping spans where the copies still agree
    let end = rms
        .iter()
        .position(|&r| r >= DIVERGED)
        .unwrap_or(rms.len() - 1);
    let points: Vec<(f64, f64)> = (0..=end)
        .filter(|&k| rms[k] > 0.0)
        .map(|k| (k as f64 * FLOOR_SPAN, rms[k].ln()))
        .collect();
    if points.len() < 2 {
        return (floor, f64::NAN);
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    (floor, sxy / sxx)
}

/// What the song study needs of a task, gathered by its measurement.
pub(crate) struct SongInput<'a> {
    /// The run's seismogram.
    pub seismogram: &'a Seismogram,
    /// The run's slips.
    pub slips: &'a [Slip],
    /// Eq. (2)'s spectra of the run's replicas: (ω, Ĉ).
    pub eq2: &'a [(Vec<f64>, Vec<f64>)],
    /// The load p Lx Ly [k_m d].
    pub load: f64,
}

/// The song figures of a task around its `omega_ring`, the floor from `world` (the state at
/// the end of the run); also the rows of `song.csv`.
pub(crate) fn task_song(
    input: &SongInput,
    world: &World,
    omega_ring: f64,
) -> Result<(TaskSong, String), String> {
    let opts = SpectrogramOptions::default();
    let sg = spectrogram(input.seismogram, &opts, omega_ring, input.load)?;
    let mut csv = String::from("t,share,amplitude,stick\n");
    let (mut stick_share, mut stick_amp, mut all_share) = (Vec::new(), Vec::new(), Vec::new());
    for s in &sg.song {
        let stick = !overlaps_a_slip(s.t, opts.window, input.slips);
        let _ = writeln!(
            csv,
            "{:.3},{:.6},{:.6e},{}",
            s.t, s.share, s.amplitude, stick as u8
        );
        all_share.push(s.share);
        if stick {
            stick_share.push(s.share);
            stick_amp.push(s.amplitude);
        }
    }
    let rounding = rounding_seismogram(world, input.seismogram.dt)?;
    let (floor_amplitude, divergence_rate) = floor_and_growth(&rounding, input.load);
    let share_median = median(stick_share.iter().copied());
    let amplitude_median = median(stick_amp.iter().copied());
    let sings = share_median >= SINGS_SHARE
        && amplitude_median > SINGS_ABOVE_FLOOR * floor_amplitude
        && floor_amplitude.is_finite();

    let figures: Vec<_> = input
        .eq2
        .iter()
        .map(|(omega, c_hat)| replica_figures(omega, c_hat, omega_ring))
        .collect();
    let near = figures.iter().filter(|f| f.star_near_af).count();
    let star_near_ring_fraction = if figures.is_empty() {
        f64::NAN
    } else {
        near as f64 / figures.len() as f64
    };
    let off_ring_max_median = median(figures.iter().map(|f| f.off_af_max));
    let longest = input
        .slips
        .iter()
        .map(|s| s.duration)
        .fold(f64::NAN, f64::max);
    let fig1 = star_near_ring_fraction >= FIG1_STAR_FRACTION
        && off_ring_max_median < FIG1_OFF_MAX
        && !input.slips.is_empty()
        && longest <= FIG1_SLIP_MAX;
    Ok((
        TaskSong {
            omega_ring,
            windows: sg.song.len(),
            stick_windows: stick_share.len(),
            share_median,
            amplitude_median,
            share_median_all: median(all_share),
            floor_amplitude,
            divergence_rate,
            sings,
            replicas: figures.len(),
            star_near_ring_fraction,
            off_ring_max_median,
            fig1,
        },
        csv,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slip(a: f64, b: f64) -> Slip {
        crate::measure::slips::slip_between(a, b)
    }

    /// The criteria on signals of known answer, the floor from the shipped state: a force
    /// ringing at ω_ring with half the load through the stick phase sings (far above the
    /// floor), and with Eq. (2)'s spectra peaked
    /// at ω_ring and short slips it shows Fig. 1; a creeping drift with a little noise does
    /// neither (its share is the noise's, spread over the band above 0.15π, of which ±0.15π
    /// around ω_ring is well under half up to the Nyquist frequency of 50π).
    ///
    /// A pure sinusoid's share is not 1: over a window of 10 time units Hann's main lobe is
    /// ±2·2π/10 = ±1.26 rad/time wide, wider than the song band's ±0.15π = ±0.47, which holds
    /// 79 % of the lobe's power (the integral of Hann's squared transform over ±0.47); its
    /// amplitude is then the sinusoid's rms times √0.79.
    #[test]
    fn the_criteria_on_signals_of_known_answer() {
        let world = crate::engine::io::shipped::default_world().unwrap();
        let load = world.pressure() * world.bx.lx * world.bx.ly;
        let (dt, n, w) = (0.01, 20_000, 3.3);
        let slips = [slip(60.0, 62.0), slip(140.0, 143.0)];
        let ringing: Vec<f64> = (0..n)
            .map(|k| load * (1.0 + 0.5 * (w * k as f64 * dt).sin()))
            .collect();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let creeping: Vec<f64> = (0..n)
            .map(|k| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let noise = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                load * (1.0 + 1e-4 * k as f64 * dt + 1e-6 * noise)
            })
            .collect();
        // Eq. (2)'s spectra: normalised, all weight at ω_ring's bin, or spread evenly
        let omega: Vec<f64> = (0..200)
            .map(|j| j as f64 * 0.05 * std::f64::consts::PI)
            .collect();
        let at_ring = |o: &f64| if (o - w).abs() < 0.08 { 1.0 } else { 0.0 };
        let peaked: Vec<f64> = omega.iter().map(at_ring).collect();
        let flat = vec![1.0 / 200.0; 200];
        let case = |data: &[f64], c_hat: &[f64]| {
            let s = Seismogram {
                t0: 0.0,
                dt,
                unit: "k_m d".into(),
                data: data.to_vec(),
            };
            let eq2 = vec![(omega.clone(), c_hat.to_vec()); 4];
            let input = SongInput {
                seismogram: &s,
                slips: &slips,
                eq2: &eq2,
                load,
            };
            task_song(&input, &world, w).unwrap().0
        };
        let song = case(&ringing, &peaked);
        assert!(
            song.stick_windows > 100 && song.stick_windows < song.windows,
            "{song:?}"
        );
        // the band's share of Hann's lobe, 0.79 (within 0.02: the window's bins fall a little
        // differently on ω_ring from window to window), and the amplitude it implies
        assert!((song.share_median - 0.79).abs() < 0.02, "{song:?}");
        let expected = 0.5 / 2f64.sqrt() * song.share_median.sqrt();
        assert!(
            (song.amplitude_median / expected - 1.0).abs() < 0.01,
            "{song:?}: expected {expected}"
        );
        // the floor is rounding: not nothing (the two orders do differ), and over its first
        // time unit far below any physical signal. Rounding is 1e-16 of the load per sum; a
        // floor above 1e-11 would mean the two numberings move differently, not only round
        // differently (measured on the shipped state: ~1e-13). The difference then grows
        // exponentially, by e^1 to e^6 a time unit (measured ~e^3): a positive, finite rate.
        assert!(
            song.floor_amplitude > 0.0 && song.floor_amplitude < 1e-11,
            "{song:?}"
        );
        assert!(
            song.divergence_rate > 1.0 && song.divergence_rate < 6.0,
            "{song:?}"
        );
        assert!(song.sings && song.fig1, "{song:?}");
        let drift = case(&creeping, &flat);
        assert!(drift.share_median < SINGS_SHARE, "{drift:?}");
        assert!(!drift.sings && !drift.fig1, "{drift:?}");
    }

    /// A window is stick when it overlaps no slip: touching a slip's edge counts as
    /// overlapping.
    #[test]
    fn windows_overlapping_a_slip_are_not_stick() {
        let slips = [slip(20.0, 22.0)];
        assert!(!overlaps_a_slip(10.0, 10.0, &slips));
        assert!(overlaps_a_slip(15.0, 10.0, &slips));
        assert!(overlaps_a_slip(21.0, 10.0, &slips));
        assert!(overlaps_a_slip(27.0, 10.0, &slips));
        assert!(!overlaps_a_slip(27.5, 10.0, &slips));
    }
}
