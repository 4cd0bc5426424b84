#!/usr/bin/env bash
# Wall times of the measurements around a run, one command at a time, for one binary:
# the one-thread rate (`run --duration 200 --threads 1`), one replica, dense replicas
# (`spectrum --every 5 --until 400`), `reproduce --quick`, the throughput sweep with --jobs 1
# and 2, and (FULL=1, the default) the full `reproduce`. Prints `TAG NAME rc=… wall_s=…` per
# command and the dense replicas' efficiency; outputs stay in OUT/TAG for comparisons.
#   usage: scripts/bench_cores.sh [BINARY] [TAG]   env: OUT (default /var/tmp/fault-lab-bench), FULL,
#   QUICK=1 (the same commands a few seconds each: a smoke run). A failed command ends it with 1.
set -uo pipefail
HERE="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${1:-${CARGO_TARGET_DIR:-/var/tmp/fault-lab-target}/release/fault-lab}"
TAG="${2:-current}"
D="${OUT:-/var/tmp/fault-lab-bench}/$TAG"
[ -x "$BIN" ] || { echo "$BIN not found (cargo build --release)"; exit 2; }
rm -rf "$D"; mkdir -p "$D"
cd "$HERE"
t() {
  local name=$1; shift
  local s e rc; s=$(date +%s.%N); "$@" > "$D/$name.out" 2> "$D/$name.err"; rc=$?; e=$(date +%s.%N)
  python3 -c "print(f'$TAG $name rc=$rc wall_s={$e-$s:.2f}')" | tee -a "$D/summary"
}
echo "$TAG start $(date -u +%FT%TZ) on $(nproc) cores" | tee -a "$D/summary"
if [ "${QUICK:-0}" = 1 ]; then
  # a smoke run of the same commands, each a few seconds (the suite's)
  t run200 "$BIN" run --duration 5 --threads 1 --out "$D/run200"
  t replica1 "$BIN" spectrum --times 200 --window 4 --out "$D/rep1"
  t dense "$BIN" spectrum --every 5 --until 210 --window 4 --out "$D/dense"
else
  t run200 "$BIN" run --duration 200 --threads 1 --out "$D/run200"
  t replica1 "$BIN" spectrum --times 200 --window 40 --out "$D/rep1"
  t dense "$BIN" spectrum --every 5 --until 400 --out "$D/dense"
  t quick "$BIN" reproduce --quick --out "$D/quick"
  t sweep1 "$BIN" sweep run docs/study/throughput.toml --out "$D/sw1" --jobs 1
  t sweep2 "$BIN" sweep run docs/study/throughput.toml --out "$D/sw2" --jobs 2
  [ "${FULL:-1}" = 1 ] && t full "$BIN" reproduce --out "$D/full"
fi
if grep -q "rc=[1-9]" "$D/summary"; then
  echo "a command failed:" >&2; grep "rc=[1-9]" "$D/summary" >&2
  for e in "$D"/*.err; do [ -s "$e" ] && { echo "== $e" >&2; tail -5 "$e" >&2; }; done
  exit 1
fi
python3 - "$D/summary" <<'PY'
import re, sys
w = {m[1]: float(m[2]) for m in re.finditer(r"(\w+) rc=0 wall_s=([0-9.]+)", open(sys.argv[1]).read())}
if "run200" in w and "dense" in w:
    rate = 200.0 / w["run200"]
    print(f"one-thread rate {rate:.2f} time units/s; dense replicas efficiency "
          f"{1840.0 / (w['dense'] * 2 * rate):.3f} (1840 units of stepping on 2 cores)")
if "sweep1" in w and "sweep2" in w:
    print(f"sweep --jobs 2 speed-up {w['sweep1'] / w['sweep2']:.2f}")
PY
echo "$TAG end $(date -u +%FT%TZ)" | tee -a "$D/summary"
