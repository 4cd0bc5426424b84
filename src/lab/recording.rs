//! Reading a session recording (`.rrd`) back: its checkpoints (the full state, `.flstate`
//! bytes, logged every checkpoint interval on the `sim_time` timeline) and its scalar series.
//!
//! The file is decoded message by message with Rerun's own decoder (`re_log_encoding`), so
//! memory stays bounded by one message and the checkpoint kept, whatever the file's size. The
//! bytes may come from anyone (an upload): the frames are checked as they pass
//! ([`FrameGuard`]) and the messages are decoded at the transport level first, so a message or
//! a decompressed size beyond [`MAX_MESSAGE_BYTES`] is refused before it is allocated. A
//! recording cut short (the writer killed mid-write) decodes up to its last complete message;
//! a checkpoint counts only if its bytes match the check sum logged with them.

use crate::engine::io::state_io;
use crate::engine::World;
use re_protos::log_msg::v1alpha1::log_msg::Msg;
use rerun::external::re_log_encoding::{Decoder, ToApplication};
use rerun::log::Chunk;
use std::io::{BufRead, Read};
use std::path::Path;

/// Entity of the checkpoints.
pub const CHECKPOINT_ENTITY: &str = "checkpoints";
/// Field of a checkpoint holding the state bytes (a `Blob`).
pub const FIELD_STATE: &str = "state";
/// Field holding the simulated time of the state [time units] (a `Scalar`).
pub const FIELD_TIME: &str = "time";
/// Field holding the step count of the state (a `Scalar`, exact below 2⁵³).
pub const FIELD_STEP: &str = "step";
/// Field holding the FNV-1a 64 check sum of the state bytes, 16 hex digits (a `Text`).
pub const FIELD_CHECKSUM: &str = "checksum";
/// Component of the `Scalars` archetype's values.
const SCALARS_COMPONENT: &str = "Scalars:scalars";
/// Largest message of a recording accepted, framed and decompressed [bytes]. The largest the
/// lab writes is a batch of grain positions or a checkpoint (a few MB at the largest
/// configuration); anything beyond is refused as corrupt, never allocated.
pub const MAX_MESSAGE_BYTES: u64 = 64 << 20;
/// Largest state a checkpoint may carry [bytes] (the compressed `.flstate`; the inflated
/// bound is `state_io`'s own).
const MAX_CHECKPOINT_BYTES: usize = 256 << 20;

/// One checkpoint of a recording, as listed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CheckpointInfo {
    /// Position among the recording's checkpoints (0 = first written).
    pub index: usize,
    /// Simulated time of the state [time units].
    pub t: f64,
    /// Steps taken by the state's world.
    pub step: u64,
    /// FNV-1a 64 of the state bytes, as logged (in JSON the 16-hex-digit string it is logged
    /// as: a decimal above 2⁵³ loses digits in jq and JavaScript).
    #[serde(serialize_with = "checksum_hex")]
    pub checksum: u64,
    /// Size of the state bytes.
    pub bytes: usize,
    /// Whether the bytes match the check sum.
    pub intact: bool,
}

fn checksum_hex<S: serde::Serializer>(sum: &u64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{sum:016x}"))
}

/// What reading a recording found.
#[derive(Debug, Default)]
pub struct RecordingScan {
    /// The checkpoints in the order written, the first [`MAX_LISTED_CHECKPOINTS`] of them.
    pub checkpoints: Vec<CheckpointInfo>,
    /// Checkpoint rows found (listed or not).
    pub checkpoint_rows: usize,
    /// Checkpoint rows left incomplete (a field missing: a damaged or cut file) and states
    /// skipped because too many bytes awaited their rows' other fields.
    pub checkpoints_incomplete: usize,
    /// The state bytes of the checkpoint chosen (see [`scan`]).
    pub chosen: Option<(CheckpointInfo, Vec<u8>)>,
    /// Messages decoded.
    pub messages: u64,
    /// Messages whose contents did not decode (skipped; decoding went on).
    pub dropped: u64,
    /// Why decoding stopped before the end of the file (a corrupt recording), if it did.
    pub stopped: Option<String>,
    /// Whether the recording ends with its footer (written when a recording is finalised; a
    /// recording cut short, or still being written, has none).
    pub finalised: bool,
    /// Plate samples (`plate/x` values) in the recording.
    pub plate_samples: usize,
    /// The first and last plate sample's `sim_time` [ns], if any.
    pub plate_span: Option<(i64, i64)>,
    /// The fault's acoustics the recording holds.
    pub acoustics: AcousticsRead,
    /// The recording's text properties (`lab::recorder::Recorder::log_session`: program,
    /// command line, origin, model, seed, ω_ring's source), by name, the latest of each; at
    /// most [`MAX_PROPERTIES`] of [`MAX_PROPERTY_TEXT`] bytes each.
    pub properties: Vec<(String, String)>,
}

/// The entity of a recording's properties (Rerun's: one child per property).
const PROPERTIES_ENTITY: &str = "__properties/*";
/// The text component of a property logged as a `TextDocument`.
const PROPERTY_TEXT: &str = "TextDocument:text";
/// Most properties read from a recording.
const MAX_PROPERTIES: usize = 64;
/// Longest property text kept [bytes].
const MAX_PROPERTY_TEXT: usize = 64 * 1024;

/// The fault's acoustics read back from a recording: the seismogram, the live spectrogram's
/// windows, the knocks and the modes shown.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AcousticsRead {
    /// Samples of the plates' normal forces (`seismogram/normal_forces`), and the first
    /// and last one's `sim_time` [time units].
    pub seismogram_samples: usize,
    pub seismogram_span: Option<(f64, f64)>,
    /// Windows of the live spectrogram (`song/power` rows), and the median of their song
    /// shares (`song/share`; none before an ω_ring was known).
    pub song_windows: usize,
    pub song_share_median: Option<f64>,
    /// Each finished knock that found a ring: its `sim_time` [time units] and ω_ring/π, the first
    /// [`MAX_LISTED_CHECKPOINTS`], with the count of all.
    pub knocks: Vec<(f64, f64)>,
    pub knock_count: usize,
    /// Each mode shown: its `sim_time` [time units] and ω/π (listed and counted alike).
    pub modes: Vec<(f64, f64)>,
    pub mode_count: usize,
}

