"""A Hydra launcher that runs each multirun job as a Ray task, on a local Ray or on a cluster.

``hydra/launcher=bnash_ray`` starts a local Ray with ``num_cpus`` (bnash's own: on 127.0.0.1
only, its processes ending with the driver; see ``bnash.runtime.ray_session``), or joins the cluster
at ``address``, ships every job's composed config to a Ray task that runs it through Hydra's own
``run_job``, exactly as ``BasicLauncher`` does in-process, and hands the ``JobReturn``s back in
sweep order. A job that raises comes back FAILED without stopping the others; Hydra's sweeper
then re-raises the first failure once the whole batch has finished.

Ray is imported inside the launcher only: Hydra imports this module at every start-up, when it
scans ``hydra_plugins`` for plugins. No ``from __future__ import annotations`` here: Hydra's scanner
runs the module before registering it in ``sys.modules``, and ``dataclasses`` then fails on string
annotations.
"""

import copy
import json
import logging
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from hydra_plugins.bnash_ray_launcher.composer import JobComposer
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

log = logging.getLogger(__name__)

TIMINGS_FILE = "launcher_timings.json"  # in the sweep folder: each job's submission and return times


@dataclass
class BnashRayLauncherConf:
    """``hydra/launcher=bnash_ray``: where the Ray runs and how much of it each job takes."""

    _target_: str = "hydra_plugins.bnash_ray_launcher.ray_launcher.BnashRayLauncher"
    address: str | None = None  # a running cluster, "HEAD_IP:6379" or "auto"; None starts a local Ray
    num_cpus: int | None = 2  # CPUs of the local Ray (ignored with an address); None: all the machine's
    num_cpus_per_job: float = 1.0  # CPUs each job's task reserves: bounds how many jobs share a node
    temp_dir: str | None = None  # the local Ray's session folder (ignored with an address); None: /tmp/ray
    max_concurrent: int | None = None  # at most this many jobs in flight; None: the whole batch at once
    runtime_env_vars: dict[str, str] = field(  # environment of every job's worker process
        default_factory=lambda: {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    )
    # Re-runs of a job whose worker process or node died (not of one that raised). A bnash job is
    # keyed by its sweep and overrides, so a re-run continues its MLflow run and never adds a second.
    # The launcher re-runs it itself (not Ray), so that each attempt knows its number: a first
    # attempt need not ask the tracking store for an earlier one.
    max_retries: int = 3
    ship_code: bool | None = None  # ship code, plug-ins and human data with each job; None: with an address only
    working_dir: str | None = None  # the folder that ships as the jobs' working folder; None: the driver's
    py_modules: list[str] = field(default_factory=list)  # more module folders or .py files to ship
    # Each job's .hydra/ folder (its config and overrides) in its job folder, as Hydra writes it;
    # None: not with shipped code, where that folder is on whichever node ran the job. The job's
    # config is in its MLflow run either way.
    job_config_files: bool | None = None


ConfigStore.instance().store(group="hydra/launcher", name="bnash_ray", node=BnashRayLauncherConf, provider="bnash")


def _execute_job(shared: tuple[Any, ...], sweep_config: DictConfig, attempt: int = 1) -> tuple[JobReturn, dict[str, Any]]:
    """The body of a job's Ray task: restore Hydra's globals, then ``run_job`` as BasicLauncher does.

    ``shared`` holds the object refs of what every job of the sweep shares: Hydra's context, the task
    function, Hydra's globals and the job context (a :class:`bnash.runtime.shipping.JobContext`), in
    a tuple so that Ray hands over the refs, not the objects. With shipped code the job runs in its
    copy of the driver's working folder (Ray's working_dir), with the human data and the tracking
    account of the job context. Without, it runs in the driver's folder, as under BasicLauncher, so
    that relative paths in its config mean the same thing. The job learns its ``attempt`` from
    ``bnash.runtime.shipping.ATTEMPT_ENV``. Returns the JobReturn, and when and where the task ran.
    """
    import ray

    from bnash.runtime.shipping import ATTEMPT_ENV, shared_objects

    started_s = time.time()
    hydra_context, task_function, singleton_state, context = shared_objects(shared)
    setup_globals()
    Singleton.set_state(singleton_state)
    worker_cwd = os.getcwd()
    if context is not None:
        context.apply()
    driver_cwd = str(sweep_config.hydra.runtime.cwd)
    if context is not None and context.shipped:
        from bnash.runtime.shipping import absolute_sys_path

        absolute_sys_path()  # Ray started this worker in the job's copy of the driver's folder
    elif os.path.isdir(driver_cwd):
        os.chdir(driver_cwd)
    else:
        log.warning("The driver's folder %s does not exist on this node: the job runs in %s", driver_cwd, worker_cwd)
    os.environ[ATTEMPT_ENV] = str(attempt)
    run_job_s = time.time()
    try:
        ret = run_job(
            hydra_context=hydra_context,
            task_function=task_function,
            config=sweep_config,
            job_dir_key="hydra.sweep.dir",
            job_subdir_key="hydra.sweep.subdir",
        )
    except SystemExit as stop:
        # A command's one-line refusal (a bad value): the job failed, and the worker must live on,
        # not die with it. Hydra re-raises it in the driver once the batch is done.
        ret = _failed_return(sweep_config, stop)
    finally:
        os.chdir(worker_cwd)
        os.environ.pop(ATTEMPT_ENV, None)
    run_job_end_s = time.time()
    _make_shippable(ret)
    where = {"node_ip": ray.util.get_node_ip_address(), "pid": os.getpid(), "worker_started_s": started_s,
             "run_job_s": run_job_s, "run_job_end_s": run_job_end_s, "worker_ended_s": time.time()}
    return ret, where


def _make_shippable(ret: JobReturn) -> None:
    """Make the job's return value survive the trip back to the driver.

    A failed job's exception loses its traceback on the way, so the traceback is logged here (into
    the job's log file) and attached as a note. A value that cannot be pickled is replaced by its
    repr, an exception by a RuntimeError, rather than failing a job that has already run.
    """
    from ray import cloudpickle

    value = ret._return_value
    job_num = OmegaConf.select(ret.hydra_cfg, "hydra.job.num") if ret.hydra_cfg is not None else None
    if ret.status == JobStatus.FAILED and isinstance(value, SystemExit):
        log.error("Job #%s (%s) failed: %s", job_num, " ".join(ret.overrides or []), value)
    elif ret.status == JobStatus.FAILED and isinstance(value, BaseException):
        trace = "".join(traceback.format_exception(value))
        log.error("Job #%s (%s) failed:\n%s", job_num, " ".join(ret.overrides or []), trace)
        value.add_note(f"Traceback in the Ray worker (pid {os.getpid()}):\n{trace}")
    try:
        cloudpickle.dumps(value)
    except Exception as e:
        if ret.status == JobStatus.FAILED:
            ret.return_value = RuntimeError(f"{type(value).__name__}: {value} (not picklable: {e})")
        else:
            log.warning("Job #%s returned a value that cannot be pickled (%s); returning its repr", job_num, e)
            ret.return_value = repr(value)


def _failed_return(sweep_config: DictConfig, error: BaseException) -> JobReturn:
    """A FAILED JobReturn for a job whose task died before ``run_job`` could report (worker crash etc.)."""
    task_cfg = copy.deepcopy(sweep_config)
    with read_write(task_cfg), open_dict(task_cfg):
        del task_cfg["hydra"]
    overrides = OmegaConf.to_container(sweep_config.hydra.overrides.task)
    assert isinstance(overrides, list)
    return JobReturn(
        overrides=[str(o) for o in overrides],
        cfg=task_cfg,
        hydra_cfg=sweep_config,
        task_name=str(sweep_config.hydra.job.name),
        status=JobStatus.FAILED,
        _return_value=error,
    )


class BnashRayLauncher(Launcher):
    """Runs a batch of sweep jobs as Ray tasks and returns their JobReturns in sweep order."""

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = 2,
        num_cpus_per_job: float = 1.0,
        temp_dir: str | None = None,
        max_concurrent: int | None = None,
        runtime_env_vars: dict[str, str] | None = None,
        max_retries: int = 3,
        ship_code: bool | None = None,
        working_dir: str | None = None,
        py_modules: Sequence[str] | None = None,
        job_config_files: bool | None = None,
    ) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.num_cpus_per_job = num_cpus_per_job
        self.temp_dir = temp_dir
        self.max_concurrent = max_concurrent
        # Hydra passes a DictConfig: a plain dict is what Ray's runtime_env accepts.
        self.runtime_env_vars = {str(k): str(v) for k, v in (runtime_env_vars or {}).items()}
        if max_concurrent is not None and max_concurrent < 1:
            raise ValueError(f"hydra.launcher.max_concurrent must be at least 1, got {max_concurrent}")
        self.max_retries = max_retries
        self.ship_code = address is not None if ship_code is None else ship_code
        self.working_dir = working_dir
        self.py_modules = [str(m) for m in (py_modules or [])]
        self.job_config_files = not self.ship_code if job_config_files is None else job_config_files
        self.milestones: dict[str, float] = {}  # when the launch reached each of its steps (time.time())
        self.secrets: dict[str, str] | None = None  # what every job gets in its arguments (see _job_environment)
        self.composer: JobComposer | None = None
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.hydra_context = hydra_context
        self.task_function = task_function

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        import ray

        setup_globals()
        assert self.config is not None and self.hydra_context is not None and self.task_function is not None
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)

        if not job_overrides:
            return []
        problem = self.problem()
        if problem:
            sys.exit(f"hydra.launcher: {problem}")
        self.milestones["launch_s"] = time.time()
        # Made absolute here, in the driver: a relative sweep dir would otherwise be taken relative
        # to the folder of each worker, which on another node is wherever its `ray start` ran.
        sweep_dir = os.path.abspath(str(self.config.hydra.sweep.dir))
        stop_ray = self._init_ray()
        self.milestones["ray_ready_s"] = time.time()
        try:
            resources = ray.cluster_resources()
            log.info(
                f"Launching {len(job_overrides)} jobs on Ray ({resources.get('CPU', 0):g} CPUs in "
                f"{sum(node['Alive'] for node in ray.nodes())} node(s), {self.num_cpus_per_job:g} CPU(s) a job)"
            )
            return self._run_all([list(o) for o in job_overrides], initial_job_idx, sweep_dir)
        finally:
            if stop_ray is not None:
                stop_ray()

    def _sweep_config(self, overrides: list[str], idx: int, sweep_dir: str) -> DictConfig:
        """Job ``idx``'s composed config, as BasicLauncher composes it (by :class:`JobComposer`)."""
        assert self.config is not None and self.hydra_context is not None
        if self.composer is None:
            self.composer = JobComposer(self.hydra_context.config_loader, self.config)
        sweep_config = self.composer(overrides)
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = idx
            sweep_config.hydra.job.num = idx
            sweep_config.hydra.sweep.dir = sweep_dir
            if not self.job_config_files:
                sweep_config.hydra.output_subdir = None
        return sweep_config

    def problem(self) -> str | None:
        """What in these settings would keep the jobs from running (on a local Ray, they would wait
        forever for CPUs); None if nothing. Checked before any job starts."""
        if self.num_cpus_per_job <= 0:
            return f"num_cpus_per_job must be positive, got {self.num_cpus_per_job}"
        if self.max_retries < 0:
            return f"max_retries must be 0 or more, got {self.max_retries}"
        if self.ship_code:
            from bnash.runtime.shipping import ShippingError, job_runtime_env

            try:
                job_runtime_env(self.working_dir or os.getcwd(), self.py_modules)
            except ShippingError as err:
                return str(err)
        if self.address is not None:
            return None
        from bnash.config import RayConfig
        from bnash.runtime.ray_session import check_ray_config

        try:
            check_ray_config(RayConfig(address=None, num_cpus=self.num_cpus, temp_dir=self.temp_dir), "hydra.launcher")
        except ValueError as err:
            return str(err).removeprefix("hydra.launcher.")
        if self.num_cpus is not None and self.num_cpus_per_job > self.num_cpus:
            return f"num_cpus_per_job ({self.num_cpus_per_job:g}) exceeds num_cpus ({self.num_cpus}): no job could start"
        return None

    def join_cluster(self) -> None:
        """Connect this process to the cluster at ``address`` now (nothing without one): the sweep's
        callback calls it before the parent run opens, and ``launch`` then finds Ray connected."""
        import ray

        if self.address is None or ray.is_initialized():
            return
        from bnash.runtime.ray_session import RaySessionError, connect_ray

        try:
            # Ray takes folders to upload at the job level only: the code ships with the connection.
            connect_ray(self.address, log_to_driver=True, runtime_env=self._shipped_code())
        except RaySessionError as err:
            sys.exit(f"hydra.launcher: {err}")
        if self.ship_code:
            self._check_nodes()  # a node of another version stops the sweep here, before any run opens

    def _init_ray(self) -> Callable[[], None] | None:
        """Start or join Ray unless it is already up; returns how to stop what this launcher started."""
        import ray

        if ray.is_initialized():
            return None
        from bnash.runtime.ray_session import start_local_ray

        if self.address is not None:
            self.join_cluster()
            return ray.shutdown
        # The same local Ray as every bnash command: a fresh instance (never whatever $RAY_ADDRESS
        # or the last `ray start` points at), on 127.0.0.1 only, whose processes end with the driver.

        return start_local_ray(self.num_cpus, self.temp_dir, log_to_driver=True).stop

    def _run_all(self, job_overrides: list[list[str]], initial_job_idx: int, sweep_dir: str) -> list[JobReturn]:
        """Submit the jobs (at most max_concurrent in flight), collect them as they finish, and re-run
        a job whose worker or node died, up to ``max_retries`` times.

        Each job's config is composed when it is submitted, not all before the first: composing is
        the driver's slowest step per job (a Hydra composition of the whole defaults tree), and
        composing 1,000 up front would hold back the first job by minutes.
        """
        import ray

        assert self.hydra_context is not None and self.task_function is not None
        # max_retries=0 for Ray: the launcher re-runs lost jobs itself (see BnashRayLauncherConf).
        options: dict[str, Any] = {"num_cpus": self.num_cpus_per_job, "max_retries": 0, "retry_exceptions": False}
        env_vars, job_context = self._job_environment()
        if env_vars:
            options["runtime_env"] = {"env_vars": env_vars}
        remote_job = ray.remote(**options)(_execute_job)
        # Shared by every job: put once in the object store instead of once per task.
        shared = tuple(ray.put(x) for x in (self.hydra_context, self.task_function, Singleton.get_state(), job_context))

        count = len(job_overrides)
        results: list[JobReturn | None] = [None] * count
        configs: dict[int, DictConfig] = {}  # of the jobs in flight, for their failure reports and re-runs
        limit = self.max_concurrent or count
        pending: dict[Any, int] = {}
        timings: list[dict[str, Any]] = [{} for _ in range(count)]

        def submit(position: int) -> None:
            timing = timings[position]
            timing["attempts"] = timing.get("attempts", 0) + 1
            ref = remote_job.remote(shared, configs[position], timing["attempts"])
            pending[ref] = position
            timing["submitted_s"] = time.time()

        next_job = 0
        while next_job < count or pending:
            while next_job < count and len(pending) < limit:
                composed_s = time.time()
                config = configs[next_job] = self._sweep_config(job_overrides[next_job], initial_job_idx + next_job,
                                                                sweep_dir)
                log.info(f"\t#{config.hydra.job.num} : {' '.join(filter_overrides(config.hydra.overrides.task))}")
                timings[next_job] = {"job": int(config.hydra.job.num), "compose_s": time.time() - composed_s}
                submit(next_job)
                next_job += 1
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                position = pending.pop(ref)
                returned = self._collect(ref, configs[position], timings[position]["attempts"])
                if returned is None:  # lost with its worker or node: again, on whatever node is free
                    submit(position)
                    continue
                ret, where = returned
                timings[position] |= where | {"returned_s": time.time()}
                if ret.status == JobStatus.COMPLETED:
                    # Two configs a job, 0.4 MB in this process, that nothing reads once the job is done
                    # (Hydra's sweepers read the return value): a 1,000-job sweep held 0.4 GB of them.
                    ret.cfg = ret.hydra_cfg = None
                results[position] = ret
                del configs[position]
        self._write_timings(timings)
        return [r for r in results if r is not None]

    def _write_timings(self, timings: list[dict[str, float]]) -> None:
        """Each job's submission and return times, with the launch's own milestones, in the sweep
        folder (``launcher_timings.json``): where a sweep's start-up and per-job overhead go."""
        assert self.config is not None
        path = Path(str(self.config.hydra.sweep.dir)) / TIMINGS_FILE
        path.write_text(json.dumps({"milestones": self.milestones, "jobs": timings}, indent=0))

    def _shipped_code(self) -> dict[str, Any] | None:
        """The job-level runtime_env that ships the code and plug-ins (None without ``ship_code``)."""
        if not self.ship_code:
            return None
        from bnash.runtime.shipping import job_runtime_env

        return job_runtime_env(self.working_dir or os.getcwd(), self.py_modules)

    def _job_environment(self) -> tuple[dict[str, str], Any]:
        """The environment variables of every job's task, and what each job receives in its arguments.

        BNASH_* variables set in the driver (the sweep's MLflow parent run, set by a Hydra callback
        at multirun start) reach every job, as they would in-process; so do the tracking account and
        the sweep's checkpoint key, but in the task's arguments, not in the runtime_env that Ray
        lists. With ``ship_code``, the human data travels too (:mod:`bnash.runtime.shipping`).
        """
        from bnash.runtime.shipping import DATA_ENV, DataBundle, JobContext, forwarded_env, sweep_secrets

        env_vars = forwarded_env() | self.runtime_env_vars
        # MLflow's client prints each run's URL when it ends, and asks the server for the run to do
        # it: a GET per job, for a line in the driver's log that the parent run's URL already gives.
        env_vars.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
        if not self.ship_code:
            return env_vars, JobContext(secrets=self._secrets(sweep_secrets))
        env_vars.pop(DATA_ENV, None)  # the driver's data folder: each node gets its own copy instead
        # The job-level runtime_env sets PYTHONPATH to the shipped folders; a task-level one (a
        # driver's absolute path, from runtime_env_vars) would replace it and lose the shipped code.
        env_vars.pop("PYTHONPATH", None)
        from bnash.runtime.provenance import COMMIT_ENV, git_commit

        env_vars[COMMIT_ENV] = git_commit()  # the shipped copy has no .git to ask
        data = DataBundle.pack(os.environ.get(DATA_ENV) or "data")
        return env_vars, JobContext(secrets=self._secrets(sweep_secrets), data=data, shipped=True)

    def _secrets(self, make: Callable[[], dict[str, str]]) -> dict[str, str]:
        """The sweep's secrets, made once for all its batches (one checkpoint key a sweep)."""
        if self.secrets is None:
            self.secrets = make()
        return self.secrets

    def _check_nodes(self) -> None:
        """One small task on every live node, in the jobs' runtime_env (which fetches the shipped code
        onto each node ahead of the jobs): refuse the sweep if a node's bnash or Ray differs from the
        driver's."""
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from bnash.runtime.shipping import ShippingError, check_versions, node_versions

        probe = ray.remote(num_cpus=0, max_retries=0)(node_versions)
        nodes = [n for n in ray.nodes() if n["Alive"]]
        refs = {n["NodeManagerAddress"] + f" ({n['NodeID'][:8]})":
                probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote()
                for n in nodes}
        try:
            found: dict[str, dict[str, str]] = {node: ray.get(ref) for node, ref in refs.items()}
            check_versions(node_versions(), found)
        except ShippingError as err:
            sys.exit(f"hydra.launcher: {err}")

    def _collect(self, ref: Any, sweep_config: DictConfig, attempt: int) -> tuple[JobReturn, dict[str, Any]] | None:
        """The job's return and where it ran; None if its worker or node died and it has re-runs left.

        A job that raised comes back as a FAILED JobReturn from ``_execute_job`` itself; an exception
        here is Ray's: a RayTaskError (the task's own code failed outside the job), a cancellation,
        or the loss of the worker process or its node, which alone is worth a re-run.
        """
        import ray
        from ray.exceptions import RayTaskError, TaskCancelledError

        num = sweep_config.hydra.job.num
        try:
            ret, where = ray.get(ref)
        except Exception as e:
            lost = isinstance(e, ray.exceptions.RayError) and not isinstance(e, RayTaskError | TaskCancelledError)
            if lost and attempt <= self.max_retries:
                log.warning(f"\t#{num} : its worker or node was lost ({type(e).__name__}): attempt {attempt + 1}"
                            f" of {self.max_retries + 1}")
                return None
            log.error(f"\t#{num} : the Ray task failed: {type(e).__name__}: {e}")
            return _failed_return(sweep_config, e), {}
        log.info(f"\t#{num} : {ret.status.name}")
        return ret, where
