#!/usr/bin/env python3
"""The song study's table: one row per finished task of a `sweep` folder whose protocol asks
for the song (docs/study/song.toml), with the two criteria of src/studies/sweep/song.rs as the
task computed them, and a summary per point (how many of its seeds sing / show Fig. 1).

usage: python3 scripts/song_table.py SWEEP_DIR [--earlier ROWS.md] > table.md

--earlier ROWS.md: a markdown file holding this table's rows of tasks measured before their
result.json was kept (docs/study/song.md's first table); the per-point summary counts them
too (a task with a result.json is counted from it).
"""
import json, math, pathlib, sys

root = pathlib.Path(sys.argv[1])
earlier = pathlib.Path(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[2] == "--earlier" else None
pi = math.pi
rows = []
for f in sorted(root.glob("tasks/*/result.json")):
    r = json.loads(f.read_text())
    s = r.get("song")
    if not s:
        continue
    rows.append((r, s))

def num(x, fmt):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)

total = len(json.loads((root / "tasks.json").read_text())) if (root / "tasks.json").exists() else None
print(f"{len(rows)} tasks finished" + (f" of {total}" if total else "") + ".\n")
print("| task | M | γ_n | γ_t | seed | slips | longest slip | ω_ring/π | stick windows | song share (median) | song amplitude [load] | floor [load] | divergence [1/time] | sings | replicas | ω* near ω_ring | off-ring max | Fig. 1 |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for r, s in rows:
    p = r["task"]["point"]
    print(
        f"| {r['task']['index']} | {p.get('system.top_plate_mass')} | {p.get('contact.gamma_n')} | {p.get('contact.gamma_t')} "
        f"| {r['task']['seed']} | {r['slips']} | {num(r.get('slip_duration_max'), '.2f')} "
        f"| {num(s['omega_ring'] / pi if s['omega_ring'] is not None else None, '.3f')} | {s['stick_windows']} of {s['windows']} "
        f"| {num(s['share_median'], '.2f')} | {num(s['amplitude_median'], '.2e')} | {num(s.get('floor_amplitude'), '.1e')} "
        f"| {num(s.get('divergence_rate'), '.2f')} | {'**yes**' if s['sings'] else 'no'} | {s['replicas']} "
        f"| {num(s['star_near_ring_fraction'], '.2f')} | {num(s['off_ring_max_median'], '.3f')} | {'**yes**' if s['fig1'] else 'no'} |"
    )
# per point: (M, γ_n, γ_t) -> [(seed, share, sings, fig1)]
points = {}
kept = set()
for r, s in rows:
    p = r["task"]["point"]
    key = (p["system.top_plate_mass"], p["contact.gamma_n"], p["contact.gamma_t"])
    points.setdefault(key, []).append((r["task"]["seed"], s["share_median"], s["sings"], s["fig1"]))
    kept.add(r["task"]["index"])
if earlier:
    for line in earlier.read_text().splitlines():
        c = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(c) != 18 or not c[0].isdigit() or int(c[0]) in kept:
            continue
        key = (float(c[1]), float(c[2]), float(c[3]))
        points.setdefault(key, []).append((int(c[4]), float(c[9]), "yes" in c[13], "yes" in c[17]))
        kept.add(int(c[0]))
print("\n| M | γ_n | γ_t | seeds done | song share (median) per seed | sing | Fig. 1 |")
print("|---|---|---|---|---|---|---|")
for key in sorted(points):
    ss = sorted(points[key])
    shares = ", ".join(num(x[1], ".2f") for x in ss)
    print(f"| {key[0]} | {key[1]} | {key[2]} | {len(ss)} | {shares} | {sum(x[2] for x in ss)} | {sum(x[3] for x in ss)} |")
