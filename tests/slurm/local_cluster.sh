# shellcheck shell=bash
# A throwaway single-node Slurm cluster on this machine, for tests: munged, slurmctld and slurmd
# with every path (key, socket, state, spool, logs, pid files) under one temporary directory and
# ports chosen free at start. No systemd and no cgroups (proctrack/linuxproc, task/none), so it
# runs in a bare Debian 12 container as root. Source it, then:
#   cluster_start DIR    starts the daemons, exports SLURM_CONF; fails with a clear message
#   cluster_stop         stops the daemons this shell started, by pid
# Needs Debian's slurm-wlm and munge (tools/setup.sh installs them).

cluster_fail() {
  echo "local_cluster: $*" >&2
  return 1
}

# A TCP port in 20000..59999 that nothing on this machine accepts connections on now (so test
# clusters started side by side, by other checkouts' test runs, do not collide).
cluster_free_port() {
  local port _
  for _ in $(seq 1 50); do
    port=$((20000 + RANDOM % 40000))
    (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null || { echo "$port"; return 0; }
  done
  cluster_fail "no free TCP port found"
}

cluster_write_conf() {
  local dir=$1 node=$2 cpus=$3 ctld_port=$4 slurmd_port=$5
  cat >"$dir/slurm.conf" <<CONF
ClusterName=deformray-test
SlurmctldHost=localhost
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge.socket
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool/%n
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
SchedulerParameters=sched_interval=1
KillWait=2
MinJobAge=300
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
CONF
}

cluster_start() {
  CLUSTER_DIR=$1
  CLUSTER_PIDS=()
  local tool
  PATH=$PATH:/usr/sbin:/sbin  # the daemons live there; a non-login root shell may lack them
  for tool in munged slurmctld slurmd sbatch squeue scancel sinfo; do
    command -v "$tool" >/dev/null ||
      { cluster_fail "$tool not found: install Debian's slurm-wlm and munge (tools/setup.sh)"; return 1; }
  done
  [ "$(id -u)" -eq 0 ] || { cluster_fail "slurmd must run as root (uid $(id -u) here)"; return 1; }
  mkdir -p "$CLUSTER_DIR/state" "$CLUSTER_DIR/spool"
  chmod 700 "$CLUSTER_DIR"
  local node cpus
  node=$(uname -n)
  node=${node%%.*}  # the short name slurmd finds for itself
  cpus=$(nproc)
  local ctld_port slurmd_port
  ctld_port=$(cluster_free_port) && slurmd_port=$(cluster_free_port) || return 1
  [ "$ctld_port" != "$slurmd_port" ] || slurmd_port=$((ctld_port + 1))
  cluster_write_conf "$CLUSTER_DIR" "$node" "$cpus" "$ctld_port" "$slurmd_port"
  export SLURM_CONF=$CLUSTER_DIR/slurm.conf

  dd if=/dev/urandom of="$CLUSTER_DIR/munge.key" bs=1024 count=1 status=none
  chmod 400 "$CLUSTER_DIR/munge.key"
  munged --force --key-file="$CLUSTER_DIR/munge.key" --socket="$CLUSTER_DIR/munge.socket" \
    --pid-file="$CLUSTER_DIR/munged.pid" --log-file="$CLUSTER_DIR/munged.log" \
    --seed-file="$CLUSTER_DIR/munged.seed" ||
    { cluster_fail "munged did not start: $(tail -n 3 "$CLUSTER_DIR/munged.log" 2>/dev/null)"; return 1; }
  CLUSTER_PIDS+=("$(cat "$CLUSTER_DIR/munged.pid")")

  slurmctld -D -i -f "$SLURM_CONF" >"$CLUSTER_DIR/slurmctld.out" 2>&1 &
  CLUSTER_PIDS+=("$!")
  slurmd -D -f "$SLURM_CONF" -N "$node" >"$CLUSTER_DIR/slurmd.out" 2>&1 &
  CLUSTER_PIDS+=("$!")

  local _
  for _ in $(seq 1 60); do
    if sinfo -h -n "$node" -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then return 0; fi
    local pid
    for pid in "${CLUSTER_PIDS[@]}"; do
      kill -0 "$pid" 2>/dev/null || {
        cluster_fail "a daemon (pid $pid) exited; logs in $CLUSTER_DIR:"
        tail -n 5 "$CLUSTER_DIR"/slurmctld.log "$CLUSTER_DIR"/slurmd.log "$CLUSTER_DIR"/*.out >&2
        return 1
      }
    done
    sleep 0.5
  done
  cluster_fail "node $node not idle after 30 s: $(sinfo -h -o '%t %E' 2>&1)"
  return 1
}

cluster_stop() {
  local pid
  for pid in "${CLUSTER_PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${CLUSTER_PIDS[@]}"; do
    local _
    for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
    kill -9 "$pid" 2>/dev/null || true
  done
  CLUSTER_PIDS=()
}
