#!/usr/bin/env bash
# Interleaved A/B of fault-lab binaries: ROUNDS rounds, each running `bench --steps 10000
# --warmup 1000 --threads 1` once per binary in turn, then the maximum and median
# particle-steps/s of each. On a VM whose speed wanders from minute to minute, interleaving
# and the maximum (the least disturbed round) compare builds better than one long run each.
#   usage: scripts/bench_ab.sh ROUNDS BINARY...   env: THREADS (default 1), STEPS (10000)
set -uo pipefail
[ $# -ge 2 ] || { echo "usage: $0 ROUNDS BINARY..."; exit 2; }
ROUNDS=$1; shift
OUT=$(mktemp)
for r in $(seq "$ROUNDS"); do
  for b in "$@"; do
    if ! log=$("$b" bench --steps "${STEPS:-10000}" --warmup 1000 --threads "${THREADS:-1}" 2>&1); then
      echo "$b bench failed:" >&2; echo "$log" >&2; rm -f "$OUT"; exit 1
    fi
    v=$(echo "$log" | sed -n 's/^particle_steps_per_s=//p')
    [ -n "$v" ] || { echo "$b bench printed no particle_steps_per_s:" >&2; echo "$log" >&2; rm -f "$OUT"; exit 1; }
    echo "$b $v" >> "$OUT"
  done
done
python3 - "$OUT" <<'PY'
import collections, statistics, sys
d = collections.defaultdict(list)
for line in open(sys.argv[1]):
    b, v = line.split()
    d[b].append(float(v) / 1e6)
for b, v in d.items():
    print(f"{b}: max {max(v):.2f}, median {statistics.median(v):.2f} × 10⁶ particle-steps/s ({len(v)} rounds)")
PY
rm -f "$OUT"
