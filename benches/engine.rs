//! Engine stage timings (not a test): a whole step, the force pass alone and a list rebuild,
//! with 1 and 2 threads, on the shipped state. `cargo bench --bench engine`.

use std::time::Instant;

fn main() {
    let base = fault_lab::shipped::default_world().expect("shipped state");
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut w = base.clone();
            w.step_n(1000);
            let n = 5000;
            let t = Instant::now();
            for _ in 0..n {
                w.compute_forces();
            }
            let forces = t.elapsed().as_secs_f64() / n as f64 * 1e6;
            let t = Instant::now();
            w.step_n(n);
            let step = t.elapsed().as_secs_f64() / n as f64 * 1e6;
            let t = Instant::now();
            let m = 200;
            for _ in 0..m {
                let (top, ng) = (w.top.pos, w.n_grains);
                w.neighbors.rebuild(&w.particles, &w.bx, ng, top);
            }
            let rebuild = t.elapsed().as_secs_f64() / m as f64 * 1e6;
            let half = (w.n_grains / 2) as u32;
            let first_half = w.neighbors.pair_i.iter().filter(|&&i| i < half).count();
            println!(
                "threads={threads}: step {step:.1} us, force pass {forces:.1} us, list rebuild {rebuild:.0} us, {} pairs ({first_half} in the first half), {} contacts, {:.2e} particle-steps/s",
                w.neighbors.len(),
                w.loads.contacts,
                w.particles.len() as f64 / step * 1e6
            );
        });
    }
}
