#!/usr/bin/env bash
# Join this machine to a running Ray cluster as a worker node.
#
# Usage: launchers/cluster/start_worker.sh HEAD_IP:PORT [extra `ray start` flags...]
# Settings (environment variables):
#   NUM_CPUS      CPUs this node offers to jobs (default: all of them, from nproc)
#   NODE_IP       the address the other nodes reach this one at (default: Ray's guess)
#   RAY_TEMP_DIR  this node's Ray session folder (default: Ray's own, /tmp/ray)
#   RAY           the ray executable: the one of the venv bnash is installed in (default: ray on PATH)
set -euo pipefail

if [[ $# -lt 1 ]]; then
    echo "usage: $0 HEAD_IP:PORT [extra ray start flags...]" >&2
    exit 2
fi
HEAD_ADDRESS="$1"
shift
NUM_CPUS="${NUM_CPUS:-$(nproc)}"
RAY="${RAY:-ray}"

args=(start --address="$HEAD_ADDRESS" --num-cpus="$NUM_CPUS" --disable-usage-stats)
if [[ -n "${NODE_IP:-}" ]]; then
    args+=(--node-ip-address="$NODE_IP")
fi
if [[ -n "${RAY_TEMP_DIR:-}" ]]; then
    args+=(--temp-dir="$RAY_TEMP_DIR")
fi

"$RAY" "${args[@]}" "$@"
echo "Worker node joined the cluster at ${HEAD_ADDRESS}"
