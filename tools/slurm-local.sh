#!/usr/bin/env bash
# Starts a single-node Slurm cluster on this machine: munged, slurmctld and
# slurmd on localhost, one partition `debug` with every core. It installs
# Debian's slurm-wlm and munge packages when they are missing (root, or sudo).
# The plugins chosen need no cgroup setup (proctrack/linuxproc, task/none), so
# it works in containers. Idempotent: a running cluster is left as it is.
#
#   bash tools/slurm-local.sh          # start (or check) the cluster
#   bash tools/slurm-local.sh stop     # stop it
#
# The sweep's Slurm test (sweep/tests/slurm.rs) runs against it when `sbatch`
# works. Logs: /var/log/slurm/.
set -euo pipefail

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

if [ "${1:-start}" = stop ]; then
  as_root pkill -x slurmd || true
  as_root pkill -x slurmctld || true
  as_root pkill -x munged || true
  for _ in $(seq 1 20); do
    pgrep -x 'slurmd|slurmctld|munged' >/dev/null || exit 0
    sleep 0.5
  done
  echo "slurm-local: daemons still running after 10 s" >&2
  exit 1
fi

if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
  echo "slurm-local: installing slurm-wlm and munge"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
  echo "slurm-local: already running"
  exit 0
fi

# munge: the key, its folders, the daemon.
as_root mkdir -p /etc/munge /var/log/munge /var/lib/munge /run/munge
if [ ! -s /etc/munge/munge.key ]; then
  as_root sh -c 'dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none'
fi
if id munge >/dev/null 2>&1; then
  as_root chown -R munge:munge /etc/munge /var/log/munge /var/lib/munge /run/munge
  as_root chmod 400 /etc/munge/munge.key
  pgrep -x munged >/dev/null || as_root runuser -u munge -- munged --force
else
  as_root chmod 400 /etc/munge/munge.key
  pgrep -x munged >/dev/null || as_root munged --force
fi

# slurm.conf for one node with this machine's cores and most of its memory.
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) * 9 / 10 ))
as_root mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
as_root tee /etc/slurm/slurm.conf >/dev/null <<CONF
# Written by tools/slurm-local.sh: a single-node cluster on localhost.
ClusterName=icrl-local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF

pgrep -x slurmctld >/dev/null || as_root slurmctld
pgrep -x slurmd >/dev/null || as_root slurmd -N localhost

for _ in $(seq 1 30); do
  if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "slurm-local: up ($cpus CPUs, ${mem} MB on node localhost, partition debug)"
    exit 0
  fi
  sleep 1
done
echo "slurm-local: the node did not come up; sinfo says:" >&2
sinfo >&2 || true
echo "--- slurmctld.log" >&2; tail -n 20 /var/log/slurm/slurmctld.log >&2 || true
echo "--- slurmd.log" >&2; tail -n 20 /var/log/slurm/slurmd.log >&2 || true
exit 1
