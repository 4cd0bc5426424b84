#!/usr/bin/env bash
# The whole test suite from a fresh clone (the README's test command). Installs what the
# tests need from Debian's packages when run as root — lammps (the cross-checks), chromium and
# chromium-driver (the browser test), slurm-wlm and munge (the sweep on a real Slurm) — and
# schemathesis, rerun-sdk and pandas from PyPI (the API contract, the recordings), then runs `cargo test --release`. A test whose
# prerequisite is missing fails; on a machine where they cannot be installed,
# FAULT_LAB_ALLOW_SKIP=1 lets those tests skip, loudly.
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
command -v lmp >/dev/null 2>&1 || need+=(lammps)
[ -x /usr/bin/chromium ] || need+=(chromium)
[ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
command -v slurmctld >/dev/null 2>&1 || need+=(slurm-wlm)
[ -x /usr/sbin/munged ] || need+=(munge)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "installing ${need[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "missing ${need[*]}: install them (apt-get install ${need[*]}) or set FAULT_LAB_ALLOW_SKIP=1" >&2
  fi
fi
# the API contract test runs schemathesis (PyPI, pinned) against the served OpenAPI document
ST_VENV=/var/tmp/fault-lab-schemathesis-venv
if ! "$ST_VENV/bin/schemathesis" --version 2>/dev/null | grep -q "3.39.16"; then
  python3 -m venv "$ST_VENV" && "$ST_VENV/bin/pip" install -q "schemathesis==3.39.16" "hypothesis==6.115.0" \
    || echo "cannot install schemathesis: the contract test will fail (FAULT_LAB_ALLOW_SKIP=1 skips it)" >&2
fi
export FAULT_LAB_SCHEMATHESIS="$ST_VENV/bin/schemathesis"
# the recording tests use the official rerun CLI and Python SDK of the crate's version
# (receiving a live stream, verifying files, reading them into pandas)
RR_VENV=/var/tmp/fault-lab-rerun-venv
if ! "$RR_VENV/bin/rerun" --version 2>/dev/null | grep -q "0.36.3" \
  || ! "$RR_VENV/bin/python" -c "import pandas" 2>/dev/null; then
  python3 -m venv "$RR_VENV" && "$RR_VENV/bin/pip" install -q "rerun-sdk==0.36.3" "pandas==2.3.3" \
    || echo "cannot install rerun-sdk: the recording tests will fail (FAULT_LAB_ALLOW_SKIP=1 skips them)" >&2
fi
export FAULT_LAB_RERUN="$RR_VENV/bin/rerun"
exec cargo test --release
