#!/usr/bin/env python3
"""The song study's table: one row per finished task of a `sweep` folder whose protocol asks
for the song (docs/study/song.toml), with the two criteria of src/studies/sweep/song.rs as the
task computed them, and a summary per point (how many of its seeds sing / show Fig. 1).

usage: python3 scripts/song_table.py SWEEP_DIR > table.md
"""
import json, math, pathlib, sys

root = pathlib.Path(sys.argv[1])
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
points = {}
for r, s in rows:
    key = json.dumps(r["task"]["point"], sort_keys=True)
    points.setdefault(key, []).append(s)
print("\n| point | seeds done | sing | Fig. 1 |")
print("|---|---|---|---|")
for key, ss in points.items():
    p = json.loads(key)
    label = ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in p.items())
    print(f"| {label} | {len(ss)} | {sum(s['sings'] for s in ss)} | {sum(s['fig1'] for s in ss)} |")
