//! The engine as a product: determinism across thread counts, save/restore bit for bit,
//! refusal of corrupt states and invalid configurations, LAMMPS import, and a physics
//! regression from the shipped prepared state.

mod common;
use common::*;
use fault_lab::engine::io::shipped::default_world;
use fault_lab::engine::io::state_io::{self, StateError};
use fault_lab::engine::state::config::Config;
use fault_lab::engine::{Stepper, World};

/// A world with its own stepper on `threads` threads (it reads as the world).
struct On {
    w: World,
    s: Stepper,
}

impl On {
    fn step_n(&mut self, n: u64) {
        self.s.step_n(&mut self.w, n);
    }
}

impl std::ops::Deref for On {
    type Target = World;
    fn deref(&self) -> &World {
        &self.w
    }
}

impl std::ops::DerefMut for On {
    fn deref_mut(&mut self) -> &mut World {
        &mut self.w
    }
}

fn on(threads: usize, w: World) -> On {
    On {
        w,
        s: Stepper::new(threads),
    }
}

/// Every bit of the dynamic state, for exact comparisons.
fn fingerprint(w: &World) -> Vec<u64> {
    let p = &w.particles();
    let mut v = Vec::new();
    for k in 0..p.len() {
        for q in [p.pos[k], p.vel[k], p.omega[k], p.force[k], p.torque[k]] {
            v.extend(q.iter().map(|x| x.to_bits()));
        }
    }
    v.extend(
        w.top()
            .pos
            .iter()
            .chain(w.top().vel.iter())
            .map(|x| x.to_bits()),
    );
    for (a, b, u) in w.neighbors().histories(p) {
        v.push(((a as u64) << 32) | b as u64);
        v.extend(u.iter().map(|x| x.to_bits()));
    }
    v.push(w.steps_taken());
    v
}

/// The same start gives a bit-identical trajectory with 1 and 2 threads (asking for 4 steps
/// on 2: the step has two shares).
/// `w` shaken hard (sin form, A = 0.2, ω = 30), so that the top plate moves and the contacts
/// change within a few thousand steps.
fn perturbed(mut w: On) -> On {
    w.perturbation_mut()
        .set(
            fault_lab::engine::state::config::PerturbationForm::Sin,
            0.2,
            30.0,
        )
        .unwrap();
    w
}

#[test]
fn trajectory_is_bit_identical_for_1_and_2_threads() {
    let start = default_world().expect("shipped state");
    let run = |threads: usize| {
        let mut w = perturbed(on(threads, start.clone()));
        w.step_n(3000);
        fingerprint(&w)
    };
    let one = run(1);
    assert_eq!(one, run(2), "2 threads differ from 1");
    assert_eq!(Stepper::new(0).threads(), 1);
    assert_eq!(Stepper::new(1000).threads(), 64);
    assert_ne!(one, fingerprint(&start), "the world must have moved");
}

