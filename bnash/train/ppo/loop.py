"""The training loop, read top to bottom: :func:`ppo_iterations` yields each PPO iteration's metrics, and
logging, checkpointing and progress hook in as callbacks.

Before every iteration the env runners get the shaping factor (and, with a schedule, the partner's
share of the episodes) for the env steps so far; after it, the iteration's numbers come out as an
:class:`Iteration`. The callbacks see each one in order:

- :class:`Checkpoints` writes a hashed checkpoint every ``checkpoint_every_iterations`` and after
  the last iteration (:func:`bnash.train.ppo.checkpoint.write_checkpoint`);
- :class:`Snapshots` keeps the learner as a policy file at each point of ``snapshot_at`` (the
  skill levels of Fictitious Co-Play), before the checkpoint that passes it;
- :class:`MlflowMetrics` sends MLflow the iterations the last checkpoint holds. A resumed run redoes
  the iterations after its checkpoint, so logging only committed ones logs every step exactly once;
- :func:`progress_bar`, a tqdm bar over the env steps (its ETA included).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from bnash import tracking
from bnash.config import PPOTrainConfig
from bnash.train.multiagent_env import set_partner_share_on_runner, set_shaping_factor_on_runner
from bnash.train.ppo.checkpoint import Progress, write_checkpoint
from bnash.train.ppo.outputs import export_policy, snapshot_name, snapshot_path
from bnash.train.ppo.rllib_config import learner_module_id, partner_share


@dataclass(frozen=True)
class Iteration:
    """One PPO iteration, as the loop yields it.

    Attributes:
        number: 1-based over the whole run (a resumed run goes on counting).
        env_steps: env steps sampled since the run began; the MLflow step of ``metrics``.
        elapsed_s: training wall-clock since the run began, over every process that trained it.
        metrics: ``train/...`` names: returns, losses, entropy, the shaping factor, steps/s, ...
    """

    number: int
    env_steps: int
    elapsed_s: float
    metrics: dict[str, float]

    def history_entry(self) -> dict[str, float]:
        """The iteration as ``progress.json`` and ``history.json`` list it."""
        return {"env_steps": float(self.env_steps), "elapsed_s": self.elapsed_s, **self.metrics}


Callback = Callable[[Iteration], Any]


def _metric(result: dict[str, Any], *path: str) -> float:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return float("nan")
        node = node[key]
    try:
        return float(node)
    except (TypeError, ValueError):
        return float("nan")


def iteration_metrics(result: dict[str, Any], module_id: str) -> dict[str, float]:
    """The per-iteration numbers bnash logs, as ``train/...`` names."""
    learner = result.get("learners", {}).get(module_id, {})
    return {
        "train/sparse_return": _metric(result, "env_runners", "sparse_return"),
        "train/shaped_return": _metric(result, "env_runners", "shaped_return"),
        "train/episode_return": _metric(result, "env_runners", "episode_return_mean"),
        "train/policy_loss": float(learner.get("policy_loss", float("nan"))),
        "train/vf_loss": float(learner.get("vf_loss", float("nan"))),
        "train/total_loss": float(learner.get("total_loss", float("nan"))),
        "train/entropy": float(learner.get("entropy", float("nan"))),
        "train/kl": float(learner.get("mean_kl_loss", float("nan"))),
        "train/entropy_coeff": float(learner.get("curr_entropy_coeff", float("nan"))),
    }


def shaping_factor(cfg: PPOTrainConfig, env_steps: int) -> float:
    """Linear anneal of the shaped-reward factor from 1 to 0 over ``shaping_anneal_env_steps``."""
    horizon = cfg.train.shaping_anneal_env_steps
    return 0.0 if horizon <= 0 else max(0.0, 1.0 - env_steps / horizon)


def ppo_iterations(algo: Any, cfg: PPOTrainConfig, start: Progress) -> Iterator[Iteration]:
    """Train ``algo`` from ``start`` until ``cfg.train.total_env_steps``; yield each iteration as it ends."""
    module_id = learner_module_id(cfg)
    runners = algo.env_runner_group
    assert runners is not None
    number, env_steps, began = start.iteration, start.env_steps, time.time()
    while env_steps < cfg.train.total_env_steps:
        factor = shaping_factor(cfg, env_steps)
        runners.foreach_env_runner(functools.partial(set_shaping_factor_on_runner, value=factor))
        share = partner_share(cfg, env_steps) if cfg.partner.kind != "self_play" else float("nan")
        if cfg.partner.share_schedule:
            runners.foreach_env_runner(functools.partial(set_partner_share_on_runner, value=share))
        t0 = time.time()
        result = algo.train()
        seconds = time.time() - t0
        sampled = int(_metric(result, "env_runners", "num_env_steps_sampled_lifetime"))
        steps_this_iteration, env_steps, number = max(0, sampled - env_steps), sampled, number + 1
        metrics = iteration_metrics(result, module_id)
        metrics["train/shaping_factor"] = factor
        if cfg.bias.active:  # the bias reward, apart from the team's sparse and shaped returns
            metrics["train/bias_return"] = _metric(result, "env_runners", "bias_return")
        if cfg.partner.kind != "self_play":
            metrics["train/partner_share"] = share
        metrics["train/env_steps_per_s"] = steps_this_iteration / max(seconds, 1e-9)
        metrics["train/env_steps"] = float(env_steps)
        yield Iteration(number, env_steps, start.elapsed_s + time.time() - began, metrics)


# --- the callbacks ---


class Checkpoints:
    """Checkpointing: a hashed checkpoint of ``algo`` every ``checkpoint_every_iterations`` iterations
    and after the last one, with the history so far; :attr:`progress` is the last one committed.
    With ``shared`` (a sweep's job on a tracking server), each is also sent to the run's artifacts,
    signed, for a re-run of the job on another node."""

    def __init__(self, algo: Any, cfg: PPOTrainConfig, start: Progress, run_id: str,
                 shared: Callable[[Path], None] | None = None) -> None:
        self.algo, self.cfg, self.shared = algo, cfg, shared
        self.progress = dataclasses.replace(start, mlflow_run_id=run_id)
        self.history = list(start.history)  # every iteration so far, committed or not

    def __call__(self, it: Iteration) -> None:
        self.history.append(it.history_entry())
        if it.number % self.cfg.checkpoint_every_iterations == 0 or it.env_steps >= self.cfg.train.total_env_steps:
            done = Progress(it.number, it.env_steps, it.elapsed_s, list(self.history), self.progress.mlflow_run_id,
                            self.progress.checkpoint_sha256)
            self.progress = write_checkpoint(self.algo, self.cfg, done)
            if self.shared is not None:
                self.shared(Path(self.cfg.run_dir))


class Snapshots:
    """Skill levels: the learner as a policy file at the first iteration that reaches each point of
    ``snapshot_at`` (a point of 0 is the starting weights, kept before the first iteration).

    A resumed run keeps the snapshots its checkpoint had passed and writes the others again: those
    of iterations after the checkpoint came from iterations it redoes.
    """

    def __init__(self, algo: Any, cfg: PPOTrainConfig, start: Progress, log: Callable[[str], Any] = print) -> None:
        self.algo, self.cfg, self.log = algo, cfg, log
        self.pending = sorted(p for p in cfg.snapshot_at if not (p <= start.env_steps and start.env_steps > 0
                                                                 and snapshot_path(cfg, p).is_file()))
        if self.pending and self.pending[0] == 0 and start.env_steps == 0:
            self._write(0)

    def _write(self, point: int, env_steps: int = 0) -> None:
        path = snapshot_path(self.cfg, point)
        path.parent.mkdir(parents=True, exist_ok=True)
        export_policy(self.algo, self.cfg, path, env_steps, snapshot_name(self.cfg.name, point),
                      extra={"snapshot_of": self.cfg.name, "snapshot_at": point})
        self.pending.remove(point)
        self.log(f"[{self.cfg.name}] snapshot at {env_steps:,} env steps: {path}")

    def __call__(self, it: Iteration) -> None:
        for point in [p for p in self.pending if p <= it.env_steps]:
            self._write(point, it.env_steps)


class MlflowMetrics:
    """Logging: every iteration that ``checkpoints`` has committed goes to MLflow, once, at step env_steps."""

    def __init__(self, run_id: str, checkpoints: Checkpoints) -> None:
        self.run_id, self.checkpoints = run_id, checkpoints
        # Steps the checkpoint holds but MLflow lacks (the run was killed just after a checkpoint).
        self.logged_step = log_history(run_id, checkpoints.progress.history, tracking.last_step(run_id, "train/env_steps"))

    def __call__(self, it: Iteration) -> None:
        self.logged_step = log_history(self.run_id, self.checkpoints.progress.history, self.logged_step)


@contextlib.contextmanager
def progress_bar(cfg: PPOTrainConfig, start: Progress) -> Iterator[Callback]:
    """Progress: a tqdm bar over the env steps, the iteration's returns, shaping factor and speed beside
    it; closed when the loop ends."""
    with tqdm(total=cfg.train.total_env_steps, initial=start.env_steps, desc=f"[{cfg.name}]", unit="step",
              unit_scale=True, mininterval=0, miniters=1) as bar:

        def update(it: Iteration) -> None:
            m = it.metrics
            bar.set_postfix_str(f"it {it.number} | sparse {m['train/sparse_return']:.1f} | shaped"
                                f" {m['train/shaped_return']:.1f} | shaping {m['train/shaping_factor']:.2f} |"
                                f" {m['train/env_steps_per_s']:.0f} steps/s", refresh=False)
            bar.update(it.env_steps - bar.n)

        yield update


def log_history(run_id: str, history: list[dict[str, float]], after_step: int) -> int:
    """Log the iterations of ``history`` past ``after_step`` to MLflow; returns the last step logged."""
    for entry in history:
        step = int(entry["env_steps"])
        if step > after_step:
            tracking.log_metrics(run_id, {k: v for k, v in entry.items() if "/" in k}, step=step)
            after_step = step
    return after_step
