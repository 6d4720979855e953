#!/usr/bin/env bash
# Start this machine as the head of a Ray cluster for bnash sweeps, and print its address.
#
# Ray's token authentication is on (auth_token.sh): the head makes the cluster's token file (0600)
# if it is missing, and every node, driver and sweep must hold the same file. The token is sent in
# clear text (Ray has no TLS unless configured), and Ray's servers listen on EVERY interface of the
# node unless its IP is 127.0.0.1: put the nodes on a private network, and firewall the ports below
# to the cluster's own addresses (see launchers/README.md, "Network exposure"). HEAD_IP=127.0.0.1
# makes a one-machine cluster that listens on loopback only (no other node can join it).
#
# Usage: launchers/cluster/start_head.sh [extra `ray start` flags...]
# Settings (environment variables):
#   PORT          the head's GCS port, which workers and sweeps connect to (default 6379)
#   NUM_CPUS      CPUs this node offers to jobs (default: all of them, from nproc)
#   HEAD_IP       the address the other nodes reach this one at (default: the first of hostname -I);
#                 127.0.0.1: loopback only, this machine alone
#   RAY_TEMP_DIR  this node's Ray session folder (default: Ray's own, /tmp/ray)
#   DASHBOARD     1: serve the dashboard on 127.0.0.1:8265 only (reach it by ssh -L); default 0, none
#   RAY           the ray executable: the one of the venv bnash is installed in (default: ray on PATH)
#   RAY_AUTH_TOKEN_PATH  the cluster's token file (default ~/.ray/auth_token; made here if missing)
#   RAY_AUTH_MODE the default `token`; `disabled` turns authentication off (with a warning)
# Fixed ports, so that a firewall rule can name them (Ray picks random ones otherwise):
#   NODE_MANAGER_PORT (6380), OBJECT_MANAGER_PORT (6381), RUNTIME_ENV_AGENT_PORT (6382),
#   DASHBOARD_AGENT_GRPC_PORT (6383), DASHBOARD_AGENT_LISTEN_PORT (6384), METRICS_EXPORT_PORT (6385),
#   MIN_WORKER_PORT..MAX_WORKER_PORT (10002..10199, one per worker process)
set -euo pipefail
# shellcheck source=node_ports.sh
source "$(dirname "${BASH_SOURCE[0]}")/node_ports.sh"
# shellcheck source=auth_token.sh
source "$(dirname "${BASH_SOURCE[0]}")/auth_token.sh"

PORT="${PORT:-6379}"
NUM_CPUS="${NUM_CPUS:-$(nproc)}"
HEAD_IP="${HEAD_IP:-$(hostname -I | awk '{print $1}')}"
RAY="${RAY:-ray}"

args=(start --head --port="$PORT" --num-cpus="$NUM_CPUS" --node-ip-address="$HEAD_IP" --disable-usage-stats
      "${node_port_args[@]}")
if [[ "${DASHBOARD:-0}" == 1 ]]; then
    args+=(--include-dashboard=true --dashboard-host=127.0.0.1)
else
    args+=(--include-dashboard=false)
fi
if [[ -n "${RAY_TEMP_DIR:-}" ]]; then
    args+=(--temp-dir="$RAY_TEMP_DIR")
fi
if [[ "$HEAD_IP" == 127.* || "$HEAD_IP" == localhost ]]; then
    # Ray keeps a loopback node IP only in its single-machine mode (the one it uses on macOS and
    # Windows); otherwise it swaps in the machine's outward address and listens everywhere.
    export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
fi

if ray_auth_disabled; then
    warn_auth_disabled
else
    ensure_token_file
    use_token
fi

"$RAY" "${args[@]}" "$@"

echo
echo "Ray head at ${HEAD_IP}:${PORT}"
ray_auth_disabled || echo "  token authentication on: every node and driver needs the token file $TOKEN_FILE (0600)"
echo "  add a worker node:  launchers/cluster/start_worker.sh ${HEAD_IP}:${PORT}"
echo "  sweep on it:        <app> --multirun hydra/launcher=bnash_ray hydra.launcher.address=${HEAD_IP}:${PORT} ..."