/// A fault eight times the shipped one's length (8 800 grains, 8 shares) gives the same bits
/// on 1, 2, 3, 4 and 8 threads: 3 does not divide the shares evenly, 8 gives each thread one
/// share and oversubscribes this machine's cores (which changes the order in which threads
/// finish, never the arithmetic). So does a shuffled numbering of a fault four times as
/// long, in which every pass names grains of every later share.
#[test]
fn a_long_fault_is_bit_identical_on_any_thread_count() {
    use fault_lab::engine::step::shares::share_count;
    let shipped = default_world().expect("shipped state");
    let long = shipped.tiled_along_x(8).expect("eight copies");
    // the copies are the shipped state's: same height, 8× the grains, box and energy (the
    // same velocities summed 8 times: equal to rounding, 1e-12 relative)
    assert_eq!(long.n_grains(), 8 * shipped.n_grains());
    assert_eq!(long.periodic_box().lx, 8.0 * shipped.periodic_box().lx);
    // the top plate's centre of mass is the mean of 8 × 100 sphere centres rather than 100:
    // equal to rounding (1e-12 d)
    assert!((long.top().pos.z - shipped.top().pos.z).abs() < 1e-12);
    let (e8, e1) = (long.grain_kinetic_energy(), shipped.grain_kinetic_energy());
    assert!(
        (e8 / (8.0 * e1) - 1.0).abs() < 1e-12,
        "{e8} against 8 × {e1}"
    );
    assert_eq!(share_count(long.n_grains()), 8);
    let run = |start: &World, threads: usize, steps: u64| {
        let mut w = perturbed(on(threads, start.clone()));
        let builds = w.neighbors().builds;
        w.step_n(steps);
        assert!(
            w.neighbors().builds > builds,
            "the run must rebuild the list at least once"
        );
        fingerprint(&w)
    };
    let one = run(&long, 1, 700);
    assert_ne!(one, fingerprint(&long), "the world must have moved");
    for threads in [2, 3, 4, 8] {
        assert_eq!(
            one,
            run(&long, threads, 700),
            "{threads} threads differ from 1"
        );
    }
    let mut shuffled = shipped.tiled_along_x(4).expect("four copies");
    let n = shuffled.n_grains();
    assert_eq!(share_count(n), 4);
    let order: Vec<usize> = (0..n).map(|k| (k * 389 + 17) % n).collect();
    shuffled.reorder_grains(&order).expect("a permutation");
    let one = run(&shuffled, 1, 700);
    for threads in [2, 3, 4] {
        assert_eq!(
            one,
            run(&shuffled, threads, 700),
            "{threads} threads differ from 1 in a shuffled numbering"
        );
    }
}

/// Tiling refuses what it cannot make: no copies, or more than the bound.
#[test]
fn tiling_is_bounded() {
    let shipped = default_world().expect("shipped state");
    for copies in [0, World::MAX_TILES + 1] {
        let Err(e) = shipped.tiled_along_x(copies) else {
            panic!("{copies} copies must be refused");
        };
        assert!(e.to_string().contains("copies must be 1 to 100"), "{e}");
    }
    assert_eq!(shipped.tiled_along_x(1).expect("one copy").n_grains(), 1100);
}

/// The step's two shares share the grains the first half's contacts name. In a shuffled
/// numbering those reach to the last grain (the second share then has no grains it may move
/// early); in the bottom-up numbering of the shipped state to about a tenth of the second
/// share. Both give the same bits on 1 and 2 threads.
#[test]
fn shuffled_numbering_is_bit_identical_for_1_and_2_threads() {
    let mut start = default_world().expect("shipped state");
    let n = start.n_grains();
    // a fixed shuffle (multiplication by a unit modulo n)
    let order: Vec<usize> = (0..n).map(|k| (k * 389 + 17) % n).collect();
    start.reorder_grains(&order).expect("a permutation");
    let run = |threads: usize| {
        let mut w = on(threads, start.clone());
        w.step_n(1500);
        fingerprint(&w)
    };
    assert_eq!(
        run(1),
        run(2),
        "2 threads differ from 1 in a shuffled numbering"
    );
}

