"""A tiny Hydra app for the Ray launcher tests: each job writes result.json into its job folder.

Run as ``python tests/integration/sweep_app.py --multirun hydra/launcher=bnash_ray x=1,2 fail=false,true``.
A job with ``fail=true`` raises before writing anything, one with ``crash=true`` kills its own
process, one with ``crash_first=true`` does so on its first attempt only; the others record their
overrides, their attempt and where they ran (process, Ray node, the worker's OMP_NUM_THREADS).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

RESULT_FILE = "result.json"


class JobFailedOnPurposeError(RuntimeError):
    """Raised by a job run with fail=true."""


def run(cfg: DictConfig) -> int:
    """The job: fail or crash on request, else write the result file and return 10 * x."""
    attempt = os.environ.get("BNASH_JOB_ATTEMPT")  # set by the bnash Ray launcher
    if cfg.crash or (cfg.crash_first and attempt == "1"):
        os._exit(3)
    if cfg.fail:
        raise JobFailedOnPurposeError(f"job x={cfg.x} asked to fail")
    time.sleep(cfg.sleep_s)
    import ray  # the job runs inside a Ray task: record which node took it

    hydra_cfg = HydraConfig.get()
    result = {
        "x": cfg.x,
        "fail": cfg.fail,
        "job_num": hydra_cfg.job.num,
        "attempt": attempt,
        "pid": os.getpid(),
        "node_id": ray.get_runtime_context().get_node_id() if ray.is_initialized() else None,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }
    (Path(hydra_cfg.runtime.output_dir) / RESULT_FILE).write_text(json.dumps(result))
    return 10 * int(cfg.x)


@hydra.main(config_path="sweep_conf", config_name="sweep", version_base="1.3")
def main(cfg: DictConfig) -> int:
    return run(cfg)


if __name__ == "__main__":
    main()
