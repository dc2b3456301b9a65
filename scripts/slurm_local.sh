#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, for trying and testing `pygrind sweep --submit`
# (docs/cluster.md).  Needs no network: everything talks over 127.0.0.1.
#
#   bash scripts/slurm_local.sh up       install slurm-wlm and munge (apt, once), write the state folder,
#                                        start munged, slurmctld, slurmd; wait until the node is idle
#   bash scripts/slurm_local.sh status   the daemons' pids and `sinfo`
#   bash scripts/slurm_local.sh down     stop exactly the daemons `up` started, remove the state folder
#   bash scripts/slurm_local.sh env      the line to source for the clients: export SLURM_CONF=...
#   bash scripts/slurm_local.sh install  only install slurm-wlm and munge (what `up` does first; CI)
#
# Settings (environment):
#   SLURM_LOCAL_DIR    state folder (default /tmp/pygrind-slurm): slurm.conf, munge key and socket,
#                      spool and state folders, logs, pid files.  Nothing is written to /etc.
#   SLURM_LOCAL_PORT   slurmctld's port (default 6817); slurmd listens on the next one
#   SLURM_LOCAL_CPUS   CPUs of the node (default: nproc)
#   SLURM_LOCAL_TIMEOUT  seconds `up` waits for the node to become idle (default 60)
#
# The clients (sbatch, squeue, scancel, sinfo and pygrind's calls to them) find this cluster through
# SLURM_CONF=$SLURM_LOCAL_DIR/slurm.conf; slurm.conf names the munge socket of the state folder, so
# the system's munge (if any) is neither used nor disturbed.  Process tracking is
# proctrack/linuxproc and TaskPlugin task/none: no cgroups needed (containers, CI machines).
set -euo pipefail

DIR="${SLURM_LOCAL_DIR:-/tmp/pygrind-slurm}"
PORT="${SLURM_LOCAL_PORT:-6817}"
CPUS="${SLURM_LOCAL_CPUS:-$(nproc)}"
TIMEOUT="${SLURM_LOCAL_TIMEOUT:-60}"
NODE="$(hostname -s)"
CONF="$DIR/slurm.conf"
DAEMONS=(munged slurmctld slurmd)

say() { echo "[slurm_local] $*" >&2; }
die() { say "error: $*"; exit 1; }

install_packages() {
  local need=()
  command -v munged >/dev/null 2>&1 || need+=(munge)
  { command -v slurmctld && command -v slurmd && command -v sbatch; } >/dev/null 2>&1 || need+=(slurm-wlm)
  [ ${#need[@]} -eq 0 ] && return 0
  local sudo=""
  [ "$(id -u)" = "0" ] || sudo="sudo"
  say "installing ${need[*]} with apt (without recommends)"
  $sudo apt-get update -qq
  # the packages' own services are not wanted (and cannot start without a slurm.conf in /etc)
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
}

# pid of a daemon started by `up` if it is still that daemon (the pid file names it and
# /proc/PID/cmdline still shows that program and this state folder), else nothing
live_pid() {
  local name="$1" f="$DIR/run/$1.pid" pid
  [ -f "$f" ] || return 0
  pid="$(cat "$f" 2>/dev/null || true)"
  case "$pid" in ''|*[!0-9]*) return 0 ;; esac
  [ -r "/proc/$pid/cmdline" ] || return 0
  local cmd
  cmd="$(tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null || true)"
  case "$cmd" in *"$name"*"$DIR"*) echo "$pid" ;; esac
}

