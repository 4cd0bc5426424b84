#!/usr/bin/env bash
# Speed against LAMMPS, back to back in one run on this machine: LAMMPS running the deck that
# `fault-lab export-lammps` writes for the shipped state (STEPS production steps of the same
# system, timed by LAMMPS' own "Loop time", 1 rank and 2 ranks) and `fault-lab bench` with 1
# and 2 threads, in ROUNDS interleaved rounds (this VM's speed wanders by ±30 % from minute to
# minute, so each round compares programs measured seconds apart). Prints each round, then the
# medians; last line: ratio_1t=… ratio_2t=… (median over rounds of fault-lab / LAMMPS,
# particle-steps/s, all 1300 spheres counted by both).
#   env: STEPS (default 20000), ROUNDS (default 3), FAULT_LAB (the binary; default the release build), COMPARE (a second
#        fault-lab binary, e.g. another commit's build, measured in the same rounds: its
#        ratios are printed as compare_1t=… compare_2t=…)
set -euo pipefail
HERE="$(cd "$(dirname "$0")/.." && pwd)"
STEPS="${STEPS:-20000}"
ROUNDS="${ROUNDS:-3}"
BIN="${FAULT_LAB:-${CARGO_TARGET_DIR:-/var/tmp/fault-lab-target}/release/fault-lab}"
command -v lmp >/dev/null || { echo "lmp not found (apt-get install lammps)"; exit 2; }
[ -x "$BIN" ] || { echo "$BIN not found (cargo build --release)"; exit 2; }
RES="$(mktemp)"; DECK="$(mktemp -d)"; trap 'rm -rf "$RES" "$DECK"' EXIT
# the same model from the same state: the deck this program writes for the shipped state
# (its history rotation approximated as LAMMPS 2021 does it, which changes no step of a
# benchmark's speed); an error is printed and ends the script
if ! "$BIN" export-lammps --out "$DECK" --approximate-history >"$DECK/export.log" 2>&1; then
  echo "export-lammps failed:" >&2; cat "$DECK/export.log" >&2; exit 1
fi
export OMP_NUM_THREADS=1 OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# particle-steps/s of a LAMMPS log (all 1300 spheres counted, as LAMMPS counts atoms)
lammps_rate() { awk '/^Loop time of/ {lt=$4; st=$9} END {printf "%.0f\n", 1300*st/lt}' "$1"; }
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); $(date -u +%FT%TZ)"
for r in $(seq "$ROUNDS"); do
  ( cd "$DECK" && lmp -in in.fault-lab -var steps "$STEPS" -log log.np1 >/dev/null ) \
    || { echo "LAMMPS (1 rank) failed: see its log" >&2; tail -20 "$DECK/log.np1" >&2; exit 1; }
  ( cd "$DECK" && mpirun -np 2 lmp -in in.fault-lab -var steps "$STEPS" -log log.np2 >/dev/null ) \
    || { echo "LAMMPS (2 ranks) failed: see its log" >&2; tail -20 "$DECK/log.np2" >&2; exit 1; }
  L1=$(lammps_rate "$DECK/log.np1")
  L2=$(lammps_rate "$DECK/log.np2")
  F1=$("$BIN" bench --threads 1 --steps "$STEPS" | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
  F2=$("$BIN" bench --threads 2 --steps "$STEPS" | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
  C1=0; C2=0
  if [ -n "${COMPARE:-}" ]; then
    C1=$("$COMPARE" bench --threads 1 --steps "$STEPS" | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
    C2=$("$COMPARE" bench --threads 2 --steps "$STEPS" | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
  fi
  echo "$L1 $L2 $F1 $F2 $C1 $C2" >> "$RES"
  python3 -c "print(f'round $r: lammps_1={$L1:.3e} lammps_2={$L2:.3e} fault_lab_1={$F1:.3e} fault_lab_2={$F2:.3e} ratio_1t={$F1/$L1:.3f} ratio_2t={$F2/$L2:.3f}' + (f' compare_1={$C1:.3e} compare_2={$C2:.3e}' if $C1 else ''))"
done
python3 - "$RES" <<'EOF'
import statistics, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1]) if l.strip()]
med = lambda xs: statistics.median(xs)
l1, l2, f1, f2 = (med([r[k] for r in rows]) for k in range(4))
r1 = med([r[2] / r[0] for r in rows]); r2 = med([r[3] / r[1] for r in rows])
print(f"median: lammps_1={l1:.3e} lammps_2={l2:.3e} fault_lab_1={f1:.3e} fault_lab_2={f2:.3e}")
print(f"ratio_1t={r1:.3f} ratio_2t={r2:.3f}")
if rows[0][4] > 0:
    c1 = med([r[4] / r[0] for r in rows]); c2 = med([r[5] / r[1] for r in rows])
    print(f"compare: fault_lab_1={med([r[4] for r in rows]):.3e} fault_lab_2={med([r[5] for r in rows]):.3e}")
    print(f"compare_1t={c1:.3f} compare_2t={c2:.3f}")
EOF