/// Errors reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be opened.
    #[error("cannot open recording {path}: {source}")]
    Open {
        /// The path.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// Not a Rerun recording at all.
    #[error("not a Rerun recording: {0}")]
    NotARecording(String),
    /// No intact checkpoint at or before the time asked.
    #[error("{0}")]
    NoCheckpoint(String),
    /// The checkpoint's state does not restore.
    #[error("checkpoint at t = {t} does not restore: {source}")]
    Restore {
        /// Its time.
        t: f64,
        /// The reason.
        source: state_io::StateError,
    },
}

/// What decoding a whole recording met.
struct Decoded {
    messages: u64,
    dropped: u64,
    stopped: Option<String>,
    finalised: bool,
}

/// A reader that counts the bytes read through it (the position decoding has reached).
struct Counting<R> {
    inner: R,
    read: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.set(self.read.get() + n as u64);
        Ok(n)
    }
}

thread_local! {
    /// Whether a panic on this thread is one [`quietly`] catches (its report is not printed).
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// `f` under `catch_unwind`, with the panic's report (Rust's message and backtrace on stderr)
/// kept quiet on this thread while it runs: a damaged recording's decoder panic is a
/// recording that stops there, said once by the caller, not a crash report. Panics on other
/// threads, and outside `f`, report as before (the previous hook is kept and called).
fn quietly<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
    let was = QUIET.with(|q| q.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    r
}

/// The message of a caught panic.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Decode `reader` message by message and hand every chunk of one of `entities` (paths such
/// as `plate/x`) to `each`, with the entity's index. An error on the first message means the
/// bytes are no recording; a later one ends the decoding (what came before stays usable). A
/// panic inside Rerun's or Arrow's decoding (a forged or bit-flipped message can make them
/// index out of bounds) is contained: decoding stops there, with the byte offset reached, and
/// what came before stays usable. Messages that decode at the transport level but whose
/// contents do not (a bad Arrow payload) are counted as dropped.
fn each_chunk_of<R: BufRead>(
    reader: R,
    entities: &[&str],
    mut each: impl FnMut(usize, &Chunk),
) -> Result<Decoded, RecordingError> {
    let paths: Vec<String> = entities
        .iter()
        .map(|e| format!("/{}", e.trim_start_matches('/')))
        .collect();
    let mut out = Decoded {
        messages: 0,
        dropped: 0,
        stopped: None,
        finalised: false,
    };
    let read = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let counted = Counting {
        inner: reader,
        read: read.clone(),
    };
    let guard = FrameGuard::new(counted);
    let footers = guard.footers_hold();
    let mut messages = Decoder::<Msg>::decode_lazy(std::io::BufReader::new(guard));
    let mut panicked = false;
    loop {
        let next = match quietly(|| messages.next()) {
            Ok(n) => n,
            Err(p) => {
                panicked = true;
                let why = format!(
                    "the decoder failed on the message before byte offset {}: {}",
                    read.get(),
                    panic_text(p.as_ref())
                );
                if out.messages == 0 {
                    return Err(RecordingError::NotARecording(why));
                }
                out.stopped = Some(why);
                break;
            }
        };
        let Some(msg) = next else { break };
        let msg = match msg {
            Ok(m) => m,
            Err(e) if out.messages == 0 => {
                return Err(RecordingError::NotARecording(e.to_string()))
            }
            Err(e) => {
                out.stopped = Some(format!("{e} (before byte offset {})", read.get()));
                break;
            }
        };
        out.messages += 1;
        let Msg::ArrowMsg(arrow) = &msg else {
            continue;
        };
        if arrow.uncompressed_size > MAX_MESSAGE_BYTES {
            out.stopped = Some(format!(
                "a message claims {} bytes decompressed, more than the {MAX_MESSAGE_BYTES} accepted (before byte offset {})",
                arrow.uncompressed_size,
                read.get()
            ));
            break;
        }
        let handled = quietly(|| {
            // the Arrow reader allocates the sizes a message's own header claims before it
            // reads them (a failed allocation aborts the process, past any catch_unwind):
            // they are checked against the message's bytes first
            if arrow_sizes_hold(arrow).is_err() {
                return false;
            }
            let Ok(arrow) = arrow.to_application(()) else {
                return false;
            };
            let Ok(chunk) = Chunk::from_arrow_msg(&arrow) else {
                return false;
            };
            let path = chunk.entity_path().to_string();
            // an entity named `…/*` takes its children
            let matches = |p: &String| {
                *p == path
                    || p.strip_suffix("/*").is_some_and(|pre| {
                        path.strip_prefix(pre).is_some_and(|r| r.starts_with('/'))
                    })
            };
            if let Some(which) = paths.iter().position(matches) {
                each(which, &chunk);
            }
            true
        });
        match handled {
            Ok(true) => {}
            Ok(false) => out.dropped += 1,
            Err(p) => {
                panicked = true;
                out.dropped += 1;
                out.stopped = Some(format!(
                    "the decoder failed on the message before byte offset {}: {}",
                    read.get(),
                    panic_text(p.as_ref())
                ));
                break;
            }
        }
    }
    // the footers' manifests carry Arrow IPC streams the decoder would allocate as they
    // claim: a footer whose framing does not hold (checked as it passed) is damaged, and the
    // recording not finalised
    out.finalised = !panicked
        && out.stopped.is_none()
        && footers.get()
        && quietly(|| messages.rrd_manifests().is_ok_and(|m| !m.is_empty())).unwrap_or(false);
    Ok(out)
}

/// Whether a stream footer's manifests are framed as they claim: each one's schema and data
/// (an Arrow IPC stream, possibly LZ4-compressed) checked as a message's are.
fn footer_sizes_hold(payload: &[u8]) -> Result<(), String> {
    use re_protos::external::prost::Message;
    let footer = re_protos::log_msg::v1alpha1::RrdFooter::decode(payload)
        .map_err(|e| format!("footer: {e}"))?;
    for m in &footer.manifests {
        if let Some(schema) = m
            .sorbet_schema
            .as_ref()
            .and_then(|s| s.arrow_schema.as_ref())
        {
            ipc_stream_sizes_hold(schema)?;
        }
        if let Some(part) = &m.data {
            let payload = part.payload.as_deref().unwrap_or(&[]);
            ipc_sizes_hold(part.compression(), part.uncompressed_size, payload)?;
        }
    }
    Ok(())
}

/// Whether the Arrow IPC stream of a message is framed as it claims: every metadata length and
/// body length it declares lies within the (decompressed) payload. Arrow's stream reader
/// allocates each declared length zeroed before reading into it, so one flipped bit in a length
/// (or a forged one) would ask for up to 2⁶³ bytes; here it is a damaged message instead.
fn arrow_sizes_hold(msg: &re_protos::log_msg::v1alpha1::ArrowMsg) -> Result<(), String> {
    ipc_sizes_hold(msg.compression(), msg.uncompressed_size, &msg.payload)
}

/// [`ipc_stream_sizes_hold`] of a payload as it is stored: LZ4-compressed ones decompressed
/// first, into at most [`MAX_MESSAGE_BYTES`].
fn ipc_sizes_hold(
    compression: re_protos::common::v1alpha1::Compression,
    uncompressed_size: u64,
    payload: &[u8],
) -> Result<(), String> {
    use re_protos::common::v1alpha1::Compression;
    match compression {
        Compression::Lz4 => {
            if uncompressed_size > MAX_MESSAGE_BYTES {
                return Err(format!("{uncompressed_size} bytes claimed decompressed"));
            }
            let mut out = vec![0u8; uncompressed_size as usize];
            let n = rerun::external::re_log_encoding::external::lz4_flex::block::decompress_into(
                payload, &mut out,
            )
            .map_err(|e| format!("LZ4: {e}"))?;
            out.truncate(n);
            ipc_stream_sizes_hold(&out)
        }
        Compression::None | Compression::Unspecified => ipc_stream_sizes_hold(payload),
    }
}

/// The framing of an Arrow IPC stream: (continuation marker 0xFFFFFFFF) · i32 metadata length
/// · metadata (a flatbuffer `Message`, verified) · body of the message's `bodyLength`, until
/// the end marker or the end of the bytes. Every length must fit in what is left.
fn ipc_stream_sizes_hold(data: &[u8]) -> Result<(), String> {
    let word = |at: usize| -> Option<i32> {
        data.get(at..at + 4)
            .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let mut at = 0usize;
    loop {
        let Some(mut len) = word(at) else {
            return Ok(());
        };
        at += 4;
        if len == -1 {
            let Some(l) = word(at) else { return Ok(()) };
            len = l;
            at += 4;
        }
        if len == 0 {
            return Ok(());
        }
        let left = data.len() - at;
        let meta_len = usize::try_from(len).map_err(|_| format!("metadata length {len}"))?;
        if meta_len > left {
            return Err(format!(
                "metadata of {meta_len} bytes claimed with {left} left"
            ));
        }
        let message = rerun::external::arrow::ipc::root_as_message(&data[at..at + meta_len])
            .map_err(|e| format!("metadata: {e}"))?;
        at += meta_len;
        let left = (data.len() - at) as u64;
        let body = u64::try_from(message.bodyLength())
            .map_err(|_| format!("body length {}", message.bodyLength()))?;
        if body > left {
            return Err(format!("a body of {body} bytes claimed with {left} left"));
        }
        at += body as usize;
    }
}

/// Read a recording from `reader`, listing its checkpoints and keeping the bytes of the
/// intact one `choose` prefers: `choose(candidate, current)` is true when the candidate
/// replaces the current choice.
pub fn scan<R: BufRead>(
    reader: R,
    mut choose: impl FnMut(&CheckpointInfo, Option<&CheckpointInfo>) -> bool,
) -> Result<RecordingScan, RecordingError> {
    let mut checkpoints = Vec::new();
    let mut join = CheckpointJoin::default();
    let mut chosen: Option<(CheckpointInfo, Vec<u8>)> = None;
    let (mut plate_samples, mut plate_span) = (0usize, None::<(i64, i64)>);
    let mut seis_span = None::<(i64, i64)>;
    let mut acoustics = AcousticsRead::default();
    let mut properties: Vec<(String, String)> = Vec::new();
    // the median of the song shares from a histogram of fixed size: a file from someone else
    // may hold any number of rows
    let mut shares = ShareHistogram::default();
    let entities = [
        CHECKPOINT_ENTITY,
        "plate/x",
        SEISMOGRAM_ENTITY,
        "song/power",
        "song/share",
        "knock/omega_ring",
        "mode/omega",
        PROPERTIES_ENTITY,
    ];
    let span = |s: &mut Option<(i64, i64)>, t: i64| {
        *s = Some(s.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
    };
    let listed_at = |list: &mut Vec<(f64, f64)>, count: &mut usize, t: i64, v: f64| {
        *count += 1;
        if list.len() < MAX_LISTED_CHECKPOINTS {
            list.push((t as f64 * 1e-9, v));
        }
    };
    let decoded = each_chunk_of(reader, &entities, |which, chunk| {
        match which {
            1 => {
                for (t, _) in scalars_of(chunk, 0) {
                    plate_samples += 1;
                    span(&mut plate_span, t);
                }
                return;
            }
            2 => {
                for (t, _) in scalars_of(chunk, 0) {
                    acoustics.seismogram_samples += 1;
                    span(&mut seis_span, t);
                }
                return;
            }
            3 => {
                acoustics.song_windows += chunk.num_rows();
                return;
            }
            4 => {
                scalars_of(chunk, 0).for_each(|(_, v)| shares.add(v));
                return;
            }
            5 => {
                for (t, v) in scalars_of(chunk, 0) {
                    listed_at(&mut acoustics.knocks, &mut acoustics.knock_count, t, v);
                }
                return;
            }
            6 => {
                for (t, v) in scalars_of(chunk, 0) {
                    listed_at(&mut acoustics.modes, &mut acoustics.mode_count, t, v);
                }
                return;
            }
            7 => {
                let name = chunk.entity_path().to_string();
                let name = name.rsplit('/').next().unwrap_or_default().to_string();
                for (_, text) in rows_of::<rerun::components::Text>(chunk, PROPERTY_TEXT) {
                    if properties.len() < MAX_PROPERTIES {
                        let mut t = text.to_string();
                        if t.len() > MAX_PROPERTY_TEXT {
                            let cut = (0..=MAX_PROPERTY_TEXT)
                                .rev()
                                .find(|&i| t.is_char_boundary(i))
                                .unwrap_or(0);
                            t.truncate(cut);
                        }
                        // a property sent again (ω_ring once a knock measures it) replaces
                        properties.retain(|(n, _): &(String, String)| *n != name);
                        properties.push((name.clone(), t));
                    }
                }
                return;
            }
            _ => {}
        }
        join.add(chunk, |info, bytes| {
            if info.intact && choose(&info, chosen.as_ref().map(|c| &c.0)) {
                chosen = Some((info.clone(), bytes.to_vec()));
            }
            if checkpoints.len() < MAX_LISTED_CHECKPOINTS {
                checkpoints.push(info);
            }
        });
    })?;
    Ok(RecordingScan {
        checkpoints,
        chosen,
        checkpoint_rows: join.listed,
        checkpoints_incomplete: join.pending.len() + join.skipped,
        messages: decoded.messages,
        dropped: decoded.dropped,
        stopped: decoded.stopped,
        finalised: decoded.finalised,
        plate_samples,
        plate_span,
        properties,
        acoustics: AcousticsRead {
            seismogram_span: seis_span.map(|(a, b)| (a as f64 * 1e-9, b as f64 * 1e-9)),
            song_share_median: shares.median(),
            ..acoustics
        },
    })
}

/// Bins of [`ShareHistogram`] over [0, 1].
const SHARE_BINS: usize = 10_000;

/// Song shares (in [0, 1]) counted in [`SHARE_BINS`] bins: their median to half a bin
/// (5 × 10⁻⁵) in fixed memory, however many there are.
struct ShareHistogram {
    counts: Vec<u64>,
    n: u64,
}

impl Default for ShareHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; SHARE_BINS],
            n: 0,
        }
    }
}

