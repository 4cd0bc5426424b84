//! The studies, headless: a run of a world for a duration (`run`), the paper's reproduction
//! (`reproduce`), parameter studies and resonance scans (`sweep`), triggering on twin copies (`trigger`), the song along the
//! stick-slip cycle (`cycle`), and the figures they draw (`figures`, `acoustics`).
//!
//! May use: the engine and the measurements; plotters, indicatif. Names nothing of the lab
//! (worker, server, recorder) or the command line.

pub mod acoustics;
pub mod cycle;
pub mod figures;
pub mod reproduce;
pub mod run;
pub mod sweep;
pub mod trigger;

/// CPU seconds this process has used (user and system, from `/proc/self/stat` in the kernel's
/// clock ticks of 1/100 s), or none where that cannot be read: a cost measured in CPU time is
/// the same on a busy machine as on an idle one.
pub(crate) fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // the fields after the command (which may hold spaces, within parentheses)
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((utime + stime) / 100.0)
}