/// Renumbering the grains moves ids, states and contact histories with them: the forces
/// right after are the same up to the rounding of sums taken in another order, and so is
/// the motion over a short run (before rounding differences grow). Not-a-permutation is
/// refused.
#[test]
fn renumbering_grains_keeps_the_motion() {
    let mut a = default_world().expect("shipped state");
    a.step_n(200);
    let mut b = a.clone();
    let n = a.n_grains();
    let order: Vec<usize> = (0..n).rev().collect();
    b.reorder_grains(&order).expect("a permutation");
    assert!(b.reorder_grains(&[0, 0, 1]).is_err());
    let mut twice = (0..n).collect::<Vec<_>>();
    twice[1] = 0;
    assert!(
        b.reorder_grains(&twice).is_err(),
        "a repeated grain is refused"
    );
    // grain k of b is grain n-1-k of a, with its id
    let by_id = |w: &World| {
        let mut rows: Vec<(u32, usize)> = (0..n).map(|k| (w.particles().id[k], k)).collect();
        rows.sort_unstable();
        rows.into_iter().map(|(_, k)| k).collect::<Vec<_>>()
    };
    let (ka, kb) = (by_id(&a), by_id(&b));
    for (&i, &j) in ka.iter().zip(&kb) {
        assert_eq!(j, n - 1 - i, "ids travel with their grains");
    }
    assert_eq!(
        a.neighbors().histories(a.particles()),
        b.neighbors().histories(b.particles()),
        "contact histories travel with their grains (keyed by id)"
    );
    a.compute_forces();
    b.compute_forces();
    // forces of order 1 (k_m d units) summed over ~6 contacts: reordering the sums moves
    // them by a few ulps, far below 1e-12
    let max_diff = |a: &World, b: &World, f: &dyn Fn(&World, usize) -> fault_lab::engine::Vec3| {
        ka.iter()
            .zip(&kb)
            .map(|(&i, &j)| (f(a, i) - f(b, j)).norm())
            .fold(0.0, f64::max)
    };
    let (df, dt) = (
        max_diff(&a, &b, &|w, k| w.particles().force[k]),
        max_diff(&a, &b, &|w, k| w.particles().torque[k]),
    );
    assert!(
        df < 1e-12 && dt < 1e-12,
        "forces differ by {df:e}, torques by {dt:e}"
    );
    let (mut a, mut b) = (on(2, a), on(2, b));
    a.step_n(1000);
    b.step_n(1000);
    // one time unit later: rounding differences of 1e-16 grow, in this stuck packing, to
    // far below 1e-9 d (the LAMMPS cross-check agrees to 5e-9 d over five time units)
    let dx = max_diff(&a, &b, &|w, k| w.unwrapped(k));
    assert!(dx < 1e-9, "positions differ by {dx:e} d after renumbering");
    assert!((a.top().pos - b.top().pos).norm() < 1e-9);
}

/// The neighbour-list skins and the way the steps are grouped are implementation details:
/// one level with a skin of 0.25 d, two levels with skins of 0.04 d / 0.005 d (many more
/// builds and refreshes), steps one by one or in uneven runs on two threads, all give the
/// same bits — a pair missed by a list would change them.
#[test]
fn trajectory_does_not_depend_on_skin_or_step_grouping() {
    let mut start = default_world().expect("shipped state");
    start
        .perturbation_mut()
        .set(
            fault_lab::engine::state::config::PerturbationForm::Compressive,
            0.2,
            20.0,
        )
        .unwrap();
    let with_skin = |skin: f64, inner_skin: f64| {
        let mut w = start.clone();
        let mut cfg = w.config().clone();
        cfg.integration.skin = skin;
        cfg.integration.inner_skin = inner_skin;
        w.apply_config(cfg).expect("skin is a valid change");
        w
    };
    let mut a = with_skin(0.25, 0.25);
    a.step_n(2000);
    let mut b = with_skin(0.04, 0.005);
    for _ in 0..2000 {
        b.step();
    }
    assert!(
        b.neighbors().refreshes > 50,
        "the small inner skin must refresh often"
    );
    assert_eq!(a.neighbors().refreshes, 0, "one level never refreshes");
    let mut c = on(2, with_skin(0.04, 0.005));
    for n in [1u64, 7, 8, 9, 500, 1475] {
        c.step_n(n);
    }
    assert!(
        b.neighbors().builds > a.neighbors().builds + 5,
        "the small skin must rebuild more"
    );
    assert_eq!(
        fingerprint(&a),
        fingerprint(&b),
        "skin or single steps changed the result"
    );
    assert_eq!(
        fingerprint(&a),
        fingerprint(&c),
        "grouping on two threads changed the result"
    );
}

/// Save at step k, restore, continue: bit-identical to the uninterrupted run; and the
/// restored world serialises to the same bytes.
#[test]
fn save_restore_continue_is_bit_identical() {
    let mut a = default_world().expect("shipped state");
    a.perturbation_mut()
        .set(
            fault_lab::engine::state::config::PerturbationForm::Compressive,
            0.1,
            5.0,
        )
        .unwrap();
    let mut b = on(2, a.clone());
    let mut a = on(2, a);
    a.step_n(1500);
    let bytes = state_io::to_bytes(&a);
    let mut restored = on(2, state_io::from_bytes(&bytes).expect("restore"));
    assert_eq!(state_io::to_bytes(&restored), bytes);
    a.step_n(1500);
    restored.step_n(1500);
    b.step_n(3000);
    assert_eq!(fingerprint(&a), fingerprint(&b));
    assert_eq!(fingerprint(&restored), fingerprint(&b));
}

