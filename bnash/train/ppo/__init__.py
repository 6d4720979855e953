"""Multi-agent PPO with RLlib (new API stack): self-play and training with a frozen partner.

Reading order:

- ``bnash.config.PPOTrainConfig``: the settings;
- :mod:`~bnash.train.ppo.rllib_config`: the chained RLlib config (:func:`build_rllib_config`), the
  modules of each seat, the algorithm's starting weights;
- :mod:`~bnash.train.ppo.checks`: every setting checked before Ray starts;
- :mod:`~bnash.train.ppo.checkpoint`: ``progress.json``, hashed checkpoints and resume;
- :mod:`~bnash.train.ppo.loop`: the loop, a generator of per-iteration metrics, and its callbacks
  (checkpoints, MLflow, a tqdm bar);
- :mod:`~bnash.train.ppo.outputs`: the steps after the loop (export, evaluation with the training
  partner, the run's files);
- :mod:`~bnash.train.ppo.command`: :func:`train_ppo`, which runs them in that order.

Self-play maps both agents to one shared module. With a partner, ``agent_0`` is the learner and
``agent_1`` the frozen partner (an inference-only module, not in ``policies_to_train``); seats are
shuffled per episode, so the learner plays both start positions.

Checkpoints and resume. Restoring an RLlib checkpoint unpickles its files, and a pickle can run any
code, so every checkpoint's files are hashed when it is written: the hashes go into
``progress.json`` and their digest into the MLflow run (tag ``bnash.checkpoint_sha256``), and
``resume=true`` restores only a checkpoint whose files match both. The per-iteration metrics reach
MLflow with each checkpoint, from the history that checkpoint holds, so a resumed run logs every
step exactly once. Nothing is overwritten without ``overwrite=true``: neither a checkpoint in
``run_dir`` nor an existing ``export_path``.
"""

from bnash.train.ppo.checkpoint import PROGRESS_FILE, Progress, checkpoint_digest, checkpoint_hashes, verified_checkpoint
from bnash.train.ppo.checks import check_config
from bnash.train.ppo.command import train_ppo
from bnash.train.ppo.errors import TrainingError
from bnash.train.ppo.loop import Iteration, iteration_metrics, ppo_iterations, shaping_factor
from bnash.train.ppo.outputs import export_policy, partner_policy
from bnash.train.ppo.rllib_config import LEARNER, PARTNER, SHARED, build_rllib_config, net_spec, partner_share

__all__ = [
    "LEARNER",
    "PARTNER",
    "PROGRESS_FILE",
    "SHARED",
    "Iteration",
    "Progress",
    "TrainingError",
    "build_rllib_config",
    "check_config",
    "checkpoint_digest",
    "checkpoint_hashes",
    "export_policy",
    "iteration_metrics",
    "net_spec",
    "partner_policy",
    "partner_share",
    "ppo_iterations",
    "shaping_factor",
    "train_ppo",
    "verified_checkpoint",
]
