//! `fault-lab export-lammps`: a LAMMPS data file and input deck equivalent to a state and its
//! configuration.

use super::StartArgs;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Output directory (fault.data, in.fault-lab, and in.replica with --replica).
    #[arg(long)]
    pub out: PathBuf,
    /// Export a state with `contact.history_rescale = true` although LAMMPS'
    /// gran/hooke/history only projects the history (the deck's header says so).
    #[arg(long)]
    pub approximate_history: bool,
    /// Also write `in.replica`: run N steps, stop the drive, record grain velocities and
    /// their autocorrelation C(τ) for the replica window.
    #[arg(long)]
    pub replica: bool,
}

pub(super) fn cmd_export(a: ExportArgs) -> Result<()> {
    let w = a.start.world()?;
    let opts = crate::engine::io::lammps_export::ExportOptions {
        approximate_history: a.approximate_history,
        replica: a.replica,
    };
    crate::engine::io::lammps_export::export(&w, &a.out, &opts)?;
    eprintln!(
        "wrote {0}/fault.data and {0}/in.fault-lab{2} (t = {1}); run: cd {0} && lmp -in in.fault-lab -var steps N",
        a.out.display(),
        w.time(),
        if a.replica { " and in.replica" } else { "" }
    );
    Ok(())
}
