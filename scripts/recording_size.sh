#!/usr/bin/env bash
# What a session recording costs: a lab session of SECONDS wall seconds at RTF time units per
# second, from the default preset, perturbed at A = 0.05 (ω_AF) after its first second, recorded
# with the lab's defaults; prints the simulated time it covered, the file's size, its size per
# time unit and per wall hour.
#
# Usage: bash scripts/recording_size.sh [SECONDS=60] [RTF=4]
#   FAULT_LAB=path/to/fault-lab (default: target/release/fault-lab, or CARGO_TARGET_DIR's)
#   OUT=file.rrd keeps the recording (default: a temporary file, removed)
#   SERVE_ARGS="…" more arguments of `fault-lab serve`
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_WALL="${1:-60}"
RTF="${2:-4}"
BIN="${FAULT_LAB:-${CARGO_TARGET_DIR:-target}/release/fault-lab}"
[ -x "$BIN" ] || { echo "no fault-lab binary at $BIN (cargo build --release, or set FAULT_LAB)" >&2; exit 1; }
WORK="$(mktemp -d)"
REC="${OUT:-$WORK/session.rrd}"
LOG="$WORK/serve.log"
# shellcheck disable=SC2086
setsid "$BIN" serve --port 0 --record "$REC" ${SERVE_ARGS:-} >"$LOG" 2>&1 &
PID=$!
cleanup() { kill -INT -- "-$PID" 2>/dev/null || true; wait "$PID" 2>/dev/null || true; rm -rf "$WORK"; }
trap cleanup EXIT
URL=""
for _ in $(seq 1 100); do
  URL=$(grep -o "http://[0-9.:]*/" "$LOG" | head -1 || true)
  [ -n "$URL" ] && break
  kill -0 "$PID" 2>/dev/null || { cat "$LOG" >&2; exit 1; }
  sleep 0.1
done
[ -n "$URL" ] || { echo "the lab did not start:" >&2; cat "$LOG" >&2; exit 1; }
post() { curl -fsS -X POST "${URL}api/$1" -H 'content-type: application/json' -d "$2" >/dev/null; }
now() { curl -fsS "${URL}api/state" | python3 -c "import json, sys; print(json.load(sys.stdin)['t'])"; }
post speed "{\"real_time_factor\": $RTF}"
T0=$(now)
curl -fsS -X POST "${URL}api/start" >/dev/null
sleep 1
post perturb '{"amplitude": 0.05}'
sleep "$((SECONDS_WALL - 1))"
T1=$(now)
kill -INT -- "-$PID"
wait "$PID" || true
grep -q "recording (if any) finalised" "$LOG" || { echo "the recording was not finalised:" >&2; cat "$LOG" >&2; exit 1; }
BYTES=$(stat -c %s "$REC")
python3 - "$T0" "$T1" "$BYTES" "$SECONDS_WALL" "$RTF" <<'PY'
import sys
t0, t1, size, wall, rtf = map(float, sys.argv[1:])
span = t1 - t0
if span <= 0:
    raise SystemExit(f"the simulation did not advance ({t0} to {t1})")
print(f"t = {t0:.1f} to {t1:.1f} ({span:.1f} time units in {wall:.0f} s at {rtf:g} per second): "
      f"{size / 1e6:.2f} MB, {size / 1e3 / span:.1f} kB per time unit, "
      f"{size / 1e6 * 3600 / wall:.0f} MB per wall hour")
PY
