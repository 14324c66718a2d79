#!/usr/bin/env bash
# A throw-away single-node Slurm cluster (with accounting) on localhost, for
# trying and testing the `hydra/launcher=submitit_slurm` path.
#
#   scripts/slurm-local.sh install            # apt packages (Debian/Ubuntu, root)
#   scripts/slurm-local.sh up   [STATE_DIR]   # start munged, mariadbd, slurmdbd, slurmctld, slurmd
#   scripts/slurm-local.sh status [STATE_DIR] # exit 0 when up, 1 when not
#   scripts/slurm-local.sh down [STATE_DIR]   # stop everything started by `up`
#
# STATE_DIR defaults to .slurm/ in the repository (git-ignored). Everything the
# cluster writes (config, spool, logs, database) lives there; nothing is written
# to /etc. Clients find the cluster through SLURM_CONF=STATE_DIR/slurm.conf.
#
# Environment overrides (read by `up`):
#   SLURM_LOCAL_PORT_BASE  slurmctld port; slurmd = base+1, slurmdbd = base+2  [6817]
#   SLURM_LOCAL_DB_PORT    MariaDB port, bound to 127.0.0.1                    [3306]
#   SLURM_LOCAL_TIMEOUT    seconds to wait for each readiness step             [60]
#   SLURM_LOCAL_CLUSTER    ClusterName                                         [coevolve-test]
#
# See docs/slurm.md. The recipe follows the tested notes in the project's
# Slurm reference (Debian 12, Slurm 22.05, no systemd, no cgroups).
set -euo pipefail

REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
PROG="scripts/slurm-local.sh"
PACKAGES=(slurmctld slurmd slurm-client munge slurmdbd mariadb-server)
COMMANDS=(slurmctld slurmd slurmdbd sbatch srun sinfo squeue sacct sacctmgr scancel
          munged munge unmunge mariadbd mariadb-install-db mariadb-admin mariadb)
MUNGE_RUN=/run/munge
MUNGE_PID="$MUNGE_RUN/munged.pid"
MUNGE_OWNER="$MUNGE_RUN/slurm-local.started"   # present when this script started munged
MARKER=.slurm-local                            # marks a directory as our state dir
export PATH="/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin:$PATH"

say()  { printf 'slurm-local: %s\n' "$*"; }
warn() { printf 'slurm-local: %s\n' "$*" >&2; }
die()  { printf 'slurm-local: error: %s\n' "$*" >&2; exit 1; }

need_root() {
    [[ $(id -u) -eq 0 ]] || die "must run as root (the daemons run as root/munge/mysql and write /run/munge); try: sudo $PROG $*"
}

