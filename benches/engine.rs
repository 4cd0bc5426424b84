//! Engine stage timings (not a test): a whole step, the force pass alone and a list rebuild,
//! with 1 and 2 threads, on the shipped state. `cargo bench --bench engine`.

use std::time::Instant;

fn main() {
    let base = fault_lab::engine::io::shipped::default_world().expect("shipped state");
    for threads in [1usize, 2] {
        {
            let mut w = base.clone();
            let mut stepper = fault_lab::engine::Stepper::new(threads);
            stepper.step_n(&mut w, 1000);
            let n = 5000;
            let t = Instant::now();
            for _ in 0..n {
                stepper.compute_forces(&mut w);
            }
            let forces = t.elapsed().as_secs_f64() / n as f64 * 1e6;
            let t = Instant::now();
            stepper.step_n(&mut w, n);
            let step = t.elapsed().as_secs_f64() / n as f64 * 1e6;
            let t = Instant::now();
            let m = 200;
            for _ in 0..m {
                w.rebuild_neighbors();
            }
            let rebuild = t.elapsed().as_secs_f64() / m as f64 * 1e6;
            // the shares' split (as the step takes it: about N/2, on a chunk of 16 grains) and
            // how far into the second share the first half's pairs reach
            let (ng, half) = (w.n_grains(), (w.n_grains() / 2) / 16 * 16);
            let nl = w.neighbors();
            let first_half = nl.pair_i.iter().filter(|&&i| (i as usize) < half).count();
            let named = nl
                .pair_i
                .iter()
                .zip(&nl.pair_j)
                .filter(|(&i, &j)| (i as usize) < half && (j as usize) >= half && (j as usize) < ng)
                .map(|(_, &j)| j)
                .collect::<std::collections::BTreeSet<_>>();
            let reach = named.last().map_or(0, |&j| j as usize + 1 - half);
            println!(
                "threads={threads}: step {step:.1} us, force pass {forces:.1} us, list rebuild {rebuild:.0} us, {} pairs ({first_half} in the first half; they name {} grains of the second share, within its first {reach} of {}), {} contacts, {:.2e} particle-steps/s",
                w.neighbors().len(),
                named.len(),
                ng - half,
                w.loads().contacts,
                w.particles().len() as f64 / step * 1e6
            );
        }
    }
}
