# Sourced by start_head.sh and start_worker.sh: the `ray start` flags that pin every port a node
# listens on, so that one firewall rule per port covers head and workers alike (Ray picks random
# ones otherwise). Each can be changed by the environment variable of its name.
node_port_args=(
    --node-manager-port="${NODE_MANAGER_PORT:-6380}" --object-manager-port="${OBJECT_MANAGER_PORT:-6381}"
    --runtime-env-agent-port="${RUNTIME_ENV_AGENT_PORT:-6382}"
    --dashboard-agent-grpc-port="${DASHBOARD_AGENT_GRPC_PORT:-6383}"
    --dashboard-agent-listen-port="${DASHBOARD_AGENT_LISTEN_PORT:-6384}"
    --metrics-export-port="${METRICS_EXPORT_PORT:-6385}"
    --min-worker-port="${MIN_WORKER_PORT:-10002}" --max-worker-port="${MAX_WORKER_PORT:-10199}"
)
