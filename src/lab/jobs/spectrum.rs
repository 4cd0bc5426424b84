//! The lab's replica spectrum: `POST /api/spectrum` (and the spectra along the run, one every
//! `spectra_along_every` of simulated time) runs `measure::spectrum::replica_spectrum_unless`
//! — the replica of Eq. (2): a copy of the live world with its drive stopped, its velocity
//! autocorrelation C(t) over the window T_w and Ĉ(ω) — exactly as `fault-lab spectrum` does,
//! on a thread of its own beside the running simulation. Up to [`MAX_SPECTRA_RUNNING`] at
//! once; the end as `spectrum_done` (the latest in `GET /api/spectrum`, the series of them
//! in `GET /api/spectra/along`); `DELETE /api/spectrum` cancels every one running (seen within
//! `measure::CANCEL_STEPS` steps). A new run cancels the running ones and drops what they
//! report. Its budget: two copies (the job's and the replica), stepped for T_w, and C(t)
//! and its transform.
//!
//! Units: time in sqrt(m/k_m), ω in rad per time unit.

use super::{Job, JobBudget, JobInfo, JobReport, Lab, OnNewRun, Report, Work};
use crate::lab::api::{AlongPoint, AlongSeries, Row};
use crate::lab::error::CommandError;
use crate::measure::spectrum::{replica_spectrum_unless, Spectrum, SpectrumOptions};
use std::sync::Arc;

/// Spectra computed at once.
pub const MAX_SPECTRA_RUNNING: usize = 2;
/// Shortest and longest interval of the spectra along the run [time].
pub const MIN_AUTO_EVERY: f64 = 1.0;
pub const MAX_AUTO_EVERY: f64 = 1000.0;
/// Finished spectra kept for the series along the run (161 bins of f32 each: 3 MB).
pub const MAX_ALONG: usize = 5000;

/// A replica spectrum as the lab keeps it while it runs.
pub struct SpectrumJob {
    /// The replica's start time [time units].
    t: f64,
    /// One of the spectra along the run.
    auto: bool,
    /// What it measured, once finished.
    result: Option<Arc<Spectrum>>,
}

/// What the replica-spectrum kind keeps between spectra: the latest, the series along the
/// run and its schedule.
#[derive(Default)]
pub struct Spectra {
    /// The latest finished spectrum of this run.
    pub latest: Option<Arc<Spectrum>>,
    /// Its id (the frames' `spectrum_id`).
    pub latest_id: u64,
    along: Vec<AlongSpectrum>,
    /// Spectra along the run: every this much simulated time [time units], if on.
    pub auto_every: Option<f64>,
    next_auto: f64,
    auto_running: bool,
    /// Spectra along the run skipped because the previous one still ran [count].
    pub auto_skipped: u64,
}

/// The request: the options, and whether it is one of the spectra along the run.
pub struct SpectrumRequest {
    /// The replica's options.
    pub options: SpectrumOptions,
    /// One of the spectra along the run.
    pub auto: bool,
}

impl Job for SpectrumJob {
    const KIND: &'static str = "spectrum";
    const AT_ONCE: usize = MAX_SPECTRA_RUNNING;
    const ON_NEW_RUN: OnNewRun = OnNewRun::Cancel;
    const NONE_RUNNING: &'static str = "no spectrum is running";
    type Request = SpectrumRequest;
    type Progress = ();
    type Output = Box<Spectrum>;
    /// Its id and the replica's start time [time units].
    type Status = (u64, f64);
    /// A replica announces no progress.
    type Tick = std::convert::Infallible;
    type Ended = Arc<Spectrum>;
    type Shelf = Spectra;

    fn check(req: &SpectrumRequest, _: &Lab) -> Result<(), CommandError> {
        req.options.validate().map_err(CommandError::bad)
    }

    fn start(
        req: SpectrumRequest,
        _: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
        let opts = req.options;
        let w = lab.world;
        let copy = w.clone();
        // the replica's own rounding: a sample every `every` steps, `samples` of them
        let every = ((opts.sample_dt / w.dt()).round() as u64).max(1);
        let samples = (opts.window / (every as f64 * w.dt())).round() as u64 + 1;
        let budget = JobBudget {
            grain_steps: (w.n_grains() as u64 * samples * every) as f64,
            // the job's copy and the replica, C(t) and its padded transform (complex)
            memory_bytes: (2 * super::copy_bytes(w)) as f64
                + 8.0 * samples as f64
                + 16.0 * (samples as usize * opts.pad).next_multiple_of(2) as f64,
            threads: 1,
        };
        let work: Work<Self> = Box::new(move |cancel, _| {
            Ok(replica_spectrum_unless(&copy, &opts, |_, _| {}, cancel).map(Box::new))
        });
        let job = Self {
            t: w.time(),
            auto: req.auto,
            result: None,
        };
        Ok((job, budget, work))
    }

