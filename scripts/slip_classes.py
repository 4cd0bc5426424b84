#!/usr/bin/env python3
"""The distribution of a run's slips, on which the failure thresholds stand.

    python3 scripts/slip_classes.py RUN_DIR_OR_FILE [...] [--min-dmu 0.004] [--min-dx 0.6]

Each argument is a `fault-lab run` folder (its slips.csv), a slips.csv, or a `fault-lab cycle`
folder or cycle.json (its "slips"). For each it prints the slips per 1000 time units, the
log-binned histograms of the friction drop Δμ and the size Δx (quarter decades; the
thresholds marked), the largest micro-slip and the smallest failure by each figure (the gap
the thresholds sit in, when there is one), and the failures' intervals and durations.
"""
import csv
import json
import math
import os
import sys


def load(path):
    """The slips of a run: dicts with t_start, t_end, duration, dx, d_mu."""
    if os.path.isdir(path):
        for name in ("slips.csv", "cycle.json"):
            if os.path.isfile(os.path.join(path, name)):
                return load(os.path.join(path, name))
        sys.exit(f"{path}: no slips.csv or cycle.json in it")
    if path.endswith(".json"):
        with open(path) as f:
            data = json.load(f)
        if "slips" not in data:
            sys.exit(f"{path}: no \"slips\" in it")
        span = data.get("t_end", float("nan")) - data.get("t_start", float("nan"))
        return data["slips"], span
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for need in ("t_start", "t_end", "dx", "d_mu"):
        if rows and need not in rows[0]:
            sys.exit(f"{path}: no column {need}")
    slips = [{k: float(v) for k, v in r.items() if k != "class"} for r in rows]
    span = float("nan")
    plate = os.path.join(os.path.dirname(path), "plate.csv")
    summary = os.path.join(os.path.dirname(path), "summary.json")
    if os.path.isfile(summary):
        with open(summary) as f:
            s = json.load(f)
        span = s["t_end"] - s["t_start"]
    elif os.path.isfile(plate):
        with open(plate) as f:
            ts = [float(r["t"]) for r in csv.DictReader(f)]
        if ts:
            span = ts[-1] - ts[0]
    return slips, span


def histogram(values, lo_exp=-6, hi_exp=2, mark=None):
    """Lines of a quarter-decade histogram of the positive values, `mark` flagged."""
    lines = []
    edges = [10 ** (k / 4) for k in range(4 * lo_exp, 4 * hi_exp + 1)]
    below = sum(1 for v in values if v < edges[0])
    lines.append(f"    below {edges[0]:.0e} (none, or drops that are rises): {below}")
    for a, b in zip(edges, edges[1:]):
        n = sum(1 for v in values if a <= v < b)
        flag = "  <- threshold" if mark is not None and a <= mark < b else ""
        if n or flag:
            lines.append(f"    [{a:9.2e}, {b:9.2e}) {n:5d} {'#' * min(n, 60)}{flag}")
    return lines


def main(argv):
    args, min_dmu, min_dx = [], 0.004, 0.6
    it = iter(argv)
    for a in it:
        if a == "--min-dmu":
            min_dmu = float(next(it))
        elif a == "--min-dx":
            min_dx = float(next(it))
        elif a in ("-h", "--help"):
            print(__doc__)
            return 0
        else:
            args.append(a)
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    for path in args:
        slips, span = load(path)
        fail = [s for s in slips if s["d_mu"] >= min_dmu and s["dx"] >= min_dx]
        micro = [s for s in slips if not (s["d_mu"] >= min_dmu and s["dx"] >= min_dx)]
        rate = lambda n: f"{1000 * n / span:.2f}" if span == span and span > 0 else "?"
        print(f"== {path}: {len(slips)} slips over {span:.0f} time units")
        print(f"  failures (Δμ ≥ {min_dmu}, Δx ≥ {min_dx} d): {len(fail)} ({rate(len(fail))} per 1000);"
              f" micro-slips: {len(micro)} ({rate(len(micro))} per 1000)")
        for name, unit, mark in (("d_mu", "", min_dmu), ("dx", " [d]", min_dx)):
            print(f"  {name}{unit}:")
            for line in histogram([s[name] for s in slips], mark=mark):
                print(line)
            top_micro = max((s[name] for s in micro), default=float("nan"))
            low_fail = min((s[name] for s in fail), default=float("nan"))
            print(f"    largest micro-slip {top_micro:.4g}, smallest failure {low_fail:.4g}")
        if len(fail) >= 2:
            gaps = [b["t_start"] - a["t_end"] for a, b in zip(fail, fail[1:])]
            gaps.sort()
            durs = sorted(s["t_end"] - s["t_start"] for s in fail)
            print(f"  failures' stick phases (end to next start): median {gaps[len(gaps) // 2]:.0f},"
                  f" range {gaps[0]:.0f} … {gaps[-1]:.0f}; durations median {durs[len(durs) // 2]:.1f},"
                  f" range {durs[0]:.1f} … {durs[-1]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
