//! Replica spectra along a run: the main world advances; at each chosen time an exact copy
//! (contact histories included) is handed to a separate thread pool, where it runs with the
//! drive stopped and yields its spectrum. The main trajectory is the same bit for bit with or
//! without replicas (they only ever see copies).

use super::spectrum::{replica_spectrum, Spectrum, SpectrumOptions};
use crate::engine::World;

/// Advance `world` through `times` (ascending, ≥ its current time), start a replica at each
/// and return the spectra in the order of `times`. `between(world)` is called after every
/// `sample_steps` steps of the main run (for plate samples, angles, …); `progress(done, total)`
/// counts finished replicas. `replica_threads` sizes the replicas' pool.
pub fn spectra_along(
    world: &mut World,
    times: &[f64],
    opts: &SpectrumOptions,
    replica_threads: usize,
    sample_steps: u64,
    mut between: impl FnMut(&World),
    mut progress: impl FnMut(usize, usize),
) -> anyhow::Result<Vec<Spectrum>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(replica_threads.max(1))
        .thread_name(|k| format!("replica-{k}"))
        .build()?;
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Spectrum)>();
    let dt = world.dt();
    let mut out: Vec<Option<Spectrum>> = vec![None; times.len()];
    let mut done = 0;
    for (k, &t) in times.iter().enumerate() {
        let target = (t / dt).round() as u64;
        while world.step < target {
            let n = (target - world.step).min(sample_steps.max(1));
            world.step_n(n);
            between(world);
            while let Ok((j, s)) = rx.try_recv() {
                out[j] = Some(s);
                done += 1;
                progress(done, times.len());
            }
        }
        let copy = world.clone();
        let tx = tx.clone();
        let o = *opts;
        pool.spawn(move || {
            let s = replica_spectrum(&copy, &o, |_, _| {});
            let _ = tx.send((k, s));
        });
    }
    drop(tx);
    for (j, s) in rx {
        out[j] = Some(s);
        done += 1;
        progress(done, times.len());
    }
    out.into_iter()
        .enumerate()
        .map(|(j, s)| s.ok_or_else(|| anyhow::anyhow!("replica {j} did not finish")))
        .collect()
}
