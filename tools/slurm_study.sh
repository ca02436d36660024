#!/bin/bash
# Runs a study on a real Slurm scheduler on this machine and checks that the
# merged shards equal the study run whole:
#   1. installs Debian's slurm-wlm and munge (when missing; needs root),
#   2. starts munged, slurmctld and slurmd as a one-node cluster whose state
#      lives under a temporary folder,
#   3. submits deploy/slurm/study.sbatch as a 4-task array of STUDY,
#   4. merges the shards, runs the same study unsharded, and compares
#      summary.json and summary.md byte for byte.
# The daemons are stopped on exit. Usage, from the repository root after
# `cargo build --release`:
#
#   tools/slurm_study.sh [STUDY.toml]       # default: studies/wall_offsets.toml
set -euo pipefail
STUDY=${1:-studies/wall_offsets.toml}
SIM=${SIM:-$PWD/target/release/sim}
TASKS=4
[ -x "$SIM" ] || { echo "error: $SIM is missing: run cargo build --release first" >&2; exit 2; }
[ -f "$STUDY" ] || { echo "error: no study file $STUDY" >&2; exit 2; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    [ "$(id -u)" = 0 ] || { echo "error: installing slurm-wlm and munge needs root" >&2; exit 2; }
    echo "installing slurm-wlm and munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >/dev/null \
        || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >/dev/null; }
fi

WORK=$(mktemp -d /tmp/cleanbot-slurm.XXXXXX)
cleanup() {
    for pidfile in "$WORK"/slurmd.pid "$WORK"/slurmctld.pid "$WORK"/munged.pid; do
        [ -f "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null || true
    done
    sleep 1
}
trap cleanup EXIT

# --- munge: a fresh key, its own socket. ---
mkdir -p "$WORK"/munge
dd if=/dev/urandom of="$WORK"/munge/munge.key bs=1024 count=1 status=none
chmod 700 "$WORK"/munge
chmod 400 "$WORK"/munge/munge.key
SOCKET="$WORK"/munge/munge.socket
munged --force --key-file="$WORK"/munge/munge.key --socket="$SOCKET" \
    --pid-file="$WORK"/munged.pid --log-file="$WORK"/munged.log --seed-file="$WORK"/munge/seed
for _ in $(seq 50); do [ -S "$SOCKET" ] && break; sleep 0.1; done

# --- slurm: one node, this machine, every core. ---
HOST=$(hostname -s)
CPUS=$(nproc)
MEM_MB=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
mkdir -p "$WORK"/state "$WORK"/spool
cat > "$WORK"/slurm.conf <<CONF
ClusterName=cleanbot
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/slurmctld.log
SlurmdLogFile=$WORK/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
MpiDefault=none
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
ReturnToService=2
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=main Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$WORK"/slurm.conf
slurmctld -c -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do
    state=$(sinfo -h -n "$HOST" -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 0.2
done
[ "$state" = idle ] || { echo "error: the Slurm node did not come up (state '$state'); see $WORK/*.log" >&2; tail -5 "$WORK"/slurmctld.log "$WORK"/slurmd.log >&2; exit 1; }
echo "slurm: one node $HOST with $CPUS CPUs is idle ($(sinfo -V))"

# --- the study, as an array of $TASKS shards, then merged. ---
SHARDED="$WORK"/sharded
WHOLE="$WORK"/whole
cd "$WORK" >/dev/null
start=$(date +%s)
SIM="$SIM" sbatch --wait --array=0-$((TASKS - 1)) --chdir="$OLDPWD" --output="$WORK/slurm-%A_%a.out" \
    "$OLDPWD"/deploy/slurm/study.sbatch "$OLDPWD/$STUDY" "$SHARDED"
cd "$OLDPWD" >/dev/null
echo "array of $TASKS tasks done in $(( $(date +%s) - start )) s:"
for f in "$SHARDED"/shards/*.json; do
    python3 -c 'import json,sys; r=json.load(open(sys.argv[1]))[-1]; print("  shard", r["shard"], "ran", r["passed"]+r["failed"], "cells in", round(r["wall_time_secs"],1), "s")' "$f"
done
"$SIM" study merge "$SHARDED" 2>/dev/null
"$SIM" study "$STUDY" --out "$WHOLE" --quiet 2>/dev/null
for f in summary.json summary.md; do
    if cmp -s "$SHARDED/$f" "$WHOLE/$f"; then
        echo "identical: $f of the $TASKS Slurm shards and of the unsharded run"
    else
        echo "error: $f differs between the Slurm shards and the unsharded run:" >&2
        diff "$SHARDED/$f" "$WHOLE/$f" >&2 || true
        exit 1
    fi
done
cat "$SHARDED"/summary.md
