//! The Rerun recording of a lab session (`.rrd`), written by the worker thread.
//!
//! Every angular frequency (values and abscissas) is in units of π rad per time unit
//! ([`OMEGA_UNIT`]), and every scalar series carries its legend name with its unit (static
//! `SeriesLines`: [`SERIES`] and [`series_name`]).
//!
//! Timelines: `sim_time` (time units, logged as a duration of one second per time unit: the
//! viewer's "3m 20.1s" is t = 200.1), `t_milli` (the same time in thousandths of a time unit,
//! a sequence the viewer labels as the number it is; the layout's default) and `step`.
//! Entities:
//! - `plate/x`, `plate/z`, `plate/lz`, `spring/force`, `friction/mu_eff`,
//!   `perturbation/pressure`, `grains/kinetic_energy`: `Scalars` every sample (0.1 time units),
//!   styled once with static `SeriesLines`;
//! - `grains`: `Points3D` (positions at most every time unit: when some grain has moved
//!   [`FRAME_MOVE`] since the last frame, or [`FRAME_GAP`] has passed; radii static; class
//!   colours when the classification changes: backbone grey-blue, rattlers orange);
//! - `plates/bottom` (static points), `plates/top` (static points in the plate frame plus a
//!   `Transform3D` per sample);
//! - `trajectories`: `LineStrips3D` of a few tracked grains, each frame the path since the
//!   previous one (every point once: the viewer's visible time range of the 3D view shows as
//!   much of the path as it spans);
//! - `spectrum/c_hat`: `BarChart` of each replica spectrum (abscissa ω/π), with
//!   `spectrum/omega_star` and `spectrum/omega_af` scalars (ω/π);
//! - `scan/<form>/time_to_slip`: `BarChart` of each finished resonance scan (mean time to the
//!   next slip per ω, abscissa ω/π), with `scan/omega_af` (ω_AF/π) and
//!   `scan/unperturbed_time_to_slip` scalars, at the time of the state the scan started from
//!   (`scan/finished_at`: the live time it ended);
//! - `seismogram/normal_forces`: `Scalars`, both plates' normal forces (bottom, then top)
//!   every 0.01 time units [k_m d], one row of two a sample;
//! - `knock/ring`: `BarChart` of each finished knock's ring (the bottom plate's normal force
//!   after the knock minus its value at it, in units of the load, abscissa the time since the
//!   knock), `knock/fit` (the fitted damped sinusoids on the same samples from the fit's
//!   start), `knock/spectrum` (its power, abscissa ω/π), and the scalars `knock/omega_ring`,
//!   `knock/omega_af` (both /π) and `knock/q`, at the time of the state knocked
//!   (`knock/finished_at`: the live time it ended);
//! - `song/power`: `BarChart` of each window of the live spectrogram of the bottom plate's
//!   normal force (window 10, hop 1; power per bin in load², abscissa ω/π), with the scalars
//!   `song/share` and `song/amplitude` around the ω_ring in use (none before one is known),
//!   at the window's centre time; `song/spectrogram`: every [`SPECTROGRAM_WINDOWS`] windows,
//!   those windows as one image (a `Tensor`: ω up, time across, power in dB re load²);
//! - `mode/shape`: `Arrows3D` of each mode shown (`POST /api/mode`), from each grain of the
//!   state the modes are of along its translation in the mode, the largest [`MODE_ARROW`]
//!   long, coloured by amplitude (blue small, red large); `mode/omega` (ω/π) and `mode/q`
//!   scalars, at the time of the state the mode is of (`mode/finished_at`: the live time the
//!   computation ended);
//! - `events`: `TextLog` (session start/end, start, pause, slips, perturbation changes);
//! - `checkpoints`: the full state (the `.flstate` bytes, a `Blob`) with its time, step and
//!   FNV-1a 64 check sum, at the session's start, after every reset or restore and every
//!   checkpoint interval of simulated time (default 100 time units), so a recording is also a
//!   restart file (`lab::recording` reads them back).
//!
//! Rows of the series sampled many times per time unit (plate signals, seismogram, song,
//! grains, the top plate's transform, trajectories) are gathered and sent as one chunk per
//! entity (`send_columns`) every [`BATCH_SPAN`] time units — and within [`BATCH_WAIT`] of wall
//! time when a viewer watches live — before a checkpoint, a flush and the end: one chunk of
//! hundreds of rows instead of one per few rows, whatever the speed of the run.
//!
//! A recording goes to a file, to a running Rerun viewer over gRPC, or both, and opens with
//! the layout of `lab::blueprint`.
//!
//! Never called while holding a lock: the worker owns the recorder.

use crate::engine::{io::state_io, World};
use crate::lab::recording::{FIELD_CHECKSUM, FIELD_STATE, FIELD_STEP, FIELD_TIME};
use crate::measure::plate::PlateSample;
use crate::measure::spectrum::Spectrum;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The units of the recording's numbers (docs/model.md), stated with its model.
pub(crate) const MODEL_UNITS: &str = "Units: mass in grain mass m, length in grain diameter d, \
time in sqrt(m/k_m) (k_m the drive spring's stiffness): m = d = k_m = 1; forces in k_m d, \
pressures in k_m/d, stiffnesses in k_m, damping in sqrt(m k_m), angular frequencies in rad per \
time unit.";

