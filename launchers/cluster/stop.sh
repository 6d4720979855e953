#!/usr/bin/env bash
# Stop Ray on this machine.
#
# Usage: launchers/cluster/stop.sh            `ray stop`: EVERY Ray process on this machine, including
#                                             a Ray that a script started itself with ray.init() (a
#                                             training run, a local sweep). Fine on a cluster node.
#        launchers/cluster/stop.sh TEMP_DIR   only the Ray whose session folder is TEMP_DIR, i.e. one
#                                             started with RAY_TEMP_DIR=TEMP_DIR (or --temp-dir): for
#                                             machines that run other Rays too.
# Settings (environment variables):
#   GRACE_S  seconds between SIGTERM and SIGKILL in the TEMP_DIR form (default 15)
#   RAY      the ray executable (default: ray on PATH)
set -euo pipefail

RAY="${RAY:-ray}"
if [[ $# -eq 0 ]]; then
    exec "$RAY" stop
fi

dir="$(realpath -- "$1")"
GRACE_S="${GRACE_S:-15}"

# Ray's daemons (gcs_server, raylet, monitors) carry a --flag=$dir... argument. Their children
# (the agents, the worker processes) rename themselves ray::..., so they are found as descendants.
declare -A parent_of=() target=()
for stat in /proc/[0-9]*/stat; do
    { line="$(<"$stat")"; } 2>/dev/null || continue
    pid="${line%% *}"
    read -r _ ppid _ <<<"${line##*) }"
    parent_of[$pid]="$ppid"
    [[ "$pid" == "$$" ]] && continue
    while IFS= read -r -d '' arg; do
        if [[ "$arg" == *"=$dir" || "$arg" == *"=$dir/"* ]]; then
            target[$pid]=1
            break
        fi
    done <"/proc/$pid/cmdline" 2>/dev/null || true
done
if [[ ${#target[@]} -gt 0 ]]; then
    grown=1
    while [[ $grown == 1 ]]; do
        grown=0
        for pid in "${!parent_of[@]}"; do
            if [[ -z "${target[$pid]:-}" && -n "${target[${parent_of[$pid]}]:-}" ]]; then
                target[$pid]=1
                grown=1
            fi
        done
    done
fi
pids=("${!target[@]}")

if [[ ${#pids[@]} -eq 0 ]]; then
    echo "No Ray processes use $dir"
    exit 0
fi
echo "Stopping the Ray of $dir: pids ${pids[*]}"
kill -TERM "${pids[@]}" 2>/dev/null || true
for _ in $(seq $((GRACE_S * 2))); do
    alive=()
    for pid in "${pids[@]}"; do
        kill -0 "$pid" 2>/dev/null && alive+=("$pid")
    done
    [[ ${#alive[@]} -eq 0 ]] && break
    sleep 0.5
done
if [[ ${#alive[@]} -gt 0 ]]; then
    echo "Still running after ${GRACE_S}s, killing: ${alive[*]}"
    kill -KILL "${alive[@]}" 2>/dev/null || true
fi
rm -f -- "$dir/ray_current_cluster"
