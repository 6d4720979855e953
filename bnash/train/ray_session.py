"""Starting and stopping Ray: a local instance on a few cores, or an existing cluster by address."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import ray

from bnash.config import RayConfig


@contextlib.contextmanager
def ray_session(cfg: RayConfig, torch_threads: int = 1) -> Iterator[None]:
    """``ray.init`` as ``cfg`` says, shut down afterwards (unless Ray was already running).

    Workers inherit ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` so torch in every actor keeps to
    ``torch_threads`` threads: Ray, torch and the tests share the same few cores.
    """
    if ray.is_initialized():
        yield
        return
    env_vars = {"OMP_NUM_THREADS": str(torch_threads), "MKL_NUM_THREADS": str(torch_threads)}
    # BNASH_* settings of this process (e.g. BNASH_DATA_DIR) hold in every worker.
    env_vars |= {k: v for k, v in os.environ.items() if k.startswith("BNASH_")}
    kwargs: dict[str, object] = {
        "include_dashboard": False,
        "runtime_env": {"env_vars": env_vars},
        "log_to_driver": True,
    }
    if cfg.address is not None:
        kwargs["address"] = cfg.address
    else:
        # "local" always starts a fresh instance; without it ray.init() would join whatever
        # $RAY_ADDRESS or the last `ray start` on this machine points at.
        kwargs["address"] = "local"
        kwargs["num_cpus"] = cfg.num_cpus
        if cfg.temp_dir is not None:
            kwargs["_temp_dir"] = os.path.abspath(cfg.temp_dir)
    ray.init(**kwargs)  # type: ignore[arg-type]
    try:
        yield
    finally:
        ray.shutdown()
