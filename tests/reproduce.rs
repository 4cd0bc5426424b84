//! `fault-lab reproduce --quick` end to end, as a user runs it (about a minute on two cores):
//! a run killed once its main phase is written resumes from it; a second run reuses every
//! cached phase and writes the same report; and the report's numbers are recomputed here from
//! the CSVs it wrote (slips, spectra, grain windows, the grain map, P(θ), σ), formatted as the
//! report does, and found in it.

mod common;

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_fault-lab")
}

/// A CSV as a header and rows of fields (a field in double quotes may hold commas).
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let split = |line: &str| -> Vec<String> {
        let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        for ch in line.chars() {
            match ch {
                '"' => quoted = !quoted,
                ',' if !quoted => out.push(std::mem::take(&mut cur)),
                c => cur.push(c),
            }
        }
        out.push(cur);
        out
    };
    let mut lines = text.lines();
    let header = split(lines.next().unwrap());
    (header, lines.map(split).collect())
}

/// Column `name` of a CSV as numbers.
fn column(t: &(Vec<String>, Vec<Vec<String>>), name: &str) -> Vec<f64> {
    let k =
        t.0.iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"));
    t.1.iter().map(|r| r[k].parse().unwrap()).collect()
}

fn text_column(t: &(Vec<String>, Vec<Vec<String>>), name: &str) -> Vec<String> {
    let k = t.0.iter().position(|h| h == name).unwrap();
    t.1.iter().map(|r| r[k].clone()).collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The report without its wall-time line (which differs from run to run).
fn report_body(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("report.md"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("Protocol:"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn run_reproduce(dir: &Path) -> (bool, String, f64) {
    let t0 = Instant::now();
    let out = Command::new(bin())
        .args(["reproduce", "--quick", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
        t0.elapsed().as_secs_f64(),
    )
}

#[test]
fn quick_reproduction_resumes_reuses_and_reports_what_its_csvs_say() {
    let dir = std::env::temp_dir().join(format!("fault-lab-repro-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // 1. killed as soon as the main phase is on disk
    let mut child = common::child::Group::spawn(
        Command::new(bin())
            .args(["reproduce", "--quick", "--out"])
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    )
    .unwrap();
    let main_json = dir.join("data/main.json");
    let t0 = Instant::now();
    while !main_json.is_file() {
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no main phase after 10 min"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    child.end_and_check();
    assert!(!dir.join("report.md").is_file(), "killed before the report");
    // 2. resumed: the main phase is reused, the rest computed
    let (ok, err, resumed_s) = run_reproduce(&dir);
    assert!(ok, "{err}");
    assert!(err.contains("main run: reusing"), "{err}");
    let first = report_body(&dir);
    // 3. again: every cached phase reused, the same report
    let (ok, err, cached_s) = run_reproduce(&dir);
    assert!(ok, "{err}");
    assert!(err.contains("main run: reusing"), "{err}");
    assert!(err.contains("P(θ): reusing"), "{err}");
    assert_eq!(
        report_body(&dir),
        first,
        "a rerun on the caches changes the report"
    );
    eprintln!("resumed run {resumed_s:.1} s, fully cached run {cached_s:.1} s");
    // 3b. the windows and outputs on one thread give the same files as on every core: a copy
    // with the main phase cached and the windows' cache removed, redone with --threads 1
    let one = dir.with_extension("one-thread");
    let _ = std::fs::remove_dir_all(&one);
    std::fs::create_dir_all(one.join("data")).unwrap();
    std::fs::create_dir_all(one.join("checkpoints")).unwrap();
    let main_text = std::fs::read_to_string(dir.join("data/main.json")).unwrap();
    std::fs::write(one.join("data/main.json"), &main_text).unwrap();
    for e in std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .flatten()
    {
        std::fs::copy(e.path(), one.join("checkpoints").join(e.file_name())).unwrap();
    }
    // the cache names its checkpoints by path: point them at the copies
    let moved = main_text.replace(
        &dir.join("checkpoints").display().to_string(),
        &one.join("checkpoints").display().to_string(),
    );
    std::fs::write(one.join("data/main.json"), moved).unwrap();
    let out = Command::new(bin())
        .args(["reproduce", "--quick", "--threads", "1", "--out"])
        .arg(&one)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("main run: reusing"), "{err}");
    assert!(
        !err.contains("P(θ): reusing"),
        "the windows must be redone: {err}"
    );
    assert_eq!(report_body(&one), first, "one thread changes the report");
    for f in [
        "p_theta.csv",
        "grains_far.csv",
        "grains_near.csv",
        "trajectories_far.csv",
        "trajectories_near.csv",
        "grain_omega_map.csv",
        "spectrum.csv",
    ] {
        assert_eq!(
            std::fs::read(one.join("data").join(f)).unwrap(),
            std::fs::read(dir.join("data").join(f)).unwrap(),
            "{f} differs with one thread"
        );
    }
    let _ = std::fs::remove_dir_all(&one);

    // 4. the numbers of the report, recomputed from the CSVs
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let has = |s: &str| assert!(report.contains(s), "report lacks {s:?}\n{report}");
    let data = dir.join("data");
    let slips = csv(&data.join("slips.csv"));
    let (ts0, ts1, sdx, sdmu) = (
        column(&slips, "t_start"),
        column(&slips, "t_end"),
        column(&slips, "dx"),
        column(&slips, "d_mu"),
    );
    let class = text_column(&slips, "class");
    let failures = class.iter().filter(|c| *c == "failure").count();
    has(&format!(
        "Slips detected: {} ({failures} failures, {} micro-slips)",
        ts0.len(),
        ts0.len() - failures
    ));
    for k in 0..ts0.len() {
        has(&format!(
            "- {}: t = {:.1} … {:.1}: Δx = {:.2} d, Δμ = {:.4}",
            class[k], ts0[k], ts1[k], sdx[k], sdmu[k]
        ));
    }
    // the target: the first failure starting more than 50 after the start (t = 200), else
    // the end of the run
    let target = (0..ts0.len()).find(|&k| class[k] == "failure" && ts0[k] > 250.0);
    // the time the report aims at: the target failure's start, else the run's end, as it
    // says (the quick run's 650 time units hold the start-up failure and at most one more)
    let said: f64 = report
        .split("Target failure: t_s = ")
        .nth(1)
        .and_then(|r| {
            r.split(['.', ' '])
                .take(2)
                .collect::<Vec<_>>()
                .join(".")
                .parse()
                .ok()
        })
        .expect("the report names its target");
    let (t_s, t_end) = match target {
        Some(k) => {
            has(&format!("Target failure: t_s = {:.1}.", ts0[k]));
            (ts0[k], ts1[k])
        }
        None => {
            has("(no failure after the start-up relaxation: end of run used)");
            (said, said)
        }
    };
    assert!((said - t_s).abs() < 0.051, "{said} against {t_s}");
    let in_slip = |t: f64| (0..ts0.len()).any(|k| t >= ts0[k] - 1.0 && t <= ts1[k] + 1.0);

    // spectra: stick replicas are those away from every slip by more than 1 time unit
    let summary = csv(&data.join("spectra_summary.csv"));
    let (st, star, bsum, waf) = (
        column(&summary, "t"),
        column(&summary, "omega_star"),
        column(&summary, "bin_sum"),
        column(&summary, "omega_af"),
    );
    let stick: Vec<usize> = (0..st.len()).filter(|&k| !in_slip(st[k])).collect();
    let mut stars: Vec<f64> = stick.iter().map(|&k| star[k] / PI).collect();
    stars.sort_by(f64::total_cmp);
    let in_band = stick
        .iter()
        // the CSV holds ω* to 1e-6; a bin centre on a band edge must count as the program
        // counted it
        .filter(|&&k| star[k] >= 1.3 * PI - 1e-5 && star[k] <= 1.5 * PI + 1e-5)
        .count();
    let waf_mean = mean(&waf);
    has(&format!(
        "median ω* of {} stick replicas = {:.2}π; ω_AF (Eq. 1, measured Lz) = {:.3}π; {} of {} replicas",
        stick.len(),
        stars[stars.len() / 2],
        waf_mean / PI,
        in_band,
        stick.len()
    ));
    let stick_sum: Vec<f64> = stick.iter().map(|&k| bsum[k]).collect();
    has(&format!("mean bin sum = {:.4}", mean(&stick_sum)));
    // the binned spectra, by replica time
    let spec = csv(&data.join("spectrum.csv"));
    let (sp_t, sp_w, sp_c) = (
        column(&spec, "t"),
        column(&spec, "omega"),
        column(&spec, "c_hat"),
    );
    let mut by_t: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for k in 0..sp_t.len() {
        by_t.entry(format!("{:.3}", sp_t[k]))
            .or_default()
            .push((sp_w[k], sp_c[k]));
    }
    let bins_of = |t: f64| &by_t[&format!("{t:.3}")];
    let at = |t: f64, w: f64| {
        let b = bins_of(t);
        let dw = b[1].0;
        b.get((w / dw).round() as usize).map_or(0.0, |x| x.1)
    };
    let max_off = stick
        .iter()
        .map(|&k| {
            let b = bins_of(st[k]);
            let js = (star[k] / b[1].0).round() as i64;
            b.iter()
                .enumerate()
                .filter(|(j, _)| (*j as i64 - js).abs() > 1 && *j > 0)
                .map(|(_, x)| x.1)
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    has(&format!(
        "largest off-peak bin (beyond ±1 bin of ω*) over stick replicas = {max_off:.3}"
    ));
    let near: Vec<f64> = st
        .iter()
        .copied()
        .filter(|&t| t < t_s && t >= t_s - 20.0)
        .collect();
    let far: Vec<f64> = st
        .iter()
        .copied()
        .filter(|&t| t < t_s - 40.0 && !in_slip(t))
        .collect();
    let mean_at = |ts: &[f64], w: f64| mean(&ts.iter().map(|&t| at(t, w)).collect::<Vec<_>>());
    has(&format!(
        "mean Ĉ(1.4π) at t_s − 20 … t_s: {:.4} ({} replicas); far from the slip: {:.4} ({} replicas); mean Ĉ(ω_AF) {:.4} vs {:.4}",
        mean_at(&near, 1.4 * PI),
        near.len(),
        mean_at(&far, 1.4 * PI),
        far.len(),
        mean_at(&near, waf_mean),
        mean_at(&far, waf_mean)
    ));

    // the fault's own resonance (spec-default's shipped ω_ring): the stick replicas whose ω*
    // is within 0.1π of it, counted from the CSV
    let ring = 3.365827824396187;
    let at_ring = stick
        .iter()
        .filter(|&&k| (star[k] - ring).abs() <= 0.1 * PI + 1e-5)
        .count();
    has(&format!(
        "{at_ring} of {} stick replicas have ω* within 0.1π of ω_ring",
        stick.len()
    ));
    // the seismogram: every 0.01 through the main run; its song share is the median over
    // the spectrogram's windows clear of slips (the windows' own slip marks checked against
    // slips.csv)
    let seis = csv(&data.join("seismogram.csv"));
    let seis_t = column(&seis, "t");
    assert!(seis_t.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-6));
    let sg = csv(&data.join("spectrogram.csv"));
    let (sg_t, sg_share, sg_slip) = (
        column(&sg, "t"),
        column(&sg, "song_share_around_omega_ring"),
        column(&sg, "overlaps_slip"),
    );
    let mut quiet: Vec<f64> = Vec::new();
    for k in 0..sg_t.len() {
        let across = (0..ts0.len()).any(|j| ts0[j] <= sg_t[k] + 5.0 && ts1[j] >= sg_t[k] - 5.0);
        assert_eq!(sg_slip[k] == 1.0, across, "window at {}", sg_t[k]);
        if !across && sg_share[k].is_finite() {
            quiet.push(sg_share[k]);
        }
    }
    quiet.sort_by(f64::total_cmp);
    let n = quiet.len();
    assert!(n > 0, "no stick window in the seismogram");
    let median = if n % 2 == 1 {
        quiet[n / 2]
    } else {
        0.5 * (quiet[n / 2 - 1] + quiet[n / 2])
    };
    has(&format!(
        "in stick windows of 10 around the measured ω_ring: {median:.3}"
    ));

    // grain windows: classes, energies, D²_min, ellipse axes
    let window = |name: &str| {
        let g = csv(&data.join(name));
        let class = text_column(&g, "class");
        // an empty field is a grain without a value (D²_min of a grain without neighbours)
        let of = |col: &str, want: &str| -> Vec<f64> {
            text_column(&g, col)
                .into_iter()
                .zip(&class)
                .filter(|(v, c)| c.as_str() == want && !v.is_empty())
                .map(|(v, _)| v.parse().unwrap())
                .collect()
        };
        let frac =
            class.iter().filter(|c| c.as_str() == "rattler").count() as f64 / class.len() as f64;
        (
            frac,
            mean(&of("kinetic_energy", "backbone")),
            mean(&of("kinetic_energy", "rattler")),
            mean(&of("d2min", "backbone")),
            mean(&of("d2min", "rattler")),
            mean(&of("angle_to_z_deg", "backbone")),
        )
    };
    let (f_frac, f_kb, f_kr, f_db, f_dr, f_ang) = window("grains_far.csv");
    let (n_frac, _, _, _, _, n_ang) = window("grains_near.csv");
    has(&format!(
        "{:.1} % far from the slip, {:.1} % near it",
        100.0 * f_frac,
        100.0 * n_frac
    ));
    has(&format!(
        "ratio {:.1} (backbone {:.2e}, rattlers {:.2e} per grain)",
        f_kr / f_kb,
        f_kb,
        f_kr
    ));
    has(&format!(
        "mean D²_min over the window: rattlers {f_dr:.2e}, backbone {f_db:.2e}"
    ));
    has(&format!(
        "mean angle of the backbone's major axes with z: {f_ang:.1}° at t_s − 20, {n_ang:.1}° at t_s − 5"
    ));

    // P(θ): the first and last sampled times, unperturbed and perturbed
    let pt = csv(&data.join("p_theta.csv"));
    let (dts, pert, means, sig) = (
        column(&pt, "dt_to_slip"),
        text_column(&pt, "perturbed"),
        column(&pt, "mean_deg"),
        column(&pt, "sigma_deg2"),
    );
    let hist = text_column(&pt, "p_theta_5deg_bins");
    let row = |dt: f64, p: &str| {
        (0..dts.len())
            .find(|&k| dts[k] == dt && pert[k] == p)
            .unwrap_or_else(|| panic!("no P(θ) row at t_s − {dt} perturbed = {p}"))
    };
    let (dt_far, dt_near) = (dts[0], *dts.last().unwrap());
    let (uf, pf, un, pn) = (
        row(dt_far, "false"),
        row(dt_far, "true"),
        row(dt_near, "false"),
        row(dt_near, "true"),
    );
    let h: Vec<f64> = hist[uf]
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let peak_bin = (0..h.len()).fold(0, |b, k| if h[k] > h[b] { k } else { b });
    has(&format!(
        "P(θ) peak at {:.1}° (t_s − {dt_far:.0}), mean θ = {:.1}°",
        (peak_bin as f64 + 0.5) * 5.0,
        means[uf]
    ));
    has(&format!(
        "mean θ {:.1}° → {:.1}°, σ {:.0} → {:.0} deg² (t_s − {dt_far:.0} → t_s − {dt_near:.0})",
        means[uf], means[un], sig[uf], sig[un]
    ));
    has(&format!(
        "Δ⟨θ⟩ = {:+.1}° at t_s − {dt_far:.0}, {:+.1}° at t_s − {dt_near:.0}",
        means[pf] - means[uf],
        means[pn] - means[un]
    ));

    // the grain × ω map: each backbone grain's peak bin (bin 0 left out), their median
    let map = csv(&data.join("grain_omega_map.csv"));
    let (grain, w_pi, power) = (
        column(&map, "grain"),
        column(&map, "omega_over_pi"),
        column(&map, "power"),
    );
    let class = text_column(&map, "class");
    let mut best: BTreeMap<i64, (f64, f64, bool)> = BTreeMap::new(); // grain → (power, ω/π, backbone)
    let mut first_bin = std::collections::BTreeSet::new();
    for k in 0..grain.len() {
        let g = grain[k] as i64;
        if first_bin.insert(g) {
            continue; // bin 0 of this grain
        }
        let e = best
            .entry(g)
            .or_insert((f64::MIN, 0.0, class[k] == "backbone"));
        if power[k] > e.0 {
            *e = (power[k], w_pi[k], e.2);
        }
    }
    let mut peaks: Vec<f64> = best.values().filter(|e| e.2).map(|e| e.1).collect();
    peaks.sort_by(f64::total_cmp);
    has(&format!(
        "median peak of the backbone grains' x spectra = {:.2}π",
        peaks[peaks.len() / 2]
    ));

    // σ(t) in three windows around the target slip
    let sg = csv(&data.join("sigma.csv"));
    let (sg_t, sg_s) = (column(&sg, "t"), column(&sg, "sigma_deg2"));
    let window_mean = |a: f64, b: f64| {
        mean(
            &(0..sg_t.len())
                .filter(|&k| sg_t[k] >= a && sg_t[k] < b)
                .map(|k| sg_s[k])
                .collect::<Vec<_>>(),
        )
    };
    has(&format!(
        "mean σ: {:.0} deg² in [t_s − 60, t_s − 20], {:.0} in [t_s − 10, t_s], {:.0} in the 20 after the slip",
        window_mean(t_s - 60.0, t_s - 20.0),
        window_mean(t_s - 10.0, t_s),
        window_mean(t_end, t_end + 20.0)
    ));
    let _ = std::fs::remove_dir_all(&dir);
}
