#!/usr/bin/env bash
# Same start, same trajectory: fault-lab and LAMMPS from one state, for T time units (default 5).
# LAMMPS runs the deck that `fault-lab export-lammps` writes for the state; fault-lab runs the
# same state with its contact histories at zero (`--zero-histories`), as a data file starts.
# Prints the agreement of top-plate x, z, spring force and grain kinetic energy every 0.5, and
# as last line `samples=… t_first=… t_last=… p_min=… p_max=… max_dx=… max_dz=… max_dF=… max_rel_dKE=…`.
#   env: STATE (a .flstate; default: the reference deck's production start,
#        tests/data/lammps/shear_start.data + shear_state.inc, t = 200),
#        SETS (extra config overrides, space separated, e.g. "contact.mu=0.3"),
#        T (default 5), RESCALE (false, default: LAMMPS 2021's history rotation, projection
#        only — the same equations in both programs; true: SPEC's rotate-and-rescale, exported
#        with --approximate-history), DT (the state's time step, default 0.001),
#        FAULT_LAB (binary), ANCHOR (the folder of the reference start state; default the
#        repository's tests/data/lammps)
set -euo pipefail
HERE="$(cd "$(dirname "$0")/.." && pwd)"
ANCHOR="${ANCHOR:-$HERE/tests/data/lammps}"
T="${T:-5}"
BIN="${FAULT_LAB:-${CARGO_TARGET_DIR:-/var/tmp/fault-lab-target}/release/fault-lab}"
command -v lmp >/dev/null || { echo "lmp not found (apt-get install lammps)"; exit 2; }
W="$(mktemp -d /tmp/fault-lab-xcheck.XXXXXX)"; trap 'rm -rf "$W"' EXIT
RESCALE="${RESCALE:-false}"
SET=(--set "contact.history_rescale=$RESCALE")
for kv in ${SETS:-}; do SET+=(--set "$kv"); done
EXPORT_FLAGS=()
[ "$RESCALE" = true ] && EXPORT_FLAGS+=(--approximate-history)
if [ -n "${STATE:-}" ]; then
  START=(--state "$STATE")
else
  [ -f "$ANCHOR/shear_start.data" ] || { echo "no $ANCHOR/shear_start.data"; exit 2; }
  START=(--lammps-data "$ANCHOR/shear_start.data" --lammps-state "$ANCHOR/shear_state.inc")
fi
DT="${DT:-0.001}"
STEPS=$(python3 -c "print(round($T/$DT))")
"$BIN" run "${START[@]}" "${SET[@]}" --duration "$T" --sample-every 0.1 --out "$W/fl" --zero-histories >"$W/fl.log" 2>&1 || { cat "$W/fl.log" >&2; exit 1; }
"$BIN" export-lammps "${START[@]}" "${SET[@]}" "${EXPORT_FLAGS[@]}" --out "$W/lmp" >"$W/export.log" 2>&1 || { cat "$W/export.log" >&2; exit 1; }
( cd "$W/lmp" && OMP_NUM_THREADS=1 lmp -in in.fault-lab -var steps "$STEPS" -var every 100 -log log.lammps >/dev/null ) || { tail -20 "$W/lmp/log.lammps" >&2; exit 1; }
python3 - "$W/fl/plate.csv" "$W/lmp/plate_lammps.csv" <<'PY'
import csv, sys
fl = {round(float(r["t"]), 4): r for r in csv.DictReader(open(sys.argv[1]))}
lm = {round(float(r["t"]), 4): r for r in csv.DictReader(open(sys.argv[2]))}
ts = sorted(set(fl) & set(lm))
if not ts:
    print("no common sample times"); sys.exit(1)
mx = dict(dx=0.0, dz=0.0, dF=0.0, dKE=0.0)
print(f"{'t':>8} {'x fault-lab':>14} {'x LAMMPS':>14} {'Δx':>10} {'Δz':>10} {'ΔF':>10} {'KE rel diff':>12}")
for t in ts:
    a, b = fl[t], lm[t]
    dx = float(a["x_top"]) - float(b["x_top"])
    dz = float(a["z_top"]) - float(b["z_top"])
    dF = float(a["spring_force"]) - float(b["spring_force"])
    ka, kb = float(a["kinetic_energy"]), float(b["kinetic_energy"])
    dk = abs(ka - kb) / max(abs(kb), 1e-300)
    mx["dx"] = max(mx["dx"], abs(dx)); mx["dz"] = max(mx["dz"], abs(dz)); mx["dF"] = max(mx["dF"], abs(dF)); mx["dKE"] = max(mx["dKE"], dk)
    if abs(t * 2 - round(t * 2)) < 1e-6:
        print(f"{t:8.2f} {float(a['x_top']):14.8f} {float(b['x_top']):14.8f} {dx:10.2e} {dz:10.2e} {dF:10.2e} {dk:12.2e}")
print(f"compared {len(ts)} samples from t = {ts[0]} to {ts[-1]} (fault-lab {len(fl)}, LAMMPS {len(lm)})")
ps = [float(r["pressure"]) for r in fl.values()]
print(f"samples={len(ts)} t_first={ts[0]} t_last={ts[-1]} p_min={min(ps):.6g} p_max={max(ps):.6g} max_dx={mx['dx']:.3e} max_dz={mx['dz']:.3e} max_dF={mx['dF']:.3e} max_rel_dKE={mx['dKE']:.3e}")
PY
