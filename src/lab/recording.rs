//! Reading a session recording (`.rrd`) back: its checkpoints (the full state, `.flstate`
//! bytes, logged every checkpoint interval on the `sim_time` timeline) and its scalar series.
//!
//! The file is decoded message by message with Rerun's own decoder (`re_log_encoding`), so
//! memory stays bounded by one message and the checkpoint kept, whatever the file's size. A
//! recording cut short (the writer killed mid-write) decodes up to its last complete message;
//! a checkpoint counts only if its bytes match the check sum logged with them and they restore
//! to a world at the logged time.

use crate::engine::state_io;
use crate::engine::World;
use rerun::external::re_log_encoding::Decoder;
use rerun::log::{Chunk, LogMsg};
use std::io::BufRead;
use std::path::Path;

/// Entity of the checkpoints.
pub(crate) const CHECKPOINT_ENTITY: &str = "checkpoints";
/// Field of a checkpoint holding the state bytes (a `Blob`).
pub(crate) const FIELD_STATE: &str = "state";
/// Field holding the simulated time of the state [time units] (a `Scalar`).
pub(crate) const FIELD_TIME: &str = "time";
/// Field holding the step count of the state (a `Scalar`, exact below 2⁵³).
pub(crate) const FIELD_STEP: &str = "step";
/// Field holding the FNV-1a 64 check sum of the state bytes, 16 hex digits (a `Text`).
pub(crate) const FIELD_CHECKSUM: &str = "checksum";
/// Component of the `Scalars` archetype's values.
const SCALARS_COMPONENT: &str = "Scalars:scalars";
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
    /// FNV-1a 64 of the state bytes, as logged.
    pub checksum: u64,
    /// Size of the state bytes.
    pub bytes: usize,
    /// Whether the bytes match the check sum.
    pub intact: bool,
}

/// What reading a recording found.
#[derive(Debug, Default)]
pub struct RecordingScan {
    /// Every checkpoint, in the order written.
    pub checkpoints: Vec<CheckpointInfo>,
    /// The state bytes of the checkpoint chosen (see [`scan`]).
    pub chosen: Option<(CheckpointInfo, Vec<u8>)>,
    /// Messages decoded.
    pub messages: u64,
    /// Why decoding stopped before the end of the file (a corrupt recording), if it did.
    pub stopped: Option<String>,
    /// Whether the recording ends with its footer (written when a recording is finalised; a
    /// recording cut short, or still being written, has none).
    pub finalised: bool,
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
    stopped: Option<String>,
    finalised: bool,
}

/// Decode `reader` message by message and hand every chunk of `entity` (a path such as
/// `plate/x`) to `each`. An error on the first message means the bytes are no recording; a
/// later one ends the decoding (what came before stays usable).
fn each_chunk_of<R: BufRead>(
    reader: R,
    entity: &str,
    mut each: impl FnMut(&Chunk),
) -> Result<Decoded, RecordingError> {
    let path = format!("/{}", entity.trim_start_matches('/'));
    let mut out = Decoded {
        messages: 0,
        stopped: None,
        finalised: false,
    };
    let mut messages = Decoder::<LogMsg>::decode_lazy(reader);
    for msg in messages.by_ref() {
        let msg = match msg {
            Ok(m) => m,
            Err(e) if out.messages == 0 => {
                return Err(RecordingError::NotARecording(e.to_string()))
            }
            Err(e) => {
                out.stopped = Some(e.to_string());
                break;
            }
        };
        out.messages += 1;
        let LogMsg::ArrowMsg(_, arrow) = &msg else {
            continue;
        };
        let Ok(chunk) = Chunk::from_arrow_msg(arrow) else {
            continue;
        };
        if chunk.entity_path().to_string() == path {
            each(&chunk);
        }
    }
    out.finalised = messages.rrd_manifests().is_ok_and(|m| !m.is_empty());
    Ok(out)
}