/// Samples between two chances to log all grain positions (10 = every time unit).
pub(crate) const POINTS_EVERY: u64 = 10;
/// A grain frame is logged when some grain has moved this far since the last one [d] (a
/// fiftieth of a diameter: nothing the 3D view can show) ...
pub(crate) const FRAME_MOVE: f64 = 0.02;
/// ... or this much simulated time has passed [time units]: in a stick phase (grains creep
/// about 0.004 d per time unit, the largest of them) a frame every few time units, in a slip
/// every time unit.
pub(crate) const FRAME_GAP: f64 = 10.0;
/// Grains whose trajectories are tracked.
pub(crate) const TRACKED: usize = 4;
/// Windows of the live spectrogram in one `song/spectrogram` image (one block of time after
/// the other: each window is in one image).
pub(crate) const SPECTROGRAM_WINDOWS: usize = 50;

/// Simulated time the rows gathered for one chunk may span [time units].
pub(crate) const BATCH_SPAN: f64 = 10.0;
/// Wall time rows wait while a viewer watches live.
pub(crate) const BATCH_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Longest wait for the sinks to take what is buffered (a file takes it at once; a viewer
/// that is gone never does).
pub(crate) const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// Colour of backbone grains (RGBA).
pub(crate) const BACKBONE_RGBA: [u8; 4] = [110, 140, 190, 255];
/// Colour of rattlers (RGBA).
pub(crate) const RATTLER_RGBA: [u8; 4] = [240, 140, 40, 255];
/// Length of the largest arrow of a mode's shape in the recording [d].
pub(crate) const MODE_ARROW: f32 = 0.5;

/// Entities of the scalar series, with their display names and colours.
pub(crate) const SERIES: [(&str, &str, [u8; 3]); 7] = [
    ("plate/x", "top-plate x [d]", [31, 119, 180]),
    ("plate/z", "top-plate z [d]", [44, 160, 44]),
    ("plate/lz", "Lz [d]", [23, 190, 207]),
    ("spring/force", "spring force [k_m d]", [214, 39, 40]),
    ("friction/mu_eff", "μ_eff [dimensionless]", [148, 103, 189]),
    ("perturbation/pressure", "p(t) [k_m/d]", [255, 127, 14]),
    (
        "grains/kinetic_energy",
        "grain kinetic energy [k_m d²]",
        [127, 127, 127],
    ),
];

/// The convention for angular frequencies in the recording: every ω (values and abscissas) is
/// in units of π rad per time unit, as the page and the paper quote them (ω_AF ≈ 1.71π).
pub(crate) const OMEGA_UNIT: &str = "π rad/time";

/// The legend name, with its unit, of every scalar series the recorder writes beside
/// [`SERIES`] (logged once as a static `SeriesLines` name when the series first appears);
/// `None` for a path it does not write.
pub(crate) fn series_name(entity: &str) -> Option<String> {
    let w = OMEGA_UNIT;
    let fixed = match entity {
        "song/share" => "song share: power near ω_ring [fraction of the window's]".to_string(),
        "song/amplitude" => "song amplitude near ω_ring [load p₀ Lx Ly]".to_string(),
        "spectrum/omega_star" => format!("ω* of the replica [{w}]"),
        "spectrum/omega_af" => format!("Eq. (1)'s ω_AF [{w}]"),
        "knock/omega_ring" => format!("ω_ring of the knock [{w}]"),
        "knock/omega_af" => format!("Eq. (1)'s ω_AF [{w}]"),
        "knock/q" => "quality factor Q of the ring [dimensionless]".to_string(),
        "mode/omega" => format!("ω of the mode [{w}]"),
        "mode/q" => "quality factor Q of the mode [dimensionless]".to_string(),
        "scan/omega_af" => format!("Eq. (1)'s ω_AF [{w}]"),
        "scan/unperturbed_time_to_slip" => {
            "time to the next slip, unperturbed [time units]".to_string()
        }
        _ => String::new(),
    };
    if !fixed.is_empty() {
        return Some(fixed);
    }
    let parts: Vec<&str> = entity.split('/').collect();
    match parts.as_slice() {
        ["spectrum", "along", bin] => Some(format!(
            "Ĉ(t, ω) at {} [share of the modes' energy, dimensionless]",
            match *bin {
                "omega_af" => "ω_AF".to_string(),
                "omega_star" => "ω*".to_string(),
                j => format!("bin {}", j.trim_start_matches('j')),
            }
        )),
        [job, "finished_at"] => Some(format!("live time the {job} finished [time units]")),
        ["twins", copy, "x"] => Some(format!("{copy}: top-plate x [d]")),
        ["twins", copy, "mu_eff"] => Some(format!("{copy}: μ_eff [dimensionless]")),
        _ => None,
    }
}

/// Default checkpoint interval [time units]: a fifth of a stick-slip cycle, so continuing a
/// recording from any time re-runs at most 100 time units (a few seconds), while the states
/// (about 200 kB each for the shipped 1 100 grains) stay about a tenth of the recording.
pub const DEFAULT_CHECKPOINT_EVERY: f64 = 100.0;
/// Bounds of the checkpoint interval [time units]: a state is ~200 kB, so one per time unit
/// at most keeps a recording's growth within a few times its grain positions'.
pub const CHECKPOINT_EVERY_RANGE: (f64, f64) = (1.0, 1.0e6);

/// Where a recording goes, and how often it checkpoints.
#[derive(Debug, Clone)]
pub struct RecordTargets {
    /// The `.rrd` file to write, if any.
    pub file: Option<PathBuf>,
    /// The gRPC address of a running Rerun viewer to stream to, if any
    /// (`rerun+http://HOST:PORT/proxy`).
    pub connect: Option<String>,
    /// Simulated time between two checkpoints [time units].
    pub checkpoint_every: f64,
}

impl RecordTargets {
    /// A file only, checkpointing every [`DEFAULT_CHECKPOINT_EVERY`].
    pub fn file(path: &Path) -> Self {
        Self {
            file: Some(path.to_path_buf()),
            connect: None,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
        }
    }
}

/// A session recording.
pub struct Recorder {
    rec: rerun::RecordingStream,
    path: Option<PathBuf>,
    checkpoint_every: f64,
    /// Messages the viewer did not get (it was not keeping up, or not there).
    viewer_dropped: Option<Arc<AtomicU64>>,
    next_checkpoint: f64,
    checkpoints: u64,
    samples: u64,
    last_classes: Vec<bool>,
    tracked: Vec<usize>,
    /// Each tracked grain's path since the last frame, starting with the last frame's point.
    tracks: Vec<Vec<[f32; 3]>>,
    /// The time of the last grain frame logged and the grains' unwrapped positions [d] then.
    last_frame: Option<(f64, Vec<[f64; 3]>)>,
    /// Rows waiting to be sent as chunks.
    batch: Batch,
    /// Scalar series whose legend name has been logged.
    named: std::collections::BTreeSet<String>,
    /// The live spectrogram's windows since the last image, each its power per bin [dB re
    /// load²].
    spectrogram: Vec<Vec<f32>>,
    /// Log calls that failed (the recording goes on), and the first one's reason.
    errors: u64,
    first_error: Option<String>,
}

/// Times of the rows of one chunk: simulated time [time units] and step.
#[derive(Debug, Default)]
struct Times {
    t: Vec<f64>,
    step: Vec<i64>,
}

impl Times {
    fn push(&mut self, t: f64, step: u64) {
        self.t.push(t);
        self.step.push(step as i64);
    }

    fn last(&self) -> Option<f64> {
        self.t.last().copied()
    }

    /// The three timelines of these rows (`sim_time`, `t_milli`, `step`).
    fn columns(&self) -> [rerun::TimeColumn; 3] {
        [
            rerun::TimeColumn::new_duration_secs("sim_time", self.t.iter().copied()),
            rerun::TimeColumn::new_sequence(
                crate::lab::blueprint::MILLI_TIMELINE,
                self.t.iter().map(|t| (t * 1000.0).round() as i64),
            ),
            rerun::TimeColumn::new_sequence("step", self.step.iter().copied()),
        ]
    }
}

/// Rows gathered for the next chunks (see the module doc).
#[derive(Debug, Default)]
struct Batch {
    /// Scalar series by entity: the rows' times, their values (`width` a row, one per
    /// instance) and `width`.
    scalars: BTreeMap<String, (Times, Vec<f64>, usize)>,
    /// Grain positions, one frame of `n` after the other.
    grains: (Times, Vec<[f32; 3]>, Vec<usize>),
    /// The top plate's translation.
    plate: (Times, Vec<[f32; 3]>),
    /// The tracked grains' paths, [`TRACKED`] strips a frame.
    paths: (Times, Vec<Vec<[f32; 3]>>),
    /// Earliest simulated time in the batch [time units].
    first_t: Option<f64>,
    /// Wall time the first row came.
    since: Option<std::time::Instant>,
}

impl Batch {
    fn is_empty(&self) -> bool {
        self.first_t.is_none()
    }

    /// Whether a row at `t` after one at `last` must wait for the batch to be sent first
    /// (time went back: a new run).
    fn goes_back(last: Option<f64>, t: f64) -> bool {
        last.is_some_and(|l| t < l)
    }

    fn noted(&mut self, t: f64) {
        self.first_t = Some(self.first_t.map_or(t, |f| f.min(t)));
        self.since.get_or_insert_with(std::time::Instant::now);
    }

    /// Whether the batch is due at time `t` (`live`: a viewer watches).
    fn due(&self, t: f64, live: bool) -> bool {
        self.first_t.is_some_and(|f| t - f >= BATCH_SPAN)
            || (live && self.since.is_some_and(|s| s.elapsed() >= BATCH_WAIT))
    }
}

impl Recorder {
    /// Create `path` (an `.rrd` file) for a new recording.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        Self::open(&RecordTargets::file(path))
    }

    /// Open a recording to a file, a viewer or both.
    pub fn open(to: &RecordTargets) -> anyhow::Result<Self> {
        let (lo, hi) = CHECKPOINT_EVERY_RANGE;
        if !(to.checkpoint_every.is_finite() && (lo..=hi).contains(&to.checkpoint_every)) {
            anyhow::bail!(
                "checkpoint interval {} out of range: {lo} ≤ interval ≤ {hi} time units",
                to.checkpoint_every
            );
        }
        let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
        let mut viewer_dropped = None;
        if let Some(path) = &to.file {
            if let Some(dir) = path.parent() {
                if !dir.as_os_str().is_empty() {
                    std::fs::create_dir_all(dir)?;
                }
            }
            let sink = rerun::sink::FileSink::new(path.clone())
                .map_err(|e| anyhow::anyhow!("cannot create recording {}: {e}", path.display()))?;
            sinks.push(Box::new(sink));
        }
        if let Some(url) = &to.connect {
            let uri = match url.parse::<rerun::external::re_uri::RedapUri>() {
                Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) => uri,
                Ok(_) => anyhow::bail!(
                    "{url} is not a viewer's gRPC address (rerun+http://HOST:PORT/proxy)"
                ),
                Err(e) => anyhow::bail!("{url} is not a viewer's gRPC address: {e}"),
            };
            let sink = crate::lab::viewer_sink::ViewerSink::new(uri)
                .map_err(|e| anyhow::anyhow!("cannot start the stream to {url}: {e}"))?;
            viewer_dropped = Some(sink.dropped());
            sinks.push(Box::new(sink));
        }
        if sinks.is_empty() {
            anyhow::bail!("a recording needs a file or a viewer to go to");
        }
        let rec = rerun::RecordingStreamBuilder::new("fault-lab")
            .set_sinks(sinks)
            .map_err(|e| anyhow::anyhow!("cannot start the recording: {e}"))?;
        crate::lab::blueprint::session_blueprint()
            .send(&rec, crate::lab::blueprint::activation())
            .map_err(|e| anyhow::anyhow!("cannot send the recording's layout: {e}"))?;
        Ok(Self {
            rec,
            path: to.file.clone(),
            checkpoint_every: to.checkpoint_every,
            viewer_dropped,
            next_checkpoint: f64::NEG_INFINITY,
            checkpoints: 0,
            samples: 0,
            last_classes: Vec::new(),
            tracked: Vec::new(),
            tracks: Vec::new(),
            last_frame: None,
            batch: Batch::default(),
            named: std::collections::BTreeSet::new(),
            spectrogram: Vec::new(),
            errors: 0,
            first_error: None,
        })
    }

    /// The file being written, if the recording goes to one.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Checkpoints logged so far.
    pub fn checkpoints(&self) -> u64 {
        self.checkpoints
    }

    fn check<E: std::fmt::Display>(&mut self, r: Result<(), E>) {
        if let Err(e) = r {
            self.errors += 1;
            self.first_error.get_or_insert_with(|| e.to_string());
        }
    }

    /// Log calls that failed so far (shown in the lab's state and at the end of a session).
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// The legend name of `entity` with its unit ([`series_name`]), once per recording.
    fn name_series(&mut self, entity: &str) {
        if self.named.contains(entity) {
            return;
        }
        self.named.insert(entity.to_string());
        let names = if entity == crate::lab::recording::SEISMOGRAM_ENTITY {
            vec![
                "bottom plate's normal force [k_m d]".to_string(),
                "top plate's normal force [k_m d]".to_string(),
            ]
        } else {
            series_name(entity).into_iter().collect()
        };
        if !names.is_empty() {
            let r = self
                .rec
                .log_static(entity, &rerun::SeriesLines::new().with_names(names));
            self.check(r);
        }
    }

    /// One value of the scalar series `entity`, now (at the time set last).
    fn log_scalar(&mut self, entity: &str, v: f64) {
        self.name_series(entity);
        let r = self.rec.log(entity, &rerun::Scalars::new([v]));
        self.check(r);
    }

    /// A row of the scalar series `entity` at `t`, sent with its batch.
    fn push_scalar(&mut self, entity: &str, t: f64, step: u64, v: f64) {
        self.push_scalars(entity, t, step, &[v]);
    }

    /// A row of several instances of the scalar series `entity` at `t` (always as many),
    /// sent with its batch.
    fn push_scalars(&mut self, entity: &str, t: f64, step: u64, v: &[f64]) {
        self.name_series(entity);
        let (last, width) = self
            .batch
            .scalars
            .get(entity)
            .map_or((None, v.len()), |r| (r.0.last(), r.2));
        if Batch::goes_back(last, t) || width != v.len() {
            self.send_batch();
        }
        let rows = self
            .batch
            .scalars
            .entry(entity.to_string())
            .or_insert_with(|| (Times::default(), Vec::new(), v.len()));
        rows.0.push(t, step);
        rows.1.extend_from_slice(v);
        self.batch.noted(t);
    }

    /// Send the batch if it is due at `t`.
    fn maybe_send_batch(&mut self, t: f64) {
        if self.batch.due(t, self.viewer_dropped.is_some()) {
            self.send_batch();
        }
    }

    /// Send every gathered row, one chunk per entity.
    pub(crate) fn send_batch(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let batch = std::mem::take(&mut self.batch);
        for (entity, (times, values, width)) in batch.scalars {
            let rows = times.t.len();
            let columns = rerun::Scalars::new(values).columns(std::iter::repeat_n(width, rows));
            self.send_chunk(&entity, &times, columns);
        }
        let (times, positions, lengths) = batch.grains;
        let columns = rerun::Points3D::update_fields()
            .with_positions(positions)
            .columns(lengths);
        self.send_chunk("grains", &times, columns);
        let (times, translations) = batch.plate;
        let columns = rerun::Transform3D::update_fields()
            .with_many_translation(translations)
            .columns_of_unit_batches();
        self.send_chunk("plates/top", &times, columns);
        let (times, strips) = batch.paths;
        let per_frame = strips.len() / times.t.len().max(1);
        let columns = rerun::LineStrips3D::update_fields()
            .with_strips(strips)
            .columns(std::iter::repeat_n(per_frame, times.t.len()));
        self.send_chunk("trajectories", &times, columns);
    }

    /// One chunk of `entity`: the rows at `times` of the serialised `columns` (none: nothing).
    fn send_chunk<C>(
        &mut self,
        entity: &str,
        times: &Times,
        columns: Result<C, rerun::SerializationError>,
    ) where
        C: IntoIterator<Item = rerun::SerializedComponentColumn>,
    {
        if times.t.is_empty() {
            return;
        }
        let r = columns.map_err(|e| e.to_string()).and_then(|c| {
            self.rec
                .send_columns(entity, times.columns(), c)
                .map_err(|e| e.to_string())
        });
        self.check(r);
    }

    fn set_time(&self, t: f64, step: u64) {
        self.rec.set_duration_secs("sim_time", t);
        self.rec.set_time_sequence("step", step as i64);
        self.rec.set_time_sequence(
            crate::lab::blueprint::MILLI_TIMELINE,
            (t * 1000.0).round() as i64,
        );
    }

    /// Fixed geometry and series styles (static).
    pub(crate) fn log_static_geometry(&mut self, w: &World) {
        for (entity, name, rgb) in SERIES {
            self.named.insert(entity.to_string());
            let r = self.rec.log_static(
                entity,
                &rerun::SeriesLines::new()
                    .with_names([name])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])]),
            );
            self.check(r);
        }
        let p = &w.particles;
        let bottom: Vec<[f32; 3]> = w
            .bottom_spheres()
            .map(|k| [p.pos[k].x as f32, p.pos[k].y as f32, p.pos[k].z as f32])
            .collect();
        let r = self.rec.log_static(
            "plates/bottom",
            &rerun::Points3D::new(bottom)
                .with_radii(w.bottom_spheres().map(|k| p.radius[k] as f32))
                .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
        );
        self.check(r);
        let top: Vec<[f32; 3]> = w
            .top
            .offsets
            .iter()
            .map(|o| [o.x as f32, o.y as f32, o.z as f32])
            .collect();
        let r = self.rec.log_static(
            "plates/top",
            &rerun::Points3D::new(top)
                .with_radii(w.top_spheres().map(|k| p.radius[k] as f32))
                .with_colors([rerun::Color::from_rgb(150, 150, 150)]),
        );
        self.check(r);
        let radii: Vec<f32> = (0..w.n_grains).map(|i| p.radius[i] as f32).collect();
        let r = self.rec.log_static(
            "grains",
            &rerun::Points3D::update_fields().with_radii(radii),
        );
        self.check(r);
        // track grains spread through the layer
        self.tracked = (0..TRACKED)
            .map(|k| (k * w.n_grains / TRACKED + w.n_grains / (2 * TRACKED)).min(w.n_grains - 1))
            .collect();
        self.tracks = vec![Vec::new(); self.tracked.len()];
        let r = self.rec.log_static(
            "trajectories",
            &rerun::LineStrips3D::update_fields()
                .with_radii(vec![0.02f32; self.tracked.len()])
                .with_labels(self.tracked.iter().map(|i| format!("grain {i}"))),
        );
        self.check(r);
        self.last_classes.clear();
        self.last_frame = None;
        self.spectrogram.clear();
    }

    /// One plate sample; every `POINTS_EVERY` samples also the grains, the top plate and the
    /// tracked grains' paths since the last frame. Sent with the batch (see the module doc).
    pub(crate) fn log_sample(&mut self, w: &World, s: &PlateSample, rattler: &[bool]) {
        let values = [
            s.x_top,
            s.z_top,
            s.lz,
            s.spring_force,
            s.mu_eff,
            s.pressure,
            s.kinetic_energy,
        ];
        for ((entity, _, _), v) in SERIES.iter().zip(values) {
            self.push_scalar(entity, s.t, w.step, v);
        }
        for (k, &i) in self.tracked.iter().enumerate() {
            let q = w.unwrapped(i);
            self.tracks[k].push([q.x as f32, q.y as f32, q.z as f32]);
        }
        if self.samples.is_multiple_of(POINTS_EVERY) {
            let p = &w.particles;
            if Batch::goes_back(self.batch.grains.0.last(), s.t) {
                self.send_batch();
            }
            if self.grains_moved(w, s.t) {
                let g = &mut self.batch.grains;
                g.0.push(s.t, w.step);
                g.1.extend(
                    (0..w.n_grains)
                        .map(|i| [p.pos[i].x as f32, p.pos[i].y as f32, p.pos[i].z as f32]),
                );
                g.2.push(w.n_grains);
            }
            let lx = w.bx.lx;
            let plate = &mut self.batch.plate;
            plate.0.push(s.t, w.step);
            plate.1.push([
                w.top.pos.x.rem_euclid(lx) as f32,
                w.top.pos.y as f32,
                w.top.pos.z as f32,
            ]);
            let paths = &mut self.batch.paths;
            paths.0.push(s.t, w.step);
            for track in &mut self.tracks {
                // this frame's path, and its last point begins the next one
                let last = track.last().copied();
                paths.1.push(std::mem::take(track));
                track.extend(last);
            }
            self.batch.noted(s.t);
            if self.last_classes.as_slice() != rattler {
                self.set_time(s.t, w.step);
                let pts = rerun::Points3D::update_fields().with_colors(rattler.iter().map(|&r| {
                    let c = if r { RATTLER_RGBA } else { BACKBONE_RGBA };
                    rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
                }));
                let r = self.rec.log("grains", &pts);
                self.check(r);
                self.last_classes = rattler.to_vec();
            }
        }
        self.samples += 1;
        self.maybe_send_batch(s.t);
    }

    /// Whether a grain frame is due at `t` (the first of a run, [`FRAME_GAP`] since the last,
    /// or some grain [`FRAME_MOVE`] from where the last showed it); if so it becomes the last.
    fn grains_moved(&mut self, w: &World, t: f64) -> bool {
        let due = match &self.last_frame {
            None => true,
            Some((t0, last)) => {
                t - t0 >= FRAME_GAP - 1e-9
                    || last.len() != w.n_grains
                    || last.iter().enumerate().any(|(i, q)| {
                        let u = w.unwrapped(i);
                        let (dx, dy, dz) = (u.x - q[0], u.y - q[1], u.z - q[2]);
                        dx * dx + dy * dy + dz * dz >= FRAME_MOVE * FRAME_MOVE
                    })
            }
        };
        if due {
            let now = (0..w.n_grains)
                .map(|i| {
                    let u = w.unwrapped(i);
                    [u.x, u.y, u.z]
                })
                .collect();
            self.last_frame = Some((t, now));
        }
        due
    }

    /// A replica spectrum, at its start time.
    pub(crate) fn log_spectrum(&mut self, s: &Spectrum, step: u64) {
        let pi = std::f64::consts::PI;
        self.set_time(s.t, step);
        let values: Vec<f64> = s.c_hat.clone();
        let over_pi: Vec<f64> = s.omega.iter().map(|w| w / pi).collect();
        let r = self.rec.log(
            "spectrum/c_hat",
            &rerun::BarChart::new(values.as_slice()).with_abscissa(over_pi.as_slice()),
        );
        self.check(r);
        self.log_scalar("spectrum/omega_star", s.omega_star / pi);
        self.log_scalar("spectrum/omega_af", s.omega_af / pi);
        // the series along the run (the paper's Fig. 1): Ĉ at j = 20, 28, 36, at ω_AF and at
        // this replica's ω*, each a scalar at the replica's start time
        let dw = s.omega.get(1).copied().unwrap_or(1.0);
        let bin = |w: f64| (w / dw).round() as usize;
        for (name, j) in [
            ("j20", 20),
            ("j28", 28),
            ("j36", 36),
            ("omega_af", bin(s.omega_af)),
            ("omega_star", bin(s.omega_star)),
        ] {
            if let Some(&c) = s.c_hat.get(j) {
                self.log_scalar(&format!("spectrum/along/{name}"), c);
            }
        }
        let text = format!(
            "spectrum at t = {:.2}: ω* = {:.3}π, ω_AF = {:.3}π, peak {:.3}, bin sum {:.3}",
            s.t,
            s.omega_star / std::f64::consts::PI,
            s.omega_af / std::f64::consts::PI,
            s.peak,
            s.bin_sum
        );
        let r = self.rec.log("events", &rerun::TextLog::new(text));
        self.check(r);
    }

    /// A finished resonance scan's curve, at the time `t` (step `step`) of the state it was
    /// taken from, with `scan/finished_at`: the live time it ended.
    pub(crate) fn log_scan(
        &mut self,
        r: &crate::measure::scan::ScanResult,
        t: f64,
        step: u64,
        finished_at: f64,
    ) {
        let pi = std::f64::consts::PI;
        self.set_time(t, step);
        self.log_finished("scan", finished_at);
        for form in &r.options.forms {
            let (x, y): (Vec<f64>, Vec<f64>) = r
                .points
                .iter()
                .filter(|p| p.form == *form)
                .map(|p| (p.omega / pi, p.time_to_slip.mean))
                .unzip();
            let res = self.rec.log(
                format!("scan/{form}/time_to_slip"),
                &rerun::BarChart::new(y.as_slice()).with_abscissa(x.as_slice()),
            );
            self.check(res);
        }
        self.log_scalar("scan/omega_af", r.omega_af / pi);
        let unperturbed = crate::measure::scan::mean_se(
            &r.reference
                .iter()
                .map(|o| o.time_to_slip)
                .collect::<Vec<_>>(),
        )
        .0;
        self.log_scalar("scan/unperturbed_time_to_slip", unperturbed);
    }

    /// A finished knock's ring and fit, at the time `t` (step `step`) of the state knocked,
    /// with `knock/finished_at`: the live time it ended.
    pub(crate) fn log_knock(
        &mut self,
        k: &crate::lab::jobs::knock::KnockResult,
        t: f64,
        step: u64,
        finished_at: f64,
    ) {
        let pi = std::f64::consts::PI;
        self.set_time(t, step);
        self.log_finished("knock", finished_at);
        let times: Vec<f64> = (0..k.ring.len()).map(|i| i as f64 * k.ring_every).collect();
        let r = self.rec.log(
            "knock/ring",
            &rerun::BarChart::new(k.ring.as_slice()).with_abscissa(times.as_slice()),
        );
        self.check(r);
        if !k.fit.is_empty() {
            let r = self.rec.log(
                "knock/fit",
                &rerun::BarChart::new(k.fit.as_slice())
                    .with_abscissa(k.fit_times.as_slice())
                    .with_color(rerun::Color::from_rgb(214, 39, 40)),
            );
            self.check(r);
        }
        let over_pi: Vec<f64> = k.spectrum_omega.iter().map(|w| w / pi).collect();
        let r = self.rec.log(
            "knock/spectrum",
            &rerun::BarChart::new(k.spectrum_power.as_slice()).with_abscissa(over_pi.as_slice()),
        );
        self.check(r);
        for (entity, v) in [
            ("knock/omega_ring", k.omega_ring.map(|w| w / pi)),
            ("knock/omega_af", Some(k.omega_af / pi)),
            ("knock/q", k.q),
        ] {
            if let Some(v) = v {
                self.log_scalar(entity, v);
            }
        }
    }

    /// `<job>/finished_at`: the live time [time units] a result logged at the time of its
    /// state was finished.
    fn log_finished(&mut self, job: &str, finished_at: f64) {
        self.log_scalar(&format!("{job}/finished_at"), finished_at);
    }

    /// Twin faults: each copy's x and μ_eff at its own times (`twins/<name>/x`, `…/mu_eff`),
    /// and the result in the events log at the time of the state they were forked from.
    pub(crate) fn log_twins(&mut self, s: &crate::lab::jobs::twins::TwinsStatus, dt: f64) {
        for series in &s.series {
            let name = series.name.replace(' ', "_");
            for k in 0..series.t.len() {
                let t = series.t[k];
                let step = (t / dt).round() as u64;
                for (what, v) in [("x", series.x[k]), ("mu_eff", series.mu[k])] {
                    self.push_scalar(&format!("twins/{name}/{what}"), t, step, v);
                }
            }
        }
        self.send_batch();
        let text = match (&s.result, &s.ended) {
            (Some(r), _) => format!(
                "twin faults {} (ω = {:.4} rad/time, A = {}): {}",
                s.id, s.omega, s.request.amplitude, r.text
            ),
            (None, Some(e)) => format!("twin faults {}: {e}", s.id),
            (None, None) => format!("twin faults {}: ended", s.id),
        };
        self.log_text(s.started_at, (s.started_at / dt).round() as u64, &text);
    }

    /// A mode shown on the grains (see the module doc), at the time `t` (step `step`) of the
    /// state whose grains it is drawn on, with `mode/finished_at`: the live time it ended.
    pub(crate) fn log_mode(
        &mut self,
        m: &crate::lab::jobs::mode::ModeResult,
        t: f64,
        step: u64,
        finished_at: f64,
    ) {
        self.set_time(t, step);
        self.log_finished("mode", finished_at);
        let origins: Vec<[f32; 3]> = m
            .positions
            .chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        let vectors: Vec<[f32; 3]> = m
            .shape
            .chunks_exact(3)
            .map(|v| [v[0] * MODE_ARROW, v[1] * MODE_ARROW, v[2] * MODE_ARROW])
            .collect();
        let colours = m.shape.chunks_exact(3).map(|v| {
            let a = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                .sqrt()
                .clamp(0.0, 1.0);
            rerun::Color::from_rgb((255.0 * a) as u8, 60, (255.0 * (1.0 - a)) as u8)
        });
        let r = self.rec.log(
            "mode/shape",
            &rerun::Arrows3D::from_vectors(vectors)
                .with_origins(origins)
                .with_colors(colours),
        );
        self.check(r);
        let pi = std::f64::consts::PI;
        for (entity, v) in [("mode/omega", Some(m.mode.omega / pi)), ("mode/q", m.q)] {
            if let Some(v) = v {
                self.log_scalar(entity, v);
            }
        }
        let r = self.rec.log(
            "events",
            &rerun::TextLog::new(format!(
                "mode: ω = {:.3}π of the state at t = {:.2} ({:?})",
                m.mode.omega / pi,
                m.t,
                m.which
            )),
        );
        self.check(r);
    }

    /// What the session is, as recording properties (`rerun rrd` and the viewer show them;
    /// `fault-lab recording info` prints them): `program` (name, version, git commit),
    /// `command_line`, `origin` (the preset, state file or parent recording with the
    /// checkpoint's time, step and check sum it continues), `model` (the full configuration
    /// as JSON, with the units it is in) and `seed`; the recording is named after its origin.
    pub(crate) fn log_session(&mut self, w: &World, origin: &str, command_line: &str) {
        let program = format!(
            "fault-lab {} (git {})",
            env!("CARGO_PKG_VERSION"),
            option_env!("FAULT_LAB_GIT_COMMIT").unwrap_or("unknown")
        );
        let config = serde_json::to_string_pretty(&w.config).unwrap_or_default();
        let model = format!(
            "{MODEL_UNITS}\n\n```json\n{config}\n```\n\nAt the start: t = {} time units, step {}, {} grains, p₀ = {} k_m/d.",
            w.time(),
            w.step,
            w.n_grains(),
            w.pressure
        );
        for (name, text) in [
            ("program", program),
            ("command_line", command_line.to_string()),
            ("origin", origin.to_string()),
            ("seed", w.config.seed.to_string()),
        ] {
            let r = self
                .rec
                .send_property(name, &rerun::TextDocument::new(text));
            self.check(r);
        }
        let r = self
            .rec
            .send_property("model", &rerun::TextDocument::from_markdown(model));
        self.check(r);
        let r = self.rec.send_recording_name(format!("fault-lab: {origin}"));
        self.check(r);
    }

    /// Where the ω_ring the session uses comes from (`omega_ring` property): the preset's
    /// measured ring, a knock of this session, or none yet.
    pub(crate) fn log_omega_ring(&mut self, text: &str) {
        let r = self
            .rec
            .send_property("omega_ring", &rerun::TextDocument::new(text));
        self.check(r);
    }

    /// The preset the session runs, as a recording property and an event.
    pub(crate) fn log_preset(&mut self, name: &str, summary: &str) {
        let r = self.rec.send_property(
            "preset",
            &rerun::TextDocument::new(format!("{name}: {summary}")),
        );
        self.check(r);
        let r = self
            .rec
            .log("events", &rerun::TextLog::new(format!("preset {name}")));
        self.check(r);
    }

    /// The full state of `w` as a checkpoint, now; the next one falls on the next multiple of
    /// the checkpoint interval.
    pub(crate) fn log_checkpoint(&mut self, w: &World) {
        // everything before the checkpoint goes with it
        self.send_batch();
        let t = w.time();
        let bytes = state_io::to_bytes(w);
        let sum = state_io::fnv1a(&bytes);
        let size = bytes.len();
        self.set_time(t, w.step);
        let values = rerun::AnyValues::default()
            .with_component::<rerun::components::Blob>(FIELD_STATE, [bytes])
            .with_component::<rerun::components::Scalar>(FIELD_TIME, [t])
            .with_component::<rerun::components::Scalar>(FIELD_STEP, [w.step as f64])
            .with_component::<rerun::components::Text>(FIELD_CHECKSUM, [format!("{sum:016x}")]);
        let r = self
            .rec
            .log(crate::lab::recording::CHECKPOINT_ENTITY, &values);
        self.check(r);
        let text = format!("checkpoint t = {t:.3} (step {}, {size} bytes)", w.step);
        let r = self.rec.log("events", &rerun::TextLog::new(text));
        self.check(r);
        // hand it to the sinks now, so a recording cut short keeps every earlier checkpoint
        // (never waits: a viewer that went away must not stall the simulation)
        let r = self.rec.flush_async();
        self.check(r);
        self.checkpoints += 1;
        let every = self.checkpoint_every;
        self.next_checkpoint = ((t / every + 1e-9).floor() + 1.0) * every;
    }

    /// A checkpoint if the interval has passed since the last one.
    pub(crate) fn maybe_checkpoint(&mut self, w: &World) {
        if w.time() >= self.next_checkpoint - 1e-9 * self.checkpoint_every {
            self.log_checkpoint(w);
        }
    }

    /// One sample of the fault's seismogram: `seismogram/normal_forces`, the bottom and the
    /// top plate's normal force [k_m d].
    pub(crate) fn log_seismogram(&mut self, step: u64, s: &crate::lab::api::SeismogramSample) {
        self.push_scalars(
            crate::lab::recording::SEISMOGRAM_ENTITY,
            s.t,
            step,
            &[s.bottom_normal, s.top_normal],
        );
        self.maybe_send_batch(s.t);
    }

    /// A window of the live spectrogram, at its centre time (`d_omega` its bins' width
    /// [rad/time]).
    pub(crate) fn log_song_window(
        &mut self,
        w: &crate::lab::song::SongWindow,
        d_omega: f64,
        step: u64,
    ) {
        self.set_time(w.t, step);
        let pi = std::f64::consts::PI;
        let over_pi: Vec<f64> = (0..w.power.len())
            .map(|k| k as f64 * d_omega / pi)
            .collect();
        let r = self.rec.log(
            "song/power",
            &rerun::BarChart::new(w.power.as_slice()).with_abscissa(over_pi.as_slice()),
        );
        self.check(r);
        for (entity, v) in [("song/share", w.share), ("song/amplitude", w.amplitude)] {
            if let Some(v) = v {
                self.push_scalar(entity, w.t, step, v);
            }
        }
        self.spectrogram.push(
            w.power
                .iter()
                .map(|&p| 10.0 * p.max(1e-30).log10())
                .collect(),
        );
        if self.spectrogram.len() == SPECTROGRAM_WINDOWS {
            self.log_spectrogram(d_omega);
        }
    }

    /// The windows gathered as one image, `song/spectrogram`, at the latest window's time:
    /// ω up the rows (the highest at the top), time along the columns (the latest at the
    /// right), power in dB re load² (10 log₁₀ of the power per bin).
    fn log_spectrogram(&mut self, d_omega: f64) {
        let block = std::mem::take(&mut self.spectrogram);
        let bins = block.iter().map(Vec::len).min().unwrap_or(0);
        if bins == 0 {
            return;
        }
        let windows = block.len();
        let mut data = Vec::with_capacity(bins * windows);
        for row in 0..bins {
            let bin = bins - 1 - row;
            data.extend(block.iter().map(|w| w[bin]));
        }
        let top = (bins - 1) as f64 * d_omega / std::f64::consts::PI;
        let tensor = rerun::datatypes::TensorData::new(
            vec![bins as u64, windows as u64],
            rerun::datatypes::TensorBuffer::F32(data.into()),
        )
        .with_dim_names([
            format!("ω: {top:.2}π rad/time at the top row to 0, {bins} rows"),
            format!("t: {windows} windows 1 time unit apart, the latest on the right"),
        ]);
        let r = self
            .rec
            .log("song/spectrogram", &rerun::Tensor::new(tensor));
        self.check(r);
    }

    /// A text event.
    pub(crate) fn log_text(&mut self, t: f64, step: u64, text: &str) {
        self.set_time(t, step);
        let r = self.rec.log("events", &rerun::TextLog::new(text));
        self.check(r);
    }

    /// Write everything buffered to the file (a viewer gets at most [`FLUSH_TIMEOUT`]).
    pub(crate) fn flush(&mut self) {
        self.send_batch();
        let r = self.rec.flush_with_timeout(FLUSH_TIMEOUT);
        self.check(r);
    }

    /// Flush and close the file (the recording is complete and valid afterwards).
    pub fn finish(&mut self) {
        self.flush();
        self.rec.disconnect();
        if let Some(d) = &self.viewer_dropped {
            let n = d.load(Ordering::Relaxed);
            if n > 0 {
                eprintln!("the Rerun viewer missed {n} messages (not there, or not keeping up)");
            }
        }
        if let Some(e) = &self.first_error {
            eprintln!(
                "recording {}: {} log calls failed (first: {e})",
                self.path
                    .as_ref()
                    .map_or("(viewer)".into(), |p| p.display().to_string()),
                self.errors
            );
        }
    }
}
