#!/usr/bin/env bash
# A single-node SLURM on this machine, for `make test-slurm`: Debian's slurmctld, slurmd and munge, and
# slurmdbd on MariaDB (submitit polls job states with sacct, which needs accounting). Runs as root without
# systemd; every daemon's state and log is under $SLURM_LOCAL (default /tmp/vista-slurm).
#   bash scripts/slurm_local.sh start   # install (apt, about a minute) where missing, then start; idempotent
#   bash scripts/slurm_local.sh stop    # stop the daemons it started (by their pid files)
set -euo pipefail

ROOT=${SLURM_LOCAL:-/tmp/vista-slurm}
MARIADB_PID=/run/mysqld/vista-slurm.pid  # written by the mysql user, so not under $ROOT
PACKAGES="slurmctld slurmd slurm-client munge slurmdbd mariadb-server"

install() {
    command -v slurmctld >/dev/null && command -v slurmdbd >/dev/null && command -v mariadbd >/dev/null && return
    [ "$(id -u)" = 0 ] || { echo "error: installing SLURM needs root (apt-get install $PACKAGES)" >&2; exit 2; }
    apt-get update -qq
    printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod +x /usr/sbin/policy-rc.d  # no service starts while installing
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $PACKAGES
    rm -f /usr/sbin/policy-rc.d
}

running() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

wait_for() {  # wait_for SECONDS COMMAND...: until COMMAND succeeds
    local limit=$1; shift
    for _ in $(seq "$limit"); do "$@" >/dev/null 2>&1 && return 0; sleep 1; done
    echo "error: '$*' still fails after ${limit}s (logs in $ROOT/log)" >&2; exit 1
}

write_configs() {
    local cpus mem
    cpus=$(nproc)
    mem=$(( $(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) * 9 / 10 ))  # MB SLURM may hand out
    mkdir -p /etc/slurm "$ROOT/log" "$ROOT/spool/ctld" "$ROOT/spool/d"
    cat > /etc/slurm/slurm.conf <<EOF
ClusterName=local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmctldPidFile=$ROOT/slurmctld.pid
SlurmdPidFile=$ROOT/slurmd.pid
StateSaveLocation=$ROOT/spool/ctld
SlurmdSpoolDir=$ROOT/spool/d
SlurmctldLogFile=$ROOT/log/slurmctld.log
SlurmdLogFile=$ROOT/log/slurmd.log
SchedulerType=sched/backfill
JobRequeue=1
KillWait=30
InactiveLimit=0
MinJobAge=300
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
    cat > /etc/slurm/slurmdbd.conf <<EOF
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=slurmpw
StorageLoc=slurm_acct_db
PidFile=$ROOT/slurmdbd.pid
LogFile=$ROOT/log/slurmdbd.log
EOF
    chmod 600 /etc/slurm/slurmdbd.conf
}

start() {
    install
    write_configs
    mkdir -p /run/munge && chown munge:munge /run/munge
    if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
        su -s /bin/sh munge -c /usr/sbin/munged
        wait_for 20 sh -c "munge -n | unmunge"
    fi
    if ! running "$MARIADB_PID"; then
        mkdir -p /run/mysqld && chown mysql:mysql /run/mysqld
        setsid /usr/sbin/mariadbd --user=mysql --datadir=/var/lib/mysql --socket=/run/mysqld/mysqld.sock \
            --bind-address=127.0.0.1 --pid-file="$MARIADB_PID" > "$ROOT/log/mariadb.log" 2>&1 < /dev/null &
        wait_for 60 mysql -u root -e "SELECT 1"
        mysql -u root -e "CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'slurmpw'; GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';"
    fi
    if ! running "$ROOT/slurmdbd.pid"; then
        slurmdbd
        wait_for 60 sacctmgr -n list cluster
    fi
    sacctmgr -i -Q add cluster local >/dev/null 2>&1 || true
    sacctmgr -i -Q add account root Cluster=local >/dev/null 2>&1 || true
    sacctmgr -i -Q add user root Account=root >/dev/null 2>&1 || true
    if ! running "$ROOT/slurmctld.pid"; then
        if [ -e "$ROOT/spool/ctld/node_state" ]; then slurmctld; else slurmctld -c -i; fi
    fi
    if ! running "$ROOT/slurmd.pid"; then
        slurmd -N localhost
    fi
    wait_for 60 sh -c "sinfo -h -o %T | grep -qE '^(idle|mixed|allocated)'"
    sinfo
}

stop() {
    for pid in "$ROOT/slurmd.pid" "$ROOT/slurmctld.pid" "$ROOT/slurmdbd.pid" "$MARIADB_PID"; do
        if running "$pid"; then kill "$(cat "$pid")"; fi
    done
}

case "${1:-start}" in
    start) start ;;
    stop) stop ;;
    *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
