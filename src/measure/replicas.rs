//! Replica spectra along a run: the main world advances; at each chosen time an exact copy
//! (contact histories included) is queued on the [`Cores`], where a free core runs it with the
//! drive stopped and yields its spectrum. The main run never waits for a replica (a full
//! queue makes it run that replica itself), and its trajectory is the same bit for bit with or
//! without replicas (they only ever see copies); each replica's numbers are the same whatever
//! the number of cores.

use super::cores::Cores;
use super::spectrum::{replica_spectrum, Spectrum, SpectrumOptions};
use crate::engine::{Stepper, World};
use std::cell::RefCell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Advance `world` through `times` (ascending, ≥ its current time) on the calling thread, one
/// thread stepping, start a replica at each and return the spectra in the order of `times`.
/// `between(world)` is called after every `sample_steps` steps of the main run (for plate
/// samples, angles, …); `progress(done, total)` counts finished replicas.
pub fn spectra_along(
    world: &mut World,
    times: &[f64],
    opts: &SpectrumOptions,
    cores: &Cores,
    sample_steps: u64,
    between: impl FnMut(&World),
    progress: impl FnMut(usize, usize),
) -> anyhow::Result<Vec<Spectrum>> {
    let o = *opts;
    replicas_along(
        world,
        times,
        cores,
        sample_steps,
        between,
        progress,
        move |copy| replica_spectrum(copy, &o, |_, _| {}),
    )
}

/// [`spectra_along`] with any measurement of the copies: `replica(copy)` runs on a free core
/// for the copy made at each of `times`; the results in the order of `times`.
pub(crate) fn replicas_along<T: Send>(
    world: &mut World,
    times: &[f64],
    cores: &Cores,
    sample_steps: u64,
    mut between: impl FnMut(&World),
    progress: impl FnMut(usize, usize),
    replica: impl Fn(&World) -> T + Sync,
) -> anyhow::Result<Vec<T>> {
    let dt = world.dt();
    let total = times.len();
    let slots: Vec<Mutex<Option<T>>> = (0..total).map(|_| Mutex::new(None)).collect();
    let finished = AtomicUsize::new(0);
    let progress = RefCell::new((progress, 0usize));
    let report = || {
        let d = finished.load(Ordering::Acquire);
        let mut p = progress.borrow_mut();
        if d != p.1 {
            p.1 = d;
            (p.0)(d, total);
        }
    };
    let (slots_ref, finished_ref, replica_ref) = (&slots, &finished, &replica);
    let outcome = cores.run(
        |queue| {
            let mut stepper = Stepper::new(1);
            for (k, &t) in times.iter().enumerate() {
                let target = (t / dt).round() as u64;
                while world.step < target {
                    let n = (target - world.step).min(sample_steps.max(1));
                    stepper.step_n(world, n);
                    between(world);
                    report();
                }
                let copy = world.clone();
                queue.push_or_run(move || {
                    let s = replica_ref(&copy);
                    *slots_ref[k].lock().unwrap_or_else(|p| p.into_inner()) = Some(s);
                    finished_ref.fetch_add(1, Ordering::AcqRel);
                });
            }
        },
        report,
    );
    let why = outcome.panics.first().cloned().unwrap_or_default();
    slots
        .into_iter()
        .enumerate()
        .map(|(j, s)| {
            s.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .ok_or_else(|| anyhow::anyhow!("replica {j} did not finish: {why}"))
        })
        .collect()
}
