# Sourced by start_head.sh and start_worker.sh: Ray's token authentication (Ray 2.61, RAY_AUTH_MODE=token).
#
# What the token protects: every call to the cluster's GCS, raylets and dashboard must carry it, so a
# driver, a `ray start` or a client without it is refused, and cannot submit code. What it does not:
# Ray sends the token and all data in clear text unless TLS is configured (RAY_USE_TLS and its
# certificates), so anyone who can read the network between the nodes can take it; and everyone who
# holds it can run any code on every node. Keep the nodes on a private network (launchers/README.md).
#
# The token file: RAY_AUTH_TOKEN_PATH, else Ray's default ~/.ray/auth_token; mode 0600, never printed.
# RAY_AUTH_MODE=disabled turns authentication off, with a warning.
TOKEN_FILE="${RAY_AUTH_TOKEN_PATH:-$HOME/.ray/auth_token}"

ray_auth_disabled() {
    [[ "${RAY_AUTH_MODE:-token}" == disabled ]]
}

warn_auth_disabled() {
    echo "WARNING: RAY_AUTH_MODE=disabled: Ray's token authentication is OFF, and anyone who can reach this" \
         "node's ports can run arbitrary code on the cluster." >&2
}

# Make the token file if it is missing (head only): 32 random bytes as hex, created 0600.
ensure_token_file() {
    if [[ ! -s "$TOKEN_FILE" ]]; then
        mkdir -p "$(dirname "$TOKEN_FILE")"
        (umask 077 && head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' >"$TOKEN_FILE")
        echo "Created the cluster's Ray token in $TOKEN_FILE (mode 0600): copy it to every node and driver"
    fi
    chmod 600 "$TOKEN_FILE"
}

require_token_file() {
    if [[ ! -s "$TOKEN_FILE" ]]; then
        echo "No Ray token at $TOKEN_FILE: copy the head's token file there (mode 0600) or set RAY_AUTH_TOKEN_PATH" >&2
        exit 2
    fi
    local mode
    mode="$(stat -c %a "$TOKEN_FILE")"
    if [[ "$mode" != 600 && "$mode" != 400 ]]; then
        echo "The Ray token $TOKEN_FILE has mode $mode: others can read it; chmod 600 it" >&2
        exit 2
    fi
}

use_token() {
    export RAY_AUTH_MODE=token RAY_AUTH_TOKEN_PATH="$TOKEN_FILE"
}
