//! Measurements on real worlds: replicas leave the main run unchanged, the rattler rule on a
//! constructed packing, a replica spectrum's normalisation on the shipped state.

mod common;
use common::*;
use fault_lab::engine::io::shipped::default_world;
use fault_lab::engine::Vec3;
use fault_lab::measure::cores::Cores;
use fault_lab::measure::rattlers::{contact_counts, RattlerClassifier, RattlerRule};
use fault_lab::measure::replicas::spectra_along;
use fault_lab::measure::spectrum::SpectrumOptions;

fn state_bits(w: &fault_lab::World) -> Vec<u64> {
    let p = &w.particles();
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
        &Cores::new(Some(2)).unwrap(),
        100,
        |_| {},
        |_, _| {},
    )
    .unwrap();
    without.step_n(1500);
    assert_eq!(with.steps_taken(), without.steps_taken());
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
    let mut cls = RattlerClassifier::new(w.n_grains(), RattlerRule::default());
    for _ in 0..10 {
        cls.push(&w);
    }
    let r = cls.rattlers();
    assert_eq!(
        r,
        vec![true, false, false, false, false, false, false, true, true]
    );
}

/// The replica accumulates C(τ_k) as it runs; that is, bit for bit, `correlation` of the
/// velocity frames recorded by an independent copy stepped the same way, and a cancel flag
/// already set stops it within its first sampling interval, before any sample.
#[test]
fn streamed_correlation_is_the_correlation_of_recorded_frames() {
    use fault_lab::measure::spectrum::{
        correlation, grain_velocities, replica_spectrum, replica_spectrum_unless,
    };
    let w = default_world().unwrap();
    let opts = SpectrumOptions {
        window: 0.4,
        ..Default::default()
    };
    let s = replica_spectrum(&w, &opts, |_, _| {});
    let mut copy = w.clone();
    copy.set_drive_velocity(0.0);
    let every = (opts.sample_dt / copy.dt()).round() as u64;
    let mut frames = vec![grain_velocities(&copy)];
    for _ in 0..20 {
        copy.step_n(every);
        frames.push(grain_velocities(&copy));
    }
    let c = correlation(&frames);
    assert_eq!(s.correlation.len(), 21);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&s.correlation), bits(&c));
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let mut calls = 0;
    let out = replica_spectrum_unless(&w, &opts, |_, _| calls += 1, &cancel);
    assert!(out.is_none());
    assert_eq!(
        calls, 0,
        "a set cancel flag stops the replica within its first sampling interval"
    );
}

/// The slip detector on a real plate signal: the light-plate preset (M = 0.1) slides after its
/// first slip at about V with a noisy velocity that crosses V and 2V every few samples. An
/// independent notion of one episode of motion: the plate's mean velocity over ±0.5 time
/// units, (x(t+0.5) − x(t−0.5))/1, above 1.5 V. No such episode may hold two detected slips
/// (the noise must not cut one slip in two), and the main slip lies in one episode.
#[test]
fn noise_near_the_thresholds_does_not_split_a_slip() {
    use fault_lab::measure::slips::{SlipDetector, SlipThresholds};
    let mut w = fault_lab::engine::io::shipped::preset("light-plate")
        .unwrap()
        .world()
        .unwrap();
    let v_drive = w.config().drive.velocity;
    let mut det = SlipDetector::new(SlipThresholds::new(&w.config().slips, v_drive));
    let every = (0.1 / w.dt()).round() as u64;
    let (mut t, mut x, mut v) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..1000 {
        w.step_n(every);
        let (tk, xk, vk) = (w.time(), w.top().pos.x, w.top().vel.x);
        let f = w.spring_force();
        det.push(tk, xk, vk, f, f);
        t.push(tk);
        x.push(xk);
        v.push(vk);
    }
    // the same signal through SPEC's bare rule (no hold): the test has teeth only if that
    // splits an episode
    let mut bare_cfg = w.config().slips.clone();
    bare_cfg.merge_gap = 0.0;
    let mut bare = SlipDetector::new(SlipThresholds::new(&bare_cfg, v_drive));
    for k in 0..t.len() {
        bare.push(t[k], x[k], v[k], 0.0, 0.0);
    }
    // episodes of the smoothed velocity above 1.5 V, as [start, end] times
    let mut episodes: Vec<(f64, f64)> = Vec::new();
    let mut open: Option<f64> = None;
    for k in 5..t.len() - 5 {
        let fast = (x[k + 5] - x[k - 5]) / (t[k + 5] - t[k - 5]) > 1.5 * v_drive;
        match (fast, open) {
            (true, None) => open = Some(t[k]),
            (false, Some(t0)) => {
                episodes.push((t0, t[k]));
                open = None;
            }
            _ => {}
        }
    }
    if let Some(t0) = open {
        episodes.push((t0, *t.last().unwrap()));
    }
    assert!(
        episodes.len() >= 2,
        "the signal must have episodes of motion beyond the main slip: {episodes:?}"
    );
    let most_in_one_episode = |slips: &[fault_lab::measure::slips::Slip]| {
        episodes
            .iter()
            .map(|&(a, b)| {
                slips
                    .iter()
                    .filter(|s| s.t_start >= a && s.t_start <= b)
                    .count()
            })
            .max()
            .unwrap_or(0)
    };
    assert!(
        most_in_one_episode(&bare.slips) >= 2,
        "without the hold the noise splits an episode ({episodes:?})"
    );
    assert_eq!(
        most_in_one_episode(&det.slips),
        1,
        "slips {:?} in episodes {episodes:?}",
        det.slips
    );
}

/// Replicas give the same numbers whatever the number of cores they run on: the spectra
/// along a run on one core (the main run itself steps every replica, the queue filling up),
/// on two and on three are identical, bit for bit, and so are the main runs beside them.
#[test]
fn replica_spectra_do_not_depend_on_the_thread_count() {
    let opts = SpectrumOptions {
        window: 1.0,
        ..Default::default()
    };
    let run = |threads: usize| {
        let mut w = default_world().unwrap();
        let t0 = w.time();
        let s = spectra_along(
            &mut w,
            &[t0 + 0.5, t0 + 1.0, t0 + 1.5, t0 + 2.0],
            &opts,
            &Cores::new(Some(threads)).unwrap(),
            100,
            |_| {},
            |_, _| {},
        )
        .unwrap();
        (s, state_bits(&w))
    };
    let (one, w1) = run(1);
    assert_eq!(one.len(), 4);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for threads in [2, 3] {
        let (other, w) = run(threads);
        assert_eq!(w1, w, "main run with {threads} cores");
        for (a, b) in one.iter().zip(&other) {
            assert_eq!(a.t, b.t);
            assert_eq!(bits(&a.c_hat), bits(&b.c_hat));
            assert_eq!(bits(&a.correlation), bits(&b.correlation));
            assert_eq!(a.omega_star.to_bits(), b.omega_star.to_bits());
        }
    }
}