/// Corrupt, truncated, foreign or other-version files are refused with a clear error.
#[test]
fn corrupt_states_are_refused() {
    let w = default_world().expect("shipped state");
    let good = state_io::to_bytes(&w);
    // not gzip at all
    assert!(matches!(
        state_io::from_bytes(b"hello"),
        Err(StateError::NotAState(_))
    ));
    // truncated gzip
    assert!(state_io::from_bytes(&good[..good.len() / 2]).is_err());
    // a flipped bit inside the payload: gzip's CRC or our checksum catches it
    let mut raw = Vec::new();
    use std::io::Read;
    flate2::read::GzDecoder::new(&good[..])
        .read_to_end(&mut raw)
        .unwrap();
    let regzip = |raw: &[u8]| {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(raw).unwrap();
        e.finish().unwrap()
    };
    let mut flipped = raw.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let e = state_io::from_bytes(&regzip(&flipped)).unwrap_err();
    assert!(matches!(e, StateError::Checksum), "{e}");
    // another version
    let mut v2 = raw.clone();
    v2[16] = 99;
    let e = state_io::from_bytes(&regzip(&v2)).unwrap_err();
    assert!(e.to_string().contains("version 99"), "{e}");
    // bad magic
    let mut m = raw.clone();
    m[0] = b'X';
    assert!(matches!(
        state_io::from_bytes(&regzip(&m)),
        Err(StateError::NotAState(_))
    ));
    assert!(state_io::from_bytes(&good).is_ok());
}

/// Each invalid value gives an error naming its field.
#[test]
fn invalid_config_values_name_their_field() {
    let cases = [
        ("integration.dt=0.01", "integration.dt"),
        ("integration.dt=-1", "integration.dt"),
        ("integration.dt=nan", "integration.dt"),
        ("contact.kn=0", "contact.kn"),
        ("contact.kn=-5", "contact.kn"),
        ("contact.gamma_n=-1", "contact.gamma_n"),
        ("contact.gamma_n=1000", "contact.gamma_n"),
        ("contact.mu=-0.1", "contact.mu"),
        ("contact.kt=-1", "contact.kt"),
        ("system.grain_mass=0", "system.grain_mass"),
        ("system.grain_diameter=-1", "system.grain_diameter"),
        ("system.n_grains=0", "system.n_grains"),
        ("system.n_grains=100000", "system.n_grains"),
        ("system.ly=2", "system.ly"),
        ("system.polydispersity=0.9", "system.polydispersity"),
        ("drive.pressure=-1", "drive.pressure"),
        ("drive.velocity=inf", "drive.velocity"),
        ("perturbation.amplitude=0.5", "perturbation.amplitude"),
        ("perturbation.omega=-2", "perturbation.omega"),
        ("slips.end_factor=3", "slips.end_factor"),
    ];
    for (set, field) in cases {
        let mut c = Config::default();
        let err = match c.apply_override(set) {
            Err(e) => e,
            Ok(()) => c.validate().expect_err(set),
        };
        assert_eq!(err.field, field, "{set}: {err}");
        assert!(!err.message.is_empty());
    }
    // unknown keys, in a file and as an override
    let e = Config::from_toml_str("[contact]\nkn = 2000\nstiffness = 3\n").unwrap_err();
    assert!(e.to_string().contains("stiffness"), "{e}");
    let mut c = Config::default();
    let e = c.apply_override("contact.stiffness=3").unwrap_err();
    assert!(e.to_string().contains("stiffness"), "{e}");
    let e = Config::from_json_str("{\"sistem\": {}}").unwrap_err();
    assert!(e.to_string().contains("sistem"), "{e}");
    // the defaults are valid, and a good override applies
    let mut c = Config::default();
    c.validate().unwrap();
    c.apply_override("contact.mu=0.4").unwrap();
    assert_eq!(c.contact.mu, 0.4);
    c.apply_override("perturbation.form=\"sin\"").unwrap();
    assert_eq!(
        c.perturbation.form,
        fault_lab::engine::state::config::PerturbationForm::Sin
    );
}

