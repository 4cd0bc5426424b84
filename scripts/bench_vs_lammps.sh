#!/usr/bin/env bash
# Speed against LAMMPS, back to back in one sitting on this machine: the anchor's bench.sh
# (20 000 production steps of the same system, 1 rank and 2 ranks) and `fault-lab bench`
# with 1 and 2 threads. Last line: ratio_1t=… ratio_2t=… (fault-lab / LAMMPS, particle-steps/s,
# all 1300 spheres counted by both).
#   env: STEPS (default 20000), SHARED (default ../shared beside the repository), FAULT_LAB
set -euo pipefail
HERE="$(cd "$(dirname "$0")/.." && pwd)"
SHARED="${SHARED:-$HERE/../shared}"
STEPS="${STEPS:-20000}"
BIN="${FAULT_LAB:-${CARGO_TARGET_DIR:-/var/tmp/fault-lab-target}/release/fault-lab}"
command -v lmp >/dev/null || { echo "lmp not found (apt-get install lammps)"; exit 2; }
LOG="$(mktemp)"; trap 'rm -f "$LOG"' EXIT
echo "== LAMMPS (anchors/lammps/bench.sh, STEPS=$STEPS)"
STEPS="$STEPS" bash "$SHARED/anchors/lammps/bench.sh" | tee "$LOG"
L1=$(grep -o "lammps_particle_steps_per_s=[0-9.]*" "$LOG" | tail -1 | cut -d= -f2)
L2=$(grep -o "lammps_np2_particle_steps_per_s=[0-9.]*" "$LOG" | tail -1 | cut -d= -f2)
echo "== fault-lab bench"
F1=$("$BIN" bench --threads 1 --steps "$STEPS" | tee /dev/stderr | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
F2=$("$BIN" bench --threads 2 --steps "$STEPS" | tee /dev/stderr | grep -o "particle_steps_per_s=[0-9.]*" | cut -d= -f2)
python3 -c "print(f'lammps_1={$L1:.3e} lammps_2={$L2:.3e} fault_lab_1={$F1:.3e} fault_lab_2={$F2:.3e}')"
python3 -c "print(f'ratio_1t={$F1/$L1:.3f} ratio_2t={$F2/$L2:.3f}')"
