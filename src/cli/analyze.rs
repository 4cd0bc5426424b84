//! `fault-lab analyze`: grain-level measurements on a recorded window (classes,
//! trajectories, ellipses, position spectra, P(θ), σ, D²_min).

use super::{positive_time, PerturbArgs, StartArgs};
use anyhow::Result;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum AnalyzeCommand {
    /// Record a window and write classes, trajectories, ellipses, position spectra, P(θ), σ, D²_min.
    Window(WindowArgs),
}

#[derive(Debug, Args)]
pub struct WindowArgs {
    #[command(flatten)]
    pub start: StartArgs,
    /// Run this long before the window starts [time units].
    #[arg(long, default_value_t = 0.0)]
    pub skip: f64,
    /// Window length [time units].
    #[arg(long, default_value_t = 4.0)]
    pub duration: f64,
    /// Sampling interval [time units].
    #[arg(long, default_value_t = 0.01)]
    pub every: f64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

/// Most frames a window records.
const MAX_FRAMES: f64 = 100_000.0;

pub(super) fn cmd_window(a: WindowArgs) -> Result<()> {
    use crate::measure::rattlers::RattlerRule;
    use std::fmt::Write as _;
    positive_time("--duration", a.duration)?;
    positive_time("--every", a.every)?;
    positive_time("--skip", a.skip.max(f64::MIN_POSITIVE))?;
    // every frame keeps the grains' positions and velocities (about 50 kB for 1 100 grains)
    let frames = a.duration / a.every;
    if frames > MAX_FRAMES {
        anyhow::bail!(
            "--duration / --every = {frames:.0} frames, more than {MAX_FRAMES:.0} (about 5 GB)"
        );
    }
    let mut world = a.start.world()?;
    a.perturb.apply(&mut world, &a.start)?;
    world.step_n((a.skip / world.dt()).round() as u64);
    std::fs::create_dir_all(&a.out)?;
    let rec = crate::measure::window::record_window(&mut world, a.duration, a.every, |_, _| {});
    let ratt = rec.rattlers(RattlerRule::default());
    let ke = rec.mean_kinetic();
    let mc = rec.mean_contacts();
    let bx = world.bx;
    let d2 = crate::measure::d2min::d2min(
        &rec.pos[0],
        &rec.pos[rec.pos.len() - 1],
        &bx,
        crate::measure::d2min::DEFAULT_CUTOFF,
    );
    let mut g = String::from(
        "grain,class,mean_contacts,kinetic_energy,axis1,axis2,axis3,angle_to_z_deg,d2min\n",
    );
    for i in 0..rec.n_grains() {
        let e = rec.ellipse(i);
        let _ = writeln!(
            g,
            "{i},{},{:.3},{:.4e},{:.4e},{:.4e},{:.4e},{:.2},{}",
            if ratt[i] { "rattler" } else { "backbone" },
            mc[i],
            ke[i],
            e.axes[0],
            e.axes[1],
            e.axes[2],
            e.angle_to_z_deg,
            d2[i].map_or(String::new(), |v| format!("{v:.4e}"))
        );
    }
    std::fs::write(a.out.join("grains.csv"), g)?;
    let mut tr = String::from("grain,t,dx,dy,dz\n");
    for i in 0..rec.n_grains() {
        for (f, d) in rec.relative_trajectory(i).iter().enumerate() {
            let _ = writeln!(
                tr,
                "{i},{:.3},{:.5e},{:.5e},{:.5e}",
                rec.t[f], d.x, d.y, d.z
            );
        }
    }
    std::fs::write(a.out.join("trajectories.csv"), tr)?;
    let (omega, rows) = rec.position_spectra(0);
    let mut mp = String::from("grain,omega,omega_over_pi,power\n");
    for (i, r) in rows.iter().enumerate() {
        for (k, v) in r.iter().enumerate() {
            let _ = writeln!(
                mp,
                "{i},{:.5},{:.5},{:.5e}",
                omega[k],
                omega[k] / std::f64::consts::PI,
                v
            );
        }
    }
    std::fs::write(a.out.join("position_spectra.csv"), mp)?;
    let mut an = String::from("t,mean_deg,sigma_deg2,std_dev_deg,p_theta_5deg_bins\n");
    for f in 0..rec.t.len() {
        let s = rec.angles_at(f, &ratt, 18);
        let _ = writeln!(
            an,
            "{:.3},{:.3},{:.3},{:.3},\"{}\"",
            rec.t[f],
            s.mean,
            s.sigma,
            s.std_dev,
            s.p_theta_field()
        );
    }
    std::fs::write(a.out.join("angles.csv"), an)?;
    let nr = ratt.iter().filter(|r| **r).count();
    let mean_ke = |want: bool| {
        let v: Vec<f64> = (0..ke.len())
            .filter(|&i| ratt[i] == want)
            .map(|i| ke[i])
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let summary = serde_json::json!({
        "t_start": rec.t[0], "t_end": rec.t[rec.t.len() - 1], "frames": rec.t.len(),
        "rattler_rule": RattlerRule::default(),
        "rattler_fraction": nr as f64 / ratt.len().max(1) as f64,
        "backbone_kinetic_energy": mean_ke(false), "rattler_kinetic_energy": mean_ke(true),
    });
    std::fs::write(
        a.out.join("classes.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
