#!/usr/bin/env python3
"""The resonance study's table: for each point of a finished `sweep` folder whose protocol
asks for a ring-down (docs/study/resonance.toml), mean ± standard error over its seeds of the
measured ω_ring and Γ, beside Eq. (1)'s ω_AF at the states' Lz and half of it (a column free
at the top), and the scaling test ω_ring·Lz/sqrt(k_n).

usage: python3 scripts/resonance_table.py SWEEP_DIR > table.md
"""
import json, math, pathlib, statistics, sys

def mean_se(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    if not xs:
        return float("nan"), float("nan")
    m = statistics.fmean(xs)
    se = statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else float("nan")
    return m, se

root = pathlib.Path(sys.argv[1])
points = {}
for f in sorted(root.glob("tasks/*/result.json")):
    r = json.loads(f.read_text())
    ring = r.get("ring")
    if not ring:
        continue
    key = json.dumps(r["task"]["point"], sort_keys=True)
    points.setdefault(key, []).append((r, ring))

pi = math.pi
print("| point | seeds | N | Lz [d] | ω_ring/π (measured) | Γ | Q | ω_AF/π (Eq. 1) | ω_AF/2 /π | ω_ring/ω_AF | ω_ring·Lz/√k_n |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for key, rows in points.items():
    point = json.loads(key)
    label = ", ".join(f"{k} = {v}" for k, v in point.items()) or "SPEC's defaults"
    kn = point.get("contact.kn", 2000.0)
    w, wse = mean_se([g["omega"] for _, g in rows])
    gm, gse = mean_se([g["gamma"] for _, g in rows])
    lz, _ = mean_se([g["lz"] for _, g in rows])
    af, _ = mean_se([g["omega_af"] for _, g in rows])
    n = rows[0][0]["n_grains"]
    q = w / (2 * gm) if gm and gm > 0 else float("inf")
    print(
        f"| {label} | {len(rows)} | {n} | {lz:.2f} | {w/pi:.4f} ± {wse/pi:.4f} | {gm:.4f} ± {gse:.4f} | {q:.1f} "
        f"| {af/pi:.4f} | {af/2/pi:.4f} | {w/af:.3f} | {w*lz/math.sqrt(kn):.4f} |"
    )