impl ShareHistogram {
    /// A share (a value outside [0, 1] counts at its end; not a number: not counted).
    fn add(&mut self, v: f64) {
        if v.is_nan() {
            return;
        }
        let k = (v.clamp(0.0, 1.0) * SHARE_BINS as f64) as usize;
        self.counts[k.min(SHARE_BINS - 1)] += 1;
        self.n += 1;
    }

    /// The centre of the bin holding the median — the lower middle value for an even count
    /// (`None` if nothing was counted).
    fn median(&self) -> Option<f64> {
        let half = self.n.div_ceil(2);
        let mut seen = 0;
        for (k, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= half && self.n > 0 {
                return Some((k as f64 + 0.5) / SHARE_BINS as f64);
            }
        }
        None
    }
}

impl RecordingScan {
    /// Why no checkpoint was chosen (none intact at or before `at`), for an error message.
    pub fn no_checkpoint(&self, at: Option<f64>) -> RecordingError {
        let listed = self.checkpoints.len();
        let intact = self.checkpoints.iter().filter(|c| c.intact).count();
        let when = at.map_or(String::new(), |t| format!(" at or before t = {t}"));
        let stopped = self
            .stopped
            .as_ref()
            .map_or(String::new(), |s| format!("; decoding stopped: {s}"));
        RecordingError::NoCheckpoint(format!(
            "no intact checkpoint{when} in the recording ({listed} listed, {intact} intact{stopped})"
        ))
    }
}

