#!/usr/bin/env python3
"""The oscillations study's figures around each task's measured ω_ring beside those around
Eq. (1)'s ω_AF, recomputed from the Eq. (2) replica spectra each task keeps (`spectra.csv`) by
the definitions of src/measure/spectral_figures.rs (ω* skips bin 0; bands ±0.1π, edges
inclusive; around ω_AF each replica's own, from `replicas.csv`), and checked against what the task itself computed (`result.json`: `spectra.eq2`
around ω_AF, `song` around ω_ring). A folder of docs/study/study-ring.toml.

With `--against docs/study/oscillations/summary.csv`, each task's run is also held against the
earlier study's same task (the same configuration and seed, the same protocol up to the end of
the run): its slips, μ_eff, Lz and Eq. (2)'s figures around ω_AF must agree to the summary's six
decimals, or the table says where they do not.

usage: python3 scripts/ring_reeval.py SWEEP_DIR [--csv OUT.csv] [--against SUMMARY.csv] > table.md
"""
import csv, json, math, pathlib, statistics, sys

BAND = 0.1 * math.pi
EPS = 1e-12
pi = math.pi


def figures(omega, c, centre):
    """Σ Ĉ within the band, the largest bin outside it (bin 0 excluded), ω* near the centre."""
    near = sum(cj for w, cj in zip(omega, c) if abs(w - centre) <= BAND + EPS)
    off = max((cj for j, (w, cj) in enumerate(zip(omega, c)) if j >= 1 and abs(w - centre) > BAND + EPS), default=float("nan"))
    j_star = max(range(1, len(c)), key=lambda j: c[j]) if len(c) > 1 else None
    star = omega[j_star] if j_star is not None else float("nan")
    return near, off, abs(star - centre) <= BAND + EPS, star


def med(xs):
    xs = [x for x in xs if isinstance(x, float) and math.isfinite(x)]
    return statistics.median(xs) if xs else float("nan")


def num(x, fmt):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


root = pathlib.Path(sys.argv[1])
out_csv = sys.argv[sys.argv.index("--csv") + 1] if "--csv" in sys.argv else None
against = {}
if "--against" in sys.argv:
    with open(sys.argv[sys.argv.index("--against") + 1]) as fh:
        against = {int(r["task"]): r for r in csv.DictReader(fh)}
