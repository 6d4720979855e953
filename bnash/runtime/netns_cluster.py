"""A multi-node Ray cluster on one Linux machine, each node as separate as the machine allows.

For the scale-out tests and ``benchmarks/cluster_sweep.py``. Needs root and iproute2 (``ip netns``):

- **A network namespace per node.** The head's namespace holds a bridge at ``<subnet>.1``; each
  worker's namespace is joined to it by a veth pair and has its own address, ``<subnet>.<10+i>``. A
  last veth pair joins this machine's own namespace at ``<subnet>.254``, so that the tests can
  reach the head's services (Ray's GCS, the tracking server) and nothing else. Every address is a
  private one the cluster made, and nothing listens in this machine's own namespace.
- **A mount namespace per worker** in which the bnash checkout is covered by an empty tmpfs, but for
  its ``.venv``: the node keeps the pinned install and nothing else of the driver's files, so a job
  finds its code, models and data only if they were shipped (``bnash.runtime.shipping``).
- **A working folder per node** outside the checkout, which is also its Ray session folder.

The nodes are started with the real ``launchers/cluster/start_head.sh`` and ``start_worker.sh``,
with Ray's token authentication (the token file is made by the head script, 0600). Where a network
namespace cannot be made (not root, no ``ip``), :func:`netns_available` says why; the caller
decides whether to fall back to separate working folders on loopback.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from bnash.runtime.procfs import cmdline, live_processes, with_descendants

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = PROJECT_ROOT / "launchers" / "cluster"
RAY_PORT = 6379
_START_TIMEOUT_S = 180.0


def netns_available() -> str | None:
    """None if this process can make network namespaces, else why not."""
    if os.geteuid() != 0:
        return "not root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    name = f"bnchk{secrets.token_hex(3)}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "delete", name], capture_output=True)
    return None


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


@dataclass
class Node:
    """One node: its namespace, address, folder and role."""

    name: str
    netns: str
    ip: str
    folder: Path
    head: bool = False

    @property
    def temp_dir(self) -> Path:
        return self.folder / "ray"


@dataclass
class NetnsCluster:
    """A head and ``workers`` worker nodes, each in its own namespaces (see the module docstring).

    Args:
        workers: worker nodes besides the head.
        base_dir: under it, one folder per node and the token file (short: Ray's socket paths).
        head_cpus, worker_cpus: the logical CPUs each node offers to jobs.
        hide: folders covered on the workers (default: the checkout); ``keep`` stays visible in them.
    """

    workers: int
    base_dir: Path
    head_cpus: int = 1
    worker_cpus: int = 1
    hide: Path = PROJECT_ROOT
    keep: Path = field(default_factory=lambda: Path(sys.prefix))
    tag: str = field(default_factory=lambda: secrets.token_hex(2))

    def __post_init__(self) -> None:
        self.base_dir = Path(self.base_dir).resolve()
        third = 100 + int(self.tag, 16) % 150  # a /24 of 10.213.x.0 per cluster, so two clusters never meet
        self.subnet = f"10.213.{third}"
        prefix = f"bn{self.tag}"
        self.head = Node("head", f"{prefix}-h", f"{self.subnet}.1", self.base_dir / "head", head=True)
        self.nodes = [self.head] + [Node(f"w{i}", f"{prefix}-w{i}", f"{self.subnet}.{10 + i}", self.base_dir / f"w{i}")
                                    for i in range(1, self.workers + 1)]
        self.host_ip = f"{self.subnet}.254"
        self.token_file = self.base_dir / "ray_token"
        self._host_link = f"{prefix}-r"
        self.made_namespaces: list[str] = []

    @property
    def address(self) -> str:
        return f"{self.head.ip}:{RAY_PORT}"

    # --- the network ---

    def make_network(self) -> None:
        """The namespaces, the bridge in the head's, and a veth pair per worker and for this machine."""
        for node in self.nodes:
            _ip("netns", "add", node.netns)
            self.made_namespaces.append(node.netns)
            _ip("-n", node.netns, "link", "set", "lo", "up")
        _ip("-n", self.head.netns, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.head.netns, "addr", "add", f"{self.head.ip}/24", "dev", "br0")
        _ip("-n", self.head.netns, "link", "set", "br0", "up")
        for i, node in enumerate(self.nodes[1:], start=1):
            _ip("-n", self.head.netns, "link", "add", f"v{i}", "type", "veth", "peer", "name", "eth0", "netns", node.netns)
            _ip("-n", self.head.netns, "link", "set", f"v{i}", "master", "br0", "up")
            _ip("-n", node.netns, "addr", "add", f"{node.ip}/24", "dev", "eth0")
            _ip("-n", node.netns, "link", "set", "eth0", "up")
        _ip("link", "add", self._host_link, "type", "veth", "peer", "name", "vhost", "netns", self.head.netns)
        _ip("-n", self.head.netns, "link", "set", "vhost", "master", "br0", "up")
        _ip("addr", "add", f"{self.host_ip}/24", "dev", self._host_link)
        _ip("link", "set", self._host_link, "up")

    def in_netns(self, node: Node, command: list[str]) -> list[str]:
        return ["ip", "netns", "exec", node.netns, *command]

    # --- the nodes ---

    def _env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_") and k != "PYTHONPATH"}
        env |= {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_TOKEN_PATH": str(self.token_file),
                "RAY": str(Path(sys.executable).with_name("ray"))}
        return env

    def start(self) -> None:
        """Start the head (which makes the token file), then every worker, and wait for all to join."""
        self.base_dir.mkdir(parents=True, exist_ok=True)
        for node in self.nodes:
            node.folder.mkdir(parents=True, exist_ok=True)
        scripts = self.base_dir / "scripts"  # the workers cannot see the checkout: a copy of the scripts
        shutil.copytree(SCRIPTS, scripts, dirs_exist_ok=True)
        env = self._env() | {"HEAD_IP": self.head.ip, "NUM_CPUS": str(self.head_cpus),
                             "RAY_TEMP_DIR": str(self.head.temp_dir)}
        self._run(self.in_netns(self.head, [str(scripts / "start_head.sh")]), env, self.head.folder)
        for node in self.nodes[1:]:
            self.start_worker(node, scripts)
        self.wait_for_nodes(len(self.nodes))

    def start_worker(self, node: Node, scripts: Path | None = None) -> None:
        scripts = scripts or self.base_dir / "scripts"
        env = self._env() | {"NODE_IP": node.ip, "NUM_CPUS": str(self.worker_cpus), "RAY_TEMP_DIR": str(node.temp_dir)}
        # Cover the checkout with an empty tmpfs, then put the venv back: the pinned install only.
        keep = node.folder / "keep"
        keep.mkdir(exist_ok=True)
        hide = (f"mount --bind {self.keep} {keep} && mount -t tmpfs -o size=1m,mode=755 tmpfs {self.hide} && "
                f"mkdir -p {self.keep} && mount --bind {keep} {self.keep} && "
                f"exec {scripts / 'start_worker.sh'} {self.address}")
        if not (self.keep == self.hide or self.hide in self.keep.parents):
            hide = (f"mount -t tmpfs -o size=1m,mode=755 tmpfs {self.hide} && "
                    f"exec {scripts / 'start_worker.sh'} {self.address}")
        command = self.in_netns(node, ["unshare", "--mount", "--propagation", "private", "sh", "-c", hide])
        self._run(command, env, node.folder)

    def revive_workers(self) -> None:
        """Start again every worker node that was killed (its raylet gone), and wait for all nodes."""
        for node in self.nodes[1:]:
            if self.raylet_pid(node) is None:
                self.start_worker(node)
        self.wait_for_nodes(len(self.nodes))

    @staticmethod
    def _run(command: list[str], env: dict[str, str], cwd: Path) -> None:
        done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True, timeout=_START_TIMEOUT_S)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command[-2:])} failed ({done.returncode}): {done.stderr.strip()[-2000:]}")

    def alive_nodes(self) -> int:
        """How many nodes the head counts alive (asked from the head's namespace, with the token)."""
        script = (f"import ray; ray.init(address='{self.address}', log_to_driver=False); "
                  "print(sum(n['Alive'] for n in ray.nodes()))")
        done = subprocess.run(self.in_netns(self.head, [sys.executable, "-c", script]), env=self._env(),
                              capture_output=True, text=True, timeout=120, cwd=self.head.folder)
        lines = done.stdout.strip().splitlines()
        return int(lines[-1]) if done.returncode == 0 and lines and lines[-1].isdigit() else -1

    def wait_for_nodes(self, count: int, timeout_s: float = _START_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.alive_nodes() >= count:
                return
            time.sleep(1.0)
        raise RuntimeError(f"only {self.alive_nodes()} of {count} Ray nodes alive after {timeout_s:.0f} s")

    def node_pids(self, node: Node) -> list[int]:
        """The processes of a node (see :meth:`pids_under`)."""
        return self.pids_under(node.temp_dir)

    @staticmethod
    def pids_under(session_dir: Path) -> list[int]:
        """The processes whose command line names ``session_dir`` (a node's Ray session folder), and
        their descendants (Ray's workers rename themselves ``ray::...``)."""
        marker = str(session_dir)
        return sorted(with_descendants({pid for pid in live_processes() if marker in cmdline(pid)}))

    def raylet_pid(self, node: Node) -> int | None:
        for pid in self.node_pids(node):
            if cmdline(pid).split(" ", 1)[0].endswith("/raylet"):
                return pid
        return None

    def kill_node(self, node: Node) -> int:
        """SIGKILL the node's raylet, then every other process of the node, its workers and the jobs
        they run among them, as a machine that dies would; returns the raylet's pid."""
        pid = self.raylet_pid(node)
        if pid is None:
            raise RuntimeError(f"no raylet found for node {node.name}")
        others = [p for p in self.node_pids(node) if p != pid]
        os.kill(pid, signal.SIGKILL)
        for other in others:
            with contextlib.suppress(OSError):
                os.kill(other, signal.SIGKILL)
        return pid

    def stop(self) -> None:
        """SIGKILL every process of every node, then delete the namespaces and links it made."""
        for node in reversed(self.nodes):
            for pid in self.node_pids(node):
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(RuntimeError):
            _ip("link", "delete", self._host_link)
        for name in self.made_namespaces:
            subprocess.run(["ip", "netns", "delete", name], capture_output=True)
        self.made_namespaces.clear()

    def __enter__(self) -> NetnsCluster:
        try:
            self.make_network()
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