/// Fewest bytes a checkpoint's state can have: a gzip stream's header and trailer (18) around
/// the state file's magic, version and header length (28). A shorter row cannot be a state and
/// is not listed.
const MIN_CHECKPOINT_BYTES: usize = 46;
/// Most checkpoints listed by a scan (about 6 MB of listing); beyond, rows are counted only.
/// At the lab's default, one every 100 time units: a recording of 10 million time units.
pub const MAX_LISTED_CHECKPOINTS: usize = 100_000;

/// Most bytes of checkpoint states held while their row's other fields are still to come (a
/// recording whose chunks were split by component, as `rerun rrd optimize` does); a state
/// beyond it is skipped, counted in `CheckpointJoin::skipped`.
const MAX_PENDING_BYTES: usize = 1 << 30;

/// Most checkpoint rows held while their other fields are still to come (about 15 MB); a
/// row beyond it is skipped, counted in `CheckpointJoin::skipped`.
const MAX_PENDING_ROWS: usize = 100_000;

/// One checkpoint row's four fields as they arrive.
#[derive(Default)]
struct PendingCheckpoint {
    state: Option<Vec<u8>>,
    time: Option<f64>,
    step: Option<f64>,
    sum: Option<String>,
}

/// The checkpoints of a recording joined by their row: a checkpoint's state, time, step and
/// check sum are one row (one `RowId`) of the checkpoint entity, in one chunk as the lab writes
/// them, or in several when a tool has re-chunked the file (Rerun's `rrd optimize` and
/// `rrd compact` split and merge chunks, but keep the rows' ids). A row is handed on when its
/// fourth field arrives, in the order rows are completed.
#[derive(Default)]
struct CheckpointJoin {
    pending: std::collections::HashMap<rerun::log::RowId, PendingCheckpoint>,
    pending_bytes: usize,
    /// Rows handed on so far.
    listed: usize,
    /// Rows skipped over [`MAX_PENDING_BYTES`] or [`MAX_PENDING_ROWS`].
    skipped: usize,
}

/// The rows of `chunk` that hold a value of `field`, with the value.
fn rows_of<C: rerun::Component>(chunk: &Chunk, field: &'static str) -> Vec<(rerun::log::RowId, C)> {
    let Some(array) = chunk.components().get_array(field.into()) else {
        return Vec::new();
    };
    let nulls = rerun::external::arrow::array::Array::nulls(array);
    let rows = chunk
        .row_ids()
        .enumerate()
        .filter(|(i, _)| nulls.is_none_or(|n| n.is_valid(*i)))
        .map(|(_, r)| r);
    rows.zip(chunk.iter_component::<C>(field.into()))
        .filter_map(|(r, v)| v.first().cloned().map(|v| (r, v)))
        .collect()
}

impl CheckpointJoin {
    /// The pending fields of row `r`, or none when [`MAX_PENDING_ROWS`] rows are already
    /// waiting for theirs (the row is counted as skipped).
    fn slot(&mut self, r: rerun::log::RowId) -> Option<&mut PendingCheckpoint> {
        if !self.pending.contains_key(&r) && self.pending.len() >= MAX_PENDING_ROWS {
            self.skipped += 1;
            return None;
        }
        Some(self.pending.entry(r).or_default())
    }

