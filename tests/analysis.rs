//! Measurements on real worlds: replicas leave the main run unchanged, the rattler rule on a
//! constructed packing, a replica spectrum's normalisation on the shipped state.

mod common;
use common::*;
use fault_lab::analysis::rattlers::{contact_counts, RattlerClassifier, RattlerRule};
use fault_lab::analysis::replicas::spectra_along;
use fault_lab::analysis::spectrum::SpectrumOptions;
use fault_lab::shipped::default_world;
use fault_lab::sim::Vec3;

fn state_bits(w: &fault_lab::World) -> Vec<u64> {
    let p = &w.particles;
    p.pos
        .iter()
        .chain(&p.vel)
        .chain(&p.omega)
        .flat_map(|v| v.iter().map(|x| x.to_bits()))
        .collect()
}

/// The main trajectory with replicas running beside it is bit-identical to the one without.
#[test]
fn replicas_leave_the_main_run_unchanged() {
    let mut with = default_world().unwrap();
    let mut without = with.clone();
    let t0 = with.time();
    let opts = SpectrumOptions {
        window: 1.0,
        ..Default::default()
    };
    let spectra = spectra_along(
        &mut with,
        &[t0 + 0.5, t0 + 1.0, t0 + 1.5],
        &opts,
        2,
        100,
        |_| {},
        |_, _| {},
    )
    .unwrap();
    without.step_n(1500);
    assert_eq!(with.step, without.step);
    assert_eq!(state_bits(&with), state_bits(&without));
    assert_eq!(spectra.len(), 3);
    for (s, t) in spectra.iter().zip([t0 + 0.5, t0 + 1.0, t0 + 1.5]) {
        assert!((s.t - t).abs() < 1e-9);
        assert_eq!(s.correlation[0], 1.0);
        // the bins up to Nyquist add up to C(0) = 1 (exact identity of the discrete transform)
        assert!((s.bin_sum - 1.0).abs() < 1e-9, "bin sum {}", s.bin_sum);
    }
}

/// A constructed packing: a row of grains pressed together (each overlaps its neighbours)
/// and one grain alone in a gap. The lone grain is a rattler, the chain's inner grains are
/// backbone; the chain's two end grains have one contact each and are rattlers by the rule.
#[test]
fn rattler_rule_on_a_constructed_packing() {
    let c = free_config();
    let mut g = Vec::new();
    for k in 0..8 {
        g.push(grain(
            Vec3::new(5.0 + 0.99 * k as f64, 2.5, 20.0),
            Vec3::zeros(),
        ));
    }
    g.push(grain(Vec3::new(16.0, 2.5, 20.0), Vec3::zeros()));
    let w = world_with(c, g, 40.0);
    let counts = contact_counts(&w, RattlerRule::default().min_overlap);
    assert_eq!(counts, vec![1, 2, 2, 2, 2, 2, 2, 1, 0]);
    let mut cls = RattlerClassifier::new(w.n_grains, RattlerRule::default());
    for _ in 0..10 {
        cls.push(&w);
    }
    let r = cls.rattlers();
    assert_eq!(
        r,
        vec![true, false, false, false, false, false, false, true, true]
    );
}