/// Read a recording from `reader`, listing its checkpoints and keeping the bytes of the
/// intact one `choose` prefers: `choose(candidate, current)` is true when the candidate
/// replaces the current choice.
pub fn scan<R: BufRead>(
    reader: R,
    mut choose: impl FnMut(&CheckpointInfo, Option<&CheckpointInfo>) -> bool,
) -> Result<RecordingScan, RecordingError> {
    let mut checkpoints = Vec::new();
    let mut chosen: Option<(CheckpointInfo, Vec<u8>)> = None;
    let decoded = each_chunk_of(reader, CHECKPOINT_ENTITY, |chunk| {
        for (info, bytes) in checkpoints_of(chunk, checkpoints.len()) {
            if info.intact && choose(&info, chosen.as_ref().map(|c| &c.0)) {
                chosen = Some((info.clone(), bytes));
            }
            checkpoints.push(info);
        }
    })?;
    Ok(RecordingScan {
        checkpoints,
        chosen,
        messages: decoded.messages,
        stopped: decoded.stopped,
        finalised: decoded.finalised,
    })
}

/// The checkpoints of one chunk of the checkpoint entity, numbered from `first`.
fn checkpoints_of(chunk: &Chunk, first: usize) -> Vec<(CheckpointInfo, Vec<u8>)> {
    let states = chunk.iter_component::<rerun::components::Blob>(FIELD_STATE.into());
    let times = chunk.iter_component::<rerun::components::Scalar>(FIELD_TIME.into());
    let steps = chunk.iter_component::<rerun::components::Scalar>(FIELD_STEP.into());
    let sums = chunk.iter_component::<rerun::components::Text>(FIELD_CHECKSUM.into());
    let mut out = Vec::new();
    for (((state, time), step), sum) in states.zip(times).zip(steps).zip(sums) {
        let (Some(state), Some(time), Some(step), Some(sum)) =
            (state.first(), time.first(), step.first(), sum.first())
        else {
            continue;
        };
        let bytes: &[u8] = state.0.as_ref();
        if bytes.len() > MAX_CHECKPOINT_BYTES {
            continue;
        }
        let Ok(checksum) = u64::from_str_radix(sum.as_str(), 16) else {
            continue;
        };
        let info = CheckpointInfo {
            index: first + out.len(),
            t: time.0 .0,
            step: step.0 .0 as u64,
            checksum,
            bytes: bytes.len(),
            intact: state_io::fnv1a(bytes) == checksum,
        };
        out.push((info, bytes.to_vec()));
    }
    out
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
    let Some((info, bytes)) = found.chosen else {
        let listed = found.checkpoints.len();
        let intact = found.checkpoints.iter().filter(|c| c.intact).count();
        let when = at.map_or(String::new(), |t| format!(" at or before t = {t}"));
        return Err(RecordingError::NoCheckpoint(format!(
            "no intact checkpoint{when} in the recording ({listed} listed, {intact} intact{})",
            found
                .stopped
                .as_ref()
                .map_or(String::new(), |s| format!("; decoding stopped: {s}"))
        )));
    };
    let world = state_io::from_bytes(&bytes)
        .map_err(|source| RecordingError::Restore { t: info.t, source })?;
    Ok((world, info))
}

/// Every value of the scalar series `entity` (e.g. `plate/x`), as (`sim_time` in
/// nanoseconds, value) in the order written.
pub fn scalar_series<R: BufRead>(
    reader: R,
    entity: &str,
) -> Result<Vec<(i64, f64)>, RecordingError> {
    let mut out = Vec::new();
    each_chunk_of(reader, entity, |chunk| {
        let times = chunk.iter_component_indices("sim_time".into(), SCALARS_COMPONENT.into());
        let values = chunk.iter_component::<rerun::components::Scalar>(SCALARS_COMPONENT.into());
        for ((t, _), v) in times.zip(values) {
            if let Some(v) = v.first() {
                out.push((t.as_i64(), v.0 .0));
            }
        }
    })?;
    Ok(out)
}