# the earlier study's columns and where the same figure is in a task's result
SAME = [
    ("slips_per_1000", lambda r: r["slips_per_1000"]),
    ("slip_duration_median", lambda r: r["slip_duration_median"]),
    ("mean_mu", lambda r: r["mean_mu"]),
    ("mean_lz", lambda r: r["mean_lz"]),
    ("replicas", lambda r: r["spectra"]["eq2"]["replicas"]),
    ("near_af", lambda r: r["spectra"]["eq2"]["near_af"]),
    ("off_af_max", lambda r: r["spectra"]["eq2"]["off_af_max"]),
    ("star_near_af_fraction", lambda r: r["spectra"]["eq2"]["star_near_af_fraction"]),
    ("backbone_near_af", lambda r: r["spectra"]["backbone"]["near_af"]),
]
differ = []
compared = 0
rows = []
mismatches = []
for f in sorted(root.glob("tasks/*/result.json"), key=lambda p: json.loads(p.read_text())["task"]["index"]):
    r = json.loads(f.read_text())
    ring, song = r.get("ring"), r.get("song")
    if not ring or not song:
        continue
    w_ring, w_af = ring["omega"], r["omega_af"]
    spectra = {}
    kept = (f.parent / "spectra.csv").exists()
    if kept:
        with open(f.parent / "spectra.csv") as fh:
            for line in csv.DictReader(fh):
                spectra.setdefault(float(line["t"]), ([], []))
                spectra[float(line["t"])][0].append(float(line["omega"]))
                spectra[float(line["t"])][1].append(float(line["c_hat"]))
    # around ω_AF each replica's own (Eq. (1) at its Lz, as the task used it), around ω_ring
    # the task's one
    own_af = {}
    if (f.parent / "replicas.csv").exists():
        with open(f.parent / "replicas.csv") as fh:
            for line in csv.DictReader(fh):
                if line["variant"] == "eq2":
                    own_af[float(line["t"])] = float(line["omega_af"])
    at_af = [figures(o, c, own_af.get(t, w_af)) for t, (o, c) in spectra.items()]
    at_ring = [figures(o, c, w_ring) for o, c in spectra.values()] if w_ring and math.isfinite(w_ring) else []
    n = len(spectra) if kept else r["spectra"]["eq2"]["replicas"]
    row = {
        "task": r["task"]["index"],
        "point": ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in r["task"]["point"].items()) or "SPEC",
        "seed": r["task"]["seed"],
        "replicas": n,
        "omega_af_over_pi": w_af / pi,
        "omega_ring_over_pi": w_ring / pi if w_ring else float("nan"),
        "omega_ring_se_over_pi": ring["omega_se"] / pi if ring["omega_se"] is not None else float("nan"),
        "gamma_ring": ring["gamma"] if ring["gamma"] is not None else float("nan"),
        "rings_found": f"{ring['rings_found']}/{ring['states']}",
        "star_near_af": sum(a[2] for a in at_af) / n if n and kept else r["spectra"]["eq2"]["star_near_af_fraction"],
        "star_near_ring": sum(a[2] for a in at_ring) / n if at_ring else song["star_near_ring_fraction"],
        "near_af": med([a[0] for a in at_af]) if kept else r["spectra"]["eq2"]["near_af"],
        "near_ring": med([a[0] for a in at_ring]) if kept else float("nan"),
        "off_af_max": med([a[1] for a in at_af]) if kept else r["spectra"]["eq2"]["off_af_max"],
        "off_ring_max": med([a[1] for a in at_ring]) if kept else song["off_ring_max_median"],
        "omega_star_over_pi": med([a[3] / pi for a in at_af]) if kept else float("nan"),
        "slip_duration_median": r["slip_duration_median"] if r["slip_duration_median"] is not None else float("nan"),
    }
    # the recomputation against the task's own figures: the same replicas, the same definitions
    eq2 = r["spectra"].get("eq2", {})
    checks = [
        ("star_near_af", row["star_near_af"], eq2.get("star_near_af_fraction")),
        ("near_af", row["near_af"], eq2.get("near_af")),
        ("off_af_max", row["off_af_max"], eq2.get("off_af_max")),
        ("star_near_ring", row["star_near_ring"], song.get("star_near_ring_fraction")),
        ("off_ring_max", row["off_ring_max"], song.get("off_ring_max_median")),
    ]
    # a task kept without its spectra (docs/study/ring-tasks) has only its own figures
    for name, mine, theirs in (checks if kept else []):
        if theirs is None and not math.isfinite(mine):
            continue
        # spectra.csv keeps 7 significant digits (and ω six decimals): agreement to 1e-5 relative
        if theirs is None or abs(mine - theirs) > 1e-5 * max(1.0, abs(theirs)):
            mismatches.append(f"task {row['task']}: {name} recomputed {mine} against the task's {theirs}")
    old = against.get(row["task"])
    if old is not None:
        compared += 1
        for col, get in SAME:
            mine, theirs = get(r), old.get(col, "")
            if theirs in ("", None) and mine is None:
                continue
            try:
                a, b = float(mine), float(theirs)
            except (TypeError, ValueError):
                differ.append(f"task {row['task']}: {col} {mine} against {theirs}")
                continue
            # the summary writes six decimals
            if not (math.isnan(a) and math.isnan(b)) and abs(a - b) > 1e-6 * max(1.0, abs(b)) + 5e-7:
                differ.append(f"task {row['task']}: {col} {a} against the earlier study's {b}")
    if kept and eq2.get("replicas") is not None and eq2["replicas"] != n:
        mismatches.append(f"task {row['task']}: {n} spectra against {eq2['replicas']} replicas")
    # the earlier study's criterion (docs/study/report.md), at each centre
    slip_ok = math.isfinite(row["slip_duration_median"]) and row["slip_duration_median"] <= 5.0
    row["regime_af"] = row["star_near_af"] >= 0.5 and row["off_af_max"] < 0.01 and slip_ok
    row["regime_ring"] = row["star_near_ring"] >= 0.5 and row["off_ring_max"] < 0.01 and slip_ok
    rows.append(row)