    /// Take the checkpoint fields of one chunk of the checkpoint entity; hand each completed
    /// row to `each` with its info and its bytes. Rows that cannot be a state (too short, too
    /// long, no check sum) are skipped.
    fn add(&mut self, chunk: &Chunk, mut each: impl FnMut(CheckpointInfo, &[u8])) {
        let mut touched = Vec::new();
        // rows of this chunk whose state cannot be one: their other fields are not kept
        let mut refused = std::collections::HashSet::new();
        for (r, v) in rows_of::<rerun::components::Blob>(chunk, FIELD_STATE) {
            let bytes: &[u8] = v.0.as_ref();
            if bytes.len() > MAX_CHECKPOINT_BYTES || bytes.len() < MIN_CHECKPOINT_BYTES {
                refused.insert(r);
                continue;
            }
            if self.pending_bytes + bytes.len() > MAX_PENDING_BYTES {
                self.skipped += 1;
                refused.insert(r);
                continue;
            }
            let Some(p) = self.slot(r) else {
                refused.insert(r);
                continue;
            };
            let old = p.state.replace(bytes.to_vec());
            self.pending_bytes += bytes.len();
            if let Some(old) = old {
                self.pending_bytes -= old.len();
            }
            touched.push(r);
        }
        for (r, v) in rows_of::<rerun::components::Scalar>(chunk, FIELD_TIME) {
            if let Some(p) = (!refused.contains(&r)).then(|| self.slot(r)).flatten() {
                p.time = Some(v.0 .0);
                touched.push(r);
            }
        }
        for (r, v) in rows_of::<rerun::components::Scalar>(chunk, FIELD_STEP) {
            if let Some(p) = (!refused.contains(&r)).then(|| self.slot(r)).flatten() {
                p.step = Some(v.0 .0);
                touched.push(r);
            }
        }
        for (r, v) in rows_of::<rerun::components::Text>(chunk, FIELD_CHECKSUM) {
            if let Some(p) = (!refused.contains(&r)).then(|| self.slot(r)).flatten() {
                p.sum = Some(v.as_str().to_owned());
                touched.push(r);
            }
        }
        // rows in the order of their ids (the order they were logged in)
        touched.sort();
        touched.dedup();
        for r in touched {
            let complete = self.pending.get(&r).is_some_and(|p| {
                p.state.is_some() && p.time.is_some() && p.step.is_some() && p.sum.is_some()
            });
            if !complete {
                continue;
            }
            let Some(PendingCheckpoint {
                state: Some(bytes),
                time: Some(t),
                step: Some(step),
                sum: Some(sum),
            }) = self.pending.remove(&r)
            else {
                continue;
            };
            self.pending_bytes -= bytes.len();
            let Ok(checksum) = u64::from_str_radix(&sum, 16) else {
                continue;
            };
            let info = CheckpointInfo {
                index: self.listed,
                t,
                step: step as u64,
                checksum,
                bytes: bytes.len(),
                intact: state_io::fnv1a(&bytes) == checksum,
            };
            self.listed += 1;
            each(info, &bytes);
        }
    }
}

/// The checkpoint to resume from: the latest intact one at or before `at` (the latest of the
/// whole recording when `at` is none); of equal times, the one written last.
pub fn prefer_latest_before(
    at: Option<f64>,
) -> impl FnMut(&CheckpointInfo, Option<&CheckpointInfo>) -> bool {
    move |c, current| at.is_none_or(|t| c.t <= t + 1e-9) && current.is_none_or(|cur| c.t >= cur.t)
}

/// Read `path` and restore the world of its latest intact checkpoint at or before `at`.
pub fn resume_from(
    path: &Path,
    at: Option<f64>,
) -> Result<(World, CheckpointInfo), RecordingError> {
    let file = std::fs::File::open(path).map_err(|source| RecordingError::Open {
        path: path.display().to_string(),
        source,
    })?;
    let found = scan(std::io::BufReader::new(file), prefer_latest_before(at))?;
    restore_chosen(found, at)
}

/// Restore the chosen checkpoint of a scan.
pub fn restore_chosen(
    found: RecordingScan,
    at: Option<f64>,
) -> Result<(World, CheckpointInfo), RecordingError> {
    let missing = found.no_checkpoint(at);
    let Some((info, bytes)) = found.chosen else {
        return Err(missing);
    };
    let world = state_io::from_bytes(&bytes)
        .map_err(|source| RecordingError::Restore { t: info.t, source })?;
    // the checkpoint's row says which state it is: a state of another step is not it
    if world.steps_taken() != info.step
        || (world.time() - info.t).abs() > 1e-9 * info.t.abs().max(1.0)
    {
        return Err(RecordingError::Restore {
            t: info.t,
            source: state_io::StateError::Mismatch(format!(
                "the checkpoint says t = {} (step {}), its state is of t = {} (step {})",
                info.t,
                info.step,
                world.time(),
                world.steps_taken()
            )),
        });
    }
    Ok((world, info))
}

/// Every value of the scalar series `entity` (e.g. `plate/x`), as (`sim_time` in
/// nanoseconds, value) in the order written.
pub fn scalar_series<R: BufRead>(
    reader: R,
    entity: &str,
) -> Result<Vec<(i64, f64)>, RecordingError> {
    scalar_series_of(reader, entity, 0)
}

/// The (`sim_time` in nanoseconds, value) rows of instance `k` of the scalar series `entity`
/// (the seismogram's 0 is the bottom plate, 1 the top).
pub fn scalar_series_of<R: BufRead>(
    reader: R,
    entity: &str,
    k: usize,
) -> Result<Vec<(i64, f64)>, RecordingError> {
    let mut out = Vec::new();
    each_chunk_of(reader, &[entity], |_, chunk| {
        out.extend(scalars_of(chunk, k));
    })?;
    Ok(out)
}

/// The entity of the fault's seismogram: both plates' normal forces, bottom then top.
pub const SEISMOGRAM_ENTITY: &str = "seismogram/normal_forces";