need_commands() {
    local missing=() c
    for c in "${COMMANDS[@]}"; do command -v "$c" >/dev/null 2>&1 || missing+=("$c"); done
    if ((${#missing[@]})); then
        die "missing programs: ${missing[*]}; run \`$PROG install\` first (Debian/Ubuntu: apt packages ${PACKAGES[*]})"
    fi
}

# --------------------------------------------------------------------------- install
cmd_install() {
    need_root install
    command -v dpkg-query >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 \
        || die "install needs apt (Debian/Ubuntu); elsewhere install Slurm, munge, slurmdbd and MariaDB with your package manager"
    local missing=() p
    for p in "${PACKAGES[@]}"; do
        [[ $(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null || true) == installed ]] || missing+=("$p")
    done
    if ((${#missing[@]} == 0)); then
        say "packages already installed (${PACKAGES[*]})"
        return 0
    fi
    say "installing: ${missing[*]}"
    # Keep the package scripts from starting munge/mariadb as system services:
    # the cluster runs its own daemons with its own state dir. Docker-style images
    # already ship such a policy-rc.d; add a temporary one only if there is none.
    POLICY=/usr/sbin/policy-rc.d
    if [[ ! -e $POLICY ]]; then
        trap 'rm -f "$POLICY"' EXIT
        printf '#!/bin/sh\n# temporary, from %s install\nexit 101\n' "$PROG" >"$POLICY"
        chmod 755 "$POLICY"
    fi
    export DEBIAN_FRONTEND=noninteractive
    local log
    log=$(mktemp /tmp/slurm-local-apt.XXXXXX)
    if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends \
            -o Dpkg::Options::=--force-confdef -o Dpkg::Options::=--force-confold \
            "${missing[@]}"; } >"$log" 2>&1; then
        tail -n 30 "$log" >&2
        die "apt-get failed (full log: $log)"
    fi
    rm -f "$log"
    say "installed: ${missing[*]}"
}

# --------------------------------------------------------------------------- helpers
state_dir_arg() {   # absolute path of the state dir (created when $2 == create)
    local d=${1:-$REPO_ROOT/.slurm}
    if [[ ${2:-} == create ]]; then mkdir -p "$d"; fi
    if [[ -d $d ]]; then (cd "$d" && pwd -P); else
        case $d in /*) printf '%s\n' "$d" ;; *) printf '%s/%s\n' "$(pwd -P)" "$d" ;; esac
    fi
}

pid_of() { [[ -s $1 ]] && tr -dc '0-9' <"$1" || true; }

# alive PIDFILE COMM: the pid in PIDFILE runs a program whose name starts with COMM
alive() {
    local pid comm
    pid=$(pid_of "$1")
    [[ -n $pid && -d /proc/$pid ]] || return 1
    comm=$(cat "/proc/$pid/comm" 2>/dev/null || true)
    [[ $comm == "$2"* ]]
}

port_busy() {
    local p=$1
    if command -v ss >/dev/null 2>&1; then
        [[ -n $(ss -Hltn "sport = :$p" 2>/dev/null) ]]
    else
        timeout 2 bash -c "exec 3<>/dev/tcp/127.0.0.1/$p" 2>/dev/null
    fi
}

# wait_for SECONDS DESCRIPTION CMD...: run CMD every 0.1 s until it succeeds
wait_for() {
    local secs=$1 what=$2; shift 2
    local deadline=$((SECONDS + secs))
    until "$@" >/dev/null 2>&1; do
        if ((SECONDS >= deadline)); then warn "timed out after ${secs}s waiting for $what"; return 1; fi
        sleep 0.1
    done
}

set_paths() {   # set the per-state-dir variables
    STATE=$1
    CONF=$STATE/slurm.conf
    DBDCONF=$STATE/slurmdbd.conf
    LOG=$STATE/log
    DB=$STATE/db
    DBRUN=$STATE/mysqlrun
    DBSOCK=$DBRUN/mysqld.sock
    DBPID=$DBRUN/mysqld.pid
    # name pidfile comm, in stop order
    DAEMONS=("slurmd $STATE/slurmd.pid slurmd"
             "slurmctld $STATE/slurmctld.pid slurmctld"
             "slurmdbd $STATE/slurmdbd.pid slurmdbd"
             "mariadbd $DBPID mariadbd")
}

# Run a client with this cluster's config.
sl() { SLURM_CONF=$CONF "$@"; }

# Environment of the daemons: minimal, and tagged so `down` can find strays
# (slurmstepd inherits it from slurmd).
daemon_env() {
    env -i PATH="/usr/sbin:/usr/bin:/sbin:/bin" LANG=C.UTF-8 HOME=/root \
        SLURM_CONF="$CONF" SLURM_LOCAL_STATE="$STATE" "$@"
}

log_tails() {   # tails of the daemon logs, most telling first
    local f
    for f in "$LOG"/slurmd.log "$LOG"/slurmctld.log "$LOG"/slurmdbd.log "$LOG"/mariadb.log "$LOG"/*.out; do
        [[ -s $f && $f != */mariadb-install-db.out ]] || continue
        printf '\n----- tail of %s -----\n' "$f"
        tail -n "${1:-25}" "$f"
    done
}

cluster_up() {   # every daemon alive and the controller answering
    local entry name pidfile comm
    for entry in "${DAEMONS[@]}"; do
        read -r name pidfile comm <<<"$entry"
        alive "$pidfile" "$comm" || return 1
    done
    munge_ok && sl timeout 10 sinfo -h -o %t >/dev/null 2>&1
}

any_alive() {
    local entry name pidfile comm
    for entry in "${DAEMONS[@]}"; do
        read -r name pidfile comm <<<"$entry"
        alive "$pidfile" "$comm" && return 0
    done
    return 1
}

munge_ok() { munge -n 2>/dev/null | unmunge >/dev/null 2>&1; }

# Pids whose environment says SLURM_LOCAL_STATE=$1 (or, with $1 empty, any value).
tagged_pids() {
    local f pat
    if [[ -n $1 ]]; then pat=(-Fx "SLURM_LOCAL_STATE=$1"); else pat=(-e '^SLURM_LOCAL_STATE='); fi
    for f in $(grep -lsaz "${pat[@]}" /proc/[0-9]*/environ 2>/dev/null || true); do
        f=${f#/proc/}; f=${f%/environ}
        [[ $f == "$$" ]] || printf '%s\n' "$f"
    done
}

descendants() {   # all descendants of the given pids
    local p c
    for p in "$@"; do
        for c in $(pgrep -P "$p" 2>/dev/null || true); do
            printf '%s\n' "$c"
            descendants "$c"
        done
    done
}

# stop_pid PID NAME: SIGTERM, wait up to 15 s, then SIGKILL
stop_pid() {
    local pid=$1 name=$2 i
    STOPPED_PIDS+=("$pid")
    kill -TERM "$pid" 2>/dev/null || return 0
    for ((i = 0; i < 150; i++)); do
        [[ -d /proc/$pid ]] || return 0
        # a zombie we cannot reap counts as gone
        [[ $(awk '{print $3}' "/proc/$pid/stat" 2>/dev/null) == Z ]] && return 0
        sleep 0.1
    done
    warn "$name (pid $pid) ignored SIGTERM for 15 s; sending SIGKILL"
    kill -KILL "$pid" 2>/dev/null || true
    for ((i = 0; i < 50; i++)); do [[ -d /proc/$pid ]] || return 0; sleep 0.1; done
    warn "$name (pid $pid) is still there after SIGKILL"
}

# --------------------------------------------------------------------------- up
write_configs() {
    local cpus sockets cores threads mem line kv
    cpus=$(nproc); sockets=1; cores=$cpus; threads=1
    mem=$(free -m | awk '/^Mem:/ {print $2}')
    if line=$(slurmd -C 2>/dev/null | head -n1) && [[ $line == NodeName=* ]]; then
        local boards=1 spb=""
        for kv in $line; do
            case $kv in
                CPUs=*) cpus=${kv#*=} ;;
                Boards=*) boards=${kv#*=} ;;
                SocketsPerBoard=*) spb=${kv#*=} ;;
                CoresPerSocket=*) cores=${kv#*=} ;;
                ThreadsPerCore=*) threads=${kv#*=} ;;
                RealMemory=*) mem=${kv#*=} ;;
            esac
        done
        [[ -n $spb ]] && sockets=$((boards * spb))
    fi
    # leave headroom for the daemons and the submitting process
    local headroom=$((mem / 10)); ((headroom < 512)) && headroom=512
    local realmem=$((mem - headroom)); ((realmem < 1024)) && realmem=1024

    cat >"$CONF" <<EOF
# Generated by $PROG up; throw-away single-node cluster. Do not edit: rewritten on every fresh up.
ClusterName=$CLUSTER
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$LOG/slurmctld.log
SlurmdLogFile=$LOG/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStoragePort=$DBD_PORT
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0,bf_interval=1
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=512
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=60
Waittime=0
NodeName=localhost NodeHostname=localhost CPUs=$cpus Sockets=$sockets CoresPerSocket=$cores ThreadsPerCore=$threads RealMemory=$realmem State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
    (umask 077; cat >"$DBDCONF" <<EOF
# Generated by $PROG up.
AuthType=auth/munge
DbdHost=localhost
DbdPort=$DBD_PORT
SlurmUser=root
PidFile=$STATE/slurmdbd.pid
LogFile=$LOG/slurmdbd.log
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$DB_PORT
StorageUser=slurm
StoragePass=$DB_PASS
StorageLoc=slurm_acct_db
EOF
    )
    chown root:root "$DBDCONF"
    chmod 600 "$DBDCONF"
    cat >"$STATE/env" <<EOF
SLURM_CONF=$CONF
SLURM_LOCAL_PORT_BASE=$CTLD_PORT
SLURM_LOCAL_DB_PORT=$DB_PORT
EOF
    NODE_DESC="CPUs=$cpus (${sockets}x${cores}x${threads}), RealMemory=${realmem}M"
}

start_munge() {
    if munge_ok; then
        say "munged: already running, reusing it"
        return 0
    fi
    install -d -o munge -g munge -m 0755 "$MUNGE_RUN"
    [[ -s /etc/munge/munge.key ]] || {
        say "munged: creating /etc/munge/munge.key"
        install -d -o munge -g munge -m 0700 /etc/munge
        runuser -u munge -- mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null \
            || { dd if=/dev/urandom of=/etc/munge/munge.key bs=128 count=1 status=none
                 chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key; }
    }
    local force=()
    [[ -S $MUNGE_RUN/munge.socket.2 ]] && force=(--force)   # stale socket from a dead munged
    setsid runuser -u munge -- munged "${force[@]}" </dev/null >>"$LOG/munged.out" 2>&1
    : >"$MUNGE_OWNER"
    wait_for "$TIMEOUT" "munged (munge -n | unmunge)" munge_ok
}

start_mariadb() {
    install -d -o mysql -g mysql -m 0750 "$DB"
    install -d -o mysql -g mysql -m 0755 "$DBRUN"
    install -o mysql -g mysql -m 0640 /dev/null "$LOG/mariadb.log"
    if [[ ! -d $DB/mysql ]]; then
        mariadb-install-db --no-defaults --user=mysql --datadir="$DB" \
            --auth-root-authentication-method=socket --skip-test-db --innodb-log-file-size=16M \
            >"$LOG/mariadb-install-db.out" 2>&1 \
            || { cat "$LOG/mariadb-install-db.out" >&2; return 1; }
    fi
    setsid mariadbd --no-defaults --user=mysql --datadir="$DB" --socket="$DBSOCK" \
        --pid-file="$DBPID" --bind-address=127.0.0.1 --port="$DB_PORT" \
        --log-error="$LOG/mariadb.log" --innodb-buffer-pool-size=64M --innodb-log-file-size=16M \
        --skip-name-resolve </dev/null >/dev/null 2>&1 &
    wait_for "$TIMEOUT" "mariadbd (mariadb-admin ping)" \
        mariadb-admin --no-defaults --socket="$DBSOCK" ping || return 1
    wait_for 10 "mariadbd pid file" test -s "$DBPID" || return 1
    mariadb --no-defaults --socket="$DBSOCK" -uroot -e "
        CREATE USER IF NOT EXISTS 'slurm'@'127.0.0.1' IDENTIFIED BY '$DB_PASS';
        ALTER USER 'slurm'@'127.0.0.1' IDENTIFIED BY '$DB_PASS';
        GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';
        FLUSH PRIVILEGES;"
}

cmd_up() {
    need_root up
    need_commands
    set_paths "$(state_dir_arg "${1:-}" create)"
    CLUSTER=${SLURM_LOCAL_CLUSTER:-coevolve-test}
    CTLD_PORT=${SLURM_LOCAL_PORT_BASE:-6817}
    SLURMD_PORT=$((CTLD_PORT + 1))
    DBD_PORT=$((CTLD_PORT + 2))
    DB_PORT=${SLURM_LOCAL_DB_PORT:-3306}
    TIMEOUT=${SLURM_LOCAL_TIMEOUT:-60}

    if [[ -e $STATE/$MARKER ]] && cluster_up; then
        say "already up (state dir $STATE)"
        echo "export SLURM_CONF=$CONF"
        return 0
    fi
    if [[ -e $STATE/$MARKER ]] && any_alive; then
        warn "cluster in $STATE is only partly running; stopping it and starting afresh"
        cmd_down "$STATE"
    fi
    # Only ever wipe a directory that is ours (or empty).
    if [[ ! -e $STATE/$MARKER && -n $(ls -A "$STATE") ]]; then
        die "$STATE is not empty and is not a $PROG state dir (no $MARKER file); pick another STATE_DIR"
    fi
    local p
    for p in "$CTLD_PORT" "$SLURMD_PORT" "$DBD_PORT" "$DB_PORT"; do
        port_busy "$p" && die "port $p is already in use (ss -ltnp | grep :$p); choose others, e.g. SLURM_LOCAL_PORT_BASE=16817 SLURM_LOCAL_DB_PORT=13306 $PROG up"
    done
    ((${#DBSOCK} < 100)) || die "state dir path too long for a unix socket ($DBSOCK); use a shorter STATE_DIR"

    rm -rf "${STATE:?}/ctld" "$STATE/d" "$DB" "$DBRUN" "$LOG" "$STATE"/*.pid
    : >"$STATE/$MARKER"
    chmod 0755 "$STATE"
    mkdir -p "$STATE/ctld" "$STATE/d" "$LOG"
    chmod 0755 "$LOG"
    runuser -u mysql -- test -x "$STATE" \
        || die "the mysql user cannot enter $STATE (a parent directory is not world-executable?); use a STATE_DIR under e.g. /tmp or the repo"
    DB_PASS=$(od -An -tx1 -N12 /dev/urandom | tr -d ' \n')
    write_configs

    local t0=$SECONDS
    say "starting cluster '$CLUSTER' in $STATE ($NODE_DESC; ports ctld=$CTLD_PORT slurmd=$SLURMD_PORT dbd=$DBD_PORT db=$DB_PORT)"
    if ! bring_up; then
        warn "bring-up failed; daemon logs follow"
        log_tails 30 >&2
        cmd_down "$STATE" >&2 || true
        die "bring-up failed (logs kept in $LOG)"
    fi
    say "up in $((SECONDS - t0))s: node idle, srun and sacct work"
    echo "export SLURM_CONF=$CONF"
}

bring_up() {
    start_munge || return 1
    start_mariadb || return 1
    daemon_env setsid slurmdbd </dev/null >>"$LOG/slurmdbd.out" 2>&1 || return 1
    wait_for "$TIMEOUT" "slurmdbd (sacctmgr -n list cluster)" sl sacctmgr -n list cluster || return 1
    daemon_env setsid slurmctld </dev/null >>"$LOG/slurmctld.out" 2>&1 || return 1
    wait_for "$TIMEOUT" "slurmctld (sinfo)" sl sinfo -h || return 1
    daemon_env setsid slurmd -N localhost </dev/null >>"$LOG/slurmd.out" 2>&1 || return 1
    wait_for "$TIMEOUT" "node localhost to be idle (sinfo -h -N -o %t)" node_idle || return 1
    wait_for "$TIMEOUT" "srun -n1 true" sl timeout 20 srun -n1 true || return 1
    wait_for "$TIMEOUT" "sacct -n -X" sl sacct -n -X || return 1
}

node_idle() { [[ $(sl sinfo -h -N -o %t 2>/dev/null) == idle ]]; }

# --------------------------------------------------------------------------- down
cmd_down() {
    need_root down
    set_paths "$(state_dir_arg "${1:-}")"
    local entry name pidfile comm pid stopped=0
    STOPPED_PIDS=()

    # Cancel jobs first, so slurmd's step daemons end their tasks themselves.
    if alive "$STATE/slurmctld.pid" slurmctld; then
        local jobs
        jobs=$(sl timeout 10 squeue -h -o %A 2>/dev/null | sort -u | tr '\n' ' ' || true)
        if [[ -n ${jobs// /} ]]; then
            say "cancelling jobs: $jobs"
            # shellcheck disable=SC2086
            sl timeout 10 scancel $jobs 2>/dev/null || true
            local deadline=$((SECONDS + 15))
            while ((SECONDS < deadline)) && [[ -n $(sl timeout 5 squeue -h -t R,CG -o %A 2>/dev/null) ]]; do
                sleep 0.2
            done
        fi
    fi
    for entry in "${DAEMONS[@]}"; do
        read -r name pidfile comm <<<"$entry"
        if alive "$pidfile" "$comm"; then
            pid=$(pid_of "$pidfile")
            stop_pid "$pid" "$name"
            stopped=$((stopped + 1))
        fi
        rm -f "$pidfile"
    done
    # Stray step daemons (and their tasks) of this cluster.
    local strays
    strays=$(tagged_pids "$STATE" | tr '\n' ' ')
    if [[ -n ${strays// /} ]]; then
        local all
        # shellcheck disable=SC2086
        all="$(descendants $strays | tr '\n' ' ') $strays"
        warn "killing leftover processes of this cluster: $all"
        # shellcheck disable=SC2086
        kill -KILL $all 2>/dev/null || true
    fi
    # munged is shared by every cluster on the machine: stop it only if this
    # script started it and no other slurm-local cluster is still running.
    if [[ -e $MUNGE_OWNER ]] && alive "$MUNGE_PID" munged; then
        if [[ -z $(tagged_pids "") ]]; then
            stop_pid "$(pid_of "$MUNGE_PID")" munged
            rm -f "$MUNGE_OWNER"
            stopped=$((stopped + 1))
        else
            say "munged left running: another slurm-local cluster still uses it"
        fi
    elif [[ -e $MUNGE_OWNER ]]; then
        rm -f "$MUNGE_OWNER"
    fi
    # Exited daemons are re-parented to PID 1; give it a moment to reap them so
    # that `pgrep` shows nothing afterwards.
    local i p left
    for ((i = 0; i < 50; i++)); do
        left=0
        for p in "${STOPPED_PIDS[@]}"; do [[ -d /proc/$p ]] && left=1; done
        ((left)) || break
        sleep 0.1
    done
    if ((stopped)); then say "down ($stopped daemons stopped; state dir $STATE kept)"; else say "nothing was running for $STATE"; fi
}

# --------------------------------------------------------------------------- status
cmd_status() {
    set_paths "$(state_dir_arg "${1:-}")"
    local entry name pidfile comm
    if [[ -e $STATE/$MARKER ]] && cluster_up; then
        say "up (state dir $STATE)"
        echo "export SLURM_CONF=$CONF"
        return 0
    fi
    for entry in "${DAEMONS[@]}"; do
        read -r name pidfile comm <<<"$entry"
        if alive "$pidfile" "$comm"; then say "  $name: running (pid $(pid_of "$pidfile"))"; fi
    done
    say "down (state dir $STATE)"
    return 1
}

usage() {
    sed -n '2,18p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
}

case ${1:-} in
    install) shift; cmd_install "$@" ;;
    up)      shift; cmd_up "$@" ;;
    down)    shift; cmd_down "$@" ;;
    status)  shift; cmd_status "$@" ;;
    -h|--help|help) usage ;;
    *) usage >&2; exit 2 ;;
esac
