#!/usr/bin/env bash
# A real single-node Slurm (Debian's slurm-wlm with munge) on this machine, for the sweep's
# Slurm test: `start` brings up munged, slurmctld and slurmd with their state in a fresh folder
# (printed as SLURM_HOME=…) and waits until the node is idle; `stop DIR` shuts down the
# daemons it started (by their process ids) and removes the folder. Needs root (as CI runs)
# and the packages slurm-wlm and munge (.ci/run installs them).
set -euo pipefail
cmd="${1:-}"
case "$cmd" in
start)
  command -v slurmctld >/dev/null && command -v munged >/dev/null || {
    echo "slurm-wlm and munge are not installed (apt-get install slurm-wlm munge)" >&2; exit 2; }
  H="$(mktemp -d /tmp/fault-lab-slurm.XXXXXX)"
  chmod 755 "$H"
  mkdir -p "$H/spool" "$H/state" "$H/log" "$H/munge-run" "$H/munge-lib"
  # munge: a key of our own, its socket and pid in our folder
  dd if=/dev/urandom of="$H/munge.key" bs=1024 count=1 status=none
  chown -R munge:munge "$H/munge.key" "$H/munge-run" "$H/munge-lib" "$H/log" 2>/dev/null || true
  chmod 400 "$H/munge.key"
  chmod 700 "$H/munge-lib"
  runuser -u munge -- /usr/sbin/munged --key-file="$H/munge.key" \
    --socket="$H/munge-run/munge.socket.2" --pid-file="$H/munge-run/munged.pid" \
    --log-file="$H/log/munged.log" --seed-file="$H/munge-lib/munged.seed" --force
  host="$(hostname)"
  mem=$(( $(awk '/MemTotal/ {print int($2/1024)}' /proc/meminfo) - 1024 ))
  cat >"$H/slurm.conf" <<EOF
ClusterName=faultlab
SlurmctldHost=$host
AuthType=auth/munge
AuthInfo=socket=$H/munge-run/munge.socket.2
CryptoType=crypto/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmUser=root
SlurmdUser=root
ReturnToService=2
StateSaveLocation=$H/state
SlurmdSpoolDir=$H/spool
SlurmctldPidFile=$H/slurmctld.pid
SlurmdPidFile=$H/slurmd.pid
SlurmctldLogFile=$H/log/slurmctld.log
SlurmdLogFile=$H/log/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=$host CPUs=$(nproc) RealMemory=$mem State=UNKNOWN
PartitionName=main Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$H/slurm.conf"
  slurmctld -f "$SLURM_CONF"
  slurmd -f "$SLURM_CONF"
  for _ in $(seq 1 100); do
    sinfo -h -o %t 2>/dev/null | grep -qx idle && break
    sleep 0.2
  done
  sinfo -h -o %t | grep -qx idle || { echo "the Slurm node did not come up" >&2; cat "$H"/log/*.log >&2; exit 1; }
  echo "SLURM_HOME=$H"
  ;;
stop)
  H="${2:?stop needs the folder printed by start}"
  export SLURM_CONF="$H/slurm.conf"
  scontrol shutdown >/dev/null 2>&1 || true
  for f in slurmctld.pid slurmd.pid munge-run/munged.pid; do
    [ -f "$H/$f" ] || continue
    pid="$(cat "$H/$f")"
    for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill "$pid" 2>/dev/null || true
  done
  rm -rf "$H"
  ;;
*)
  echo "usage: $0 start | stop DIR" >&2; exit 2 ;;
esac