/// The (`sim_time` in nanoseconds, value of instance `k`) rows of a chunk of a scalar series.
fn scalars_of(chunk: &Chunk, k: usize) -> impl Iterator<Item = (i64, f64)> + '_ {
    let times = chunk.iter_component_indices("sim_time".into(), SCALARS_COMPONENT.into());
    let values = chunk.iter_component::<rerun::components::Scalar>(SCALARS_COMPONENT.into());
    times
        .zip(values)
        .filter_map(move |((t, _), v)| v.get(k).map(|v| (t.as_i64(), v.0 .0)))
}

/// The framing of an `.rrd` stream, checked as its bytes pass to the decoder: a stream header
/// (12 bytes: `RRF2`, version, options), then messages (a 16-byte header, kind and length, and
/// the payload); after an end message (kind 0) a 32-byte stream footer, then possibly another
/// stream. A message header whose kind is not one of the four is the start of a concatenated
/// stream's header (as the decoder reads it). A length beyond [`MAX_MESSAGE_BYTES`] ends the
/// stream with an error instead of reaching the decoder, which would allocate it.
pub(crate) struct FrameGuard<R> {
    inner: R,
    part: Part,
    /// The payload of the end message being read (a stream's footer, whose manifests the
    /// decoder turns into Arrow record batches): checked like a message's once complete, then
    /// dropped, so that no more than one footer is held.
    footer: Vec<u8>,
    /// Whether every footer read so far holds ([`footer_sizes_hold`]).
    footers_hold: std::rc::Rc<std::cell::Cell<bool>>,
    /// The bytes of the header being read.
    header: Vec<u8>,
    /// A refusal to report at the next read (the bytes before the refused header went first).
    refused: Option<std::io::Error>,
}

/// Where in the framing the next byte falls.
#[derive(Clone, Copy, Debug)]
enum Part {
    StreamHeader,
    MessageHeader,
    /// Payload bytes left, and whether it is an end message's.
    Payload(u64, bool),
    StreamFooter,
}

const STREAM_HEADER_BYTES: usize = 12;
const MESSAGE_HEADER_BYTES: usize = 16;
const STREAM_FOOTER_BYTES: usize = 32;

impl<R: Read> FrameGuard<R> {
    pub(crate) fn new(inner: R) -> Self {
        Self {
            inner,
            part: Part::StreamHeader,
            footer: Vec::new(),
            footers_hold: std::rc::Rc::new(std::cell::Cell::new(true)),
            header: Vec::with_capacity(MESSAGE_HEADER_BYTES),
            refused: None,
        }
    }

    /// Whether every stream footer read so far holds, as the bytes pass.
    pub(crate) fn footers_hold(&self) -> std::rc::Rc<std::cell::Cell<bool>> {
        self.footers_hold.clone()
    }

    /// Follow the framing over `all`; on a refused header, the error and how many of these
    /// bytes came before that header.
    fn follow(&mut self, all: &[u8]) -> Result<(), (usize, std::io::Error)> {
        let mut bytes = all;
        while !bytes.is_empty() {
            let want = match self.part {
                Part::Payload(left, end) => {
                    let take = (bytes.len() as u64).min(left);
                    if end {
                        self.footer.extend_from_slice(&bytes[..take as usize]);
                        if left == take {
                            if footer_sizes_hold(&self.footer).is_err() {
                                self.footers_hold.set(false);
                            }
                            self.footer = Vec::new();
                        }
                    }
                    bytes = &bytes[take as usize..];
                    self.part = match (left - take, end) {
                        (0, true) => Part::StreamFooter,
                        (0, false) => Part::MessageHeader,
                        (rest, _) => Part::Payload(rest, end),
                    };
                    continue;
                }
                Part::StreamHeader => STREAM_HEADER_BYTES,
                Part::MessageHeader => MESSAGE_HEADER_BYTES,
                Part::StreamFooter => STREAM_FOOTER_BYTES,
            };
            let take = (want - self.header.len()).min(bytes.len());
            self.header.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.header.len() == want {
                let header_len = self.header.len();
                if let Err(e) = self.header_done() {
                    let end = all.len() - bytes.len();
                    return Err((end.saturating_sub(header_len), e));
                }
            }
        }
        Ok(())
    }

    fn header_done(&mut self) -> std::io::Result<()> {
        match self.part {
            // a stream header is followed by messages, a footer by another stream (or nothing)
            Part::StreamHeader => {
                self.header.clear();
                self.part = Part::MessageHeader;
            }
            Part::StreamFooter => {
                self.header.clear();
                self.part = Part::StreamHeader;
            }
            Part::MessageHeader => {
                let word = |i: usize| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&self.header[i..i + 8]);
                    u64::from_le_bytes(b)
                };
                let (kind, len) = (word(0), word(8));
                if kind > 3 {
                    // a concatenated stream's header: its 12 bytes, and 4 of the next header
                    let rest = self.header.split_off(STREAM_HEADER_BYTES);
                    self.header = rest;
                    return Ok(());
                }
                if len > MAX_MESSAGE_BYTES {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!(
                            "a message of {len} bytes, more than the {MAX_MESSAGE_BYTES} accepted"
                        ),
                    ));
                }
                self.header.clear();
                self.part = if len == 0 && kind == 0 {
                    Part::StreamFooter
                } else if len == 0 {
                    Part::MessageHeader
                } else {
                    Part::Payload(len, kind == 0)
                };
            }
            Part::Payload(..) => {}
        }
        Ok(())
    }
}

impl<R: Read> Read for FrameGuard<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if let Some(e) = self.refused.take() {
            return Err(e);
        }
        let n = self.inner.read(buf)?;
        match self.follow(&buf[..n]) {
            Ok(()) => Ok(n),
            Err((0, e)) => Err(e),
            Err((before, e)) => {
                self.refused = Some(e);
                Ok(before)
            }
        }
    }
}

#[cfg(test)]
mod tests {