total = len(json.loads((root / "tasks.json").read_text())) if (root / "tasks.json").exists() else None
print(f"{len(rows)} tasks finished" + (f" of {total}" if total else "") + ".\n")
print("| task | point | seed | ω_AF/π | ω_ring/π | Γ | rings | replicas | ω*/π (median) | ω* near ω_AF | ω* near ω_ring | Σ Ĉ near ω_AF | Σ Ĉ near ω_ring | off-band max (ω_AF) | off-band max (ω_ring) | regime at ω_AF | at ω_ring |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for r in rows:
    print(
        f"| {r['task']} | {r['point']} | {r['seed']} | {r['omega_af_over_pi']:.3f} | {num(r['omega_ring_over_pi'], '.3f')} ± {num(r['omega_ring_se_over_pi'], '.3f')} "
        f"| {num(r['gamma_ring'], '.3f')} | {r['rings_found']} | {r['replicas']} | {num(r['omega_star_over_pi'], '.3f')} "
        f"| {num(r['star_near_af'], '.2f')} | {num(r['star_near_ring'], '.2f')} | {num(r['near_af'], '.4f')} | {num(r['near_ring'], '.4f')} "
        f"| {num(r['off_af_max'], '.3f')} | {num(r['off_ring_max'], '.3f')} | {'**yes**' if r['regime_af'] else 'no'} | {'**yes**' if r['regime_ring'] else 'no'} |"
    )
# per point: the seeds' means
points = {}
for r in rows:
    points.setdefault(r["point"], []).append(r)
def mean(xs):
    xs = [x for x in xs if isinstance(x, (int, float)) and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else float("nan")
print("\n| point | seeds | ω_ring/π | ω_ring/ω_AF | ω* near ω_AF | ω* near ω_ring | Σ Ĉ near ω_AF | Σ Ĉ near ω_ring | regime at ω_AF | at ω_ring |")
print("|---|---|---|---|---|---|---|---|---|---|")
for name, rs in points.items():
    print(
        f"| {name} | {len(rs)} | {num(mean([r['omega_ring_over_pi'] for r in rs]), '.3f')} "
        f"| {num(mean([r['omega_ring_over_pi'] / r['omega_af_over_pi'] for r in rs]), '.2f')} "
        f"| {num(mean([r['star_near_af'] for r in rs]), '.2f')} | {num(mean([r['star_near_ring'] for r in rs]), '.2f')} "
        f"| {num(mean([r['near_af'] for r in rs]), '.4f')} | {num(mean([r['near_ring'] for r in rs]), '.4f')} "
        f"| {sum(r['regime_af'] for r in rs)} of {len(rs)} | {sum(r['regime_ring'] for r in rs)} of {len(rs)} |"
    )
if out_csv:
    with open(out_csv, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()) if rows else ["task"])
        w.writeheader()
        w.writerows(rows)
print()
if mismatches:
    print(f"**{len(mismatches)} recomputed figures differ from the tasks' own:**\n")
    for m in mismatches:
        print(f"- {m}")
    sys.exit(1)
print(f"Every recomputed figure equals the task's own (tolerance 1e-5 relative; {len(rows)} tasks).")
if against:
    print()
    if differ:
        print(f"**{len(differ)} figures of {compared} tasks differ from the earlier study's:**\n")
        for d in differ:
            print(f"- {d}")
    else:
        print(f"The runs are the earlier study's: for all {compared} tasks compared, {', '.join(c for c, _ in SAME)} equal its summary to its six decimals.")