write_conf() {
  mkdir -p "$DIR"/{run,log,munge,ctld,spool}
  chmod 700 "$DIR" "$DIR/munge"
  if [ ! -s "$DIR/munge/munge.key" ]; then
    (umask 077; head -c 1024 /dev/urandom > "$DIR/munge/munge.key")
  fi
  chmod 600 "$DIR/munge/munge.key"
  cat > "$CONF" <<EOF
# written by scripts/slurm_local.sh: a one-node cluster on 127.0.0.1 (state in $DIR)
ClusterName=pygrind-local
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=$(id -un)
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$DIR/munge/munge.socket.2
StateSaveLocation=$DIR/ctld
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.slurm.pid
SlurmdPidFile=$DIR/run/slurmd.slurm.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
# no accounting database here: finished jobs stay visible to squeue for an hour (MinJobAge)
MinJobAge=3600
MailProg=/bin/true
KillWait=10
ReturnToService=2
InactiveLimit=0
SlurmctldTimeout=30
SlurmdTimeout=60
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=local Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

start_daemon() {   # name, then its argv; the daemon runs in the foreground in a session of its own
  local name="$1"; shift
  setsid "$@" </dev/null >>"$DIR/log/$name.out" 2>&1 &
  echo $! > "$DIR/run/$name.pid"
}

up() {
  install_packages
  for d in "${DAEMONS[@]}"; do
    [ -z "$(live_pid "$d")" ] || die "$d of $DIR is already running (pid $(live_pid "$d")); run 'down' first"
  done
  write_conf
  export SLURM_CONF="$CONF"
  start_daemon munged munged --foreground --force --socket="$DIR/munge/munge.socket.2" \
    --key-file="$DIR/munge/munge.key" --pid-file="$DIR/run/munged.munge.pid" \
    --log-file="$DIR/log/munged.log" --seed-file="$DIR/munge/munged.seed"
  local t=0
  until [ -S "$DIR/munge/munge.socket.2" ]; do
    sleep 0.2; t=$((t + 1))
    [ -n "$(live_pid munged)" ] || { tail -5 "$DIR/log/munged.out" "$DIR/log/munged.log" >&2 2>/dev/null || true; down_quiet; die "munged did not start"; }
    [ $t -lt 100 ] || { down_quiet; die "munged's socket did not appear"; }
  done
  start_daemon slurmctld slurmctld -D -i -f "$CONF"
  start_daemon slurmd slurmd -D -N "$NODE" -f "$CONF"
  local deadline=$((SECONDS + TIMEOUT)) state=""
  while [ $SECONDS -lt $deadline ]; do
    for d in slurmctld slurmd; do
      if [ -z "$(live_pid "$d")" ]; then
        say "$d exited; the end of its log:"
        tail -n 15 "$DIR/log/$d.log" "$DIR/log/$d.out" >&2 2>/dev/null || true
        down_quiet
        die "$d did not start"
      fi
    done
    state="$(sinfo -h -N -n "$NODE" -o '%T' 2>/dev/null || true)"
    case "$state" in idle*) break ;; esac
    sleep 0.5
  done
  case "$state" in
    idle*) ;;
    *) say "node $NODE is '${state:-not known}' after ${TIMEOUT} s; the end of the logs:"
       tail -n 15 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 2>/dev/null || true
       down_quiet; die "the node did not become idle" ;;
  esac
  say "up: node $NODE idle with $CPUS CPUs, partition 'local'; state in $DIR"
  echo "export SLURM_CONF=$CONF"
}

# pid and all its descendants (ps --ppid, recursively)
tree_pids() {
  local c
  echo "$1"
  for c in $(ps -o pid= --ppid "$1" 2>/dev/null); do tree_pids "$c"; done
}

stop_all() {
  local pids=() p d
  # jobs still queued or running on this cluster: cancelled first, so their processes end with them
  if [ -n "$(live_pid slurmctld)" ] && [ -f "$CONF" ]; then
    SLURM_CONF="$CONF" scancel -u "$(id -un)" >/dev/null 2>&1 || true
    local w=0
    while [ -n "$(SLURM_CONF="$CONF" squeue -h -t PD,R,CG,S 2>/dev/null)" ] && [ $w -lt 150 ]; do sleep 0.2; w=$((w + 1)); done
  fi
  for d in slurmd slurmctld munged; do      # the clients' daemons first, munge last
    p="$(live_pid "$d")"
    [ -z "$p" ] && continue
    kill -TERM "$p" 2>/dev/null || true
    pids+=("$p")
  done
  local t=0
  for p in "${pids[@]}"; do
    while kill -0 "$p" 2>/dev/null && [ $t -lt 100 ]; do sleep 0.1; t=$((t + 1)); done
    if kill -0 "$p" 2>/dev/null; then kill -KILL "$p" 2>/dev/null || true; fi
  done
  # slurmstepd processes of jobs that outlived slurmd: only those of this state folder (their
  # environment names its slurm.conf), with the job processes below them
  local q
  for p in $(pgrep -x slurmstepd 2>/dev/null || true); do
    if tr '\0' '\n' < "/proc/$p/environ" 2>/dev/null | grep -qx -- "SLURM_CONF=$CONF"; then
      for q in $(tree_pids "$p"); do kill -KILL "$q" 2>/dev/null || true; done
    fi
  done
}

down_quiet() { stop_all; }

down() {
  [ -d "$DIR" ] || { say "nothing to stop: $DIR does not exist"; return 0; }
  [ -f "$CONF" ] || [ -d "$DIR/run" ] || die "$DIR is not a state folder of this script (no slurm.conf); not touching it"
  stop_all
  rm -rf "$DIR"
  say "down: stopped and removed $DIR"
}

status() {
  local any=0 d p
  for d in "${DAEMONS[@]}"; do
    p="$(live_pid "$d")"
    if [ -n "$p" ]; then echo "$d: pid $p"; any=1; else echo "$d: not running"; fi
  done
  if [ $any = 1 ] && [ -f "$CONF" ]; then SLURM_CONF="$CONF" sinfo 2>&1 || true; fi
  [ $any = 1 ]
}

case "${1:-}" in
  up) up ;;
  down) down ;;
  status) status ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  install) install_packages ;;
  *) echo "usage: $0 up|down|status|env|install   (state folder \$SLURM_LOCAL_DIR, default /tmp/pygrind-slurm)" >&2; exit 2 ;;
esac
