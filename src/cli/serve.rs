//! `fault-lab serve` (and the binary without a subcommand): the lab, its worker, recorder and
//! web server.

use super::{step_threads, StartArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to bind. Loopback by default; anything wider (e.g. 0.0.0.0) must be asked for.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: Option<String>,
    /// Port (0 picks a free one); the environment's FAULT_LAB_PORT when given, else 8080.
    #[arg(long, env = "FAULT_LAB_PORT", default_value_t = 8080)]
    pub port: u16,
    #[command(flatten)]
    pub start: StartArgs,
    /// Record the session to this Rerun file (.rrd); finalised on Ctrl-C.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Also stream the recording live to a running Rerun viewer at this gRPC address
    /// (default: the viewer's own, rerun+http://127.0.0.1:9876/proxy); alone, without --record,
    /// the viewer is the only place it goes.
    #[arg(long, num_args = 0..=1, default_missing_value = rerun::DEFAULT_CONNECT_URL)]
    pub rerun_connect: Option<String>,
    /// Simulated time between two checkpoints (full states) in the recording [time units].
    #[arg(long, default_value_t = crate::lab::recorder::DEFAULT_CHECKPOINT_EVERY)]
    pub checkpoint_every: f64,
    /// Start running at once (default: paused).
    #[arg(long)]
    pub running: bool,
    /// Threads stepping the live world, 1 to 64, a world using at most its shares (default 1:
    /// on 2 cores the second is better spent on the web server, replicas and the browser;
    /// see docs/performance.md).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Directory of the UI files (default: the source tree's `static/`).
    #[arg(long)]
    pub static_dir: Option<PathBuf>,
    /// Token the API requires (at least 16 letters, digits or '-'). Off loopback one is
    /// generated when none is given; the printed address carries it to the browser.
    #[arg(long)]
    pub token: Option<String>,
    /// A further host name the lab answers to (repeatable), e.g. the machine's name on a
    /// classroom network; the loopback names and --host are always accepted.
    #[arg(long = "allow-host")]
    pub allow_hosts: Vec<String>,
}

pub(super) fn cmd_serve(a: ServeArgs) -> Result<()> {
    let (world, origin) = a.start.world_with_origin()?;
    let recorder = if a.record.is_some() || a.rerun_connect.is_some() {
        let mut r = crate::lab::recorder::Recorder::open(&crate::lab::recorder::RecordTargets {
            file: a.record.clone(),
            connect: a.rerun_connect.clone(),
            checkpoint_every: a.checkpoint_every,
        })?;
        let command_line: Vec<String> = std::env::args().collect();
        r.log_session(&world, &origin, &command_line.join(" "));
        r.log_omega_ring(&match a.start.measured_ring() {
            Some(m) => format!(
                "ω_ring = {:.4} rad/time, the preset's measured ring (fault-lab ringdown); a knock in the session measures its own",
                m.omega
            ),
            None => "none yet: a knock in the session measures it".to_string(),
        });
        Some(r)
    } else {
        None
    };
    let static_dir = a
        .static_dir
        .clone()
        .unwrap_or_else(crate::lab::server::default_static_dir);
    if !static_dir.join("index.html").is_file() {
        bail!(
            "no UI at {} (index.html missing); pass --static-dir",
            static_dir.display()
        );
    }
    let (handle, join) = crate::lab::worker::spawn(
        world,
        crate::lab::worker::WorkerOptions {
            threads: step_threads(Some(a.threads))?,
            start_running: a.running,
            recorder,
            preset: a.start.preset_name(),
        },
    )?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let served = rt.block_on(crate::lab::server::serve(
        handle,
        join,
        crate::lab::server::ServeOptions {
            host: a.host.unwrap_or_else(|| "127.0.0.1".into()),
            port: a.port,
            static_dir,
            token: a.token,
            allow_hosts: a.allow_hosts,
        },
    ));
    // a worker that did not stop in time is left behind, not waited for
    rt.shutdown_timeout(Duration::from_secs(1));
    served
}