/// The reference deck's start state imports: 1100 grains, t = 200, the deck's faces and
/// tether, and it runs.
#[test]
fn lammps_start_state_imports_and_runs() {
    let dir = anchor_dir();
    let data = std::fs::read_to_string(dir.join("shear_start.data")).expect("tests/data/lammps");
    let inc = std::fs::read_to_string(dir.join("shear_state.inc")).expect("tests/data/lammps");
    let deck = fault_lab::engine::io::lammps::DeckState::parse(&inc).unwrap();
    let (cfg, layout) =
        fault_lab::engine::io::lammps::import_data(&data, &Config::default(), Some(&deck)).unwrap();
    let mut w = World::new(cfg, layout).unwrap();
    assert_eq!(w.n_grains(), 1100);
    assert_eq!(w.particles().len(), 1300);
    assert!((w.time() - 200.0).abs() < 1e-9);
    assert!((w.bottom().face_z - deck.bottom_face_z).abs() < 1e-12);
    assert!(
        (w.top().face_z() - (deck.top_face_z0 + w.top().pos.z - deck.top_com_ref)).abs() < 1e-9
    );
    assert!((w.drive().tether_x(200.0) - deck.tether_x).abs() < 1e-12);
    let mu0 = w.mu_eff();
    assert!(mu0 > 0.2 && mu0 < 0.6, "μ_eff at the start {mu0}");
    w.step_n(500);
    assert!(w.top().pos.iter().all(|x| x.is_finite()));
    assert!((w.lz() - 10.2).abs() < 0.5, "Lz {}", w.lz());
}

/// Physics regression from the shipped state against the LAMMPS anchor's statistics
/// (`tests/data/lammps/README.md`, 2000 time units of the same model: mean μ_eff 0.358,
/// range 0.316 … 0.417, stuck 83 % of the time). The trajectories are chaotic, so these agree
/// in distribution only; the spread of runs of the same equations (fault-lab from the anchor's
/// start 0.356 / 82.3 %, the same with the sums reordered 0.359 / 80.9 %, docs/validation.md)
/// is ±0.003 in the mean and ±2 points in the stuck share. Over 2000 time units here (three
/// stick-slip cycles from another realization of the start) the bands are four times that
/// spread and more: mean μ_eff within 0.02 of 0.358, its range inside [0.29, 0.46], stuck
/// 83 ± 8 %. And the bottom plate with its back face carries the load p₀ Lx Ly = 100 within
/// 2 % on average.
#[test]
fn shipped_state_has_the_lammps_anchors_statistics() {
    let mut w = on(2, default_world().expect("shipped state"));
    let v = w.config().drive.velocity;
    let n_samples = 20_000; // every 0.1 for 2000 time units
    let (mut stuck, mut mu_min, mut mu_max, mut mu_sum, mut load) =
        (0usize, f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0);
    let mut n_load = 0usize;
    {
        for _ in 0..n_samples {
            for _ in 0..10 {
                w.step_n(10);
                load += -(w.loads().bottom_contact.z + w.loads().bottom_face);
                n_load += 1;
            }
            if w.top().vel.x.abs() < 0.1 * v {
                stuck += 1;
            }
            let mu = w.mu_eff();
            mu_sum += mu;
            mu_min = mu_min.min(mu);
            mu_max = mu_max.max(mu);
        }
    }
    let stick = stuck as f64 / n_samples as f64;
    let mu_mean = mu_sum / n_samples as f64;
    let mean_load = load / n_load as f64;
    eprintln!(
        "2000 time units: stuck {stick:.3}, mean μ_eff {mu_mean:.4} in [{mu_min:.3}, {mu_max:.3}], \
         bottom load {mean_load:.3}"
    );
    assert!((stick - 0.83).abs() < 0.08, "stuck share {stick}");
    assert!((mu_mean - 0.358).abs() < 0.02, "mean μ_eff {mu_mean}");
    assert!(
        mu_min > 0.29 && mu_max < 0.46,
        "μ_eff in [{mu_min}, {mu_max}]"
    );
    assert!((mean_load - 100.0).abs() < 2.0, "bottom load {mean_load}");
}