    fn progress(&mut self, _: &JobInfo, _: (), _: &Lab) -> Option<Self::Tick> {
        None
    }

    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Box<Spectrum>>, String>,
        shelf: &mut Spectra,
        _: &mut Lab,
    ) -> String {
        let id = info.id;
        if self.auto {
            shelf.auto_running = false;
        }
        let s: Arc<Spectrum> = match result {
            Ok(Some(s)) => Arc::from(s),
            Ok(None) => return format!("spectrum {id} cancelled"),
            Err(why) => return format!("replica spectrum {id} failed: {why}"),
        };
        self.result = Some(s.clone());
        shelf.latest = Some(s.clone());
        shelf.latest_id = shelf.latest_id.max(id);
        let joined = AlongSpectrum::of(&s);
        // the series along the run is of one bin width: a spectrum of another is kept as the
        // latest, not added to it
        let same_bins = shelf
            .along
            .first()
            .is_none_or(|a| (a.bin_width - joined.bin_width).abs() <= 1e-12 * a.bin_width.abs());
        // a spectrum is announced by its event, not noted (the spectra along the run come
        // every time unit)
        let text = if !same_bins {
            format!(
                "spectrum {id} has bins of {} rad/time, the series along the run {}: not added to it",
                joined.bin_width,
                shelf.along.first().map_or(0.0, |a| a.bin_width)
            )
        } else {
            if shelf.along.len() < MAX_ALONG {
                shelf.along.push(joined);
            }
            String::new()
        };
        text
    }

    fn ended(&self, _: &JobInfo) -> Option<Arc<Spectrum>> {
        self.result.clone()
    }

    fn status(&self, info: &JobInfo) -> (u64, f64) {
        (info.id, self.t)
    }

    fn started_note(&self, _: &JobInfo) -> String {
        // a spectrum is announced by its reply and its event (the spectra along the run come
        // as often as every time unit)
        String::new()
    }

    fn busy(&self, _: &JobInfo) -> CommandError {
        CommandError::conflict(format!(
            "{MAX_SPECTRA_RUNNING} spectra are already running; wait for one to finish or cancel them (DELETE /api/spectrum)"
        ))
    }

    fn wrap(id: u64, report: Report<Self>) -> JobReport {
        JobReport::Spectrum(id, report)
    }

    fn new_run(shelf: &mut Spectra, _: Option<(&Self, &JobInfo)>) -> Option<Arc<Spectrum>> {
        // the series along the run and the latest spectrum belong to the run they came from
        shelf.along.clear();
        shelf.latest = None;
        shelf.auto_skipped = 0;
        shelf.auto_running = false;
        None
    }
}

impl Spectra {
    /// Spectra along the run every `every` of simulated time from `now` on, or none.
    pub fn schedule(&mut self, every: Option<f64>, now: f64) {
        self.auto_every = every;
        self.next_auto = now;
    }

    /// Is one of the spectra along the run due at `now`? Due but skipped (counted) while the
    /// previous one still runs or `running` spectra fill the lab's limit: never queued.
    pub fn auto_due(&mut self, now: f64, running: usize) -> bool {
        let Some(every) = self.auto_every else {
            return false;
        };
        if now + 1e-9 < self.next_auto {
            return false;
        }
        self.next_auto = now + every;
        if self.auto_running || running >= MAX_SPECTRA_RUNNING {
            self.auto_skipped += 1;
            return false;
        }
        self.auto_running = true;
        true
    }

    /// One of the spectra along the run could not start.
    pub fn auto_failed(&mut self) {
        self.auto_running = false;
    }

    /// Ĉ(t, ω_j) of the finished spectra at the paper's j = 20, 28, 36, at each replica's
    /// ω_AF and at the modal ω* of them all.
    pub fn along_series(&self) -> AlongSeries {
        let mut count = std::collections::BTreeMap::new();
        for a in &self.along {
            *count.entry(a.star_bin).or_insert(0usize) += 1;
        }
        let modal = count.into_iter().max_by_key(|e| e.1).map_or(28, |e| e.0);
        AlongSeries {
            bin_width: self.along.first().map_or(0.0, |a| a.bin_width),
            bins: [20, 28, 36],
            modal_bin: modal,
            skipped: self.auto_skipped,
            points: self
                .along
                .iter()
                .map(|a| AlongPoint {
                    t: a.t,
                    omega_star: a.omega_star,
                    omega_af: a.omega_af,
                    c_hat: Row([a.at(20), a.at(28), a.at(36), a.at(a.af_bin), a.at(modal)]),
                })
                .collect(),
        }
    }
}

/// What the series along the run keeps of one finished spectrum.
struct AlongSpectrum {
    t: f64,
    omega_star: f64,
    omega_af: f64,
    bin_width: f64,
    star_bin: usize,
    af_bin: usize,
    c_hat: Vec<f32>,
}

impl AlongSpectrum {
    fn of(s: &Spectrum) -> Self {
        let dw = s.omega.get(1).copied().unwrap_or(1.0);
        Self {
            t: s.t,
            omega_star: s.omega_star,
            omega_af: s.omega_af,
            bin_width: dw,
            star_bin: (s.omega_star / dw).round() as usize,
            af_bin: (s.omega_af / dw).round() as usize,
            c_hat: s.c_hat.iter().map(|&c| c as f32).collect(),
        }
    }

    /// Ĉ of bin j (NaN beyond the reported bins).
    fn at(&self, j: usize) -> f64 {
        self.c_hat.get(j).map_or(f64::NAN, |&c| c as f64)
    }
}