    /// The histogram's median is the sorted values' (the lower middle one for an even count)
    /// to half a bin (5e-5; a bin is 1e-4 wide; 1e-4 allowed for the bin edge's rounding),
    /// for an odd and an even count, with values at and beyond the ends; nothing
    /// counted gives none, and NaN is not counted.
    /// A checkpoint whose row names another time or step than its state holds (the review's:
    /// labelled t = 250, its state of t = 237) is refused, naming both; the true label
    /// restores.
    #[test]
    fn a_checkpoint_labelled_with_another_time_is_refused() {
        let w = crate::engine::io::shipped::default_world().unwrap();
        let bytes = state_io::to_bytes(&w);
        let info = |t: f64, step: u64| CheckpointInfo {
            index: 0,
            t,
            step,
            checksum: state_io::fnv1a(&bytes),
            bytes: bytes.len(),
            intact: true,
        };
        let found = |i: CheckpointInfo| RecordingScan {
            chosen: Some((i, bytes.clone())),
            ..RecordingScan::default()
        };
        let err = restore_chosen(found(info(w.time() + 13.0, w.steps_taken())), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("its state is of t ="), "{err}");
        let err = restore_chosen(found(info(w.time(), w.steps_taken() + 1)), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("step"), "{err}");
        let (back, _) = restore_chosen(found(info(w.time(), w.steps_taken())), None).unwrap();
        assert_eq!(back.time(), w.time());
    }

    #[test]
    fn the_share_histogram_gives_the_median_to_half_a_bin() {
        let mut h = ShareHistogram::default();
        assert_eq!(h.median(), None);
        h.add(f64::NAN);
        assert_eq!(h.median(), None);
        // a deterministic spread of values in [−0.1, 1.1]
        let mut x = 0.123_456_789_f64;
        let mut values = Vec::new();
        for n in 0..2001 {
            x = (x * 997.0 + 0.618_033_988_7).fract();
            let v = 1.2 * x - 0.1;
            values.push(v.clamp(0.0, 1.0));
            h.add(v);
            if n == 1999 || n == 2000 {
                let mut s = values.clone();
                s.sort_by(f64::total_cmp);
                let m = s.len();
                // the lower of the two middle values for an even count
                let exact = s[(m - 1) / 2];
                let got = h.median().unwrap();
                assert!((got - exact).abs() <= 1e-4, "{m}: {got} vs {exact}");
            }
        }
    }
    use super::*;
    use crate::lab::recorder::Recorder;

