# A Ray cluster of machines you already have (on-prem, or VMs reachable over SSH), for bnash sweeps.
#
#   ray up launchers/cluster/cluster.yaml      # run from the repo root: it rsyncs "." to every node
#   ray attach launchers/cluster/cluster.yaml  # a shell on the head
#   ray down launchers/cluster/cluster.yaml    # stop Ray on every node (the machines stay up)
#
# `ray up` needs the cluster launcher's extras on the machine that runs it (pip install "ray[default]"),
# passwordless SSH from that machine to the head, and from the head to every worker.
# The sweep itself runs on the head (or anywhere that reaches it):
#   <app> --multirun hydra/launcher=bnash_ray hydra.launcher.address=auto ...   # on the head
#   <app> --multirun hydra/launcher=bnash_ray hydra.launcher.address=HEAD_IP:6379 ...
# See launchers/README.md.

cluster_name: bnash

provider:
    type: local
    head_ip: 10.0.0.1                     # replace: the head machine
    worker_ips: [10.0.0.2, 10.0.0.3]      # replace: the worker machines (one Ray worker node each)

auth:
    ssh_user: bnash                       # replace: an account that exists on every machine
    # ssh_private_key: ~/.ssh/id_ed25519  # uncomment if the default key does not open every machine

# The local provider keeps every listed worker: min_workers and max_workers default to len(worker_ips).
upscaling_speed: 1.0
idle_timeout_minutes: 5

# The checkout, at the same path on every node: jobs chdir to the driver's folder when it exists,
# so relative paths (data/, conf/, the sweep dir) mean the same everywhere.
file_mounts:
    ~/bnash: .
rsync_exclude:                            # run outputs, caches and the local venv stay behind
    - "**/.git"
    - "**/__pycache__"
    - "**/.ruff_cache"
    - "**/.mypy_cache"
    - "**/.pytest_cache"
    - outputs
    - multirun
    - mlruns
    - runs

# Run on every node (head and workers) after the file mounts, at every `ray up`.
setup_commands:
    # One venv at the same path on every node, so that the same python and ray run everywhere.
    - test -d ~/bnash-venv || python3.11 -m venv ~/bnash-venv
    # torch first, pinned as in pyproject.toml (add --index-url https://download.pytorch.org/whl/cpu
    # if your package index's build of it pulls the CUDA stack).
    - ~/bnash-venv/bin/pip install torch==2.13.0
    # bnash with its pinned dependencies; the editable install also makes the hydra/launcher=bnash_ray
    # plugin importable, which the workers need to run the jobs.
    - ~/bnash-venv/bin/pip install -e ~/bnash
    # The 2019 human data in ~/bnash/data: rsynced along with the checkout, else fetched once per node.
    - ls ~/bnash/data/human_trials/v*/manifest.json >/dev/null 2>&1 || (cd ~/bnash && ~/bnash-venv/bin/bnash data fetch)

head_setup_commands: []
worker_setup_commands: []

# These nodes belong to the cluster alone: `ray stop` stops every Ray process on the machine.
head_start_ray_commands:
    - ~/bnash-venv/bin/ray stop
    # the bnash script: fixed ports, for the firewall rules of launchers/README.md ("Network exposure")
    - ulimit -c unlimited; RAY=~/bnash-venv/bin/ray ~/bnash/launchers/cluster/start_head.sh --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
    - ~/bnash-venv/bin/ray stop
    - RAY=~/bnash-venv/bin/ray ~/bnash/launchers/cluster/start_worker.sh $RAY_HEAD_IP:6379