/// Save and restore of a configuration far from the defaults (Hertzian law, μ = 0.3,
/// polydispersity 0.1, M = 2, γ_t = 0, a slip hold of 1, a sin perturbation on): the restored
/// world has the same configuration, writes the same bytes, and continues bit-identically.
#[test]
fn save_restore_of_a_non_default_configuration_continues_bit_identically() {
    let mut c = Config::default();
    c.system.n_grains = 48;
    c.system.lx = 4.0;
    c.system.ly = 4.0;
    c.system.plate_spheres = 16;
    c.system.polydispersity = 0.1;
    c.system.top_plate_mass = Some(2.0);
    c.contact.law = fault_lab::engine::state::config::ContactModel::Hertz;
    c.contact.mu = 0.3;
    c.contact.gamma_t = 0.0;
    c.slips.merge_gap = 1.0;
    c.preparation.drag_time = 4.0;
    c.preparation.settle_time = 3.0;
    c.preparation.preshear_time = 3.0;
    let mut a = fault_lab::engine::state::prepare::prepare(&c, 1, |_, _, _| {}).expect("prepare");
    a.perturbation_mut()
        .set(
            fault_lab::engine::state::config::PerturbationForm::Sin,
            0.05,
            3.0,
        )
        .unwrap();
    a.step_n(700);
    let b = a.clone();
    let bytes = state_io::to_bytes(&a);
    let restored = state_io::from_bytes(&bytes).expect("restore");
    assert_eq!(restored.config(), a.config());
    assert_ne!(restored.config(), &Config::default());
    assert_eq!(state_io::to_bytes(&restored), bytes);
    let (mut restored, mut b) = (on(2, restored), on(2, b));
    restored.step_n(1500);
    b.step_n(1500);
    assert_eq!(fingerprint(&restored), fingerprint(&b));
    assert!(restored.particles().radius[..48]
        .windows(2)
        .any(|r| r[0] != r[1]));
}

/// A stepper holds no state of a world: one stepper taking turns between two worlds of the
/// same size but different grains (monodisperse and polydisperse, so different masses and
/// kick factors) gives each the same bits as a stepper of its own, on one thread and two.
#[test]
fn one_stepper_steps_two_worlds_as_their_own_would() {
    let small = |polydispersity: f64| {
        let mut c = Config::default();
        c.system.n_grains = 48;
        c.system.lx = 4.0;
        c.system.ly = 4.0;
        c.system.plate_spheres = 16;
        c.system.polydispersity = polydispersity;
        c.preparation.drag_time = 4.0;
        c.preparation.settle_time = 3.0;
        c.preparation.preshear_time = 3.0;
        fault_lab::engine::state::prepare::prepare(&c, 1, |_, _, _| {}).expect("prepare")
    };
    let (a0, b0) = (small(0.0), small(0.1));
    assert_ne!(a0.particles().mass[..48], b0.particles().mass[..48]);
    for threads in [1, 2] {
        let (mut a, mut b) = (a0.clone(), b0.clone());
        let mut shared = Stepper::new(threads);
        for _ in 0..5 {
            shared.step_n(&mut a, 100);
            shared.step_n(&mut b, 100);
        }
        let (mut a_own, mut b_own) = (a0.clone(), b0.clone());
        Stepper::new(threads).step_n(&mut a_own, 500);
        Stepper::new(threads).step_n(&mut b_own, 500);
        assert_eq!(fingerprint(&a), fingerprint(&a_own), "{threads} threads");
        assert_eq!(fingerprint(&b), fingerprint(&b_own), "{threads} threads");
        assert_ne!(
            fingerprint(&a),
            fingerprint(&a0),
            "the world must have moved"
        );
    }
}
