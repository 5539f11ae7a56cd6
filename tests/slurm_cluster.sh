#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, with accounting, to test sweep.py's Slurm launcher for real.
#
#   tests/slurm_cluster.sh start    # installs the Debian packages if missing (root), starts the daemons
#   tests/slurm_cluster.sh stop     # stops them (by the PIDs recorded at start)
#   tests/slurm_cluster.sh status
#
# Everything lives in $SLURM_TEST_DIR (default /tmp/ranger-slurm): slurm.conf, slurmdbd.conf, logs,
# state, pids. Slurm's commands find the cluster through SLURM_CONF=$SLURM_TEST_DIR/slurm.conf
# (`start` prints it); /etc/slurm is not touched. No systemd is needed: each daemon runs in the
# foreground in the background of this script, and its PID is written to $SLURM_TEST_DIR/pids.
# Accounting (slurmdbd + MariaDB) is there because submitit reads job states with sacct: without it
# a cancelled or killed job is never seen to end.
set -euo pipefail

D=${SLURM_TEST_DIR:-/tmp/ranger-slurm}
CONF=$D/slurm.conf
HOST=$(hostname -s)

die() { echo "slurm_cluster.sh: $*" >&2; exit 1; }

install_packages() {
  local missing=()
  for c in slurmctld slurmd sbatch munged slurmdbd mariadbd; do
    command -v "$c" >/dev/null || PATH=$PATH:/usr/sbin command -v "$c" >/dev/null || missing+=("$c")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" -eq 0 ] || die "Slurm is not installed (missing: ${missing[*]}) and installing it needs root"
  command -v apt-get >/dev/null || die "Slurm is not installed and there is no apt-get to install it (Debian/Ubuntu)"
  echo "installing slurmctld slurmd slurm-client munge slurmdbd mariadb-server ..."
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq slurmctld slurmd slurm-client munge slurmdbd mariadb-server >/dev/null \
    || die "apt-get install failed"
}

alive() { [ -f "$D/pids" ] && while read -r name pid; do kill -0 "$pid" 2>/dev/null || return 1; done <"$D/pids"; }

wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...
  local t=$1 what=$2; shift 2
  for _ in $(seq $((t * 4))); do "$@" >/dev/null 2>&1 && return 0; sleep 0.25; done
  die "$what did not come up within ${t}s; see the logs in $D"
}

start_daemon() {  # start_daemon NAME COMMAND...: in the foreground of a background job, PID recorded
  local name=$1; shift
  "$@" >>"$D/$name.out" 2>&1 &
  echo "$name $!" >>"$D/pids"
}

start() {
  [ "$(id -u)" -eq 0 ] || die "start needs root (the daemons run as root on this test node)"
  if alive 2>/dev/null; then echo "already running; export SLURM_CONF=$CONF"; return 0; fi
  install_packages
  export PATH=$PATH:/usr/sbin
  stop >/dev/null 2>&1 || true
  mkdir -p "$D/state" "$D/spool" /run/munge /run/mysqld
  : >"$D/pids"
  local cpus mem
  cpus=$(nproc)
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))

  # munge: the key comes with the package; make one if it is not there
  [ -s /etc/munge/munge.key ] || { mkdir -p /etc/munge; dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null; }
  chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge 2>/dev/null || true
  chmod 400 /etc/munge/munge.key
  start_daemon munged runuser -u munge -- munged --foreground
  wait_for 10 munged munge -n

  # MariaDB with a database user for slurmdbd
  chown mysql:mysql /run/mysqld
  [ -d /var/lib/mysql/mysql ] || mariadb-install-db --user=mysql --datadir=/var/lib/mysql >/dev/null
  start_daemon mariadbd mariadbd --user=mysql --datadir=/var/lib/mysql --socket=/run/mysqld/mysqld.sock \
    --skip-networking=0 --bind-address=127.0.0.1
  wait_for 30 mariadbd mariadb -e "select 1"
  mariadb -e "CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'slurm';
              GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost'; FLUSH PRIVILEGES;"

  cat >"$D/slurmdbd.conf" <<EOF
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=slurm
StorageLoc=slurm_acct_db
PidFile=$D/slurmdbd.pid
LogFile=$D/slurmdbd.log
EOF
  chmod 600 "$D/slurmdbd.conf"

  cat >"$CONF" <<EOF
ClusterName=ranger
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/slurmctld.log
SlurmdLogFile=$D/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
KillWait=30
NodeName=$HOST CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF=$CONF
  start_daemon slurmdbd slurmdbd -D
  wait_for 30 slurmdbd sacctmgr -n list cluster
  sacctmgr -i add cluster ranger >/dev/null 2>&1 || true
  start_daemon slurmctld slurmctld -D -i
  wait_for 30 slurmctld scontrol ping
  start_daemon slurmd slurmd -D
  wait_for 30 "the node" sh -c "sinfo -h -o %T | grep -qx idle"
  echo "one-node Slurm cluster up ($cpus CPUs, partition debug); export SLURM_CONF=$CONF"
}

stop() {
  [ -f "$D/pids" ] || { echo "not running"; return 0; }
  tac "$D/pids" | while read -r name pid; do
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 40); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
    kill -9 "$pid" 2>/dev/null || true
  done
  rm -f "$D/pids"
  echo "stopped"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) if alive 2>/dev/null; then echo "running; export SLURM_CONF=$CONF"; else echo "not running"; exit 1; fi ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
