#!/usr/bin/env bash
# How the cost of a step grows with the system: the shipped state laid K times end to end along
# x (`--tile K`: a fault K times longer at the same height, N = 1 100 K grains), stepped by
# `fault-lab bench` on 1 and 2 threads and by LAMMPS on 1 and 2 ranks (the deck
# `fault-lab export-lammps --tile K` writes for the same state), in ROUNDS interleaved rounds.
# Every run does about PSTEPS particle-steps (so the largest system runs fewest steps) after a
# tenth as many untimed warm-up steps. Prints one line per run, then a table of medians:
# particle-steps/s per sphere count (all spheres counted, as LAMMPS counts atoms) and
# fault-lab's rate per particle relative to the smallest system's.
#   env: TILES (default "1 10 100"), PSTEPS (default 52000000), ROUNDS (default 3),
#        FAULT_LAB (the binary; default the release build), LAMMPS=0 to skip LAMMPS,
#        COMPARE (a second fault-lab binary, e.g. another commit's build, stepped in the same
#        rounds, before FAULT_LAB in even rounds and after it in odd ones: a second table,
#        and per size the median over rounds of FAULT_LAB / COMPARE, as the last line's
#        after_before=…)
set -euo pipefail
TILES="${TILES:-1 10 100}"
PSTEPS="${PSTEPS:-52000000}"
ROUNDS="${ROUNDS:-3}"
BIN="${FAULT_LAB:-${CARGO_TARGET_DIR:-/var/tmp/fault-lab-target}/release/fault-lab}"
[ -x "$BIN" ] || { echo "$BIN not found (cargo build --release)"; exit 2; }
USE_LAMMPS="${LAMMPS:-1}"
CMP="${COMPARE:-}"
[ -z "$CMP" ] || [ -x "$CMP" ] || { echo "COMPARE=$CMP is not an executable"; exit 2; }
if [ "$USE_LAMMPS" = 1 ]; then
  command -v lmp >/dev/null || { echo "lmp not found (apt-get install lammps, or LAMMPS=0)"; exit 2; }
fi
WORK="$(mktemp -d)"; trap 'rm -rf "$WORK"' EXIT
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); $(date -u +%FT%TZ)"
export OMP_NUM_THREADS=1 OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# particle-steps/s of a LAMMPS log: atoms × steps / loop time
lammps_rate() { awk '/^Loop time of/ {lt=$4; st=$9; at=$12} END {printf "%.0f\n", at*st/lt}' "$1"; }
bench_rate() {
  local out bin="${5:-$BIN}"
  out="$("$bin" bench --tile "$1" --threads "$2" --steps "$3" --warmup "$4")" \
    || { echo "$bin bench --tile $1 --threads $2 failed" >&2; exit 1; }
  echo "$out" | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2
}
for k in $TILES; do
  if [ "$USE_LAMMPS" = 1 ]; then
    mkdir -p "$WORK/deck$k"
    "$BIN" export-lammps --tile "$k" --out "$WORK/deck$k" --approximate-history >"$WORK/export$k.log" 2>&1 \
      || { echo "export-lammps --tile $k failed:" >&2; cat "$WORK/export$k.log" >&2; exit 1; }
  fi
done
RES="$WORK/results"
for r in $(seq "$ROUNDS"); do
  for k in $TILES; do
    spheres=$((1300 * k))
    steps=$(( PSTEPS / spheres )); [ "$steps" -ge 10 ] || steps=10
    warm=$(( steps / 10 )); [ "$warm" -ge 1 ] || warm=1
    C1=0; C2=0
    # with COMPARE, which of the two steps first alternates from round to round (so that
    # an order effect, a warmer cache or a turbo budget, does not go into the ratio)
    if [ -n "$CMP" ] && [ $((r % 2)) -eq 0 ]; then
      C1=$(bench_rate "$k" 1 "$steps" "$warm" "$CMP")
      C2=$(bench_rate "$k" 2 "$steps" "$warm" "$CMP")
    fi
    F1=$(bench_rate "$k" 1 "$steps" "$warm")
    F2=$(bench_rate "$k" 2 "$steps" "$warm")
    if [ -n "$CMP" ] && [ $((r % 2)) -eq 1 ]; then
      C1=$(bench_rate "$k" 1 "$steps" "$warm" "$CMP")
      C2=$(bench_rate "$k" 2 "$steps" "$warm" "$CMP")
    fi
    L1=0; L2=0
    if [ "$USE_LAMMPS" = 1 ]; then
      ( cd "$WORK/deck$k" && lmp -in in.fault-lab -var steps "$steps" -log log.np1 >/dev/null ) \
        || { echo "LAMMPS (1 rank, tile $k) failed:" >&2; tail -20 "$WORK/deck$k/log.np1" >&2; exit 1; }
      ( cd "$WORK/deck$k" && mpirun -np 2 lmp -in in.fault-lab -var steps "$steps" -log log.np2 >/dev/null ) \
        || { echo "LAMMPS (2 ranks, tile $k) failed:" >&2; tail -20 "$WORK/deck$k/log.np2" >&2; exit 1; }
      L1=$(lammps_rate "$WORK/deck$k/log.np1"); L2=$(lammps_rate "$WORK/deck$k/log.np2")
    fi
    extra=""; [ -z "$CMP" ] || extra=" compare_1=$C1 compare_2=$C2"
    echo "round $r tile $k: spheres=$spheres steps=$steps fault_lab_1=$F1 fault_lab_2=$F2$extra lammps_1=$L1 lammps_2=$L2"
    echo "$k $spheres $F1 $F2 $L1 $L2 $C1 $C2" >> "$RES"
  done
done
python3 - "$RES" <<'EOF'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1]) if l.strip()]
tiles = []
for r in rows:
    if r[0] not in tiles:
        tiles.append(r[0])
med = {}
for k in tiles:
    rs = [list(map(float, r[1:])) for r in rows if r[0] == k]
    med[k] = [statistics.median(x[c] for x in rs) for c in range(7)]
base = med[tiles[0]]
compare = base[5] > 0
print("| grains | spheres | fault-lab 1 thread | 2 threads | LAMMPS 1 rank | 2 ranks | per particle vs the smallest, 1 / 2 threads |")
print("|---|---|---|---|---|---|---|")
for k in tiles:
    s, f1, f2, l1, l2 = med[k][:5]
    lam = (f"{l1:.3e} | {l2:.3e}" if l1 > 0 else "– | –")
    print(f"| {1100 * int(k)} | {int(s)} | {f1:.3e} | {f2:.3e} | {lam} | {f1 / base[1]:.2f} / {f2 / base[2]:.2f} |")
if compare:
    print()
    print("COMPARE, the same rounds:")
    print("| grains | COMPARE 1 thread | 2 threads | per particle vs the smallest, 1 / 2 threads | FAULT_LAB / COMPARE (median of the rounds), 1 / 2 threads |")
    print("|---|---|---|---|---|")
    ratios = []
    for k in tiles:
        rs = [list(map(float, r[1:])) for r in rows if r[0] == k]
        a1 = statistics.median(x[1] / x[5] for x in rs)
        a2 = statistics.median(x[2] / x[6] for x in rs)
        ratios.append(f"{1100 * int(k)}:{a1:.2f}/{a2:.2f}")
        c1, c2 = med[k][5], med[k][6]
        print(f"| {1100 * int(k)} | {c1:.3e} | {c2:.3e} | {c1 / base[5]:.2f} / {c2 / base[6]:.2f} | {a1:.2f} / {a2:.2f} |")
    print("after_before=" + " ".join(ratios))
EOF
