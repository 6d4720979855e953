#!/usr/bin/env bash
# Start this machine as the head of a Ray cluster for bnash sweeps, and print its address.
#
# Usage: launchers/cluster/start_head.sh [extra `ray start` flags...]
# Settings (environment variables):
#   PORT          the head's GCS port, which workers and sweeps connect to (default 6379)
#   NUM_CPUS      CPUs this node offers to jobs (default: all of them, from nproc)
#   HEAD_IP       the address the other nodes reach this one at (default: the first of hostname -I)
#   RAY_TEMP_DIR  this node's Ray session folder (default: Ray's own, /tmp/ray)
#   DASHBOARD     1: serve the dashboard on 127.0.0.1:8265 only (reach it by ssh -L); default 0, none
#   RAY           the ray executable: the one of the venv bnash is installed in (default: ray on PATH)
set -euo pipefail

PORT="${PORT:-6379}"
NUM_CPUS="${NUM_CPUS:-$(nproc)}"
HEAD_IP="${HEAD_IP:-$(hostname -I | awk '{print $1}')}"
RAY="${RAY:-ray}"

args=(start --head --port="$PORT" --num-cpus="$NUM_CPUS" --node-ip-address="$HEAD_IP" --disable-usage-stats)
if [[ "${DASHBOARD:-0}" == 1 ]]; then
    args+=(--include-dashboard=true --dashboard-host=127.0.0.1)
else
    args+=(--include-dashboard=false)
fi
if [[ -n "${RAY_TEMP_DIR:-}" ]]; then
    args+=(--temp-dir="$RAY_TEMP_DIR")
fi

"$RAY" "${args[@]}" "$@"

echo
echo "Ray head at ${HEAD_IP}:${PORT}"
echo "  add a worker node:  launchers/cluster/start_worker.sh ${HEAD_IP}:${PORT}"
echo "  sweep on it:        <app> --multirun hydra/launcher=bnash_ray hydra.launcher.address=${HEAD_IP}:${PORT} ..."
