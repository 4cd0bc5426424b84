#!/usr/bin/env python3
"""Summarise one `fault-lab cycle` output folder (cycle.json, replicas.csv) as markdown: the
slips, each figure's bins on both sides of them, and a paired test of "does it rise before
slips" for Eq. (2)'s three correlations.

usage: python3 scripts/cycle_table.py CYCLE_DIR > summary.md

The bins are those `fault-lab cycle` computed (mean ± standard error over slips, 2 time units
wide; src/measure/acoustics/cycle.rs). The paired test is computed here from replicas.csv with
the same assignment of a sample to a slip as `conditioned` (before slip k: between slip k − 1's
end and slip k's start): for every slip with replicas in both −40 … −10 and −10 … 0 of its start,
the mean of each part, then the mean ± standard error over those slips of near − deep, its
median, how many slips rose, and the two-sided sign test's p (the per-slip differences are
heavy-tailed: a few slips can carry the mean).
"""
import csv, json, math, pathlib, statistics, sys

root = pathlib.Path(sys.argv[1])
r = json.loads((root / "cycle.json").read_text())
slips = r["slips"]
pi = math.pi


def fmt(x, f=".3g"):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, f)


o = r["options"]
print(f"- run t = {r['t_start']:.0f} … {r['t_end']:.0f}, replicas every {o['replica_every']}"
      f" (window {o['window']}), ω_ring = {o['omega_ring'] / pi:.3f}π, Γ = {fmt(o.get('gamma_ring'))},"
      f" Eq. (1)'s ω_AF = {r['omega_af'] / pi:.3f}π; wall {r['wall_s']:.0f} s")
durs = [s["duration"] for s in slips]
gaps = [b["t_start"] - a["t_end"] for a, b in zip(slips, slips[1:])]
print(f"- {len(slips)} slips: durations median {fmt(statistics.median(durs)) if durs else '–'}"
      f" (range {fmt(min(durs)) if durs else '–'} – {fmt(max(durs)) if durs else '–'}),"
      f" stick between them median {fmt(statistics.median(gaps)) if gaps else '–'}"
      f" (range {fmt(min(gaps)) if gaps else '–'} – {fmt(max(gaps)) if gaps else '–'});"
      f" {sum(g >= 40 for g in gaps)} slips preceded by ≥ 40 time units of stick")
print(f"- song share: deep stick {fmt(r['song_share_deep_stick'])}, near slips {fmt(r['song_share_near_slip'])};"
      f" song amplitude decay after slips {fmt(r['song_amplitude_decay_after'])}/time;"
      f" grains' energy at ω_ring: decay {fmt(r['band_energy_decay_after'])}/time, near/deep {fmt(r['band_energy_rise'])};"
      f" rise near/deep: Eq. (2) {fmt(r['eq2_rise'])}, fluctuation {fmt(r['fluctuation_rise'])}, z {fmt(r['z_only_rise'])}")
print()
print("| figure | deep stick −40 … −10: mean of bins (range) | near −10 … 0 (range) | slips per bin before | after: +1 | +1 … +19 (range) | slips per bin after |")
print("|---|---|---|---|---|---|---|")
def part(bins, lo, hi):
    return [b["mean"] for b in bins if lo < b["centre"] < hi and b["mean"] is not None]


def mean_of(v):
    return fmt(sum(v) / len(v)) if v else "–"


def span(v):
    return f"{fmt(min(v))} – {fmt(max(v))}" if v else "–"


for f in r["figures"]:
    deep = part(f["before"], -40, -10)
    near = part(f["before"], -10, 0)
    aft = [b["mean"] for b in f["after"] if b["mean"] is not None]
    nb = [b["slips"] for b in f["before"]]
    na = [b["slips"] for b in f["after"]]
    first = f["after"][0]["mean"] if f["after"] else None
    print(f"| {f['figure']} | {mean_of(deep)} ({span(deep)}) | {mean_of(near)} ({span(near)}) | {min(nb)}–{max(nb)}"
          f" | {fmt(first)} | {span(aft)} | {min(na)}–{max(na)} |")
print()

keys = ("eq2", "fluctuation", "z_only")
with open(root / "replicas.csv") as fh:
    replicas = [(float(row["t"]), {k: float(row[k]) for k in keys}) for row in csv.DictReader(fh)]
print("Paired over slips (replicas.csv): near (−10 … 0) minus deep stick (−40 … −10) of each slip's own replicas.\n")
print("| correlation | slips with both | deep mean | near mean | near − deep (mean ± se) | in se | median | slips up | sign test p |")
print("|---|---|---|---|---|---|---|---|---|")
for key in keys:
    per = []
    for k, s in enumerate(slips):
        lo_t = slips[k - 1]["t_end"] if k > 0 else -math.inf
        d, n = [], []
        for t, values in replicas:
            v = values[key]
            if not math.isfinite(v) or t < lo_t or t >= s["t_start"]:
                continue
            u = t - s["t_start"]
            if -40 <= u < -10:
                d.append(v)
            elif -10 <= u < 0:
                n.append(v)
        if d and n:
            per.append((statistics.mean(d), statistics.mean(n)))
    if len(per) < 2:
        print(f"| {key} | {len(per)} | – | – | – | – | – | – | – |")
        continue
    diff = [b - a for a, b in per]
    md, se = statistics.mean(diff), statistics.stdev(diff) / math.sqrt(len(diff))
    n, up = len(diff), sum(x > 0 for x in diff)
    # two-sided sign test: the chance of a split at least this uneven with no preferred sign
    k = min(up, n - up)
    p = min(1.0, 2 * sum(math.comb(n, j) for j in range(k + 1)) / 2**n)
    print(f"| {key} | {len(per)} | {fmt(statistics.mean(a for a, _ in per))} | {fmt(statistics.mean(b for _, b in per))}"
          f" | {fmt(md)} ± {fmt(se)} | {fmt(md / se if se > 0 else math.nan, '.2f')}"
          f" | {fmt(statistics.median(diff))} | {up} of {n} | {fmt(p, '.2g')} |")
