//! The state in and out of the program: the versioned binary state files (`state_io`), LAMMPS
//! data files and decks in (`lammps`) and out (`lammps_export`), and the prepared states that
//! ship inside the binary with the presets built on them (`shipped`).
//!
//! May use: the engine's `state` and `step`; std, serde, flate2.

pub mod lammps;
pub mod lammps_export;
pub mod shipped;
pub mod state_io;

/// Largest text file the program reads (a configuration, a study, a LAMMPS deck's state)
/// [bytes]: a device or a huge file is refused, not read until memory runs out.
pub(crate) const MAX_TEXT_FILE: u64 = 16 << 20;

/// A UTF-8 text file of at most [`MAX_TEXT_FILE`] bytes (errors name the path; callers say
/// what the file was to be).
pub(crate) fn read_text_capped(path: &std::path::Path) -> anyhow::Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(MAX_TEXT_FILE + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if bytes.len() as u64 > MAX_TEXT_FILE {
        anyhow::bail!(
            "{} is larger than {} MB: not a file this program reads",
            path.display(),
            MAX_TEXT_FILE >> 20
        );
    }
    String::from_utf8(bytes).map_err(|_| anyhow::anyhow!("{} is not UTF-8 text", path.display()))
}
