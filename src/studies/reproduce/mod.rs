//! `fault-lab reproduce`: the paper's protocol from the shipped state, end to end, with data,
//! PNG figures and `report.md` (each statement of the paper beside the measured number).
//!
//! Phases, each writing its results before the next starts (a rerun skips finished phases, and
//! later phases restart from checkpoints of the main run, so an interruption loses little):
//! 1. `main`: the stick-slip run with plate samples, σ(t) of the backbone, checkpoints, and
//!    replica spectra along it (replicas on every core beside it; the main run never waits).
//! 2. `windows`, every window an independent task on the cores: grain-level windows far from
//!    (t_s − 20) and near (t_s − 5) the first slip after the start-up relaxation:
//!    trajectories, ellipses, rattlers, D²_min; a longer stick window for the grain × ω map;
//!    P(θ) at several times before the slip, unperturbed and with the compressive
//!    perturbation at ω_AF and 5 % switched on 10 time units earlier (cached as `angles`).
//! 3. the outputs: data files, figures (drawn side by side) and the report.

use crate::engine::io::shipped::MeasuredRing;
use crate::engine::state::config::PerturbationForm;
use crate::engine::{io::state_io, World};
use crate::measure::angles::AngleStats;
use crate::measure::cores::Cores;
use crate::measure::csv::write_spectra_csv;
use crate::measure::d2min::{d2min, DEFAULT_CUTOFF};
use crate::measure::plate::PlateSample;
use crate::measure::probe::{Probe, ProbeOptions};
use crate::measure::rattlers::RattlerRule;
use crate::measure::replicas::spectra_along;
use crate::measure::slips::Slip;
use crate::measure::spectrum::{Spectrum, SpectrumOptions};
use crate::measure::window::{record_window, WindowRecord};
use crate::studies::figures::{heat_map, line_panels, LinePanel, Series};
use crate::studies::run::progress_bar;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod figures;
mod phases;
mod protocol;
mod report;

use figures::*;
use phases::*;
pub use protocol::Protocol;
use report::*;

/// Run the protocol into `out`, its worlds stepping on `cores` (the results do not depend on
/// how many).
pub fn reproduce(
    out: &Path,
    quick: bool,
    start: &crate::engine::World,
    ring: Option<MeasuredRing>,
    cores: &Cores,
) -> Result<PathBuf> {
    let proto = if quick {
        Protocol::quick()
    } else {
        Protocol::full()
    };
    std::fs::create_dir_all(out.join("checkpoints"))?;
    std::fs::create_dir_all(out.join("data"))?;
    std::fs::create_dir_all(out.join("figures"))?;
    let clock = Instant::now();
    let start = start.clone();
    let main = phase_main(out, &start, &proto, cores)?;
    let t0 = start.time();
    let target = main
        .slips
        .iter()
        .find(|s| s.is_failure() && s.t_start > t0 + 50.0)
        .copied();
    let t_s = target
        .map(|s| s.t_start)
        .unwrap_or(t0 + proto.duration - 10.0);
    eprintln!(
        "target slip at t_s = {t_s:.1} ({})",
        if target.is_some() {
            "detected"
        } else {
            "none detected: end of run"
        }
    );
    let windows = phase_windows(out, &main, (t0, t_s), &proto, cores)?;
    let findings = Findings {
        proto: &proto,
        main: &main,
        target,
        t_s,
        far: &windows.far,
        near: &windows.near,
        map: &windows.map,
        angles: &windows.angles,
        ring,
        load: start.pressure() * start.bx.lx * start.bx.ly,
        wall: clock.elapsed().as_secs_f64(),
    };
    let report = write_outputs(out, &findings, cores)?;
    Ok(report)
}
