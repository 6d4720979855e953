#!/usr/bin/env bash
# Join this machine to a running Ray cluster as a worker node.
#
# It needs the head's token file (auth_token.sh): the cluster refuses a node without the same token.
# Like the head, a worker node listens on every interface: firewall its ports to the cluster's own
# addresses (launchers/README.md, "Network exposure").
#
# Usage: launchers/cluster/start_worker.sh HEAD_IP:PORT [extra `ray start` flags...]
# Settings (environment variables):
#   NUM_CPUS      CPUs this node offers to jobs (default: all of them, from nproc)
#   NODE_IP       the address the other nodes reach this one at (default: Ray's guess)
#   RAY_TEMP_DIR  this node's Ray session folder (default: Ray's own, /tmp/ray)
#   RAY           the ray executable: the one of the venv bnash is installed in (default: ray on PATH)
#   RAY_AUTH_TOKEN_PATH  the cluster's token file, a copy of the head's (default ~/.ray/auth_token)
#   RAY_AUTH_MODE the default `token`; `disabled` only for a head started so (with a warning)
# Fixed ports, as on the head: NODE_MANAGER_PORT (6380), OBJECT_MANAGER_PORT (6381),
#   RUNTIME_ENV_AGENT_PORT (6382), DASHBOARD_AGENT_GRPC_PORT (6383), DASHBOARD_AGENT_LISTEN_PORT (6384),
#   METRICS_EXPORT_PORT (6385), MIN_WORKER_PORT..MAX_WORKER_PORT (10002..10199)
set -euo pipefail
# shellcheck source=node_ports.sh
source "$(dirname "${BASH_SOURCE[0]}")/node_ports.sh"
# shellcheck source=auth_token.sh
source "$(dirname "${BASH_SOURCE[0]}")/auth_token.sh"

if [[ $# -lt 1 ]]; then
    echo "usage: $0 HEAD_IP:PORT [extra ray start flags...]" >&2
    exit 2
fi
HEAD_ADDRESS="$1"
shift
NUM_CPUS="${NUM_CPUS:-$(nproc)}"
RAY="${RAY:-ray}"

args=(start --address="$HEAD_ADDRESS" --num-cpus="$NUM_CPUS" --disable-usage-stats
      "${node_port_args[@]}")
if [[ -n "${NODE_IP:-}" ]]; then
    args+=(--node-ip-address="$NODE_IP")
fi
if [[ -n "${RAY_TEMP_DIR:-}" ]]; then
    args+=(--temp-dir="$RAY_TEMP_DIR")
fi

if ray_auth_disabled; then
    warn_auth_disabled
else
    require_token_file
    use_token
fi

if ! output="$("$RAY" "${args[@]}" "$@" 2>&1)"; then
    if grep -q "InvalidAuthToken" <<<"$output"; then
        echo "The cluster at $HEAD_ADDRESS refused this node's Ray token ($TOKEN_FILE): it does not match the head's" >&2
    else
        echo "$output" >&2
    fi
    exit 1
fi
echo "$output"
echo "Worker node joined the cluster at ${HEAD_ADDRESS}"