    /// A recording of the shipped world: its geometry and two checkpoints 0.05 time units
    /// apart; returns the file's bytes.
    fn small_recording(dir: &Path) -> Vec<u8> {
        let path = dir.join("small.rrd");
        let mut w = crate::engine::io::shipped::default_world().unwrap();
        let mut r = Recorder::create(&path).unwrap();
        r.log_static_geometry(&w);
        r.log_checkpoint(&w);
        w.step_n(50);
        r.log_checkpoint(&w);
        r.finish();
        assert_eq!(r.errors(), 0);
        std::fs::read(&path).unwrap()
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("fault-lab-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn scan_bytes(bytes: &[u8]) -> Result<RecordingScan, RecordingError> {
        scan(bytes, prefer_latest_before(None))
    }

    /// The IPC framing check against a real stream written by Arrow itself: the whole stream
    /// holds; a body cut by one byte, a metadata length claiming 2³¹ − 1 bytes and a body
    /// length raised past the end (found by its value in the flatbuffer) do not.
    #[test]
    fn ipc_framing_is_checked_against_the_bytes() {
        let (bytes, long_body) = arrow_stream_and_its_body_raised(1i64 << 62);
        assert_eq!(ipc_stream_sizes_hold(&bytes), Ok(()));
        // without the end marker (8 bytes) and one byte of the batch's body
        let cut = &bytes[..bytes.len() - 9];
        assert!(ipc_stream_sizes_hold(cut).unwrap_err().contains("body"));
        let mut long_meta = bytes.clone();
        long_meta[4..8].copy_from_slice(&i32::MAX.to_le_bytes());
        assert!(ipc_stream_sizes_hold(&long_meta)
            .unwrap_err()
            .contains("metadata"));
        assert!(ipc_stream_sizes_hold(&long_body)
            .unwrap_err()
            .contains("body"));
    }

    /// A real Arrow IPC stream (1 000 int64 values, written by Arrow itself), and the same
    /// with its batch's body length raised to `raised`: of the places the length's value
    /// appears (the buffer's length too), the one the parsed message reads as bodyLength.
    fn arrow_stream_and_its_body_raised(raised: i64) -> (Vec<u8>, Vec<u8>) {
        use rerun::external::arrow::array::{ArrayRef, Int64Array, RecordBatch};
        use rerun::external::arrow::ipc::writer::StreamWriter;
        let values: ArrayRef = std::sync::Arc::new(Int64Array::from_iter_values(0..1000));
        let batch = RecordBatch::try_from_iter([("x", values)]).unwrap();
        let mut bytes = Vec::new();
        {
            let mut w = StreamWriter::try_new(&mut bytes, &batch.schema()).unwrap();
            w.write(&batch).unwrap();
            w.finish().unwrap();
        }
        let body = 8000i64.to_le_bytes();
        let long_body = (0..bytes.len() - 8)
            .filter(|&at| bytes[at..at + 8] == body)
            .map(|at| {
                let mut b = bytes.clone();
                b[at..at + 8].copy_from_slice(&raised.to_le_bytes());
                b
            })
            .find(|b| {
                // the batch is the stream's second message; find its metadata as the check does
                let mut at = 0;
                let mut lens = Vec::new();
                while at + 8 <= b.len() && lens.len() < 2 {
                    let len = i32::from_le_bytes(b[at + 4..at + 8].try_into().unwrap()) as usize;
                    let m = rerun::external::arrow::ipc::root_as_message(&b[at + 8..at + 8 + len]);
                    let Ok(m) = m else { return false };
                    lens.push(m.bodyLength());
                    at += 8 + len + m.bodyLength().max(0) as usize;
                }
                lens.last() == Some(&raised)
            })
            .expect("the body length in the batch's metadata");
        (bytes, long_body)
    }

    /// The end of the first message (stream header, message header, payload).
    fn first_message_end(bytes: &[u8]) -> usize {
        let len = u64::from_le_bytes(bytes[20..28].try_into().unwrap()) as usize;
        STREAM_HEADER_BYTES + MESSAGE_HEADER_BYTES + len
    }

    #[test]
    fn the_guard_passes_a_real_recording_and_every_cut_of_it() {
        let dir = scratch("guard");
        let bytes = small_recording(&dir);
        let found = scan_bytes(&bytes).unwrap();
        assert!(found.finalised && found.stopped.is_none());
        assert_eq!(found.checkpoints.len(), 2);
        assert!(found.checkpoints.iter().all(|c| c.intact));
        let (info, state) = found.chosen.unwrap();
        assert_eq!(info.index, 1, "the latest checkpoint is chosen");
        assert_eq!(state_io::fnv1a(&state), info.checksum);
        // every cut: the guard never objects, and what is listed is a prefix
        for cut in (0..bytes.len()).step_by(bytes.len() / 97 + 1) {
            let mut sink = Vec::new();
            FrameGuard::new(&bytes[..cut])
                .read_to_end(&mut sink)
                .unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
            if let Ok(f) = scan_bytes(&bytes[..cut]) {
                assert!(f.checkpoints.len() <= 2 && !f.finalised || cut == bytes.len());
                for (a, b) in f.checkpoints.iter().zip(&found.checkpoints) {
                    assert_eq!(a, b);
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A frame claiming 1 TiB is refused before the decoder sees it (the decoder would
    /// allocate it and abort the process): as the first message, the bytes are no recording;
    /// after a valid one, decoding stops there.
    #[test]
    fn a_forged_frame_length_is_refused_unallocated() {
        let dir = scratch("forged-frame");
        let bytes = small_recording(&dir);
        let mut forged = bytes[..STREAM_HEADER_BYTES].to_vec();
        forged.extend_from_slice(&2u64.to_le_bytes());
        forged.extend_from_slice(&(1u64 << 40).to_le_bytes());
        forged.extend_from_slice(&[0u8; 4096]);
        let err = scan_bytes(&forged).unwrap_err().to_string();
        assert!(err.contains("more than the"), "{err}");
        let mut after = bytes[..first_message_end(&bytes)].to_vec();
        after.extend_from_slice(&forged[STREAM_HEADER_BYTES..]);
        let f = scan_bytes(&after).unwrap();
        assert!(f.stopped.is_some_and(|s| s.contains("more than the")));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A footer whose manifest's Arrow IPC stream claims a body of 4 TiB (the decoder
    /// allocates what it claims when it reads the manifests, and a failed allocation aborts
    /// the process) marks the recording not finalised and is never handed to the decoder's
    /// manifest reader; the real footer holds.
    #[test]
    fn a_forged_footer_manifest_is_refused_unallocated() {
        use re_protos::common::v1alpha1::{Compression, DataframePart};
        use re_protos::external::prost::Message;
        let dir = scratch("forged-footer");
        let bytes = small_recording(&dir);
        assert!(scan_bytes(&bytes).unwrap().finalised);
        // the end message: the first of kind 0 after the stream header
        let word = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap());
        let mut at = STREAM_HEADER_BYTES;
        while word(at) != 0 {
            at += MESSAGE_HEADER_BYTES + word(at + 8) as usize;
        }
        let len = word(at + 8) as usize;
        let payload = &bytes[at + MESSAGE_HEADER_BYTES..at + MESSAGE_HEADER_BYTES + len];
        assert!(footer_sizes_hold(payload).is_ok());
        let mut footer = re_protos::log_msg::v1alpha1::RrdFooter::decode(payload).unwrap();
        assert!(!footer.manifests.is_empty());
        let (_, ipc) = arrow_stream_and_its_body_raised(1i64 << 42);
        footer.manifests[0].data = Some(DataframePart {
            encoder_version: 1,
            uncompressed_size: ipc.len() as u64,
            payload: Some(ipc.into()),
            compression: Compression::None as i32,
        });
        let forged_footer = footer.encode_to_vec();
        assert!(footer_sizes_hold(&forged_footer).is_err());
        let mut forged = bytes[..at].to_vec();
        forged.extend_from_slice(&0u64.to_le_bytes());
        forged.extend_from_slice(&(forged_footer.len() as u64).to_le_bytes());
        forged.extend_from_slice(&forged_footer);
        forged.extend_from_slice(&bytes[at + MESSAGE_HEADER_BYTES + len..]);
        let f = scan_bytes(&forged).unwrap();
        assert!(
            !f.finalised,
            "a damaged footer counted as a finalised recording"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// An Arrow message whose declared decompressed size is 1 TiB is refused before it is
    /// decompressed (the decoder would allocate that size).
    #[test]
    fn a_forged_decompressed_size_is_refused() {
        let dir = scratch("forged-size");
        let bytes = small_recording(&dir);
        // ArrowMsg: compression = LZ4 (field 2), uncompressed_size = 2⁴⁰ (3), encoding =
        // Arrow IPC (4), payload of 4 bytes (5)
        let mut msg = vec![
            0x10, 0x02, 0x18, 0x80, 0x80, 0x80, 0x80, 0x80, 0x20, 0x20, 0x01,
        ];
        msg.extend_from_slice(&[0x2a, 4, 1, 2, 3, 4]);
        let mut forged = bytes[..first_message_end(&bytes)].to_vec();
        forged.extend_from_slice(&2u64.to_le_bytes());
        forged.extend_from_slice(&(msg.len() as u64).to_le_bytes());
        forged.extend_from_slice(&msg);
        let f = scan_bytes(&forged).unwrap();
        let why = f.stopped.unwrap_or_default();
        assert!(why.contains("decompressed"), "{why}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn latest_before_prefers_the_latest_time_then_the_last_written() {
        let info = |index, t| CheckpointInfo {
            index,
            t,
            step: 0,
            checksum: 0,
            bytes: 0,
            intact: true,
        };
        let mut pick = prefer_latest_before(Some(10.0));
        assert!(pick(&info(0, 5.0), None));
        assert!(!pick(&info(1, 12.0), Some(&info(0, 5.0))), "past `at`");
        assert!(pick(&info(2, 10.0), Some(&info(0, 5.0))), "at `at` itself");
        assert!(
            !pick(&info(3, 4.0), Some(&info(2, 10.0))),
            "earlier than the choice"
        );
        assert!(
            pick(&info(4, 10.0), Some(&info(2, 10.0))),
            "same time, written later"
        );
        let mut latest = prefer_latest_before(None);
        assert!(latest(&info(5, 1e9), Some(&info(4, 10.0))));
    }
}
